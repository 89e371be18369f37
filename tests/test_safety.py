"""Nothing is silently deleted, overwritten or trained wrong: the demo keeps folders it did not make, predict
never writes two inputs to one output, and nonsense config values are refused before anything is written."""
import cv2
import numpy as np
import pytest
import torch

from mi_lib import demo, predict
from mi_lib.checkpoint import build_model, save_checkpoint
from mi_lib.config import list_config_files, resolve
from mi_lib.train import main as train_main, train

TINY = {"data.height": 64, "data.width": 64, "data.num_scenes": 2, "data.frames_per_scene": 6, "data.val_scenes": 1,
        "train.batch_size": 2, "train.log_every": 1, "train.ckpt_every": 1000, "model.width": 8, "train.threads": 1,
        "train.val_every": -1, "train.max_steps": 2}


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("error:")]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


# --- the demo deletes nothing it did not create ---------------------------------------------------------------------

def test_demo_refuses_a_train_folder_it_did_not_make(tmp_path, monkeypatch, capsys):
    """README: ``make_synthetic.py --out data/synthetic/train``; ``demo --out data/synthetic`` must not delete it."""
    def no_data(*a, **k):
        raise ValueError("test: stop before building data")
    monkeypatch.setattr(demo, "make_dataset", no_data)
    sentinel = tmp_path / "data" / "train" / "scene_000" / "frame.png"
    sentinel.parent.mkdir(parents=True)
    sentinel.write_bytes(b"precious")
    assert demo.main(["--out", str(tmp_path / "data"), "--minutes", "0.01", "--from-scratch"]) == 2
    assert sentinel.read_bytes() == b"precious"
    line = _one_error_line(capsys)
    assert "train" in line and "not a demo run" in line


def test_demo_replaces_only_its_own_train_folder(tmp_path):
    train_dir = tmp_path / "out" / "train"
    demo._fresh_train_dir(train_dir)
    assert (train_dir / demo.DEMO_MARKER).is_file()
    (train_dir / "last.pt").write_bytes(b"old run")
    demo._fresh_train_dir(train_dir)  # the demo's own folder: a fresh run each time
    assert (train_dir / demo.DEMO_MARKER).is_file() and not (train_dir / "last.pt").exists()
    empty = tmp_path / "empty" / "train"
    empty.mkdir(parents=True)
    demo._fresh_train_dir(empty)  # an empty folder holds nothing to lose
    assert (empty / demo.DEMO_MARKER).is_file()
    (train_dir / demo.DEMO_MARKER).unlink()
    (train_dir / "mine.txt").write_text("not the demo's")
    with pytest.raises(ValueError, match="not a demo run"):
        demo._fresh_train_dir(train_dir)
    assert (train_dir / "mine.txt").read_text() == "not the demo's"
    a_file = tmp_path / "file" / "train"
    a_file.parent.mkdir()
    a_file.write_text("a file named train")
    with pytest.raises(ValueError, match="not a demo run"):
        demo._fresh_train_dir(a_file)


# --- predict writes one output per input ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    cfg = resolve("full", overrides={"model.width": 8, "data.height": 64, "data.width": 64})
    torch.manual_seed(0)
    save_checkpoint(d / "last.pt", build_model(cfg), cfg, step=3)
    return d / "last.pt"


def test_predict_same_stem_different_extensions_write_two_maps(ckpt, tmp_path, capsys):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    rng = np.random.default_rng(0)
    cv2.imwrite(str(imgs / "a.png"), (rng.random((50, 70, 3)) * 255).astype(np.uint8))
    cv2.imwrite(str(imgs / "a.jpg"), (rng.random((40, 60, 3)) * 255).astype(np.uint8))
    cv2.imwrite(str(imgs / "b.png"), (rng.random((30, 30, 3)) * 255).astype(np.uint8))
    assert predict.main([str(imgs), "--checkpoint", str(ckpt), "--out", str(tmp_path / "out")]) == 0
    assert "wrote 3 depth maps" in capsys.readouterr().out
    out = tmp_path / "out"
    assert sorted(p.name for p in out.glob("*_depth.npy")) == ["a_jpg_depth.npy", "a_png_depth.npy", "b_depth.npy"]
    assert np.load(out / "a_png_depth.npy").shape == (50, 70) and np.load(out / "a_jpg_depth.npy").shape == (40, 60)
    assert cv2.imread(str(out / "a_jpg_depth.png")).shape == (40, 60, 3)


def test_predict_refuses_names_that_still_collide(tmp_path):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for name in ("a.png", "a.jpg", "a_png.bmp"):  # a.png -> a_png, the same name as a_png.bmp
        cv2.imwrite(str(imgs / name), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="a.png.*a_png.bmp|a_png.bmp.*a.png"):
        list(predict.iter_frames(imgs))


# --- nonsense config values: one line naming the key, nothing written ------------------------------------------------

BAD = [("train.lr", -1e-3), ("train.lr", 0.0), ("train.lr", float("nan")), ("train.batch_size", 0),
       ("train.batch_size", -1), ("train.epochs", 0), ("train.log_every", 0), ("train.ckpt_every", 0),
       ("train.max_steps", -1), ("train.max_minutes", -1.0), ("train.tau", -0.1), ("train.gamma", -0.1),
       ("train.alpha", 1.5), ("train.alpha", -0.1), ("train.num_workers", -1), ("data.height", 50),
       ("data.width", 0), ("data.height", -64), ("model.scale_dropout", 1.0), ("model.scale_dropout", -0.1)]


@pytest.mark.parametrize("key,value", BAD)
def test_train_refuses_a_bad_value_before_writing(tmp_path, key, value):
    cfg = resolve("full", overrides={**TINY, "train.out_dir": str(tmp_path / "run"), key: value})
    with pytest.raises(ValueError, match=rf"{key} = "):
        train(cfg, progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("setting", ["train.batch_size=0", "train.ckpt_every=0", "train.log_every=0",
                                     "train.lr=-1e-3", "train.epochs=0"])
def test_train_cli_bad_value_is_one_line_and_exit_2(tmp_path, capsys, setting):
    over = [f"{k}={v}" for k, v in TINY.items()] + [setting]
    assert train_main(["--preset", "full", "--out", str(tmp_path / "run"), "--set", *over]) == 2
    line = _one_error_line(capsys)
    key, value = setting.split("=")
    assert key in line and str(float(value) if "lr" in key else value) in line
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name", list_config_files())
def test_shipped_configs_pass_the_check(name):
    from mi_lib.config import check_config
    cfg = resolve(None, name)
    assert check_config(cfg) is cfg

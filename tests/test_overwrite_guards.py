"""Nothing is silently deleted, overwritten or trained wrong: the demo keeps folders it did not make, predict
never writes two inputs to one output, and nonsense config values are refused before anything is written."""
import cv2
import numpy as np
import pytest

from mi_lib.experiments import demo
from mi_lib.evaluate import predict
from mi_lib.config.loading import list_config_files, resolve
from mi_lib.train.loop import main as train_main, train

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
def ckpt(tiny_ckpt):
    return tiny_ckpt  # tests/conftest.py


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
    from mi_lib.config.checks import check_config
    cfg = resolve(None, name)
    assert check_config(cfg) is cfg


# --- one run per out_dir, a log that matches the run, no silently ignored settings on resume -------------------------

def _run_cfg(tmp_path, name="run", **kw):
    return resolve("full", overrides={**TINY, "train.out_dir": str(tmp_path / name), **kw})


def _dead_pid() -> int:
    """A pid that no process on this host has (the highest pids are almost never in use)."""
    import os
    for pid in range(2 ** 22 - 1, 2 ** 22 - 1000, -1):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            continue
    pytest.skip("no free pid found")


def test_train_refuses_an_out_dir_locked_by_a_live_run(tmp_path):
    import os
    import socket
    run = tmp_path / "run"
    run.mkdir()
    (run / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")  # this test's process: alive
    with pytest.raises(ValueError, match=rf"pid {os.getpid()}"):
        train(_run_cfg(tmp_path), progress=False)
    assert sorted(p.name for p in run.iterdir()) == [".lock"]  # nothing written, the live run's lock kept
    assert (run / ".lock").read_text().split()[0] == str(os.getpid())


def test_train_cli_locked_out_dir_is_one_line_and_exit_2(tmp_path, capsys):
    import os
    import socket
    run = tmp_path / "run"
    run.mkdir()
    (run / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")
    assert train_main(["--preset", "full", "--out", str(run), "--set",
                       *[f"{k}={v}" for k, v in TINY.items()]]) == 2
    assert str(os.getpid()) in _one_error_line(capsys)


def test_train_takes_over_a_stale_lock_and_removes_its_own(tmp_path, capsys):
    import socket
    run = tmp_path / "run"
    run.mkdir()
    pid = _dead_pid()
    (run / ".lock").write_text(f"{pid} {socket.gethostname()}\n")
    out = train(_run_cfg(tmp_path), progress=False)
    assert out["step"] == 2 and (run / "last.pt").is_file()
    err = [ln for ln in capsys.readouterr().err.splitlines() if "stale" in ln]
    assert len(err) == 1 and str(pid) in err[0]
    assert not (run / ".lock").exists()


def test_no_lock_remains_after_a_run_or_an_error(tmp_path, monkeypatch):
    train(_run_cfg(tmp_path), progress=False)
    assert not (tmp_path / "run" / ".lock").exists()
    import mi_lib.train.run as TR

    def boom(*a, **k):
        raise ValueError("test: data build failed")
    monkeypatch.setattr(TR, "make_dataset", boom)
    with pytest.raises(ValueError, match="test: data build failed"):
        train(_run_cfg(tmp_path, "b"), progress=False)
    assert not (tmp_path / "b" / ".lock").exists()


def test_no_resume_starts_a_new_log(tmp_path):
    from mi_lib.train.log import read_log
    train(_run_cfg(tmp_path, **{"train.max_steps": 3}), progress=False)
    train(_run_cfg(tmp_path, **{"train.max_steps": 2}), resume=False, progress=False)
    assert [r["step"] for r in read_log(tmp_path / "run" / "log.csv")] == [1, 2]


def test_resume_from_an_older_checkpoint_logs_each_step_once(tmp_path):
    """SIGKILL after step 4 was logged but before last.pt was saved: the resume replays 3 and 4, logged once."""
    import shutil
    from mi_lib.train.log import read_log
    run = tmp_path / "run"
    train(_run_cfg(tmp_path, **{"train.max_steps": 2}), progress=False)
    shutil.copy(run / "last.pt", tmp_path / "step2.pt")
    train(_run_cfg(tmp_path, **{"train.max_steps": 4}), progress=False)
    shutil.copy(tmp_path / "step2.pt", run / "last.pt")  # the kill: the log is ahead of the checkpoint
    train(_run_cfg(tmp_path, **{"train.max_steps": 4}), progress=False)
    assert [r["step"] for r in read_log(run / "log.csv")] == [1, 2, 3, 4]


def test_first_logged_row_after_a_resume_averages_only_the_steps_run(tmp_path):
    from mi_lib.train.log import read_log
    train(_run_cfg(tmp_path, "a", **{"train.max_steps": 4}), progress=False)  # log_every=1: each step's loss
    one = {r["step"]: r["loss"] for r in read_log(tmp_path / "a" / "log.csv")}
    train(_run_cfg(tmp_path, "b", **{"train.max_steps": 3, "train.log_every": 2}), progress=False)
    train(_run_cfg(tmp_path, "b", **{"train.max_steps": 4, "train.log_every": 2}), progress=False)
    rows = {r["step"]: r["loss"] for r in read_log(tmp_path / "b" / "log.csv")}
    assert sorted(rows) == [2, 3, 4]
    assert rows[4] == pytest.approx(one[4], rel=1e-5)  # step 4 alone, not (step 4) / 2


def test_resume_refuses_a_changed_setting_before_writing(tmp_path, capsys):
    run = tmp_path / "run"
    train(_run_cfg(tmp_path, **{"train.lr": 1e-4}), progress=False)
    before = (run / "config.yaml").read_text()
    with pytest.raises(ValueError, match=r"train\.lr.*0\.0001.*0\.001.*--no-resume"):
        train(_run_cfg(tmp_path, **{"train.lr": 1e-3, "train.max_steps": 3}), progress=False)
    assert (run / "config.yaml").read_text() == before
    over = [f"{k}={v}" for k, v in {**TINY, "train.lr": 1e-3, "model.width": 16}.items()]
    assert train_main(["--preset", "full", "--out", str(run), "--set", *over]) == 2
    line = _one_error_line(capsys)
    assert "train.lr" in line and "model.width" in line and "8" in line and "16" in line
    assert not (run / ".lock").exists()


def test_resume_may_extend_the_budget(tmp_path):
    train(_run_cfg(tmp_path), progress=False)
    out = train(_run_cfg(tmp_path, **{"train.max_steps": 3, "train.log_every": 2, "train.ckpt_every": 500,
                                      "train.threads": 2, "train.max_minutes": 5.0}), progress=False)
    assert out["step"] == 3

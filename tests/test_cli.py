"""The verbs' CLIs: predict, evaluate, bench pieces, checkpoints; user errors give one line and a non-zero exit."""
import json

import cv2
import numpy as np
import pytest
import torch

from mi_lib.cli import parse_seeds
from mi_lib.evaluate import protocols as evaluate, predict
from mi_lib.checkpoint import (CheckpointError, build_model, export_checkpoint, load_model, save_checkpoint,
                               shipped_checkpoint)
from mi_lib.config.loading import resolve

TINY = {"model.width": 8, "data.height": 64, "data.width": 64, "data.num_scenes": 1, "data.frames_per_scene": 5,
        "data.val_scenes": 1}


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    cfg = resolve("full", overrides=TINY)
    torch.manual_seed(0)
    save_checkpoint(d / "last.pt", build_model(cfg), cfg, step=3)
    return d / "last.pt"


def _err(capsys):
    err = capsys.readouterr().err
    lines = [l for l in err.replace("\r", "\n").splitlines() if l.startswith("error:")]
    assert "Traceback" not in err and len(lines) == 1, err  # one clear line (beside any progress bar)
    return lines[0]


def test_predict_image_folder_and_video(ckpt, tmp_path):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    rng = np.random.default_rng(0)
    for i in range(2):
        cv2.imwrite(str(imgs / f"f{i}.png"), (rng.random((50, 70, 3)) * 255).astype(np.uint8))
    assert predict.main([str(imgs), "--checkpoint", str(ckpt), "--out", str(tmp_path / "out")]) == 0
    d = np.load(tmp_path / "out" / "f0_depth.npy")
    assert d.shape == (50, 70) and np.isfinite(d).all() and (d > 0).all()
    assert cv2.imread(str(tmp_path / "out" / "f1_depth.png")).shape == (50, 70, 3)
    video = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (64, 48))
    for i in range(3):
        w.write((rng.random((48, 64, 3)) * 255).astype(np.uint8))
    w.release()
    assert predict.main([str(video), "--checkpoint", str(ckpt), "--out", str(tmp_path / "v")]) == 0
    assert len(list((tmp_path / "v").glob("clip_*_depth.npy"))) == 3


def test_predict_user_errors(ckpt, tmp_path, capsys):
    assert predict.main([str(tmp_path / "missing.png"), "--checkpoint", str(ckpt)]) == 2
    assert "not found" in _err(capsys)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    assert predict.main([str(bad), "--checkpoint", str(ckpt), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read image" in _err(capsys)
    empty = tmp_path / "empty.avi"
    empty.write_bytes(b"")
    assert predict.main([str(empty), "--checkpoint", str(ckpt), "--out", str(tmp_path / "o")]) == 2
    assert "no readable frames" in _err(capsys)
    cv2.imwrite(str(tmp_path / "ok.png"), np.zeros((40, 40, 3), np.uint8))
    assert predict.main([str(tmp_path / "ok.png"), "--checkpoint", str(ckpt), "--height", "50"]) == 2
    assert "multiple of 32" in _err(capsys)
    assert predict.main([str(tmp_path / "ok.png"), "--checkpoint", str(tmp_path / "nope.pt")]) == 2
    assert "checkpoint not found" in _err(capsys)


def test_incompatible_checkpoint_names_the_differing_keys(ckpt):
    with pytest.raises(CheckpointError, match=r"unexpected \d+ keys: pose_net.residual_decoders"):
        load_model(ckpt, config=resolve("monodepth2", overrides=TINY))
    with pytest.raises(CheckpointError, match="shape-mismatched"):
        load_model(ckpt, config=resolve("full", overrides={**TINY, "model.width": 16}))


def test_export_is_small_and_loads(ckpt, tmp_path):
    p = export_checkpoint(ckpt, tmp_path / "exp", command="python -m mi_lib.train ...")
    m, cfg = load_model(p)
    m0, _ = load_model(ckpt)
    x = torch.rand(1, 3, 64, 64)
    assert torch.allclose(m.predict_depth(x), m0.predict_depth(x), rtol=2e-2)  # float16 storage
    assert next(m.parameters()).dtype == torch.float32
    assert (tmp_path / "exp" / "command.txt").read_text().startswith("python -m mi_lib.train")
    with pytest.raises(FileNotFoundError, match="no shipped checkpoint 'nope'"):
        shipped_checkpoint("nope")


def test_evaluate_cli_writes_metrics_json_with_reference(ckpt, tmp_path, capsys):
    out = tmp_path / "eval"
    assert evaluate.main(["--checkpoint", str(ckpt), "--max-samples", "2", "--out", str(out), "--figures", "1"]) == 0
    text = capsys.readouterr().out
    assert "AbsRel" in text and "constant_depth" in text
    m = json.loads((out / "metrics.json").read_text())
    assert {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"} <= set(m["constant_depth"])
    assert (out / "figures" / "sample_000.png").is_file()
    assert evaluate.main(["--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "checkpoint not found" in _err(capsys)


def test_format_table_columns_in_paper_order():
    t = evaluate.format_table({"a": {"abs_rel": 0.1, "sq_rel": 0.2, "rmse": 0.3, "rmse_log": 0.4, "a1": 0.9,
                                     "a2": 0.95, "a3": 0.99}})
    head = t.splitlines()[0].split()
    assert head == ["AbsRel", "SqRel", "RMS", "RMSlog", "d1", "d2", "d3"]


def test_parse_seeds_reads_distinct_integers_and_refuses_the_rest():
    assert parse_seeds("0,1,2") == [0, 1, 2] and parse_seeds(" 3 ,") == [3]
    for bad in ("", "0,0", "a,1", "1.5"):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)

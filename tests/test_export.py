"""ONNX export (:mod:`mi_lib.evaluate.export`, issue 32): the exported depth graph under onnxruntime against
``model.predict_depth`` in PyTorch on the embedded TUM clip's real frames, for a shipped model with a scale network
(``full``) and one without (``monodepth2``); the command line and its user errors."""
import cv2
import numpy as np
import pytest
import torch

from mi_lib.checkpoint import load_pretrained
from mi_lib.data.samples import embedded_clip
from mi_lib.evaluate import export, predict

onnxruntime = pytest.importorskip("onnxruntime", reason='onnxruntime is absent (the optional extra: pip install -e ".[onnx]")')
pytest.importorskip("onnx", reason='onnx is absent (the optional extra: pip install -e ".[onnx]")')

#: max |depth_onnx - depth_torch| in metres over the clip's 16 frames, measured at the training size (64x96, CPU,
#: onnxruntime 1.32): full 1.3e-5, monodepth2 2.9e-5 (median depth 2.0 and 5.1 m); about 2x that, under issue 32's 1e-4
ATOL = {"full": 3e-5, "monodepth2": 6e-5}
RTOL_MAX = 2e-5  # max relative difference measured: 5.3e-6 (both models)


def _clip_batch(height: int, width: int) -> np.ndarray:
    files = sorted((embedded_clip() / "rgb").glob("*.png"))
    rgb = [cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in files]
    x = [cv2.resize(im, (width, height), interpolation=cv2.INTER_AREA) for im in rgb]
    return (np.stack(x).astype(np.float32) / 255.0).transpose(0, 3, 1, 2).copy()


@pytest.mark.parametrize("name,has_scale", [("full", True), ("monodepth2", False)])
def test_onnx_depth_matches_pytorch_on_the_real_clip(name, has_scale, tmp_path):
    model, cfg = load_pretrained(name)
    assert (model.scale_net is not None) == has_scale
    h, w = cfg.data.height, cfg.data.width
    path = export.export_onnx(model, tmp_path / "m.onnx", h, w)
    ort = export.OnnxDepth(path)
    assert (ort.height, ort.width) == (h, w)
    x = _clip_batch(h, w)  # 16 frames in one batch: the batch axis is dynamic
    want = model.predict_depth(torch.from_numpy(x)).numpy()
    got = ort(x)
    assert got.shape == want.shape == (16, 1, h, w)
    diff = np.abs(got - want)
    assert diff.max() <= ATOL[name], f"max abs depth difference {diff.max():.2e} m"
    assert (diff / want).max() <= RTOL_MAX
    assert np.allclose(ort(x[:1]), want[:1], atol=ATOL[name], rtol=0)  # one frame alone, too


def test_export_command_at_a_chosen_size(tmp_path, capsys):
    out = tmp_path / "md2.onnx"
    assert export.main(["monodepth2", "--onnx", str(out), "--height", "96", "--width", "128"]) == 0
    assert "96x128" in capsys.readouterr().out
    ort = export.OnnxDepth(out)
    assert (ort.height, ort.width) == (96, 128)
    d = ort(_clip_batch(96, 128)[:2])
    assert d.shape == (2, 1, 96, 128) and np.isfinite(d).all() and (d > 0).all()


def test_export_user_errors_are_one_line(tmp_path, capsys):
    assert export.main(["no_such_model", "--onnx", str(tmp_path / "a.onnx")]) == 2
    assert export.main([str(tmp_path / "missing.pt"), "--onnx", str(tmp_path / "a.onnx")]) == 2
    assert export.main(["full", "--onnx", str(tmp_path / "a.onnx"), "--height", "50"]) == 2
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("error:")]
    assert len(err) == 3 and "no_such_model" in err[0] and "missing.pt" in err[1] and "multiple of 32" in err[2]
    assert not (tmp_path / "a.onnx").exists()
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx file")
    with pytest.raises(ValueError, match="cannot load ONNX model"):
        export.OnnxDepth(bad)


def test_predict_with_the_onnxruntime_backend_gives_the_torch_depth_maps(tmp_path, capsys):
    onnx_file = tmp_path / "full.onnx"
    assert export.main(["full", "--onnx", str(onnx_file)]) == 0
    frames = embedded_clip() / "rgb"
    assert predict.main([str(frames), "--out", str(tmp_path / "t"), "--shipped", "full"]) == 0
    assert predict.main([str(frames), "--out", str(tmp_path / "o"), "--backend", "onnxruntime",
                         "--onnx", str(onnx_file)]) == 0
    maps = sorted((tmp_path / "t").glob("*_depth.npy"))
    assert len(maps) == 16
    for m in maps:  # resized back to 320x240 bilinearly: differences no larger than the network's
        assert np.abs(np.load(m) - np.load(tmp_path / "o" / m.name)).max() <= ATOL["full"]
    capsys.readouterr()
    assert predict.main([str(frames), "--out", str(tmp_path / "x"), "--backend", "onnxruntime"]) == 2
    assert predict.main([str(frames), "--out", str(tmp_path / "x"), "--onnx", str(onnx_file)]) == 2
    assert predict.main([str(frames), "--out", str(tmp_path / "x"), "--backend", "onnxruntime",
                         "--onnx", str(onnx_file), "--height", "96"]) == 2
    err = [l for l in capsys.readouterr().err.splitlines() if l.startswith("error:")]
    assert len(err) == 3 and "needs --onnx" in err[0] and "only with --backend" in err[1] and "64x96" in err[2]

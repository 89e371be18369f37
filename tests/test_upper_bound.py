"""The GT-depth supervised reference: the scale-invariant log loss against known answers, and the CLI."""
import json
import math

import pytest
import torch

from mi_lib.evaluate.diagnose import layout_prior
from mi_lib.experiments.upper_bound import main, silog_loss


def _gt():
    torch.manual_seed(0)
    return torch.rand(2, 1, 5, 6, dtype=torch.float64) * 4 + 0.5


def test_silog_known_answers():
    gt = _gt()
    valid = torch.ones_like(gt, dtype=torch.bool)
    assert silog_loss(3.0 * gt, gt, valid, lam=1.0) < 1e-5  # a scaled prediction is free at lam = 1
    # at lam = 0.85: sqrt(log(k)^2 (1 - 0.85)) for a uniform factor k
    assert silog_loss(2.0 * gt, gt, valid).item() == pytest.approx(math.log(2.0) * math.sqrt(0.15), rel=1e-6)
    assert silog_loss(2.0 * gt, gt, valid, lam=0.0).item() == pytest.approx(math.log(2.0), rel=1e-6)


def test_silog_ignores_invalid_pixels_and_averages_images():
    gt = _gt()
    pred = gt.clone()
    pred[0, 0, 0, 0] = 1e3  # a wild value on a pixel without GT
    valid = torch.ones_like(gt, dtype=torch.bool)
    valid[0, 0, 0, 0] = False
    assert silog_loss(pred, gt, valid, lam=0.0).item() == pytest.approx(0.0, abs=1e-5)
    pred = gt.clone()
    pred[1] *= math.e  # image 1 off by log error 1, image 0 exact: batch mean 0.5
    assert silog_loss(pred, gt, torch.ones_like(valid), lam=0.0).item() == pytest.approx(0.5, rel=1e-6)


def test_silog_gradcheck_float64():
    gt = _gt()
    pred = (gt * torch.rand_like(gt).add(0.5)).requires_grad_(True)
    valid = torch.rand_like(gt) > 0.2
    assert torch.autograd.gradcheck(lambda p: silog_loss(p, gt, valid), (pred,))


def test_silog_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="silog_loss"):
        silog_loss(torch.ones(1, 1, 4, 4), torch.ones(1, 1, 4, 5), torch.ones(1, 1, 4, 4, dtype=torch.bool))


def test_cli_trains_evaluates_and_writes_metrics(tmp_path, capsys):
    rc = main(["--steps", "2", "--out", str(tmp_path), "--eval-samples", "4", "--set", "data.num_scenes=2",
               "data.frames_per_scene=6", "data.val_scenes=1", "data.height=64", "data.width=64", "model.width=8",
               "train.threads=1"])
    assert rc == 0
    rows = json.loads((tmp_path / "metrics.json").read_text())
    assert set(rows) == {"supervised full,tiny", "layout_prior", "constant_depth"}
    assert {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"} <= set(rows["constant_depth"])
    assert "GT-depth supervised reference, 2 steps" in capsys.readouterr().out


def test_cli_user_errors_exit_nonzero(capsys):
    assert main(["--config", "no_such_config", "--steps", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Traceback" not in err


def test_layout_prior_recovers_a_shared_layout():
    """Images that share one layout at different scales: the prior is that layout over its median, whatever the
    scales; pixels outside the caps are left out; it predicts the same map for every image, at the images' size."""
    rows = torch.linspace(1.0, 3.0, 8)[:, None].expand(8, 6)  # (H, W) depth grows down the rows
    data = [{"depth_gt": (k * rows)[None].clone()} for k in (0.5, 1.0, 4.0)]
    data[1]["depth_gt"][0, 0, 0] = 50.0  # beyond the cap: ignored (one at each end keeps the median)
    data[1]["depth_gt"][0, -1, -1] = 0.0  # no GT: ignored
    prior = layout_prior(data, 0.1, 20.0)
    expect = rows / rows.median()
    assert torch.allclose(prior.rel_depth[0, 0], expect, atol=1e-5)
    out = prior.predict_depth(torch.zeros(2, 3, 16, 12, dtype=torch.float64))
    assert out.shape == (2, 1, 16, 12) and out.dtype == torch.float64
    assert torch.allclose(out[0], out[1]) and out[0, 0, -1].mean() > out[0, 0, 0].mean()
    with pytest.raises(ValueError, match="no valid"):
        layout_prior([{"depth_gt": torch.zeros(1, 4, 4)}])

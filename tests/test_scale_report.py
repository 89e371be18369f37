"""Depth-factorization diagnostics (mi_lib.experiments.scale_report) and the switches that keep the scale network learnable
(``model.recipe.scale_fc_act``, ``model.recipe.rel_normalize``, the heads' ``init_scale``), against known answers."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mi_lib.config.loading import resolve
from mi_lib.model import MonoIndoor
from mi_lib.networks.scale_heads import DirectScaleHead, ProbabilisticScaleHead
from mi_lib.evaluate.diagnose import scale_vs_room, spearman
from mi_lib.experiments.scale_report import format_scale_report, head_health


def _model(**over):
    torch.manual_seed(0)
    recipe = {"scale_fc_act", "rel_normalize", "init_depth"}  # the CPU recipe's switches, in model.recipe
    keys = {k: f"model.recipe.{k}" if k in recipe else f"model.{k}" for k in over}
    cfg = resolve("full,tiny", None, {"data.height": 64, "data.width": 96, **{keys[k]: v for k, v in over.items()}})
    return MonoIndoor(cfg.model)


def _images(n=4):
    g = torch.Generator().manual_seed(1)
    return torch.rand(n, 3, 64, 96, generator=g)


def test_spearman_known_answers():
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert spearman([1, 2, 3, 4, 5], [1, 3, 2, 5, 4]) == pytest.approx(1 - 6 * 4 / (5 * 24))  # 1 - 6 sum d^2 / n(n^2-1)
    assert math.isnan(spearman([2, 2, 2], [1, 2, 3])) and math.isnan(spearman([1], [1]))


def _kill_fc1(model):
    fc1 = model.scale_net.fc[0]
    with torch.no_grad():
        fc1.weight.zero_()
        fc1.bias.fill_(-10.0)  # every unit off for every image: the failure of the first shipped `full`


def test_head_health_flags_a_dead_relu_stack_and_leaky_survives():
    imgs = _images()
    healthy = head_health(_model(scale_dropout=0.0), imgs)
    assert healthy["active_fc1"] > 0.2 and healthy["grad_fc1"] > 0 and healthy["grad_fc2"] > 0
    dead = _model(scale_dropout=0.0)
    _kill_fc1(dead)
    h = head_health(dead, imgs)
    assert h["active_fc1"] == 0.0 and h["grad_fc1"] == 0.0 and h["grad_fc2"] == 0.0
    leaky = _model(scale_dropout=0.0, scale_fc_act="leaky")
    _kill_fc1(leaky)
    h = head_health(leaky, imgs)
    assert h["active_fc1"] == 0.0 and h["grad_fc1"] > 1e-6  # off, but still passing gradient: it can come back


def test_head_health_flags_a_saturated_softmax():
    m = _model(scale_dropout=0.0, scale_fc_act="leaky")
    with torch.no_grad():
        m.scale_net.head.fc.bias.zero_()
        m.scale_net.head.fc.bias[5] = 60.0  # one-hot on the 5 m bin: S = 5.000 for every image
    h = head_health(m, _images())
    assert h["max_prob"] > 0.999 and torch.allclose(h["S"], torch.full((4,), 5.0), atol=1e-3)
    assert h["grad_head"] < 1e-12 and h["grad_fc1"] < 1e-12
    fresh = head_health(_model(scale_dropout=0.0, scale_fc_act="leaky"), _images())
    assert fresh["max_prob"] < 0.2 and fresh["grad_head"] > 1e-3


def test_init_scale_of_both_heads():
    p = ProbabilisticScaleHead(8)
    s0 = p.init_scale(2.5)
    S, probs = (t.detach() for t in p(torch.zeros(3, 8)))
    assert S[:, 0].tolist() == pytest.approx([s0] * 3) and abs(s0 - 2.5) < 1e-4 and float(probs.max()) < 0.3
    d = DirectScaleHead(8)
    assert d.init_scale(2.5) == pytest.approx(2.5, abs=1e-5)
    assert float(d(torch.zeros(1, 8))[0].detach()) == pytest.approx(2.5, abs=1e-5)


def test_rel_normalize_makes_S_the_geometric_mean_depth():
    """Known answer: with rel_normalize, exp(mean log depth) == S for every image and every scale, and the
    decoder cannot change it; without it, it is some fraction of S that the decoder sets."""
    imgs = _images(3)
    m = _model(rel_normalize=True).eval()
    with torch.no_grad():
        out = m.depth_forward(imgs)
        for s in m.scales:
            gm = out[("depth", 0, s)].log().mean(dim=(1, 2, 3)).exp()
            assert torch.allclose(gm, out["scale"][:, 0], rtol=1e-4)
        dec = m.depth_decoder.conv(("dispconv", 0)).conv
        dec.bias += 3.0  # a decoder that tries to move every depth: the scale stays S
        out2 = m.depth_forward(imgs)
        assert torch.allclose(out2[("depth", 0, 0)].log().mean(dim=(1, 2, 3)).exp(), out2["scale"][:, 0], rtol=1e-4)
    plain = _model(rel_normalize=False).eval()
    with torch.no_grad():
        o = plain.depth_forward(imgs)
        ratio = o[("depth", 0, 0)].log().mean(dim=(1, 2, 3)).exp() / o["scale"][:, 0]
    assert float(ratio.max()) < 0.5  # r in [rel_min, 1]: the decoder, not S, sets the level


def test_rel_normalize_init_depth_starts_S_there():
    m = _model(rel_normalize=True, init_depth=2.5, scale_dropout=0.0).eval()
    with torch.no_grad():
        out = m.depth_forward(_images(2))
    gm = out[("depth", 0, 0)].log().mean(dim=(1, 2, 3)).exp()
    assert torch.allclose(gm, torch.full_like(gm, 2.5), rtol=0.15)


def test_scale_fc_act_validated():
    with pytest.raises(ValueError, match="fc_act must be one of"):
        _model(scale_fc_act="tanh")


def test_scale_vs_room_on_a_known_dataset():
    """A stand-in model whose S is exactly the GT median: Spearman 1, consistency ~0, and one global scale is as
    good as per-image medians; a constant-S model has nan Spearman and a large spread."""
    gts = [torch.full((1, 8, 8), d) * torch.linspace(0.8, 1.2, 8).view(1, 1, 8) for d in (1.0, 2.0, 4.0, 6.0)]
    ds = [{("color", 0, 0): torch.full((3, 8, 8), float(d.median())), "depth_gt": d} for d in gts]

    class Oracle(torch.nn.Module):
        def __init__(self, follow):
            super().__init__()
            self.follow = follow

        def depth_forward(self, img):
            S = img[:, :1, 0, 0] if self.follow else torch.full((img.shape[0], 1), 3.0)  # (b, 1)
            shape = torch.linspace(0.8, 1.2, 8).view(1, 1, 1, 8).expand(img.shape[0], 1, 8, 8)
            return {"scale": S, ("depth", 0, 0): S.view(-1, 1, 1, 1) * shape}

    r = scale_vs_room(Oracle(True), ds, progress=False)
    assert r["spearman"] == pytest.approx(1.0) and r["span"] == pytest.approx(6.0, rel=0.05)
    assert r["consistency"] < 1e-3 and r["global"]["abs_rel"] == pytest.approx(r["per_image"]["abs_rel"], abs=1e-4)
    c = scale_vs_room(Oracle(False), ds, progress=False)
    assert math.isnan(c["spearman"]) and c["consistency"] > 0.5 and c["global"]["abs_rel"] > 0.3
    assert c["per_image"]["abs_rel"] == pytest.approx(r["per_image"]["abs_rel"], abs=1e-4)  # medians erase S
    text = format_scale_report(r, None, "oracle")
    assert "Spearman(S, GT median) +1.00" in text and "one global scale" in text
    np.testing.assert_allclose(r["gt_median"], [float(d.median()) for d in gts], rtol=1e-6)

"""``evaluate --scaling median|none|global`` (issues 32 and 34): the depth as predicted, one global scale, or the
paper's per-image median scaling, on known answers."""
from __future__ import annotations

import json

import pytest
import torch

from mi_lib.evaluate.protocols import Protocol, SCALINGS, evaluate_scaled


class TwiceTheTruth(torch.nn.Module):
    """predict_depth = 2 x the GT, read back from the image (the image holds GT / 10 in every channel)."""

    def predict_depth(self, images: torch.Tensor) -> torch.Tensor:
        return 2.0 * 10.0 * images[:, :1]


def _samples():
    out = []
    for d in (1.0, 3.0):  # two flat rooms, 1 m and 3 m away
        gt = torch.full((1, 8, 8), d)
        out.append({("color", 0, 0): (gt / 10.0).expand(3, -1, -1).clone(), "depth_gt": gt})
    return out


@pytest.mark.parametrize("scaling, abs_rel, scale", [("median", 0.0, None), ("none", 1.0, 1.0), ("global", 0.0, 0.5)])
def test_each_scaling_gives_its_known_abs_rel(scaling, abs_rel, scale):
    res = evaluate_scaled(TwiceTheTruth(), _samples(), Protocol(0.1, 10.0), scaling, progress=False)
    assert res["model"]["abs_rel"] == pytest.approx(abs_rel, abs=1e-6) and res["scale"] == scale
    if scaling != "median":
        assert res["model_median"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)
        # the constant at the split's median GT depth (2 m), unscaled: (|2 - 1| / 1 + |2 - 3| / 3) / 2
        assert res["constant_depth"]["abs_rel"] == pytest.approx((1.0 + 1.0 / 3.0) / 2.0, rel=1e-6)
    else:
        assert res["constant_depth"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)  # a flat room: median scaled


def test_an_unknown_scaling_is_refused():
    with pytest.raises(ValueError, match="scaling must be one of"):
        evaluate_scaled(TwiceTheTruth(), _samples(), Protocol(0.1, 10.0), "per-pixel", progress=False)
    assert SCALINGS == ("median", "none", "global")


def test_the_cli_records_the_scaling_in_metrics_json(tmp_path):
    from mi_lib.checkpoint import shipped_checkpoint
    from mi_lib.evaluate.protocols import main
    rc = main(["--checkpoint", str(shipped_checkpoint("full")), "--max-samples", "4", "--figures", "0",
               "--scaling", "none", "--out", str(tmp_path / "ev")])
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert rc == 0 and m["scaling"] == "none" and m["scale"] == 1.0
    assert m["full,tiny"]["abs_rel"] > m["full,tiny (median-scaled)"]["abs_rel"] > 0  # the scale costs something

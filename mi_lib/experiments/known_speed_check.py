"""Is the depth metric on the synthetic world once the camera's speed is known? (issue 32's done-when check)

One known number fixes the shared scale of self-supervised depth and translation (Eq. 4; PackNet-SfM's velocity
supervision): the factor is ``speed`` / the mean predicted ``||t||`` per frame over test sequences
(:func:`mi_lib.evaluate.protocols.synthetic_pose_sequences`, pairs (j, j + 1)); a model trained with
``train.known_speed`` (or a geometric initial pose at the known speed, ``model.recipe.pose_init = geometry``) should
need a factor of about 1. Printed per model, on the test split: AbsRel with no median scaling (as predicted, and x the
speed factor), under one factor from the GT (the median of the per-image ratios: what is left is the per-image
scale), the paper's per-image median-scaled AbsRel, and a constant depth at the split's mean GT depth
(unscaled). Issue 32 asks: no scaling <= 1.3 x median-scaled and <= 0.8 x that constant.

``python -m mi_lib.experiments.known_speed_check CKPT_OR_SHIPPED [...] --speed 0.09 [--eval-samples 152]``
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from mi_lib.checkpoint import load_model
from mi_lib.cli import user_errors, description
from mi_lib.data.io import write_text
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.export import resolve_checkpoint
from mi_lib.evaluate.protocols import evaluate_depth_model, protocol_for, synthetic_pose_sequences

__all__ = ["speed_factor", "metric_rows", "main"]


@torch.no_grad()
def speed_factor(model, cfg, speed: float, scenes: int = 4, frames: int = 12) -> dict:
    """{"factor": speed / mean predicted ||t|| per frame, "pred_m", "gt_m"} over ``scenes`` test sequences of
    ``frames`` frames (pairs (j, j + 1)). A geometric initial pose (pose_init = geometry) has the known speed
    built in: factor 1, not measured (its pose network needs the dataset's geometric table)."""
    if getattr(cfg.model.recipe, "pose_init", "posenet") == "geometry":
        return {"factor": 1.0, "pred_m": None, "gt_m": None, "note": "geometric initial pose at the known speed"}
    pred, gt = [], []
    for seq in synthetic_pose_sequences(cfg, scenes, frames):
        for s in seq:
            b = {k: v[None] for k, v in s.items() if isinstance(v, torch.Tensor)}
            d = model.depth_forward(b[("color", 0, 0)])[("depth", 0, 0)]
            T = model.pose_net(b[("color", 0, 0)], b[("color", 1, 0)], torch.tensor([True]), d, b[("K", 0)],
                               b[("inv_K", 0)])["T"]
            pred.append(float(T[0, :3, 3].norm())), gt.append(float(b[("T_gt", 1)][0, :3, 3].norm()))
    return {"factor": float(speed) / float(np.mean(pred)), "pred_m": float(np.mean(pred)), "gt_m": float(np.mean(gt))}


def metric_rows(model, cfg, speed: float, eval_samples: int = 152) -> dict:
    """AbsRel of one model on the test split: median-scaled, no scaling, x the speed factor, and the constant at
    the split's mean GT depth; with the two ratios issue 32 asks about."""
    protocol = protocol_for(cfg.data.name)
    ds = make_dataset(cfg, "test", depth=True, protocol=protocol)
    n = min(eval_samples, len(ds))
    gts = [ds[i]["depth_gt"] for i in range(n)]
    mean_gt = float(torch.cat([g[(g > protocol.min_depth) & (g < protocol.max_depth)] for g in gts]).mean())
    kw = {"max_samples": n, "progress": False}
    med = evaluate_depth_model(model, ds, protocol, **kw)
    raw = evaluate_depth_model(model, ds, protocol, scale=1.0, constant=mean_gt, **kw)
    sf = speed_factor(model, cfg, speed)
    spd = evaluate_depth_model(model, ds, protocol, scale=sf["factor"], constant=mean_gt, **kw)
    g = float(np.median(med["ratios"]))  # one factor from the GT (evaluate --scaling global): the per-image part left
    glob = evaluate_depth_model(model, ds, protocol, scale=g, constant=mean_gt, **kw)
    out = {"n": n, "mean_gt_m": mean_gt, "speed": sf, "median_scaled": med["model"]["abs_rel"],
           "none": raw["model"]["abs_rel"], "speed_scaled": spd["model"]["abs_rel"],
           "constant_at_mean": raw["constant_depth"]["abs_rel"],
           "global_median_ratio": g, "global_scaled": glob["model"]["abs_rel"]}
    best = out["speed_scaled"]
    out["vs_median_scaled"], out["vs_constant"] = best / out["median_scaled"], best / out["constant_at_mean"]
    return out


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.known_speed_check", description=description(__doc__))
    p.add_argument("checkpoints", nargs="+", help="checkpoints or shipped names (full, ...)")
    p.add_argument("--speed", type=float, default=0.09, help="the camera's known speed, metres per kept frame")
    p.add_argument("--eval-samples", type=int, default=152)
    p.add_argument("--out", default=None, help="also write the rows as JSON here")
    a = p.parse_args(argv)
    if not (np.isfinite(a.speed) and a.speed > 0 and a.eval_samples > 0):
        raise ValueError("--speed must be a finite number > 0 and --eval-samples > 0")
    torch.set_num_threads(1)
    rows = {}
    for name in a.checkpoints:
        model, cfg = load_model(resolve_checkpoint(name))
        r = rows[name] = metric_rows(model, cfg, a.speed, a.eval_samples)
        print(f"{name}: n={r['n']} AbsRel median-scaled {r['median_scaled']:.3f} | no scaling {r['none']:.3f} | "
              f"x speed factor {r['speed']['factor']:.3f}: {r['speed_scaled']:.3f} | constant at the mean GT "
              f"{r['mean_gt_m']:.2f} m: {r['constant_at_mean']:.3f} | one GT factor x{r['global_median_ratio']:.3f}: "
              f"{r['global_scaled']:.3f} | ratios {r['vs_median_scaled']:.2f} x "
              f"median-scaled (<= 1.3), {r['vs_constant']:.2f} x constant (<= 0.8)")
    if a.out:
        write_text(a.out, json.dumps(rows, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

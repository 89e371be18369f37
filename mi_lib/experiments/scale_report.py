"""Does the scale network learn the room? Diagnostics of depth factorization (MonoIndoor Sec. 3.2, Eq. 9-11).

Depth factorization predicts depth = S x relative depth with a per-image global scale S (metres). Per-image median
scaling, the evaluation protocol of Sec. 4, divides every prediction by its own median ratio and so erases exactly
what S supplies; these functions measure it instead:

* :func:`scale_vs_room` - per test image: S, the GT median depth and the median-scaling ratio; the Spearman
  correlation of S with the GT median, the span max(S) / min(S), the **scale consistency** (std of the log
  median-scaling ratios: 0 when one number rescales every image) and the depth errors under **one dataset-level
  scale** (the median of the ratios) instead of per-image medians.
* :func:`head_health` - can the scale head still learn? On a batch of images: the fraction of FC units that are
  active (a ReLU unit off for every image passes no gradient), the largest bin probability (a one-hot softmax
  passes none), and the gradient norm of S with respect to FC1, FC2 and the head's weights.

CLI: ``python -m mi_lib.experiments.scale_report --checkpoint mi_lib/checkpoints/full/model.pt [--split test]`` prints both.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from mi_lib.cli import user_errors
from mi_lib.evaluate.metrics import average_errors, evaluate_depth

__all__ = ["spearman", "scale_vs_room", "head_health", "format_scale_report", "main"]


def spearman(a, b) -> float:
    """Spearman rank correlation of two 1-D sequences (average ranks for ties); nan for fewer than 2 values or a
    constant input."""
    from scipy.stats import spearmanr
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if len(a) < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


@torch.no_grad()
def scale_vs_room(model, dataset, min_depth: float = 0.1, max_depth: float = 20.0, max_samples: int = 0,
                  batch_size: int = 8, progress: bool = True, every: int = 1) -> dict:
    """S against the room on ``dataset`` (samples with ("color", 0, 0) and "depth_gt", metres), every ``every``-th
    item (up to ``max_samples`` of them, 0 = all).

    Returns {"S" (N,) metres or None without a scale net, "gt_median" (N,) metres, "ratios" (N,) per-image
    median-scaling ratios, "spearman" S vs GT median, "span" max(S)/min(S), "consistency" std(log ratios),
    "global_ratio" median of the ratios, "per_image" errors with per-image median scaling, "global" errors with
    the one global ratio, "n"}.
    """
    model = model.eval()
    idx = list(range(0, len(dataset), max(1, int(every))))
    idx = idx if max_samples <= 0 else idx[:max_samples]
    S, med, ratios, preds, gts = [], [], [], [], []
    for start in tqdm(range(0, len(idx), batch_size), desc="scale report", disable=not progress, leave=False):
        samples = [dataset[i] for i in idx[start:start + batch_size]]
        img = torch.stack([s[("color", 0, 0)] for s in samples])  # (b, 3, H, W)
        out = model.depth_forward(img)
        depth = out[("depth", 0, 0)]  # (b, 1, H, W) metres
        if "scale" in out:
            S.extend(out["scale"][:, 0].tolist())
        for s, p in zip(samples, depth):
            gt = s.get("depth_gt_full", s["depth_gt"])[0]  # (H0, W0)
            p = F.interpolate(p[None], gt.shape, mode="bilinear", align_corners=False)[0, 0]
            valid = (gt > min_depth) & (gt < max_depth)
            med.append(float(gt[valid].median()))
            ratios.append(evaluate_depth(gt, p, min_depth, max_depth, None, True)[1])
            preds.append(p), gts.append(gt)
    if not gts:
        raise ValueError("the dataset has no samples with ground-truth depth")
    ratios = np.asarray(ratios)
    g = float(np.median(ratios))
    per_image = average_errors([evaluate_depth(t, p, min_depth, max_depth, None, True)[0] for p, t in zip(preds, gts)])
    glob = average_errors([evaluate_depth(t, p * g, min_depth, max_depth, None, False)[0] for p, t in zip(preds, gts)])
    S = np.asarray(S) if S else None
    return {"S": S, "gt_median": np.asarray(med), "ratios": ratios, "n": len(gts),
            "spearman": spearman(S, med) if S is not None else float("nan"),
            "span": float(S.max() / max(S.min(), 1e-9)) if S is not None else float("nan"),
            "consistency": float(np.std(np.log(ratios))), "global_ratio": g, "per_image": per_image, "global": glob}


def _fc_layers(trunk):
    """(FC1, FC2) nn.Linear of a ScaleTrunk's FC stack, in order."""
    return [m for m in trunk.fc if isinstance(m, torch.nn.Linear)]


def head_health(model, images: torch.Tensor) -> dict:
    """Whether the scale network can still learn, on ``images`` (B, 3, H, W) in [0, 1] (B >= 2).

    In train mode without dropout noise (eval-mode dropout, so the numbers are repeatable), S.sum() is
    back-propagated. Returns {"active_fc1", "active_fc2": fraction of FC units positive for at least one image,
    "max_prob": the largest bin probability (None for the direct head), "grad_fc1", "grad_fc2", "grad_head":
    gradient norms of S.sum() w.r.t. those weights, "S" (B,) metres}. A dead FC stack gives active 0 and grad 0;
    a saturated softmax gives max_prob ~1 and grad ~0.
    """
    net = model.scale_net
    if net is None:
        raise ValueError("the model has no scale network (depth_factorization is off)")
    trunk = getattr(net, "regressor", net)
    was_training = model.training
    model.eval()  # BN running statistics and no dropout: a deterministic probe
    acts = []
    hooks = [m.register_forward_hook(lambda _m, _i, o: acts.append(o.detach()))
             for m in trunk.fc if isinstance(m, (torch.nn.ReLU, torch.nn.LeakyReLU, torch.nn.ELU))]
    model.zero_grad(set_to_none=True)
    try:
        feats = model.depth_encoder(images)
        out = net(feats if net.uses_shared_features else images)
        out["scale"].sum().backward()
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    fc1, fc2 = _fc_layers(trunk)
    gn = lambda p: float(p.grad.norm()) if p.grad is not None else 0.0  # noqa: E731
    probs = out.get("probs")
    res = {"active_fc1": float((acts[0] > 0).any(0).float().mean()), "active_fc2": float((acts[1] > 0).any(0).float().mean()),
           "max_prob": float(probs.detach().max()) if probs is not None else None,
           "grad_fc1": gn(fc1.weight), "grad_fc2": gn(fc2.weight), "grad_head": gn(trunk.head.fc.weight),
           "S": out["scale"].detach()[:, 0]}
    model.zero_grad(set_to_none=True)
    return res


def format_scale_report(rep: dict, health: dict | None = None, name: str = "model") -> str:
    """Text lines of :func:`scale_vs_room` (and :func:`head_health`) results."""
    lines = []
    if rep["S"] is not None:
        S = rep["S"]
        lines.append(f"{name}: S {S.min():.2f}-{S.max():.2f} m (span {rep['span']:.2f}x) over {rep['n']} images; "
                     f"GT median {rep['gt_median'].min():.2f}-{rep['gt_median'].max():.2f} m; "
                     f"Spearman(S, GT median) {rep['spearman']:+.2f}")
    else:
        lines.append(f"{name}: no scale network (depth_factorization off)")
    pi, gl = rep["per_image"], rep["global"]
    lines.append(f"  scale consistency std(log ratio) {rep['consistency']:.3f}; AbsRel per-image median "
                 f"{pi['abs_rel']:.3f}, one global scale (x{rep['global_ratio']:.2f}) {gl['abs_rel']:.3f}; "
                 f"d1 {pi['a1']:.3f} / {gl['a1']:.3f}")
    if health is not None:
        mp = "-" if health["max_prob"] is None else f"{health['max_prob']:.3f}"
        lines.append(f"  head health: active FC1 {health['active_fc1']:.2f}, FC2 {health['active_fc2']:.2f}, max "
                     f"bin prob {mp}, |dS/dW| FC1 {health['grad_fc1']:.1e}, FC2 {health['grad_fc2']:.1e}, head "
                     f"{health['grad_head']:.1e}")
    return "\n".join(lines)


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.scale_report", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--max-samples", type=int, default=0)
    p.add_argument("--every", type=int, default=1, help="every K-th item of the split (all rooms, fewer images)")
    a = p.parse_args(argv)
    from mi_lib.checkpoint import load_model
    from mi_lib.config.loading import unaugmented
    from mi_lib.data.loader import make_dataset
    from mi_lib.evaluate.protocols import protocol_for
    model, cfg = load_model(a.checkpoint)
    cfg = unaugmented(cfg)
    ds = make_dataset(cfg, a.split, depth=True)
    proto = protocol_for(cfg.data.name)
    rep = scale_vs_room(model, ds, proto.min_depth, proto.max_depth, a.max_samples, every=a.every)
    health = None
    if model.scale_net is not None:
        health = head_health(model, torch.stack([ds[i][("color", 0, 0)] for i in range(min(8, len(ds)))]))
    print(format_scale_report(rep, health, cfg.preset))
    return 0


if __name__ == "__main__":
    sys.exit(main())

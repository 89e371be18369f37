"""Does the scale network learn the room? Diagnostics of depth factorization (MonoIndoor Sec. 3.2, Eq. 9-11).

Depth factorization predicts depth = S x relative depth with a per-image global scale S (metres). The paper's
rationale is the decoder's plasticity: with S carrying each room's range, the relative-depth decoder need not spend
its sigmoid on rooms whose depth ranges differ by 10x; its gain is measured median scaled (Sec. 4). Per-image median
scaling does not show whether S itself got each room's size right; these functions measure that directly:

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

import torch

from mi_lib.cli import user_errors
from mi_lib.evaluate.diagnose import scale_vs_room
from mi_lib.checkpoint import load_model
from mi_lib.config.loading import unaugmented
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.protocols import protocol_for

__all__ = ["head_health", "format_scale_report", "main"]


def _fc_layers(trunk):
    """(FC1, FC2) nn.Linear of a ScaleTrunk's FC stack, in order."""
    return [m for m in trunk.fc if isinstance(m, torch.nn.Linear)]


def head_health(model, images: torch.Tensor) -> dict:
    """Whether the scale network can still learn, on ``images`` (B, 3, H, W) in [0, 1] (B >= 2).

    In eval mode (batch-norm statistics, no dropout noise, so the numbers are repeatable), the gradients of S.sum()
    are taken with ``torch.autograd.grad`` (no ``.grad`` is left on the model). Returns {"active_fc1", "active_fc2": fraction of FC units positive for at least one image,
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
    fc1, fc2 = _fc_layers(trunk)
    weights = [w for w in (fc1.weight, fc2.weight, trunk.head.fc.weight) if w.requires_grad]
    try:
        feats = model.depth_encoder(images)
        out = net(feats if net.uses_shared_features else images)
        grads = torch.autograd.grad(out["scale"].sum(), weights, allow_unused=True) if weights else []
    finally:
        for h in hooks:
            h.remove()
        model.train(was_training)
    norms = {id(w): float(g.norm()) if g is not None else 0.0 for w, g in zip(weights, grads)}
    gn = lambda p: norms.get(id(p), 0.0)  # noqa: E731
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

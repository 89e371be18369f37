"""A supervised reference for the self-supervised runs: the same depth network trained on the GT depth.

Not in the paper. It answers "how much could this network, data and step budget give at best?" when a
self-supervised run (Eq. 7) barely beats the constant-depth reference: on the synthetic world the tiny ``full``
depth network trained on GT depth for the recipe's budget reaches what the self-supervised one does on the recipe's
32 rooms, and far more with 1024 rooms (``mi_lib/checkpoints/README.md``, "Why the margin is small").

``python -m mi_lib.experiments.upper_bound --config demo_synthetic --steps 3000 --set data.num_scenes=1024 ...`` trains the depth
network (encoder, decoder, scale net; no pose) with the scale-invariant log loss, evaluates it on the test split like
``mi_lib.evaluate`` (median scaled, next to the constant reference and the training set's mean layout,
:func:`layout_prior`) and writes ``metrics.json``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from mi_lib.checkpoint import build_model
from mi_lib.cli import description, user_errors
from mi_lib.config.loading import resolve, unaugmented
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.protocols import evaluate_depth_model, format_table, protocol_for, write_json
from mi_lib.evaluate.diagnose import layout_prior
from mi_lib.train.fit import fit
from mi_lib.train.run import seed_everything

__all__ = ["silog_loss", "supervised_objective", "train_supervised", "main"]


def silog_loss(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor, lam: float = 0.85) -> torch.Tensor:
    """Scale-invariant log loss (Eigen et al. 2014), averaged over the batch.

    Per image, with e = log pred - log gt over the valid pixels: sqrt(mean(e^2) - lam * mean(e)^2). With lam = 1 a
    prediction k * gt costs 0 for any k > 0 (the median-scaled evaluation cannot see the scale either).

    Args:
        pred: (B, 1, H, W) predicted depth, metres (> 0).
        gt: (B, 1, H, W) GT depth, metres.
        valid: (B, 1, H, W) bool, pixels with GT.
        lam: 0 = RMS log error, 1 = fully scale invariant.
    Returns:
        scalar loss.
    """
    if pred.shape != gt.shape or valid.shape != gt.shape or pred.dim() != 4:
        raise ValueError(f"silog_loss expects pred, gt, valid of one (B, 1, H, W) shape; got {tuple(pred.shape)}, "
                         f"{tuple(gt.shape)}, {tuple(valid.shape)}")
    e = (pred.clamp_min(1e-6).log() - gt.clamp_min(1e-6).log()) * valid  # (B, 1, H, W), 0 off the GT
    n = valid.flatten(1).sum(1).clamp_min(1)  # (B,)
    mean, sq = e.flatten(1).sum(1) / n, e.pow(2).flatten(1).sum(1) / n  # (B,) each
    return (sq - lam * mean ** 2).clamp_min(1e-12).sqrt().mean()


def supervised_objective(model, batch: dict, cfg) -> dict:
    """The upper bound's objective for :func:`mi_lib.train.step.train_step`: the depth network alone on the augmented
    target frame, :func:`silog_loss` against the GT depth within (``model.min_depth``, ``model.max_depth``)."""
    gt = batch["depth_gt"]  # (B, 1, H, W) metres
    pred = model.depth_forward(batch[("color_aug", 0, 0)])[("depth", 0, 0)]  # (B, 1, H, W)
    valid = (gt > cfg.model.min_depth) & (gt < cfg.model.max_depth)
    return {"loss": silog_loss(pred, gt, valid)}


def train_supervised(cfg, steps: int, lr: float | None = None, progress: bool = True) -> torch.nn.Module:
    """The depth network of ``build_model(cfg)`` trained for ``steps`` Adam steps on the GT depth (SILog loss), by
    :func:`mi_lib.train.fit.fit` with :func:`supervised_objective`."""
    seed_everything(cfg.train.seed)
    if cfg.train.threads > 0:
        torch.set_num_threads(cfg.train.threads)
    tc, data = cfg.train, make_dataset(cfg, "train", depth=True)  # supervised: needs the GT
    model = build_model(cfg)
    depth_params = [q for n, q in model.named_parameters() if not n.startswith("pose_net.")]
    opt = torch.optim.Adam(depth_params, lr=tc.lr if lr is None else lr)
    fit(model, opt, data, cfg, steps, objective=supervised_objective, log_every=max(1, steps), progress=progress,
        desc="supervised", logged=("loss",))
    return model.eval()



@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.upper_bound", description=description(__doc__))
    p.add_argument("--config", default="demo_synthetic")
    p.add_argument("--preset", default=None)
    p.add_argument("--steps", type=int, default=0, help="optimiser steps (default: the config's train.max_steps)")
    p.add_argument("--lr", type=float, default=None, help="learning rate (default: the config's train.lr)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides")
    p.add_argument("--out", default="runs/upper_bound")
    p.add_argument("--eval-samples", type=int, default=0, help="test images (0: the whole split)")
    a = p.parse_args(argv)
    cfg = resolve(a.preset, a.config, a.set)
    steps = a.steps or cfg.train.max_steps
    if steps <= 0:
        raise ValueError("give --steps (the config sets no train.max_steps)")
    model = train_supervised(cfg, steps, a.lr)
    cfg = unaugmented(cfg)  # evaluate on the frames as they are
    test, proto = make_dataset(cfg, "test"), protocol_for(cfg.data.name)
    res = evaluate_depth_model(model, test, proto, max_samples=a.eval_samples)
    prior = layout_prior(make_dataset(cfg, "train", depth=True), proto.min_depth, proto.max_depth)
    res_prior = evaluate_depth_model(prior, test, proto, max_samples=a.eval_samples)
    rows = {f"supervised {cfg.preset}": res["model"], "layout_prior": res_prior["model"],
            "constant_depth": res["constant_depth"]}
    write_json(rows, Path(a.out) / "metrics.json")
    print(format_table(rows, title=f"GT-depth supervised reference, {steps} steps, test split ({res['n']} images)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""One optimiser step of training (Sec. 4 "Implementation Details"): the model on a batch, the Eq. 7 loss,
back-propagation and an Adam step, at the precision ``train.amp`` asks for (mi_lib/train/device.py). The loop around it
(data order, schedule, logging, checkpoints) is :func:`mi_lib.train.loop.train`; notebook 07 writes this step by hand
(exercise 7.3).
"""
from __future__ import annotations

import torch

from mi_lib import losses
from mi_lib.config.schema import Config
from mi_lib.train.device import amp_context, amp_scaler
from mi_lib.model import gt_poses

__all__ = ["train_step", "photometric_objective", "loss_weights", "oracle_poses", "oracle_depth", "LOSS_TERMS", "OPTIONAL_TERMS"]

LOSS_TERMS = ("loss", "photometric", "smoothness", "consistency", "automask_frac")
OPTIONAL_TERMS = ("speed",)  # present only when their option is on (train.known_speed)
_CHECKED = ("loss", "photometric", "smoothness", "consistency", "speed")  # automask_frac is a fraction, not a loss


def loss_weights(cfg: Config) -> dict:
    """The keyword arguments of :func:`mi_lib.losses.total` that ``cfg`` sets: frame ids, scales, the Eq. 7 weights
    tau and gamma, the Eq. 3 alpha, min reprojection, auto-masking, ``model.recipe.v1_multiscale`` and the frame of
    Eq. 6."""
    m, t = cfg.model, cfg.train
    return dict(frame_ids=m.frame_ids, scales=m.scales, tau=t.tau, gamma=t.gamma, alpha=t.alpha,
                per_pixel_min=t.min_reprojection, automask=t.automask, v1_multiscale=m.recipe.v1_multiscale,
                consistency_frame=t.consistency_frame)


def oracle_poses(batch: dict, cfg: Config) -> dict | None:
    """The poses the model is given instead of its pose network's: the batch's GT ones (:func:`mi_lib.model.gt_poses`)
    when ``model.diagnostics.oracle_pose`` is on, else None (the pose network runs)."""
    return gt_poses(batch, cfg.model.frame_ids) if cfg.model.diagnostics.oracle_pose else None


def oracle_depth(batch: dict, cfg: Config):
    """The target depth the model is given instead of its depth network's: the batch's GT "depth_gt" (B, 1, H, W)
    metres when ``model.diagnostics.oracle_depth`` is on (a pose-only study, mi_lib.experiments.rp_controlled),
    else None (the depth network runs)."""
    return batch["depth_gt"] if cfg.model.diagnostics.oracle_depth else None


def photometric_objective(model, batch: dict, cfg: Config) -> dict:
    """The self-supervised objective, Eq. 7: the model on ``batch`` (the source depth only when the consistency
    weight ``train.gamma`` is positive; the GT poses in place of the pose network's with
    ``model.diagnostics.oracle_pose``, :func:`oracle_poses`; the GT depth in place of the depth network's with
    ``model.diagnostics.oracle_depth``, :func:`oracle_depth`), then :func:`mi_lib.losses.total` with
    :func:`loss_weights` of ``cfg``; with ``train.known_speed`` > 0 plus ``train.known_speed_weight`` x
    :func:`mi_lib.losses.known_speed_loss`."""
    given = {} if not cfg.model.diagnostics.oracle_depth else {"depth": oracle_depth(batch, cfg)}
    outputs = model(batch, compute_source_depth=cfg.train.gamma > 0, poses=oracle_poses(batch, cfg), **given)
    terms = losses.total(batch, outputs, **loss_weights(cfg))
    if cfg.train.known_speed > 0:  # PackNet-SfM's weak velocity term (train.known_speed), logged as "speed"
        terms["speed"] = losses.known_speed_loss(outputs, cfg.model.frame_ids, cfg.train.known_speed)
        terms["loss"] = terms["loss"] + cfg.train.known_speed_weight * terms["speed"]
    return terms


def train_step(model, batch: dict, optimizer, cfg: Config, scaler=None, half=None, objective=None) -> dict:
    """One optimiser step on ``batch``: the objective's terms, a check that they are finite, back-propagation of
    ``terms["loss"]`` and the optimiser's step. The one backward pass of the library: the trainer, the scale stage,
    the supervised upper bound and the benchmarks all step through here. Returns the terms, computed before the step
    (0-dim tensors; for Eq. 7: ``LOSS_TERMS`` and the per-scale "loss/s", "photometric/s").

    Args:
        model: a ``MonoIndoor`` in training mode (or its DistributedDataParallel wrapper).
        batch: a collated batch on the model's device (the sample layout, every tensor with a leading batch dim B).
        optimizer: over the model's parameters, its learning rates already set for this step (``StepSchedule``).
        cfg: the run's config, given to the objective.
        scaler: the loss scaler of ``half`` (default :func:`amp_scaler` of ``half``: inactive unless float16).
        half: the autocast dtype (:func:`amp_dtype`), or None for float32.
        objective: ``objective(model, batch, cfg) -> {"loss": ..., other terms}`` (default
            :func:`photometric_objective`, Eq. 7), run under the autocast of ``half``.
    Raises NonFiniteLoss naming the term, before any gradient or weight changes, when a loss term is NaN or inf.
    """
    objective = photometric_objective if objective is None else objective
    with amp_context(next(model.parameters()).device, half):
        terms = objective(model, batch, cfg)
    for k in _CHECKED:
        if k in terms and not torch.isfinite(terms[k]):
            raise losses.NonFiniteLoss(f"term {k!r} = {terms[k].item()}")
    scaler = amp_scaler(half) if scaler is None else scaler
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(terms["loss"]).backward()
    scaler.step(optimizer)
    scaler.update()
    return terms

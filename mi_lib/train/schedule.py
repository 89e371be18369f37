"""The learning-rate schedule (Sec. 4 "Implementation Details"): Adam at ``train.lr``, x ``train.lr_decay`` after
each epoch of ``train.lr_decay_epochs`` (the paper: 1e-4, then 1e-5 after epoch 20), and an optional linear warm-up
over the first ``train.diagnostics.warmup_steps`` optimiser steps (0 in the paper). One rate per optimiser step:
:func:`lr_at` is the rule, :class:`StepSchedule` writes it into the optimiser before every step.
"""
from __future__ import annotations

from mi_lib.config.schema import Config

__all__ = ["epoch_lr", "warmup_factor", "lr_at", "StepSchedule"]


def epoch_lr(cfg: Config, epoch: int) -> float:
    """The paper's schedule as a pure function of the 0-based epoch (decay applied after the listed epochs): the rate
    of the depth network's parameters during ``epoch``, before any warm-up."""
    return cfg.train.lr * cfg.train.lr_decay ** sum(epoch >= e for e in cfg.train.lr_decay_epochs)


def warmup_factor(step: int, warmup_steps: int) -> float:
    """Linear warm-up multiplier of optimiser step ``step`` (0-based): (step + 1) / N for the first N steps, then 1."""
    return 1.0 if warmup_steps <= 0 else min(1.0, (step + 1) / warmup_steps)


def lr_at(cfg: Config, step: int, steps_per_epoch: int, base: float | None = None) -> float:
    """The learning rate of 0-based optimiser step ``step`` (epoch ``step // steps_per_epoch``) for a parameter group
    of base rate ``base`` (default ``train.lr``, the depth network's; the pose network's is ``train.lr`` x
    ``train.diagnostics.pose_lr_mult``): base x the epoch's decay (:func:`epoch_lr` / ``train.lr``) x :func:`warmup_factor`."""
    t = cfg.train
    base = t.lr if base is None else base
    return base * (epoch_lr(cfg, step // steps_per_epoch) / t.lr) * warmup_factor(step, t.diagnostics.warmup_steps)


class StepSchedule:
    """Warm-up and epoch decay as one step-based scheduler over ``optimizer``'s parameter groups.

    ``set(step)`` writes :func:`lr_at` of 0-based optimiser step ``step`` into every group; the trainer calls it
    before every optimiser step, and after each epoch (so that a checkpoint saved then holds the next epoch's rate).
    The base rates are the groups' rates when the schedule is made, kept in the optimiser state as ``initial_lr``
    (torch's scheduler convention). ``state_dict`` / ``load_state_dict`` use the layout of torch's ``LambdaLR``
    stepped once per epoch, the trainer's scheduler before this one: checkpoints of either resume on the other.
    """

    def __init__(self, optimizer, cfg: Config, steps_per_epoch: int):
        self.optimizer, self.cfg, self.steps_per_epoch = optimizer, cfg, steps_per_epoch
        self.base_lrs = [g.setdefault("initial_lr", g["lr"]) for g in optimizer.param_groups]
        self.epoch = 0  # the epoch of the last step set (LambdaLR's last_epoch)

    def set(self, step: int) -> float:
        """Set every group's rate for optimiser step ``step``; returns the first group's (the depth network's)."""
        self.epoch = step // self.steps_per_epoch
        for group, base in zip(self.optimizer.param_groups, self.base_lrs):
            group["lr"] = lr_at(self.cfg, step, self.steps_per_epoch, base)
        return self.optimizer.param_groups[0]["lr"]

    def state_dict(self) -> dict:
        """The state a ``LambdaLR`` over epochs holds at epoch ``self.epoch`` (its ``_last_lr``: no warm-up)."""
        decay = epoch_lr(self.cfg, self.epoch) / self.cfg.train.lr
        return {"base_lrs": list(self.base_lrs), "last_epoch": self.epoch, "_step_count": self.epoch + 1,
                "_is_initial": False, "_get_lr_called_within_step": False,
                "_last_lr": [base * decay for base in self.base_lrs], "lr_lambdas": [None] * len(self.base_lrs)}

    def load_state_dict(self, state: dict) -> None:
        """Resume from :meth:`state_dict`'s layout, or a checkpoint's ``LambdaLR`` state: its base rates and epoch."""
        self.base_lrs, self.epoch = list(state["base_lrs"]), int(state["last_epoch"])

"""A small training loop for the studies: :func:`fit` runs :func:`mi_lib.train.step.train_step` for a number of
steps over a dataset, in the trainer's data order (:class:`mi_lib.data.loader.EpochSampler`, one shuffle per epoch
from the seed), and returns the mean terms every ``log_every`` steps. The scale stage
(:mod:`mi_lib.experiments.scale_stage`) and the supervised upper bound (:mod:`mi_lib.experiments.upper_bound`) train
through it; the preset trainer (:func:`mi_lib.train.loop.train`, with checkpoints, resume and validation) steps
through the same :func:`~mi_lib.train.step.train_step`.
"""
from __future__ import annotations

from typing import Callable

import torch
from tqdm.auto import tqdm

from mi_lib.config.schema import Config
from mi_lib.data.loader import EpochSampler, make_loader
from mi_lib.train.step import train_step

__all__ = ["fit"]


def fit(model, optimizer, train_set, cfg: Config, steps: int, *, objective=None,
        lr_at: Callable[[int], float] | None = None, train_mode: Callable | None = None, log_every: int = 50,
        callback: Callable | None = None, progress: bool = True, desc: str = "train", seed: int | None = None,
        logged: tuple = ("loss", "photometric")) -> list[dict]:
    """``steps`` optimiser steps of ``objective`` (:func:`~mi_lib.train.step.train_step`'s, default Eq. 7) on
    ``train_set``, batches of ``cfg.train.batch_size`` with ``cfg.train.num_workers`` workers.

    Args:
        lr_at: the learning rate of 0-based step k, set on every parameter group before the step (None: as is).
        train_mode: ``train_mode(model)`` before every step (default ``model.train()``; a study that freezes a
            part sets it back to eval there, so its batch-norm statistics stay).
        callback: ``callback(step, model)`` every ``log_every`` steps and at the end, the model in eval mode,
            gradients off.
        seed: the data order's seed (default ``cfg.train.seed``).
        logged: the terms averaged into the log rows (those the objective returns).
    Returns:
        one row per ``log_every`` steps (and the last): {"step", each of ``logged`` (mean since the last row),
        "lr" (of the first parameter group)}.
    """
    seed = cfg.train.seed if seed is None else int(seed)
    train_mode = (lambda m: m.train()) if train_mode is None else train_mode
    sampler, log, acc, step, epoch = EpochSampler(len(train_set), seed), [], [], 0, 0
    bar = tqdm(total=steps, desc=desc, disable=not progress)
    while step < steps:
        sampler.set_epoch(epoch)
        for batch in make_loader(train_set, sampler, cfg.train.batch_size, cfg.train.num_workers, epoch, seed):
            train_mode(model)
            if lr_at is not None:
                for g in optimizer.param_groups:
                    g["lr"] = lr_at(step)
            terms = train_step(model, batch, optimizer, cfg, objective=objective)
            step += 1
            bar.update(1)
            acc.append([float(terms[k].detach()) for k in logged if k in terms])
            bar.set_postfix(loss=f"{acc[-1][0]:.4f}")
            if step % log_every == 0 or step == steps:
                means = torch.tensor(acc).mean(0).tolist()
                log.append({"step": step, **dict(zip([k for k in logged if k in terms], means)),
                            "lr": optimizer.param_groups[0]["lr"]})
                acc = []
                if callback is not None:
                    with torch.no_grad():
                        callback(step, model.eval())
            if step >= steps:
                break
        epoch += 1
    bar.close()
    return log

"""The run being trained (MonoIndoor Sec. 4, "Implementation Details"): what :func:`mi_lib.train.loop.train` sets up
before its loop: device, seeds, the resume checkpoint, data, model, Adam with its two parameter groups, the
step schedule, ``config.yaml`` and ``log.csv``. :class:`Run` holds it all; :func:`mi_lib.train.loop._loop` advances it.
"""
from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mi_lib.checkpoint import build_model, load_checkpoint, load_pose_state, load_state_strict, set_rng_state
from mi_lib.config.schema import Config
from mi_lib.data.loader import EpochSampler, make_dataset
from mi_lib.train.device import amp_scaler, run_device
from mi_lib.train.run_files import check_resume_config, write_config, write_provenance
from mi_lib.train.schedule import StepSchedule
from mi_lib.train.log import MetricsLog

__all__ = ["Run", "setup", "datasets", "model_and_optimizer", "seed_everything"]


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's and torch's global generators (a run's weight init and its random draws)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


@dataclass
class Run:
    """A run being trained: what :func:`setup` builds and :func:`mi_lib.train.loop._loop` advances (``epoch``, ``step``,
    ``last_good``: the last checkpoint written with finite weights, (path, step) or None)."""
    cfg: Config
    device: torch.device
    half: torch.dtype | None  # autocast dtype (amp_dtype) or None
    world: int
    is_main: bool
    out: Path
    train_set: object
    val_set: object  # None when train.val_every < 0
    sampler: EpochSampler
    steps_per_epoch: int
    total: int  # optimiser steps of the whole run
    model: torch.nn.Module
    ddp: torch.nn.Module  # the model, or its DistributedDataParallel wrapper
    optimizer: torch.optim.Optimizer
    schedule: StepSchedule
    scaler: torch.amp.GradScaler
    log: MetricsLog | None  # rank 0 only
    epoch: int = 0
    step: int = 0
    last_good: tuple | None = None

    @property
    def ckpt_path(self) -> Path:
        return self.out / "last.pt"


def datasets(cfg: Config, out: Path):
    """(train set, val set or None); Ctrl-C while they are built says that nothing was written into ``out``."""
    try:
        return make_dataset(cfg, "train"), (make_dataset(cfg, "val") if cfg.train.val_every >= 0 else None)
    except KeyboardInterrupt:  # before training: nothing was written into out_dir
        raise KeyboardInterrupt(f"while the dataset was built, before training started: nothing written into "
                                f"{out}") from None


def model_and_optimizer(cfg: Config, device, from_checkpoint: bool):
    """The model on ``device`` (initialised from ``train.init_from`` / ``init_pose_from`` when set) and its Adam, two
    parameter groups: the depth side at ``train.lr``, the pose network at ``train.lr`` x
    ``train.diagnostics.pose_lr_mult``."""
    tc = cfg.train
    # a resumed or initialised model gets its weights from a checkpoint: no ImageNet file needed
    model = build_model(cfg, load_imagenet=False if (from_checkpoint or tc.init_from) else None).to(device)
    if tc.init_from:
        load_state_strict(model, load_checkpoint(tc.init_from)["model"], tc.init_from)
    if tc.init_pose_from:
        load_pose_state(model, load_checkpoint(tc.init_pose_from)["model"], tc.init_pose_from)
    pose_params = list(model.pose_net.parameters())
    ids = {id(q) for q in pose_params}
    optimizer = torch.optim.Adam([{"params": [q for q in model.parameters() if id(q) not in ids], "lr": tc.lr},
                                  {"params": pose_params, "lr": tc.lr * tc.diagnostics.pose_lr_mult}])
    return model, optimizer


def setup(cfg: Config, resume: bool) -> Run:
    """The run of ``cfg``: device, seeds, the resume checkpoint (checked against ``cfg``), data, model, optimiser and
    schedule (restored from the checkpoint: weights, optimiser, schedule, epoch/step, RNG), config.yaml and log.csv."""
    tc = cfg.train
    device, half, world, rank = run_device(tc)
    seed_everything(tc.seed)
    out = Path(tc.out_dir)
    ckpt_path = out / "last.pt"
    # read on the CPU whatever the device: the RNG states must stay CPU tensors (set_rng_state), and
    # load_state_dict copies the weights and the optimiser state onto the parameters' device
    ckpt = load_checkpoint(ckpt_path) if resume and ckpt_path.is_file() else None
    if ckpt is not None:
        check_resume_config(ckpt["config"], cfg, ckpt_path)
    train_set, val_set = datasets(cfg, out)
    model, optimizer = model_and_optimizer(cfg, device, ckpt is not None)
    epoch, step = 0, 0
    if ckpt is not None:
        load_state_strict(model, ckpt["model"], ckpt_path)
        optimizer.load_state_dict(ckpt["optimizer"])
        epoch, step = ckpt["epoch"], ckpt["step"]
        set_rng_state(ckpt["rng"])
    ddp = model if world == 1 else torch.nn.parallel.DistributedDataParallel(
        model, device_ids=[device.index] if device.type == "cuda" else None)
    sampler = EpochSampler(len(train_set), tc.seed, world, rank)
    spe = len(sampler) // tc.batch_size
    if spe == 0:
        raise ValueError(f"the training set has {len(train_set)} samples, fewer than one batch of {tc.batch_size}")
    schedule = StepSchedule(optimizer, cfg, spe)
    if ckpt is not None:
        schedule.load_state_dict(ckpt["scheduler"])  # also a LambdaLR state (checkpoints before StepSchedule)
    total = tc.epochs * spe if tc.max_steps <= 0 else min(tc.max_steps, tc.epochs * spe)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        write_config(out, cfg)
        write_provenance(out, step)
    log = MetricsLog(out / "log.csv", upto_step=step) if rank == 0 else None  # a fresh run: a new log
    return Run(cfg=cfg, device=device, half=half, world=world, is_main=rank == 0, out=out, train_set=train_set,
                val_set=val_set, sampler=sampler, steps_per_epoch=spe, total=total, model=model, ddp=ddp,
                optimizer=optimizer, schedule=schedule, scaler=amp_scaler(half), log=log, epoch=epoch, step=step,
                last_good=(ckpt_path, step) if ckpt is not None else None)

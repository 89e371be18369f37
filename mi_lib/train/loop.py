"""Training (Sec. 4 "Implementation Details"): Adam, 1e-4 then 1e-5 after epoch 20, 40 epochs, Eq. 7 loss.

``python -m mi_lib.train --preset full --config nyu_full --set train.batch_size=8 ...`` (thin CLI over ``train``).
Checkpoints are atomic and resume exactly (weights, optimiser, scheduler, RNG, epoch/step, data order); Ctrl-C
saves and exits; a non-finite loss stops with the step and term named, and non-finite weights are never saved (the
run stops naming the step and the last good checkpoint, from which it resumes). ``torchrun --nproc_per_node=N -m
mi_lib.train ...`` trains data-parallel (DistributedSampler-style sharding, rank-0 logging and checkpoints).

The pieces, as a student reads them: :func:`mi_lib.train.step.train_step` (one optimiser step of Eq. 7),
:class:`mi_lib.train.schedule.StepSchedule` (warm-up and epoch decay, one rate per step),
:func:`mi_lib.train.run.setup` (the run: device, data, model, optimiser, resume), :func:`_loop` (epochs of steps;
after each step :func:`_after_step`: the log row, validation, checkpoints, the time budget; after each epoch
:func:`_end_epoch`) and :func:`_two_stage` (the recipe of ``train.recipe.pose_stage_steps``).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch.distributed as dist
import yaml
from tqdm.auto import tqdm

from mi_lib.checkpoint import check_not_shipped, export_checkpoint, load_checkpoint
from mi_lib.cli import description, user_errors
from mi_lib.config.schema import Config
from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_loader, to_device
from mi_lib.train.device import dist_info
from mi_lib.train.run_files import check_weights, clean_temp_files, last_good_text, save_good
from mi_lib.train.runlock import run_lock
from mi_lib.train.run import Run, setup
from mi_lib.train.step import LOSS_TERMS, OPTIONAL_TERMS, train_step
from mi_lib.losses import NonFiniteLoss
from mi_lib.evaluate.protocols import validate

__all__ = ["train", "main", "pose_stage_config"]



def train(cfg: Config, resume: bool = True, progress: bool = True, callback=None) -> dict:
    """Train ``cfg`` into ``cfg.train.out_dir`` (last.pt, config.yaml, log.csv). Returns a summary dict.

    ``callback(step, terms)`` is called after every logged step (the notebooks draw live loss curves with it).
    Resumes from ``out_dir/last.pt`` when present and ``resume``. Out-of-range values (``check_config``) raise
    ValueError before anything is written, and so do a folder in use by another run (``out_dir/.lock``,
    mi_lib/train/runlock.py) and a resume whose settings differ from the checkpoint's (``check_resume_config``); a start
    that fails later (data, init checkpoint) leaves ``config.yaml`` and ``log.csv`` as they were. Weights that
    turn NaN or inf raise NonFiniteWeights (nothing saved) naming the step and the last good checkpoint. An
    ``out_dir`` in a shipped model (mi_lib/checkpoints/<name> holding model.pt) is refused: export to a new name.
    """
    check_config(cfg)
    check_not_shipped(cfg.train.out_dir, "train.out_dir")
    with run_lock(cfg.train.out_dir, enabled=dist_info()[1] == 0) as lock:
        if lock is not None:
            clean_temp_files(cfg.train.out_dir)
        tc = cfg.train
        if tc.recipe.pose_stage_steps > 0 and not (tc.init_pose_from or tc.init_from):
            return _two_stage(cfg, resume, progress, callback)
        return _run(cfg, resume, progress, callback)


def pose_stage_config(cfg: Config) -> Config:
    """Stage 1 of the two-stage recipe (``train.recipe.pose_stage_steps``): the same run, that many steps long,
    in ``out_dir/stage1``. Its pose network starts stage 2, whose depth network starts fresh: that breaks the pose
    trap in which the pose and the depth settle on a consistent but wrong pair (mi_lib/checkpoints/README.md)."""
    tc = cfg.train
    return replace(cfg, train=replace(tc, recipe=replace(tc.recipe, pose_stage_steps=0),
                                      max_steps=tc.recipe.pose_stage_steps, out_dir=str(Path(tc.out_dir) / "stage1")))


def _two_stage(cfg: Config, resume: bool, progress: bool, callback) -> dict:
    """The two-stage recipe: stage 1 (:func:`pose_stage_config`, its own locked run, skipped when a resume finds it
    finished), then the run proper with ``train.init_pose_from`` = stage 1's last.pt. A stage 1 stopped early
    (Ctrl-C, time budget) returns its summary with ``pose_stage=True``: re-run to continue."""
    stage1 = pose_stage_config(cfg)
    done = Path(stage1.train.out_dir) / "last.pt"
    if resume and done.is_file() and load_checkpoint(done)["step"] >= stage1.train.max_steps:
        s1 = {"stopped": "done", "checkpoint": str(done)}  # finished before: no second data build or load
    else:
        s1 = train(stage1, resume=resume, progress=progress, callback=callback)
    if s1["stopped"] != "done":
        return {**s1, "pose_stage": True}
    return _run(replace(cfg, train=replace(cfg.train, init_pose_from=s1["checkpoint"])), resume, progress, callback)


class _TermMeans:
    """Means of the loss terms (``LOSS_TERMS``, and ``OPTIONAL_TERMS`` when present) over the steps since the last
    logged row."""

    def __init__(self):
        self.sums, self.n = {}, 0

    def add(self, terms: dict) -> None:
        self.n += 1
        for k in LOSS_TERMS + OPTIONAL_TERMS:
            if k in terms:
                self.sums[k] = self.sums.get(k, 0.0) + float(terms[k].detach())

    def pop(self) -> dict:
        """{term: mean} of the steps added since the last ``pop``; starts a new mean."""
        row = {k: v / self.n for k, v in self.sums.items()}
        self.sums, self.n = {}, 0
        return row


def _run(cfg: Config, resume: bool, progress: bool, callback) -> dict:
    """One training run of ``cfg`` (config checked, out_dir locked): set-up, the loop, the final checkpoint (also
    after Ctrl-C or the time budget)."""
    r = setup(cfg, resume)
    t_start = time.time()
    bar = tqdm(total=r.total, initial=r.step, desc=f"train {cfg.preset}", disable=not (progress and r.is_main),
               dynamic_ncols=True)
    try:
        stopped = _loop(r, bar, t_start, callback)
    except KeyboardInterrupt:
        stopped = "interrupted"
    finally:
        bar.close()
    if r.is_main:
        save_good(r.ckpt_path, r.last_good, r.model, cfg, r.optimizer, r.schedule, r.epoch, r.step)
    if r.world > 1:
        dist.barrier()
    return {"step": r.step, "epoch": r.epoch, "stopped": stopped, "checkpoint": str(r.ckpt_path),
            "seconds": time.time() - t_start, "model": r.model}


def _loop(r: Run, bar, t_start: float, callback) -> str:
    """Epochs of :func:`train_step` until ``r.total`` steps; returns why it stopped: "done" or "time budget".

    Each epoch reads the training set in the order of (seed, epoch), from where a resumed run stopped; each step
    runs at the rate :class:`StepSchedule` sets, is checked for non-finite weights, and is followed by what is due
    (:func:`_after_step`); each epoch ends with :func:`_end_epoch`."""
    tc, means = r.cfg.train, _TermMeans()
    while r.step < r.total:
        r.sampler.set_epoch(r.epoch, skip=(r.step - r.epoch * r.steps_per_epoch) * tc.batch_size)
        r.model.train()
        for batch in make_loader(r.train_set, r.sampler, tc.batch_size, tc.num_workers, r.epoch, tc.seed):
            batch = to_device(batch, r.device)
            lr = r.schedule.set(r.step)
            try:
                terms = train_step(r.ddp, batch, r.optimizer, r.cfg, r.scaler, r.half)
            except NonFiniteLoss as e:
                raise NonFiniteLoss(f"non-finite loss at step {r.step + 1}: {e}; {last_good_text(r.last_good)}") \
                    from None
            except ValueError as e:  # finite weights too large: the forward pass overflows (inf depth, NaN pose)
                if r.step == 0 or "finite" not in str(e):
                    raise
                raise NonFiniteLoss(f"training diverged at step {r.step + 1}: the forward pass produced non-finite "
                                    f"values ({e}) from the weights of step {r.step} (learning rate {lr:g} too "
                                    f"high?); {last_good_text(r.last_good)}") from None
            r.step += 1
            check_weights(r.model, r.step, lr, r.last_good)
            means.add(terms)
            bar.update(1)
            if _after_step(r, means, bar, t_start, callback):
                return "time budget"
            if r.step >= r.total:
                break
        _end_epoch(r)
    return "done"


def _after_step(r: Run, means: _TermMeans, bar, t_start: float, callback) -> bool:
    """What is due after optimiser step ``r.step``, in this order: the log row and ``callback`` (every ``log_every``
    steps and the last), validation (every ``val_every``), last.pt (every ``ckpt_every``), a kept step_N.pt (every
    ``keep_every``). Returns True when the time budget ``train.max_minutes`` is spent."""
    tc, step, is_main = r.cfg.train, r.step, r.is_main
    if step % tc.log_every == 0 or step == r.total:
        row = means.pop()
        bar.set_postfix({k: f"{v:.4f}" for k, v in row.items() if k != "automask_frac"})
        if r.log:
            r.log.write(step=step, epoch=r.epoch, split="train", lr=r.optimizer.param_groups[0]["lr"],
                        seconds=round(time.time() - t_start, 1), **row)
        if callback:
            callback(step, row)
    if tc.val_every > 0 and step % tc.val_every == 0 and r.val_set is not None and is_main:
        r.log.write(step=step, epoch=r.epoch, split="val", **validate(r.model, r.val_set, r.device))
    if is_main and step % tc.ckpt_every == 0:
        r.last_good = save_good(r.ckpt_path, r.last_good, r.model, r.cfg, r.optimizer, r.schedule, r.epoch, step)
    if is_main and tc.keep_every > 0 and step % tc.keep_every == 0:
        r.last_good = save_good(r.out / f"step_{step:06d}.pt", r.last_good, r.model, r.cfg, r.optimizer, r.schedule,
                                r.epoch, step)
    return tc.max_minutes > 0 and time.time() - t_start > tc.max_minutes * 60


def _end_epoch(r: Run) -> None:
    """After the loader of epoch ``r.epoch`` (complete, or cut at the run's last step): a complete epoch moves the
    epoch and the schedule on (a checkpoint saved now resumes at the next epoch's rate); with ``train.val_every = 0``
    the model is validated (after every epoch and at the end)."""
    if r.step % r.steps_per_epoch == 0:
        r.epoch += 1
        r.schedule.set(r.step)
    if r.cfg.train.val_every == 0 and r.val_set is not None and r.is_main:
        r.log.write(step=r.step, epoch=r.epoch, split="val", **validate(r.model, r.val_set, r.device))


def _check_set_values(items) -> None:
    """ValueError naming the first ``--set key=value`` whose value is not valid YAML (e.g. ``[1`` without ``]``)."""
    for item in items:
        try:
            yaml.safe_load(item.partition("=")[2])
        except yaml.YAMLError:
            raise ValueError(f"--set {item}: the value is not valid YAML (quote it, or close its brackets)") from None


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.train", description=description(__doc__))
    p.add_argument("--preset", default=None, help="named preset(s), comma-separated (e.g. full or rp,tiny)")
    p.add_argument("--config", default=None, help="experiment YAML: a path or a name in mi_lib/configs/")
    p.add_argument("--data", default=None, help="synthetic | nyu | euroc | 7scenes | tum | folder")
    p.add_argument("--root", default=None, help="dataset root folder")
    p.add_argument("--out", default=None, help="output folder (train.out_dir)")
    p.add_argument("--no-resume", action="store_true", help="start from scratch even if out/last.pt exists")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="overrides, e.g. train.lr=1e-4")
    p.add_argument("--export", default=None, metavar="DIR",
                   help="after training, write a small model.pt (no optimiser) with log and config into DIR")
    a = p.parse_args(argv)
    _check_set_values(a.set)
    if a.export:
        check_not_shipped(a.export, "--export")  # before training: a shipped model is never overwritten
    over = list(a.set)
    if a.data:
        over.append(f"data.name={a.data}")
    if a.root:
        over.append(f"data.root={a.root}")
    if a.out:
        over.append(f"train.out_dir={a.out}")
    cfg = check_config(resolve(a.preset or ("full" if not a.config else None), a.config, over))
    out_existed = os.path.exists(cfg.train.out_dir)
    try:
        summary = train(cfg, resume=not a.no_resume)
    except KeyboardInterrupt as e:  # Ctrl-C before the training loop (the loop itself saves and returns)
        if not out_existed:
            with contextlib.suppress(OSError):
                os.rmdir(cfg.train.out_dir)  # only if still empty: the run lock made it
        print(f"interrupted{': ' + str(e) if str(e) else ''}; re-run the same command to start again",
              file=sys.stderr)
        return 130
    if a.export and summary.get("pose_stage"):
        print("the pose stage stopped early: nothing exported; re-run the command to continue", file=sys.stderr)
    elif a.export and summary["stopped"] != "interrupted":
        cmd = "python -m mi_lib.train " + " ".join(sys.argv[1:] if argv is None else argv)
        print(f"exported {export_checkpoint(summary['checkpoint'], a.export, cmd)}")
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"{summary['stopped']}: step {summary['step']}, epoch {summary['epoch']}, "
              f"{summary['seconds']:.0f} s, checkpoint {summary['checkpoint']}")
    return 0 if summary["stopped"] != "interrupted" else 130


if __name__ == "__main__":
    sys.exit(main())

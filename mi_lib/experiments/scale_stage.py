"""The scale stage: teach a trained model's scale network the metres (MonoIndoor Sec. 3.2, Eq. 9-11; a CPU-recipe
step, not in the paper).

Why a stage of its own. From one pair of views, (s x D, s x t) warps exactly like (D, t) (notebook 02): the
photometric loss sees the ratio of depth to translation, never the metres. With a pose network whose translation is
not metric nothing ties the depth to metres, and the global scale S of depth factorization (D = S x r, Eq. 9) has no
signal: in the shipped ``full`` and ``df`` models S is one constant for every image (``mi_lib.experiments.scale_report``). The
stage gives the loss a metric anchor and trains only S:

* the **GT relative poses** replace the pose network (``model.diagnostics.oracle_pose``: :func:`train_scale` passes
  them to the model's forward): the translation is in metres, so only the right S makes the warp line up (in a real
  set-up the anchor would be a VIO or IMU pose, or a known speed);
* the depth network's **shape** (encoder + decoder) is the trained model's, frozen (BatchNorm statistics too), and
  the relative depth is divided by its geometric mean (``model.recipe.rel_normalize``), so S is the image's
  geometric-mean depth and the decoder cannot hold the scale;
* a **fresh scale network** with the recipe's scale switches: LeakyReLU in the FC stack (no unit can die,
  ``recipe.scale_fc_act``), a log head S = exp(z) (no softmax over integer bins to saturate, ``scale_head``), no
  dropout; Adam, a 10x decay for the last quarter of the steps.

Per-image median scaling makes the evaluation blind to S (mi_lib.evaluate: the metrics of the model after the stage
equal those before, up to the normalisation); ``mi_lib.experiments.scale_report`` and one dataset-level scale show what changed.

* :func:`stage_config` - the trained model's config with the stage's switches.
* :func:`scale_model` - the model for the stage: the trained depth shape, frozen, and a fresh scale network.
* :func:`train_scale` - the loop (Eq. 7's photometric and smoothness terms, no consistency term).
* ``python -m mi_lib.experiments.scale_stage --shipped full --out runs/scale_full [--export mi_lib/checkpoints/full_metric]``.
"""
from __future__ import annotations

import argparse
import copy
import shlex
import sys
from pathlib import Path

import torch

from mi_lib.cli import user_errors
from mi_lib.config.schema import Config
from mi_lib.config.loading import apply_overrides, config_to_dict
from mi_lib.checkpoint import build_model, export_checkpoint, load_model, load_pretrained, save_checkpoint
from mi_lib.data.loader import make_dataset
from mi_lib.train.log import MetricsLog
from mi_lib.train.run import seed_everything
from mi_lib.train.fit import fit

__all__ = ["STAGE_SWITCHES", "stage_config", "scale_model", "train_scale", "main"]

#: the stage's model switches (module docstring); the saved model keeps all but ``oracle_pose``
STAGE_SWITCHES = {"model.diagnostics.oracle_pose": True, "model.recipe.rel_normalize": True, "model.scale_head": "log",
                  "model.recipe.scale_fc_act": "leaky", "model.scale_dropout": 0.0}


def stage_config(cfg: Config, rooms: int | None = None, frames: int | None = None, seed: int | None = None) -> Config:
    """``cfg`` (a trained model's config) with :data:`STAGE_SWITCHES`, no consistency term (``train.gamma=0``) and,
    if given, ``rooms`` training rooms of ``frames`` frames and the seed."""
    over = dict(STAGE_SWITCHES, **{"train.gamma": 0.0})
    for key, v in (("data.num_scenes", rooms), ("data.frames_per_scene", frames), ("train.seed", seed)):
        if v is not None:
            over[key] = v
    return apply_overrides(copy.deepcopy(cfg), over)


def scale_model(cfg: Config, trained) -> torch.nn.Module:
    """A model built from ``cfg`` (:func:`stage_config`) holding ``trained``'s depth encoder and decoder, frozen, its
    pose network (unused by the stage: the GT poses replace it; kept so the result is the trained model with a new
    scale net), and a fresh scale network (the only trainable part). ``trained``: a model, or the name of a shipped one (loaded after
    the fresh model is built, so the fresh initialisation is the first draw after a seed)."""
    if not cfg.model.depth_factorization:
        raise ValueError("the scale stage needs a model with depth factorization (preset df or full)")
    model = build_model(cfg)
    if isinstance(trained, str):
        trained = load_pretrained(trained)[0]
    for name in ("depth_encoder", "depth_decoder", "pose_net"):  # the learned shape, frozen
        getattr(model, name).load_state_dict(getattr(trained, name).state_dict())
        getattr(model, name).requires_grad_(False)
    return model


def _lr(step: int, steps: int, lr: float, decay_at: float | None) -> float:
    return lr * (0.1 if decay_at is not None and step >= decay_at * steps else 1.0)


def train_scale(model, cfg: Config, steps: int, lr: float = 1e-3, decay_at: float | None = 0.75, log_every: int = 50,
                callback=None, progress: bool = True, desc: str = "scale stage", train_set=None,
                seed: int | None = None) -> list[dict]:
    """Train ``model.scale_net`` alone for ``steps`` Adam steps on ``cfg``'s training split (the GT poses with
    ``model.diagnostics.oracle_pose``, :func:`mi_lib.train.step.oracle_poses`), 10x lower lr from ``decay_at * steps``
    (None: constant). Every ``log_every`` steps (and at the end) ``callback(step, model)`` is called (model in eval
    mode) and a row {"step", "loss", "photometric", "lr"} (the mean over the steps since the last row) is appended to
    the returned log.
    ``train_set``: the training dataset if already built (default: ``make_dataset(cfg, "train")``). ``seed``: the
    batch order's seed (default ``cfg.train.seed``, which also draws the synthetic rooms)."""
    opt = torch.optim.Adam(model.scale_net.parameters(), lr=lr)
    train_set = make_dataset(cfg, "train") if train_set is None else train_set
    step_cfg = apply_overrides(copy.deepcopy(cfg), {"train.num_workers": 0})  # the stage's loader: in-process

    def frozen_depth(m):  # the trained depth network's batch-norm statistics stay its own
        m.train()
        m.depth_encoder.eval(), m.depth_decoder.eval()
    return fit(model, opt, train_set, step_cfg, steps, lr_at=lambda k: _lr(k, steps, lr, decay_at),
               train_mode=frozen_depth, log_every=log_every, callback=callback, progress=progress, desc=desc,
               seed=seed)


def _save_run(out: Path, model, cfg: Config, log: list[dict], command: str) -> Path:
    """``out``/last.pt (config without ``oracle_pose``: the pose network is the trained model's), log.csv,
    config.yaml, command.txt."""
    import yaml
    saved = apply_overrides(copy.deepcopy(cfg), {"model.diagnostics.oracle_pose": False})
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out / "last.pt", model, saved, step=log[-1]["step"] if log else 0)
    ml = MetricsLog(out / "log.csv", upto_step=0)  # a new log
    for row in log:
        ml.write(**row)
    (out / "config.yaml").write_text(yaml.safe_dump(config_to_dict(saved), sort_keys=False))
    (out / "command.txt").write_text(command + "\n")
    return out / "last.pt"


@user_errors
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mi_lib.experiments.scale_stage", description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", help="a trained df/full checkpoint (default: the shipped one named by --shipped)")
    src.add_argument("--shipped", default="full", help="shipped checkpoint name (df or full)")
    ap.add_argument("--out", required=True, help="run folder (last.pt, log.csv, config.yaml, command.txt)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--rooms", type=int, default=None, help="training rooms (default: the model's config)")
    ap.add_argument("--frames", type=int, default=None, help="frames per training room (default: the model's config)")
    ap.add_argument("--seed", type=int, default=0, help="the scale net's initialisation and batch order (the rooms "
                    "stay the model's)")
    ap.add_argument("--export", default=None, help="also export a small shipped model into this folder")
    a = ap.parse_args(argv)
    if a.steps < 1 or not a.lr > 0 or any(v is not None and v < 1 for v in (a.rooms, a.frames)):
        raise ValueError(f"--steps, --lr, --rooms and --frames must be positive; got {a.steps}, {a.lr}, "
                         f"{a.rooms}, {a.frames}")
    trained, cfg = load_model(a.checkpoint) if a.checkpoint else (a.shipped, load_pretrained(a.shipped)[1])
    cfg = stage_config(cfg, rooms=a.rooms, frames=a.frames)
    seed_everything(a.seed)
    model = scale_model(cfg, trained)
    log = train_scale(model, cfg, a.steps, lr=a.lr, seed=a.seed)
    command = "python -m mi_lib.experiments.scale_stage " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:]))
    last = _save_run(Path(a.out), model, cfg, log, command)
    print(f"scale stage: {a.steps} steps, final photometric {log[-1]['photometric']:.4f}; wrote {last}")
    if a.export:
        print(f"exported {export_checkpoint(last, a.export, command)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

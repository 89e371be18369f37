"""Notebook 05, part 2: when does the global scale S become identifiable? (MonoIndoor Sec. 3.2, Eq. 11; notebook 02
"per-pair scale ambiguity").

From one pair of views, (S x D_rel, s x t) and (D, t) give the same warp: the photometric loss alone cannot tell the
metres. The controlled probe (docs/recipe_history.md, "The controlled probe"; notebook 05 now shows the full-size
scale stage, ``full_metric``, instead) makes them observable: the **GT poses** (metric
translation, ``model.diagnostics.oracle_pose``) replace the pose network, the depth network's shape (encoder +
decoder) is the shipped ``full`` model's, frozen (:func:`mi_lib.experiments.scale_stage.scale_model`), and only a fresh scale network is trained
(:func:`mi_lib.experiments.scale_stage.train_scale`) with the project's loss (Eq. 7, no consistency term), with the CPU recipe's
scale switches (``recipe.rel_normalize``: S is the image's geometric-mean depth; ``scale_head="log"``;
``recipe.scale_fc_act="leaky"``; no dropout). Then S must follow each room. This module holds its data and its figures:

* :func:`probe_config` - the probe's config; :func:`probe_datasets` - its training rooms (augmented, to train; plain,
  to read S) and unseen test rooms; :func:`probe_set` - evenly spaced probe images of every room with their GT median.
* :func:`draw_scale_probe` - S over the steps per room (against each room's GT), and S against the GT median.
* :func:`draw_scale_vs_room` - S against the room on the test split for several models (the shipped ``full`` and
  ``full_metric``: the same model after the scale stage), and their per-image median-scaling ratios.
* :func:`rebuilt_with`, :func:`tiny_train_set` - exercise 5.4 (a dead scale head, diagnosed and revived): a trained
  model rebuilt with other switches and its weights, and a training set of a few frames for a few steps.
"""
from __future__ import annotations

import copy

import numpy as np
import torch

from mi_lib.checkpoint import build_model
from mi_lib.config.loading import apply_overrides, resolve, unaugmented
from mi_lib.data.loader import make_dataset
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.experiments.scale_stage import stage_config

__all__ = ["probe_config", "probe_datasets", "probe_set", "draw_scale_probe", "draw_scale_vs_room", "rebuilt_with",
           "tiny_train_set"]


def probe_config(rooms: int = 8, frames: int = 20, height: int = 64, width: int = 96, seed: int = 0):
    """The demo recipe with the scale stage's switches (:data:`mi_lib.experiments.scale_stage.STAGE_SWITCHES`), ``rooms``
    training rooms of ``frames`` frames."""
    over = {"model.recipe.init_depth": 2.5, "data.height": height, "data.width": width}
    return stage_config(resolve(None, "demo_synthetic", [f"{k}={v}" for k, v in over.items()]), rooms, frames, seed)


def probe_datasets(cfg, test_rooms: int = 4) -> tuple:
    """The probe's data for ``cfg`` (:func:`probe_config`): (train_set: its training rooms as the training loop
    reads them, colour jitter and flips included; plain_train: the same rooms without augmentation, to read S on;
    test_set: the first ``test_rooms`` rooms of the synthetic test split, unseen, frame ids (0,), same size and
    trajectory as the training rooms). ``cfg`` is left unchanged."""
    plain = unaugmented(cfg)
    d = cfg.data
    test_set = SyntheticDataset(split="test", num_scenes=test_rooms, frames_per_scene=d.frames_per_scene,
                                height=d.height, width=d.width, mode=d.mode, frame_ids=(0,), seed=cfg.world_seed,
                                **d.extra)
    return make_dataset(cfg, "train"), make_dataset(plain, "train"), test_set


def _gt_median(sample) -> float:
    gt = sample["depth_gt"][0]
    return float(gt[(gt > 0.1) & (gt < 20.0)].median())


def probe_set(ds, per_room: int = 1) -> tuple:
    """``per_room`` evenly spaced target images of every room (one: the middle one): (images (R * per_room, 3, H,
    W), GT medians (R * per_room,) metres, room index (R * per_room,))."""
    tps = ds.targets_per_scene
    offs = [tps // 2] if per_room == 1 else np.linspace(0, tps - 1, per_room).round().astype(int).tolist()
    idx = [r * tps + o for r in range(ds.num_scenes) for o in offs]
    samples = [ds[i] for i in idx]
    return (torch.stack([s[("color", 0, 0)] for s in samples]), np.array([_gt_median(s) for s in samples]),
            np.repeat(np.arange(ds.num_scenes), len(offs)))


def _s_vs_gt_axes(ax, lim, title: str) -> None:
    """Log-log axes of predicted S against the GT median depth (metres), limits ``lim``."""
    ax.set_xscale("log"), ax.set_yscale("log")
    ax.set_xlim(lim), ax.set_ylim(lim)
    ax.set_xlabel("GT median depth (m)")
    ax.set_ylabel("predicted S (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")


def draw_scale_probe(res: dict, shipped_S=None, shipped_gt=None, figsize=(12, 3.8)):
    """Left: S of each probe room over the steps (solid) and its GT median (dotted, same colour). Right: final S
    against the GT median, train rooms and unseen test rooms, with the shipped model's S if given.

    ``res`` (the notebook's run): "steps" (K,), "S" (K, R) metres of one probe image per training room over the
    steps, "gt" (R,) their GT medians, and "train_S"/"train_gt", "test_S"/"test_gt" (M,) after training."""
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize)
    cmap = plt.get_cmap("viridis")
    order = np.argsort(res["gt"])
    for k, r in enumerate(order):
        c = cmap(k / max(1, len(order) - 1))
        ax.plot(res["steps"], res["S"][:, r], color=c, lw=1.5)
        ax.axhline(res["gt"][r], color=c, ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("S (m, log)")
    ax.set_title("probe: S per training room (dotted: its GT median)")
    ax.grid(alpha=0.3, which="both")
    lim = [0.5, 10]
    bx.plot(lim, lim, "k:", lw=1, label="S = GT median")
    bx.scatter(res["train_gt"], res["train_S"], c="tab:blue", label="probe, training rooms")
    bx.scatter(res["test_gt"], res["test_S"], c="tab:orange", marker="s", label="probe, unseen test rooms")
    if shipped_S is not None:
        bx.scatter(shipped_gt, shipped_S, c="tab:red", marker="x", label="shipped full")
    _s_vs_gt_axes(bx, lim, "after training")
    fig.tight_layout()
    return fig


def draw_scale_vs_room(reports: dict, figsize=(11, 3.8)):
    """Left: predicted S against each test image's GT median depth, one colour per model (``reports``: {name:
    :func:`mi_lib.evaluate.diagnose.scale_vs_room` result}). Right: the per-image median-scaling ratios (GT median over
    predicted median; one value for all images = a metric model), log scale."""
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize)
    lim = [0.5, 10]
    ax.plot(lim, lim, "k:", lw=1, label="S = GT median")
    for (name, rep), c in zip(reports.items(), ("tab:red", "tab:blue", "tab:green")):
        ax.scatter(rep["gt_median"], rep["S"], s=12, c=c, alpha=0.7,
                   label=f"{name}: Spearman {rep['spearman']:+.2f}")
        bx.hist(np.log10(rep["ratios"]), bins=30, color=c, alpha=0.5,
                label=f"{name}: std(log) {rep['consistency']:.2f}")
    _s_vs_gt_axes(ax, lim, "unseen test rooms: S against the room")
    bx.set_xlabel("log10 per-image median-scaling ratio")
    bx.set_ylabel("images")
    bx.set_title("how far each image is from metric")
    bx.legend(fontsize=8)
    fig.tight_layout()
    return fig


def rebuilt_with(trained, cfg, overrides: dict) -> tuple:
    """``trained`` rebuilt with config ``cfg`` (its own) and ``overrides`` (e.g. ``{"model.recipe.scale_fc_act":
    "leaky"}``): (model in eval mode, its config). The model holds every parameter and buffer of ``trained`` whose
    name and shape it shares; the others (a log head's single output, say) keep their fresh initialisation. ``cfg``
    is left unchanged."""
    new_cfg = apply_overrides(copy.deepcopy(cfg), dict(overrides))
    model = build_model(new_cfg)
    own = model.state_dict()
    model.load_state_dict({k: v for k, v in trained.state_dict().items() if k in own and own[k].shape == v.shape},
                          strict=False)
    return model.eval(), new_cfg


def tiny_train_set(cfg, rooms: int = 2, frames: int = 6):
    """The training split of ``cfg`` cut to ``rooms`` rooms of ``frames`` frames: a few steps' worth of batches."""
    return make_dataset(apply_overrides(copy.deepcopy(cfg), {"data.num_scenes": rooms, "data.frames_per_scene": frames}),
                        "train")

"""Notebook 10, what goes wrong in self-supervised depth: the failures measured in ``mi_lib/checkpoints/README.md``
("The recipe, and why", "Why the margin was small", "A world with a shared layout"), each reproduced small.

Data and figures only. The diagnostics (log-depth spread, AbsRel, the pose trap's numbers), the "model outputs" of a
given depth (Monodepth2 and ``v1_multiscale``), the free per-pixel depth fit and the loss against a depth scale
factor are written in the notebook's cells, on :func:`mi_lib.losses.total` and :func:`mi_lib.geometry.warp`. Here:

* :func:`small_config`, :func:`batch_of` - a few unaugmented items of the recipe's world as one batch;
  :func:`gt_poses` (:func:`mi_lib.model.gt_poses`) their GT relative poses.
* :func:`draw_free_depth` - the degenerate minima: the free per-pixel depth fit the notebook ran.
* :func:`draw_scale_curves` - the loss against a global depth scale factor, with and without ``v1_multiscale``, as
  the notebook computed it (its widget: :func:`mi_lib.lessons.widgets.figure_widget`), and :func:`basin_ratio`, the
  curve read at a factor (the figure's marker).
* :func:`draw_runs` - terms of several live runs (trainer callbacks' histories) against the step.
* :data:`STORED` - the README's measured numbers that the notebook's checks and markdown quote.

Every ``draw_*`` returns a pyplot Figure and shows nothing.
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib.config.loading import resolve

__all__ = ["STORED", "SMALL_WORLD", "small_config", "batch_of", "draw_free_depth", "basin_ratio", "draw_scale_curves",
           "draw_runs"]

# measured numbers of mi_lib/checkpoints/README.md (what the notebook reproduces small)
STORED = {
    "collapse_depth_m": 7.0,            # 1.: PyTorch init, GT poses, lr 1e-3: constant depth within 100 steps
    "loss_gt_depth": 0.0082,            # 2.: photometric loss, GT poses, 8 pairs (handheld)
    "loss_const_depth": 0.0237,
    "loss_gt_x1.5": 0.052,
    "loss_free_depth": 0.0073,          # free per-pixel depth: lower loss than the GT depth ...
    "abs_rel_free_depth": 0.97,         # ... with a wildly wrong depth
    "pose_rot_err_resnet": (1.57, 1.57),       # 3.: GT-supervised pose, 400 steps: before -> after, deg
    "pose_rot_err_correlation": (1.57, 1.18),
    "v1_val_ratio": {"with": (0.99, 1.00, 0.95), "without": (1.04, 1.12)},  # 4.: at 500/1500/2000 and 500/1500
    "stage1_automask_rp_full": (0.16, 0.19),   # pose stage at step 3000: the pose learned the motion
    "stage1_automask_trapped": (0.47, 0.58),   # df seeds 0/1, monodepth2 seed 1: it did not
    "stage1_collapse_smoothness": 1e-7,        # monodepth2 seed 0: constant depth from step 750
    "trans_cos": {"monodepth2": 0.40, "df": 0.50, "rp": 0.25, "full": 0.80},  # 64 training items
    "rot_err_deg": {"monodepth2": 1.81, "df": 1.59, "rp": 2.27, "full": 1.05},  # against 1.08 deg of motion
    "trans_trapped_m": (0.012, 0.019), "trans_gt_m": 0.088, "trans_full_m": 0.052,
    "abs_rel": {"monodepth2": 0.241, "df": 0.244, "rp": 0.223, "full": 0.188, "constant": 0.255},
    "abs_rel_shared_stage1": {"monodepth2": 0.198, "df": 0.209},
    # walkthrough test split (constant 0.255): GT depth supervision, layout prior, GT poses (stride 2, same split)
    "upper_bound_supervised": 0.164, "layout_prior": 0.214, "oracle_pose_stride2": 0.187,
    "oracle_pose_stride1_recipe": 0.243,  # the learned pose, one stage, 4000 steps
    # handheld world (constant 0.324): self-supervised PoseNet / GT poses / GT depth, 32 rooms and 1024 rooms
    "handheld": {"posenet": (0.308, 0.311), "oracle_pose": (0.310, 0.315), "supervised": (0.322, 0.246)},
}

# the recipe's world, shrunk: 4 rooms x 12 frames, no augmentation (the items are the same at every run)
SMALL_WORLD = {"data.num_scenes": 4, "data.frames_per_scene": 12, "data.val_scenes": 1, "data.color_aug": False,
               "data.flip": False, "train.seed": 0}


def _plt():
    import matplotlib.pyplot as plt
    return plt


def small_config(preset: str | None = None, overrides: dict | None = None, config_file: str = "demo_synthetic"):
    """``resolve(preset, config_file, SMALL_WORLD | overrides)``: the CPU recipe on a small, unaugmented world."""
    return resolve(preset, config_file, {**SMALL_WORLD, **(overrides or {})})


def batch_of(dataset, indices) -> dict:
    """Items ``indices`` of ``dataset`` collated into one batch (the sample layout, without "scene")."""
    items = [{k: v for k, v in dataset[int(i)].items() if k != "scene"} for i in indices]
    return torch.utils.data.default_collate(items)


# ------------------------------------------------------------------------------------------- degenerate minima
def draw_free_depth(res: dict, inputs: dict, gt_loss: float, index: int = 0, figsize=(13, 3)):
    """Loss and AbsRel of the free-depth fit against the step (GT depth's loss dashed), and one image's GT depth and
    free depth (one colour scale). ``res``: {"steps", "photometric", "abs_rel"} (lists) and "depth" (B, 1, H, W)
    metres, the notebook's fit; ``inputs["depth_gt"]`` (B, 1, H, W) metres."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=figsize, gridspec_kw={"width_ratios": [1.3, 1.3, 1, 1]})
    ax = axes[0]
    ax.plot(res["steps"], res["photometric"], color="C0", label="free per-pixel depth")
    ax.axhline(gt_loss, color="k", ls="--", lw=1, label=f"GT depth ({gt_loss:.4f})")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("photometric loss (scale 0)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    ax.plot(res["steps"], res["abs_rel"], color="C3")
    ax.set_xlabel("Adam step")
    ax.set_ylabel("AbsRel against the GT depth")
    ax.grid(alpha=0.3)
    gt, free = inputs["depth_gt"][index, 0].numpy(), res["depth"][index, 0].numpy()
    hi = float(np.percentile(gt, 99))
    for a, m, t in ((axes[2], gt, "GT depth"), (axes[3], free, "free depth after the fit")):
        im = a.imshow(m, cmap="magma_r", vmin=0, vmax=hi, interpolation="nearest")
        a.set_title(t, fontsize=9)
        a.axis("off")
    fig.colorbar(im, ax=axes[3], fraction=0.046, pad=0.03, label="m")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- v1 multi-scale
def basin_ratio(curves: dict, factor: float, v1: bool) -> float:
    """Loss at ``factor`` (interpolated in log factor) over the curve's minimum: how much a depth ``factor`` times
    too far (or near) costs, relative to the best. ``curves``: {"factors" (K,), False / True: {"photometric" (K,),
    "photometric/s" (K,)}}, the losses of factor x depth without / with ``v1_multiscale`` (the notebook's)."""
    y = curves[v1]["photometric"]
    return float(np.interp(np.log(factor), np.log(curves["factors"]), y) / y.min())


def draw_scale_curves(curves: dict, factor: float | None = None, figsize=(11, 3.4)):
    """Left: the photometric loss over its minimum against the depth scale factor (log x), without and with v1.
    Right: with v1, each scale's term (scale 3 compares 8 x 12 images). A marker at ``factor``."""
    import matplotlib.ticker  # noqa: F401  (matplotlib.ticker below)
    import matplotlib
    plt = _plt()
    k = curves["factors"]
    fig, axes = plt.subplots(1, 2, figsize=figsize)
    for v1, c, name in ((False, "C0", "Monodepth2 multi-scale"), (True, "C1", "v1_multiscale")):
        y = curves[v1]["photometric"]
        axes[0].plot(k, y / y.min(), color=c, marker="o", ms=3, label=f"{name} (min {y.min():.4f})")
        if factor is not None:
            axes[0].plot([factor], [basin_ratio(curves, factor, v1)], "s", color=c, ms=8)
    axes[0].set_ylabel("photometric loss / its minimum")
    axes[0].set_title("loss of the GT depth x factor, GT poses", fontsize=9)
    for s in range(4):
        y = curves[True].get(f"photometric/{s}")
        if y is not None:
            axes[1].plot(k, y, color=f"C{s + 2}", marker="o", ms=3, label=f"scale {s} (1 px = {2 ** s} full-res px)")
    axes[1].set_ylabel("photometric term")
    axes[1].set_title("v1_multiscale, per scale", fontsize=9)
    for ax in axes:
        ax.set_xscale("log")
        ticks = [t for t in (0.25, 0.5, 1.0, 2.0, 4.0) if k.min() <= t <= k.max()]
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("depth scale factor")
        if factor is not None:
            ax.axvline(factor, color="0.5", lw=1, ls=":")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- live runs
def draw_runs(histories: dict, terms=("photometric", "smoothness", "automask_frac"), figsize=(13, 3)):
    """One panel per term: ``histories`` {run name: [(step, {term: value}), ...]} (e.g. ``LiveLossCurve.history``)."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(terms), figsize=figsize, squeeze=False)
    for ax, term in zip(axes[0], terms):
        for j, (name, h) in enumerate(histories.items()):
            pts = [(s, r[term]) for s, r in h if term in r]
            if pts:
                x, y = zip(*pts)
                ax.plot(x, y, color=f"C{j}", marker="o", ms=3, label=f"{name} (last {y[-1]:.3f})")
        ax.set_xlabel("optimiser step")
        ax.set_title(term, fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

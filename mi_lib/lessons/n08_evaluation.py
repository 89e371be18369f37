"""Figures and widget callbacks of notebook 08 (evaluation and ablation; MonoIndoor Sec. 4, Tables 2-3, appendix
"Odometry Evaluation").

* :func:`median_scaling_example`, :func:`draw_median_scaling` - why per-image median scaling (the monocular scale
  ambiguity) and what it does to the errors.
* :func:`predict_scaled`, :func:`draw_comparison` - image / each model's median-scaled depth / ground truth for one
  test sample (the notebook's widgets: :func:`mi_lib.lessons.widgets.figure_widget`).
* :func:`versus_constant` - an honest sentence comparing an AbsRel with the constant-depth reference's (the log-depth
  spread that tells a collapsed, constant map is computed in the notebook).
* :func:`pose_sequences` (:func:`mi_lib.evaluate.protocols.synthetic_pose_sequences`), :func:`trajectories`,
  :func:`draw_trajectories` - frame-to-frame odometry of short synthetic
  test sequences (frame ids (0, 1)), chained as :func:`mi_lib.evaluate.protocols.evaluate_poses` chains them, Sim(3)-aligned
  (the notebook runs the models; the figure draws their trajectories).
* :func:`train_log_series` (from :mod:`mi_lib.train.log`), :func:`draw_log_series` - a training log's per-step
  curves (e.g. the auto-mask share of the shipped checkpoints' pose stage, ``log_stage1.csv``).
* :func:`draw_intervals` - differences between ablation rows with their bootstrap intervals over test rooms
  (:mod:`mi_lib.experiments.statistics`).

Figures are created with pyplot and returned; nothing is shown or saved here.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from mi_lib.evaluate.metrics import (compute_ate, compute_depth_errors, evaluate_depth, median_scale,
                                     relative_poses_to_trajectory, umeyama_alignment)
from mi_lib.evaluate.figures import colorize_depth, to_hwc
from mi_lib.lessons.common import image_array, sample_pair

__all__ = ["median_scaling_example", "draw_median_scaling", "predict_scaled", "draw_comparison", "versus_constant",
           "trajectories", "draw_trajectories", "draw_log_series", "draw_intervals"]


# ------------------------------------------------------------------------------------------- median scaling
def median_scaling_example(scale: float = 2.0, noise: float = 0.1, seed: int = 0, shape=(8, 10)) -> dict:
    """A hand-made GT (a wall sloping from 1 m to 4 m, (H, W)) and a prediction ``scale * gt * exp(noise * n)``.

    Returns {"gt", "pred" (H, W) arrays, "ratio" median(gt)/median(pred), "raw" errors of pred, "scaled" errors of
    ratio * pred} (errors as :func:`mi_lib.evaluate.metrics.compute_depth_errors`).
    """
    if not scale > 0:
        raise ValueError(f"scale must be positive; got {scale}")
    h, w = shape
    gt = np.tile(np.linspace(1.0, 4.0, w), (h, 1)) + np.linspace(0, 0.5, h)[:, None]
    n = np.random.default_rng(seed).standard_normal(gt.shape)
    pred = scale * gt * np.exp(noise * n)
    ratio = median_scale(gt, pred)
    return {"gt": gt, "pred": pred, "ratio": ratio, "raw": compute_depth_errors(gt, pred),
            "scaled": compute_depth_errors(gt, ratio * pred)}


def draw_median_scaling(scale: float = 2.0, noise: float = 0.1, seed: int = 0, figsize=(9, 3.5)):
    """Predicted vs GT depth before and after median scaling, AbsRel and d1 in the titles."""
    import matplotlib.pyplot as plt
    ex = median_scaling_example(scale, noise, seed)
    gt, pred, r = ex["gt"].ravel(), ex["pred"].ravel(), ex["ratio"]
    fig, axes = plt.subplots(1, 2, figsize=figsize)
    hi = max(gt.max(), pred.max(), (r * pred).max()) * 1.05
    for ax, p, key, name in ((axes[0], pred, "raw", "raw prediction"),
                             (axes[1], r * pred, "scaled", f"median scaled (x{r:.3f})")):
        ax.scatter(gt, p, s=8, alpha=0.7)
        ax.plot([0, hi], [0, hi], color="0.5", ls="--", lw=1, label="pred = gt")
        e = ex[key]
        ax.set_title(f"{name}\nAbsRel {e['abs_rel']:.3f}, d1 {e['a1']:.2f}", fontsize=9)
        ax.set_xlabel("ground truth (m)")
        ax.set_ylabel("prediction (m)")
        ax.set_xlim(0, hi), ax.set_ylim(0, hi)
        ax.set_aspect("equal")
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(f"global scale {scale:g}, log-noise {noise:g}", fontsize=10)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- qualitative
@torch.no_grad()
def predict_scaled(model, sample: dict, protocol) -> tuple[np.ndarray, float, dict]:
    """One sample's prediction at the GT resolution, median scaled under ``protocol`` (as evaluate_depth_model does).

    Returns (pred (H, W) metres after scaling and clamping to the caps, ratio, errors dict).
    """
    img = sample[("color", 0, 0)][None]  # (1, 3, H, W)
    gt = sample.get("depth_gt_full", sample["depth_gt"])[0]  # (H, W)
    pred = model.eval().predict_depth(img)
    pred = F.interpolate(pred, gt.shape, mode="bilinear", align_corners=False)[0, 0]
    crop = protocol.crop_at(*gt.shape)  # the protocol's 640x480 crop at the GT's size, or None
    err, ratio = evaluate_depth(gt, pred, protocol.min_depth, protocol.max_depth, crop, protocol.median_scaling)
    scaled = np.clip(pred.numpy() * ratio, protocol.min_depth, protocol.max_depth)
    return scaled, ratio, err


def draw_comparison(index: int, dataset, models: dict, protocol, figsize=None):
    """Image / median-scaled depth of every model in ``models`` ({name: model}) / GT for ``dataset[index]``.

    Depths share one colour range (the GT's 2-98th percentiles); each title gives that image's AbsRel.
    """
    import matplotlib.pyplot as plt
    if not 0 <= int(index) < len(dataset):
        raise ValueError(f"index must be in [0, {len(dataset)}); got {index}")
    s = dataset[int(index)]
    gt = to_hwc(s.get("depth_gt_full", s["depth_gt"]))
    lo, hi = np.percentile(gt[gt > 0], [2, 98]) if (gt > 0).any() else (0.0, 1.0)
    panels = [(image_array(s[("color", 0, 0)]), "image")]
    for name, model in models.items():
        pred, _, err = predict_scaled(model, s, protocol)
        panels.append((colorize_depth(pred, lo, hi), f"{name}\nAbsRel {err['abs_rel']:.3f}"))
    panels.append((colorize_depth(gt, lo, hi), f"ground truth\n{lo:.1f}-{hi:.1f} m"))
    fig, axes = plt.subplots(1, len(panels), figsize=figsize or (2.6 * len(panels), 2.6), squeeze=False)
    for ax, (im, title) in zip(axes[0], panels):
        ax.imshow(im)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    scene = s.get("scene", "")
    fig.suptitle(f"test sample {int(index)}" + (f" ({scene})" if scene else ""), fontsize=10)
    fig.tight_layout()
    return fig


def versus_constant(abs_rel: float, constant_abs_rel: float, name: str = "model", tol: float = 0.01) -> str:
    """One honest sentence comparing an AbsRel with the constant-depth reference's; differences within ``tol``
    (relative) are called a tie, since the reference itself is exactly what a collapsed network predicts."""
    rel = (abs_rel - constant_abs_rel) / constant_abs_rel
    if abs(rel) <= tol:
        return (f"{name}: AbsRel {abs_rel:.3f} vs constant depth {constant_abs_rel:.3f} - a tie (within "
                f"{tol * 100:.0f} %): no usable depth structure beyond the global scale")
    word = "better" if rel < 0 else "worse"
    return f"{name}: AbsRel {abs_rel:.3f} vs constant depth {constant_abs_rel:.3f} - {abs(rel) * 100:.0f} % {word}"


# ---------------------------------------------------------------------------------------------- odometry
@torch.no_grad()
def trajectories(model, seq) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) camera-to-world trajectories (N+1, 4, 4) of one sequence, chained from the frame-to-frame
    ``T_src_tgt`` = T_c(j+1)_cj (GT: ("T_gt", 1); prediction: the model's final composed pose, Eq. 15)."""
    model = model.eval()
    rel_gt, rel_pred = [], []
    for s in seq:
        p = sample_pair(s)
        depth = model.depth_forward(p["target"])[("depth", 0, 0)]
        out = model.pose_net(p["target"], p["source"], torch.tensor([True]), depth, p["K"], p["inv_K"])
        rel_gt.append(p["T_gt"][0].double().numpy())
        rel_pred.append(out["T"][0].double().numpy())
    return relative_poses_to_trajectory(rel_gt), relative_poses_to_trajectory(rel_pred)


def draw_trajectories(seqs, preds: dict, figsize=None):
    """Top view (x, z) of the GT camera path and each model's Sim(3)-aligned predicted path, one panel per sequence.

    ``seqs``: one sequence (a list of samples) or a list of them; the GT path is chained from their ``("T_gt", 1)``.
    ``preds``: {model name: one (N+1, 4, 4) predicted camera-to-world trajectory per sequence (:func:`trajectories`'s
    second output), or the trajectory itself for one sequence}. Each legend gives that sequence's ATE
    (:func:`mi_lib.evaluate.metrics.compute_ate`, as :func:`mi_lib.evaluate.protocols.evaluate_poses` computes it; its table prints the
    mean over the sequences). A model keeps its colour in every panel (C1, C2, ... in the order of ``preds``).
    """
    import matplotlib.pyplot as plt
    if seqs and isinstance(seqs[0], dict):
        seqs, preds = [seqs], {name: [p] for name, p in preds.items()}
    if not seqs:
        raise ValueError("draw_trajectories: no sequence")
    if any(len(p) != len(seqs) for p in preds.values()):
        raise ValueError(f"draw_trajectories: need one predicted trajectory per sequence ({len(seqs)}) for each model")
    fig, axes = plt.subplots(1, len(seqs), figsize=figsize or (4.2 * len(seqs), 4.0), squeeze=False)
    for j, (ax, seq) in enumerate(zip(axes[0], seqs)):
        g = relative_poses_to_trajectory([s[("T_gt", 1)].double().numpy() for s in seq])[:, :3, 3]  # (N+1, 3)
        ax.plot(g[:, 0], g[:, 2], marker="o", ms=3, color="k", label="ground truth")
        ax.plot(g[0, 0], g[0, 2], "k*", ms=10)
        for k, (name, pred) in enumerate(preds.items()):
            p = np.asarray(pred[j])[:, :3, 3]
            R, t, sc = umeyama_alignment(p.T, g.T, with_scale=True)
            a = (sc * (R @ p.T)).T + t  # the aligned path, drawn
            ate = compute_ate(g, p)  # the same alignment's RMSE
            ax.plot(a[:, 0], a[:, 2], marker=".", color=f"C{k + 1}", label=f"{name} (ATE {ate * 100:.1f} cm)")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        scene = seq[0].get("scene", "") if seq else ""
        ax.set_title(f"{scene + ': ' if scene else ''}{len(seq)} steps, Sim(3)-aligned", fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- training logs
def draw_log_series(series: dict, column: str = "automask_frac", dashed=(), ylabel=None, title="", figsize=(7, 3.5)):
    """One line per run of ``series`` ({name: :func:`train_log_series` output}) of ``column`` against the step;
    runs named in ``dashed`` are drawn dashed. Each label gives the final value."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=figsize)
    for k, (name, s) in enumerate(series.items()):
        ax.plot(s["step"], s[column], color=f"C{k + 1}", lw=1.2, ls="--" if name in dashed else "-",
                label=f"{name} (step {int(s['step'][-1])}: {s[column][-1]:.2f})")
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel or column)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- seeds and rooms
def draw_intervals(panels: dict, xlabel: str = "difference in AbsRel", figsize=(9, 3.2)):
    """One panel per entry: each comparison's AbsRel difference (dot; red where the whole interval is below 0) with
    its 95 % bootstrap interval over test rooms (bar); left of the dashed zero line = the first row is better.

    panels: {title: {label: {"diff", "lo", "hi"}}} (:func:`mi_lib.experiments.statistics.bootstrap_diff`).
    """
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(panels), figsize=figsize, sharex=True, squeeze=False)
    for ax, (title, rows) in zip(axes[0], panels.items()):
        names = list(rows)
        for y, n in enumerate(names):
            r = rows[n]
            ax.plot([r["lo"], r["hi"]], [y, y], color="C0", lw=3, solid_capstyle="butt")
            ax.plot(r["diff"], y, "o", color="C3" if r["hi"] < 0 else "0.3")
        ax.axvline(0.0, color="k", ls="--", lw=1)
        ax.set_yticks(range(len(names)), names)
        ax.set_ylim(-0.6, len(names) - 0.4)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
    fig.tight_layout()
    return fig

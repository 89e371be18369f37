"""Notebook 06, residual pose estimation (MonoIndoor Sec. 3.3, Eq. 12-15; ``mi_lib.networks.residual_pose``).

Conventions (``mi_lib.networks.residual_pose``): ``A_0 = T_src_tgt`` from the initial PoseNet, residual ``A_i = T_vi_tgt``,
final ``T_src_tgt = A_0 @ A_1 @ ... @ A_k``; view ``V_1 = warp(I_src, D_t, A_0)``, ``V_{i+1} = warp(V_i, D_t, A_i)``.

Data, metrics and figures only. The stage loop (views, composition, errors), the exact residuals of the worked
example, the trained model's stages and their means over pairs, and ``ResidualPoseNet.forward`` with its detach are
written in the notebook's cells (checked there against ``mi_lib.networks.residual_pose``). Here:

* :func:`load_pairs`: (target, source) pairs of the synthetic world with GT depth, K and ``T_gt``.
* :func:`spoil`: a known pose error ``E(s)`` (the worked example spoils ``A_0 = T_gt @ E``).
* :func:`pose_errors`: rotation, translation and translation-direction error of a pose against the GT.
* :func:`format_stats`, :func:`format_preset_stats`: the cells' stage statistics as text tables.
* :func:`automask_summary`: start, end and take-off step of a training log's auto-mask share (the shipped
  checkpoints' pose stage, ``log_stage1.csv``, read with :func:`mi_lib.lessons.n08_evaluation.train_log_series`).
* :func:`draw_stage` (widget: stage): target, a stage's synthesized view, its error map, and the error curves.
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.geometry import axis_angle_to_matrix, invert_pose, make_T, rotation_angle_deg
from mi_lib.losses import photometric_error
from mi_lib.lessons.common import sample_pair

__all__ = ["load_pairs", "spoil", "pose_errors", "draw_stage", "format_stats", "format_preset_stats",
           "automask_summary"]


def load_pairs(height: int = 96, width: int = 128, indices=None, split: str = "test", num_scenes: int = 4,
               frames_per_scene: int = 8, seed: int = 0, mode: str = "handheld", stride: int | None = None) -> list:
    """(target 0, source +1) pairs of the synthetic world (trajectory ``mode``, frames ``stride`` apart; the
    hand-held world by default), each a batch of one.

    ``indices``: item indices of ``SyntheticDataset(split, ..., frame_ids=(0, 1))``; None = the single pair with the
    largest GT rotation. Each pair: :func:`mi_lib.lessons.common.sample_pair` ({"target", "source": (1, 3, H, W),
    "depth": (1, 1, H, W) GT metres, "K", "inv_K": (1, 4, 4), "T_gt": (1, 4, 4) T_src_tgt}) plus "later": (1,) bool,
    "index", "scene", "rot_gt_deg"."""
    ds = SyntheticDataset(split, num_scenes=num_scenes, frames_per_scene=frames_per_scene, height=height, width=width,
                          seed=seed, frame_ids=(0, 1), mode=mode, stride=stride)
    if indices is None:
        rots = []
        for i in range(len(ds)):
            si, k = ds.locate(i)
            rots.append(float(rotation_angle_deg(np.linalg.inv(ds.pose(si, k + 1)) @ ds.pose(si, k))))
        indices = [int(np.argmax(rots))]
    pairs = []
    for index in indices:
        s = ds[int(index)]
        p = sample_pair(s)
        pairs.append({**p, "later": torch.tensor([True]), "index": int(index), "scene": s["scene"],
                      "rot_gt_deg": float(rotation_angle_deg(p["T_gt"].double())[0])})
    return pairs


def spoil(rot_deg: float = 4.0, trans_cm: float = 4.0, axis=(0.3, 1.0, 0.1), direction=(1.0, 0.0, 0.3),
          s: float = 1.0) -> torch.Tensor:
    """The error ``E(s)`` (1, 4, 4): rotation ``s * rot_deg`` about ``axis`` and translation ``s * trans_cm`` along
    ``direction``; E(0) = I, E(1) = E."""
    ax = torch.tensor(axis, dtype=torch.float32)
    dr = torch.tensor(direction, dtype=torch.float32)
    aa = ax / ax.norm() * np.radians(rot_deg) * s
    t = dr / dr.norm() * trans_cm / 100.0 * s
    return make_T(axis_angle_to_matrix(aa[None]), t[None])


def pose_errors(T: torch.Tensor, T_gt: torch.Tensor) -> tuple:
    """(rotation error deg, translation error cm, translation direction error deg) of T against T_gt, (1, 4, 4)."""
    T, T_gt = T.double(), T_gt.double()
    R = (invert_pose(T_gt) @ T)[0, :3, :3]
    # atan2(sin, cos) rather than acos(cos): exact near 0 deg, where float32 round-off would read ~0.03 deg
    sin = torch.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]).norm() / 2
    rot = torch.rad2deg(torch.atan2(sin, (R.trace() - 1) / 2))
    t, tg = T[0, :3, 3], T_gt[0, :3, 3]
    tdir = torch.atan2(torch.linalg.cross(t, tg).norm(), torch.dot(t, tg))
    return float(rot), float((t - tg).norm() * 100), float(torch.rad2deg(tdir))


def format_stats(stats: dict) -> str:
    """Stage statistics -> text table, one row per stage. ``stats`` (notebook 06's ``model_stage_stats``): {"rot_err",
    "trans_dir_err", "photo_once", "photo": (k+1,) means per stage, "gt_photo", "identity_photo": float, optionally
    "rot_gt": float, the mean GT rotation (the identity pose's rotation error)}."""
    lines = [f"{'stage':<18}{'rot err (deg)':>14}{'t dir err (deg)':>17}{'photo (once)':>14}{'photo (V_i+1)':>15}"]
    for i in range(len(stats["rot_err"])):
        name = "0: initial A_0" if i == 0 else f"{i}: + residual {i}"
        lines.append(f"{name:<18}{stats['rot_err'][i]:>14.3f}{stats['trans_dir_err'][i]:>17.2f}"
                     f"{stats['photo_once'][i]:>14.4f}{stats['photo'][i]:>15.4f}")
    lines.append(f"{'GT pose, GT depth':<18}{'':>14}{'':>17}{stats['gt_photo']:>14.4f}")
    rot_id = f"{stats['rot_gt']:>14.3f}" if "rot_gt" in stats else f"{'':>14}"  # identity: error = the GT rotation
    lines.append(f"{'identity (no warp)':<18}{rot_id}{'':>17}{stats['identity_photo']:>14.4f}")
    return "\n".join(lines)


def format_preset_stats(stats: dict) -> str:
    """{name: stage statistics (as :func:`format_stats`, with "rot_gt")} -> text table, one row per model: its number
    of residual blocks, the photometric error (single warp) of the initial pose A_0 and of the final pose, and the
    final pose's rotation and translation-direction errors; last row the mean GT rotation (the identity pose's
    rotation error). The translation-direction error is printed in whole degrees: its second decimal moves with the
    CPU's float32 kernels (issue 33: 67.575 vs 67.574 under ATEN_CPU_CAPABILITY=default)."""
    lines = [f"{'model':<12}{'residual':>9}{'photo A_0':>11}{'photo final':>13}{'rot err (deg)':>15}"
             f"{'t dir err (deg)':>17}"]
    for name, st in stats.items():
        lines.append(f"{name:<12}{len(st['rot_err']) - 1:>9}{st['photo_once'][0]:>11.4f}{st['photo_once'][-1]:>13.4f}"
                     f"{st['rot_err'][-1]:>15.3f}{st['trans_dir_err'][-1]:>17.0f}")
    first = next(iter(stats.values()))
    lines.append(f"{'GT pose':<12}{'':>9}{'':>11}{first['gt_photo']:>13.4f}")
    lines.append(f"{'identity':<12}{'':>9}{'':>11}{first['identity_photo']:>13.4f}{first['rot_gt']:>15.3f}")
    return "\n".join(lines)


def automask_summary(series: dict, column: str = "automask_frac", window: int = 10, run: int = 4,
                     threshold: float = 0.3) -> dict:
    """A training log's auto-mask share (``series``: :func:`mi_lib.lessons.n08_evaluation.train_log_series`
    output) in four numbers: {"first": mean of the first ``window`` logged values, "end": the last value, "last":
    mean of the last ``window``, "takeoff": the first step at which the mean of the ``run`` values logged up to it
    is below ``threshold`` (None if it never is)}.

    About 0.5 means the unwarped source matches the target as often as the warped one (a pose that has not learned
    the motion); a take-off is the pose network starting to explain the frames."""
    steps, v = np.asarray(series["step"]), np.asarray(series[column], dtype=float)
    if len(v) < max(window, run):
        raise ValueError(f"need at least {max(window, run)} logged values, got {len(v)}")
    rolling = np.convolve(v, np.ones(run) / run, mode="valid")  # rolling[i]: mean of v[i : i + run]
    below = np.flatnonzero(rolling < threshold)
    return {"first": float(v[:window].mean()), "end": float(v[-1]), "last": float(v[-window:].mean()),
            "takeoff": int(steps[below[0] + run - 1]) if below.size else None}


def draw_stage(data: dict, stage: int = 0, figsize=(13, 3.4)):
    """The target, the synthesized view ``V_{stage+1}`` (warp of warps, the next residual net's input), its per-pixel
    photometric error (Eq. 3) over the mask, and the errors of all stages (marker: this stage; ``stage`` is clipped to
    the stages there are) against the GT-pose reference: photometric (left axis) and rotation error (right axis).

    ``data`` (notebook 06's ``run_stages``): {"stages": [{"view" (1, 3, H, W), "photo", "photo_once", "rot_err"}, ...],
    "target" (1, 3, H, W), "mask" (1, 1, H, W) where the source sees the target, "gt_photo", optionally "label"}."""
    import matplotlib.pyplot as plt
    stages = data["stages"]
    i = int(np.clip(stage, 0, len(stages) - 1))
    st = stages[i]
    fig, axes = plt.subplots(1, 4, figsize=figsize, gridspec_kw={"width_ratios": [1, 1, 1, 1.3]})
    axes[0].imshow(data["target"][0].permute(1, 2, 0).numpy())
    axes[0].set_title("target I_t", fontsize=9)
    axes[1].imshow(st["view"][0].permute(1, 2, 0).clamp(0, 1).numpy())
    axes[1].set_title(f"stage {i}: V_{i + 1} (uses A_0..A_{i})", fontsize=9)
    err = photometric_error(st["view"], data["target"])[0, 0] * data["mask"][0, 0]
    axes[2].imshow(err.numpy(), cmap="inferno", vmin=0, vmax=0.3)
    axes[2].set_title(f"error: {st['photo']:.4f} (GT pose {data['gt_photo']:.4f})", fontsize=9)
    for ax in axes[:3]:
        ax.axis("off")
    x = np.arange(len(stages))
    ax = axes[3]
    ax.plot(x, [s["photo"] for s in stages], "o-", color="tab:blue", label="photometric, V_i+1")
    ax.plot(x, [s["photo_once"] for s in stages], "s--", color="tab:cyan", label="photometric, warp once with T_i")
    ax.axhline(data["gt_photo"], color="tab:blue", ls=":", lw=1, label="GT pose")
    ax.plot([i], [st["photo"]], "o", ms=12, mfc="none", mec="k")
    ax.set_xlabel("stage i")
    ax.set_ylabel("mean photometric error")
    ax.set_xticks(x)
    rx = ax.twinx()
    rx.plot(x, [s["rot_err"] for s in stages], "^-", color="tab:red", label="rotation error")
    rx.set_ylabel("rotation error vs GT (deg)", color="tab:red")
    rx.set_ylim(0, 1.25 * max(max(s["rot_err"] for s in stages), 1e-3))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = rx.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="lower left")
    ax.set_title(data.get("label", ""), fontsize=9)
    fig.tight_layout()
    return fig


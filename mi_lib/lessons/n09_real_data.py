"""Figures and tables of notebook 09 (real data: NYUv2, EuRoC, 7-Scenes, TUM; MonoIndoor Sec. 4).

* :func:`protocol_table`, :func:`experiment_table`, :func:`seven_scenes_table` - the evaluation protocols of
  :mod:`mi_lib.data.registry`, the shipped GPU experiment files and the paper's Table 5, as text tables.
* :func:`real_sources` - which sample folders of real frames are present (the notebook runs without them).
* :func:`tum_pair`, :func:`draw_gt_warp` - a real TUM pair as a sample, and the figure of its GT warp (Eq. 2, 4;
  the notebook computes the warp and the photometric errors, Eq. 3).
* :func:`draw_real_prediction` - a trained model on one real frame (the notebook's ``real_depth_eval``), median
  scaled against the GT, next to the constant-depth reference.
* :func:`draw_point_clouds` - coloured point clouds of a room (``room.ply`` of ``python -m mi_lib.experiments.own_room``, the
  Kinect's) side by side from any azimuth / elevation (the rotatable 3-D view); :func:`draw_depth_maps` - the depth
  maps the command wrote; :func:`motion_table` - its motion measurements.
"""
from __future__ import annotations

import os

import numpy as np

from mi_lib.data.common import make_sample
from mi_lib.config.loading import resolve
from mi_lib.data.io import read_rgb
from mi_lib.data.registry import get_protocol, PAPER_TABLES
from mi_lib.evaluate.figures import depth_panel
from mi_lib.geometry import rotation_angle_deg

__all__ = ["protocol_table", "experiment_table", "seven_scenes_table", "real_sources", "tum_pair", "draw_gt_warp",
           "draw_real_prediction", "REAL_SOURCES", "draw_point_clouds", "draw_depth_maps", "motion_table"]

#: sample folders of real frames beside the project (shared/data/real; development and CI only), with what they hold
REAL_SOURCES = {"tum_fr1_xyz": "TUM RGB-D freiburg1_xyz, 16 frames, Kinect depth + mocap poses",
                "7scenes_redkitchen": "7-Scenes redkitchen, 20 frames, Kinect depth + KinectFusion poses",
                "nyu_raw_slambook2_dining": "NYUv2-style dining room, 5 frames with poses (slambook2)",
                "euroc_v1_01_micro": "EuRoC V1_01, 5 cam0 frames in the mav0 layout, GT poses, no depth",
                "open3d_single_frames": "single RGB-D frames in TUM / NYU raw / SUN RGB-D encodings, no poses"}


# ------------------------------------------------------------------------------------------------ tables
def protocol_table(names=("nyu", "euroc", "7scenes", "tum", "synthetic"), height: int = 256,
                   width: int = 320) -> str:
    """One line per dataset: depth caps, crop (at 640x480 and scaled to ``height`` x ``width``), median scaling."""
    lines = [f"{'dataset':<10} {'caps (m)':>10} {'crop y0,y1,x0,x1 @640x480':>26} {f'@{width}x{height}':>18} "
             f"{'median':>7}  note"]
    for n in names:
        p = get_protocol(n)
        crop = ",".join(map(str, p.crop)) if p.crop else "none"
        at = ",".join(map(str, p.crop_at(height, width))) if p.crop else "none"
        lines.append(f"{n:<10} {f'{p.min_depth:g}-{p.max_depth:g}':>10} {crop:>26} {at:>18} "
                     f"{'yes' if p.median_scaling else 'no':>7}  {p.note}")
    return "\n".join(lines)


def experiment_table(names=("nyu_full", "euroc_full", "7scenes_finetune")) -> str:
    """The resolved experiment files: data, resolution, preset, schedule, batch, output and initialisation."""
    lines = [f"{'experiment':<18} {'data':<8} {'HxW':>8} {'preset':<7} {'epochs':>6} {'lr':>7} {'decay@':>7} "
             f"{'batch':>5}  out_dir / init_from"]
    for n in names:
        c = resolve(None, n)
        t = c.train
        decay = ",".join(map(str, t.lr_decay_epochs)) or "-"
        init = f" <- {t.init_from}" if t.init_from else ""
        lines.append(f"{n:<18} {c.data.name:<8} {f'{c.data.height}x{c.data.width}':>8} {c.preset:<7} "
                     f"{t.epochs:>6} {t.lr:>7.0e} {decay:>7} {t.batch_size:>5}  {t.out_dir}{init}")
    return "\n".join(lines)


def seven_scenes_table() -> str:
    """The paper's Table 5 (7-Scenes, AbsRel / d1 before and after fine-tuning from NYUv2) pivoted by scene."""
    t = PAPER_TABLES["7scenes"]
    cols = [(m, ft) for m in ("Bian et al.", "MonoIndoor") for ft in ("before", "after")]
    head = "".join(f"{(m.split()[0] + ' ' + ft):>18}" for m, ft in cols)
    lines = ["AbsRel / d1 per scene (fine-tuned from NYUv2)", f"{'scene':<11}{head}"]
    for scene in dict.fromkeys(k.split()[0] for k in t):
        vals = [t[f"{scene} {m} {ft} FT"] for m, ft in cols]
        lines.append(f"{scene:<11}" + "".join(f"{v['abs_rel']:>12.3f}/{v['a1']:.3f}" for v in vals))
    return "\n".join(lines)


def real_sources(root) -> dict:
    """{name: description} of the sample folders present under ``root`` (empty when ``root`` is absent)."""
    if root is None or not os.path.isdir(root):
        return {}
    return {k: v for k, v in REAL_SOURCES.items() if os.path.isdir(os.path.join(root, k))}


# ---------------------------------------------------------------------------------------------- GT warp
def tum_pair(seq, target: int, source: int, height: int = 256, width: int = 320) -> dict:
    """Frames ``target`` (id 0) and ``source`` (id 1) of a loaded TUM :class:`~mi_lib.data.sequence.Sequence` as a
    sample (:func:`mi_lib.data.common.make_sample`) at ``height`` x ``width`` (multiples of 32; K scaled to match):
    ("color", f, 0), ("K", 0), "depth_gt" (target), ("T_gt", 1)."""
    n = len(seq)
    if not (0 <= target < n and 0 <= source < n):
        raise ValueError(f"frame indices must be in [0, {n}); got target {target}, source {source}")
    if seq.poses is None or seq.depth is None:
        raise ValueError(f"sequence {seq.name} needs depth and GT poses for the GT warp")
    frames = {0: read_rgb(seq.rgb[target]), 1: read_rgb(seq.rgb[source])}
    depth = seq.depth_reader(seq.depth[target])
    return make_sample(frames, seq.K, height, width, 1, depth_gt=depth,
                       poses_c2w={0: seq.poses[target], 1: seq.poses[source]})


def draw_gt_warp(s: dict, r: dict, name: str, target: int, source: int, figsize=(13, 5.2)):
    """Target, source, GT-warped source, and the photometric error maps without / with the warp.

    ``s``: the pair (:func:`tum_pair`); ``r``: the notebook's GT-warp result {"warped" (3, H, W), "mask" (H, W) bool,
    "err_identity", "err_warp" (H, W), "identity", "warp" (their means over the mask)}."""
    import matplotlib.pyplot as plt
    T = s[("T_gt", 1)]
    move = f"{float(T[:3, 3].norm()) * 100:.1f} cm, {float(rotation_angle_deg(T)):.1f} deg"
    hwc = lambda x: np.clip(x.permute(1, 2, 0).numpy(), 0, 1)  # noqa: E731
    m = r["mask"].numpy()
    fig, axes = plt.subplots(2, 3, figsize=figsize)
    axes[0, 0].imshow(hwc(s[("color", 0, 0)])), axes[0, 0].set_title(f"target: frame {int(target)}")
    axes[0, 1].imshow(hwc(s[("color", 1, 0)])), axes[0, 1].set_title(f"source: frame {source} ({move})")
    axes[0, 2].imshow(hwc(r["warped"]) * m[..., None]), axes[0, 2].set_title("source warped with GT depth + pose")
    vmax = 0.3
    axes[1, 0].imshow(np.where(m, r["err_identity"].numpy(), 0), cmap="inferno", vmin=0, vmax=vmax)
    axes[1, 0].set_title(f"rho(target, source): {r['identity']:.4f}")
    axes[1, 1].imshow(np.where(m, r["err_warp"].numpy(), 0), cmap="inferno", vmin=0, vmax=vmax)
    axes[1, 1].set_title(f"rho(target, warped): {r['warp']:.4f}")
    axes[1, 2].imshow(m, cmap="gray"), axes[1, 2].set_title(f"evaluated pixels ({m.mean() * 100:.0f} %)")
    for ax in axes.ravel():
        ax.axis("off")
        ax.title.set_fontsize(9)
    fig.suptitle(f"{name}: GT warp (Eq. 2, 4), photometric error rho (Eq. 3, SSIM + L1)", fontsize=10)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------ model on real
def draw_real_prediction(result: dict, depth: np.ndarray, name: str = "full", figsize=(12, 3)):
    """Image / median-scaled prediction / GT / relative error of a model on one real frame.

    ``result``: {"image" (H0, W0, 3) float, "pred" (H0, W0) metres scaled and clamped, "ratio", "model" and
    "constant_depth" errors} (the notebook's ``real_depth_eval``); ``depth`` (H0, W0) GT metres."""
    e, c = result["model"], result["constant_depth"]
    titles = ["real frame", f"{name} (x{result['ratio']:.2f}), AbsRel {e['abs_rel']:.3f}",
              f"GT (constant: AbsRel {c['abs_rel']:.3f})", "|pred - gt| / gt"]
    return depth_panel(result["image"], result["pred"], depth, titles=titles, figsize=figsize)


# ------------------------------------------------------------------------------------------ your own room
def draw_point_clouds(clouds: dict, azim: float = -75.0, elev: float = 15.0, max_points: int = 6000,
                      figsize=(12, 5)):
    """Coloured point clouds side by side, each from azimuth ``azim`` / elevation ``elev`` (degrees), on shared
    equal axes (a room's shape is not stretched and the panels compare).

    clouds: {title: (xyz (P, 3) metres in a camera frame: x right, y down, z forward, drawn with up = -y,
    rgb (P, 3) uint8)}. At most ``max_points`` evenly spaced points of each are drawn (deterministic)."""
    import matplotlib.pyplot as plt
    picked = {}
    for name, (xyz, rgb) in clouds.items():
        idx = np.unique(np.linspace(0, len(xyz) - 1, min(max_points, len(xyz))).round().astype(int))
        picked[name] = (xyz[idx] * [1, -1, 1], rgb[idx] / 255.0, len(xyz))  # y down -> up
    allp = np.concatenate([p for p, _, _ in picked.values()])
    lo, hi = np.percentile(allp, 1, axis=0), np.percentile(allp, 99, axis=0)
    mid, half = (lo + hi) / 2, float((hi - lo).max()) / 2
    fig = plt.figure(figsize=figsize)
    for k, (name, (p, c, n)) in enumerate(picked.items()):
        ax = fig.add_subplot(1, len(picked), k + 1, projection="3d")
        ax.scatter(p[:, 0], p[:, 2], p[:, 1], c=c, s=2, depthshade=False, linewidths=0)
        ax.view_init(elev=elev, azim=azim)
        ax.set(xlim=(mid[0] - half, mid[0] + half), ylim=(mid[2] - half, mid[2] + half),
               zlim=(mid[1] - half, mid[1] + half), xlabel="x (m)", ylabel="z, forward (m)", zlabel="up (m)")
        ax.set_title(f"{name}\n{n} points ({len(p)} drawn)", fontsize=10)
    return fig


def draw_depth_maps(folder, count: int = 4, figsize=(12, 2.6)):
    """The first ``count`` colour depth maps (``*_depth.png``) an own_room run wrote into ``folder`` (its depth/)."""
    import matplotlib.pyplot as plt
    files = sorted(p for p in os.listdir(folder) if p.endswith("_depth.png"))
    files = [files[i] for i in np.unique(np.linspace(0, len(files) - 1, min(count, len(files))).round().astype(int))]
    fig, axes = plt.subplots(1, len(files), figsize=figsize, squeeze=False)
    for ax, f in zip(axes[0], files):
        ax.imshow(read_rgb(os.path.join(folder, f)))
        ax.set_title(f.replace("_depth.png", ""), fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    return fig


def motion_table(report: dict) -> str:
    """The motion measurements of an own_room ``report.json`` (one row per frame gap) as a text table, the chosen gap
    marked."""
    head = f"{'gap':>4} {'pairs':>6} {'rotation (deg)':>15} {'parallax (px)':>14} {'matches':>8}"
    rows = [f"{m['gap']:>4} {m['pairs']:>6} {m['rotation_deg']:>15.2f} {m['parallax_px']:>14.2f} {m['matches']:>8}"
            + ("  <- chosen" if m["gap"] == report["gap"] else "") for m in report["motion"]]
    return "\n".join([head, *rows])

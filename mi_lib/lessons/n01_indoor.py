"""Notebook 01, the indoor problem (MonoIndoor Sec. 1 and Sec. 3.1): browse the synthetic world and plot the two
indoor challenges, (i) the depth range varies a lot across scenes and frames, (ii) hand-held motion rotates a lot.

Presentation code only: widget callbacks and figures. The notebook's cells compute the numbers (the teaser's warp and
errors, the statistics of :mod:`mi_lib.data.stats`); the frames come from
:class:`mi_lib.data.synthetic.dataset.SyntheticDataset`. Every ``draw_*`` returns a matplotlib Figure (nothing is shown); the
notebook makes the widgets with :func:`mi_lib.lessons.widgets.figure_widget`.
"""
from __future__ import annotations

import numpy as np

from mi_lib.data import stats
from mi_lib.data.synthetic.trajectory import MODES
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.geometry import rotation_angle_deg
from mi_lib.lessons.common import image_array

__all__ = ["IndoorWorld", "draw_floor_plan", "plot_depth_ranges", "plot_rotation", "plot_motion",
           "draw_view_synthesis", "MODE_COLORS", "FIG_DPI"]

MODE_COLORS = {"handheld": "tab:orange", "mav": "tab:green", "driving": "tab:blue", "walkthrough": "tab:purple"}
FIG_DPI = 80  # figures are mostly image panels: 80 dpi keeps the executed notebooks small
FIXED_VMAX = 10.0  # metres: one colour scale for every room in the browser (a hall is ~10 m deep)


def _plt():
    import matplotlib.pyplot as plt
    return plt


def draw_floor_plan(ax, scene, poses: np.ndarray, k: int | None = None, color: str = "tab:orange", label=None):
    """Top view of a room on ``ax``: walls, furniture footprints (grey), the camera path of ``poses`` (N, 4, 4)
    camera-to-world and, if ``k`` is given, the camera of frame k with its viewing direction."""
    from matplotlib.patches import Rectangle
    Lx, Ly = scene.size[:2]
    ax.add_patch(Rectangle((0, 0), Lx, Ly, fill=False, lw=1.5, color="k"))
    for lo, hi, kind in zip(scene.box_lo, scene.box_hi, scene.kinds):
        if kind == "poster":
            continue
        ax.add_patch(Rectangle(lo[:2], *(hi[:2] - lo[:2]), color="0.6" if kind != "pillar" else "0.35", alpha=0.5,
                               lw=0))
    p = poses[:, :3, 3]
    ax.plot(p[:, 0], p[:, 1], "-", color=color, lw=1.2, label=label)
    if k is not None:
        fwd = poses[k, :3, 2]
        L = 0.12 * max(Lx, Ly)
        ax.plot(p[k, 0], p[k, 1], "o", color="k", ms=4)
        ax.annotate("", xy=(p[k, 0] + L * fwd[0], p[k, 1] + L * fwd[1]), xytext=(p[k, 0], p[k, 1]),
                    arrowprops=dict(arrowstyle="->", color="k", lw=1.2))
    ax.set_xlim(-0.05 * Lx, 1.05 * Lx)
    ax.set_ylim(-0.05 * Ly, 1.05 * Ly)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


class IndoorWorld:
    """The synthetic scenes of one split, seen along every trajectory mode (one SyntheticDataset per mode; rendered
    frames are cached, so the widget redraws fast).

    Args:
        num_scenes, frames_per_scene, height, width, split, seed: as :class:`SyntheticDataset`.
        modes: trajectory modes to build.
    """

    def __init__(self, num_scenes: int = 6, frames_per_scene: int = 16, height: int = 96, width: int = 128,
                 split: str = "train", seed: int = 0, modes=MODES):
        self.modes = tuple(modes)
        self.datasets = {m: SyntheticDataset(split, num_scenes=num_scenes, frames_per_scene=frames_per_scene,
                                             height=height, width=width, mode=m, seed=seed) for m in self.modes}
        self.num_scenes, self.frames_per_scene = num_scenes, frames_per_scene

    # ------------------------------------------------------------------------------------------- tables
    def scene_table(self) -> str:
        """One line per scene: name, size parameter t, room extents, number of furniture boxes."""
        ds = self.datasets[self.modes[0]]
        lines = [f"{'scene':<11}{'t':>6}  {'room L x W x H (m)':<20}{'boxes':>6}"]
        for i in range(self.num_scenes):
            s = ds.scene(i)
            size = " x ".join(f"{v:.1f}" for v in s.size)
            lines.append(f"{s.name:<11}{s.t:>6.2f}  {size:<20}{s.num_boxes:>6d}")
        return "\n".join(lines)

    # ------------------------------------------------------------------------------------------- browser
    def draw_frame(self, scene: int = 0, frame: int = 0, mode: str = "handheld", fixed_scale: bool = True):
        """Widget callback: RGB, depth colour map (metres) and the floor plan with the camera of kept frame
        ``frame`` of ``scene`` along a ``mode`` trajectory. ``fixed_scale``: colour scale 0-10 m for all rooms."""
        if mode not in self.datasets:
            raise ValueError(f"mode must be one of {self.modes}; got {mode!r}")
        ds = self.datasets[mode]
        scene = int(np.clip(scene, 0, self.num_scenes - 1))
        frame = int(np.clip(frame, 0, self.frames_per_scene - 1))
        rgb, depth = ds.frame(scene, frame)
        plt = _plt()
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.2), dpi=FIG_DPI, gridspec_kw=dict(width_ratios=[1, 1.2, 1]))
        axes[0].imshow(rgb, interpolation="nearest")
        axes[0].set_title(f"{ds.scene_name(scene)} frame {frame} ({mode})", fontsize=9)
        valid = depth > 0
        vmax = FIXED_VMAX if fixed_scale else float(depth[valid].max())
        im = axes[1].imshow(np.where(valid, depth, np.nan), cmap="magma_r", vmin=0, vmax=vmax,
                            interpolation="nearest")
        fig.colorbar(im, ax=axes[1], fraction=0.046, pad=0.03, label="depth (m)")
        axes[1].set_title(f"depth {depth[valid].min():.2f}-{depth[valid].max():.2f} m", fontsize=9)
        for ax in axes[:2]:
            ax.axis("off")
        draw_floor_plan(axes[2], ds.scene(scene), ds.trajectory(scene).poses, frame, MODE_COLORS.get(mode, "C1"))
        axes[2].set_title("top view: path and camera", fontsize=9)
        fig.tight_layout()
        return fig

    def draw_floor_plans(self, scene: int = 1):
        """The paths of every mode in one room (top view), plus their height over time."""
        plt = _plt()
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), dpi=FIG_DPI, gridspec_kw=dict(width_ratios=[1.4, 1]))
        for m in self.modes:
            ds = self.datasets[m]
            poses = ds.trajectory(scene).poses
            draw_floor_plan(axes[0], ds.scene(scene), poses, 0, MODE_COLORS.get(m, "C1"), label=m)
            axes[1].plot(poses[:, 2, 3], "-o", ms=3, color=MODE_COLORS.get(m, "C1"), label=m)
        axes[0].legend(fontsize=8, loc="upper right")
        axes[0].set_title(f"{self.datasets[self.modes[0]].scene_name(scene)}: camera paths", fontsize=9)
        axes[1].set_xlabel("kept frame")
        axes[1].set_ylabel("camera height (m)")
        axes[1].set_title("height above the floor", fontsize=9)
        fig.tight_layout()
        return fig

    def draw_pixel_motion(self, mode: str = "handheld", scene: int = 0, frame: int = 0):
        """Widget callback: for the pair (frame, frame + 1), the target image, the rotation-induced pixel motion
        |pi(K R K^-1 p) - p| and the translation parallax (``stats.pair_pixel_motion``), same colour scale."""
        if mode not in self.datasets:
            raise ValueError(f"mode must be one of {self.modes}; got {mode!r}")
        ds = self.datasets[mode]
        scene = int(np.clip(scene, 0, self.num_scenes - 1))
        frame = int(np.clip(frame, 0, self.frames_per_scene - 2))
        rgb, depth = ds.frame(scene, frame)
        T = np.linalg.inv(ds.pose(scene, frame + 1)) @ ds.pose(scene, frame)  # T_src_tgt, source frame + 1
        rot, par, valid = stats.pair_pixel_motion(depth.astype(np.float64), ds.K, T)
        angle = float(rotation_angle_deg(T))
        vmax = max(float(np.percentile(np.concatenate([rot[valid], par[valid]]), 99)), 1.0)
        plt = _plt()
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.0), dpi=FIG_DPI)
        axes[0].imshow(rgb, interpolation="nearest")
        axes[0].set_title(f"{mode} {ds.scene_name(scene)} frames {frame}->{frame + 1}\n"
                          f"{angle:.2f} deg, {np.linalg.norm(T[:3, 3]) * 100:.1f} cm", fontsize=9)
        for ax, m, t in ((axes[1], rot, "rotation-induced motion"), (axes[2], par, "translation parallax")):
            im = ax.imshow(np.where(valid, m, np.nan), cmap="viridis", vmin=0, vmax=vmax,
                           interpolation="nearest")
            ax.set_title(f"{t}\nmedian {np.median(m[valid]):.1f} px", fontsize=9)
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03, label="px")
        for ax in axes:
            ax.axis("off")
        fig.tight_layout()
        return fig


# ----------------------------------------------------------------------------------------------- plots of stats
def plot_depth_ranges(dstats: dict, scene_t=None):
    """Challenge (i): per-frame max and median depth of every scene (strip plot) and their distributions.

    Args:
        dstats: :func:`mi_lib.data.stats.depth_range_stats` output. scene_t: optional (S,) room-size parameters,
            used to order the scenes from small to large.
    """
    plt = _plt()
    names, sc = dstats["names"], dstats["scene"]
    order = np.argsort(scene_t) if scene_t is not None else np.arange(len(names))
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), dpi=FIG_DPI, gridspec_kw=dict(width_ratios=[1.5, 1]))
    rng = np.random.default_rng(0)
    for pos, i in enumerate(order):
        m = sc == i
        x = pos + rng.uniform(-0.12, 0.12, m.sum())
        axes[0].plot(x - 0.18, dstats["max_depth"][m], "o", ms=3, color="tab:red", alpha=0.7,
                     label="max depth" if pos == 0 else None)
        axes[0].plot(x + 0.18, dstats["median_depth"][m], "s", ms=3, color="tab:blue", alpha=0.7,
                     label="median depth" if pos == 0 else None)
    axes[0].set_xticks(range(len(order)), [names[i] for i in order], rotation=20, fontsize=8)
    axes[0].set_ylabel("depth (m)")
    axes[0].set_title(f"per-frame depth range, scenes small -> large (spread of scene max "
                      f"{dstats['scene_spread']:.1f}x)", fontsize=9)
    axes[0].legend(fontsize=8)
    bins = np.linspace(0, float(dstats["max_depth"].max()) * 1.05, 25)
    axes[1].hist(dstats["max_depth"], bins=bins, color="tab:red", alpha=0.6, label="max")
    axes[1].hist(dstats["median_depth"], bins=bins, color="tab:blue", alpha=0.6, label="median")
    axes[1].set_xlabel("depth (m)")
    axes[1].set_ylabel("frames")
    axes[1].set_title("distribution over all frames", fontsize=9)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_rotation(rstats: dict):
    """Challenge (ii): histograms of the inter-frame rotation angle and translation per mode.

    Args:
        rstats: {mode: :func:`mi_lib.data.stats.rotation_stats` output}.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.4), dpi=FIG_DPI)
    rmax = max(float(r["rotation_deg"].max()) for r in rstats.values())
    tmax = max(float(r["translation_m"].max()) for r in rstats.values()) * 100
    for m, r in rstats.items():
        c = MODE_COLORS.get(m, None)
        lab = f"{m} (median {r['rotation_summary']['median']:.2f} deg)"
        axes[0].hist(r["rotation_deg"], bins=np.linspace(0, rmax * 1.05, 30), color=c, alpha=0.55, label=lab)
        axes[1].hist(r["translation_m"] * 100, bins=np.linspace(0, tmax * 1.05, 30), color=c, alpha=0.55,
                     label=f"{m} (median {r['translation_summary']['median'] * 100:.1f} cm)")
    axes[0].set_xlabel("rotation between consecutive frames (deg)")
    axes[1].set_xlabel("translation between consecutive frames (cm)")
    for ax in axes:
        ax.set_ylabel("frame pairs")
        ax.legend(fontsize=8)
    axes[0].set_title("inter-frame rotation", fontsize=9)
    axes[1].set_title("inter-frame translation", fontsize=9)
    fig.tight_layout()
    return fig


def plot_motion(pstats: dict):
    """Rotation-induced pixel motion versus translation parallax, one point per frame pair, per mode.

    Args:
        pstats: {mode: :func:`mi_lib.data.stats.parallax_stats` output}.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6), dpi=FIG_DPI)
    hi = max(max(float(p["rotation_px"].max()), float(p["parallax_px"].max())) for p in pstats.values()) * 1.05
    for m, p in pstats.items():
        c = MODE_COLORS.get(m, None)
        axes[0].plot(p["parallax_px"], p["rotation_px"], "o", ms=3, alpha=0.6, color=c, label=m)
    axes[0].plot([0, hi], [0, hi], "k--", lw=0.8, label="equal")
    axes[0].set_xlim(0, hi)
    axes[0].set_ylim(0, hi)
    axes[0].set_xlabel("translation parallax (px, median per pair)")
    axes[0].set_ylabel("rotation-induced motion (px)")
    axes[0].set_title(f"pixel motion per frame pair at {next(iter(pstats.values()))['width']} px width", fontsize=9)
    axes[0].legend(fontsize=8)
    modes = list(pstats)
    x = np.arange(len(modes))
    rot = [p["rotation_summary"]["median"] for p in pstats.values()]
    par = [p["parallax_summary"]["median"] for p in pstats.values()]
    axes[1].bar(x - 0.2, rot, 0.4, color="tab:purple", label="rotation-induced")
    axes[1].bar(x + 0.2, par, 0.4, color="tab:gray", label="translation parallax")
    axes[1].set_xticks(x, modes)
    axes[1].set_ylabel("median pixel motion (px)")
    axes[1].set_title("share of the motion that carries depth (parallax)", fontsize=9)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def draw_view_synthesis(target, source, warped, err_source, err_warped, means):
    """Teaser of Sec. 3.1: target I_t, source I_t', the source warped into the target (Eq. 2), and the error maps
    |I_t - I_t'| and |I_t - I_t'->t| (the notebook computes them). Images (1, 3, H, W) in [0, 1], error maps (H, W),
    ``means``: (mean unwarped error, mean warped error over the valid pixels), shown in the titles."""
    plt = _plt()
    fig, axes = plt.subplots(1, 5, figsize=(14, 2.6), dpi=FIG_DPI)
    ims = [(target, "target $I_t$"), (source, "source $I_{t'}$"), (warped, "warped $I_{t'\\to t}$ (GT depth, pose)")]
    for ax, (im, t) in zip(axes, ims):
        ax.imshow(image_array(im), interpolation="nearest")
        ax.set_title(t, fontsize=9)
    for ax, e, t in ((axes[3], err_source, f"|target - source|  mean {means[0]:.3f}"),
                     (axes[4], err_warped, f"|target - warped|  mean {means[1]:.3f}")):
        ax.imshow(np.asarray(e), cmap="inferno", vmin=0, vmax=0.3, interpolation="nearest")
        ax.set_title(t, fontsize=9)
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig

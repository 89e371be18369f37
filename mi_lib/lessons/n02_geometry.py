"""Notebook 02, camera geometry and view synthesis (MonoIndoor Sec. 3.1, Eq. 2 and Eq. 4): warp real frame pairs of
the synthetic world with their GT depth, under GT, perturbed, rotation-only and translation-only poses, and with
depth and translation scaled together or alone (the per-pair scale ambiguity).

Presentation code only. The geometry is :mod:`mi_lib.geometry` (``warp``, ``warp_depth``, ``pose_vec_to_mat``);
frames and GT come from :class:`mi_lib.data.synthetic.dataset.SyntheticDataset`. Every ``draw_*`` returns a Figure.

Pair dict (from :meth:`WarpLab.pair`), batch of one: "target", "source" (1, 3, H, W) in [0, 1]; "depth", "depth_src"
(1, 1, H, W) metres (invalid 0 clamped to 1 mm); "T" (1, 4, 4) GT T_src_tgt; "K", "inv_K" (1, 4, 4); "K3" (3, 3) numpy; "name" str.
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib import geometry
from mi_lib.data import stats
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.lessons.common import image_array

__all__ = ["WarpLab", "delta_pose", "scale_translation", "masked_l1", "occlusion_mask", "draw_scale_ambiguity",
           "AXES"]

FIG_DPI = 80  # figures are mostly image panels: 80 dpi keeps the executed notebooks small
AXES = {"x": 0, "y": 1, "z": 2, "pitch (x)": 0, "yaw (y)": 1, "roll (z)": 2}


def _plt():
    import matplotlib.pyplot as plt
    return plt


def delta_pose(rot_deg: float = 0.0, rot_axis: str = "yaw (y)", trans_cm: float = 0.0, trans_axis: str = "x",
               dtype=torch.float32) -> torch.Tensor:
    """(1, 4, 4) rigid transform [R | t] from an axis-angle rotation of ``rot_deg`` about a camera axis and a
    translation of ``trans_cm`` centimetres along one (``geometry.pose_vec_to_mat``, Rodrigues' formula)."""
    if rot_axis not in AXES or trans_axis not in AXES:
        raise ValueError(f"axes must be one of {tuple(AXES)}; got {rot_axis!r}, {trans_axis!r}")
    aa = torch.zeros(1, 1, 3, dtype=dtype)
    t = torch.zeros(1, 1, 3, dtype=dtype)
    aa[0, 0, AXES[rot_axis]] = float(np.radians(rot_deg))
    t[0, 0, AXES[trans_axis]] = float(trans_cm) / 100.0
    return geometry.pose_vec_to_mat(aa, t)


def scale_translation(T: torch.Tensor, scale: float) -> torch.Tensor:
    """[R | t] -> [R | scale * t] (a copy): the same rotation, the camera moving ``scale`` times as far."""
    out = T.clone()
    out[:, :3, 3] = T[:, :3, 3] * float(scale)
    return out


def masked_l1(a: torch.Tensor, b: torch.Tensor, valid: torch.Tensor | None = None) -> float:
    """Mean over valid pixels of the channel-mean |a - b|; a, b (1, C, H, W), valid (1, 1, H, W) or None."""
    e = (a - b).abs().mean(1, keepdim=True)
    if valid is None:
        return float(e.mean())
    return float((e * valid).sum() / valid.sum().clamp_min(1))


def occlusion_mask(pair: dict, T: torch.Tensor | None = None, tol: float = 0.03):
    """Pixels of the target that the source cannot see. Returns (in_view (1,1,H,W) float, occluded (1,1,H,W) bool):
    occluded = in view, but the target point lies more than ``tol`` (relative) behind the source's own surface
    (``geometry.warp_depth``: projected z versus the source depth sampled there)."""
    T = pair["T"] if T is None else T
    z, sampled, valid = geometry.warp_depth(pair["depth_src"], pair["depth"], T, pair["K"], pair["inv_K"])
    occluded = (valid > 0) & (z > sampled * (1 + tol))
    return valid, occluded


class WarpLab:
    """Frame pairs of a few synthetic scenes (rendered frames cached) and the widget callbacks of notebook 02.

    Args:
        num_scenes, frames_per_scene, height, width, mode, split, seed: as :class:`SyntheticDataset`.
        scene, frame, gap: the default pair (target = kept frame ``frame``, source = ``frame + gap``).
    """

    def __init__(self, num_scenes: int = 3, frames_per_scene: int = 12, height: int = 96, width: int = 128,
                 mode: str = "handheld", split: str = "train", seed: int = 0, scene: int = 0, frame: int = 4,
                 gap: int = 1):
        self.dataset = SyntheticDataset(split, num_scenes=num_scenes, frames_per_scene=frames_per_scene,
                                        height=height, width=width, mode=mode, seed=seed)
        self.default = (scene, frame, gap)
        self._pairs: dict = {}

    def pair(self, scene: int | None = None, frame: int | None = None, gap: int | None = None) -> dict:
        """Target kept frame ``frame`` and source ``frame + gap`` of ``scene`` (clipped to the sequence)."""
        d = self.default
        scene, frame, gap = (d[0] if scene is None else scene), (d[1] if frame is None else frame), \
            (d[2] if gap is None else gap)
        ds = self.dataset
        n = ds.frames_per_scene
        scene = int(np.clip(scene, 0, ds.num_scenes - 1))
        gap = int(np.clip(gap, -(n - 1), n - 1))
        frame = int(np.clip(frame, max(0, -gap), min(n - 1, n - 1 - gap)))
        key = (scene, frame, gap)
        if key not in self._pairs:
            rgb_t, d_t = ds.frame(scene, frame)
            rgb_s, d_s = ds.frame(scene, frame + gap)
            T = np.linalg.inv(ds.pose(scene, frame + gap)) @ ds.pose(scene, frame)  # T_src_tgt
            K4 = np.eye(4)
            K4[:3, :3] = ds.K
            col = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None].float() / 255.0  # noqa: E731
            dep = lambda a: torch.from_numpy(np.maximum(a, 1e-3))[None, None].float()  # noqa: E731
            self._pairs[key] = {"target": col(rgb_t), "source": col(rgb_s), "depth": dep(d_t), "depth_src": dep(d_s),
                                "T": torch.from_numpy(T)[None].float(), "K": torch.from_numpy(K4)[None].float(),
                                "inv_K": torch.from_numpy(np.linalg.inv(K4))[None].float(), "K3": ds.K.copy(),
                                "name": f"{ds.scene_name(scene)} frames {frame}->{frame + gap}"}
        return self._pairs[key]

    # ----------------------------------------------------------------------------------------- warping
    def warp(self, pair: dict, T: torch.Tensor, depth: torch.Tensor | None = None):
        """Source warped into the target (Eq. 2) -> (warped (1, 3, H, W), valid (1, 1, H, W))."""
        depth = pair["depth"] if depth is None else depth
        return geometry.warp(pair["source"], depth, T, pair["K"], pair["inv_K"])

    def draw_warp(self, rot_deg: float = 0.0, rot_axis: str = "yaw (y)", trans_cm: float = 0.0,
                  trans_axis: str = "x", start: str = "GT pose", scene: int | None = None, frame: int | None = None,
                  gap: int | None = None):
        """Widget callback: warp the source with T = delta(rot, trans) @ T_start (T_start = GT pose or identity) and
        the GT depth; show target, warped source, |error| (valid pixels) and the valid mask."""
        if start not in ("GT pose", "identity"):
            raise ValueError(f"start must be 'GT pose' or 'identity'; got {start!r}")
        p = self.pair(scene, frame, gap)
        T0 = p["T"] if start == "GT pose" else torch.eye(4)[None]
        T = delta_pose(rot_deg, rot_axis, trans_cm, trans_axis) @ T0
        warped, valid = self.warp(p, T)
        err = (warped - p["target"]).abs().mean(1, keepdim=True) * valid
        plt = _plt()
        fig, axes = plt.subplots(1, 4, figsize=(13, 2.9), dpi=FIG_DPI)
        axes[0].imshow(image_array(p["target"]), interpolation="nearest")
        axes[0].set_title(f"target ({p['name']})", fontsize=9)
        axes[1].imshow(image_array(warped), interpolation="nearest")
        axes[1].set_title(f"warped source\n{start} + {rot_deg:.1f} deg {rot_axis}, {trans_cm:.0f} cm {trans_axis}",
                          fontsize=9)
        im = axes[2].imshow(image_array(err), cmap="inferno", vmin=0, vmax=0.3, interpolation="nearest")
        fig.colorbar(im, ax=axes[2], fraction=0.046, pad=0.03)
        axes[2].set_title(f"|target - warped|, mean {masked_l1(warped, p['target'], valid):.3f}", fontsize=9)
        axes[3].imshow(image_array(valid), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        axes[3].set_title(f"valid (in view): {float(valid.mean()) * 100:.0f} %", fontsize=9)
        for ax in axes[:3]:
            ax.axis("off")
        axes[3].set_xticks([])  # keep the frame: an all-valid (white) mask stays visible
        axes[3].set_yticks([])
        fig.tight_layout()
        return fig

    def draw_occlusion(self, scene: int | None = None, frame: int | None = None, gap: int = 3):
        """Widget callback: where the warp cannot be right. Out-of-view pixels (projection leaves the source image)
        and occluded pixels (hidden behind a nearer surface in the source) of the GT warp."""
        p = self.pair(scene, frame, gap)
        warped, _ = self.warp(p, p["T"])
        in_view, occ = occlusion_mask(p)
        err = (warped - p["target"]).abs().mean(1, keepdim=True)
        over = np.zeros(err.shape[-2:] + (3,))
        over[..., 0] = (in_view[0, 0] == 0).numpy()  # red: out of view
        over[..., 2] = occ[0, 0].numpy()  # blue: occluded
        plt = _plt()
        fig, axes = plt.subplots(1, 5, figsize=(15, 2.8), dpi=FIG_DPI)
        axes[0].imshow(image_array(p["target"]), interpolation="nearest")
        axes[0].set_title(f"target ({p['name']})", fontsize=9)
        axes[1].imshow(image_array(p["source"]), interpolation="nearest")
        axes[1].set_title("source", fontsize=9)
        axes[2].imshow(image_array(warped), interpolation="nearest")
        axes[2].set_title("warped source (GT depth and pose)", fontsize=9)
        axes[3].imshow(image_array(err), cmap="inferno", vmin=0, vmax=0.3, interpolation="nearest")
        axes[3].set_title(f"|target - warped|, mean {float(err.mean()):.3f}", fontsize=9)
        axes[4].imshow(over, interpolation="nearest")
        axes[4].set_title(f"red: out of view {float((in_view == 0).float().mean()) * 100:.1f} %\n"
                          f"blue: occluded {float(occ.float().mean()) * 100:.1f} %", fontsize=9)
        for ax in axes:
            ax.axis("off")
        fig.tight_layout()
        return fig

    # ----------------------------------------------------------------------------------------- motion split
    def motion_split(self, scene: int | None = None, frame: int | None = None, gap: int | None = None) -> dict:
        """Per-pixel rotation-induced motion and translation parallax of a pair (``stats.pair_pixel_motion``);
        returns the maps and their medians in pixels."""
        p = self.pair(scene, frame, gap)
        rot, par, valid = stats.pair_pixel_motion(p["depth"][0, 0].double().numpy(), p["K3"],
                                                  p["T"][0].double().numpy())
        return {"rotation_px": rot, "parallax_px": par, "valid": valid, "pair": p,
                "rotation_median": float(np.median(rot[valid])), "parallax_median": float(np.median(par[valid]))}

    def draw_depth_independence(self, motion: str = "rotation only", depth_scale: float = 2.0,
                                scene: int | None = None, frame: int | None = None, gap: int | None = None):
        """Widget callback: warp with the GT depth and with ``depth_scale`` x GT depth under the rotation part of the
        GT pose, its translation part, or the full pose; their difference shows how much the warp depends on depth."""
        p = self.pair(scene, frame, gap)
        T = self.split_pose(p, motion)
        w1, v1 = self.warp(p, T)
        w2, v2 = self.warp(p, T, p["depth"] * float(depth_scale))
        both = v1 * v2
        diff = (w1 - w2).abs().mean(1, keepdim=True) * both
        plt = _plt()
        fig, axes = plt.subplots(1, 4, figsize=(13, 2.9), dpi=FIG_DPI)
        axes[0].imshow(image_array(p["target"]), interpolation="nearest")
        axes[0].set_title(f"target ({p['name']})", fontsize=9)
        axes[1].imshow(image_array(w1), interpolation="nearest")
        axes[1].set_title(f"{motion}: warp with GT depth\nerror to target {masked_l1(w1, p['target'], v1):.3f}",
                          fontsize=9)
        axes[2].imshow(image_array(w2), interpolation="nearest")
        axes[2].set_title(f"warp with {depth_scale:.2f} x GT depth\nerror to target "
                          f"{masked_l1(w2, p['target'], v2):.3f}", fontsize=9)
        im = axes[3].imshow(image_array(diff), cmap="inferno", vmin=0, vmax=0.2, interpolation="nearest")
        fig.colorbar(im, ax=axes[3], fraction=0.046, pad=0.03)
        axes[3].set_title(f"|difference of the two warps|\nmax {float(diff.max()):.4f}", fontsize=9)
        for ax in axes:
            ax.axis("off")
        fig.tight_layout()
        return fig

    @staticmethod
    def split_pose(pair: dict, motion: str = "full pose") -> torch.Tensor:
        """The rotation part [R | 0], the translation part [I | t] or the full GT pose [R | t] of a pair."""
        T = pair["T"]
        if motion == "full pose":
            return T
        out = torch.eye(4, dtype=T.dtype)[None].clone()
        if motion == "rotation only":
            out[:, :3, :3] = T[:, :3, :3]
        elif motion == "translation only":
            out[:, :3, 3] = T[:, :3, 3]
        else:
            raise ValueError(f"motion must be 'rotation only', 'translation only' or 'full pose'; got {motion!r}")
        return out

    def draw_motion_split(self, scene: int | None = None, frame: int | None = None, gap: int | None = None):
        """Magnitude maps of the rotation-induced motion and the translation parallax of a pair (same scale)."""
        m = self.motion_split(scene, frame, gap)
        valid = m["valid"]
        vmax = max(float(np.percentile(np.concatenate([m["rotation_px"][valid], m["parallax_px"][valid]]), 99)), 1.0)
        plt = _plt()
        fig, axes = plt.subplots(1, 3, figsize=(12, 2.9), dpi=FIG_DPI)
        axes[0].imshow(image_array(m["pair"]["target"]), interpolation="nearest")
        axes[0].set_title(f"target ({m['pair']['name']})", fontsize=9)
        for ax, k, t in ((axes[1], "rotation_px", "rotation-induced"), (axes[2], "parallax_px", "parallax")):
            im = ax.imshow(np.where(valid, m[k], np.nan), cmap="viridis", vmin=0, vmax=vmax, interpolation="nearest")
            fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03, label="px")
            ax.set_title(f"{t} motion, median {np.median(m[k][valid]):.2f} px", fontsize=9)
        for ax in axes:
            ax.axis("off")
        fig.tight_layout()
        return fig


def draw_scale_ambiguity(pair: dict, scale: float, warps: dict):
    """The target, the warp with (s D, s t) and the warp with (s D, t) of ``pair``; errors in the titles.

    Args:
        pair: a :meth:`WarpLab.pair` dict. scale: s > 0. warps: {"gt", "joint", "depth only": (warped (1, 3, H, W),
            valid (1, 1, H, W))}, the warps with (D, t), (s D, s t) and (s D, t) (the notebook's ``scale_warps``).
    """
    if not scale > 0:
        raise ValueError(f"scale must be positive; got {scale!r}")
    s = float(scale)
    err = {k: masked_l1(w, pair["target"], v) for k, (w, v) in warps.items()}
    (w0, v0), (wj, vj) = warps["gt"], warps["joint"]
    max_diff = float(((wj - w0).abs() * vj * v0).max())
    step_cm = float(pair["T"][0, :3, 3].norm()) * 100
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.1), dpi=FIG_DPI)
    axes[0].imshow(image_array(pair["target"]), interpolation="nearest")
    axes[0].set_title(f"target ({pair['name']})\nGT warp error {err['gt']:.3f}", fontsize=9)
    axes[1].imshow(image_array(wj), interpolation="nearest")
    axes[1].set_title(f"{s:.2f} x depth, {s:.2f} x translation ({s * step_cm:.1f} cm)\n"
                      f"error {err['joint']:.3f}, max |diff to GT warp| {max_diff:.1e}", fontsize=9)
    axes[2].imshow(image_array(warps["depth only"][0]), interpolation="nearest")
    axes[2].set_title(f"{s:.2f} x depth, GT translation ({step_cm:.1f} cm)\nerror {err['depth only']:.3f}", fontsize=9)
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig

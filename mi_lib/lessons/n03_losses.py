"""Notebook 03, photometric losses (MonoIndoor Sec. 3.1, Eq. 1, 3, 5, 6, 7; Monodepth2's minimum reprojection and
auto-masking) on real frame triplets of the synthetic world with GT depth and pose.

Data and figures only. The losses are written in the notebook's cells and asserted equal to :mod:`mi_lib.losses`
(``dssim``, ``photometric_error``, ``min_reprojection``, ``smoothness_loss``, ``depth_consistency``, ``total``); the
experiments (reprojection errors, auto-mask examples, consistency, the total loss of hand-made model outputs) are
cells too. Here: the inputs they start from (:class:`LossLab`: stand-in predictions, the auto-mask examples' frames,
disparities, a batch with GT source depths; pairs from :class:`mi_lib.lessons.n02_geometry.WarpLab`) and the
``draw_*`` functions, which take what the cells computed and return a Figure. Random draws use fixed seeds
(``torch.Generator``), so figures and numbers are reproducible.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from mi_lib.lessons.common import image_array
from mi_lib.lessons.n02_geometry import WarpLab, delta_pose

__all__ = ["LossLab", "PRED_KINDS", "AUTOMASK_EXAMPLES", "draw_error_maps",
           "draw_min_reprojection", "draw_automask", "draw_smoothness", "draw_consistency", "draw_total"]

FIG_DPI = 80  # figures are mostly image panels: 80 dpi keeps the executed notebooks small
PRED_KINDS = ("GT warp", "warp, 2 deg yaw error", "target x 1.15 (exposure)", "target + noise")
AUTOMASK_EXAMPLES = ("moving camera", "static camera", "object moving with the camera")


def _plt():
    import matplotlib.pyplot as plt
    return plt


def _off(axes):
    for ax in np.ravel(axes):
        ax.axis("off")


class LossLab(WarpLab):
    """Frame pairs / triplets and samples of the synthetic world: the inputs of notebook 03's experiments.

    Args: as :class:`~mi_lib.lessons.n02_geometry.WarpLab`; the triplet of (scene, frame) uses sources frame -/+ gap.
    """

    def prediction(self, kind: str = "warp, 2 deg yaw error", scene=None, frame=None, gap=None):
        """A stand-in for I_t'->t of the given ``kind`` (see PRED_KINDS) -> (pred (1, 3, H, W), target)."""
        p = self.pair(scene, frame, gap)
        if kind == "GT warp":
            return self.warp(p, p["T"])[0], p["target"]
        if kind == "warp, 2 deg yaw error":
            return self.warp(p, delta_pose(2.0, "yaw (y)") @ p["T"])[0], p["target"]
        if kind == "target x 1.15 (exposure)":
            return (p["target"] * 1.15).clamp(0, 1), p["target"]
        if kind == "target + noise":
            g = torch.Generator().manual_seed(0)
            return (p["target"] + 0.05 * torch.randn(p["target"].shape, generator=g)).clamp(0, 1), p["target"]
        raise ValueError(f"kind must be one of {PRED_KINDS}; got {kind!r}")

    def automask_inputs(self, example: str = "static camera", scene=None, frame=None) -> dict:
        """The frames of one auto-masking example: the target, its two "sources" and the poses to warp them with.

        "moving camera": the real neighbours (frame -/+ 1) and their GT poses. "static camera": both sources are the
        target itself (the camera did not move) while the poses are the sequence's usual motion (what a pose network
        trained on moving video predicts). "object moving with the camera": the real neighbours, with a textured
        object (seeded) pasted at the same image position in all three frames (it moves with the camera, like a car
        ahead at the same speed in KITTI).

        Returns {"target" (1, 3, H, W), "sources": [2 x (1, 3, H, W)], "T": [2 x (1, 4, 4) T_src_tgt], "depth"
        (1, 1, H, W) GT target depth, metres, "K", "inv_K" (1, 4, 4), "object" (1, 1, H, W) bool: the pasted
        object}; the tensors are copies.
        """
        if example not in AUTOMASK_EXAMPLES:
            raise ValueError(f"example must be one of {AUTOMASK_EXAMPLES}; got {example!r}")
        pm, pp = self.pair(scene, frame, -1), self.pair(scene, frame, 1)
        tgt, srcs = pm["target"].clone(), [pm["source"].clone(), pp["source"].clone()]
        obj = torch.zeros_like(tgt[:, :1], dtype=torch.bool)
        if example == "static camera":
            srcs = [tgt.clone(), tgt.clone()]
        elif example == "object moving with the camera":
            H, W = tgt.shape[-2:]
            y0, y1, x0, x1 = H // 3, H // 3 + H // 3, W // 3, W // 3 + W // 4
            g = torch.Generator().manual_seed(1)
            cells = torch.rand(1, 3, 4, 4, generator=g)
            patch = F.interpolate(cells, size=(y1 - y0, x1 - x0), mode="nearest")
            for im in [tgt] + srcs:
                im[..., y0:y1, x0:x1] = patch
            obj[..., y0:y1, x0:x1] = True
        return {"target": tgt, "sources": srcs, "T": [pm["T"], pp["T"]], "depth": pm["depth"], "K": pm["K"],
                "inv_K": pm["inv_K"], "object": obj}

    def disparities(self, noise: float = 0.05, scene=None, frame=None) -> dict:
        """GT disparity 1/D of the target, a multiplicatively noisy copy (seeded) and a constant one."""
        p = self.pair(scene, frame, 1)
        d = 1.0 / p["depth"]
        g = torch.Generator().manual_seed(0)
        noisy = d * (1 + float(noise) * torch.randn(d.shape, generator=g)).clamp_min(0.05)
        return {"image": p["target"], "gt": d, "noisy": noisy, "constant": torch.full_like(d, float(d.mean()))}

    def oracle_batch(self, indices=None) -> dict:
        """A batched sample (frame ids 0, -1, 1; 4 scales) of the lab's dataset and its GT source depths
        {f: (B, 1, H, W) metres, invalid clamped to 1 mm}. ``indices`` None: the 4th target of scene 0 and of
        scene 1."""
        ds = self.dataset
        if indices is None:
            k = min(3, ds.targets_per_scene - 1)
            indices = (k, ds.targets_per_scene * min(1, ds.num_scenes - 1) + k)
        cached = getattr(self, "_batch", None)
        if cached is None or cached[0] != tuple(indices):  # one batch kept
            samples = [ds[i] for i in indices]
            inputs = torch.utils.data.default_collate([{k: v for k, v in s.items() if k != "scene"}
                                                       for s in samples])
            depth_src = {}
            for f in (-1, 1):
                ds_f = []
                for i in indices:
                    si, k = ds.locate(i)
                    ds_f.append(torch.from_numpy(np.maximum(ds.frame(si, k + f)[1], 1e-3))[None])
                depth_src[f] = torch.stack(ds_f)
            self._batch = (tuple(indices), inputs, depth_src)
        return {"inputs": self._batch[1], "depth_src": self._batch[2]}


# ----------------------------------------------------------------------------------------------- figures
def draw_error_maps(target: torch.Tensor, pred: torch.Tensor, maps: dict, title: str, vmax: float = 0.25):
    """The target, a prediction (panel title ``title``) and per-pixel error maps {panel title: (1, 1, H, W)} with
    their means, one colour scale 0..``vmax`` (colour bar on the last)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2 + len(maps), figsize=(3 * (2 + len(maps)), 2.8), dpi=FIG_DPI)
    axes[0].imshow(image_array(target), interpolation="nearest")
    axes[0].set_title("target $I_t$", fontsize=9)
    axes[1].imshow(image_array(pred), interpolation="nearest")
    axes[1].set_title(title, fontsize=9)
    for ax, (t, m) in zip(axes[2:], maps.items()):
        im = ax.imshow(image_array(m), cmap="inferno", vmin=0, vmax=vmax, interpolation="nearest")
        ax.set_title(f"{t}\nmean {float(m.mean()):.4f}", fontsize=9)
    fig.colorbar(im, ax=axes[-1], fraction=0.046, pad=0.03)
    _off(axes)
    fig.tight_layout()
    return fig


def draw_min_reprojection(r: dict):
    """rho of both sources, their average and the per-pixel minimum, and which source won. ``r``: {"errors"
    (1, 2, H, W), "avg", "min" (1, 1, H, W), "target", "names" (two pair names), "gap"}."""
    e, gap = r["errors"], r["gap"]
    plt = _plt()
    fig, axes = plt.subplots(1, 6, figsize=(17, 2.8), dpi=FIG_DPI)
    axes[0].imshow(image_array(r["target"]), interpolation="nearest")
    axes[0].set_title(f"target ({r['names'][0].split(' frames')[0]})", fontsize=9)
    maps = ((e[:, :1], f"rho, source -{gap}"), (e[:, 1:], f"rho, source +{gap}"), (r["avg"], "average"),
            (r["min"], "per-pixel minimum"))
    for ax, (m, t) in zip(axes[1:5], maps):
        ax.imshow(image_array(m), cmap="inferno", vmin=0, vmax=0.3, interpolation="nearest")
        ax.set_title(f"{t}\nmean {float(m.mean()):.4f}", fontsize=9)
    win = np.zeros(e.shape[-2:] + (3,))
    first = (e[0, 0] <= e[0, 1]).numpy()
    win[first] = (0.2, 0.4, 1.0)
    win[~first] = (1.0, 0.6, 0.1)
    axes[5].imshow(win, interpolation="nearest")
    axes[5].set_title(f"winner: blue -{gap}, orange +{gap}", fontsize=9)
    _off(axes)
    fig.tight_layout()
    return fig


def draw_automask(r: dict, example: str):
    """Min reprojection error, min identity error, and the auto-mask (white = pixel kept). ``r``: {"target",
    "sources", "reproj", "identity" (1, 2, H, W), "keep" (1, 1, H, W) bool, "automask_frac"}."""
    rep, idt = r["reproj"].min(1, keepdim=True)[0], r["identity"].min(1, keepdim=True)[0]
    plt = _plt()
    fig, axes = plt.subplots(1, 5, figsize=(15, 2.8), dpi=FIG_DPI)
    axes[0].imshow(image_array(r["target"]), interpolation="nearest")
    axes[0].set_title(f"target ({example})", fontsize=9)
    axes[1].imshow(image_array(r["sources"][1]), interpolation="nearest")
    axes[1].set_title("source +1" + (" (= the target)" if example == "static camera" else ""), fontsize=9)
    for ax, m, t in ((axes[2], rep, "min reprojection error (warped)"), (axes[3], idt, "min identity error")):
        ax.imshow(image_array(m), cmap="inferno", vmin=0, vmax=0.3, interpolation="nearest")
        ax.set_title(f"{t}\nmean {float(m.mean()):.4f}", fontsize=9)
    axes[4].imshow(image_array(r["keep"].float()), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    axes[4].set_title(f"auto-mask (black = masked)\nmasked {r['automask_frac'] * 100:.1f} %", fontsize=9)
    _off(axes[:4])
    axes[4].set_xticks([])
    axes[4].set_yticks([])
    fig.tight_layout()
    return fig


def draw_smoothness(image: torch.Tensor, weight_x: torch.Tensor, rows: list):
    """The image and its edge weight exp(-|dx I|) (1, 1, H, W-1), then one row per disparity: the disparity and its
    weighted gradient |dx d*| exp(-|dx I|) with its L_s. ``rows``: [(title, disparity (1, 1, H, W), term
    (1, 1, H, W-1), L_s float)], two or more; the first row's disparity sets the colour scale."""
    plt = _plt()
    fig, axes = plt.subplots(len(rows), 3, figsize=(12, 2.7 * len(rows)), dpi=FIG_DPI, squeeze=False)
    axes[0, 0].imshow(image_array(image), interpolation="nearest")
    axes[0, 0].set_title("target $I_t$", fontsize=9)
    axes[1, 0].imshow(image_array(weight_x), cmap="gray", vmin=0.6, vmax=1, interpolation="nearest")
    axes[1, 0].set_title("edge weight exp(-|dx I|) (0.6 black, 1 white)", fontsize=9)
    lo, hi = np.percentile(rows[0][1].numpy(), [1, 99])
    for row, (t, d, term, ls) in enumerate(rows):
        axes[row, 1].imshow(image_array(d), cmap="magma", vmin=lo, vmax=hi, interpolation="nearest")
        axes[row, 1].set_title(t, fontsize=9)
        axes[row, 2].imshow(image_array(term), cmap="inferno", vmin=0, vmax=0.1, interpolation="nearest")
        axes[row, 2].set_title(f"|dx d*| exp(-|dx I|)\nL_s = {ls:.4f}", fontsize=9)
    _off(axes)
    fig.tight_layout()
    return fig


def draw_consistency(gt: dict, perturbed: dict, scale: float, noise: float):
    """|D~ - D'| / (D~ + D') with GT depths and with the source depth scaled / noisy. ``gt``, ``perturbed``: {"diff",
    "valid" (1, 1, H, W), "mean" float, "pair" (target, name), "depth_src" (1, 1, H, W)}."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(13, 2.9), dpi=FIG_DPI)
    p = gt["pair"]
    axes[0].imshow(image_array(p["target"]), interpolation="nearest")
    axes[0].set_title(f"target ({p['name']})", fontsize=9)
    axes[1].imshow(image_array(perturbed["depth_src"]), cmap="magma_r", interpolation="nearest")
    axes[1].set_title(f"source depth x {scale:.2f}, {noise * 100:.0f} % noise", fontsize=9)
    for ax, r, t in ((axes[2], gt, "GT depths"), (axes[3], perturbed, "perturbed source depth")):
        im = ax.imshow(image_array(r["diff"] * r["valid"]), cmap="inferno", vmin=0, vmax=0.2,
                       interpolation="nearest")
        ax.set_title(f"L_c map, {t}\nmean {r['mean']:.4f}", fontsize=9)
    fig.colorbar(im, ax=axes[3], fraction=0.046, pad=0.03)
    _off(axes)
    fig.tight_layout()
    return fig


def draw_total(res: dict, tau: float, gamma: float):
    """The weighted terms L_A, tau L_s, gamma L_c and the total L (Eq. 7) of each model output, log scale (the
    weighted regularisers are orders of magnitude below L_A). ``res``: {name: {"loss", "photometric",
    "smoothness", "consistency": float}} (``losses.total``'s terms; smoothness and consistency unweighted)."""
    names = list(res)
    terms = (("$L_A$", lambda r: r["photometric"], "tab:blue"),
             (r"$\tau L_s$", lambda r: tau * r["smoothness"], "tab:green"),
             (r"$\gamma L_c$", lambda r: gamma * r["consistency"], "tab:red"),
             ("total $L$", lambda r: r["loss"], "k"))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(10, 3.4), dpi=FIG_DPI)
    y = np.arange(len(names))
    h = 0.2
    for j, (lab, fn, c) in enumerate(terms):
        vals = np.array([max(fn(res[n]), 1e-9) for n in names])
        ax.barh(y + (j - 1.5) * h, vals, h, color=c, label=lab, log=True)
        if j == 3:
            for k, v in enumerate(vals):
                ax.text(v, y[k] + (j - 1.5) * h, f" {v:.4f}", va="center", fontsize=8)
    ax.set_yticks(y, names, fontsize=9)
    ax.invert_yaxis()
    ax.set_xlim(1e-6, 1.0)
    ax.set_xlabel("loss (log scale)")
    ax.set_title(f"total loss (Eq. 7), tau = {tau:.1e}, gamma = {gamma:.3f}", fontsize=9)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return fig

"""Figures: depth colour maps, image / prediction / GT / error panels, intermediate synthesized views, point clouds.

Matplotlib only (Agg-safe). Functions return the figure; nothing is shown or saved unless asked.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["colorize_depth", "depth_panel", "save_depth_figures", "views_panel", "point_cloud_figure", "to_hwc"]


def to_hwc(x) -> np.ndarray:
    """(3, H, W) / (1, 3, H, W) tensor or (H, W, 3) array -> (H, W, 3) float numpy; (1, H, W) -> (H, W)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().float().numpy()
    x = np.asarray(x)
    while x.ndim > 3:
        x = x[0]
    if x.ndim == 3 and x.shape[0] in (1, 3) and x.shape[-1] not in (1, 3):
        x = x.transpose(1, 2, 0)
    return x[..., 0] if x.ndim == 3 and x.shape[-1] == 1 else x


def colorize_depth(depth, vmin: float | None = None, vmax: float | None = None, cmap: str = "magma_r") -> np.ndarray:
    """(H, W) depth in metres -> (H, W, 3) uint8 RGB, near = bright (as Monodepth2's disparity maps)."""
    import matplotlib
    d = to_hwc(depth).astype(np.float64)
    valid = d > 0
    vmin = np.percentile(d[valid], 2) if vmin is None and valid.any() else (vmin or 0.0)
    vmax = np.percentile(d[valid], 98) if vmax is None and valid.any() else (vmax or 1.0)
    x = np.clip((d - vmin) / max(vmax - vmin, 1e-6), 0, 1)
    rgb = matplotlib.colormaps[cmap](x)[..., :3]
    rgb[~valid] = 0
    return (rgb * 255).astype(np.uint8)


def depth_panel(image, pred, gt=None, titles=None, figsize=(12, 3)):
    """One row: image, predicted depth, GT depth and |error| / GT (when ``gt`` is given)."""
    import matplotlib.pyplot as plt
    pred = to_hwc(pred)
    panels = [(to_hwc(image), "image"), (colorize_depth(pred), "prediction")]
    if gt is not None:
        gt = to_hwc(gt)
        lo, hi = np.percentile(gt[gt > 0], [2, 98]) if (gt > 0).any() else (0, 1)
        panels[1] = (colorize_depth(pred, lo, hi), "prediction")
        panels.append((colorize_depth(gt, lo, hi), "ground truth"))
        err = np.where(gt > 0, np.abs(pred - gt) / np.maximum(gt, 1e-6), 0)
        panels.append((err, "|pred - gt| / gt"))
    fig, axes = plt.subplots(1, len(panels), figsize=figsize, squeeze=False)
    for ax, (im, t), tt in zip(axes[0], panels, titles or [None] * len(panels)):
        ax.imshow(im, cmap="inferno" if im.ndim == 2 else None, vmin=0 if im.ndim == 2 else None,
                  vmax=0.5 if im.ndim == 2 else None)
        ax.set_title(tt or t)
        ax.axis("off")
    fig.tight_layout()
    return fig


def save_depth_figures(predictions, folder) -> list:
    """Write one PNG per (image, pred, gt) triple into ``folder`` (atomically); returns the paths."""
    import matplotlib.pyplot as plt
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, (im, pred, gt) in enumerate(predictions):
        fig = depth_panel(im, pred, gt)
        p = folder / f"sample_{i:03d}.png"
        tmp = folder / f".sample_{i:03d}.tmp.png"
        fig.savefig(tmp, dpi=80)
        plt.close(fig)
        os.replace(tmp, p)
        paths.append(p)
    return paths


def views_panel(target, views, titles, errors=None, figsize=(12, 3)):
    """Target next to a list of synthesized views (e.g. the residual-pose stages), with optional error values."""
    import matplotlib.pyplot as plt
    ims = [to_hwc(target)] + [to_hwc(v) for v in views]
    fig, axes = plt.subplots(1, len(ims), figsize=figsize, squeeze=False)
    for k, (ax, im) in enumerate(zip(axes[0], ims)):
        ax.imshow(np.clip(im, 0, 1))
        t = titles[k] if k < len(titles) else ""
        if errors is not None and k > 0:
            t += f"\nerror {errors[k - 1]:.4f}"
        ax.set_title(t, fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    return fig


def point_cloud_figure(depth, image, K, stride: int = 2, elev: float = 20, azim: float = -60, figsize=(6, 5)):
    """3D scatter of a depth map back-projected with K (3x3), coloured by the image (fixed view; rotatable with an
    interactive matplotlib backend such as ipympl)."""
    import matplotlib.pyplot as plt
    d = to_hwc(depth)[::stride, ::stride]
    rgb = np.clip(to_hwc(image)[::stride, ::stride], 0, 1)
    K = np.asarray(K, dtype=np.float64)[:3, :3]
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]] * stride
    x = (u - K[0, 2]) / K[0, 0] * d
    y = (v - K[1, 2]) / K[1, 1] * d
    m = d > 0
    fig = plt.figure(figsize=figsize)
    ax = fig.add_subplot(projection="3d")
    ax.scatter(x[m], d[m], -y[m], c=rgb[m].reshape(-1, 3), s=2, depthshade=False)
    ax.set_xlabel("x (m)"), ax.set_ylabel("z (m)"), ax.set_zlabel("-y (m)")
    ax.view_init(elev=elev, azim=azim)
    fig.tight_layout()
    return fig

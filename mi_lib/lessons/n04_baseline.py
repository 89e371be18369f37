"""Notebook 04, the Monodepth2 baseline (MonoIndoor Sec. 3.1-3.2, Eq. 8): figure and widget callbacks.

* :func:`format_shapes`: the notebook's table of feature and output shapes per scale (its cells build the networks).
* :func:`sigma_of_depth`: the inverse of Eq. 8 (which sigmoid value a depth needs under a fixed [min, max] range).
* :func:`wasted_fraction`: how much of the fixed prior a room wastes (the rooms and their depth statistics:
  :func:`mi_lib.lessons.common.load_rooms`, :func:`~mi_lib.lessons.common.room_stats`).
* :func:`test_images`: a handful of test images of a model's world and their GT (the input-dependence cell).
* Figures: :func:`draw_disp_to_depth` (widget: min/max depth), :func:`draw_room_histograms`,
  :func:`draw_multiscale`, :func:`draw_prediction` (widget: frame; colour range from :func:`shared_depth_range`);
  the notebook makes the widgets with :func:`mi_lib.lessons.widgets.figure_widget`.

Presentation code only: the experiments (network shapes and parameter counts, Eq. 8 written out, the trained model's
errors per room, the spread of its predictions) are in the notebook's cells; the figures call ``mi_lib``
(``geometry.disp_to_depth``).
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib.config.loading import unaugmented
from mi_lib.data.loader import make_dataset
from mi_lib.geometry import depth_to_disp, disp_to_depth
from mi_lib.evaluate.figures import colorize_depth
from mi_lib.lessons.common import ROOM_COLORS, valid_depths

__all__ = ["format_shapes", "sigma_of_depth", "wasted_fraction", "test_images", "draw_disp_to_depth", "draw_room_histograms",
           "draw_multiscale", "shared_depth_range", "draw_prediction"]


def format_shapes(rows) -> str:
    """Rows ``(name, shape)`` (the notebook's ``network_shapes``) -> fixed-width text table."""
    w = max(len(n) for n, _ in rows) + 2
    return "\n".join(n.ljust(w) + str(s) for n, s in rows)


def sigma_of_depth(depth, min_depth: float, max_depth: float):
    """Inverse of Eq. 8: the sigmoid value sigma giving ``depth`` under a fixed [min, max] range (array in, array
    out). sigma = (1/d - 1/max) / (1/min - 1/max); depths outside the range give sigma outside [0, 1]."""
    return depth_to_disp(np.asarray(depth, dtype=np.float64), min_depth, max_depth)


def wasted_fraction(d_lo: float, d_hi: float, min_depth: float, max_depth: float, space: str = "sigma") -> float:
    """Fraction of the fixed prior [min_depth, max_depth] that a room whose depths lie in [d_lo, d_hi] never uses.

    ``space="sigma"``: measured along the network's output sigma in [0, 1] (Eq. 8 is non-linear, so this is what the
    decoder spends its output range on); ``space="depth"``: along metres.
    """
    lo, hi = float(np.clip(d_lo, min_depth, max_depth)), float(np.clip(d_hi, min_depth, max_depth))
    if space == "depth":
        used = (hi - lo) / (max_depth - min_depth)
    elif space == "sigma":
        used = float(sigma_of_depth(lo, min_depth, max_depth) - sigma_of_depth(hi, min_depth, max_depth))
    else:
        raise ValueError(f"space must be 'sigma' or 'depth'; got {space!r}")
    return 1.0 - used


def test_images(cfg, n: int = 16):
    """``n`` test-split images of ``cfg``'s world, evenly spaced over the split (so over its rooms), unaugmented,
    and their GT depth: ``(n, 3, H, W)`` in [0, 1] and ``(n, 1, H, W)`` metres."""
    test = make_dataset(unaugmented(cfg), "test", depth=True)
    idx = np.linspace(0, len(test) - 1, min(n, len(test))).round().astype(int)
    items = [test[int(i)] for i in idx]
    return torch.stack([it[("color", 0, 0)] for it in items]), torch.stack([it["depth_gt"] for it in items])


def draw_disp_to_depth(min_depth: float = 0.1, max_depth: float = 10.0, stats: dict | None = None,
                       figsize=(11, 3.8)):
    """Widget callback. Left: the curve sigma -> depth of Eq. 8 for [min_depth, max_depth] (log depth axis), with each
    room's GT depth range (``stats``: :func:`mi_lib.lessons.common.room_stats`) as a band and the sigma interval it
    occupies. Right: the fraction of the prior each room wastes, in sigma and in metres."""
    import matplotlib.pyplot as plt
    if not 0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth; got {min_depth}, {max_depth}")
    sigma = torch.linspace(0, 1, 401)
    depth = disp_to_depth(sigma, min_depth, max_depth)[1].numpy()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize, gridspec_kw={"width_ratios": [1.6, 1]})
    ax.plot(sigma.numpy(), depth, "k", lw=2, label=f"d = 1/(a sigma + b), [{min_depth:.2g}, {max_depth:.3g}] m")
    names = list(stats or {})
    for name in names:
        s = stats[name]
        c = ROOM_COLORS.get(name, "tab:green")
        ax.axhspan(s["min"], s["max"], xmin=0.97 - 0.03 * names.index(name), xmax=1.0 - 0.03 * names.index(name),
                   color=c, alpha=0.8)
        s_hi, s_lo = sigma_of_depth([s["min"], s["max"]], min_depth, max_depth)
        ax.axvspan(np.clip(s_lo, 0, 1), np.clip(s_hi, 0, 1), color=c, alpha=0.25,
                   label=f"{name}: {s['min']:.2f}-{s['max']:.2f} m")
    ax.set_yscale("log")
    ax.set_xlim(0, 1)
    ax.set_xlabel("sigmoid output sigma")
    ax.set_ylabel("depth (m, log)")
    ax.set_title("Eq. 8: sigma = 1 -> min depth, sigma = 0 -> max depth")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3, which="both")
    if names:
        x = np.arange(len(names))
        ws = [100 * wasted_fraction(stats[n]["min"], stats[n]["max"], min_depth, max_depth, "sigma") for n in names]
        wd = [100 * wasted_fraction(stats[n]["min"], stats[n]["max"], min_depth, max_depth, "depth") for n in names]
        bx.bar(x - 0.2, ws, 0.4, label="of sigma in [0, 1]", color="0.3")
        bx.bar(x + 0.2, wd, 0.4, label="of metres", color="0.7")
        for xi, a, b in zip(x, ws, wd):
            bx.text(xi - 0.2, a + 1, f"{a:.0f}%", ha="center", fontsize=8)
            bx.text(xi + 0.2, b + 1, f"{b:.0f}%", ha="center", fontsize=8)
        bx.set_xticks(x, names)
        bx.set_ylim(0, 125)
        bx.legend(fontsize=8, loc="upper center", ncol=2)
    bx.set_ylabel("wasted part of the prior (%)")
    bx.set_title("the fixed range a room never uses")
    fig.tight_layout()
    return fig


def draw_room_histograms(rooms: dict, min_depth: float = 0.1, max_depth: float = 10.0, bins: int = 60,
                         figsize=(11, 3.6)):
    """Per room: one image, and the GT depth histograms of all rooms against the fixed range [min, max] (shaded)."""
    import matplotlib.pyplot as plt
    names = list(rooms)
    fig, axes = plt.subplots(1, len(names) + 1, figsize=figsize,
                             gridspec_kw={"width_ratios": [1] * len(names) + [1.6]})
    for ax, name in zip(axes, names):
        r = rooms[name]
        ax.imshow(r["images"][0].permute(1, 2, 0).numpy())
        L = r["size"]
        ax.set_title(f"{name} ({L[0]:.1f} x {L[1]:.1f} x {L[2]:.1f} m)", fontsize=9)
        ax.axis("off")
    hx = axes[-1]
    edges = np.geomspace(min(min_depth, 0.05), max(max_depth, 12.0) * 1.5, bins + 1)
    hx.axvspan(min_depth, max_depth, color="0.85", label=f"fixed prior [{min_depth:g}, {max_depth:g}] m")
    for name in names:
        d = valid_depths(rooms[name]["depths"])
        hx.hist(d, bins=edges, density=True, histtype="stepfilled", alpha=0.5, color=ROOM_COLORS.get(name),
                label=f"{name}: median {np.median(d):.2f} m, max {d.max():.2f} m")
    hx.set_xscale("log")
    hx.set_xlabel("GT depth (m, log)")
    hx.set_ylabel("density")
    hx.legend(fontsize=8)
    hx.set_title("GT depth per room vs the fixed prior", fontsize=10)
    fig.tight_layout()
    return fig


def draw_multiscale(outputs: dict, image, figsize=(12, 2.6)):
    """The image and the decoder's sigmoid outputs ("disp", s) at every scale, each at its own resolution and
    stretched to its own min-max (the range is in the title)."""
    import matplotlib.pyplot as plt
    scales = sorted(k[1] for k in outputs if isinstance(k, tuple) and k[0] == "disp")
    fig, axes = plt.subplots(1, len(scales) + 1, figsize=figsize)
    axes[0].imshow(image.permute(1, 2, 0).numpy() if hasattr(image, "permute") else image)
    axes[0].set_title(f"input {tuple(image.shape[-2:])}", fontsize=9)
    for ax, s in zip(axes[1:], scales):
        d = outputs[("disp", s)][0, 0].detach().numpy()
        ax.imshow(d, cmap="magma", vmin=float(d.min()), vmax=max(float(d.max()), float(d.min()) + 1e-6))
        ax.set_title(f"('disp', {s}) {d.shape}\nsigma {d.min():.3f}-{d.max():.3f}", fontsize=9)
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig


def shared_depth_range(*depths, q=(2, 98)) -> tuple:
    """One colour range (lo, hi) in metres for several depth maps: the lowest ``q[0]``-th and the highest ``q[1]``-th
    percentile of their valid (> 0) values. Each map's bulk then lies inside it, so a prediction far outside the GT's
    range is not clipped to one solid colour (with ``viz.colorize_depth``, everything beyond ``vmax`` is black)."""
    los, his = [], []
    for d in depths:
        d = valid_depths(d)
        if d.size:
            lo, hi = np.percentile(d, q)
            los.append(lo), his.append(hi)
    if not los:
        return 0.0, 1.0
    lo, hi = float(min(los)), float(max(his))
    return lo, max(hi, lo + 1e-3)


def draw_prediction(rooms: dict, preds: dict, frame: int = 0, figsize=(12, 5.2)):
    """Widget callback: per room (rows) image, predicted depth, GT depth (one metric colour scale per row,
    :func:`shared_depth_range` of both; given in the image's title) and the predicted / GT depth histograms, for
    frame ``frame``."""
    import matplotlib.pyplot as plt
    names = list(rooms)
    fig, axes = plt.subplots(len(names), 4, figsize=figsize, squeeze=False)
    for row, name in zip(axes, names):
        r, p = rooms[name], preds[name]
        f = int(np.clip(frame, 0, len(r["images"]) - 1))
        gt, pred = r["depths"][f, 0].numpy(), p["pred"][f, 0].numpy()
        lo, hi = shared_depth_range(gt, pred)
        row[0].imshow(r["images"][f].permute(1, 2, 0).numpy())
        row[0].set_title(f"{name}, frame {f}\ncolour scale {lo:.2f}-{hi:.2f} m (near = bright)", fontsize=9)
        row[1].imshow(colorize_depth(pred, lo, hi))
        row[1].set_title(f"prediction {pred.min():.2f}-{pred.max():.2f} m", fontsize=9)
        row[2].imshow(colorize_depth(gt, lo, hi))
        row[2].set_title(f"GT {gt[gt > 0].min():.2f}-{gt.max():.2f} m", fontsize=9)
        for ax in row[:3]:
            ax.axis("off")
        edges = np.geomspace(0.08, 14, 50)
        row[3].hist(gt[gt > 0], bins=edges, alpha=0.5, label="GT", color=ROOM_COLORS.get(name))
        row[3].hist(pred.ravel(), bins=edges, alpha=0.5, label="prediction", color="0.3")
        row[3].set_xscale("log")
        row[3].set_title(f"AbsRel raw {p['abs_rel_raw']:.2f} / median-scaled {p['abs_rel_median']:.2f}", fontsize=9)
        row[3].legend(fontsize=7)
    axes[-1, 3].set_xlabel("depth (m, log)")
    fig.tight_layout()
    return fig

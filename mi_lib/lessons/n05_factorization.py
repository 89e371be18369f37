"""Notebook 05, depth factorization (MonoIndoor Sec. 3.2, Eq. 9-11, appendix table "Scale regressor"): the figures,
the widgets' callbacks and the data they draw. The equations (D = S x r, the regressor's forward, Eq. 9-10, Eq. 11)
and the experiment on the trained model are written in the notebook's cells.

* :func:`draw_factorization` (widget: S, rel_min): sigma -> depth of the factorized model (depth = S x relative depth,
  ``mi_lib.model``) against Monodepth2's fixed range; :func:`draw_relative_depth`: metric versus relative GT depth
  of a small and a large room (what the decoder has to encode in either case).
* :func:`format_rows`: the scale regressor's table (rows computed in the notebook) as text.
* :func:`attention_entropy`, :func:`draw_attention` (widget: query x, y): the Eq. 9-10 attention of a trained model.
* :func:`prob_head_demo`, :func:`draw_prob_head` (widget: centre, temperature, tilt): Eq. 11 with a real
  ``ProbabilisticScaleHead`` versus ``DirectScaleHead``.
* :func:`room_frames` (data), :func:`draw_scale_vs_depth`, :func:`draw_scene_scale` (widget: frame): the trained
  model's S on rooms of different size.
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.geometry import disp_to_depth
from mi_lib.networks.scale_heads import DirectScaleHead, ProbabilisticScaleHead
from mi_lib.lessons.common import ROOM_COLORS

__all__ = ["draw_factorization", "draw_relative_depth", "format_rows", "attention_entropy", "draw_attention",
           "prob_head_demo", "draw_prob_head", "room_frames", "draw_scale_vs_depth", "draw_scene_scale"]

# ------------------------------------------------------------------------------------------- factorization
def draw_factorization(scale: float = 3.0, rel_min: float = 0.01, stats: dict | None = None, min_depth: float = 0.1,
                       max_depth: float = 10.0, figsize=(11, 3.8)):
    """Widget callback. Left: sigma -> depth, factorized ``S / (1 + (1/rel_min - 1) sigma)`` in [rel_min S, S]
    (solid) against Monodepth2's fixed [min_depth, max_depth] (dashed), with the rooms' GT depth ranges
    (:func:`mi_lib.lessons.common.room_stats`) as bands. Right: relative depth ``r = depth / S`` of Eq. 8 with
    [rel_min, 1]: the decoder's output only has to encode r; S carries the metres."""
    import matplotlib.pyplot as plt
    if not (scale > 0 and 0 < rel_min < 1):
        raise ValueError(f"need scale > 0 and 0 < rel_min < 1; got {scale}, {rel_min}")
    sigma = torch.linspace(0, 1, 401)
    rel = disp_to_depth(sigma, rel_min, 1.0)[1]  # relative depth in [rel_min, 1]
    fixed = disp_to_depth(sigma, min_depth, max_depth)[1]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize, gridspec_kw={"width_ratios": [1.5, 1]})
    ax.plot(sigma, (scale * rel).numpy(), "k", lw=2, label=f"factorized, S = {scale:.2f} m: [{rel_min * scale:.3g}, "
                                                          f"{scale:.3g}] m")
    ax.plot(sigma, fixed.numpy(), "k--", lw=1, label=f"fixed prior [{min_depth:g}, {max_depth:g}] m")
    for i, (name, s) in enumerate((stats or {}).items()):
        ax.axhspan(s["min"], s["max"], xmin=0.97 - 0.03 * i, xmax=1.0 - 0.03 * i,
                   color=ROOM_COLORS.get(name, "tab:green"), alpha=0.8,
                   label=f"{name} GT {s['min']:.2f}-{s['max']:.2f} m")
    ax.set_yscale("log")
    ax.set_xlim(0, 1)
    ax.set_xlabel("sigmoid output sigma")
    ax.set_ylabel("depth (m, log)")
    ax.set_title("depth = S x relative depth: sigma = 0 is the far point S")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3, which="both")
    bx.plot(sigma, rel.numpy(), "tab:purple", lw=2)
    bx.axhline(rel_min, color="0.5", ls=":")
    bx.set_yscale("log")
    bx.set_xlim(0, 1)
    bx.set_xlabel("sigma")
    bx.set_ylabel("relative depth r (log)")
    bx.set_title(f"r = 1 / (1 + (1/rel_min - 1) sigma), rel_min = {rel_min:g}", fontsize=10)
    bx.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def draw_relative_depth(rooms: dict, frame: int = 0, max_depth: float = 10.0, figsize=(10, 5.2)):
    """What the decoder has to encode. Top row: metric GT depth on one shared 0..max_depth scale (Monodepth2's fixed
    range: the bathroom is uniformly "near"). Bottom row: relative depth r = depth / S with S = the frame's max GT
    depth, on one shared 0..1 scale (factorized: both rooms span the range, the far point is r = 1, S holds the
    metres)."""
    import matplotlib.pyplot as plt
    names = list(rooms)
    fig, axes = plt.subplots(2, len(names), figsize=figsize, squeeze=False)
    for col, name in enumerate(names):
        d = rooms[name]["depths"][int(frame), 0].numpy()
        S = float(d.max())
        m = d > 0
        top = axes[0, col].imshow(np.where(m, d, np.nan), cmap="magma_r", vmin=0, vmax=max_depth)
        axes[0, col].set_title(f"{name}: metric depth {d[m].min():.2f}-{S:.2f} m", fontsize=9)
        bot = axes[1, col].imshow(np.where(m, d / S, np.nan), cmap="magma_r", vmin=0, vmax=1)
        axes[1, col].set_title(f"{name}: relative depth r = D / S, S = {S:.2f} m\nr in [{d[m].min() / S:.2f}, 1]",
                               fontsize=9)
        for ax in axes[:, col]:
            ax.axis("off")
    fig.colorbar(top, ax=list(axes[0]), fraction=0.03, label="m")
    fig.colorbar(bot, ax=list(axes[1]), fraction=0.03, label="r")
    return fig


# ------------------------------------------------------------------------------------------- scale networks
def format_rows(rows) -> str:
    """Rows of ``(block, output shape, parameters)`` -> fixed-width text table (parameters 0: left blank)."""
    w = max(len(r[0]) for r in rows) + 2
    lines = ["block".ljust(w) + "output shape".ljust(34) + "params"]
    for name, shape, n in rows:
        lines.append(name.ljust(w) + str(shape).ljust(34) + (f"{n:,}" if n else ""))
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------- attention
def attention_entropy(attention) -> np.ndarray:
    """Entropy of each attention row divided by log N: 1 = uniform (attends everywhere), 0 = one position."""
    a = np.asarray(attention, dtype=np.float64)
    return -(a * np.log(np.clip(a, 1e-12, None))).sum(-1) / np.log(a.shape[-1])


def draw_attention(data: dict, x: int = 0, y: int = 0, figsize=(12, 3.6)):
    """Widget callback: where query position (x, y) of the econv5 grid attends (Eq. 9 softmax row). Left: the row
    upsampled over the image (query cell outlined); middle: the row on the h x w grid; right: the attention each
    position receives on average over all queries.

    ``data``: {"attention": (N, N) array, row i the distribution of query position i over the N = h w positions
    (row-major, index y * w + x), "grid": (h, w) of econv5, "image": (H, W, 3) float in [0, 1]}."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    h, w = data["grid"]
    x, y = int(np.clip(x, 0, w - 1)), int(np.clip(y, 0, h - 1))
    A = data["attention"]
    row = A[y * w + x].reshape(h, w)
    received = A.mean(0).reshape(h, w)
    img = data["image"]
    H, W = img.shape[:2]
    fig, axes = plt.subplots(1, 3, figsize=figsize)
    axes[0].imshow(img)
    axes[0].imshow(row, cmap="inferno", alpha=0.55, extent=(-0.5, W - 0.5, H - 0.5, -0.5), interpolation="bilinear")
    cw, ch = W / w, H / h
    axes[0].add_patch(Rectangle((x * cw - 0.5, y * ch - 0.5), cw, ch, fill=False, ec="cyan", lw=2))
    axes[0].set_title(f"query ({x}, {y}): attention over the image", fontsize=9)
    ent = attention_entropy(A)[y * w + x]
    im = axes[1].imshow(row, cmap="inferno", vmin=0)
    axes[1].add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, ec="cyan", lw=2))
    axes[1].set_title(f"row sum {row.sum():.3f}, max {row.max():.3f}, entropy/log N {ent:.2f}", fontsize=9)
    fig.colorbar(im, ax=axes[1], fraction=0.04)
    im = axes[2].imshow(received, cmap="viridis")
    axes[2].set_title(f"mean attention received (uniform = {1 / (h * w):.3f})", fontsize=9)
    fig.colorbar(im, ax=axes[2], fraction=0.04)
    for ax in axes:
        ax.set_xticks([]), ax.set_yticks([])
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- Eq. 11 head
@torch.no_grad()
def prob_head_demo(center: float = 4.0, temperature: float = 1.0, tilt: float = 0.0, spread: float = 1.5,
                   num_bins: int = 11, d_max: float = 10.0) -> dict:
    """A real ``ProbabilisticScaleHead`` whose FC layer is set so that its logits are
    ``-(bins - center)^2 / (2 spread^2) / temperature + tilt * bins / d_max`` (the feature vector is the bump, the
    weight is I / temperature, the bias the tilt). Returns {"bins", "features" (the head's input), "logits",
    "probs" (NB,) arrays, "scale" float metres, "head"}."""
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0; got {temperature}")
    with torch.random.fork_rng():  # its random init is overwritten: leave the caller's random stream untouched
        head = ProbabilisticScaleHead(num_bins, num_bins=num_bins, d_max=d_max)
    bins = head.bins
    head.fc.weight.copy_(torch.eye(num_bins) / temperature)
    head.fc.bias.copy_(tilt * bins / d_max)
    feat = -((bins - center) ** 2) / (2 * spread ** 2)
    scale, probs = head(feat[None])
    return {"bins": bins.numpy(), "features": feat.numpy(), "logits": head.fc(feat[None])[0].numpy(),
            "probs": probs[0].numpy(),
            "scale": float(scale[0, 0]), "head": head}


@torch.no_grad()
def _heads_along(alphas, num_bins: int = 11, d_max: float = 10.0):
    """S of both heads for features alpha * u: probabilistic logits alpha * (bins / d_max - 1/2) (a tilt),
    direct ``softplus(alpha + b0)`` with its initial bias b0 (S = d_max / 2 at alpha = 0)."""
    a = torch.as_tensor(alphas, dtype=torch.float32)[:, None]
    with torch.random.fork_rng():  # both inits are overwritten: leave the caller's random stream untouched
        prob = ProbabilisticScaleHead(1, num_bins=num_bins, d_max=d_max)
        direct = DirectScaleHead(1, d_max=d_max)
    prob.fc.weight.copy_((prob.bins / d_max - 0.5)[:, None])
    prob.fc.bias.zero_()
    direct.fc.weight.fill_(1.0)
    return prob(a)[0][:, 0].numpy(), direct(a)[0][:, 0].numpy()


def draw_prob_head(center: float = 4.0, temperature: float = 1.0, tilt: float = 0.0, spread: float = 1.5,
                   figsize=(11, 3.6)):
    """Widget callback. Left: the bin distribution softmax(S~) of Eq. 11 and its expectation S (red) vs the argmax
    bin. Right: S along one feature direction for the probabilistic head (bounded by [0, D_max]) and for direct
    regression (``DirectScaleHead``, softplus: unbounded)."""
    import matplotlib.pyplot as plt
    d = prob_head_demo(center, temperature, tilt, spread)
    bins, probs = d["bins"], d["probs"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize)
    ax.bar(bins, probs, width=0.8 * (bins[1] - bins[0]), color="tab:blue", alpha=0.8)
    ax.axvline(d["scale"], color="tab:red", lw=2, label=f"S = sum(bins x probs) = {d['scale']:.2f} m")
    ax.axvline(bins[np.argmax(probs)], color="0.3", ls="--", label=f"argmax bin {bins[np.argmax(probs)]:.0f} m")
    ax.set_xlabel("bin s (m)")
    ax.set_ylabel("softmax probability")
    ax.set_ylim(0, 1)
    ax.set_title(f"Eq. 11 (T = {temperature:.2f}, tilt = {tilt:.1f}): probs sum to {probs.sum():.3f}", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    alphas = np.linspace(-30, 30, 241)
    sp, sd = _heads_along(alphas)
    bx.plot(alphas, sp, "tab:blue", lw=2, label="probabilistic (Eq. 11)")
    bx.plot(alphas, sd, "tab:red", lw=2, label="direct: softplus(z)")
    bx.axhspan(0, 10, color="0.9", zorder=0, label="[0, D_max]")
    bx.set_xlabel("feature magnitude alpha along one direction")
    bx.set_ylabel("S (m)")
    bx.set_ylim(-1, 36)
    bx.set_title("bounded expectation vs unbounded regression", fontsize=10)
    bx.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------- trained model
def room_frames(height: int, width: int, num_scenes: int = 6, frames: int = 4, split: str = "test", seed: int = 0,
                frame_step: int = 4, mode: str = "handheld") -> dict:
    """``frames`` kept frames (``frame_step`` apart along the trajectory) of each of the first ``num_scenes`` rooms of
    the synthetic ``split``, whose sizes follow the schedule t = 0, 1, 0.5, 0.25, ... (bathroom to hall).

    Returns {"images": (F, 3, H, W) float tensor in [0, 1], "depths": list of F (H, W) float32 arrays, GT z-depth
    metres (0 = invalid), "scene": (F,) room index, "t": (F,) room size in [0, 1], "names": the rooms' names},
    F = num_scenes * frames, room by room."""
    n = (frames - 1) * frame_step + 1
    ds = SyntheticDataset(split, num_scenes=num_scenes, frames_per_scene=max(n, 2), height=height, width=width,
                          seed=seed, frame_ids=(0,), mode=mode)
    ims, deps, scene = [], [], []
    for i in range(num_scenes):
        for k in range(0, n, frame_step):
            rgb, d = ds.frame(i, k)
            ims.append(torch.from_numpy(rgb).permute(2, 0, 1).float() / 255.0)
            deps.append(d)
            scene.append(i)
    return {"images": torch.stack(ims), "depths": deps, "scene": np.array(scene),
            "t": np.array([ds.scene(i).t for i in scene]), "names": [ds.scene_name(i) for i in range(num_scenes)]}


def draw_scale_vs_depth(data: dict, figsize=(11, 3.8)):
    """Left: predicted S against each frame's max GT depth (colour: room size t), with the identity and the
    best global ratio (self-supervised S is only defined up to one global factor). Right: median predicted depth
    against median GT depth, the same way.

    ``data``: (F,) arrays "scale", "gt_max", "gt_median", "pred_median" (metres), "t", and "d_max" (the bins' top,
    dashed), as the notebook computes them from :func:`room_frames`."""
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=figsize)
    for ax, (x, y, xl, yl) in zip(axes, ((data["gt_max"], data["scale"], "max GT depth (m)", "predicted S (m)"),
                                         (data["gt_median"], data["pred_median"], "median GT depth (m)",
                                          "median predicted depth (m)"))):
        k = float(np.exp(np.median(np.log(y) - np.log(x))))
        sc = ax.scatter(x, y, c=data["t"], cmap="viridis", vmin=0, vmax=1, s=30)
        lim = [0, max(x.max(), y.max()) * 1.1]
        ax.plot(lim, lim, "k:", lw=1, label="y = x")
        ax.plot(lim, [k * v for v in lim], "tab:red", lw=1, label=f"y = {k:.2f} x (median ratio)")
        with np.errstate(invalid="ignore", divide="ignore"):  # a constant prediction has no correlation
            r = np.corrcoef(np.log(x), np.log(y))[0, 1]
        rs = f"{r:.2f}" if np.isfinite(r) else "n/a (constant)"
        ax.set_title(f"{yl} vs {xl}\nlog-log correlation {rs}", fontsize=9)
        ax.set_xlabel(xl), ax.set_ylabel(yl)
        ax.set_xlim(lim), ax.set_ylim(lim)
        ax.legend(fontsize=8, loc="upper left")
    axes[0].axhline(data["d_max"], color="0.5", ls="--", lw=1)
    fig.colorbar(sc, ax=axes, fraction=0.03, label="room size t (0 bathroom, 1 hall)")
    return fig


def draw_scene_scale(data: dict, index: int = 0, figsize=(11, 3.4)):
    """Widget callback: frame ``index`` and the trained model's scale distribution (Eq. 11) with S and the frame's
    max GT depth. ``data``: :func:`room_frames`'s "images", "names", "scene", "t" with the model's "scale" (F,),
    "probs" (F, NB) or None, "bins" (NB,), and "gt_max" (F,), "d_max"."""
    import matplotlib.pyplot as plt
    i = int(np.clip(index, 0, len(data["scale"]) - 1))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize, gridspec_kw={"width_ratios": [1, 1.4]})
    ax.imshow(data["images"][i].permute(1, 2, 0).numpy())
    ax.set_title(f"{data['names'][data['scene'][i]]} (t = {data['t'][i]:.2f})", fontsize=9)
    ax.axis("off")
    if data["probs"] is not None:
        b = data["bins"]
        bx.bar(b, data["probs"][i], width=0.8 * (b[1] - b[0]), color="tab:blue", alpha=0.8)
    bx.axvline(data["scale"][i], color="tab:red", lw=2, label=f"predicted S = {data['scale'][i]:.2f}")
    bx.axvline(data["gt_max"][i], color="k", ls="--", label=f"max GT depth = {data['gt_max'][i]:.2f} m")
    bx.set_xlim(-0.5, data["d_max"] + 0.5)
    bx.set_xlabel("bin s (m)")
    bx.set_ylabel("probability")
    bx.legend(fontsize=8)
    bx.set_title("the trained model's scale distribution", fontsize=10)
    fig.tight_layout()
    return fig

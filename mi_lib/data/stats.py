"""Statistics of the two indoor challenges (MonoIndoor Sec. 1): (i) the depth range varies a lot across scenes and
frames, (ii) hand-held indoor motion has strong rotation, while driving motion is mostly translational.

Works on a ``SyntheticDataset``, on any ``SequenceDataset`` with GT poses and depth (7-Scenes, TUM, ...), or on a list
of :class:`SeqView`. "Frame pairs" are consecutive frames as the dataset pairs them (kept frames for synthetic data,
``frame_step`` apart for the real readers), i.e. the (0, +1) pairs a training triplet uses.

Pixel motion of a pair (target t, source s) at pixel p with depth D(p):
    rotation-induced motion  |pi(K R K^-1 p) - p|                    (infinite homography, depth independent)
    translation parallax     |pi(K (R D K^-1 p + t)) - pi(K R K^-1 p)|  (the part that carries the depth signal)
with (R, t) = T_src_tgt; per pair the median over valid pixels, reported at a chosen image width (pixels scale with
width; K is scaled with ``geometry.scale_intrinsics`` conventions).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from mi_lib.geometry import rotation_angle_deg
from mi_lib.data.sequence import SequenceDataset
from mi_lib.data.synthetic.dataset import SyntheticDataset

__all__ = ["SeqView", "sequences_of", "relative_motion", "pair_pixel_motion", "rotation_stats", "depth_range_stats",
           "parallax_stats", "summarize", "format_summary"]


@dataclass
class SeqView:
    """What the statistics need of one sequence: ``poses`` (N, 4, 4) camera-to-world of consecutive frames,
    ``depth(i) -> (H, W)`` float metres (0 invalid) of frame i, ``K`` (3, 3) at the depth's size."""
    name: str
    K: np.ndarray
    poses: np.ndarray
    depth: Callable[[int], np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.poses)


def sequences_of(source) -> list[SeqView]:
    """A SyntheticDataset, a SequenceDataset, a SeqView or a list of SeqView -> list of :class:`SeqView`."""
    if isinstance(source, SeqView):
        return [source]
    if isinstance(source, SyntheticDataset):
        return [SeqView(source.scene_name(i), source.K, source.trajectory(i).poses,
                        (lambda k, i=i: source.frame(i, k)[1])) for i in range(source.num_scenes)]
    if isinstance(source, SequenceDataset):
        out, step = [], source.frame_step
        for seq in source.sequences:
            if seq.poses is None:
                raise ValueError(f"sequence {seq.name} has no GT poses; motion statistics need them")
            depth = None
            if seq.depth is not None:
                depth = (lambda j, seq=seq: seq.depth_reader(seq.depth[j * step]))
            out.append(SeqView(seq.name, seq.K, seq.poses[::step], depth))
        return out
    if isinstance(source, (list, tuple)) and all(isinstance(s, SeqView) for s in source):
        return list(source)
    raise ValueError(f"expected a SyntheticDataset, a SequenceDataset or SeqView(s); got {type(source).__name__}")


def relative_motion(poses: np.ndarray):
    """Consecutive camera-to-world poses (N, 4, 4) -> (rotation angles (N-1,) degrees, translations (N-1,) metres)."""
    poses = np.asarray(poses, dtype=np.float64)
    rel = np.linalg.inv(poses[1:]) @ poses[:-1]  # T_src_tgt with target k, source k + 1
    return rotation_angle_deg(rel), np.linalg.norm(rel[:, :3, 3], axis=1)


def pair_pixel_motion(depth: np.ndarray, K: np.ndarray, T_src_tgt: np.ndarray):
    """Per-pixel rotation-induced motion and translation parallax, pixels at the depth's resolution.

    Args:
        depth: (H, W) target depth metres, 0 invalid. K: (3, 3). T_src_tgt: (4, 4).
    Returns:
        rot_px (H, W), trans_px (H, W), valid (H, W) bool (valid depth, in front of both cameras).
    """
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    pix = np.stack([u, v, np.ones_like(u)], 0).reshape(3, -1)  # (3, P)
    K = np.asarray(K, dtype=np.float64)[:3, :3]
    rays = np.linalg.inv(K) @ pix
    R, t = T_src_tgt[:3, :3], T_src_tgt[:3, 3:4]
    xr = K @ (R @ rays)  # (3, P) rotated rays
    xf = K @ (R @ (rays * depth.reshape(1, -1)) + t)
    d = depth.reshape(-1)
    valid = (d > 0) & (xr[2] > 1e-6) & (xf[2] > 1e-6)
    pr = xr[:2] / np.where(valid, xr[2], 1.0)
    pf = xf[:2] / np.where(valid, xf[2], 1.0)
    rot = np.linalg.norm(pr - pix[:2], axis=0)
    trans = np.linalg.norm(pf - pr, axis=0)
    return rot.reshape(H, W), trans.reshape(H, W), valid.reshape(H, W)


def _summary(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "p10": float("nan"), "p90": float("nan")}
    return {"mean": float(x.mean()), "median": float(np.median(x)), "p10": float(np.percentile(x, 10)),
            "p90": float(np.percentile(x, 90))}


def rotation_stats(source) -> dict:
    """Inter-frame rotation angle (degrees) and translation (metres) over all frame pairs.

    Returns dict: "rotation_deg" (N,), "translation_m" (N,), "scene" (N,) sequence index, "names", and
    "rotation_summary" / "translation_summary" (mean, median, p10, p90).
    """
    rots, trans, scene, seqs = [], [], [], sequences_of(source)
    for i, s in enumerate(seqs):
        a, t = relative_motion(s.poses)
        rots.append(a), trans.append(t), scene.append(np.full(len(a), i))
    rot, tr = np.concatenate(rots), np.concatenate(trans)
    return {"rotation_deg": rot, "translation_m": tr, "scene": np.concatenate(scene), "names": [s.name for s in seqs],
            "rotation_summary": _summary(rot), "translation_summary": _summary(tr)}


def _frames(n, every, max_frames):
    idx = np.arange(0, n, max(1, int(every)))
    return idx[:max_frames] if max_frames is not None else idx


def depth_range_stats(source, every: int = 1, max_frames: int | None = None) -> dict:
    """Per-frame maximum / median / minimum valid depth, and their spread across scenes.

    Args:
        every: use every n-th frame; max_frames: at most that many frames per sequence.
    Returns dict: "max_depth", "median_depth", "min_depth" (F,) metres, "scene" (F,), "names",
        "scene_max" (S,) max over each scene's frames, "scene_median" (S,) median of per-frame medians,
        "scene_spread" = max(scene_max) / min(scene_max), "frame_spread" = p95 / p5 of the per-frame maxima.
    """
    mx, md, mn, scene, seqs = [], [], [], [], sequences_of(source)
    for i, s in enumerate(seqs):
        if s.depth is None:
            raise ValueError(f"sequence {s.name} has no depth; depth-range statistics need GT depth")
        for k in _frames(len(s), every, max_frames):
            d = np.asarray(s.depth(int(k)))
            d = d[d > 0]
            if d.size == 0:
                continue
            mx.append(d.max()), md.append(np.median(d)), mn.append(d.min()), scene.append(i)
    mx, md, mn, scene = (np.asarray(a, dtype=np.float64) for a in (mx, md, mn, scene))
    if mx.size == 0:
        raise ValueError("no frame with valid depth")
    scene = scene.astype(int)
    present = np.unique(scene)
    scene_max = np.array([mx[scene == i].max() for i in present])
    scene_med = np.array([np.median(md[scene == i]) for i in present])
    return {"max_depth": mx, "median_depth": md, "min_depth": mn, "scene": scene, "names": [s.name for s in seqs],
            "scene_max": scene_max, "scene_median": scene_med,
            "scene_spread": float(scene_max.max() / scene_max.min()),
            "frame_spread": float(np.percentile(mx, 95) / np.percentile(mx, 5)),
            "max_summary": _summary(mx), "median_summary": _summary(md)}


def parallax_stats(source, width: int = 128, every: int = 1, max_pairs: int | None = None,
                   pixel_step: int = 2) -> dict:
    """Rotation-induced pixel motion versus translation parallax of frame pairs, in pixels at image ``width``.

    Args:
        width: report pixels for images this wide (motion scales linearly with the width).
        every, max_pairs: use every n-th pair, at most ``max_pairs`` per sequence.
        pixel_step: evaluate every n-th pixel in each direction (speed).
    Returns dict: "rotation_px" (N,), "parallax_px" (N,) per-pair medians over valid pixels, "scene" (N,),
        "rotation_summary", "parallax_summary", "ratio" = median(parallax) / median(rotation).
    """
    if width <= 0:
        raise ValueError(f"width must be positive; got {width}")
    rot, par, scene, seqs = [], [], [], sequences_of(source)
    for i, s in enumerate(seqs):
        if s.depth is None:
            raise ValueError(f"sequence {s.name} has no depth; parallax statistics need GT depth")
        for k in _frames(len(s) - 1, every, max_pairs):
            k = int(k)
            d = np.asarray(s.depth(k), dtype=np.float64)
            T = np.linalg.inv(s.poses[k + 1]) @ s.poses[k]  # T_src_tgt, source k + 1
            step = max(1, int(pixel_step))
            Ks = np.asarray(s.K, dtype=np.float64)[:3, :3].copy()
            Ks[:2] /= step  # subsampled grid: pixel (i, j) of d[::step, ::step] is pixel (step i, step j)
            r, p, valid = pair_pixel_motion(d[::step, ::step], Ks, T)
            if not valid.any():
                continue
            scale = width / (d.shape[1] / step)
            rot.append(np.median(r[valid]) * scale), par.append(np.median(p[valid]) * scale), scene.append(i)
    rot, par = np.asarray(rot), np.asarray(par)
    ratio = float(np.median(par) / max(np.median(rot), 1e-12)) if rot.size else float("nan")
    return {"rotation_px": rot, "parallax_px": par, "scene": np.asarray(scene, dtype=int), "width": int(width),
            "names": [s.name for s in seqs], "rotation_summary": _summary(rot), "parallax_summary": _summary(par),
            "ratio": ratio}


def summarize(source, width: int = 128, every: int = 1, max_frames: int | None = None) -> dict:
    """One flat dict of the headline numbers (for tables comparing handheld / mav / driving / real data)."""
    r = rotation_stats(source)
    d = depth_range_stats(source, every, max_frames)
    p = parallax_stats(source, width, every, max_frames)
    return {"rotation_deg_median": r["rotation_summary"]["median"], "rotation_deg_mean": r["rotation_summary"]["mean"],
            "translation_m_median": r["translation_summary"]["median"],
            f"rotation_px_median@{width}": p["rotation_summary"]["median"],
            f"parallax_px_median@{width}": p["parallax_summary"]["median"],
            "max_depth_median": d["max_summary"]["median"], "max_depth_min_scene": float(d["scene_max"].min()),
            "max_depth_max_scene": float(d["scene_max"].max()), "max_depth_scene_spread": d["scene_spread"],
            "max_depth_frame_spread": d["frame_spread"]}


def format_summary(rows: dict) -> str:
    """{label: summarize(...)} -> a fixed-width text table, one row per label."""
    if not rows:
        return ""
    keys = list(next(iter(rows.values())))
    lw = max(len(str(k)) for k in rows) + 2
    head = "".ljust(lw) + "".join(k[:22].rjust(24) for k in keys)
    lines = [head] + [str(lab).ljust(lw) + "".join(f"{v[k]:24.3f}" for k in keys) for lab, v in rows.items()]
    return "\n".join(lines)

"""A clip's depth as a video, and how much it flickers (issue 32, "Depth video").

:func:`clip_range` picks ONE colour range for a whole clip (the 2nd-98th percentile of every frame's depth pooled:
no per-frame rescaling, so a colour means the same depth in every frame); :func:`side_by_side` draws a frame next to
its colour-mapped depth; :func:`write_mp4` writes them as an mp4 (OpenCV's ``mp4v``; no ffmpeg needed).

The temporal-stability figure (:func:`stability`) is the median over frame pairs of :func:`frame_change`: the median
over pixels of ``|d_t / med(d_t) - d_{t-1} / med(d_{t-1})|`` (median normalisation removes a per-frame global scale
change, which the up-to-scale models may show; what is left is flicker of the shape). The pixels that count are the
static ones (:func:`static_mask`): valid (finite, > 0) depth in both frames where the image itself barely changed
(mean |RGB_t - RGB_{t-1}| < ``STATIC_RGB_CHANGE``), so the camera's own motion is not counted as flicker. 0 is a
perfectly steady shape; 0.05 means the typical static pixel's normalised depth moves 5 % between frames.
"""
from __future__ import annotations

import os
import cv2
import numpy as np

from mi_lib.data.io import atomic_path

__all__ = ["RANGE_PERCENTILES", "STATIC_RGB_CHANGE", "SAMPLE_SIDE", "range_sample", "clip_range", "static_mask",
           "frame_change", "stability", "side_by_side", "write_mp4"]

RANGE_PERCENTILES = (2.0, 98.0)
STATIC_RGB_CHANGE = 8.0 / 255.0  # mean absolute change of a pixel's RGB in [0, 1] below which it counts as static
SAMPLE_SIDE = 128  # each frame's depth is subsampled to about this long side for the clip's percentiles


def range_sample(depth: np.ndarray, side: int = SAMPLE_SIDE) -> np.ndarray:
    """The valid (finite, > 0) values of an (H, W) depth on a regular grid of about ``side`` on its long side
    (1-D float64): what :func:`clip_range` pools, a few kB a frame however long the clip."""
    d = np.asarray(depth, dtype=np.float64)
    step = max(1, int(np.ceil(max(d.shape[:2]) / side)))
    d = d[::step, ::step].ravel()
    return d[np.isfinite(d) & (d > 0)]


def clip_range(samples, percentiles: tuple[float, float] = RANGE_PERCENTILES) -> tuple[float, float]:
    """(vmin, vmax) metres: the ``percentiles`` of all frames' depth values pooled (``samples``: one array per frame,
    e.g. :func:`range_sample`). ValueError when no frame has a valid depth."""
    pooled = np.concatenate([np.asarray(s, dtype=np.float64).ravel() for s in samples] or [np.zeros(0)])
    pooled = pooled[np.isfinite(pooled) & (pooled > 0)]
    if pooled.size == 0:
        raise ValueError("no valid (finite, positive) depth in any frame: no colour range to pick")
    lo, hi = np.percentile(pooled, percentiles)
    return float(lo), float(max(hi, lo + 1e-6))


def static_mask(rgb_prev: np.ndarray, rgb: np.ndarray, threshold: float = STATIC_RGB_CHANGE) -> np.ndarray:
    """(H, W) bool: pixels whose mean absolute RGB change between two (H, W, 3) uint8 frames is below
    ``threshold`` (in [0, 1] units)."""
    diff = np.abs(rgb.astype(np.float32) - rgb_prev.astype(np.float32)).mean(axis=2) / 255.0
    return diff < threshold


def frame_change(d_prev: np.ndarray, d: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, int]:
    """(median over pixels of ``|d / med(d) - d_prev / med(d_prev)|``, the number of pixels it is over) of two
    (H, W) depths; each median of normalisation over that frame's valid pixels, the change over the pixels valid in
    both (and in ``mask``). (nan, 0) when none count."""
    va, vb = np.isfinite(d_prev) & (d_prev > 0), np.isfinite(d) & (d > 0)
    if not va.any() or not vb.any():
        return float("nan"), 0
    na = d_prev / np.median(d_prev[va])
    nb = d / np.median(d[vb])
    use = va & vb if mask is None else va & vb & mask
    if not use.any():
        return float("nan"), 0
    return float(np.median(np.abs(nb[use] - na[use]))), int(use.sum())


def stability(changes) -> float:
    """The median of the per-pair :func:`frame_change` values that are defined (nan when none is)."""
    c = np.asarray([v for v in changes if np.isfinite(v)], dtype=np.float64)
    return float(np.median(c)) if c.size else float("nan")


def side_by_side(rgb: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB frame | (h, w, 3) uint8 colour-mapped depth -> one (H', 2 W', 3) uint8 BGR video frame:
    the frame resized to the depth map's size, both cropped to even sides (what mp4 encoders want)."""
    h, w = colour.shape[:2]
    frame = rgb if rgb.shape[:2] == (h, w) else cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    h2, w2 = max(2, h - h % 2), max(2, w - w % 2)
    both = np.concatenate([frame[:h2, :w2], colour[:h2, :w2]], axis=1)
    return np.ascontiguousarray(cv2.cvtColor(both, cv2.COLOR_RGB2BGR))


def write_mp4(frames, path, fps: float) -> int:
    """Write the (H, W, 3) uint8 BGR ``frames`` (an iterable, all of the first's size) as an mp4 (OpenCV's
    ``mp4v``) to ``path``, atomically (:func:`mi_lib.data.io.atomic_path`); returns the number of frames."""
    n, size, writer = 0, None, None
    with atomic_path(path, suffix=".mp4") as tmp:
        try:
            for bgr in frames:
                if writer is None:
                    size = (bgr.shape[1], bgr.shape[0])
                    writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), float(fps), size)
                    if not writer.isOpened():
                        raise OSError(f"OpenCV cannot write an mp4 (mp4v) video to {path}")
                if (bgr.shape[1], bgr.shape[0]) != size:
                    raise ValueError(f"video frame {n}: size {bgr.shape[1]}x{bgr.shape[0]} differs from the first "
                                     f"frame's {size[0]}x{size[1]}")
                writer.write(bgr)
                n += 1
        finally:
            if writer is not None:
                writer.release()
        if n == 0 or os.path.getsize(tmp) == 0:
            raise OSError(f"no video frames were written to {path}")
    return n

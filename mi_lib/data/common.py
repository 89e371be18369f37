"""The common sample layout every dataset returns (Monodepth2's, which MonoIndoor inherits; Sec. 3.1).

A sample is a dict with keys
    ("color", f, s)      (3, H_s, W_s) float32 in [0, 1], frame f at pyramid level s (H_s = H // 2**s)
    ("color_aug", f, s)  the same after colour jitter (network input only; identical to "color" without augmentation)
    ("K", s), ("inv_K", s)  (4, 4) float32 intrinsics at level s, pixels
    "depth_gt"           (1, H, W) float32 metres, 0 = invalid (present when the source has depth)
    ("T_gt", f)          (4, 4) float32 T_src_tgt for source f: target-camera points -> frame-f camera points
    ("T_geo", f)         (4, 4) float32 an estimated T_src_tgt (the geometric initial pose, mi_lib/data/geo_pose.py)
All datasets (synthetic and real) build it through :func:`make_sample`, so the layout is identical.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch

from mi_lib.geometry import intrinsics_pyramid

__all__ = ["make_sample", "check_resolution", "jitter_params", "apply_jitter"]


def check_resolution(height: int, width: int) -> None:
    """Raise ValueError unless height and width are positive multiples of 32 (the encoder downsamples by 32)."""
    for name, v in (("height", height), ("width", width)):
        if not isinstance(v, (int, np.integer)) or v <= 0 or v % 32:
            raise ValueError(f"{name} must be a positive multiple of 32; got {v!r}")


def _resize(img: np.ndarray, h: int, w: int, nearest: bool = False) -> np.ndarray:
    if img.shape[:2] == (h, w):
        return img
    if nearest:
        return cv2.resize(img, (w, h), interpolation=cv2.INTER_NEAREST)
    shrink = h < img.shape[0]
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def jitter_params(rng: np.random.Generator, brightness=0.2, contrast=0.2, saturation=0.2, hue=0.1):
    """Monodepth2's ColorJitter ranges: factors in [1-b, 1+b] etc., hue shift in [-hue, hue] (fraction of a turn)."""
    return (rng.uniform(1 - brightness, 1 + brightness), rng.uniform(1 - contrast, 1 + contrast),
            rng.uniform(1 - saturation, 1 + saturation), rng.uniform(-hue, hue))


def apply_jitter(img: np.ndarray, params) -> np.ndarray:
    """Colour jitter of an (H, W, 3) float32 image in [0, 1]: brightness, contrast, saturation, hue."""
    b, c, s, h = params
    out = np.clip(img * b, 0, 1)
    gray = out @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    out = np.clip((out - gray.mean()) * c + gray.mean(), 0, 1)
    gray = (out @ np.array([0.299, 0.587, 0.114], dtype=np.float32))[..., None]
    out = np.clip((out - gray) * s + gray, 0, 1).astype(np.float32)
    if h != 0:
        hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)  # H in [0, 360)
        hsv[..., 0] = (hsv[..., 0] + h * 360.0) % 360.0
        out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    return np.clip(out, 0, 1).astype(np.float32)


_FLIP = np.diag([-1.0, 1.0, 1.0, 1.0])


def make_sample(frames: dict, K: np.ndarray, height: int, width: int, num_scales: int = 4,
                depth_gt: np.ndarray | None = None, poses_c2w: dict | None = None, color_aug: bool = False,
                flip: bool = False, rng: np.random.Generator | None = None, init_poses: dict | None = None) -> dict:
    """Build one training/evaluation sample.

    Args:
        frames: {frame_id: (H0, W0, 3) uint8 RGB (or float in [0, 1])}; frame id 0 is the target.
        K: (3, 3) intrinsics at (H0, W0), pixels.
        height, width: output size (multiples of 32).
        num_scales: pyramid levels.
        depth_gt: (H0, W0) target depth in metres, 0 = invalid; resized with nearest neighbour.
        poses_c2w: {frame_id: (4, 4) camera-to-world}; gives ("T_gt", f) = inv(T_w_f) @ T_w_0.
        color_aug: draw colour jitter with p = 0.5 (same parameters for all frames of the sample).
        flip: mirror every frame horizontally. K stays valid after the new principal point cx' = W - 1 - cx, and
            the GT pose becomes F T F with F = diag(-1, 1, 1, 1) (the mirrored world), so geometry stays consistent.
        rng: random generator for the jitter (defaults to a fresh unseeded one).
        init_poses: {source id: (4, 4) T_src_tgt} estimated elsewhere (the geometric initial pose,
            :mod:`mi_lib.data.geo_pose`) -> ("T_geo", f), flipped like the GT pose (F T F).
    Returns:
        the sample dict described in the module docstring.
    """
    check_resolution(height, width)
    if 0 not in frames:
        raise ValueError(f"frames must contain the target frame id 0; got ids {sorted(frames)}")
    h0, w0 = next(iter(frames.values())).shape[:2]
    K = _output_intrinsics(K, (h0, w0), height, width, flip)
    jitter = _draw_jitter(rng) if color_aug else None
    sample = {}
    for f, img in frames.items():
        if img.shape[:2] != (h0, w0):
            raise ValueError(f"frame {f} has size {img.shape[:2]}, expected {(h0, w0)} like the other frames")
        sample.update(_color_pyramid(f, img, height, width, num_scales, flip, jitter))
    sample.update(_intrinsics_entries(K, num_scales))
    if depth_gt is not None:
        sample["depth_gt"] = _depth_entry(depth_gt, height, width, flip)
    if poses_c2w is not None:
        sample.update(_relative_poses(poses_c2w, frames, flip))
    for f, T in (init_poses or {}).items():
        T = np.asarray(T, dtype=np.float64)
        sample[("T_geo", f)] = torch.from_numpy((_FLIP @ T @ _FLIP if flip else T).astype(np.float32))
    return sample


def _output_intrinsics(K, in_hw: tuple, height: int, width: int, flip: bool) -> np.ndarray:
    """(3, 3) intrinsics at ``in_hw`` (H0, W0), pixels -> (3, 3) float64 K of the (height, width) output: rows 0 / 1
    scaled by width / W0 and height / H0; when ``flip``, the principal point mirrored, cx' = width - 1 - cx."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be a 3x3 matrix; got shape {K.shape}")
    K = K.copy()
    K[0] *= width / in_hw[1]
    K[1] *= height / in_hw[0]
    if flip:
        K[0, 2] = width - 1 - K[0, 2]
    return K


def _draw_jitter(rng: np.random.Generator | None):
    """Colour-jitter parameters (:func:`jitter_params`) with p = 0.5, else None; ``rng`` None = a fresh unseeded one."""
    rng = rng if rng is not None else np.random.default_rng()
    return jitter_params(rng) if rng.random() < 0.5 else None


def _color_pyramid(f, img: np.ndarray, height: int, width: int, num_scales: int, flip: bool, jitter) -> dict:
    """("color", f, s) and ("color_aug", f, s) for s < num_scales: (3, H // 2**s, W // 2**s) float32 in [0, 1] from
    the (H0, W0, 3) uint8 (/ 255) or float frame ``img``, resized to (height, width) first, then mirrored when
    ``flip``. "color_aug" is the jittered copy, or the very same tensor as "color" when ``jitter`` is None."""
    img = img.astype(np.float32) / 255.0 if img.dtype == np.uint8 else img.astype(np.float32)
    img = _resize(img, height, width)
    if flip:
        img = img[:, ::-1]
    out = {}
    for s in range(num_scales):
        im_s = _resize(img, height // 2 ** s, width // 2 ** s)
        t = torch.from_numpy(np.ascontiguousarray(im_s.transpose(2, 0, 1)))
        out[("color", f, s)] = t
        out[("color_aug", f, s)] = (torch.from_numpy(np.ascontiguousarray(
            apply_jitter(im_s, jitter).transpose(2, 0, 1))) if jitter is not None else t)
    return out


def _intrinsics_entries(K: np.ndarray, num_scales: int) -> dict:
    """("K", s) and ("inv_K", s): (4, 4) float32 intrinsics of pyramid level s (size / 2**s) and their inverses."""
    out = {}
    for s, Ks in enumerate(intrinsics_pyramid(K.astype(np.float32), num_scales)):
        out[("K", s)] = torch.from_numpy(Ks.astype(np.float32))
        out[("inv_K", s)] = torch.from_numpy(np.linalg.inv(Ks).astype(np.float32))
    return out


def _depth_entry(depth_gt, height: int, width: int, flip: bool) -> torch.Tensor:
    """(H0, W0) depth in metres (0 = invalid) -> (1, height, width) float32 by nearest neighbour, mirrored when
    ``flip``."""
    d = _resize(np.asarray(depth_gt, dtype=np.float32), height, width, nearest=True)
    if flip:
        d = d[:, ::-1]
    return torch.from_numpy(np.ascontiguousarray(d))[None]


def _relative_poses(poses_c2w: dict, frames: dict, flip: bool) -> dict:
    """("T_gt", f) for every source frame f != 0: (4, 4) float32 T_src_tgt = inv(T_w_f) @ T_w_0 from the (4, 4)
    camera-to-world ``poses_c2w``; F T F with F = diag(-1, 1, 1, 1) when ``flip`` (the mirrored world)."""
    T_w_0 = np.asarray(poses_c2w[0], dtype=np.float64)
    out = {}
    for f in frames:
        if f == 0:
            continue
        T = np.linalg.inv(np.asarray(poses_c2w[f], dtype=np.float64)) @ T_w_0
        if flip:
            T = _FLIP @ T @ _FLIP
        out[("T_gt", f)] = torch.from_numpy(T.astype(np.float32))
    return out

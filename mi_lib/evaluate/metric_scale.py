"""Metres from one known number (issue 32): the global scale factor of a self-supervised model, and the room's size.

Self-supervised depth and the pose network's translation share one unknown global scale (Eq. 4: the warp
``K T_src_tgt D_t K^-1`` is unchanged when D_t and t are both multiplied by one factor), so one known number fixes it
for the whole clip:

* ``speed`` / ``travelled``: the camera's path length over the clip in metres (``speed`` x the clip's duration)
  against the predicted one, :func:`path_length` (the mean predicted ``||t||`` per frame over the pairs
  (i, i + gap), x the frames' count - 1): PackNet-SfM's weak velocity supervision (Guizilini et al., CVPR 2020,
  Sec. 3.3) used once, after training, instead of in the loss;
* ``poses``: the GT camera centres' distances over the same pairs against the predicted ones (sum over pairs);
* ``depth``: the median over frames of median(sensor depth) / median(predicted depth): one factor for the clip, not
  one per image (per-image median scaling is what the paper's protocol does, and hides the scale).

The factor multiplies every depth map, the point cloud and the reported sizes. Functions here are numpy or
no-grad inference; :func:`pair_translations` runs the model's own pose network (Sec. 3.3, composed residual pose).
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib.geometry import to_4x4

__all__ = ["ANCHORS", "pair_translations", "gt_pair_translations", "path_length", "scale_from_path",
           "scale_from_poses", "scale_from_depth", "room_size", "gt_point_cloud", "EXTENT_PCT"]

#: the known numbers own_room takes: --speed, --travelled, --anchor depth|poses
ANCHORS = ("speed", "travelled", "depth", "poses")
#: the point cloud's extent: per axis, the distance between these percentiles of the points (robust to stray points)
EXTENT_PCT = (2.0, 98.0)
FAR_WALL_PCT = 95.0  # the farthest wall: this percentile of the depth


def _tensor(img: np.ndarray) -> torch.Tensor:
    """(h, w, 3) uint8 RGB -> (1, 3, h, w) float in [0, 1]."""
    return torch.from_numpy(img.astype(np.float32).transpose(2, 0, 1) / 255.0)[None]


@torch.no_grad()
def pair_translations(model, images: list, K: np.ndarray, gap: int, device="cpu") -> np.ndarray:
    """(P,) ``||t||`` of the model's composed ``T_src_tgt`` for the pairs (target i, source i + gap), i = 0 ..
    N - 1 - gap, in the model's units. ``images``: (h, w, 3) uint8 RGB at the network size, ``K`` (3, 3) at it."""
    if gap < 1 or len(images) <= gap:
        raise ValueError(f"pair_translations: {len(images)} frames and gap {gap}: need gap >= 1 and more frames")
    model = model.to(device).eval()
    K4 = to_4x4(torch.as_tensor(K, dtype=torch.float32)[None]).to(device)
    inv_K = torch.linalg.inv(K4)
    later = torch.tensor([True], device=device)
    x = [_tensor(im).to(device) for im in images]
    out = []
    for i in range(len(images) - gap):
        depth = model.depth_forward(x[i])[("depth", 0, 0)]  # (1, 1, h, w) the target's depth (residual stages)
        T = model.pose_net(x[i], x[i + gap], later, depth, K4, inv_K)["T"]  # (1, 4, 4) T_src_tgt
        out.append(float(T[0, :3, 3].norm()))
    return np.asarray(out, dtype=np.float64)


def gt_pair_translations(poses: np.ndarray, gap: int) -> np.ndarray:
    """(P,) metres between the camera centres of frames i and i + gap (``||t||`` of ``T_src_tgt = inv(T_w_src) @
    T_w_tgt``), from (N, 4, 4) camera-to-world ``poses``."""
    c = np.asarray(poses, dtype=np.float64)[:, :3, 3]  # (N, 3) centres
    return np.linalg.norm(c[gap:] - c[:-gap], axis=1)


def path_length(norms: np.ndarray, gap: int, num_frames: int) -> float:
    """The predicted path length over ``num_frames`` frames: mean ``||t||`` of the pairs (i, i + gap) / gap, per
    frame, x (num_frames - 1)."""
    norms = np.asarray(norms, dtype=np.float64)
    if norms.size == 0 or num_frames < 2:
        raise ValueError("path_length: no frame pairs")
    return float(norms.mean() / gap * (num_frames - 1))


def _positive(value: float, what: str) -> float:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{what} is {value}: cannot fix the scale (the pose network predicts no translation?)")
    return float(value)


def scale_from_path(norms: np.ndarray, gap: int, num_frames: int, metres: float) -> float:
    """Metres per model unit from the camera's known path length ``metres`` over the clip (``--travelled``, or
    ``--speed`` x the duration)."""
    return float(metres) / _positive(path_length(norms, gap, num_frames), "the predicted path length")


def scale_from_poses(norms: np.ndarray, gt_norms: np.ndarray) -> float:
    """Metres per model unit from GT poses: the GT distances over the pairs against the predicted ones (sums)."""
    if len(norms) != len(gt_norms) or len(norms) == 0:
        raise ValueError(f"scale_from_poses: {len(norms)} predicted and {len(gt_norms)} GT pairs")
    return float(np.sum(gt_norms)) / _positive(float(np.sum(norms)), "the predicted translation")


def scale_from_depth(ratios) -> float:
    """Metres per model unit from sensor depth: the median over frames of each frame's median(GT) / median(pred)
    (the per-image ratios of :func:`mi_lib.evaluate.protocols.evaluate_depth_model`): one factor for the clip."""
    return _positive(float(np.median(np.asarray(ratios, dtype=np.float64))), "the median depth ratio")


def room_size(depths: list, xyz: np.ndarray | None = None) -> dict:
    """The room's size from depth maps (each (h, w), metres; zeros = no measurement) and a point cloud (P, 3):
    median depth, the farthest wall (``FAR_WALL_PCT`` percentile of depth) and the cloud's extent per axis
    (``EXTENT_PCT`` percentiles, x right, y down, z forward of the first keyframe's camera)."""
    d = np.concatenate([np.asarray(x, dtype=np.float64).reshape(-1) for x in depths])
    d = d[np.isfinite(d) & (d > 0)]
    out = {"median_depth_m": round(float(np.median(d)), 3), "far_wall_m": round(float(np.percentile(d, FAR_WALL_PCT)), 3)}
    if xyz is not None:
        lo, hi = np.percentile(np.asarray(xyz, dtype=np.float64), EXTENT_PCT, axis=0)  # (3,) each
        out["extent_m"] = [round(float(v), 3) for v in hi - lo]
    return out


def gt_point_cloud(depths: list, K: np.ndarray, poses: np.ndarray, max_depth_pct: float = 98.0) -> np.ndarray:
    """(P, 3) the GT point cloud of keyframes: each (H, W) GT depth (metres, 0 = none) back-projected with ``K``
    (3, 3) at that size and moved into the first keyframe's camera by the GT camera-to-world ``poses`` (n, 4, 4),
    the points beyond each frame's ``max_depth_pct`` percentile dropped (as
    :func:`mi_lib.evaluate.pointcloud.fuse_keyframes` does)."""
    inv_K = np.linalg.inv(np.asarray(K, dtype=np.float64))
    T0_inv = np.linalg.inv(np.asarray(poses[0], dtype=np.float64))
    pts = []
    for depth, P in zip(depths, poses):
        z = np.asarray(depth, dtype=np.float64)
        v, u = np.mgrid[:z.shape[0], :z.shape[1]]
        rays = inv_K @ np.stack([u.ravel(), v.ravel(), np.ones(z.size)])  # (3, H*W)
        X = (T0_inv @ np.asarray(P, dtype=np.float64))[:3] @ np.vstack([rays * z.ravel(), np.ones(z.size)])  # (3, H*W)
        z = z.ravel()
        keep = (z > 0) & (z <= np.percentile(z[z > 0], max_depth_pct))
        pts.append(X[:, keep].T)
    return np.concatenate(pts).astype(np.float32)

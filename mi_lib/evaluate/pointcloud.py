"""A coloured point cloud of a room from a trained model: predicted depth back-projected (Eq. 4, right part, with
:func:`mi_lib.geometry.backproject`) and fused over keyframes with the model's own pose network (Sec. 3.3), whose
translation has the depth network's scale, so no ground truth is needed.

Keyframes k_0 < k_1 < ... are ``gap`` frames apart (the spacing the pose network was trained on); the pose of k_j
chains the predicted ``T_src_tgt`` of (target k_{j-1}, source k_j): ``T_w_cj = T_w_c(j-1) @ inv(T)``, k_0 = world.
:func:`write_ply` writes binary little-endian PLY (x y z float32, red green blue uint8), read by MeshLab / Open3D;
:func:`read_ply` reads it back.
"""
from __future__ import annotations

import numpy as np
import torch
from mi_lib.data.io import atomic_path
from mi_lib.geometry import backproject, invert_pose, to_4x4

__all__ = ["keyframes", "fuse_keyframes", "write_ply", "read_ply"]


def keyframes(num_frames: int, gap: int, count: int = 5) -> list[int]:
    """Up to ``count`` frame indices ``gap`` apart, centred in ``num_frames`` frames."""
    m = max(1, min(count, (num_frames - 1) // gap + 1))
    start = max(0, (num_frames - 1 - (m - 1) * gap) // 2)
    return [start + j * gap for j in range(m)]


def _tensor(img: np.ndarray, device) -> torch.Tensor:
    """(h, w, 3) uint8 RGB -> (1, 3, h, w) float in [0, 1]."""
    return torch.from_numpy(img.astype(np.float32).transpose(2, 0, 1) / 255.0)[None].to(device)


@torch.no_grad()
def fuse_keyframes(model, images: list, K: np.ndarray, device="cpu", max_depth_pct: float = 98.0):
    """Images (h, w, 3) uint8 RGB at the network size, K (3, 3) at that size -> (xyz (P, 3) float32 metres in the
    first keyframe's camera frame, rgb (P, 3) uint8). Points beyond each frame's ``max_depth_pct`` percentile of
    depth (the far, least reliable ones) are dropped."""
    model = model.to(device).eval()
    K4 = to_4x4(torch.as_tensor(K, dtype=torch.float32)[None]).to(device)
    inv_K = torch.linalg.inv(K4)
    T_w_c = torch.eye(4, device=device)[None]
    xyz, rgb, prev = [], [], None
    for img in images:
        x = _tensor(img, device)
        depth = model.depth_forward(x)[("depth", 0, 0)]  # (1, 1, h, w) metres
        if prev is not None:
            later = torch.tensor([True], device=device)
            T = model.pose_net(prev[0], x, later, prev[1], K4, inv_K)["T"]  # T_src_tgt: previous -> this frame
            T_w_c = T_w_c @ invert_pose(T)
        pts = (T_w_c @ backproject(depth, inv_K))[0, :3].T.cpu().numpy()  # (h*w, 3)
        keep = depth.reshape(-1).cpu().numpy() <= np.percentile(depth.cpu().numpy(), max_depth_pct)
        xyz.append(pts[keep].astype(np.float32))
        rgb.append(img.reshape(-1, 3)[keep])
        prev = (x, depth)
    return np.concatenate(xyz), np.concatenate(rgb).astype(np.uint8)


def write_ply(path, xyz: np.ndarray, rgb: np.ndarray) -> int:
    """Atomically write (P, 3) points (metres) with (P, 3) uint8 colours as binary PLY. Returns P."""
    from plyfile import PlyData, PlyElement
    if len(xyz) == 0 or xyz.shape != rgb.shape:
        raise ValueError(f"point cloud: expected matching non-empty (P, 3) points and colours; got {xyz.shape}, "
                         f"{rgb.shape}")
    v = np.empty(len(xyz), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                                  ("blue", "u1")])
    for k, name in enumerate("xyz"):
        v[name] = xyz[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        v[name] = rgb[:, k]
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(v, "vertex")], text=False).write(tmp)
    return len(v)


def read_ply(path) -> tuple[np.ndarray, np.ndarray]:
    """A PLY point cloud (as :func:`write_ply` writes it) -> ((P, 3) float32 points, (P, 3) uint8 colours)."""
    from plyfile import PlyData
    v = PlyData.read(str(path))["vertex"]
    names = v.data.dtype.names
    if not {"x", "y", "z", "red", "green", "blue"} <= set(names):
        raise ValueError(f"{path}: expected vertex properties x y z red green blue, got {', '.join(names)}")
    xyz = np.stack([v[k] for k in "xyz"], axis=1).astype(np.float32)
    return xyz, np.stack([v[k] for k in ("red", "green", "blue")], axis=1).astype(np.uint8)

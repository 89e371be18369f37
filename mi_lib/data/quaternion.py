"""Quaternions and poses of the real datasets' ground truth (TUM RGB-D and NYU slambook poses in x y z w order,
EuRoC MAV's csv in w x y z): quaternion <-> rotation matrix (Hamilton convention), [R | t] transforms, and poses at
query times (lerp position, slerp rotation) for trajectories sampled at other times than the frames.

Units: translations metres; poses (4, 4) float64, camera-to-world (X_w = R X + t).
"""
from __future__ import annotations

import numpy as np

__all__ = ["quat_to_matrix", "matrix_to_quat", "pose_matrix", "slerp", "interpolate_poses"]


def quat_to_matrix(q, order: str = "xyzw") -> np.ndarray:
    """Unit quaternions (N, 4) or (4,) -> rotation matrices (N, 3, 3) or (3, 3), Hamilton convention.

    order: "xyzw" (TUM, NYU slambook poses) or "wxyz" (EuRoC csv). Normalises; ValueError for zero quaternions.
    """
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = q.reshape(-1, 4)
    if order == "wxyz":
        q = q[:, [1, 2, 3, 0]]
    elif order != "xyzw":
        raise ValueError(f"quaternion order must be 'xyzw' or 'wxyz', got {order!r}")
    n = np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("zero-length quaternion")
    x, y, z, w = (q / n).T
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                  2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                  2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)
    return R[0] if single else R


def matrix_to_quat(R) -> np.ndarray:
    """Rotation matrices (N, 3, 3) or (3, 3) -> unit quaternions (N, 4) or (4,) in x y z w order, w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    single = R.ndim == 2
    R = R.reshape(-1, 3, 3)
    m = R
    tr = np.trace(m, axis1=1, axis2=2)
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)  # largest of w, x, y, z for stability
    k = np.argmax(cand, axis=1)
    q = np.zeros((len(R), 4))
    for i in range(len(R)):
        a = m[i]
        if k[i] == 0:
            w = np.sqrt(max(1 + tr[i], 0)) / 2
            q[i] = [(a[2, 1] - a[1, 2]) / (4 * w), (a[0, 2] - a[2, 0]) / (4 * w), (a[1, 0] - a[0, 1]) / (4 * w), w]
        else:
            j = k[i] - 1
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            v = np.sqrt(max(1 + a[j, j] - a[j1, j1] - a[j2, j2], 0)) / 2
            q[i, j] = v
            q[i, j1] = (a[j1, j] + a[j, j1]) / (4 * v)
            q[i, j2] = (a[j2, j] + a[j, j2]) / (4 * v)
            q[i, 3] = (a[j2, j1] - a[j1, j2]) / (4 * v)
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q[0] if single else q


def pose_matrix(t, q, order: str = "xyzw") -> np.ndarray:
    """Translation (N, 3) and quaternion (N, 4) -> (N, 4, 4) rigid transforms [R(q) | t] (X_w = R X + t)."""
    t = np.asarray(t, dtype=np.float64).reshape(-1, 3)
    R = quat_to_matrix(np.asarray(q).reshape(-1, 4), order)
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, t
    return T


def slerp(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (N, 4) (any fixed order) at fractions a (N,) in [0, 1]."""
    q0 = q0 / np.linalg.norm(q0, axis=1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=1, keepdims=True)
    dot = np.sum(q0 * q1, axis=1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)  # shortest arc
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-8
    w0 = np.where(small, 1 - a, np.sin((1 - a) * theta) / np.where(small, 1, s))
    w1 = np.where(small, a, np.sin(a * theta) / np.where(small, 1, s))
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def interpolate_poses(t_query, t, position, quat, order: str = "xyzw", max_gap: float | None = None):
    """Poses at query times: lerp position, slerp rotation between the bracketing samples.

    t_query (M,), t (N,) increasing, position (N, 3), quat (N, 4) in ``order``. Returns (T (M, 4, 4), valid (M,)
    bool); queries outside [t[0], t[-1]] or whose bracketing samples are more than ``max_gap`` apart are invalid
    (their T is the nearest sample, not to be used).
    """
    t_query = np.asarray(t_query, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("pose timestamps must be strictly increasing with at least 2 samples")
    i1 = np.clip(np.searchsorted(t, t_query, side="right"), 1, len(t) - 1)
    i0 = i1 - 1
    a = np.clip((t_query - t[i0]) / (t[i1] - t[i0]), 0.0, 1.0)
    valid = (t_query >= t[0]) & (t_query <= t[-1])
    if max_gap is not None:
        valid &= (t[i1] - t[i0]) <= max_gap
    position = np.asarray(position, dtype=np.float64)
    quat = np.asarray(quat, dtype=np.float64)
    p = position[i0] + a[:, None] * (position[i1] - position[i0])
    q = slerp(quat[i0], quat[i1], a)
    return pose_matrix(p, q, order), valid

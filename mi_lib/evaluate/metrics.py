"""Evaluation metrics: depth errors (MonoIndoor Sec. 4, Monodepth2 / Bian et al. protocol) and odometry (ATE, RPE).

Everything here works in numpy float64 and accepts numpy arrays or torch tensors (any device).
Units: depth in metres, translations in metres, rotations in degrees.

Pose convention (as in ``mi_lib.geometry``): ``T_src_tgt`` maps target-camera points to
source-camera points; the camera-to-world pose of frame i is ``T_w_ci``; compose right to left.
"""
from __future__ import annotations

from typing import Iterable, Mapping, Sequence

import numpy as np

from mi_lib.geometry import rotation_angle_deg

__all__ = [
    "DEPTH_METRICS",
    "compute_depth_errors",
    "median_scale",
    "evaluate_depth",
    "average_errors",
    "umeyama_alignment",
    "compute_ate",
    "compute_rpe",
    "relative_poses_to_trajectory",
    "rpe_scale",
]

#: Order in which the depth metrics are usually printed (lower is better for the first five).
DEPTH_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "a1", "a2", "a3")


def _np(x, name: str) -> np.ndarray:
    """torch tensor / array-like -> numpy float64 (copy)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    try:
        return np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected a numeric array or tensor, got {type(x).__name__}") from e


# --------------------------------------------------------------------------------------------- depth
def compute_depth_errors(gt, pred) -> dict[str, float]:
    """Standard depth errors between valid ground-truth and predicted depths (Monodepth2 ``compute_errors``
    plus Bian et al.'s log10).

    Args:
        gt: (N,) ground-truth depths, metres, all > 0.
        pred: (N,) predicted depths, metres, all > 0 (already scaled/clamped).
    Returns:
        dict with abs_rel = mean |gt - pred| / gt, sq_rel = mean (gt - pred)^2 / gt,
        rmse = sqrt(mean (gt - pred)^2), rmse_log = sqrt(mean (ln gt - ln pred)^2),
        log10 = mean |log10 gt - log10 pred|, and a_i = fraction with max(gt/pred, pred/gt) < 1.25**i.
    """
    gt = _np(gt, "gt").reshape(-1)
    pred = _np(pred, "pred").reshape(-1)
    if gt.shape != pred.shape:
        raise ValueError(f"compute_depth_errors: gt and pred must have the same size, got {gt.size} and {pred.size}")
    if gt.size == 0:
        raise ValueError("compute_depth_errors: no pixels to evaluate (empty arrays)")
    if (gt <= 0).any() or (pred <= 0).any():
        raise ValueError("compute_depth_errors: depths must be positive (mask invalid gt, clamp pred first)")
    thresh = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff ** 2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "log10": float(np.mean(np.abs(np.log10(gt) - np.log10(pred)))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25 ** 2)),
        "a3": float(np.mean(thresh < 1.25 ** 3)),
    }


def median_scale(gt, pred) -> float:
    """Median-scaling ratio median(gt) / median(pred) over (N,) valid pixels (monocular scale ambiguity)."""
    gt = _np(gt, "gt").reshape(-1)
    pred = _np(pred, "pred").reshape(-1)
    if gt.size == 0 or pred.size == 0:
        raise ValueError("median_scale: empty arrays")
    m = np.median(pred)
    if not m > 0:
        raise ValueError(f"median_scale: median of pred must be positive, got {m}")
    return float(np.median(gt) / m)


def _squeeze_map(x, name: str) -> np.ndarray:
    a = _np(x, name)
    while a.ndim > 2 and a.shape[0] == 1:
        a = a[0]
    if a.ndim != 2:
        raise ValueError(f"{name}: expected an (H, W) map (leading 1-dims allowed), got shape {a.shape}")
    return a


def evaluate_depth(
    gt,
    pred,
    min_depth: float = 0.1,
    max_depth: float = 10.0,
    crop: Sequence[int] | None = None,
    median_scaling: bool = True,
) -> tuple[dict[str, float], float]:
    """Evaluate one predicted depth map against ground truth (Monodepth2's ``evaluate_depth`` protocol).

    mask = (min_depth < gt < max_depth) and inside ``crop``; pred *= median(gt)/median(pred) on the mask
    (if ``median_scaling``); pred clamped to [min_depth, max_depth]; errors of :func:`compute_depth_errors`.

    Args:
        gt: (H, W) ground-truth depth, metres, 0 (or anything outside the caps) = invalid.
        pred: (H, W) predicted depth, metres, same size as ``gt`` (resize beforehand).
        min_depth, max_depth: evaluation caps, metres.
        crop: (y0, y1, x0, x1) rows y0:y1 and columns x0:x1 kept, or None.
        median_scaling: apply the per-image median ratio.
    Returns:
        (errors dict, ratio) where ratio is the applied scale (1.0 without median scaling).
    """
    gt = _squeeze_map(gt, "gt")
    pred = _squeeze_map(pred, "pred")
    if gt.shape != pred.shape:
        raise ValueError(f"evaluate_depth: pred {pred.shape} must have the gt's shape {gt.shape}; resize it first")
    mask = (gt > min_depth) & (gt < max_depth)
    if crop is not None:
        if len(crop) != 4:
            raise ValueError(f"evaluate_depth: crop must be (y0, y1, x0, x1), got {crop}")
        y0, y1, x0, x1 = (int(c) for c in crop)
        inside = np.zeros_like(mask)
        inside[y0:y1, x0:x1] = True
        mask &= inside
    if not mask.any():
        raise ValueError(f"evaluate_depth: no ground-truth pixels in ({min_depth}, {max_depth}) inside the crop")
    g, p = gt[mask], pred[mask]
    ratio = median_scale(g, p) if median_scaling else 1.0
    p = np.clip(p * ratio, min_depth, max_depth)
    return compute_depth_errors(g, p), ratio


def average_errors(errors: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Mean of per-image error dicts (keys of the first dict; every dict must have them)."""
    errors = list(errors)
    if not errors:
        raise ValueError("average_errors: empty list")
    keys = list(errors[0].keys())
    return {k: float(np.mean([e[k] for e in errors])) for k in keys}


# ------------------------------------------------------------------------------------------ odometry
def umeyama_alignment(x, y, with_scale: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity (Umeyama 1991) mapping points x onto y: y ~ s R x + t.

    Args:
        x, y: (3, N) corresponding points (N >= 3 for a unique rotation).
        with_scale: estimate s (Sim(3)); False fixes s = 1 (SE(3)).
    Returns:
        R (3, 3), t (3,), s float.
    """
    x = _np(x, "x")
    y = _np(y, "y")
    if x.ndim != 2 or x.shape[0] != 3 or x.shape != y.shape:
        raise ValueError(f"umeyama_alignment: x and y must both be (3, N), got {x.shape} and {y.shape}")
    n = x.shape[1]
    mu_x, mu_y = x.mean(1), y.mean(1)
    xc, yc = x - mu_x[:, None], y - mu_y[:, None]  # (3, N)
    sigma_x = (xc ** 2).sum() / n
    cov = yc @ xc.T / n  # (3, 3)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / sigma_x) if with_scale and sigma_x > 0 else 1.0
    t = mu_y - s * R @ mu_x
    return R, t, s


def compute_ate(gt_xyz, pred_xyz, align: str = "sim3") -> float:
    """Absolute trajectory error: RMSE of camera positions after aligning pred to gt.

    Args:
        gt_xyz, pred_xyz: (N, 3) camera centres (translation of T_w_ci), metres.
        align: "sim3" (rotation, translation, scale; monocular), "se3" (no scale) or "none".
    Returns:
        sqrt(mean_i |align(pred_i) - gt_i|^2), metres.
    """
    gt = _np(gt_xyz, "gt_xyz")
    pred = _np(pred_xyz, "pred_xyz")
    if gt.ndim != 2 or gt.shape[1] != 3 or gt.shape != pred.shape:
        raise ValueError(f"compute_ate: gt_xyz and pred_xyz must both be (N, 3), got {gt.shape} and {pred.shape}")
    if align not in ("sim3", "se3", "none"):
        raise ValueError(f"compute_ate: align must be 'sim3', 'se3' or 'none', got {align!r}")
    if align != "none":
        R, t, s = umeyama_alignment(pred.T, gt.T, with_scale=(align == "sim3"))
        pred = (s * (R @ pred.T)).T + t  # (N, 3)
    return float(np.sqrt(np.mean(np.sum((pred - gt) ** 2, axis=1))))


def _poses(x, name: str) -> np.ndarray:
    a = _np(x, name)
    if a.ndim != 3 or a.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected (N, 4, 4) poses, got shape {a.shape}")
    return a


def _relative(P: np.ndarray, delta: int) -> np.ndarray:
    """(N, 4, 4) T_w_ci -> (N-delta, 4, 4) T_ci_c(i+delta) = inv(T_w_ci) @ T_w_c(i+delta)."""
    return np.linalg.inv(P[:-delta]) @ P[delta:]


def rpe_scale(gt_poses, pred_poses, delta: int = 1) -> float:
    """Single least-squares scale for monocular relative translations (optional RPE alignment).

    s = argmin_s sum_i |t_gt_i - s t_pred_i|^2 = sum <t_gt, t_pred> / sum |t_pred|^2 over the relative
    motions T_ci_c(i+delta) of both trajectories. Returns 1.0 if pred never moves.
    """
    gt = _relative(_poses(gt_poses, "gt_poses"), delta)[:, :3, 3]
    pr = _relative(_poses(pred_poses, "pred_poses"), delta)[:, :3, 3]
    den = float((pr ** 2).sum())
    return float((gt * pr).sum() / den) if den > 0 else 1.0


def compute_rpe(gt_poses, pred_poses, delta: int = 1, align_scale: bool = False) -> tuple[float, float]:
    """Relative pose error over frame pairs (i, i+delta), averaged (mean, not RMSE).

    E_i = inv(inv(Pgt_i) Pgt_{i+d}) @ (inv(Ppred_i) Ppred_{i+d}); translation error |t(E_i)| (metres),
    rotation error angle(R(E_i)) = arccos((tr R - 1) / 2) (degrees).

    Args:
        gt_poses, pred_poses: (N, 4, 4) camera-to-world poses T_w_ci (any common world frame each;
            RPE is invariant to the choice of world frame).
        delta: frame step.
        align_scale: for monocular predictions, first multiply the predicted relative translations by the
            single least-squares factor :func:`rpe_scale` (rotations are unaffected).
    Returns:
        (rpe_trans_m, rpe_rot_deg).
    """
    gt = _poses(gt_poses, "gt_poses")
    pred = _poses(pred_poses, "pred_poses")
    if gt.shape != pred.shape:
        raise ValueError(f"compute_rpe: gt_poses {gt.shape} and pred_poses {pred.shape} must have the same shape")
    if not 1 <= delta < gt.shape[0]:
        raise ValueError(f"compute_rpe: need 1 <= delta < N, got delta={delta}, N={gt.shape[0]}")
    rel_gt = _relative(gt, delta)  # (M, 4, 4)
    rel_pred = _relative(pred, delta)
    if align_scale:
        rel_pred = rel_pred.copy()
        rel_pred[:, :3, 3] *= rpe_scale(gt, pred, delta)
    E = np.linalg.inv(rel_gt) @ rel_pred  # (M, 4, 4)
    trans = np.linalg.norm(E[:, :3, 3], axis=1)
    rot = rotation_angle_deg(E)  # (M,) degrees
    return float(trans.mean()), float(rot.mean())


def relative_poses_to_trajectory(rel_poses, T_w_c0=None, convention: str = "next_from_current") -> np.ndarray:
    """Chain frame-to-frame transforms into camera-to-world poses.

    With ``convention="next_from_current"`` (default), ``rel_poses[i]`` is T_{c(i+1) <- ci}: in ``T_src_tgt``
    naming, the pose predicted with target = frame i and source = frame i+1 (it maps camera-i points to
    camera-(i+1) points). Since T_src_tgt = inv(T_w_src) @ T_w_tgt,
    ``T_w_c(i+1) = T_w_ci @ inv(rel_poses[i])``.

    With ``convention="current_from_next"``, ``rel_poses[i]`` is T_{ci <- c(i+1)} (target = frame i+1,
    source = frame i), and ``T_w_c(i+1) = T_w_ci @ rel_poses[i]``.

    Args:
        rel_poses: (N, 4, 4) array/tensor or a list of (4, 4) (or (1, 4, 4)) transforms.
        T_w_c0: (4, 4) pose of the first camera; identity by default.
        convention: "next_from_current" or "current_from_next" as above.
    Returns:
        (N+1, 4, 4) float64 camera-to-world poses T_w_c0 .. T_w_cN.
    """
    if convention not in ("next_from_current", "current_from_next"):
        raise ValueError(f"convention must be 'next_from_current' or 'current_from_next', got {convention!r}")
    if isinstance(rel_poses, (list, tuple)):
        rel = np.stack([_np(r, "rel_poses").reshape(4, 4) for r in rel_poses]) if rel_poses else np.zeros((0, 4, 4))
    else:
        rel = _np(rel_poses, "rel_poses")
    if rel.size == 0:
        rel = np.zeros((0, 4, 4))
    if rel.ndim == 2:
        rel = rel[None]
    if rel.ndim != 3 or rel.shape[1:] != (4, 4):
        raise ValueError(f"relative_poses_to_trajectory: expected (N, 4, 4) transforms, got shape {rel.shape}")
    poses = np.empty((rel.shape[0] + 1, 4, 4))
    poses[0] = np.eye(4) if T_w_c0 is None else _np(T_w_c0, "T_w_c0").reshape(4, 4)
    step = np.linalg.inv(rel) if convention == "next_from_current" else rel
    for i in range(rel.shape[0]):
        poses[i + 1] = poses[i] @ step[i]
    return poses

"""Known-answer tests for mi_lib.evaluate.metrics (depth errors, median scaling, ATE, RPE)."""
import math

import numpy as np
import pytest
import torch

from mi_lib.evaluate import metrics


def _rot(axis, angle):
    """Rodrigues, numpy: unit axis (3,), angle radians -> (3, 3)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _T(R=None, t=(0, 0, 0)):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


def _trajectory(n=12, seed=0):
    """(n, 4, 4) smooth-ish random camera-to-world poses T_w_ci."""
    rng = np.random.default_rng(seed)
    P = [np.eye(4)]
    for _ in range(n - 1):
        step = _T(_rot(rng.normal(size=3), rng.uniform(0.02, 0.2)), rng.normal(scale=0.1, size=3))
        P.append(P[-1] @ step)
    return np.stack(P)


# ------------------------------------------------------------------------------------------- depth
def test_depth_errors_hand_computed():
    e = metrics.compute_depth_errors(np.array([1.0, 2.0, 4.0]), np.array([1.0, 1.0, 5.0]))
    assert set(e) == set(metrics.DEPTH_METRICS)
    # |diff| / gt = 0, 1/2, 1/4 ; diff^2 / gt = 0, 1/2, 1/4 ; diff^2 = 0, 1, 1
    assert math.isclose(e["abs_rel"], 0.25)
    assert math.isclose(e["sq_rel"], 0.25)
    assert math.isclose(e["rmse"], math.sqrt(2 / 3))
    assert math.isclose(e["rmse_log"], math.sqrt((math.log(2) ** 2 + math.log(0.8) ** 2) / 3))
    assert math.isclose(e["log10"], (math.log10(2) + abs(math.log10(0.8))) / 3)
    # ratios max(gt/pred, pred/gt) = 1, 2, 1.25 (1.25 is not < 1.25)
    assert math.isclose(e["a1"], 1 / 3) and math.isclose(e["a2"], 2 / 3) and math.isclose(e["a3"], 2 / 3)
    # torch input gives the same numbers
    e_t = metrics.compute_depth_errors(torch.tensor([1.0, 2.0, 4.0]), torch.tensor([1.0, 1.0, 5.0]))
    assert all(math.isclose(e[k], e_t[k], rel_tol=1e-6) for k in e)


def test_depth_errors_reject_bad_input():
    with pytest.raises(ValueError, match="same size"):
        metrics.compute_depth_errors(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match="positive"):
        metrics.compute_depth_errors(np.ones(3), np.array([1.0, 0.0, 1.0]))


def test_median_scaling_undoes_global_scale():
    rng = np.random.default_rng(1)
    gt = rng.uniform(0.5, 8.0, size=(12, 16))
    pred = torch.from_numpy(gt / 3.7).float()  # torch float32 input
    e, ratio = metrics.evaluate_depth(gt, pred)
    assert math.isclose(ratio, 3.7, rel_tol=1e-6)
    assert e["abs_rel"] < 1e-6 and e["rmse"] < 1e-5 and e["a1"] == 1.0
    assert math.isclose(metrics.median_scale(gt.ravel(), gt.ravel() * 2), 0.5)
    # without median scaling the scale error is measured: abs_rel = 1 - 1/3.7
    e2, r2 = metrics.evaluate_depth(gt, gt / 3.7, median_scaling=False)
    assert r2 == 1.0 and math.isclose(e2["abs_rel"], 1 - 1 / 3.7, rel_tol=1e-9)


def test_evaluate_depth_caps_crop_and_clamp():
    gt = np.full((6, 8), 2.0)
    gt[0, 0], gt[0, 1], gt[0, 2] = 0.0, 0.05, 12.0  # invalid, below min, above max
    pred = np.full((6, 8), 2.0)
    pred[0, :3] = 100.0  # garbage only on masked pixels
    e, _ = metrics.evaluate_depth(gt, pred, median_scaling=False)
    assert e["abs_rel"] == 0.0
    # crop rows 2:5, cols 1:7; garbage outside the crop is ignored
    pred2 = np.full((6, 8), 7.0)
    pred2[2:5, 1:7] = 2.0
    e, _ = metrics.evaluate_depth(gt, pred2, crop=(2, 5, 1, 7), median_scaling=False)
    assert e["abs_rel"] == 0.0
    e_nocrop, _ = metrics.evaluate_depth(gt, pred2, median_scaling=False)
    assert e_nocrop["abs_rel"] > 0.5
    # predictions are clamped to [min_depth, max_depth] before the errors: 50 -> 10 on gt = 9
    gt3 = np.full((2, 2), 9.0)
    pred3 = np.array([[50.0, 9.0], [9.0, 9.0]])
    e, _ = metrics.evaluate_depth(gt3, pred3, median_scaling=False)
    assert math.isclose(e["abs_rel"], (1 / 9) / 4)
    # (1, H, W) maps are accepted; mismatched shapes and empty masks raise
    e4, _ = metrics.evaluate_depth(gt3[None], pred3[None], median_scaling=False)
    assert e4 == e
    with pytest.raises(ValueError, match="shape"):
        metrics.evaluate_depth(gt3, np.ones((3, 3)))
    with pytest.raises(ValueError, match="no ground-truth"):
        metrics.evaluate_depth(np.zeros((2, 2)), np.ones((2, 2)))


def test_average_errors():
    avg = metrics.average_errors([{"abs_rel": 0.1, "a1": 1.0}, {"abs_rel": 0.3, "a1": 0.5}])
    assert math.isclose(avg["abs_rel"], 0.2) and math.isclose(avg["a1"], 0.75)
    with pytest.raises(ValueError):
        metrics.average_errors([])


# ---------------------------------------------------------------------------------------- odometry
def test_umeyama_recovers_similarity_and_ate_zero():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(3, 30))
    R, t, s = _rot([1, 2, -0.5], 0.7), np.array([0.3, -1.0, 2.0]), 2.5
    y = s * R @ x + t[:, None]
    R_e, t_e, s_e = metrics.umeyama_alignment(x, y)
    assert np.allclose(R_e, R) and np.allclose(t_e, t) and math.isclose(s_e, s)
    assert math.isclose(np.linalg.det(R_e), 1.0)
    # ATE of a trajectory vs a scaled, rotated, translated copy
    gt = y.T  # (N, 3)
    pred = x.T
    assert metrics.compute_ate(gt, pred, align="sim3") < 1e-9
    assert metrics.compute_ate(gt, pred, align="se3") > 0.1
    assert metrics.compute_ate(gt, pred, align="none") > 0.1
    # a rigid copy is exact with se3 alignment; a known offset is the ATE without alignment
    rigid = (_rot([0, 0, 1], -0.4) @ gt.T).T + np.array([1.0, 2.0, 3.0])
    assert metrics.compute_ate(gt, rigid, align="se3") < 1e-9
    assert math.isclose(metrics.compute_ate(gt, gt + np.array([0.3, 0.4, 0.0]), align="none"), 0.5)
    with pytest.raises(ValueError, match="align"):
        metrics.compute_ate(gt, pred, align="bogus")


def test_rpe_identical_and_constant_perturbation():
    gt = _trajectory(10)
    assert metrics.compute_rpe(gt, gt) == pytest.approx((0.0, 0.0), abs=1e-9)
    # pred's every relative motion is the gt one followed by a fixed perturbation P
    angle, dt = math.radians(3.0), np.array([0.03, -0.04, 0.0])
    P = _T(_rot([0, 1, 0], angle), dt)
    rel_gt = np.linalg.inv(gt[:-1]) @ gt[1:]  # T_ci_c(i+1)
    pred = metrics.relative_poses_to_trajectory(rel_gt @ P, T_w_c0=gt[0], convention="current_from_next")
    trans, rot = metrics.compute_rpe(gt, pred)
    assert math.isclose(trans, 0.05, rel_tol=1e-9) and math.isclose(rot, 3.0, rel_tol=1e-6)
    # torch input works and RPE does not depend on the world frame of pred
    W = _T(_rot([1, 0, 1], 1.0), (5, 6, 7))
    trans2, rot2 = metrics.compute_rpe(torch.from_numpy(gt), torch.from_numpy(W @ pred))
    assert math.isclose(trans2, 0.05, rel_tol=1e-6) and math.isclose(rot2, 3.0, rel_tol=1e-6)


def test_rpe_scale_alignment():
    gt = _trajectory(8, seed=3)
    pred = gt.copy()
    pred[:, :3, 3] *= 0.4  # monocular: right rotations, translations at the wrong scale
    assert metrics.compute_rpe(gt, pred)[0] > 0.01
    assert math.isclose(metrics.rpe_scale(gt, pred), 2.5, rel_tol=1e-9)
    trans, rot = metrics.compute_rpe(gt, pred, align_scale=True)
    assert trans < 1e-9 and rot < 1e-6


def test_relative_poses_to_trajectory_conventions():
    gt = _trajectory(6, seed=4)
    # T_src_tgt with target = frame i, source = frame i+1: inv(T_w_c(i+1)) @ T_w_ci
    T_next_cur = [np.linalg.inv(gt[i + 1]) @ gt[i] for i in range(len(gt) - 1)]
    traj = metrics.relative_poses_to_trajectory(T_next_cur, T_w_c0=gt[0])
    assert traj.shape == gt.shape and np.allclose(traj, gt)
    # default start is the identity: the trajectory is expressed in the first camera's frame
    traj0 = metrics.relative_poses_to_trajectory(torch.from_numpy(np.stack(T_next_cur)))
    assert np.allclose(traj0, np.linalg.inv(gt[0]) @ gt)
    # the opposite convention takes T_ci_c(i+1)
    T_cur_next = np.linalg.inv(np.stack(T_next_cur))
    assert np.allclose(metrics.relative_poses_to_trajectory(T_cur_next, gt[0], "current_from_next"), gt)
    assert metrics.relative_poses_to_trajectory([]).shape == (1, 4, 4)
    with pytest.raises(ValueError, match="convention"):
        metrics.relative_poses_to_trajectory(T_next_cur, convention="backwards")

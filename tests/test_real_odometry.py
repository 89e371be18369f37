"""Odometry metrics (appendix "Odometry Evaluation", EuRoC V1_03 / V2_01) checked against the field tool ``evo``,
the EuRoC GT parser against evo's reader, and PAPER_ROWS against the paper's tables."""
from __future__ import annotations

import os
import re

import numpy as np
import pytest

from mi_lib.data import quaternion
from mi_lib.data.samples import real_sample, shared_root
from mi_lib.data.registry import PAPER_ROWS, PAPER_TABLES, get_protocol

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_SHARED = shared_root()  # None when absent or hidden (MI_LIB_SHARED=none)
PAPER = os.path.join(str(_SHARED), "paper", "monoindoor_iccv2021.tex") if _SHARED else "/nonexistent"
EUROC = str(real_sample("euroc_v1_01_micro") or "/nonexistent")


def random_trajectory(n=40, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    q = rng.normal(0, 1, 4) + np.cumsum(rng.normal(0, 0.03, (n, 4)), axis=0)
    return quaternion.pose_matrix(t, q, "xyzw")


def test_ate_rpe_match_evo():
    evo_traj = pytest.importorskip("evo.core.trajectory", reason="evo not installed (dev extra): cannot cross-check")
    from evo.core import metrics as em
    from mi_lib.evaluate import metrics as mm
    gt = random_trajectory()
    noise = random_trajectory(seed=1)
    est = gt @ np.linalg.inv(noise[0]) @ noise  # gt perturbed by a random walk
    est[:, :3, 3] *= 0.7  # unknown monocular scale
    S = np.eye(4)
    S[:3, :3] = quaternion.quat_to_matrix([0.1, 0.2, 0.3, 0.9])
    S[:3, 3] = [1, -2, 0.5]
    est = S @ est  # and another world frame
    stamps = np.arange(len(gt), dtype=float)
    ref = evo_traj.PoseTrajectory3D(poses_se3=list(gt), timestamps=stamps)
    aligned = evo_traj.PoseTrajectory3D(poses_se3=list(est), timestamps=stamps)
    aligned.align(ref, correct_scale=True)
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((ref, aligned))
    assert mm.compute_ate(gt[:, :3, 3], est[:, :3, 3], align="sim3") == pytest.approx(
        ape.get_statistic(em.StatisticsType.rmse), rel=1e-6)
    raw = evo_traj.PoseTrajectory3D(poses_se3=list(est), timestamps=stamps)
    for relation, k in ((em.PoseRelation.translation_part, 0), (em.PoseRelation.rotation_angle_deg, 1)):
        rpe = em.RPE(relation, delta=1, delta_unit=em.Unit.frames, all_pairs=False)
        rpe.process_data((ref, raw))
        assert mm.compute_rpe(gt, est, delta=1)[k] == pytest.approx(rpe.get_statistic(em.StatisticsType.mean),
                                                                    rel=1e-6)


def test_euroc_groundtruth_matches_evo_reader():
    if not os.path.isdir(EUROC):
        pytest.skip(f"shared real sample {EUROC} not present")
    fi = pytest.importorskip("evo.tools.file_interface", reason="evo not installed (dev extra)")
    from mi_lib.data.euroc import camera_poses, read_groundtruth_csv
    path = os.path.join(EUROC, "mav0", "state_groundtruth_estimate0", "data.csv")
    traj = fi.read_euroc_csv_trajectory(path)
    t, p, q = read_groundtruth_csv(path)
    T_WB, valid = camera_poses(t, t, p, q, np.eye(4))  # at the GT stamps themselves, body = "camera"
    assert valid.all() and np.allclose(traj.timestamps, t * 1e-9)
    assert np.allclose(np.stack(traj.poses_se3), T_WB, atol=1e-9)


def _tex_number_rows():
    with open(PAPER) as fh:
        tex = fh.read()
    rows = []
    for line in tex.splitlines():
        if "&" in line:
            rows.append([float(x) for x in re.findall(r"\d+\.\d+", line)])
    return rows


def test_paper_rows_match_the_tex_tables():
    if not os.path.isfile(PAPER):
        pytest.skip(f"paper source {PAPER} not present")
    rows = _tex_number_rows()

    def found(vals):
        n = len(vals)
        return any(np.allclose(r[i:i + n], vals) for r in rows for i in range(len(r) - n + 1))

    for table, entries in PAPER_TABLES.items():
        if table == "7scenes":
            continue
        for name, vals in entries.items():
            assert found(list(vals.values())), f"{table} / {name}: {vals} not in the paper's tables"
    scenes = {}
    for name, v in PAPER_TABLES["7scenes"].items():
        scenes.setdefault(name.split()[0], []).extend([v["abs_rel"], v["a1"]])
    for scene, vals in scenes.items():  # Bian before, after; MonoIndoor before, after
        assert len(vals) == 8 and found(vals), f"7scenes / {scene}: {vals} not in the paper's Table 5"
    assert len(PAPER_TABLES["7scenes"]) == 28 and "redkitchen MonoIndoor after FT" in PAPER_ROWS["7scenes"]
    assert PAPER_ROWS["nyu"]["MonoIndoor (DF + RP x1)"] == {"abs_rel": 0.134, "rmse": 0.526, "a1": 0.823,
                                                           "a2": 0.958, "a3": 0.989}
    assert PAPER_ROWS["euroc_odometry"]["V1_03 MonoIndoor"]["rpe_deg"] == 0.7179


def test_protocols():
    nyu = get_protocol("nyu")
    assert (nyu.min_depth, nyu.max_depth, nyu.crop, nyu.median_scaling) == (0.1, 10.0, (45, 471, 41, 601), True)
    assert get_protocol("nyu", crop="p2net").crop == (44, 471, 40, 601)
    assert get_protocol("nyu", input_crop="none").crop_at(240, 320) == (22, 236, 20, 300)  # whole image in
    assert nyu.input_crop == (16, 464, 16, 624) and nyu.crop_at(448, 608) == (29, 448, 25, 585)  # training crop in
    assert get_protocol("7scenes").test_every == 30 and get_protocol("euroc").crop is None
    with pytest.raises(ValueError, match="unknown dataset"):
        get_protocol("kitti")
    with pytest.raises(ValueError, match="no ground truth"):
        get_protocol("folder")

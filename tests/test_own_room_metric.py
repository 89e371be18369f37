"""Metres from one known number (issue 32): the global scale factor on known answers (mi_lib.evaluate.metric_scale),
own_room's anchor errors (one clear message, exit 2, nothing written), and own_room on the embedded TUM clip with
its GT poses or depth as the anchor, reusing the shipped ``own_room_tum`` model (nothing trained)."""
import json

import cv2
import numpy as np
import pytest
import torch

from mi_lib.evaluate import metric_scale as ms
from mi_lib.evaluate.pointcloud import read_ply
from mi_lib.experiments.own_room import main


# ------------------------------------------------------------------------------------------ the global factor
class SteadyCamera(torch.nn.Module):
    """A stand-in model: frame i's image holds 10 i / 255 everywhere; its pose network predicts ``unit`` model units
    of translation per frame between target and source (so ``||t||`` = unit x gap), its depth is 2 units."""

    def __init__(self, unit: float):
        super().__init__()
        self.unit, self.dummy = unit, torch.nn.Parameter(torch.zeros(1))

    def depth_forward(self, x):
        return {("depth", 0, 0): torch.full_like(x[:, :1], 2.0)}

    def pose_net(self, target, source, later, depth, K, inv_K):
        T = torch.eye(4)[None].repeat(len(target), 1, 1)
        T[:, 0, 3] = (source.mean() - target.mean()) * 25.5 * self.unit
        return {"T": T}


def frames(n):
    return [np.full((8, 8, 3), 10 * i, np.uint8) for i in range(n)]


@pytest.mark.parametrize("gap", [1, 2, 3])
def test_the_factor_recovers_a_known_scale_from_speed_path_or_poses(gap):
    """The camera moves 4.5 cm per frame for real; the model says 0.03 units per frame: 1.5 m per unit, whatever
    the gap, from the path length (--speed x duration, --travelled) or from the GT poses."""
    n, unit, true = 13, 0.03, 1.5
    norms = ms.pair_translations(SteadyCamera(unit), frames(n), np.diag([8.0, 8.0, 1.0]), gap)
    assert norms.shape == (n - gap,) and np.allclose(norms, unit * gap, rtol=1e-5)
    assert ms.path_length(norms, gap, n) == pytest.approx(unit * (n - 1), rel=1e-5)
    travelled = true * unit * (n - 1)  # metres over the clip (--travelled; --speed x (n - 1) / fps)
    assert ms.scale_from_path(norms, gap, n, travelled) == pytest.approx(true, rel=1e-5)
    centres = np.arange(n)[:, None] * np.array([0.0, 0.0, true * unit])  # walking forward 4.5 cm per frame
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    poses[:, :3, 3] = centres
    gt = ms.gt_pair_translations(poses, gap)
    assert np.allclose(gt, true * unit * gap) and ms.scale_from_poses(norms, gt) == pytest.approx(true, rel=1e-5)


def test_the_depth_factor_is_one_median_over_frames_not_per_image():
    assert ms.scale_from_depth([0.8, 1.0, 5.0]) == 1.0  # a stray frame does not move it
    with pytest.raises(ValueError, match="cannot fix the scale"):
        ms.scale_from_poses(np.zeros(4), np.ones(4))  # a pose network that predicts no motion


def test_room_size_and_the_gt_cloud_of_a_wall_at_two_metres():
    """A flat wall 2 m away seen by a 64x48 camera with fx = 32: the cloud spans 63 / 32 x 2 m across (x) and 47 /
    32 x 2 m down (y), 2nd-98th percentiles up to a pixel's step (1/16 m) in at each end, none in depth; a
    second keyframe 0.5 m to the right widens it by up to 0.5 m, the depth still 2 m (zeros: no measurement)."""
    K, wall = np.array([[32.0, 0, 31.5], [0, 32.0, 23.5], [0, 0, 1]]), np.full((48, 64), 2.0)
    right = np.eye(4)
    right[0, 3] = 0.5
    one = ms.gt_point_cloud([wall], K, np.eye(4)[None], max_depth_pct=100.0)
    two = ms.gt_point_cloud([wall, wall], K, np.stack([np.eye(4), right]), max_depth_pct=100.0)
    s1, s2 = ms.room_size([wall], one), ms.room_size([wall, np.zeros((48, 64))], two)
    assert s1["median_depth_m"] == s1["far_wall_m"] == 2.0 and s1["extent_m"][2] == 0.0 and len(one) == 48 * 64
    for axis, span in ((0, 2 * 63 / 32), (1, 2 * 47 / 32)):  # 2 % of 64 columns or 48 rows: up to 2 pixels' steps
        assert span - 2 * (2 / 32) - 1e-3 <= s1["extent_m"][axis] <= span + 1e-3, (axis, s1)
    assert s2["median_depth_m"] == 2.0 and 0.3 < s2["extent_m"][0] - s1["extent_m"][0] <= 0.5
    assert s2["extent_m"][1:] == s1["extent_m"][1:]


# ------------------------------------------------------------------------------------------ the command's errors
def write_images(folder, n=5):
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k in range(n):
        cv2.imwrite(str(folder / f"img{k:03d}.png"), rng.integers(0, 255, (96, 128, 3), dtype=np.uint8))
    return folder


@pytest.mark.parametrize("extra, msg", [
    (["--speed", "0.5"], "--speed needs the clip's frame rate and a folder of images has none: give --fps"),
    (["--anchor", "depth"], "--anchor depth needs the frames' own depth: this input (a folder of images) has none"),
    (["--anchor", "poses"], "--anchor poses needs GT camera poses"),
    (["--speed", "0.5", "--travelled", "3"], "give one scale anchor, not --speed and --travelled"),
    (["--fps", "30"], "--fps is the clip's frame rate for --speed"),
    (["--train-speed"], "--train-speed trains with the camera's known speed: give --speed"),
    (["--speed", "-1", "--fps", "30"], "--speed, --travelled and --fps must be finite numbers > 0"),
    (["--travelled", "nan"], "--speed, --travelled and --fps must be finite numbers > 0"),
])
def test_an_anchor_the_footage_cannot_give_is_one_clear_error(extra, msg, tmp_path, capsys):
    rc = main([str(write_images(tmp_path / "imgs")), "--out", str(tmp_path / "out"), "--steps", "2", *extra])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert rc == 2 and len(errors) == 1 and msg in errors[0], errors
    assert not (tmp_path / "out").exists()  # refused before anything was written


# ------------------------------------------------------------------------------------------ the embedded TUM clip
def own_room_tum(tmp_path, capsys, *extra):
    out = tmp_path / "_".join(extra or ("none",)).replace("-", "")
    rc = main(["embedded:tum_fr1_xyz", "--out", str(out), "--checkpoint", "own_room_tum", *extra])
    text = capsys.readouterr().out
    assert rc == 0, text
    return json.loads((out / "report.json").read_text()), read_ply(out / "room.ply")[0], text


def extent(xyz):
    lo, hi = np.percentile(xyz.astype(np.float64), ms.EXTENT_PCT, axis=0)
    return hi - lo


def test_the_tum_clip_in_metres_from_its_poses_or_its_depth(tmp_path, capsys):
    """Measured 2026-12-24 with the shipped own_room_tum (400 steps on the clip): GT median depth 1.02 m; anchored by
    the GT poses the room's median depth is 1.15 m (+13 %), AbsRel with no median scaling 0.182 (median-scaled
    0.125, a constant at the true median 0.189); by its depth 1.02 m and 0.133. The cloud's x and y extents are
    within 3 % of the GT cloud's (poses; 14 % by depth); its depth extent is 0.44 of the GT's: the model compresses the depth range
    (farthest wall 1.65 m against 2.32 m)."""
    free, free_xyz, free_text = own_room_tum(tmp_path, capsys)
    assert not free["scale"]["metric"] and "up to scale" in free_text and "up to scale" in free["scale"]["note"]
    assert free["metrics"]["scaling"] == "median" and free["point_cloud"]["units"] == "model units"
    for anchor in ("poses", "depth"):
        r, xyz, text = own_room_tum(tmp_path, capsys, "--anchor", anchor)
        s, room, m = r["scale"], r["room"], r["metrics"]
        assert s["metric"] and s["anchor"] == anchor and f"from --anchor {anchor}" in text
        assert np.allclose(xyz, free_xyz * s["factor"], rtol=1e-5, atol=1e-5)  # the PLY in metres: one factor
        gt = room["gt"]
        assert abs(room["model"]["median_depth_m"] / gt["median_depth_m"] - 1) < (0.2 if anchor == "poses" else 0.03)
        ratio = extent(xyz) / np.array(gt["extent_m"])
        assert np.allclose(extent(xyz), room["model"]["extent_m"], atol=2e-3)
        assert (abs(ratio[:2] - 1) < 0.2).all() and 0.3 < ratio[2] < 1.0, ratio
        assert m["scaling"] == "none" and m["scale"] == pytest.approx(s["factor"])
        assert m["model"]["abs_rel"] < m["constant_depth"]["abs_rel"]  # beats a constant at the true median
        assert m["model (median-scaled)"]["abs_rel"] < m["model"]["abs_rel"] < 1.6 * m["model (median-scaled)"]["abs_rel"]
        assert f"no median scaling: {m['model']['abs_rel']:.3f}" in text and "AbsRel" in text
    assert 0.7 < s["factor"] < 1.0  # depth: the model's depth is ~17 % too far


# ------------------------------------------------------------------------------------------ the synthetic world
def test_the_known_speed_check_on_the_shipped_full():
    """``known_speed_check`` on 4 test images: the world moves 9 cm per kept frame (its GT, measured 0.089 m), the
    factor is the known speed over the pose network's mean translation, and the depth as predicted scores worse than
    median scaled (the shipped full is not metric: docs/own_room.md, 0.504 against 0.188 on all 152)."""
    from mi_lib.checkpoint import load_pretrained
    from mi_lib.experiments.known_speed_check import metric_rows
    model, cfg = load_pretrained("full")
    r = metric_rows(model, cfg, 0.09, eval_samples=4)
    sp = r["speed"]
    assert sp["gt_m"] == pytest.approx(0.09, rel=0.03) and sp["factor"] == pytest.approx(0.09 / sp["pred_m"])
    assert r["n"] == 4 and r["none"] > r["median_scaled"] > 0 and r["vs_constant"] == r["speed_scaled"] / r["constant_at_mean"]

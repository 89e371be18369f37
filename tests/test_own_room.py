"""``python -m mi_lib.experiments.own_room`` and its motion estimator (mi_lib.data.footage): rotation and rotation-compensated
parallax on synthetic frames with known motion (a hand-held path, a pure rotation, a sideways translation), the gap
choice and its warning, end-to-end runs on a 7-Scenes-layout RGB-D sequence and on a video (a few training steps at
64x96), exit code 3 for pure rotation, and one clear error (exit 2) per bad input."""
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from mi_lib.data import footage as fm
from mi_lib.data.stats import pair_pixel_motion
from mi_lib.data.synthetic.render import default_intrinsics, render_frame
from mi_lib.data.synthetic.scene import make_scene
from mi_lib.data.synthetic.trajectory import make_trajectory
from mi_lib.data.synthetic.writer import write_sequences
from mi_lib.experiments.own_room import main

H, W = 240, 320  # motion tests: frames at 320 px width (the working width), parallax reported at 128 px
NET_W = 128


def render(scene, poses, height=H, width=W):
    """[(rgb uint8 (h, w, 3), depth (h, w) metres)] of camera-to-world ``poses``."""
    K = default_intrinsics(height, width)
    out = [render_frame(scene, P, K, height, width) for P in poses]
    return [((np.clip(o["rgb"], 0, 1) * 255).astype(np.uint8), o["depth"]) for o in out]


def rot_y(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


@pytest.fixture(scope="module")
def scene():
    return make_scene(1, 0.3)


def start_pose(scene):
    return make_trajectory(scene, "handheld", 2, seed=1, stride=1, trans_per_frame=0.01).poses[0]


def pure_rotation(scene, n, deg=1.5):
    P0, out = start_pose(scene), []
    for k in range(n):  # turn about the camera's own y axis, centre fixed
        P = P0.copy()
        P[:3, :3] = P0[:3, :3] @ rot_y(deg * k)
        out.append(P)
    return out


def sideways(scene, n, step=0.02):
    P0, out = start_pose(scene), []
    for k in range(n):
        P = P0.copy()
        P[:3, 3] = P0[:3, 3] + step * k * P0[:3, 0]  # along the camera's x axis
        out.append(P)
    return out


def gt_medians(frames, poses, gap):
    """(median GT rotation angle, median GT translation parallax at NET_W) over pairs (i, i + gap)."""
    K, rot, par = default_intrinsics(H, W), [], []
    for i in range(len(poses) - gap):
        T = np.linalg.inv(poses[i + gap]) @ poses[i]
        rot.append(fm.rotation_angle_deg(T[:3, :3]))
        _, trans, valid = pair_pixel_motion(frames[i][1], K, T)
        par.append(np.median(trans[valid]) * NET_W / W)
    return float(np.median(rot)), float(np.median(par))


def measure(frames):
    return fm.measure_motion(lambda i: frames[i][0], len(frames), default_intrinsics(H, W), NET_W / W,
                             progress=False)


def test_rotation_angle_matches_ground_truth(scene):
    poses = make_trajectory(scene, "handheld", 13, seed=1, stride=1, trans_per_frame=0.03, rot_per_frame=1.0).poses
    frames = render(scene, poses)  # a hand-held walk: 3 cm and ~1 deg per frame
    rows = measure(frames)
    assert [r["gap"] for r in rows] == [1, 2, 3, 4, 6]
    for r in rows:
        gt_rot, _ = gt_medians(frames, poses, r["gap"])
        assert r["pairs"] >= 5 and abs(r["rotation_deg"] - gt_rot) < 0.3 + 0.15 * gt_rot, (r, gt_rot)
    one = fm.pair_motion(frames[4][0], frames[6][0], default_intrinsics(H, W), NET_W / W)
    T = np.linalg.inv(poses[6]) @ poses[4]
    assert abs(one["rotation_deg"] - fm.rotation_angle_deg(T[:3, :3])) < 1.0 and one["matches"] > 50


def test_pure_rotation_has_no_parallax_and_warns(scene):
    poses = pure_rotation(scene, 13)
    rows = measure(render(scene, poses))
    for r in rows:
        assert r["parallax_px"] < 0.3 and abs(r["rotation_deg"] - 1.5 * r["gap"]) < 0.2, r
    pick = fm.choose_gap(rows)
    assert pick["warning"] == fm.TOO_LITTLE_TRANSLATION and pick["below_floor"] and pick["gap"] in (1, 2, 3, 4, 6)


def test_translation_parallax_grows_with_gap(scene):
    poses = sideways(scene, 13)
    frames = render(scene, poses)
    rows = {r["gap"]: r for r in measure(frames)}
    par = [rows[g]["parallax_px"] for g in (1, 2, 4, 6)]
    assert all(a < b for a, b in zip(par, par[1:])), par
    for g in (2, 4, 6):  # close to the GT translation parallax (pair_pixel_motion with the GT depth and pose)
        assert 0.5 < rows[g]["parallax_px"] / gt_medians(frames, poses, g)[1] < 1.5, (g, rows[g])
    pick = fm.choose_gap(list(rows.values()))
    assert pick["warning"] is None and pick["parallax_px"] >= fm.PARALLAX_TARGET_PX
    assert all(rows[g]["parallax_px"] < fm.PARALLAX_TARGET_PX for g in rows if g < pick["gap"])


def test_choose_gap_rules_and_allowed_gaps():
    rows = [{"gap": g, "parallax_px": p} for g, p in ((1, 0.3), (2, 0.8), (3, 1.2))]
    assert fm.choose_gap(rows) == {"gap": 3, "parallax_px": 1.2, "below_floor": False,
                                   "warning": fm.TOO_LITTLE_TRANSLATION}  # below target: still runs, warned
    rows.append({"gap": 4, "parallax_px": 2.5})
    assert fm.choose_gap(rows)["gap"] == 4 and fm.choose_gap(rows)["warning"] is None
    assert fm.choose_gap([{"gap": 1, "parallax_px": 0.2}])["below_floor"]
    noisy = [{"gap": g, "parallax_px": p} for g, p in ((1, 1.1), (2, 2.2), (3, 1.8), (4, 2.3), (6, 3.0))]
    assert fm.choose_gap(noisy)["gap"] == 4  # a lone hit followed by a dip is noise
    assert fm.choose_gap(noisy[:3])["gap"] == 2 and fm.choose_gap(noisy[:3])["warning"] is None  # no steady hit
    assert fm.allowed_gaps(5) == [1, 2] and fm.allowed_gaps(17) == list(fm.GAPS) and fm.allowed_gaps(2) == []
    with pytest.raises(ValueError, match="at least 3"):
        fm.measure_motion(lambda i: None, 2, np.eye(3))
    assert fm.network_size(320, 240) == (96, 128) and fm.network_size(1920, 1080) == (96, 160)
    assert fm.network_size(480, 640) == (128, 96)


# ------------------------------------------------------------------------------------------------ end to end
def run_cli(args, capsys):
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


def test_rgbd_sequence_end_to_end(tmp_path, capsys):
    seq = write_sequences(tmp_path / "data", 1, 9, 96, 128, stride=1, trans_per_frame=0.03, rot_per_frame=0.5,
                          progress=False)[0]
    out = tmp_path / "out"
    rc, err = run_cli([seq, "--out", out, "--steps", 2, "--size", "64x96", "--travelled", 0.24, "--train-speed"],
                      capsys)
    assert rc == 0, err
    r = json.loads((out / "report.json").read_text())
    assert r["training"]["known_speed"] == pytest.approx(0.24 / 8)  # the path over 8 frame steps, in the loss
    assert r["scale"]["metric"] and r["scale"]["anchor"] == "travelled" and r["metrics"]["scaling"] == "none"
    assert r["point_cloud"]["units"] == "metres" and r["room"]["gt"]["median_depth_m"] > 0
    assert r["kind"] == "rgbd" and r["frames"] == 9 and r["resolution"] == [64, 96] and r["training"]["steps"] == 2
    assert r["training"]["frame_ids"] == [0, -r["gap"], r["gap"]] and r["intrinsics"]["source"].endswith(".txt")
    assert {r_["gap"] for r_ in r["motion"]} == {1, 2, 3, 4}
    for k in ("model", "constant_depth", "model (median-scaled)", "constant_depth (median-scaled)"):
        assert {"abs_rel", "rmse", "a1"} <= set(r["metrics"][k]) and np.isfinite(r["metrics"][k]["abs_rel"])
    from plyfile import PlyData
    v = PlyData.read(str(out / "room.ply"))["vertex"]
    assert v.count > 0 and {"x", "y", "z", "red", "green", "blue"} <= set(v.data.dtype.names)
    assert np.isfinite(v["x"]).all() and v.count == r["point_cloud"]["vertices"]
    mm = cv2.imread(str(out / "depth" / "frame_000000_depth_mm.png"), cv2.IMREAD_UNCHANGED)
    colour = cv2.imread(str(out / "depth" / "frame_000000_depth.png"), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16 and mm.shape == (96, 128) and mm.max() > 0 and colour.shape == (96, 128, 3)
    assert len(list((out / "depth").glob("*_depth_mm.png"))) == r["depth_maps"] == 9
    assert (out / "loss.png").is_file() and "constant_depth" in (out / "report.md").read_text()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]  # every write atomic, nothing left behind


def test_video_end_to_end_with_assumed_intrinsics(tmp_path, capsys, scene):
    frames = render(scene, sideways(scene, 9, 0.03), 96, 128)
    path = tmp_path / "room.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (128, 96))
    if not writer.isOpened():
        pytest.skip("cv2 has no MJPG/avi encoder")
    for rgb, _ in frames:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened() or not cap.read()[0]:
        pytest.skip("cv2 cannot decode the MJPG/avi it wrote")
    cap.release()
    out = tmp_path / "out"
    rc, err = run_cli([path, "--out", out, "--steps", 2, "--size", "64x96", "--speed", 0.3], capsys)
    assert rc == 0, err
    r = json.loads((out / "report.json").read_text())
    assert r["kind"] == "video" and r["frames"] == 9 and "metrics" not in r
    s = r["scale"]  # the frame rate read from the video: 10 fps, 8 frame steps, 0.8 s at 0.3 m/s
    assert s["metric"] and s["fps"] == 10 and s["duration_s"] == 0.8 and s["travelled_m"] == pytest.approx(0.24)
    assert s["factor"] > 0 and "- anchor: speed" in (out / "report.md").read_text()
    assert r["intrinsics"]["source"].startswith("assumed: 60 deg")
    assert "assumed: 60 deg" in (out / "report.md").read_text()
    assert (out / "room.ply").is_file() and len(list((out / "depth").glob("*_depth.png"))) == 9


def write_images(folder, frames, sizes=None):
    folder.mkdir(parents=True, exist_ok=True)
    for k, (rgb, _) in enumerate(frames):
        img = rgb if sizes is None else cv2.resize(rgb, sizes[k])
        cv2.imwrite(str(folder / f"img{k:03d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return folder


def test_pure_rotation_footage_stops_with_exit_3(tmp_path, capsys, scene):
    folder = write_images(tmp_path / "turn", render(scene, pure_rotation(scene, 7)))  # 320x240 frames
    out = tmp_path / "out"
    rc, err = run_cli([folder, "--out", out, "--steps", 2, "--size", "64x96"], capsys)
    assert rc == 3 and fm.TOO_LITTLE_TRANSLATION in err
    r = json.loads((out / "report.json").read_text())
    assert r["status"].startswith("stopped") and r["warnings"][0] == fm.TOO_LITTLE_TRANSLATION and "training" not in r
    assert r["warning"] == "; ".join(r["warnings"])  # 7 frames: "too few frames" as well
    assert fm.TOO_LITTLE_TRANSLATION in (out / "report.md").read_text() and not (out / "train").exists()


def bad_input(kind, tmp, frames):
    """(INPUT, extra args, expected error text) of one bad input."""
    if kind == "video":
        (tmp / "broken.mp4").write_bytes(b"this is not a video" * 100)
        return tmp / "broken.mp4", [], "cannot open video|no frame could be decoded"
    if kind == "mixed_sizes":
        return write_images(tmp / "m", frames, [(128, 96)] * 4 + [(120, 90)]), [], "must share one size"
    if kind == "intrinsics":
        return write_images(tmp / "k", frames), ["--intrinsics", "500,500,600,400"], "does not match 128x96"
    if kind == "too_few_frames":
        return write_images(tmp / "f", frames[:2]), [], "at least 3"
    if kind == "gap_too_large":
        return write_images(tmp / "g", frames), ["--gap", "4"], "--gap 4 needs at least 9"
    seq = write_sequences(tmp / "d", 1, 5, 96, 128, stride=1, trans_per_frame=0.03, progress=False)[0]
    for p in sorted(Path(seq).glob("*.depth.png")):
        cv2.imwrite(str(p), (cv2.imread(str(p), cv2.IMREAD_UNCHANGED) // 100).astype(np.uint8))
    return seq, [], "expected a 16-bit"


@pytest.mark.parametrize("kind", ["video", "mixed_sizes", "intrinsics", "too_few_frames", "gap_too_large",
                                  "depth_8bit"])
def test_bad_input_one_clear_error_exit_2(kind, tmp_path, capsys, scene):
    frames = render(scene, sideways(scene, 5, 0.03), 96, 128)
    path, extra, msg = bad_input(kind, tmp_path, frames)
    rc, err = run_cli([path, "--out", tmp_path / "out", "--steps", 2, *extra], capsys)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert rc == 2 and len(errors) == 1 and re.search(msg, errors[0]), err
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_the_gap_keeps_three_quarters_of_a_short_clip_as_training_targets():
    """A short clip's gap is capped by its frame budget (footage.MIN_TARGET_SHARE): on 16 frames the parallax
    target reached only at gap 4 (8 targets left) gives gap 2 and a too-few-frames warning naming what to film; a
    long clip gets the gap that reaches the target, with no warning."""
    from mi_lib.data import footage as fm
    rows = [{"gap": g, "parallax_px": p} for g, p in ((1, 0.6), (2, 1.2), (3, 1.7), (4, 2.3), (6, 3.4), (8, 4.4))]
    assert fm.frame_budget_gaps(16) == [1, 2] and fm.frame_budget_gaps(20) == [1, 2] and fm.frame_budget_gaps(5) == [1]
    short = fm.choose_gap(rows[:4], num_frames=16)
    assert short["gap"] == 2 and "too few frames" in short["warning"] and "8 of 16" in short["warning"]
    long = fm.choose_gap(rows, num_frames=200)
    assert long["gap"] == 4 and long["warning"] is None
    still = fm.choose_gap([{"gap": 1, "parallax_px": 0.1}, {"gap": 2, "parallax_px": 0.2}], num_frames=16)
    assert still["warning"] == fm.TOO_LITTLE_TRANSLATION  # no gap reaches it: the camera did not translate
    assert fm.choose_gap(rows)["gap"] == 4  # without a frame count: the parallax rule alone


def test_photos_far_apart_and_short_clips_are_reported(scene):
    """The two other reasons a clip cannot beat the constant (footage.footage_warnings): frames too far apart to
    follow (30 cm sideways per frame: ~20 px at 128 wide, most corners lost) and too few training targets."""
    smooth = render(scene, sideways(scene, 16, 0.02), 96, 128)
    far = render(scene, sideways(scene, 5, 0.3), 96, 128)
    K = default_intrinsics(96, 128)
    rows_smooth = fm.measure_motion(lambda i: smooth[i][0], 16, K, 1.0, progress=False)
    rows_far = fm.measure_motion(lambda i: far[i][0], 5, K, 1.0, progress=False)
    assert rows_smooth[0]["tracked"] > 0.8 > fm.MIN_TRACKED_SHARE > rows_far[0]["tracked"]
    assert fm.footage_warnings(rows_smooth, 2, 16) == []  # 12 targets: enough
    far_warn = fm.footage_warnings(rows_far, 1, 5)
    assert len(far_warn) == 2 and far_warn[0].startswith("frames too far apart")
    assert far_warn[1].startswith("too few frames: 3 of 5") and f"at least {fm.MIN_TARGETS + 2}" in far_warn[1]
    assert fm.footage_warnings(rows_smooth, 3, 16)[0].startswith("too few frames: 10 of 16")

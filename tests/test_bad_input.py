"""Nothing lost (issue 30, round 3): own_room, predict, evaluate, train's config and the course under bad input,
interrupts and full disks. One test per probe of the issue, in its order (B1-B12: silent wrong result, lost work or
a crash on valid input; P: poor), so the next probe starts from this table. Tiny inputs in tmp_path, one thread."""
import errno
import json
import os
import shutil

import cv2
import numpy as np
import pytest
import torch

from mi_lib import footage as fm
from mi_lib import own_room, predict
from mi_lib.data.synthetic import default_intrinsics, make_scene, make_trajectory, render_frame

H, W = 96, 128
FAST = ["--steps", "1", "--size", "64x96", "--minutes", "0"]


def _err_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("error:")]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


@pytest.fixture(scope="module")
def frames():
    """9 frames (96x128 uint8 RGB) of a camera moving sideways 3 cm per frame through a synthetic room."""
    scene = make_scene(1, 0.3)
    P0 = make_trajectory(scene, "handheld", 2, seed=1, stride=1, trans_per_frame=0.01).poses[0]
    out, K = [], default_intrinsics(H, W)
    for k in range(9):
        P = P0.copy()
        P[:3, 3] = P0[:3, 3] + 0.03 * k * P0[:3, 0]
        out.append((np.clip(render_frame(scene, P, K, H, W)["rgb"], 0, 1) * 255).astype(np.uint8))
    return out


def write_images(folder, images, ext=".png"):
    folder.mkdir(parents=True, exist_ok=True)
    for k, rgb in enumerate(images):
        cv2.imwrite(str(folder / f"img{k:03d}{ext}"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return folder


@pytest.fixture(scope="module")
def finished(frames, tmp_path_factory):
    """(input folder, a finished own_room --out) made once; tests copy the run (``run_copy``)."""
    d = tmp_path_factory.mktemp("finished")
    src = write_images(d / "clip", frames)
    assert own_room.main([str(src), "--out", str(d / "room"), *FAST]) == 0
    return src, d / "room"


def run_copy(finished, tmp_path):
    out = tmp_path / "room"
    shutil.copytree(finished[1], out)
    return out


def snapshot(folder) -> dict:
    """{relative path: bytes} of every file under ``folder``."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------------------------- own_room
@pytest.mark.parametrize("force, rc", [(False, 3), (True, 0)])
def test_b1_footage_without_motion_exits_3_with_a_report_or_trains_with_force(frames, tmp_path, capsys, force, rc):
    still = write_images(tmp_path / "still", [frames[0]] * 20)
    out = tmp_path / "out"
    assert own_room.main([str(still), "--out", str(out), *FAST, *(["--force"] if force else [])]) == rc
    assert "Traceback" not in capsys.readouterr().err
    r = json.loads((out / "report.json").read_text())
    assert r["below_floor"] and r["parallax_px"] < fm.PARALLAX_FLOOR_PX
    assert ("training" in r) == force


def test_b2_a_duplicated_frame_is_measured_as_no_motion_not_a_crash(frames):
    K = default_intrinsics(H, W)
    m = fm.pair_motion(frames[3], frames[3], K)
    assert m is not None and m["parallax_px"] == 0.0 and m["rotation_deg"] == 0.0
    clip = frames[:5] + [frames[4]] + frames[5:]  # one frame twice, as phone videos do
    rows = fm.measure_motion(lambda i: clip[i], len(clip), K, progress=False)
    assert all(r["pairs"] > 0 for r in rows)


@pytest.mark.parametrize("spec, what", [("inf,inf,64,48", "finite"), ("nan,100,64,48", "finite"),
                                        ("1e-9,1e-9,64,48", "field of view"), ("1e12,1e12,64,48", "field of view")])
def test_b4_non_finite_or_extreme_intrinsics_are_refused_before_writing(frames, tmp_path, capsys, spec, what):
    clip = write_images(tmp_path / "clip", frames)
    assert own_room.main([str(clip), "--out", str(tmp_path / "out"), "--intrinsics", spec, *FAST]) == 2
    line = _err_line(capsys)
    assert what in line and "intrinsics" in line
    assert not (tmp_path / "out").exists()



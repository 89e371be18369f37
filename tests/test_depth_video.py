"""The depth video of predict (:mod:`mi_lib.evaluate.depth_video`, :func:`mi_lib.evaluate.predict.depth_video`;
issue 32): one colour range for a clip (known answer), the frame-to-frame change of median-normalised depth (known
answers), and ``predict --video`` on the embedded TUM clip's frames: the mp4 decodes to 16 frames of frame | depth."""
import json

import cv2
import numpy as np
import pytest

from mi_lib.data.samples import embedded_clip
from mi_lib.evaluate import depth_video as dv, predict


def test_clip_range_pools_every_frame_once():
    a, b = np.arange(1, 51, dtype=float).reshape(5, 10), np.arange(51, 101, dtype=float).reshape(5, 10)
    lo, hi = dv.clip_range([a, b])
    assert (lo, hi) == pytest.approx((2.98, 98.02))  # np.percentile(1..100, [2, 98]): 1 + 0.02 * 99, 1 + 0.98 * 99
    assert dv.clip_range([a]) == pytest.approx((1.98, 49.02))  # what a per-frame range would give the first frame
    bad = np.array([0.0, -1.0, np.nan, np.inf])
    assert dv.clip_range([a, b, bad]) == pytest.approx((2.98, 98.02))  # invalid depth ignored
    with pytest.raises(ValueError, match="no valid"):
        dv.clip_range([bad])


def test_range_sample_is_a_grid_of_the_valid_values():
    d = np.ones((256, 200))
    d[0, 0] = np.nan
    s = dv.range_sample(d, side=128)  # stride 2: 128 x 100 grid, one NaN dropped
    assert s.shape == (128 * 100 - 1,) and (s == 1).all()
    assert dv.range_sample(np.ones((10, 20))).size == 200  # small maps whole


def test_frame_change_ignores_a_global_scale_and_counts_the_masked_pixels():
    prev = np.ones((10, 10))
    assert dv.frame_change(prev, 3.0 * prev) == (0.0, 100)  # a scale change is not flicker
    cur = prev.copy()
    cur.flat[:40] = 1.5  # 40 pixels move by +50 %, the median (1) stays
    assert dv.frame_change(prev, cur) == (0.0, 100)  # 60 of 100 unchanged: median 0
    moved = np.zeros((10, 10), bool)
    moved.flat[:40] = True
    assert dv.frame_change(prev, cur, moved) == (pytest.approx(0.5), 40)
    cur.flat[40:] = 0.0  # invalid depth in the second frame: only the 40 count
    assert dv.frame_change(prev, cur) == (pytest.approx(0.0), 40)  # normalised by their median 1.5: 1.5/1.5 - 1
    assert np.isnan(dv.frame_change(prev, cur, ~moved)[0])
    assert dv.stability([0.1, float("nan"), 0.3, 0.2]) == pytest.approx(0.2)


def test_static_mask_and_side_by_side():
    a = np.zeros((3, 4, 3), np.uint8)
    b = a.copy()
    b[0, 0] = 30  # changed by 30/255 > 8/255
    b[0, 1] = 7   # by 7/255: static
    m = dv.static_mask(a, b)
    assert not m[0, 0] and m[0, 1] and m.sum() == 11
    rgb = np.full((241, 321, 3), 200, np.uint8)
    colour = np.zeros((121, 161, 3), np.uint8)
    frame = dv.side_by_side(rgb, colour)  # the frame at the depth map's size, even sides
    assert frame.shape == (120, 320, 3) and (frame[:, :160] == 200).all() and (frame[:, 160:] == 0).all()


def _decoded(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


def test_predict_video_of_the_embedded_clip(tmp_path, monkeypatch, capsys):
    ranges = []
    colorize = predict.colorize_depth
    monkeypatch.setattr(predict, "colorize_depth",
                        lambda d, vmin=None, vmax=None: ranges.append((vmin, vmax)) or colorize(d, vmin, vmax))
    frames, out = embedded_clip() / "rgb", tmp_path / "out"
    assert predict.main([str(frames), "--shipped", "full", "--out", str(out), "--video", "--fps", "15"]) == 0
    printed = capsys.readouterr().out
    video = _decoded(out / "rgb_depth.mp4")
    assert len(video) == 16 and video[0].shape == (240, 640, 3)  # 320x240 frames | their depth
    stats = json.loads((out / "rgb_depth_video.json").read_text())
    want = dv.clip_range(dv.range_sample(np.load(p)) for p in sorted(out.glob("*_depth.npy")))
    assert stats["range_m"] == pytest.approx(want) and stats["frames"] == 16 and stats["fps"] == 15
    video_ranges = [r for r in ranges if r[0] is not None]  # the PNGs keep their own per-frame range
    assert len(video_ranges) == 16 and set(video_ranges) == {tuple(stats["range_m"])}  # ONE range for the clip
    assert 0 < stats["stability"] < 0.05 and 0.1 < stats["static_fraction"] <= 1  # measured: 0.0062, 57 %
    assert f"temporal stability: {stats['stability']:.4f}" in printed


def test_a_video_input_gets_its_depth_video_by_default(tmp_path):
    rng = np.random.default_rng(0)
    src = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(src), cv2.VideoWriter_fourcc(*"MJPG"), 12, (96, 64))
    for _ in range(3):
        w.write((rng.random((64, 96, 3)) * 255).astype(np.uint8))
    w.release()
    assert predict.main([str(src), "--shipped", "monodepth2", "--out", str(tmp_path / "v")]) == 0
    assert len(_decoded(tmp_path / "v" / "clip_depth.mp4")) == 3
    assert json.loads((tmp_path / "v" / "clip_depth_video.json").read_text())["fps"] == pytest.approx(12)
    assert predict.main([str(src), "--shipped", "monodepth2", "--out", str(tmp_path / "n"), "--no-video"]) == 0
    assert not list((tmp_path / "n").glob("*.mp4"))


def test_a_depth_video_of_one_frame_is_one_error_line(tmp_path, capsys):
    one = tmp_path / "one"
    one.mkdir()
    cv2.imwrite(str(one / "a.png"), np.zeros((64, 96, 3), np.uint8))
    assert predict.main([str(one), "--shipped", "monodepth2", "--out", str(tmp_path / "o"), "--video"]) == 2
    assert "at least 2 frames" in capsys.readouterr().err

"""RGB-D folders with ``color/`` and ``depth/`` sub-folders (:mod:`mi_lib.data.paired`, read by ``--data rgbd``),
on files written here in that layout (PNG and big-endian PGM depth) and on the real slambook dining sample."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from mi_lib.data.quaternion import pose_matrix
from mi_lib.data.paired import is_paired_dir, load_paired_sequence, read_depth_any
from mi_lib.data.registry import get_dataset
from mi_lib.data.rgbd import is_sequence_dir, load_sequence
from mi_lib.data.samples import real_sample

H, W = 48, 64
K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])


def write_pgm(path, depth_mm: np.ndarray) -> None:
    """Binary 16-bit PGM, big-endian as the Netpbm spec says (slambook's files)."""
    h, w = depth_mm.shape
    path.write_bytes(f"P5\n{w} {h}\n65535\n".encode() + depth_mm.astype(">u2").tobytes())


def write_paired(root, stems=("1", "2", "10"), depth_ext="pgm", poses=True, colour="color", skip_depth=()):
    (root / colour).mkdir(parents=True)
    (root / "depth").mkdir()
    for k, s in enumerate(stems):
        cv2.imwrite(str(root / colour / f"{s}.png"), np.full((H, W, 3), 20 * k, np.uint8))
        if s in skip_depth:
            continue
        d = np.full((H, W), 1000 + 500 * k, np.uint16)
        d[0, 0], d[0, 1] = 0, 65535
        write_pgm(root / "depth" / f"{s}.pgm", d) if depth_ext == "pgm" else cv2.imwrite(
            str(root / "depth" / f"{s}.png"), d)
    np.savetxt(root / "intrinsics.txt", K)
    if poses:
        (root / "pose.txt").write_text("".join(f"{0.1 * k} 0 0 0 0 {np.sin(0.05 * k)} {np.cos(0.05 * k)}\n"
                                               for k in range(len(stems))))
    return root


@pytest.mark.parametrize("ext", ["pgm", "png"])
def test_frames_in_number_order_with_depth_poses_and_intrinsics(tmp_path, ext):
    root = write_paired(tmp_path / "room", depth_ext=ext)
    assert is_paired_dir(root) and is_sequence_dir(root) and not is_paired_dir(root / "color")
    seq = load_sequence(root, require_depth=True)  # the 7-Scenes entry point dispatches to the paired layout
    assert [p.rsplit("/", 1)[1] for p in seq.rgb] == ["1.png", "2.png", "10.png"]  # 10 after 2, not after 1
    np.testing.assert_allclose(seq.K, K)
    d = seq.depth_reader(seq.depth[2])
    assert d[5, 5] == pytest.approx(2.0) and d[0, 0] == 0 and d[0, 1] == 0  # 2000 mm; 0 and 65535 invalid
    yaw = 2 * 0.05 * 2
    np.testing.assert_allclose(seq.poses[2][:3, 3], [0.2, 0, 0])
    np.testing.assert_allclose(seq.poses[2][:3, :3], [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                                                      [0, 0, 1]], atol=1e-12)


def test_registry_splits_and_depth_only_when_used(tmp_path):
    root = write_paired(tmp_path / "room", stems=("1", "2", "3", "4"), skip_depth=("2",))
    tr = get_dataset("rgbd", str(root), "train", height=32, width=64)
    assert len(tr) == 2 and "depth_gt" not in tr[0]
    T = tr[0][("T_gt", 1)]  # T_src_tgt = inv(T_w_src) @ T_w_tgt: target frame 2 (index 1), source frame 3
    P = pose_matrix(np.array([[0.1, 0, 0], [0.2, 0, 0]]), np.array([[0, 0, np.sin(.05), np.cos(.05)],
                                                                    [0, 0, np.sin(.1), np.cos(.1)]]))
    torch.testing.assert_close(T.double(), torch.tensor(np.linalg.inv(P[1]) @ P[0]), atol=1e-6, rtol=0)
    te = get_dataset("rgbd", str(root), "test", height=32, width=64, test_every=1)
    assert len(te) == 3 and te[0]["depth_gt"].shape == (1, 32, 64)  # the frame without depth is not scored


def test_bad_inputs_one_clear_error_each(tmp_path):
    root = write_paired(tmp_path / "a")
    cv2.imwrite(str(root / "depth" / "1.png"), np.zeros((H, W), np.uint8))
    (root / "depth" / "1.pgm").unlink()
    with pytest.raises(ValueError, match=r"1\.png: expected a 16-bit"):
        load_sequence(root, require_depth=True)
    b = write_paired(tmp_path / "b")
    (b / "pose.txt").write_text("0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"pose\.txt: expected 3 lines"):
        load_sequence(b)
    c = write_paired(tmp_path / "c", poses=False, skip_depth=("2",))
    with pytest.raises(FileNotFoundError, match=r"depth/2\.png\|\.pgm not found \(1 of 3"):
        load_paired_sequence(c, require_depth=True)
    (c / "intrinsics.txt").unlink()
    with pytest.raises(ValueError, match="camera-intrinsics.txt not found"):
        load_sequence(c)
    write_pgm(tmp_path / "eight.pgm", np.zeros((4, 4), np.uint8))
    (tmp_path / "eight.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(16))
    with pytest.raises(ValueError, match="expected a 16-bit single-channel depth PGM"):
        read_depth_any(tmp_path / "eight.pgm", 1000.0)


def test_rgb_and_image_sub_folders_are_colour_too(tmp_path):
    for name in ("rgb", "image"):
        root = write_paired(tmp_path / name, colour=name, poses=False)
        assert len(load_sequence(root).rgb) == 3


DINING = real_sample("nyu_raw_slambook2_dining")


@pytest.mark.skipif(DINING is None, reason="shared NYU dining sample not present")
def test_real_dining_sample_through_the_rgbd_loader():
    """README: 5 frames 640x480, K 518/519/325.5/253.5, depth mm registered to colour (0.71-9.82 m, median 2.88 m,
    ~70 % valid), baselines 0.23-0.73 m between consecutive frames."""
    seq = load_sequence(DINING, require_depth=True)
    assert len(seq.rgb) == 5 and seq.rgb[0].endswith("color/1.png") and seq.poses.shape == (5, 4, 4)
    np.testing.assert_allclose(seq.K, [[518, 0, 325.5], [0, 519, 253.5], [0, 0, 1]])
    d = seq.depth_reader(seq.depth[0])
    assert 2.0 < float(np.median(d[d > 0])) < 4.0 and 0.6 < (d > 0).mean() < 0.8
    steps = np.linalg.norm(np.diff(seq.poses[:, :3, 3], axis=0), axis=1)
    assert 0.2 < steps.min() and steps.max() < 0.8
    te = get_dataset("rgbd", str(DINING), "test", height=96, width=128, test_every=1)
    assert len(te) == 5 and te[0]["depth_gt_full"].shape == (1, 480, 640)


def test_own_room_scores_a_paired_folder_against_its_depth(tmp_path, capsys):
    """``python -m mi_lib.experiments.own_room FOLDER`` on color/ + depth/ (PGM) + intrinsics.txt: trained and scored."""
    import json
    import shutil

    from mi_lib.data.synthetic.writer import write_sequences
    from mi_lib.experiments.own_room import main
    seq = write_sequences(tmp_path / "data", 1, 7, 96, 128, stride=1, trans_per_frame=0.03, rot_per_frame=0.5,
                          progress=False)[0]
    seq, room = Path(seq), tmp_path / "room"
    (room / "color").mkdir(parents=True), (room / "depth").mkdir()
    for k, f in enumerate(sorted(p for p in seq.iterdir() if p.name.endswith(".color.png"))):
        shutil.copy(f, room / "color" / f"{k + 1}.png")
        write_pgm(room / "depth" / f"{k + 1}.pgm", cv2.imread(str(f).replace(".color.", ".depth."), -1))
    shutil.copy(seq / "camera-intrinsics.txt", room / "intrinsics.txt")
    ship = tmp_path / "shipped"
    rc = main([str(room), "--out", str(tmp_path / "out"), "--steps", "1", "--size", "64x96", "--export", str(ship)])
    assert rc == 0, capsys.readouterr().err
    r = json.loads((tmp_path / "out" / "report.json").read_text())
    assert r["kind"] == "rgbd" and r["frames"] == 7 and r["intrinsics"]["source"].endswith("intrinsics.txt")
    assert r["metrics"]["n"] >= 1 and np.isfinite(r["metrics"]["model"]["abs_rel"])
    # --export: the small shipped model (loads with weights_only), the report and the command beside it
    from mi_lib.checkpoint import load_model
    model, cfg = load_model(ship / "model.pt")
    assert list(cfg.model.frame_ids) == r["training"]["frame_ids"] and (cfg.data.height, cfg.data.width) == (64, 96)
    assert json.loads((ship / "report.json").read_text()) == r and (ship / "log.csv").is_file()
    assert f"python -m mi_lib.experiments.own_room {room} --out" in (ship / "command.txt").read_text()

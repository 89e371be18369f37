"""Generic RGB-D sequences (``--data rgbd``, mi_lib.data.rgbd): synthetic 64x80 sequences in the 7-Scenes frame
layout with known depth / poses / intrinsics, trees of sequences, the registry's splits, depth read only when used,
one clear error per bad input, ``--data folder`` / predict on an RGB-D folder, the train / evaluate / predict CLIs,
and the real 7-Scenes redkitchen sample (skipped when ../shared is absent)."""
import os

import cv2
import numpy as np
import pytest
import torch

from mi_lib.evaluate import protocols as evaluate, predict
from mi_lib.data.folder import FolderDataset, list_images
from mi_lib.data.rgbd import RGBDDataset, find_sequence_dirs, load_sequence
from mi_lib.data.registry import DATASETS, get_dataset, get_protocol
from mi_lib.data.samples import real_sample
from mi_lib.train.loop import main as train_main

H, W = 64, 80  # stored frames; the network sees 64x96 (K scaled x1.2 in x)
K_TRUE = np.array([[60.0, 0.0, 39.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]])


def pose(k):
    a = 0.02 * k
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[:3, 3] = [0.01 * k, -0.005 * k, 0.002 * k]
    return T


def depth_mm(k):
    d = (1000 + 10 * k + 20 * np.arange(W)[None, :] + np.zeros((H, 1))).astype(np.uint16)  # 1.0 .. 2.63 m
    d[0, 0], d[0, 1] = 0, 65535  # invalid
    return d


def colour(k, size=(H, W)):
    return np.random.default_rng(k).integers(0, 256, (*size, 3), dtype=np.uint8)


def write_seq(folder, n=5, intr="3x3", depth=True, poses=True, ext="png", no_depth=(), depth8=False):
    """A sequence folder in the official layout: frame-XXXXXX.color.<ext> / .depth.png (mm) / .pose.txt."""
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        stem = str(folder / f"frame-{k:06d}")
        cv2.imwrite(f"{stem}.color.{ext}", colour(k)[..., ::-1])  # RGB -> BGR on disk
        if depth and k not in no_depth:
            cv2.imwrite(f"{stem}.depth.png", (depth_mm(k) // 10).astype(np.uint8) if depth8 else depth_mm(k))
        if poses:
            np.savetxt(f"{stem}.pose.txt", pose(k))
    if intr == "3x3":
        np.savetxt(folder / "camera-intrinsics.txt", K_TRUE)  # as 3DMatch / 12-Scenes write it
    elif intr == "4":
        (folder / "camera-intrinsics.txt").write_text("60 60 39.5 31.5\n")
    return folder


def test_frames_intrinsics_poses_and_depth_read_correctly(tmp_path):
    seq = load_sequence(write_seq(tmp_path / "scan"))
    assert len(seq) == 5 and seq.name == "scan" and seq.extra["size"] == (H, W)
    np.testing.assert_allclose(seq.K, K_TRUE)
    np.testing.assert_allclose(seq.poses, np.stack([pose(k) for k in range(5)]), atol=1e-12)
    d = seq.depth_reader(seq.depth[3])
    assert d.dtype == np.float32 and d.shape == (H, W) and d[0, 0] == 0 and d[0, 1] == 0  # 0 and 65535 invalid
    np.testing.assert_allclose(d[1:], depth_mm(3)[1:] / 1000.0, rtol=1e-6)  # metres = mm / 1000
    ds = RGBDDataset(tmp_path / "scan", height=64, width=96)
    assert len(ds) == 3 and np.array_equal(ds.load_rgb(ds.sequences[0], 2), colour(2))
    s = ds[0]  # target frame 1
    K = K_TRUE * [[96 / W], [64 / H], [1]]  # make_sample scales K to the network size, as for 7-Scenes
    torch.testing.assert_close(s[("K", 0)][:3, :3], torch.tensor(K, dtype=torch.float32))
    torch.testing.assert_close(s[("T_gt", 1)], torch.tensor(np.linalg.inv(pose(2)) @ pose(1), dtype=torch.float32))
    assert "depth_gt" not in s and s["scene"] == "scan"  # training reads no depth


def test_four_number_explicit_and_parent_intrinsics_and_depth_scale(tmp_path):
    np.testing.assert_allclose(load_sequence(write_seq(tmp_path / "a", intr="4")).K, K_TRUE)
    seq = load_sequence(tmp_path / "a", intrinsics="50,50,40,32")
    assert seq.K[0, 0] == 50 and seq.K[1, 2] == 32
    scene = tmp_path / "scene"
    write_seq(scene / "seq-01", intr=None)
    np.savetxt(scene / "camera-intrinsics.txt", K_TRUE)  # 3DMatch: one file per scene, beside seq-XX
    np.testing.assert_allclose(load_sequence(scene / "seq-01").K, K_TRUE)
    d = load_sequence(tmp_path / "a", depth_scale=5000.0)
    np.testing.assert_allclose(d.depth_reader(d.depth[0])[5, 5], depth_mm(0)[5, 5] / 5000.0, rtol=1e-6)


def test_tree_of_two_sequences(tmp_path):
    write_seq(tmp_path / "root" / "kitchen" / "seq-01", n=4)
    write_seq(tmp_path / "root" / "office", n=5, ext="jpg", poses=False, depth=False)
    write_seq(tmp_path / "root" / ".hidden.partial", n=5)  # skipped
    dirs = find_sequence_dirs(tmp_path / "root")
    assert [os.path.relpath(d, tmp_path / "root") for d in dirs] == [os.path.join("kitchen", "seq-01"), "office"]
    ds = get_dataset("rgbd", str(tmp_path / "root"), "train", height=64, width=96)
    assert [s.name for s in ds.sequences] == ["kitchen/seq-01", "office"] and len(ds) == 2 + 3
    assert ds.sequences[1].poses is None and ds.sequences[1].depth is None
    assert ("T_gt", 1) not in ds[len(ds) - 1] and ds[len(ds) - 1][("color", 0, 0)].shape == (3, 64, 96)


def test_registry_train_and_test_splits(tmp_path):
    root = write_seq(tmp_path / "scan", n=6, no_depth=(1,))
    assert "rgbd" in DATASETS
    p = get_protocol("rgbd")
    assert (p.min_depth, p.max_depth, p.median_scaling, p.crop) == (0.1, 10.0, True, None)
    tr = get_dataset("rgbd", str(root), "train", height=64, width=96)
    assert len(tr) == 4 and tr.frame_ids == (0, -1, 1)
    te = get_dataset("rgbd", str(root), "test", height=64, width=96, test_every=2)
    assert te.frame_ids == (0,) and [i for _, i in te.items] == [0, 3, 5]  # every 2nd of the frames with depth
    s = te[1]
    assert s["depth_gt"].shape == (1, 64, 96) and s["depth_gt_full"].shape == (1, H, W)
    np.testing.assert_allclose(s["depth_gt_full"][0, 1:].numpy(), depth_mm(3)[1:] / 1000.0, rtol=1e-6)
    assert len(get_dataset("rgbd", str(root), "test", height=64, width=96)) == 1  # default: one in 30
    bare = write_seq(tmp_path / "nodepth", n=4, depth=False)
    with pytest.raises(ValueError, match="test split needs GT depth"):
        get_dataset("rgbd", str(bare), "test", height=64, width=96)
    val = get_dataset("rgbd", str(bare), "val", height=64, width=96, test_every=2)
    assert len(val) == 2 and "depth_gt" not in val[0]  # validation during training: nothing to report, no error
    with pytest.raises(ValueError, match="needs --root"):
        get_dataset("rgbd", None)


def test_depth_read_only_when_used(tmp_path):
    root = write_seq(tmp_path / "scan8", n=4, depth8=True)
    tr = get_dataset("rgbd", str(root), "train", height=64, width=96)
    assert len(tr) == 2 and "depth_gt" not in tr[0]  # self-supervised training ignores the 8-bit depth
    assert len(get_dataset("rgbd", str(root), "val", height=64, width=96)) == 1
    with pytest.raises(ValueError, match=r"frame-000000\.depth\.png: expected a 16-bit"):
        get_dataset("rgbd", str(root), "test", height=64, width=96)
    with pytest.raises(ValueError, match=r"frame-000000\.depth\.png: expected a 16-bit"):
        RGBDDataset(root, "train", 64, 96, load_depth=True)
    partial = write_seq(tmp_path / "partial", n=4, no_depth=(0, 2))
    assert len(RGBDDataset(partial, height=64, width=96)) == 2


def test_bad_inputs_one_clear_error_each(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("x")
    with pytest.raises(ValueError, match="empty: no colour frames"):
        RGBDDataset(tmp_path / "empty", height=64, width=96)
    mixed = write_seq(tmp_path / "mixed", n=3)
    cv2.imwrite(str(mixed / "frame-000002.color.png"), colour(2, (48, 80)))
    with pytest.raises(ValueError, match=r"frame-000002\.color\.png: colour frame is 80x48.*share one size"):
        RGBDDataset(mixed, height=64, width=96)
    noint = write_seq(tmp_path / "deep" / "noint", n=3, intr=None)
    with pytest.raises(ValueError, match=r"noint/camera-intrinsics\.txt not found"):
        RGBDDataset(noint, height=64, width=96)
    bad = write_seq(tmp_path / "bad", n=3, intr=None)
    (bad / "camera-intrinsics.txt").write_text("60 0 39.5\n0 60\n")
    with pytest.raises(ValueError, match=r"bad/camera-intrinsics\.txt: malformed intrinsics"):
        RGBDDataset(bad, height=64, width=96)
    (bad / "camera-intrinsics.txt").write_text("585 585 320 240\n")  # a 640x480 camera's K
    with pytest.raises(ValueError, match=r"bad/camera-intrinsics\.txt.*does not match 80x64"):
        RGBDDataset(bad, height=64, width=96)
    short = write_seq(tmp_path / "short", n=2)
    with pytest.raises(ValueError, match=r"short: 2 frames, but frame_ids \(0, -1, 1\).*need at least 3"):
        RGBDDataset(short, height=64, width=96)
    with pytest.raises(ValueError, match=r"bad: 3 frames.*stride 2 need at least 5"):
        RGBDDataset(tmp_path / "bad", height=64, width=96, stride=2, intrinsics=K_TRUE)
    with pytest.raises(FileNotFoundError, match="not found"):
        RGBDDataset(tmp_path / "nope", height=64, width=96)


def test_7scenes_on_a_bare_sequence_points_to_rgbd(tmp_path):
    root = write_seq(tmp_path / "scan")
    with pytest.raises(ValueError, match="use --data rgbd --root"):
        get_dataset("7scenes", str(root), "train", height=64, width=96)
    with pytest.raises(ValueError, match="use --data rgbd --root"):  # a tree of sequences, no scene names
        get_dataset("7scenes", str(tmp_path), "test", height=64, width=96)


def test_folder_dataset_refuses_an_rgbd_folder(tmp_path):
    root = write_seq(tmp_path / "scan")
    with pytest.raises(ValueError, match="RGB-D sequence folder.*5 \\*.depth.png.*use --data rgbd"):
        FolderDataset(root, K_TRUE, height=64, width=96)
    with pytest.raises(ValueError, match="use --data rgbd"):
        get_dataset("folder", str(root), intrinsics="60,60,39.5,31.5", height=64, width=96)
    assert [os.path.basename(f) for f in list_images(root, skip_depth=True)] == [
        f"frame-{k:06d}.color.png" for k in range(5)]


@pytest.fixture(scope="module")
def ckpt(tiny_ckpt):
    return tiny_ckpt  # tests/conftest.py


def test_predict_skips_depth_pngs_and_evaluate_reads_rgbd(ckpt, tmp_path, capsys):
    root = write_seq(tmp_path / "scan", n=3)
    assert predict.main([str(root), "--checkpoint", str(ckpt), "--out", str(tmp_path / "out")]) == 0
    assert "skipping 3 depth images" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "out").glob("*.npy")) == [
        f"frame-{k:06d}.color_depth.npy" for k in range(3)]  # colour frames only
    assert evaluate.main(["--checkpoint", str(ckpt), "--data", "rgbd", "--root", str(root), "--out",
                          str(tmp_path / "ev"), "--figures", "0"]) == 0
    assert "rgbd test, 1 images" in capsys.readouterr().out


def test_train_cli_on_rgbd_and_refusal_as_folder(tmp_path, capsys):
    root = write_seq(tmp_path / "scan", n=6, depth8=True)  # 8-bit depth: not read by training
    tiny = ["model.width=8", "data.height=64", "data.width=64", "train.batch_size=2", "train.max_steps=2",
            "train.threads=1", "train.epochs=1"]
    assert train_main(["--data", "rgbd", "--root", str(root), "--out", str(tmp_path / "r"), "--set", *tiny]) == 0
    assert (tmp_path / "r" / "last.pt").is_file()
    capsys.readouterr()
    assert train_main(["--data", "folder", "--root", str(root), "--out", str(tmp_path / "f"), "--set", *tiny,
                       "data.extra={intrinsics: '60,60,39.5,31.5'}"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and "use --data rgbd" in err[0]


REAL = real_sample("7scenes_redkitchen")  # None when absent or hidden (MI_LIB_SHARED=none)


@pytest.mark.skipif(REAL is None, reason="shared 7-Scenes sample not present")
def test_real_redkitchen_sample_with_the_rgbd_loader():
    """README: 20 frames 150-169 at 640x480, K 585/585/320/240, depth mm (median 2.00 m), poses camera-to-world."""
    tr = get_dataset("rgbd", str(REAL), "train", height=96, width=128)
    seq = tr.sequences[0]
    assert len(seq) == 20 and seq.extra["frame_numbers"][0] == 150 and seq.poses.shape == (20, 4, 4)
    np.testing.assert_allclose(seq.K, [[585, 0, 320], [0, 585, 240], [0, 0, 1]])
    te = get_dataset("rgbd", str(REAL), "test", height=96, width=128, test_every=10)
    assert [seq.extra["frame_numbers"][i] for _, i in te.items] == [150, 160]
    d = te[0]["depth_gt_full"][0].numpy()
    assert d.shape == (480, 640) and 0.5 < float(np.median(d[d > 0])) < 5.0

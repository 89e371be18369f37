"""The shared real samples (``../shared/data/real``; skipped when absent), loaded with the project's readers.

GT warp check (the view synthesis of Sec. 3.1 with GT depth and GT pose instead of predictions): warping a source
frame into the target must clearly lower the photometric error compared with the unwarped source, and the wrong
pose convention (world-to-camera) must not. Each sample's README gives the curator's numbers (mean |dRGB| on 0..255
over valid pixels); this check runs at 640x480 like the curator's.
"""
from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
import torch

from mi_lib.data import io, nyu
from mi_lib.data import quaternion
from mi_lib.data.common import make_sample
from mi_lib.data.samples import real_sample
from mi_lib.geometry import warp

def sample_dir(name):
    path = real_sample(name)  # honours MI_LIB_SHARED (none = hidden, as on a user's clone)
    if path is None:
        pytest.skip(f"shared real sample {name} not present")
    return str(path)


def photometric(tgt, src, depth, T, K):
    """(mean |dRGB| of the GT warp, of the unwarped source) on 0..255 over pixels with depth (and a valid warp)."""
    K = torch.as_tensor(K, dtype=torch.float32)[:3, :3][None]
    safe = torch.where(depth > 0, depth, torch.ones_like(depth))[None]  # geometry wants positive depth everywhere
    warped, valid = warp(src[None], safe, torch.as_tensor(T, dtype=torch.float32)[None], K, torch.inverse(K))
    has = depth[0] > 0
    m = (valid[0, 0] > 0) & has
    return ((warped[0] - tgt).abs().mean(0)[m].mean().item() * 255, (src - tgt).abs().mean(0)[has].mean().item() * 255)


def sequence_check(ds, gaps=(1, 3, 5, 10), targets=(0, 2, 4)):
    """Mean (warped, unwarped, warped with the wrong convention) over 12 pairs (target i, source i + gap)."""
    P = ds.sequences[0].poses
    rows = []
    for g in gaps:
        ds.frame_step = g
        ds._finalize("warp check")
        for i in targets:
            s = ds[i]
            args = (s[("color", 0, 0)], s[("color", 1, 0)], s["depth_gt"])
            ok, unwarped = photometric(*args, s[("T_gt", 1)], s[("K", 0)])
            wrong, _ = photometric(*args, P[i + g] @ np.linalg.inv(P[i]), s[("K", 0)])  # poses read as T_cw
            rows.append((ok, unwarped, wrong))
    return np.mean(rows, axis=0)


def test_tum_fr1_xyz_loader_and_warp():
    from mi_lib.data.tum import TUMDataset, load_sequence
    root = sample_dir("tum_fr1_xyz")
    seq = load_sequence(root)
    ref = np.loadtxt(os.path.join(root, "associations.txt"), usecols=(0, 4, 5, 6, 7, 8, 9, 10))
    assert len(seq) == 16 and np.allclose(seq.extra["timestamps"], ref[:, 0])  # associate.py rule
    assert np.allclose(seq.poses[:, :3, 3], ref[:, 1:4], atol=1e-5)  # pose interpolated at the RGB time
    assert np.allclose(seq.poses[:, :3, :3], quaternion.quat_to_matrix(ref[:, 4:]), atol=1e-5)
    d = np.stack([seq.depth_reader(f) for f in seq.depth])
    v = d[d > 0]
    assert np.allclose((v.min(), v.max(), np.median(v)), (0.71, 3.88, 1.02), atol=0.01)  # README, metres (/5000)
    warped, unwarped, wrong = sequence_check(TUMDataset(root, height=480, width=640, frame_ids=(0, 1)))
    assert warped < 0.6 * unwarped and warped < 0.6 * wrong  # README: 13.90 vs 36.39 (wrong convention 37.00)
    assert warped < 1.4 * 13.90


def test_7scenes_redkitchen_via_sevenscenes_reader():
    from mi_lib.data.sevenscenes import SevenScenesDataset
    root = sample_dir("7scenes_redkitchen")
    ds = SevenScenesDataset(root, height=480, width=640, frame_ids=(0, 1))
    seq = ds.sequences[0]
    d = np.stack([seq.depth_reader(f) for f in seq.depth])
    v = d[d > 0]
    assert np.allclose((v.min(), v.max(), np.median(v)), (0.94, 3.01, 2.00), atol=0.01)  # README; mm -> m
    raw = np.stack([cv2.imread(f, cv2.IMREAD_UNCHANGED) for f in seq.depth])
    assert (raw == 65535).sum() == 38 and not d[raw == 65535].any()  # 7-Scenes holes marked invalid
    warped, unwarped, wrong = sequence_check(ds)
    assert warped < 0.6 * unwarped and warped < 0.6 * wrong  # README: 9.07 vs 23.78 (wrong 28.31)
    assert warped < 1.4 * 9.07


def test_nyu_slambook_dining_warp():
    root = sample_dir("nyu_raw_slambook2_dining")
    K = io.read_matrix_txt(os.path.join(root, "intrinsics.txt"))
    pv = np.loadtxt(os.path.join(root, "pose.txt"))
    P = quaternion.pose_matrix(pv[:, :3], pv[:, 3:], "xyzw")  # camera-to-world, quaternion x y z w
    rows = []
    for a, b in ((1, 2), (3, 4), (4, 5), (1, 4), (2, 5)):
        depth = io.read_netpbm(os.path.join(root, "depth", f"{a}.pgm")).astype(np.float32) / 1000.0  # big-endian mm
        frames = {0: io.read_rgb(os.path.join(root, "color", f"{a}.png")),
                  1: io.read_rgb(os.path.join(root, "color", f"{b}.png"))}
        s = make_sample(frames, K, 480, 640, 1, depth_gt=depth, poses_c2w={0: P[a - 1], 1: P[b - 1]})
        args = (s[("color", 0, 0)], s[("color", 1, 0)], s["depth_gt"])
        ok, unwarped = photometric(*args, s[("T_gt", 1)], K)
        wrong, _ = photometric(*args, P[b - 1] @ np.linalg.inv(P[a - 1]), K)
        rows.append((ok, unwarped, wrong))
    warped, unwarped, wrong = np.mean(rows, axis=0)
    assert 0.7 < depth[depth > 0].min() and depth.max() < 10.0
    assert warped < 0.6 * unwarped and warped < 0.6 * wrong  # README: 16.86 vs 36.71 (wrong 42.87)
    assert warped < 1.4 * 16.86


def test_open3d_single_frame_decoders():
    root = sample_dir("open3d_single_frames")

    def stats(d):
        v = d[d > 0]
        return v.min(), v.max(), np.median(v)

    nyu_raw = nyu.read_raw_depth(os.path.join(root, "NYU_depth.pgm"))  # little-endian bytes under a 16-bit header
    assert nyu_raw.max() <= 2047
    assert np.allclose(stats(nyu.raw_depth_to_metres(nyu_raw)), (1.39, 6.69, 3.27), atol=0.01)
    assert np.allclose(stats(io.read_depth_png(os.path.join(root, "TUM_depth.png"), 5000.0)), (1.46, 9.33, 2.42),
                       atol=0.01)
    assert np.allclose(stats(io.read_sun_depth(os.path.join(root, "SUN_depth.png"))), (1.06, 9.87, 2.72), atol=0.01)
    for f in ("NYU_color.ppm", "TUM_color.png", "SUN_color.jpg"):
        assert io.read_rgb(os.path.join(root, f)).shape == (480, 640, 3)


def test_euroc_v1_01_micro_loader():
    from mi_lib.data.euroc import EurocDataset, read_sensor_yaml
    root = sample_dir("euroc_v1_01_micro")
    calib = read_sensor_yaml(os.path.join(root, "mav0", "cam0", "sensor.yaml"))
    assert calib["size"] == (752, 480) and np.allclose(calib["K"][0], [458.654, 0, 367.215])
    ds = EurocDataset(root, split="train", height=256, width=512)
    seq = ds.sequences[0]
    assert len(seq) == 5 and len(ds) == 3
    R = seq.poses[0][:3, :3]
    assert R[:, 1] @ np.array([0, 0, -1.0]) > 0.9  # camera y ("down") along world -z (z-up Vicon world)
    pitch = np.degrees(np.arcsin(-R[2, 2]))
    assert 15 < pitch < 30  # README: optical axis pitched about 22 degrees down
    assert np.linalg.norm(seq.poses[-1][:3, 3] - seq.poses[0][:3, 3]) < 2e-3  # standing on the ground (body < 1 mm)
    s = ds[0]
    img = s[("color", 0, 0)]
    assert img.shape == (3, 256, 512) and torch.equal(img[0], img[1])  # grey replicated
    assert np.allclose(s[("T_gt", 1)].numpy(), np.eye(4), atol=2e-3)

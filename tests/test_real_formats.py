"""Real-dataset formats (Sec. 4): fixtures written in each official layout, run through preparation and loading.

Known answers: units (Kinect disparity, mm, /5000), h5py axis order of the NYU .mat, intrinsics after undistortion,
crop and resize (a projected point lands where K says), EuRoC poses (T_WC = T_WB @ T_BS with slerp/lerp), the
z-buffered GT-depth projection of known points, TUM association, and clear errors for bad input.
"""
from __future__ import annotations

import importlib.util
import os
import sys
import zipfile

import cv2
import numpy as np
import pytest

from mi_lib.data import euroc, io, nyu, tum
from mi_lib.data import quaternion
from mi_lib.data.folder import FolderDataset
from mi_lib.data.registry import get_dataset

SCRIPTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data_scripts")


def load_script(name):
    sys.path.insert(0, SCRIPTS)
    spec = importlib.util.spec_from_file_location(f"_ds_{name}", os.path.join(SCRIPTS, f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def blob(h, w, u, v, sigma=1.5):
    """(h, w) uint8 image with a Gaussian dot centred at pixel (u, v) (u = column)."""
    yy, xx = np.mgrid[0:h, 0:w]
    return np.clip(255 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma ** 2)), 0, 255).astype(np.uint8)


def centroid(img):
    img = img.astype(np.float64)
    img = np.where(img > 0.2 * img.max(), img, 0)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    return (xx * img).sum() / img.sum(), (yy * img).sum() / img.sum()


def no_temp_files(folder):
    return not [f for _, _, fs in os.walk(folder) for f in fs if ".tmp" in f or f.endswith(".part")]


# ------------------------------------------------------------------------------------------------------ NYUv2
def write_ppm(path, rgb):
    with open(path, "wb") as fh:
        fh.write(b"P6 %d %d 255\n" % (rgb.shape[1], rgb.shape[0]) + rgb.tobytes())


def write_raw_pgm(path, raw):
    """As the official raw dump: big-endian PGM header, little-endian samples."""
    with open(path, "wb") as fh:
        fh.write(b"P5 %d %d 65535\n" % (raw.shape[1], raw.shape[0]) + raw.astype("<u2").tobytes())


def write_labeled_mat(path, images, depths, scenes):
    """HDF5 .mat as MATLAB v7.3 stores it (h5py sees images (N,3,W,H), depths (N,W,H), scenes = cell of refs)."""
    import h5py
    with h5py.File(path, "w") as f:
        f["images"] = images.transpose(0, 3, 2, 1)  # (N, H, W, 3) -> (N, 3, W, H)
        f["depths"] = depths.transpose(0, 2, 1)
        refs = f.create_group("#refs#")
        r = [refs.create_dataset(f"s{i}", data=np.array([ord(c) for c in s], np.uint16)[:, None]).ref
             for i, s in enumerate(scenes)]
        f.create_dataset("scenes", data=np.array(r, dtype=h5py.ref_dtype)[None, :])


@pytest.fixture
def nyu_root(tmp_path):
    import scipy.io
    root = tmp_path / "nyu"
    root.mkdir()
    H, W = 480, 640
    yy, xx = np.mgrid[0:H, 0:W]
    images = np.stack([np.stack([xx % 256, yy % 256, np.full_like(xx, 40 * i)], -1) for i in range(3)]).astype(np.uint8)
    depths = np.stack([1.0 + i + 0.001 * xx + 0.0001 * yy for i in range(3)]).astype(np.float32)
    write_labeled_mat(root / "nyu_depth_v2_labeled.mat", images, depths, ["bedroom_0002", "kitchen_0001", "office_0003"])
    scipy.io.savemat(root / "splits.mat", {"trainNdxs": np.array([[1]]), "testNdxs": np.array([[2], [3]])})
    return root, images, depths


def test_nyu_labeled_axis_order_and_split(nyu_root):
    root, images, depths = nyu_root
    mat = nyu.LabeledMat(root / "nyu_depth_v2_labeled.mat")
    assert mat.image(1).shape == (480, 640, 3) and np.array_equal(mat.image(1), images[1])
    assert np.array_equal(mat.depth(2), depths[2]) and mat.scenes()[1] == "kitchen_0001"
    assert nyu.read_split_indices(root / "splits.mat").tolist() == [1, 2]  # 1-based -> 0-based
    ds = get_dataset("nyu", root=str(root), split="test", height=480, width=640, input_crop=nyu.FULL_FRAME)
    assert len(ds) == 2
    s = ds[1]  # labelled image 3 (index 2)
    assert s["depth_gt_full"].shape == (1, 480, 640)
    assert s["depth_gt_full"][0, 10, 20].item() == pytest.approx(3.0 + 0.02 + 0.001)  # metres, (H, W) order
    assert s[("color", 0, 0)][0, 5, 100].item() == pytest.approx(100 / 255, abs=1e-6)  # red varies along x
    assert np.allclose(s[("K", 0)][:3, :3].numpy(), nyu.RGB_K, atol=1e-3)
    small = get_dataset("nyu", root=str(root), split="test", height=256, width=320)[0]  # default: training crop
    assert small["depth_gt"].shape == (1, 256, 320) and small["depth_gt_full"].shape == (1, 448, 608)


def test_nyu_raw_decoding():
    raw = np.array([[700, 2047], [0, 1000]], np.uint16)
    m = nyu.raw_depth_to_metres(raw)
    assert m[0, 0] == pytest.approx(351.3 / (1092.5 - 700)) and m[0, 1] == 0
    assert m[1, 1] == pytest.approx(351.3 / 92.5, rel=1e-6)
    assert nyu.parse_frame_name("r-1294439283.377657-2145571312.ppm") == ("r", 1294439283.377657)


def make_raw_scene(folder, times_rgb, times_depth, dot=None):
    folder.mkdir(parents=True)
    names = []
    for k, t in enumerate(times_rgb):
        img = np.zeros((480, 640, 3), np.uint8)
        img[..., 1] = k  # frame number in green
        if dot is not None:
            img[..., 0] = blob(480, 640, *dot, sigma=2.0)
        n = f"r-{t:.6f}-{1000 + k}.ppm"
        write_ppm(folder / n, img)
        names.append(n)
    for k, t in enumerate(times_depth):
        n = f"d-{t:.6f}-{2000 + k}.pgm"
        write_raw_pgm(folder / n, np.full((480, 640), 700 + k, np.uint16))
        names.append(n)
    (folder / "INDEX.txt").write_text("\n".join(sorted(names)) + "\n")


def test_nyu_raw_scene_prepare_and_load(nyu_root):
    root, _, _ = nyu_root
    X = np.array([0.5, -0.3, 2.0])  # a point in the RGB camera: ideal pixel K X / z
    u_dist, v_dist = cv2.projectPoints(X[None], np.zeros(3), np.zeros(3), nyu.RGB_K, nyu.RGB_DIST)[0].reshape(2)
    t_rgb = [10.00, 10.05, 10.10, 10.15, 10.20]
    t_dep = [10.01, 10.06, 10.09, 10.16, 10.19]
    make_raw_scene(root / "raw" / "bedroom_0002a", t_rgb, t_dep, dot=(u_dist, v_dist))
    make_raw_scene(root / "raw" / "kitchen_0001", t_rgb[:2], t_dep[:2])  # a test scene: excluded
    frames = nyu.list_scene_frames(root / "raw" / "bedroom_0002a")
    assert [os.path.basename(f["rgb"])[:12] for f in frames] == ["r-10.000000-", "r-10.050000-", "r-10.100000-",
                                                                  "r-10.150000-", "r-10.200000-"]
    raw = nyu.read_raw_depth(frames[2]["depth"])
    assert raw.dtype == np.uint16 and raw[0, 0] == 702  # little-endian despite the big-endian header
    prep = load_script("prepare_nyu")
    assert prep.main(["--root", str(root), "--every", "2", "--no-progress"]) == 0
    out = root / "train" / "bedroom_0002a"
    assert not (root / "train" / "kitchen_0001").exists()
    assert (out / "frames.txt").read_text().split() == ["000000.png", "000001.png", "000002.png"]
    K = io.read_matrix_txt(out / "K.txt")
    assert K[0, 2] == pytest.approx(nyu.RGB_K[0, 2] - 16) and K[1, 1] == pytest.approx(nyu.RGB_K[1, 1])
    img = io.read_rgb(out / "000001.png")
    assert img.shape == (448, 608, 3) and int(np.median(img[..., 1])) == 2  # 10x -> every 2nd synced frame
    u, v = centroid(img[..., 0])
    ideal = K @ X / X[2]
    assert abs(u - ideal[0]) < 0.35 and abs(v - ideal[1]) < 0.35  # undistorted + crop-shifted principal point
    mtime = os.path.getmtime(out / "000001.png")
    assert prep.main(["--root", str(root), "--every", "2", "--no-progress"]) == 0  # re-run resumes: no rewrite
    assert os.path.getmtime(out / "000001.png") == mtime and no_temp_files(root)
    ds = get_dataset("nyu", root=str(root), split="train", height=256, width=320, frame_ids=(0, -1, 1))
    s = ds[0]
    assert len(ds) == 1 and s[("color", 1, 0)].shape == (3, 256, 320) and "depth_gt" not in s
    assert s[("K", 0)][0, 0].item() == pytest.approx(K[0, 0] * 320 / 608, rel=1e-5)
    assert s[("K", 0)][1, 2].item() == pytest.approx(K[1, 2] * 256 / 448, rel=1e-5)


def test_nyu_bad_inputs(nyu_root, tmp_path):
    root, _, _ = nyu_root
    make_raw_scene(root / "raw" / "bedroom_0002a", [1.0, 1.1], [1.01, 1.09])
    bad = sorted((root / "raw" / "bedroom_0002a").glob("r-*.ppm"))[1]
    bad.write_bytes(b"P6 640 480 255\n" + b"\0" * 100)  # truncated frame
    prep = load_script("prepare_nyu")
    with pytest.raises(ValueError, match="truncated image data"):
        prep.main(["--root", str(root), "--every", "1", "--no-progress"])
    out = root / "train" / "bedroom_0002a"
    assert not (out / "frames.txt").exists() and no_temp_files(root)  # scene not marked complete
    os.remove(sorted((root / "raw" / "bedroom_0002a").glob("d-*.pgm"))[0])
    with pytest.raises(FileNotFoundError, match="listed frame file"):  # partial extraction
        nyu.list_scene_frames(root / "raw" / "bedroom_0002a")
    pgm8 = tmp_path / "d-1.0-1.pgm"
    pgm8.write_bytes(b"P5 4 2 255\n" + bytes(8))
    with pytest.raises(ValueError, match="16-bit"):
        nyu.read_raw_depth(pgm8)
    (tmp_path / "bad.mat").write_bytes(b"MATLAB 5.0 MAT-file, not hdf5")
    with pytest.raises(ValueError, match="not an HDF5"):
        nyu.LabeledMat(tmp_path / "bad.mat")
    with pytest.raises(ValueError, match="unknown NYU raw scene"):
        prep.main(["--root", str(root), "--scenes", "nowhere_0001", "--no-progress"])


# ------------------------------------------------------------------------------------------------------ EuRoC
SENSOR_YAML = """%YAML:1.0
sensor_type: camera
comment: fixture cam0
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [192, 128]
camera_model: pinhole
intrinsics: [120.0, 119.0, 95.5, 63.0]
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def body_pose(t):
    """Known GT motion: 0.5 m/s along x, yaw 0.2 rad/s about world z, from p0 with a fixed start attitude."""
    yaw = 0.2 * t
    qz = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])  # w x y z
    return np.array([1.0 + 0.5 * t, 2.0, 1.0]), qz


def make_mav0(seq_dir, n=4, dot_world=None):
    mav0 = seq_dir / "mav0"
    (mav0 / "cam0" / "data").mkdir(parents=True)
    (mav0 / "state_groundtruth_estimate0").mkdir()
    (mav0 / "cam0" / "sensor.yaml").write_text(SENSOR_YAML)
    t0 = 1403715274000000000
    stamps = [t0 + 50_000_000 * k + 12345 for k in range(n)]
    calib = euroc.read_sensor_yaml(mav0 / "cam0" / "sensor.yaml")
    rows = ["#timestamp [ns],filename"]
    for k, t in enumerate(stamps):
        img = np.full((128, 192), 30 + k, np.uint8)
        cv2.imwrite(str(mav0 / "cam0" / "data" / f"{t}.png"), img)
        rows.append(f"{t},{t}.png")
    (mav0 / "cam0" / "data.csv").write_text("\n".join(rows) + "\n")
    gt = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v..."]
    for k in range(-2, 5 * n):  # 100 Hz GT covering the images
        t = t0 + 10_000_000 * k
        p, q = body_pose((t - t0) * 1e-9)
        gt.append(f"{t}," + ",".join(f"{v:.12f}" for v in (*p, *q)) + ",0,0,0,0,0,0,0,0,0")
    (mav0 / "state_groundtruth_estimate0" / "data.csv").write_text("\n".join(gt) + "\n")
    return mav0, stamps, calib, t0


def write_ply(path, pts):
    from plyfile import PlyData, PlyElement
    v = np.array([tuple(p) for p in pts], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    PlyData([PlyElement.describe(v, "vertex")]).write(str(path))


def test_euroc_poses_rectification_and_resize(tmp_path):
    mav0, stamps, calib, t0 = make_mav0(tmp_path / "V1_01_easy")
    assert calib["size"] == (192, 128) and calib["K"][0, 0] == 120.0
    assert calib["T_BS"][0, 3] == pytest.approx(-0.0216401454975)  # camera-to-body, from the %YAML:1.0 file
    seq = euroc.load_sequence(tmp_path / "V1_01_easy")
    t = (stamps[2] - t0) * 1e-9
    p, q = body_pose(t)
    T_WB = quaternion.pose_matrix(p, q, "wxyz")[0]
    assert np.allclose(seq.poses[2], T_WB @ calib["T_BS"], atol=1e-9)  # T_WC = T_WB @ T_BS, interpolated
    K_new, _ = cv2.getOptimalNewCameraMatrix(calib["K"], calib["dist"], (192, 128), 0.0, (192, 128))
    assert np.allclose(seq.K, K_new)
    # a dot at the distorted projection of a camera point lands at the rectified-K projection after rectification
    X = np.array([0.3, 0.2, 2.0])
    ud = cv2.projectPoints(X[None], np.zeros(3), np.zeros(3), calib["K"], calib["dist"])[0].reshape(2)
    cv2.imwrite(str(mav0 / "cam0" / "data" / f"{stamps[1]}.png"), blob(128, 192, *ud, sigma=1.5))
    ds = euroc.EurocDataset(tmp_path, split="train", sequences=["V1_01"], height=128, width=192)
    s = ds[0]  # target = frame 1
    img = s[("color", 0, 0)].numpy()
    assert np.allclose(img[0], img[1]) and np.allclose(img[1], img[2])  # grey replicated to 3 channels
    u, v = centroid(img[0])
    ideal = K_new @ X / X[2]
    assert abs(u - ideal[0]) < 0.3 and abs(v - ideal[1]) < 0.3
    T_gt = np.linalg.inv(seq.poses[0]) @ seq.poses[1]
    assert np.allclose(s[("T_gt", -1)].numpy(), T_gt, atol=1e-5)
    small = euroc.EurocDataset(tmp_path / "V1_01_easy", split="train", height=64, width=128)[0]
    assert small[("K", 0)][0, 0].item() == pytest.approx(K_new[0, 0] * 128 / 192, rel=1e-5)
    assert small[("K", 1)][1, 2].item() == pytest.approx(K_new[1, 2] * 64 / 128 / 2, rel=1e-5)


def test_euroc_gt_depth_projection(tmp_path):
    mav0, stamps, calib, t0 = make_mav0(tmp_path / "V2_01_easy", n=2)
    seq = euroc.load_sequence(tmp_path / "V2_01_easy")
    T_WC = seq.poses[0]
    Xc = np.array([[0.1, -0.05, 2.0], [0.1 * 1.5, -0.05 * 1.5, 3.0], [-0.4, 0.2, 1.5]])  # 2nd hidden behind 1st
    Xw = Xc @ T_WC[:3, :3].T + T_WC[:3, 3]
    d = euroc.render_depth(Xw, T_WC, seq.K, (192, 128), window=1)
    uv = (seq.K @ Xc[0]) / 2.0
    assert d[int(round(uv[1])), int(round(uv[0]))] == pytest.approx(2.0, abs=1e-5)  # z-buffer keeps the nearest
    uv3 = (seq.K @ Xc[2]) / 1.5
    assert d[int(round(uv3[1])), int(round(uv3[0]))] == pytest.approx(1.5, abs=1e-5) and (d > 0).sum() == 2
    (mav0 / "pointcloud0").mkdir()
    write_ply(mav0 / "pointcloud0" / "data.ply", Xw)
    prep = load_script("prepare_euroc")
    assert prep.main(["--root", str(tmp_path), "--sequences", "V2_01", "--no-progress"]) == 0
    assert no_temp_files(tmp_path)
    ds = get_dataset("euroc", root=str(tmp_path), split="test", height=128, width=192)
    s = ds[0]
    full = s["depth_gt_full"][0].numpy()
    assert full[int(round(uv[1])), int(round(uv[0]))] == pytest.approx(2.0, abs=1e-3)  # mm PNG round trip
    traj = np.loadtxt(tmp_path / "V2_01_easy" / "poses_T_WC.txt")
    assert np.allclose(traj[0, 1:4], T_WC[:3, 3], atol=1e-8)
    assert np.allclose(quaternion.quat_to_matrix(traj[0, 4:]), T_WC[:3, :3], atol=1e-7)


def test_euroc_bad_inputs(tmp_path):
    with pytest.raises(FileNotFoundError, match="mav0"):
        euroc.EurocDataset(tmp_path, split="train", sequences=["V1_01"])
    with pytest.raises(ValueError, match="unknown EuRoC sequence"):
        euroc.resolve_sequence(tmp_path, "V9_09")
    mav0, stamps, _, _ = make_mav0(tmp_path / "V1_01_easy")
    (mav0 / "cam0" / "sensor.yaml").write_text("%YAML:1.0\nsensor_type: camera\n")
    with pytest.raises(ValueError, match="sensor.yaml"):
        euroc.load_sequence(tmp_path / "V1_01_easy")
    (mav0 / "cam0" / "sensor.yaml").write_text(SENSOR_YAML)
    cv2.imwrite(str(mav0 / "cam0" / "data" / f"{stamps[0]}.png"), np.zeros((480, 752), np.uint8))
    with pytest.raises(ValueError, match="image is 752x480, expected 192x128"):  # calibration of another camera
        euroc.load_sequence(tmp_path / "V1_01_easy")
    os.remove(mav0 / "cam0" / "data" / f"{stamps[0]}.png")
    with pytest.raises(FileNotFoundError, match="listed image"):
        euroc.load_sequence(tmp_path / "V1_01_easy")


# ------------------------------------------------------------------------------------------------------ TUM
def make_tum(seq, depth_value=5000, depth_dtype=np.uint16):
    (seq / "rgb").mkdir(parents=True)
    (seq / "depth").mkdir()
    t_rgb = [100.000, 100.033, 100.066, 100.100, 100.133]
    t_dep = [100.005, 100.030, 100.045, 100.101, 100.180]  # 100.045 is 0.021 s from 100.066: no match
    for t in t_rgb:
        cv2.imwrite(str(seq / "rgb" / f"{t:.6f}.png"), np.full((480, 640, 3), int(t * 1000) % 200, np.uint8))
    for t in t_dep:
        cv2.imwrite(str(seq / "depth" / f"{t:.6f}.png"), np.full((480, 640), depth_value, depth_dtype))
    hdr = "# header\n# file: 'fixture.bag'\n# timestamp filename\n"
    (seq / "rgb.txt").write_text(hdr + "".join(f"{t:.6f} rgb/{t:.6f}.png\n" for t in t_rgb))
    (seq / "depth.txt").write_text(hdr + "".join(f"{t:.6f} depth/{t:.6f}.png\n" for t in t_dep))
    gt = "".join(f"{t:.4f} {0.1 * (t - 100):.6f} 0 1.5 0 0 {np.sin(0.05 * (t - 100)):.9f} "
                 f"{np.cos(0.05 * (t - 100)):.9f}\n" for t in np.arange(99.9, 100.3, 0.01))
    (seq / "groundtruth.txt").write_text("# ground truth\n# timestamp tx ty tz qx qy qz qw\n" + gt)


def test_tum_association_depth_and_pose(tmp_path):
    seq = tmp_path / "rgbd_dataset_freiburg1_fixture"
    make_tum(seq)
    rgb = tum.read_file_list(seq / "rgb.txt")
    dep = tum.read_file_list(seq / "depth.txt")
    assert tum.associate(rgb, dep) == [(100.0, 100.005), (100.033, 100.03), (100.1, 100.101)]
    # 100.066 and 100.133 have no unused depth frame within 0.02 s
    s = tum.load_sequence(seq)
    assert len(s) == 3 and np.allclose(s.K, [[525, 0, 319.5], [0, 525, 239.5], [0, 0, 1]])
    assert np.allclose(s.poses[1][:3, 3], [0.1 * 0.033, 0, 1.5], atol=1e-6)  # interpolated at the RGB time
    yaw = 2 * 0.05 * 0.033
    assert np.allclose(s.poses[1][:3, :3], [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]],
                       atol=1e-6)
    assert np.allclose(tum.load_sequence(seq, intrinsics="calibrated").K[0], [517.3, 0, 318.6])
    ds = get_dataset("tum", root=str(tmp_path), split="train", height=32, width=64, frame_ids=(0, 1))
    x = ds[0]
    assert float(x["depth_gt"].max()) == pytest.approx(1.0)  # 5000 / 5000 m
    prep = load_script("prepare_tum")
    prep.write_associations(str(seq))
    rows = [ln.split() for ln in (seq / "associations.txt").read_text().splitlines() if not ln.startswith("#")]
    assert [r[0] for r in rows] == ["100.000000", "100.033000", "100.100000"] and rows[1][3] == "depth/100.030000.png"


def test_tum_wrong_bit_depth(tmp_path):
    seq = tmp_path / "rgbd_dataset_freiburg1_fixture"
    make_tum(seq, depth_value=50, depth_dtype=np.uint8)
    ds = get_dataset("tum", root=str(seq), split="train", height=32, width=64, frame_ids=(0,))
    with pytest.raises(ValueError, match=r"depth/100\.005000\.png: expected a 16-bit"):
        ds[0]
    with pytest.raises(ValueError, match="does not match 640x480"):  # K of a 64x48 camera
        tum.load_sequence(seq, intrinsics=(50, 50, 31.5, 23.5))


# ------------------------------------------------------------------------------------------------------ 7-Scenes
def test_7scenes_prepare_split_lists(tmp_path):
    root = tmp_path / "7scenes"
    scene = root / "chess"
    scene.mkdir(parents=True)
    for seq, n in (("seq-01", 3), ("seq-02", 11)):
        with zipfile.ZipFile(scene / f"{seq}.zip", "w") as z:
            for i in range(n):
                _, png = cv2.imencode(".png", np.full((24, 32, 3), i, np.uint8))
                _, dpng = cv2.imencode(".png", np.full((24, 32), 1500, np.uint16))
                z.writestr(f"{seq}/frame-{i:06d}.color.png", png.tobytes())
                z.writestr(f"{seq}/frame-{i:06d}.depth.png", dpng.tobytes())
                z.writestr(f"{seq}/frame-{i:06d}.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    (scene / "TrainSplit.txt").write_text("sequence1\n")
    (scene / "TestSplit.txt").write_text("sequence2\n\n")
    prep = load_script("prepare_7scenes")
    assert prep.main(["--root", str(root), "--scenes", "chess", "--test-every", "5", "--no-progress"]) == 0
    assert (scene / "train_files.txt").read_text().split("\n")[:3] == ["seq-01 000000", "seq-01 000001",
                                                                        "seq-01 000002"]
    assert (scene / "test_files.txt").read_text() == "seq-02 000000\nseq-02 000005\nseq-02 000010\n"
    assert (root / "test_files.txt").read_text().startswith("chess seq-02 000000\n") and no_temp_files(root)
    (scene / "camera-intrinsics.txt").write_text("30 0 15.5\n0 30 11.5\n0 0 1\n")  # fixture images are 32x24
    ds = get_dataset("7scenes", root=str(root), split="test", height=32, width=32, test_every=5)
    assert [ds[i]["scene"] for i in range(len(ds))] == ["chess/seq-02"] * 3
    s = ds[1]
    assert s[("color", 0, 0)][0, 0, 0].item() == pytest.approx(5 / 255, abs=1e-6)  # frame 5
    assert float(s["depth_gt_full"].max()) == pytest.approx(1.5) and s["depth_gt_full"].shape == (1, 24, 32)
    train = get_dataset("7scenes", root=str(root), split="train", height=32, width=32, frame_ids=(0, -1, 1))
    assert len(train) == 1 and ("T_gt", 1) in train[0]
    with pytest.raises(ValueError, match="unknown 7-Scenes scene"):
        prep.main(["--root", str(root), "--scenes", "garage"])
    with pytest.raises(ValueError, match="unknown 7-Scenes scene"):
        get_dataset("7scenes", root=str(root), split="test", scenes=["garage"])
    (scene / "TestSplit.txt").write_text("seq two\n")
    with pytest.raises(ValueError, match="sequenceN"):
        prep.main(["--root", str(root), "--scenes", "chess"])


# ------------------------------------------------------------------------------------------------------ folder
def test_folder_images_and_video(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in (1, 2, 10):  # natural order: 1, 2, 10
        cv2.imwrite(str(frames / f"img{i}.png"), np.full((96, 128, 3), i * 20, np.uint8))
    (tmp_path / "K.txt").write_text("100 0 63.5\n0 100 47.5\n0 0 1\n")
    ds = FolderDataset(frames, tmp_path / "K.txt", height=64, width=128)
    s = ds[0]
    assert len(ds) == 1 and s[("color", -1, 0)][0, 0, 0].item() == pytest.approx(20 / 255, abs=1e-6)
    assert s[("color", 1, 0)][0, 0, 0].item() == pytest.approx(200 / 255, abs=1e-6)
    assert s[("K", 0)][1, 1].item() == pytest.approx(100 * 64 / 96) and "depth_gt" not in s
    ds2 = get_dataset("folder", root=str(frames), intrinsics="200,200,127,95", intrinsics_size=(256, 192),
                      height=64, width=128)
    assert ds2[0][("K", 0)][0, 0].item() == pytest.approx(100.0)  # calibrated at 2x: rescaled
    with pytest.raises(ValueError, match="does not match 128x96"):
        FolderDataset(frames, (500, 500, 320, 240), height=64, width=128)  # intrinsics of 640x480 frames
    video = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (128, 96))
    for i in range(6):
        w.write(np.full((96, 128, 3), 40 * i, np.uint8))
    w.release()
    dv = FolderDataset(video, "100,100,63.5,47.5", height=64, width=128, stride=2)
    assert len(dv) == 1 and dv[0][("color", 1, 0)].mean().item() == pytest.approx(160 / 255, abs=0.03)
    with pytest.raises(FileNotFoundError):
        FolderDataset(tmp_path / "missing.mp4", "1,1,1,1")


# ------------------------------------------------------------------------------------------------------ decoders
def test_decoders_and_poses(tmp_path):
    ppm = tmp_path / "a.ppm"
    ppm.write_bytes(b"P6\n# comment\n2 1\n255\n" + bytes([1, 2, 3, 4, 5, 6]))
    assert io.read_rgb(ppm).tolist() == [[[1, 2, 3], [4, 5, 6]]]
    pgm = tmp_path / "b.pgm"
    pgm.write_bytes(b"P5 2 1 65535\n" + np.array([1, 258], ">u2").tobytes())
    assert io.read_netpbm(pgm).tolist() == [[1, 258]]
    (tmp_path / "c.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(ValueError, match="c.png: cannot decode"):
        io.read_rgb(tmp_path / "c.png")
    with pytest.raises(FileNotFoundError, match="nothere.png"):
        io.read_depth_png(tmp_path / "nothere.png", 1000)
    R = quaternion.quat_to_matrix([0, 0, np.sin(0.25), np.cos(0.25)])  # 0.5 rad about z
    assert np.allclose(R, [[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0], [0, 0, 1]])
    T, valid = quaternion.interpolate_poses([0.5, 2.0], [0.0, 1.0], [[0, 0, 0], [2, 0, 0]],
                                    [[0, 0, 0, 1], [0, 0, np.sin(0.5), np.cos(0.5)]])
    assert valid.tolist() == [True, False] and np.allclose(T[0][:3, 3], [1, 0, 0])
    assert np.allclose(T[0][:3, :3], quaternion.quat_to_matrix([0, 0, np.sin(0.25), np.cos(0.25)]))  # slerp half-way


# ------------------------------------------------------------------------------------------------------ downloader
@pytest.fixture
def http_server(tmp_path):
    """Loopback HTTP server with Range support serving tmp_path/srv."""
    import http.server
    import threading
    srv_dir = tmp_path / "srv"
    srv_dir.mkdir()

    class H(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            path = srv_dir / self.path.lstrip("/")
            if not path.is_file():
                self.send_error(404)
                return
            data = path.read_bytes()
            rng = self.headers.get("Range")
            if rng and not self.server.ignore_range:
                start = int(rng.split("=")[1].split("-")[0])
                self.send_response(206)
                self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                data = data[start:]
            else:
                self.send_response(200)
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), H)
    httpd.ignore_range = False
    th = threading.Thread(target=httpd.serve_forever, daemon=True)
    th.start()
    yield httpd, srv_dir, f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def test_download_resume_checksum_extract(http_server, tmp_path):
    import hashlib
    dl = load_script("download")
    httpd, srv, url = http_server
    payload = os.urandom(300_000)
    with zipfile.ZipFile(srv / "a.zip", "w") as z:
        z.writestr("mav0/x.bin", payload)
    data = (srv / "a.zip").read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    dest = tmp_path / "dl" / "a.zip"
    dest.parent.mkdir()
    (tmp_path / "dl" / "a.zip.part").write_bytes(data[:1000])  # an interrupted earlier run
    dl.download(f"{url}/a.zip", dest, sha256=sha, progress=False)
    assert dest.read_bytes() == data and not (tmp_path / "dl" / "a.zip.part").exists()
    httpd.ignore_range = True  # a server without Range support restarts the file
    (tmp_path / "dl" / "b.zip.part").write_bytes(b"junk")
    dl.download(f"{url}/a.zip", tmp_path / "dl" / "b.zip", md5=hashlib.md5(data).hexdigest(), progress=False)
    assert (tmp_path / "dl" / "b.zip").read_bytes() == data
    with pytest.raises(ValueError, match="sha256 mismatch"):
        dl.download(f"{url}/a.zip", tmp_path / "dl" / "c.zip", sha256="0" * 64, progress=False)
    assert not (tmp_path / "dl" / "c.zip").exists() and not (tmp_path / "dl" / "c.zip.part").exists()
    with pytest.raises(dl.UserError, match="HTTP 404"):
        dl.download(f"{url}/none.zip", tmp_path / "dl" / "d.zip", progress=False, retries=0)
    out = tmp_path / "out"
    dl.extract(dest, out)
    assert (out / "mav0" / "x.bin").read_bytes() == payload and no_temp_files(out)
    (tmp_path / "dl" / "e.zip.part").write_bytes(data[:500])
    with pytest.raises(FileNotFoundError, match="partial download"):
        dl.extract(tmp_path / "dl" / "e.zip", out)
    (tmp_path / "dl" / "f.zip").write_bytes(data[:-100])  # truncated archive
    with pytest.raises(ValueError, match="f.zip"):
        dl.extract(tmp_path / "dl" / "f.zip", tmp_path / "out2")
    assert not [p for p in (tmp_path / "out2").iterdir() if not p.name.startswith(".")] if (
        tmp_path / "out2").exists() else True


def test_script_user_error_is_one_line(tmp_path):
    import subprocess
    r = subprocess.run([sys.executable, os.path.join(SCRIPTS, "prepare_7scenes.py"), "--root", str(tmp_path),
                        "--scenes", "chess"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "chess" in r.stderr

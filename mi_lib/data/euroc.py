"""EuRoC MAV reader (Burri et al., IJRR 2016), the paper's Sec. 4.1 dataset.

Official layout per sequence (``MH_01_easy/mav0``): ``cam0/data.csv`` (``#timestamp [ns],filename``), ``cam0/data/*.png``
752x480 8-bit grey (replicated to 3 channels), ``cam0/sensor.yaml`` (``%YAML:1.0``; pinhole intrinsics fu fv cu cv,
radial-tangential distortion k1 k2 p1 p2, ``T_BS`` = camera-to-body T_BC), ``state_groundtruth_estimate0/data.csv``
(``t_ns, p_RS_R xyz, q_RS wxyz, ...``: body-to-world T_WB) and, in the Vicon rooms, ``pointcloud0/data.ply``.

Protocol (Sec. 4.1): train on MH_01, MH_02, MH_04, V1_01, V1_02; images rectified with sensor.yaml
(``cv2.getOptimalNewCameraMatrix`` with alpha = 0, ``cv2.initUndistortRectifyMap``; done on the fly, maps cached)
and resized to 512x256; depth test on V2_01 with GT depth from the Vicon scan (``data_scripts/prepare_euroc.py``,
:func:`render_depth`); odometry on V1_03 and V2_01. Camera pose: T_WC = T_WB @ T_BS(cam0), GT body pose interpolated
at each image timestamp (lerp position, slerp rotation).

Unlike Gordon et al. 2019 (GT depth in the distorted image at half resolution), GT depth here lives in the
*rectified* image at full resolution (752x480) with the rectified intrinsics, the frame the network sees.
"""
from __future__ import annotations

import csv
import functools
import os

import cv2
import numpy as np
import yaml

from mi_lib.data.quaternion import interpolate_poses
from mi_lib.data.io import read_depth_png, read_rgb, require_dir, require_file
from mi_lib.data.sequence import Sequence, SequenceDataset

__all__ = ["SEQUENCES", "SPLITS", "read_sensor_yaml", "read_cam_csv", "read_groundtruth_csv", "rectification",
           "camera_poses", "render_depth", "read_ply_points", "resolve_sequence", "load_sequence", "EurocDataset"]

SEQUENCES = ("MH_01_easy", "MH_02_easy", "MH_03_medium", "MH_04_difficult", "MH_05_difficult", "V1_01_easy",
             "V1_02_medium", "V1_03_difficult", "V2_01_easy", "V2_02_medium", "V2_03_difficult")
SPLITS = {"train": ("MH_01", "MH_02", "MH_04", "V1_01", "V1_02"), "test": ("V2_01",),
          "odometry": ("V1_03", "V2_01")}
DEPTH_GT_DIR = "depth_gt"  # <seq>/depth_gt/<t_ns>.png uint16 millimetres, rectified full resolution
DEPTH_GT_SCALE = 1000.0


def read_sensor_yaml(path) -> dict:
    """cam0 ``sensor.yaml`` -> {"K": (3, 3), "dist": (4,) k1 k2 p1 p2, "size": (W, H), "T_BS": (4, 4) camera-to-body}."""
    path = require_file(path, "EuRoC sensor.yaml")
    with open(path) as fh:
        text = fh.read()
    if text.startswith("%YAML"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        y = yaml.safe_load(text)
        fu, fv, cu, cv = (float(v) for v in y["intrinsics"])
        dist = np.array(y["distortion_coefficients"], dtype=np.float64)
        W, H = (int(v) for v in y["resolution"])
        T = np.array(y["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: not an EuRoC camera sensor.yaml (need intrinsics, distortion_coefficients, "
                         f"resolution, T_BS): {e}") from None
    if y.get("camera_model", "pinhole") != "pinhole" or y.get("distortion_model", "radial-tangential") not in (
            "radial-tangential", "radtan"):
        raise ValueError(f"{path}: expected camera_model pinhole with radial-tangential distortion, got "
                         f"{y.get('camera_model')} / {y.get('distortion_model')}")
    if dist.shape != (4,):
        raise ValueError(f"{path}: expected 4 distortion coefficients k1 k2 p1 p2, got {dist.size}")
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1]], dtype=np.float64)
    return {"K": K, "dist": dist, "size": (W, H), "T_BS": T}


def read_cam_csv(cam_dir):
    """``cam0/`` -> (t_ns (N,) int64, image paths (N,)). Checks every listed image exists."""
    cam_dir = require_dir(cam_dir, "EuRoC camera folder")
    path = require_file(os.path.join(cam_dir, "data.csv"), "EuRoC cam0/data.csv")
    ts, files = [], []
    with open(path, newline="") as fh:
        for n, row in enumerate(csv.reader(fh), 1):
            if not row or row[0].lstrip().startswith("#"):
                continue
            try:
                ts.append(int(row[0]))
                files.append(os.path.join(cam_dir, "data", row[1].strip()))
            except (ValueError, IndexError):
                raise ValueError(f"{path}:{n}: expected 'timestamp_ns,filename', got {','.join(row)[:60]!r}") from None
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        raise FileNotFoundError(f"{path}: {len(missing)} listed image(s) missing, first {missing[0]}")
    return np.array(ts, dtype=np.int64), files


def read_groundtruth_csv(path):
    """``state_groundtruth_estimate0/data.csv`` -> (t_ns (N,) int64, p (N, 3) metres, q_wxyz (N, 4))."""
    path = require_file(path, "EuRoC groundtruth data.csv")
    rows = []
    with open(path, newline="") as fh:
        for n, row in enumerate(csv.reader(fh), 1):
            if not row or row[0].lstrip().startswith("#"):
                continue
            if len(row) < 8:
                raise ValueError(f"{path}:{n}: expected >= 8 columns (t_ns, p xyz, q wxyz), got {len(row)}")
            rows.append((int(row[0]),) + tuple(float(v) for v in row[1:8]))
    if len(rows) < 2:
        raise ValueError(f"{path}: fewer than 2 groundtruth rows")
    rows.sort()
    t = np.array([r[0] for r in rows], dtype=np.int64)
    v = np.array([r[1:] for r in rows], dtype=np.float64)
    return t, v[:, :3], v[:, 3:]


def rectification(calib: dict, alpha: float = 0.0):
    """Rectifying maps for a radtan camera: (K_new (3, 3), map_x (H, W) float32, map_y (H, W) float32) at the native
    size. alpha = 0 keeps only valid pixels (no black border), as needed for photometric training."""
    W, H = calib["size"]
    K_new, _ = cv2.getOptimalNewCameraMatrix(calib["K"], calib["dist"], (W, H), alpha, (W, H))
    mx, my = cv2.initUndistortRectifyMap(calib["K"], calib["dist"], None, K_new, (W, H), cv2.CV_32FC1)
    return K_new.astype(np.float64), mx, my


def camera_poses(t_ns, gt_t_ns, p, q_wxyz, T_BS, T_BS_gt=None, max_gap_s: float = 0.1):
    """Camera-to-world poses at image times: T_WC = T_WS(t) @ inv(T_BS_gt) @ T_BS (T_BS_gt is the GT sensor's
    body transform, identity in EuRoC). Returns (T_WC (N, 4, 4), valid (N,) bool)."""
    t0 = gt_t_ns[0]
    T_WS, valid = interpolate_poses((np.asarray(t_ns) - t0) * 1e-9, (gt_t_ns - t0) * 1e-9, p, q_wxyz, "wxyz",
                                    max_gap=max_gap_s)
    T_SB = np.eye(4) if T_BS_gt is None else np.linalg.inv(T_BS_gt)
    return T_WS @ T_SB @ T_BS, valid


def read_ply_points(path) -> np.ndarray:
    """Vertices (P, 3) float64 of a PLY point cloud (``pointcloud0/data.ply``), read with plyfile."""
    from plyfile import PlyData
    path = require_file(path, "PLY point cloud")
    try:
        v = PlyData.read(path)["vertex"]
        return np.stack([np.asarray(v[k], dtype=np.float64) for k in ("x", "y", "z")], axis=1)
    except Exception as e:  # plyfile raises several types for malformed files
        raise ValueError(f"{path}: cannot read PLY vertices x, y, z ({type(e).__name__}: {e})") from None


def render_depth(points_w: np.ndarray, T_WC: np.ndarray, K: np.ndarray, size: tuple[int, int],
                 min_depth: float = 0.1, window: int = 5, rel_tol: float = 0.05) -> np.ndarray:
    """Project a world point cloud into a pinhole camera with a z-buffer -> (H, W) float32 z-depth metres, 0 = none.

    Each point lands on its nearest pixel centre (u = column index); the nearest point per pixel wins. Because a
    scan is sparse at the pixel level, background points show through gaps in foreground surfaces; a visibility
    filter drops pixels deeper than (1 + rel_tol) x the minimum depth in a ``window`` x ``window`` neighbourhood
    (window <= 1 disables it). points_w (P, 3) metres; T_WC (4, 4) camera-to-world; size = (W, H).
    """
    W, H = size
    T_CW = np.linalg.inv(T_WC)
    pc = points_w @ T_CW[:3, :3].T + T_CW[:3, 3]  # (P, 3) camera frame
    pc = pc[pc[:, 2] > min_depth]
    uv = pc @ np.asarray(K, dtype=np.float64).T  # (P, 3)
    u = np.rint(uv[:, 0] / uv[:, 2]).astype(np.int64)
    v = np.rint(uv[:, 1] / uv[:, 2]).astype(np.int64)
    z = pc[:, 2]
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    u, v, z = u[inside], v[inside], z[inside]
    order = np.argsort(-z, kind="stable")  # far first, so the nearest point is written last
    depth = np.zeros((H, W), dtype=np.float32)
    depth[v[order], u[order]] = z[order]
    if window > 1 and np.any(depth > 0):
        big = np.where(depth > 0, depth, np.inf).astype(np.float32)
        local_min = cv2.erode(big, np.ones((window, window), np.uint8), borderType=cv2.BORDER_REPLICATE)
        depth[depth > (1.0 + rel_tol) * local_min] = 0.0
    return depth


def resolve_sequence(root, name: str) -> str:
    """Sequence folder for "V2_01" or "V2_01_easy" under ``root`` (or ``root`` itself when it is one)."""
    root = require_dir(root, "EuRoC root")
    if os.path.isdir(os.path.join(root, "mav0")):
        return root
    full = [s for s in SEQUENCES if s == name or s.startswith(name + "_")]
    if not full:
        raise ValueError(f"unknown EuRoC sequence {name!r}; expected one of {', '.join(SEQUENCES)}")
    for cand in (full[0], name):
        if os.path.isdir(os.path.join(root, cand, "mav0")):
            return os.path.join(root, cand)
    raise FileNotFoundError(f"EuRoC sequence {full[0]} not found: expected {os.path.join(root, full[0], 'mav0')} "
                            f"(run data_scripts/prepare_euroc.py)")


def load_sequence(seq_dir, require_depth: bool = False, alpha: float = 0.0) -> Sequence:
    """One sequence folder (holding ``mav0/``) -> :class:`Sequence` with rectified K and T_WC per frame.

    Frames outside the GT time range are dropped. With ``require_depth`` only frames that have a prepared GT depth
    (``<seq>/depth_gt/<t_ns>.png``) are kept. ``extra`` holds timestamps, rectification maps and the calibration.
    """
    mav0 = require_dir(os.path.join(seq_dir, "mav0"), "EuRoC mav0 folder")
    calib = read_sensor_yaml(os.path.join(mav0, "cam0", "sensor.yaml"))
    t_ns, files = read_cam_csv(os.path.join(mav0, "cam0"))
    if not files:
        raise ValueError(f"{os.path.join(mav0, 'cam0', 'data.csv')}: no frames listed")
    read_rgb(files[0], size=calib["size"])  # sensor.yaml resolution must match the images
    gt_dir = os.path.join(mav0, "state_groundtruth_estimate0")
    gt_t, p, q = read_groundtruth_csv(os.path.join(gt_dir, "data.csv"))
    T_BS_gt = None
    if os.path.isfile(os.path.join(gt_dir, "sensor.yaml")):
        with open(os.path.join(gt_dir, "sensor.yaml")) as fh:
            y = yaml.safe_load(fh.read().replace("%YAML:1.0", "", 1)) or {}
        if "T_BS" in y:
            T_BS_gt = np.array(y["T_BS"]["data"], dtype=np.float64).reshape(4, 4)
    poses, valid = camera_poses(t_ns, gt_t, p, q, calib["T_BS"], T_BS_gt)
    depth = None
    if require_depth:
        ddir = os.path.join(seq_dir, DEPTH_GT_DIR)
        depth = [os.path.join(ddir, f"{t}.png") for t in t_ns]
        valid &= np.array([os.path.isfile(d) for d in depth])
        if not valid.any():
            raise FileNotFoundError(f"{ddir}: no GT depth for {seq_dir} (run data_scripts/prepare_euroc.py --depth)")
    keep = np.flatnonzero(valid)
    if len(keep) == 0:
        raise ValueError(f"{seq_dir}: no cam0 frame inside the groundtruth time range")
    K_new, mx, my = rectification(calib, alpha)
    return Sequence(name=os.path.basename(os.path.abspath(seq_dir)), rgb=[files[k] for k in keep], K=K_new,
                    poses=poses[keep], depth=None if depth is None else [depth[k] for k in keep],
                    depth_reader=functools.partial(read_depth_png, scale=DEPTH_GT_SCALE),
                    extra={"timestamps": t_ns[keep], "map_x": mx, "map_y": my, "calib": calib})


class EurocDataset(SequenceDataset):
    """EuRoC cam0 frames, rectified on the fly, in the common sample layout (("T_gt", f) from the Vicon GT).

    Args:
        root: folder holding the sequence folders (``MH_01_easy/mav0`` ...), or one sequence folder (then used alone).
        split: "train" (MH_01, MH_02, MH_04, V1_01, V1_02), "test" (V2_01 with prepared GT depth, frame_ids (0,)),
            "odometry" (V1_03, V2_01; consecutive pairs (0, 1)). ``sequences`` overrides the list.
        height, width: default 256x512 (Sec. 4.1). Other args: :class:`mi_lib.data.sequence.SequenceDataset`.
    """

    def __init__(self, root, split: str = "train", height: int = 256, width: int = 512, frame_ids=None,
                 sequences=None, **kw):
        if split not in SPLITS:
            raise ValueError(f"EuRoC split must be one of {sorted(SPLITS)}, got {split!r}")
        frame_ids = frame_ids or {"train": (0, -1, 1), "test": (0,), "odometry": (0, 1)}[split]
        if split == "test":
            kw.setdefault("full_res_gt", True)
        super().__init__(height, width, frame_ids, **kw)
        names = sequences or SPLITS[split]
        if isinstance(names, str):
            names = (names,)
        if os.path.isdir(os.path.join(root, "mav0")):  # root is one sequence folder
            names = (os.path.basename(os.path.abspath(root)),)
        self.sequences = [load_sequence(resolve_sequence(root, n), require_depth=split == "test" and self.with_depth)
                          for n in names]
        self._finalize(f"EuRoC {root} ({split})")

    def load_rgb(self, seq: Sequence, i: int) -> np.ndarray:
        W, H = seq.extra["calib"]["size"]
        img = read_rgb(seq.rgb[i], size=(W, H))
        return cv2.remap(img, seq.extra["map_x"], seq.extra["map_y"], cv2.INTER_LINEAR)

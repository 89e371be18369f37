"""TUM RGB-D benchmark reader (Sturm et al., IROS 2012): an extra indoor source beside the paper's Sec. 4 datasets.

Layout of one sequence folder (``rgbd_dataset_freiburgX_*``): ``rgb.txt`` and ``depth.txt`` (``timestamp filename``),
``groundtruth.txt`` (``timestamp tx ty tz qx qy qz qw``: the colour camera's optical centre in the mocap world,
i.e. camera-to-world T_w_c), ``rgb/*.png`` 640x480 8-bit colour, ``depth/*.png`` uint16 with metres = value / 5000
(0 = no measurement), registered to colour. RGB and depth are associated as TUM's ``associate.py`` does (greedy on
the smallest |dt|, one-to-one, |dt| < 0.02 s); the GT pose is interpolated at the RGB timestamp (lerp / slerp).
Intrinsics: the folder's ``intrinsics.txt``, else the ROS default (raw frames, as TUM advises for the registered
depth); with ``"calibrated"`` / ``"freiburgN"`` the calibrated K, and the frames (and depth, nearest) are undistorted
on load with TUM's published distortion (:data:`TUM_DISTORTION`).
"""
from __future__ import annotations

import functools
import os

import cv2
import numpy as np

from mi_lib.data.io import (check_intrinsics, parse_intrinsics, read_depth_png, read_matrix_txt, require_dir,
                            require_file)
from mi_lib.data.quaternion import interpolate_poses
from mi_lib.data.image_files import check_frames
from mi_lib.data.sequence import Sequence, SequenceDataset

__all__ = ["TUM_INTRINSICS", "TUM_DISTORTION", "undistort_maps", "DEPTH_SCALE", "read_file_list", "associate", "read_trajectory", "load_sequence",
           "TUMDataset"]

DEPTH_SCALE = 5000.0
#: ROS default (what TUM recommends for the pre-registered depth) and TUM's calibrated colour intrinsics per camera.
TUM_INTRINSICS = {"ros": (525.0, 525.0, 319.5, 239.5), "freiburg1": (517.3, 516.5, 318.6, 255.3),
                  "freiburg2": (520.9, 521.0, 325.1, 249.7), "freiburg3": (535.4, 539.2, 320.1, 247.6)}
#: the calibrated colour cameras' distortion d0..d4 (OpenCV k1 k2 p1 p2 k3; TUM's "file formats" page); freiburg3's
#: images are already undistorted. With calibrated intrinsics the frames are undistorted on load (the ROS default
#: set, which TUM recommends for the pre-registered depth, uses the raw images as they are)
TUM_DISTORTION = {"freiburg1": (0.2624, -0.9531, -0.0054, 0.0026, 1.1633),
                  "freiburg2": (0.2312, -0.7849, -0.0033, -0.0001, 0.9172), "freiburg3": (0.0, 0.0, 0.0, 0.0, 0.0)}


def read_file_list(path) -> dict[float, list[str]]:
    """TUM list file (``#`` comments; fields split on spaces, commas or tabs) -> {timestamp: [fields...]}."""
    path = require_file(path, "TUM list file")
    out = {}
    with open(path) as fh:
        for n, line in enumerate(fh, 1):
            fields = [f for f in line.replace(",", " ").replace("\t", " ").split() if f]
            if not fields or fields[0].startswith("#"):
                continue
            try:
                out[float(fields[0])] = fields[1:]
            except ValueError:
                raise ValueError(f"{path}:{n}: expected 'timestamp ...', got {line.strip()[:60]!r}") from None
    return out


def associate(first, second, offset: float = 0.0, max_difference: float = 0.02) -> list[tuple[float, float]]:
    """TUM's ``associate.py``: one-to-one matches (a, b) with |a - (b + offset)| < max_difference, chosen greedily
    by increasing difference, returned sorted by a. ``first``/``second`` are timestamp iterables (or dicts)."""
    a = np.array(sorted(first), dtype=np.float64)
    b = np.array(sorted(second), dtype=np.float64) + offset
    lo = np.searchsorted(b, a - max_difference, side="left")
    hi = np.searchsorted(b, a + max_difference, side="right")
    cand = [(abs(a[i] - b[j]), i, j) for i in range(len(a)) for j in range(lo[i], hi[i])
            if abs(a[i] - b[j]) < max_difference]
    cand.sort()
    used_a, used_b, matches = set(), set(), []
    for _, i, j in cand:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            matches.append((float(a[i]), float(b[j] - offset)))
    return sorted(matches)


def read_trajectory(path):
    """``timestamp tx ty tz qx qy qz qw`` rows -> (t (N,), position (N, 3), quat_xyzw (N, 4)), sorted by time."""
    rows = read_file_list(path)
    if not rows:
        raise ValueError(f"{path}: no poses")
    t = np.array(sorted(rows), dtype=np.float64)
    try:
        vals = np.array([[float(v) for v in rows[k][:7]] for k in t], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{path}: expected rows 'timestamp tx ty tz qx qy qz qw'") from None
    if vals.shape[1:] != (7,):
        raise ValueError(f"{path}: expected 8 columns 'timestamp tx ty tz qx qy qz qw', got {vals.shape[1] + 1}")
    return t, vals[:, :3], vals[:, 3:]


def _intrinsics_for(seq_dir: str, intrinsics) -> tuple[np.ndarray, tuple | None]:
    """(K (3, 3), distortion d0..d4 to undo or None) for a sequence folder and the ``intrinsics`` choice."""
    if intrinsics is None:
        own = os.path.join(seq_dir, "intrinsics.txt")
        return (read_matrix_txt(own) if os.path.isfile(own) else parse_intrinsics(TUM_INTRINSICS["ros"])), None
    cam = intrinsics if isinstance(intrinsics, str) and intrinsics in TUM_INTRINSICS else None
    if intrinsics == "calibrated":
        cam = next((k for k in TUM_INTRINSICS if k in os.path.basename(os.path.abspath(seq_dir))), None)
        if cam is None or cam == "ros":
            raise ValueError(f"{seq_dir}: cannot tell freiburg1/2/3 from the folder name for intrinsics='calibrated'")
    if cam is not None:
        dist = TUM_DISTORTION.get(cam)
        return parse_intrinsics(TUM_INTRINSICS[cam]), (dist if dist and any(dist) else None)
    return parse_intrinsics(intrinsics), None


def undistort_maps(K: np.ndarray, dist, width: int, height: int):
    """cv2 remap tables (map_x, map_y), (H, W) float32, that undistort a frame keeping the same K."""
    import cv2
    return cv2.initUndistortRectifyMap(K, np.asarray(dist, np.float64), None, K, (width, height), cv2.CV_32FC1)


def load_sequence(seq_dir, intrinsics=None, max_difference: float = 0.02, max_pose_gap: float = 0.1) -> Sequence:
    """One TUM sequence folder -> :class:`Sequence` of associated frames with GT poses (T_w_c).

    Frames without depth within ``max_difference`` or outside the GT time range are dropped. Intrinsics: None
    (``intrinsics.txt`` in the folder, else ROS default), "ros", "freiburg1|2|3", "calibrated" (from the folder name)
    or anything :func:`mi_lib.data.io.parse_intrinsics` takes.
    """
    seq_dir = require_dir(seq_dir, "TUM sequence folder")
    rgb = read_file_list(os.path.join(seq_dir, "rgb.txt"))
    depth = read_file_list(os.path.join(seq_dir, "depth.txt"))
    matches = associate(rgb, depth, 0.0, max_difference)
    if not matches:
        raise ValueError(f"{seq_dir}: no rgb/depth pairs within {max_difference} s (check rgb.txt and depth.txt)")
    t_rgb = np.array([m[0] for m in matches])
    gt = os.path.join(seq_dir, "groundtruth.txt")
    poses, valid = None, np.ones(len(matches), bool)
    if os.path.isfile(gt):
        t, p, q = read_trajectory(gt)
        poses, valid = interpolate_poses(t_rgb, t, p, q, "xyzw", max_gap=max_pose_gap)
    keep = np.flatnonzero(valid)
    if len(keep) == 0:
        raise ValueError(f"{seq_dir}: no frame inside the groundtruth.txt time range")
    rgb_files = [os.path.join(seq_dir, rgb[matches[k][0]][0]) for k in keep]
    depth_files = [os.path.join(seq_dir, depth[matches[k][1]][0]) for k in keep]
    K, dist = _intrinsics_for(seq_dir, intrinsics)
    h, w = check_frames(rgb_files)  # every frame whole and of one size, from the file headers, before training
    check_intrinsics(K, w, h, f"intrinsics for {seq_dir}")
    extra = {"timestamps": t_rgb[keep]}
    if dist is not None:  # calibrated intrinsics: the raw frames are distorted
        extra["undistort"], extra["distortion"] = undistort_maps(K, dist, w, h), tuple(dist)
    return Sequence(name=os.path.basename(os.path.abspath(seq_dir)), rgb=rgb_files, K=K,
                    poses=None if poses is None else poses[keep], depth=depth_files,
                    depth_reader=functools.partial(read_depth_png, scale=DEPTH_SCALE), extra=extra)


def find_sequences(root) -> list[str]:
    """``root`` itself when it holds rgb.txt, else its sub-folders that do (sorted)."""
    root = require_dir(root, "TUM root")
    if os.path.isfile(os.path.join(root, "rgb.txt")):
        return [root]
    seqs = sorted(os.path.join(root, d) for d in os.listdir(root) if os.path.isfile(os.path.join(root, d, "rgb.txt")))
    if not seqs:
        raise FileNotFoundError(f"{root}: expected a TUM sequence folder (rgb.txt, depth.txt, groundtruth.txt) or a "
                                f"folder of them")
    return seqs


class TUMDataset(SequenceDataset):
    """TUM RGB-D frames in the common sample layout, with ``depth_gt`` (metres) and ``("T_gt", f)``.

    Args:
        root: a sequence folder or a folder of sequence folders.
        split: "train" (every frame) or "test" (every ``test_every``-th frame; TUM is not in the paper, so this
            mirrors the 7-Scenes protocol of one frame in 30).
        intrinsics: see :func:`load_sequence`. Other args: :class:`mi_lib.data.sequence.SequenceDataset`.
    """

    def __init__(self, root, split: str = "train", height: int = 256, width: int = 320, frame_ids=(0, -1, 1),
                 intrinsics=None, test_every: int = 30, **kw):
        if split not in ("train", "test"):
            raise ValueError(f"TUM split must be 'train' or 'test', got {split!r}")
        if split == "test":
            kw.setdefault("items_every", test_every)
            kw.setdefault("full_res_gt", True)
        super().__init__(height, width, frame_ids, **kw)
        self.sequences = [load_sequence(s, intrinsics) for s in find_sequences(root)]
        self._finalize(f"TUM {root}")

    def load_rgb(self, seq: Sequence, i: int) -> np.ndarray:
        """(H0, W0, 3) uint8 RGB, undistorted when the sequence's intrinsics are the calibrated ones."""
        img = super().load_rgb(seq, i)
        maps = seq.extra.get("undistort")
        return img if maps is None else cv2.remap(img, *maps, cv2.INTER_LINEAR)

    def load_depth(self, seq: Sequence, i: int) -> np.ndarray | None:
        """(H0, W0) metres; with calibrated intrinsics remapped like the colour (nearest: no depth is blended)."""
        depth = super().load_depth(seq, i)
        maps = seq.extra.get("undistort")
        return depth if depth is None or maps is None else cv2.remap(depth, *maps, cv2.INTER_NEAREST)

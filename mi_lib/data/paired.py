"""RGB-D sequences as two sub-folders, ``color/`` and ``depth/`` (``--data rgbd``, like the 7-Scenes frame layout of
:mod:`mi_lib.data.rgbd`): the layout of slambook's NYU-style dining room, ICL-NUIM's ``rgb/ depth/``, Open3D's
``image/ depth/`` and many RealSense / Kinect exporters. Self-supervised training on them (Sec. 3) is test-time
training; the depth is read only to score.

A *paired folder* holds a colour sub-folder (``color/``, ``rgb/`` or ``image/``) of 8-bit images (PNG / JPEG / PPM,
one size) and a ``depth/`` sub-folder with, for some or all of them, a depth image of the same stem: 16-bit PNG or
binary PGM (big-endian as Netpbm specifies), ``depth_scale`` units per metre (default 1000: millimetres), 0 and 65535
invalid. Frames are ordered by the number in their stem (``1.png`` < ``2.png`` < ``10.png``), else by name.
Intrinsics: ``intrinsics`` if given, else ``camera-intrinsics.txt`` or ``intrinsics.txt`` (3x3 K or ``fx fy cx cy``)
in the folder or a parent. Poses (optional): ``pose.txt``, one line per colour frame in that order,
``tx ty tz qx qy qz qw`` camera-to-world T_w_c (TUM's convention, quaternion x y z w).
"""
from __future__ import annotations

import functools
import os
import re

import numpy as np

from mi_lib.data.image_files import check_frames
from mi_lib.data.io import check_intrinsics, read_depth_png, read_netpbm
from mi_lib.data.layout import INTRINSICS_FILE, check_not_partial, find_intrinsics, sequence_name
from mi_lib.data.quaternion import pose_matrix
from mi_lib.data.sequence import Sequence

__all__ = ["COLOUR_DIRS", "DEPTH_DIR", "colour_dir", "is_paired_dir", "read_depth_any", "load_paired_sequence"]

COLOUR_DIRS = ("color", "rgb", "image")
DEPTH_DIR = "depth"
POSE_FILE = "pose.txt"
_IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".ppm")
_DEPTH_EXTS = (".png", ".pgm")


def colour_dir(path) -> str | None:
    """The colour sub-folder of a paired folder (the first of :data:`COLOUR_DIRS` that exists), or None."""
    for name in COLOUR_DIRS:
        if os.path.isdir(os.path.join(path, name)):
            return os.path.join(path, name)
    return None


def is_paired_dir(path) -> bool:
    """True when ``path`` has a colour sub-folder holding an image and a ``depth/`` sub-folder."""
    c = colour_dir(path) if os.path.isdir(path) else None
    return (c is not None and os.path.isdir(os.path.join(path, DEPTH_DIR))
            and any(f.lower().endswith(_IMAGE_EXTS) for f in os.listdir(c)))


def _order(stem: str):
    m = re.search(r"(\d+(?:\.\d+)?)", stem)
    return (0, float(m.group(1)), stem) if m else (1, 0.0, stem)


def read_depth_any(path, scale: float, invalid=(0, 65535)) -> np.ndarray:
    """A 16-bit depth PNG or PGM -> (H, W) float32 metres = value / ``scale``, ``invalid`` values -> 0.
    ValueError for an 8-bit or multi-channel file, naming it."""
    if not os.fspath(path).lower().endswith(".pgm"):
        return read_depth_png(path, scale, invalid)
    raw = read_netpbm(path)  # big-endian 16-bit, as the Netpbm spec (and slambook's files) have it
    if raw.dtype.itemsize != 2 or raw.ndim != 2:
        raise ValueError(f"{path}: expected a 16-bit single-channel depth PGM, got dtype {raw.dtype} with shape "
                         f"{raw.shape}")
    raw = raw.astype(np.int64)
    return np.where(np.isin(raw, invalid), 0.0, raw / scale).astype(np.float32)


def _poses(path: str, n: int) -> np.ndarray | None:
    """(n, 4, 4) camera-to-world from ``pose.txt`` (tx ty tz qx qy qz qw per line), or None without the file."""
    f = os.path.join(path, POSE_FILE)
    if not os.path.isfile(f):
        return None
    rows = [ln.split() for ln in open(f) if ln.strip() and not ln.lstrip().startswith("#")]
    if len(rows) != n or any(len(r) != 7 for r in rows):
        raise ValueError(f"{f}: expected {n} lines 'tx ty tz qx qy qz qw' (one per colour frame), got {len(rows)}")
    vals = np.array(rows, dtype=np.float64)  # (n, 7)
    return pose_matrix(vals[:, :3], vals[:, 3:], "xyzw")  # (n, 4, 4)


def load_paired_sequence(path, intrinsics=None, depth_scale: float = 1000.0, require_depth: bool = False, root=None,
                         default_K=None, invalid=(0, 65535)) -> Sequence:
    """One paired folder -> :class:`~mi_lib.data.sequence.Sequence` (colour paths in frame order, K (3, 3) at the
    stored size, depth paths or None per frame, poses or None), as :func:`mi_lib.data.rgbd.load_sequence` returns
    for the 7-Scenes layout. ``require_depth``: every frame needs one and the first is read now (16-bit check)."""
    path = os.fspath(path)
    check_not_partial(path)
    cdir, ddir = colour_dir(path), os.path.join(path, DEPTH_DIR)
    if cdir is None or not os.path.isdir(ddir):
        raise ValueError(f"{path}: expected a colour sub-folder ({', '.join(COLOUR_DIRS)}) and a depth/ sub-folder")
    stems = {}
    for f in os.listdir(cdir):
        stem, ext = os.path.splitext(f)
        if ext.lower() in _IMAGE_EXTS:
            if stem in stems:
                raise ValueError(f"{os.path.join(cdir, f)}: frame {stem!r} also has {stems[stem]}; keep one file")
            stems[stem] = f
    order = sorted(stems, key=_order)
    if not order:
        raise ValueError(f"{cdir}: no colour frames ({', '.join(_IMAGE_EXTS)})")
    depth_files = {os.path.splitext(f)[0]: f for f in os.listdir(ddir) if f.lower().endswith(_DEPTH_EXTS)}
    depth = [os.path.join(ddir, depth_files[s]) if s in depth_files else None for s in order]
    if require_depth and None in depth:
        miss = order[depth.index(None)]
        raise FileNotFoundError(f"{os.path.join(ddir, miss)}.png|.pgm not found ({depth.count(None)} of {len(order)} "
                                f"frames lack depth)")
    rgb = [os.path.join(cdir, stems[s]) for s in order]
    h, w = check_frames(rgb)
    K, source = find_intrinsics(path, _intrinsics_file(path, intrinsics), root, default_K)
    check_intrinsics(K, w, h, source=f"{source} (for {path})")
    reader = functools.partial(read_depth_any, scale=float(depth_scale), invalid=tuple(invalid))
    if require_depth:
        reader(depth[0])
    return Sequence(name=sequence_name(path, root), rgb=rgb, K=K, poses=_poses(path, len(order)), depth=depth if any(depth) else None,
                    depth_reader=reader, extra={"frame_numbers": list(range(len(order))), "path": path,
                                                "size": (h, w), "stems": order,
                                                "intrinsics_source": source})


def _intrinsics_file(path: str, intrinsics):
    """``intrinsics``, else the folder's ``intrinsics.txt`` when it has no ``camera-intrinsics.txt`` (slambook)."""
    own = os.path.join(path, "intrinsics.txt")
    if intrinsics is None and not os.path.isfile(os.path.join(path, INTRINSICS_FILE)) and os.path.isfile(own):
        return own
    return intrinsics

"""What every RGB-D folder layout shares (mi_lib.data.rgbd, .paired, .sevenscenes, .tum): the intrinsics file and
its search up the tree, a sequence's name, and the checks that refuse a folder an interrupted write left behind
(a ``*.partial`` folder, a synthetic write whose marker says it did not finish).
"""
from __future__ import annotations

import json
import os

import numpy as np

from mi_lib.data.io import parse_intrinsics, read_matrix_txt

__all__ = ["INTRINSICS_FILE", "SYNTHETIC_MANIFEST", "SYNTHETIC_INCOMPLETE", "check_not_partial", "check_not_incomplete",
           "check_not_unfinished", "read_manifest", "read_intrinsics_txt", "find_intrinsics", "sequence_name"]

INTRINSICS_FILE = "camera-intrinsics.txt"
SYNTHETIC_MANIFEST = "synthetic.json"  # written last by mi_lib.data.synthetic.writer.write_sequences: the write is complete
SYNTHETIC_INCOMPLETE = ".synthetic.incomplete.json"  # written first and removed last by it: a write in progress


def check_not_partial(path) -> None:
    """ValueError for a ``*.partial`` / ``*.old`` folder (an interrupted write)."""
    base = os.path.basename(os.path.normpath(path))
    if base.endswith(".partial") or base.endswith(".old"):
        raise ValueError(f"{path} is a half-written sequence folder (an interrupted write); delete it and write the "
                         f"sequences again")


def check_not_unfinished(path) -> None:
    """ValueError when ``path`` or its parent holds the synthetic writer's marker of an unfinished write (the message
    of :func:`mi_lib.data.layout.check_not_incomplete`): its sequences may be partial or of two writes."""
    path = os.path.abspath(os.fspath(path))
    check_not_incomplete(path)
    check_not_incomplete(os.path.dirname(path))


def read_intrinsics_txt(path) -> np.ndarray:
    """``camera-intrinsics.txt`` -> K (3, 3): a 3x3 matrix or the 4 numbers ``fx fy cx cy``."""
    for shape in ((3, 3), (1, 4)):
        try:
            vals = read_matrix_txt(path, shape)
        except ValueError:
            continue
        return vals if shape == (3, 3) else parse_intrinsics(vals[0])
    raise ValueError(f"{path}: malformed intrinsics: expected a 3x3 matrix (9 numbers) or 'fx fy cx cy'")


def find_intrinsics(seq_dir, intrinsics=None, root=None, default=None) -> tuple[np.ndarray, str]:
    """(K (3, 3) at the stored size, where it came from). ``intrinsics``: a file, a 3x3 matrix, (fx, fy, cx, cy) or
    "fx,fy,cx,cy"; else ``camera-intrinsics.txt`` of ``seq_dir``, its parent or a folder up to ``root``; else
    ``default``; else ValueError."""
    if intrinsics is not None:
        if isinstance(intrinsics, (str, os.PathLike)) and os.path.isfile(intrinsics):
            return read_intrinsics_txt(intrinsics), os.fspath(intrinsics)
        return parse_intrinsics(intrinsics), f"intrinsics {intrinsics!r}"
    seq = os.path.abspath(seq_dir)
    folders = [seq, os.path.dirname(seq)]  # the folder and its parent (a 7-Scenes / 3DMatch scene folder)
    top = os.path.abspath(root) if root is not None else None
    while top and folders[-1] != top and os.path.commonpath([folders[-1], top]) == top:
        folders.append(os.path.dirname(folders[-1]))
    for folder in folders:
        path = os.path.join(folder, INTRINSICS_FILE)
        if os.path.isfile(path):
            return read_intrinsics_txt(path), path
    if default is not None:
        return np.array(default, dtype=np.float64), "default intrinsics"
    raise ValueError(f"{os.path.join(seq_dir, INTRINSICS_FILE)} not found (nor in a parent folder): give the "
                     f"intrinsics (a 3x3 txt file or 'fx,fy,cx,cy') or write that file")


def sequence_name(seq_dir, root=None) -> str:
    """A sequence's name: its path relative to ``root`` ("chess/seq-01"), or its folder name."""
    if root is not None and os.path.abspath(seq_dir) != os.path.abspath(root):
        return os.path.relpath(seq_dir, root).replace(os.sep, "/")
    return os.path.basename(os.path.normpath(seq_dir))


def check_not_incomplete(folder) -> None:
    """ValueError when ``folder`` is a synthetic write that did not finish (``write_sequences`` was killed, or still
    runs): its :data:`SYNTHETIC_INCOMPLETE` marker is there, so its sequences may be partial or of two writes."""
    folder = os.fspath(folder)
    if os.path.exists(os.path.join(folder, SYNTHETIC_INCOMPLETE)):
        raise ValueError(f"{folder} is an incomplete synthetic write (interrupted or still running: "
                         f"{SYNTHETIC_INCOMPLETE} is there); write it again with data_scripts/make_synthetic.py "
                         f"--overwrite")


def read_manifest(folder) -> dict | None:
    """The :data:`SYNTHETIC_MANIFEST` of a synthetic write (``sequences``, ``mode``, ``height``, ``width``, ...), or
    None for a folder without one (real 7-Scenes)."""
    path = os.path.join(os.fspath(folder), SYNTHETIC_MANIFEST)
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        raise ValueError(f"{path} is not readable JSON; write the folder again with --overwrite") from None

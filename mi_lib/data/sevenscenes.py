"""Reader for the Microsoft 7-Scenes layout (MonoIndoor Sec. 4.1, "7-Scenes": hand-held Kinect RGB-D sequences with
KinectFusion poses), used for real 7-Scenes and for the synthetic sequences written by
``mi_lib.data.synthetic.writer.write_sequences``.

Layout: a *scene root* (e.g. ``chess/``) holds ``seq-01/``, ``seq-02/``, ... and ``TrainSplit.txt`` /
``TestSplit.txt`` (lines ``sequence1``, ``sequence2`` -> ``seq-01``, ``seq-02``; the synthetic writer may add
``ValSplit.txt``). A *sequence folder* holds ``frame-XXXXXX.color.png`` (8-bit RGB), ``frame-XXXXXX.depth.png``
(uint16 millimetres; 0 and 65535 invalid), ``frame-XXXXXX.pose.txt`` (4x4 camera-to-world T_w_c) and optionally
``camera-intrinsics.txt`` (3x3 K at the stored size). Real 7-Scenes has no intrinsics file: the default is the
colour camera's fx = fy = 525, cx = 320, cy = 240 at 640 x 480, the values DSAC* and ACE use for 7-Scenes' RGB images
(the dataset's 585 is the *depth* camera's focal length; the images are not registered to the depth, so expect a
few pixels of misalignment on real data). ``intrinsics="585,585,320,240"`` gives the depth camera's K.

The frames are parsed by :mod:`mi_lib.data.rgbd` (``--data rgbd``, the same layout without scene names or split
files, e.g. your own sequence); this module adds the scene roots, split files and the default K.

Frame ids and ``stride`` are positions in the sorted frame list of a sequence (frame numbers may start anywhere).
Samples follow ``mi_lib.data.common`` (built by ``make_sample``), plus "index" and "scene" (the sequence folder name).
"""
from __future__ import annotations

import glob
import os
import re

import numpy as np

from mi_lib.data import rgbd
from mi_lib.data.io import require_dir
from mi_lib.data.layout import SYNTHETIC_MANIFEST, check_not_incomplete, check_not_partial, read_manifest
from mi_lib.data.rgbd import INVALID_DEPTH, is_sequence_dir
from mi_lib.data.sequence import Sequence, SequenceDataset

__all__ = ["SEVEN_SCENES_K", "SEVEN_SCENES_DEPTH_K", "DEPTH_SCALE", "split_sequences", "load_sequence",
           "find_sequences", "read_frame_list", "SevenScenesDataset"]

#: the colour camera (DSAC*, ACE: f = 525 for 7-Scenes' RGB images); 585 is the depth camera's
SEVEN_SCENES_K = np.array([[525.0, 0.0, 320.0], [0.0, 525.0, 240.0], [0.0, 0.0, 1.0]])
SEVEN_SCENES_DEPTH_K = np.array([[585.0, 0.0, 320.0], [0.0, 585.0, 240.0], [0.0, 0.0, 1.0]])
DEPTH_SCALE = rgbd.DEPTH_SCALE
_SPLIT_FILES = {"train": "TrainSplit.txt", "val": "ValSplit.txt", "test": "TestSplit.txt"}


def _check_listed(root: str, seqs: list[str], manifest: dict) -> None:
    """ValueError for a ``seq-*`` folder of ``root`` that its manifest does not list (not made by that write)."""
    listed = set(manifest.get("sequences") or {})
    foreign = [os.path.basename(d) for d in seqs if os.path.basename(d) not in listed]
    if foreign:
        raise ValueError(f"{root}: {foreign[0]} is not listed in {SYNTHETIC_MANIFEST} ({', '.join(sorted(listed))}), "
                         f"so it is not part of that write: move it out, or read with a split file (split=...)")


def split_sequences(scene_root, split: str) -> list[str]:
    """Sequence folders named by ``TrainSplit.txt`` / ``TestSplit.txt`` / ``ValSplit.txt`` of a scene root."""
    if split not in _SPLIT_FILES:
        raise ValueError(f"split must be one of {tuple(_SPLIT_FILES)}; got {split!r}")
    path = os.path.join(os.fspath(scene_root), _SPLIT_FILES[split])
    if not os.path.isfile(path):
        raise FileNotFoundError(f"split file not found: {path} (a 7-Scenes scene root has TrainSplit.txt and "
                                f"TestSplit.txt)")
    out = []
    with open(path) as fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            m = re.fullmatch(r"sequence(\d+)", line, flags=re.IGNORECASE)
            if m is None:
                raise ValueError(f"{path}:{n}: expected 'sequenceN' (e.g. 'sequence1'), got {line[:40]!r}")
            seq = os.path.join(os.fspath(scene_root), f"seq-{int(m.group(1)):02d}")
            require_dir(seq, f"sequence listed in {os.path.basename(path)}")
            out.append(seq)
    if not out:
        raise ValueError(f"{path} lists no sequences")
    return out


def find_sequences(root, split: str | None = None) -> list[str]:
    """Sequence folders for ``root``: itself if it holds frames, else the split file's list (``split`` given) or all
    ``seq-*`` subfolders. Half-written ``.seq-XX.partial`` folders are refused when named, ignored otherwise; so is
    an unfinished synthetic write (:func:`check_not_incomplete`), and all ``seq-*`` of a synthetic write must be
    listed in its ``synthetic.json``."""
    root = require_dir(root, "7-Scenes folder")
    check_not_partial(root)
    if is_sequence_dir(root):
        return [root]
    check_not_incomplete(root)
    if split is not None:
        return split_sequences(root, split)
    seqs = sorted(d for d in glob.glob(os.path.join(root, "seq-*")) if os.path.isdir(d))
    manifest = read_manifest(root)
    if manifest is not None:
        _check_listed(root, seqs, manifest)
    if not seqs:
        partial = glob.glob(os.path.join(root, ".seq-*.partial"))
        hint = f" (only half-written folders: {os.path.basename(partial[0])})" if partial else ""
        raise FileNotFoundError(f"no seq-* sequence folders and no frame-XXXXXX.color.png files in {root}{hint}")
    return seqs


def read_frame_list(path, root) -> list[tuple[str, int]]:
    """A frame list (``train_files.txt`` / ``test_files.txt`` of ``data_scripts/prepare_7scenes.py``) -> [(sequence
    folder, frame number)]. Lines are ``seq-XX NNNNNN`` (relative to ``root``) or ``<scene> seq-XX NNNNNN``."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"frame list not found: {path}")
    out = []
    with open(path) as fh:
        for n, line in enumerate(fh, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) not in (2, 3) or not parts[-1].isdigit():
                raise ValueError(f"{path}:{n}: expected 'seq-XX NNNNNN' or '<scene> seq-XX NNNNNN', got "
                                 f"{line.strip()[:60]!r}")
            out.append((os.path.join(os.fspath(root), *parts[:-1]), int(parts[-1])))
    if not out:
        raise ValueError(f"{path} lists no frames")
    return out


def load_sequence(seq_dir, intrinsics=None, require_depth: bool = True) -> Sequence:
    """One sequence folder -> :class:`~mi_lib.data.sequence.Sequence` (paths, (N, 4, 4) poses, K at stored size),
    parsed by :func:`mi_lib.data.rgbd.load_sequence` with poses required and the Kinect K as the default.

    Raises FileNotFoundError naming the first missing depth / pose file (a half-written folder), ValueError for bad
    poses, a depth PNG that is not 16-bit, or intrinsics that do not fit the images. Depth paths are kept only
    when every frame has one. A sequence of an unfinished synthetic write is refused (:func:`check_not_incomplete`).
    """
    check_not_incomplete(os.path.dirname(os.path.abspath(os.fspath(seq_dir))))
    seq = rgbd.load_sequence(seq_dir, intrinsics, DEPTH_SCALE, require_depth=require_depth, require_poses=True,
                             default_K=SEVEN_SCENES_K, invalid=INVALID_DEPTH)
    if seq.depth is not None and None in seq.depth:
        seq.depth = None
    return seq


class SevenScenesDataset(SequenceDataset):
    """7-Scenes-layout sequences as samples of the common layout.

    Args:
        root: a scene root, one sequence folder, or a list of sequence folders.
        split: with a scene root, read ``TrainSplit.txt`` ("train") / ``TestSplit.txt`` ("test") / ``ValSplit.txt``
            ("val"); None = every ``seq-*`` folder.
        height, width: output size (multiples of 32).
        frame_ids: (0, -1, 1) for training, (0,) for evaluation. stride: frames between neighbours (list positions).
        intrinsics: override K (3x3 file, matrix or (fx, fy, cx, cy) at the stored size); default: the folder's
            ``camera-intrinsics.txt``, else the scene root's, else the colour camera's fx = fy = 525, cx = 320,
            cy = 240 (:data:`SEVEN_SCENES_K`).
        files: optional frame list (``seq-XX NNNNNN`` lines, e.g. ``test_files.txt`` written by
            ``data_scripts/prepare_7scenes.py``): only those frames are targets.
        num_scales, color_aug, flip, load_depth, full_res_gt, items_every, seed: see ``SequenceDataset``.
    """

    def __init__(self, root, split: str | None = None, height: int = 96, width: int = 128, frame_ids=(0, -1, 1),
                 stride: int = 1, num_scales: int = 4, color_aug: bool = False, flip: bool = False,
                 load_depth: bool = True, full_res_gt: bool = False, items_every: int = 1, intrinsics=None,
                 files=None, seed: int | None = None):
        super().__init__(height, width, frame_ids, stride, num_scales, color_aug, flip, load_depth, full_res_gt,
                         items_every, seed)
        if isinstance(root, (list, tuple)):
            if not root:
                raise ValueError("empty list of 7-Scenes sequence folders")
            seq_dirs = [os.fspath(r) for r in root]
        else:
            seq_dirs = find_sequences(root, split)
        self.root = root
        wanted = None
        if files is not None:
            if isinstance(root, (list, tuple)):
                raise ValueError("files= needs a scene root (its lines name seq-XX folders relative to it)")
            wanted = read_frame_list(files, root)
            seq_dirs = sorted({d for d, _ in wanted})
        self.sequences = [load_sequence(d, intrinsics, require_depth=load_depth) for d in seq_dirs]
        self._finalize(f"7-Scenes {root}")
        if wanted is not None:
            keys = {(os.path.normpath(d), n) for d, n in wanted}
            self.items = [(si, i) for si, i in self.items
                          if (os.path.normpath(self.sequences[si].extra["path"]),
                              self.sequences[si].extra["frame_numbers"][i]) in keys]
            if not self.items:
                raise ValueError(f"{files}: none of the listed frames has its neighbours for frame_ids "
                                 f"{self.frame_ids} (stride {self.frame_step})")

    @property
    def stride(self) -> int:
        return self.frame_step

"""Generic RGB-D sequences in the 7-Scenes frame layout (``--data rgbd``): your own scan, 3DMatch, SUN3D conversions,
12-Scenes, RealSense / Kinect exporters. Self-supervised training (Sec. 3) on them is test-time training.

A *sequence folder* holds ``frame-XXXXXX.color.png|jpg`` (8-bit RGB, one size), optionally
``frame-XXXXXX.depth.png`` (16-bit, ``depth_scale`` units per metre, default 1000 = millimetres; 0 and 65535
invalid) and ``frame-XXXXXX.pose.txt`` (4x4 camera-to-world T_w_c; all frames or none), and ``camera-intrinsics.txt``
(3x3 K as 3DMatch / 12-Scenes write it, or the 4 numbers ``fx fy cx cy``; in the folder or a parent up to the root)
unless ``intrinsics`` is given. The root is one sequence folder or a tree of them (hidden and ``*.partial`` folders
are skipped; an unfinished synthetic write, :func:`check_not_unfinished`, is refused). Every colour frame is checked
at construction from its header and last bytes (:func:`check_frames`): a frame cut short is named before training.
A folder with ``color/`` (or ``rgb/``, ``image/``) and ``depth/`` sub-folders is read by :mod:`mi_lib.data.paired`
instead. 7-Scenes' reader (:mod:`mi_lib.data.sevenscenes`) parses its frames with :func:`load_sequence`.

Splits: "train" = every frame (no GT read: an 8-bit or missing depth PNG does not matter); "test" = every
``test_every``-th frame *among the frames that have a depth PNG* (positions 0, N, 2N, ... of that list, per
sequence), depth required and checked (16-bit); "val" = the test frames, but a sequence without usable depth only
gives samples without "depth_gt" (the trainer's validation then reports nothing) instead of an error.
Samples: :mod:`mi_lib.data.common` (K scaled to the network size), plus "index" and "scene" (the folder's path
relative to the root).
"""
from __future__ import annotations

import functools
import os
import re

import numpy as np

from mi_lib.data.image_files import check_frames
from mi_lib.data.io import check_intrinsics, read_depth_png, read_matrix_txt, require_dir
from mi_lib.data.layout import check_not_partial, check_not_unfinished, find_intrinsics, sequence_name
from mi_lib.data.paired import is_paired_dir, load_paired_sequence
from mi_lib.data.sequence import Sequence, SequenceDataset

__all__ = ["DEPTH_SCALE", "INVALID_DEPTH", "is_sequence_dir", "list_frames", "find_sequence_dirs", "load_sequence",
           "RGBDDataset"]

DEPTH_SCALE = 1000.0
INVALID_DEPTH = (0, 65535)
_FRAME_RE = re.compile(r"^frame-(\d+)\.color\.(png|jpe?g)$", re.IGNORECASE)


def is_sequence_dir(path) -> bool:
    """True when ``path`` is a folder holding at least one ``frame-XXXXXX.color.png|jpg``, or a ``color/`` + ``depth/``
    folder (:mod:`mi_lib.data.paired`)."""
    return os.path.isdir(path) and (any(_FRAME_RE.match(f) for f in os.listdir(path)) or is_paired_dir(path))


def _colour_files(seq_dir) -> dict[int, str]:
    """{frame number: colour file name}; ValueError when there is none or two share a number."""
    seq_dir = require_dir(seq_dir, "RGB-D sequence folder")
    check_not_partial(seq_dir)
    out = {}
    for f in sorted(os.listdir(seq_dir)):
        m = _FRAME_RE.match(f)
        if m is None:
            continue
        n = int(m.group(1))
        if n in out:
            raise ValueError(f"{os.path.join(seq_dir, f)}: frame {n} also has {out[n]}; keep one colour file a frame")
        out[n] = f
    if not out:
        raise ValueError(f"{seq_dir}: no colour frames (expected frame-XXXXXX.color.png or .color.jpg files)")
    return out


def list_frames(seq_dir) -> list[int]:
    """Sorted frame numbers of the ``frame-XXXXXX.color.png|jpg`` files of a sequence folder."""
    return sorted(_colour_files(seq_dir))


def find_sequence_dirs(root) -> list[str]:
    """``[root]`` if it holds frames, else every sequence folder below it (sorted; hidden / partial ones skipped)."""
    root = require_dir(root, "RGB-D sequence folder")
    check_not_partial(root)
    check_not_unfinished(root)
    if is_sequence_dir(root):
        return [root]
    out = []
    for d, subs, _ in os.walk(root):
        check_not_unfinished(d)
        subs[:] = sorted(s for s in subs if not s.startswith(".") and not s.endswith((".partial", ".old")))
        if d != root and is_sequence_dir(d):
            out.append(d)
            subs[:] = []
    if not out:
        raise ValueError(f"{root}: no colour frames (frame-XXXXXX.color.png|jpg) in it or in its subfolders")
    return out


def _require(seq_dir, stems, ext, files) -> None:
    missing = [s + ext for s in stems if s + ext not in files]
    if missing:
        raise FileNotFoundError(f"{os.path.join(seq_dir, missing[0])} not found ({len(missing)} of {len(stems)} "
                                f"frames lack {ext}; half-written or incomplete sequence folder?)")


def _read_poses(seq_dir, stems) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses; ValueError naming the first that is not a finite rigid transform."""
    poses = np.stack([read_matrix_txt(os.path.join(seq_dir, s + ".pose.txt"), (4, 4)) for s in stems])
    bad = ~np.isfinite(poses).all(axis=(1, 2)) | ~(np.abs(poses[:, 3] - [0, 0, 0, 1]) < 1e-6).all(axis=1)
    if bad.any():
        raise ValueError(f"{os.path.join(seq_dir, stems[int(np.argmax(bad))] + '.pose.txt')}: not a finite rigid "
                         f"4x4 transform with last row 0 0 0 1")
    return poses


def load_sequence(seq_dir, intrinsics=None, depth_scale: float = DEPTH_SCALE, require_depth: bool = False,
                  require_poses: bool = False, root=None, default_K=None, invalid=INVALID_DEPTH) -> Sequence:
    """One sequence folder -> :class:`~mi_lib.data.sequence.Sequence`: colour paths, (N, 4, 4) poses or None,
    K (3, 3) at the stored size, depth paths (None where a frame has no depth PNG; None if no frame has one).

    ``require_depth`` / ``require_poses``: every frame must have one (FileNotFoundError naming the first missing);
    with ``require_depth`` the first depth PNG is read now (ValueError unless 16-bit). Depth is read lazily as
    metres = value / ``depth_scale`` (``invalid`` values -> 0). Poses are read when any frame has a pose file.
    ValueError for no colour frames, mixed sizes, missing or malformed intrinsics, or K that does not fit.
    """
    seq_dir = os.fspath(seq_dir)
    if is_paired_dir(seq_dir):  # color/ + depth/ sub-folders instead of frame-XXXXXX files
        return load_paired_sequence(seq_dir, intrinsics, depth_scale, require_depth, root, default_K, invalid)
    colours = _colour_files(seq_dir)
    check_not_unfinished(seq_dir)
    nums = sorted(colours)
    stems = [colours[n][:colours[n].lower().index(".color.")] for n in nums]
    files = set(os.listdir(seq_dir))
    if require_depth:
        _require(seq_dir, stems, ".depth.png", files)
    if require_poses or any(s + ".pose.txt" in files for s in stems):
        _require(seq_dir, stems, ".pose.txt", files)
        poses = _read_poses(seq_dir, stems)
    else:
        poses = None
    rgb = [os.path.join(seq_dir, colours[n]) for n in nums]
    h, w = check_frames(rgb)
    K, source = find_intrinsics(seq_dir, intrinsics, root, default_K)
    check_intrinsics(K, w, h, source=f"{source} (for {seq_dir})")
    depth = [os.path.join(seq_dir, s + ".depth.png") if s + ".depth.png" in files else None for s in stems]
    reader = functools.partial(read_depth_png, scale=float(depth_scale), invalid=tuple(invalid))
    if require_depth:
        reader(depth[0])
    return Sequence(name=sequence_name(seq_dir, root), rgb=rgb, K=K, poses=poses, depth=depth if any(depth) else None,
                    depth_reader=reader, extra={"frame_numbers": nums, "path": seq_dir, "size": (h, w),
                                                 "intrinsics_source": source})


def _depth_frames(seq: Sequence) -> list[int]:
    return [i for i, d in enumerate(seq.depth or []) if d is not None]


class RGBDDataset(SequenceDataset):
    """RGB-D sequence folders (module docstring) as samples of the common layout.

    Args:
        root: a sequence folder, a tree of them, or a list of sequence folders.
        split: "train" (every frame), "test" (every ``test_every``-th frame with depth; GT required), "val" (the
            test frames; without usable depth, samples without "depth_gt" instead of an error).
        height, width: output size (multiples of 32). frame_ids: (0, -1, 1) for training, (0,) for evaluation.
        stride: frames between neighbours (list positions). intrinsics: see :func:`find_intrinsics`.
        depth_scale: depth PNG units per metre (1000: millimetres; 5000: TUM). test_every: N of the test split.
        load_depth: add "depth_gt" (default: True for val / test, False for train: training reads no depth).
        num_scales, color_aug, flip, full_res_gt, seed: see ``SequenceDataset``.
    """

    def __init__(self, root, split: str = "train", height: int = 256, width: int = 320, frame_ids=(0, -1, 1),
                 stride: int = 1, intrinsics=None, depth_scale: float = DEPTH_SCALE, test_every: int = 30,
                 load_depth: bool | None = None, num_scales: int = 4, color_aug: bool = False, flip: bool = False,
                 full_res_gt: bool = False, seed: int | None = None):
        if split not in ("train", "val", "test"):
            raise ValueError(f"split must be train, val or test for RGB-D sequences; got {split!r}")
        if test_every < 1 or not depth_scale > 0:
            raise ValueError(f"test_every must be >= 1 and depth_scale > 0; got {test_every}, {depth_scale}")
        load_depth = split != "train" if load_depth is None else bool(load_depth)
        super().__init__(height, width, frame_ids, stride, num_scales, color_aug, flip, load_depth, full_res_gt, 1,
                         seed)
        listed = isinstance(root, (list, tuple))
        dirs = [os.fspath(r) for r in root] if listed else find_sequence_dirs(root)
        if not dirs:
            raise ValueError("empty list of RGB-D sequence folders")
        self.root, self.split, self.test_every = root, split, int(test_every)
        self.sequences = [load_sequence(d, intrinsics, depth_scale, root=None if listed else root) for d in dirs]
        self._check_lengths()
        if load_depth:
            self._check_depth(strict=split != "val")
        self._finalize(f"RGB-D {root}")
        if split != "train":
            self._keep_test_frames()

    def _check_lengths(self) -> None:
        need = (max(self.frame_ids) - min(self.frame_ids)) * self.frame_step + 1
        for seq in self.sequences:
            if len(seq) < need:
                raise ValueError(f"{seq.extra['path']}: {len(seq)} frames, but frame_ids {self.frame_ids} with "
                                 f"stride {self.frame_step} need at least {need}")

    def _check_depth(self, strict: bool) -> None:
        """Read each sequence's first depth PNG (ValueError naming it unless 16-bit); in "val" drop unusable depth."""
        for seq in self.sequences:
            try:
                for i in _depth_frames(seq)[:1]:
                    seq.depth_reader(seq.depth[i])
            except ValueError:
                if strict:
                    raise
                seq.depth = None

    def _keep_test_frames(self) -> None:
        """Every ``test_every``-th frame with depth, per sequence (any frame for a "val" sequence without depth)."""
        keep = set()
        for si, seq in enumerate(self.sequences):
            frames = _depth_frames(seq) or (list(range(len(seq))) if self.split == "val" else [])
            keep.update((si, i) for i in frames[::self.test_every])
        if not keep:
            raise ValueError(f"{self.root}: no frame-XXXXXX.depth.png files: the test split needs GT depth")
        self.items = [it for it in self.items if it in keep]

"""Shared base of the real video datasets (Sec. 4): frames of sequences -> the common sample layout (make_sample).

A subclass fills ``self.sequences`` with :class:`Sequence` records (one per video: frame files, optional depth
files, camera-to-world poses, intrinsics) and may override :meth:`SequenceDataset.load_rgb` /
:meth:`SequenceDataset.load_depth` (e.g. EuRoC rectifies on the fly). Items are the frames whose neighbours
``f * frame_step`` for every f in ``frame_ids`` exist in the same sequence. Frame ids are positions in the
(already subsampled) frame list, as in Monodepth2.

Sample: see :mod:`mi_lib.data.common`; plus ``"index"`` int, ``"scene"`` str and, with ``full_res_gt``,
``"depth_gt_full"`` (1, H0, W0) float32 metres at the source resolution (evaluation upsamples predictions to it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from mi_lib.data.common import check_resolution, make_sample
from mi_lib.data.io import read_rgb

__all__ = ["Sequence", "SequenceDataset"]


@dataclass
class Sequence:
    """One video: ``rgb`` (N,) paths, ``K`` (3, 3) at the stored images' size, ``poses`` (N, 4, 4) camera-to-world
    (T_w_c) or None, ``depth`` (N,) paths or None read by ``depth_reader(path) -> (H, W) float32 metres``."""
    name: str
    rgb: list
    K: np.ndarray
    poses: np.ndarray | None = None
    depth: list | None = None
    depth_reader: Callable | None = None
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.rgb)


class SequenceDataset(torch.utils.data.Dataset):
    """Base dataset over ``self.sequences``; subclasses call :meth:`_finalize` at the end of ``__init__``.

    Args (common to every real dataset):
        height, width: network input size (multiples of 32).
        frame_ids: (0, -1, 1) for training triplets, (0,) for evaluation.
        frame_step: neighbour spacing in frames of the stored list.
        num_scales: pyramid levels.
        color_aug: colour jitter with p = 0.5; flip: random horizontal flip with p = 0.5.
        load_depth: add ``"depth_gt"`` where the source has depth; full_res_gt: add ``"depth_gt_full"`` too.
        items_every: keep every n-th item (test subsampling, e.g. 7-Scenes' one frame in 30).
        seed: seeds the augmentation generator (None = fresh entropy per call).
    """

    def __init__(self, height: int, width: int, frame_ids=(0, -1, 1), frame_step: int = 1, num_scales: int = 4,
                 color_aug: bool = False, flip: bool = False, load_depth: bool = True, full_res_gt: bool = False,
                 items_every: int = 1, seed: int | None = None):
        check_resolution(height, width)
        if 0 not in frame_ids:
            raise ValueError(f"frame_ids must contain 0 (the target); got {tuple(frame_ids)}")
        if frame_step < 1 or items_every < 1:
            raise ValueError(f"frame_step and items_every must be >= 1; got {frame_step}, {items_every}")
        self.height, self.width = int(height), int(width)
        self.frame_ids = tuple(int(f) for f in frame_ids)
        self.frame_step, self.num_scales = int(frame_step), int(num_scales)
        self.color_aug, self.flip = bool(color_aug), bool(flip)
        self.with_depth, self.full_res_gt = bool(load_depth), bool(full_res_gt)
        self.items_every, self.seed = int(items_every), seed
        self.sequences: list[Sequence] = []
        self.items: list[tuple[int, int]] = []

    def _finalize(self, what: str) -> None:
        lo = min(self.frame_ids) * self.frame_step
        hi = max(self.frame_ids) * self.frame_step
        items = [(si, i) for si, seq in enumerate(self.sequences) for i in range(max(0, -lo), len(seq) - max(0, hi))]
        self.items = items[::self.items_every]
        if not self.items:
            raise ValueError(f"{what}: no usable frames (sequences: {[s.name for s in self.sequences]}, lengths "
                             f"{[len(s) for s in self.sequences]}, frame_ids {self.frame_ids}, step {self.frame_step})")

    def __len__(self) -> int:
        return len(self.items)

    def load_rgb(self, seq: Sequence, i: int) -> np.ndarray:
        """(H0, W0, 3) uint8 RGB of frame i."""
        return read_rgb(seq.rgb[i])

    def load_depth(self, seq: Sequence, i: int) -> np.ndarray | None:
        """(H0, W0) float32 metres of frame i, 0 = invalid; None when the sequence has no depth."""
        if seq.depth is None or seq.depth[i] is None:
            return None
        return seq.depth_reader(seq.depth[i])

    def __getitem__(self, index: int) -> dict:
        return self.get_sample(index, np.random.default_rng(None if self.seed is None else (self.seed, index)))

    def get_sample(self, index: int, rng: np.random.Generator) -> dict:
        """Sample ``index`` with augmentation drawn from ``rng`` (the trainer's SeededView passes a seeded one)."""
        if not 0 <= index < len(self.items):
            raise IndexError(index)
        si, i = self.items[index]
        seq = self.sequences[si]
        frames = {f: self.load_rgb(seq, i + f * self.frame_step) for f in self.frame_ids}
        depth = self.load_depth(seq, i) if self.with_depth else None
        poses = None
        if seq.poses is not None:
            poses = {f: seq.poses[i + f * self.frame_step] for f in self.frame_ids}
        do_flip = self.flip and rng.random() < 0.5
        sample = make_sample(frames, seq.K, self.height, self.width, self.num_scales, depth_gt=depth,
                             poses_c2w=poses, color_aug=self.color_aug, flip=do_flip, rng=rng)
        if depth is not None and self.full_res_gt:
            d = np.ascontiguousarray(depth[:, ::-1] if do_flip else depth, dtype=np.float32)
            sample["depth_gt_full"] = torch.from_numpy(d)[None]
        sample["index"] = index
        sample["scene"] = seq.name
        return sample

"""Data plumbing for the trainer: dataset by name, resumable/distributed epoch order, seeded augmentation.

Every sample's randomness (colour jitter, flip) is drawn from ``np.random.default_rng([seed, epoch, index])``, so a
run is reproducible and a resumed run sees exactly the samples and augmentations it would have seen.
"""
from __future__ import annotations

import random

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler
from mi_lib.data.geo_pose import attach_pose_table
from mi_lib.data.registry import get_dataset

__all__ = ["make_dataset", "dataset_kwargs", "EpochSampler", "SeededView", "make_loader", "to_device"]


def make_dataset(cfg, split: str, depth: bool | None = None, protocol=None):
    """The dataset named by ``cfg.data.name`` for ``split`` (train | val | test), in the common sample layout: the
    config turned into :func:`mi_lib.data.registry.get_dataset`'s keywords (the one dataset factory).

    ``depth``: read the GT depth files ("depth_gt"). Default: only for val / test, because self-supervised training
    never uses them (a missing or wrongly encoded depth PNG then cannot stop a training run); pass ``depth=True`` to
    score or supervise on the training frames (``evaluate --split train``, ``upper_bound``). The synthetic world
    renders its depth in memory and always has it. ``protocol``: the evaluation protocol
    (:func:`mi_lib.data.registry.get_protocol`) whose ``input_crop`` region the dataset must feed (NYUv2's test
    images); None keeps the dataset's default, which is the default protocol's. With
    ``model.recipe.pose_init = "geometry"`` a synthetic dataset gets its geometric initial poses
    (:func:`mi_lib.data.geo_pose.attach_pose_table`).
    """
    ds = get_dataset(cfg.data.name, root=cfg.data.root or None, split=split, height=cfg.data.height,
                     width=cfg.data.width, frame_ids=tuple(cfg.model.frame_ids),
                     **dataset_kwargs(cfg, split, depth, protocol))
    rec = cfg.model.recipe
    if rec.pose_init == "geometry" and len(cfg.model.frame_ids) > 1 and hasattr(ds, "init_poses"):
        # the samples carry ("T_geo", f): the model's initial pose (mi_lib/data/geo_pose.py), once per world, cached;
        # translation at train.known_speed when set, else the world's own speed
        attach_pose_table(ds, rec.pose_init_upscale, cfg.train.known_speed or None)
    return ds


def dataset_kwargs(cfg, split: str, depth: bool | None = None, protocol=None) -> dict:
    """The class keywords :func:`make_dataset` derives from ``cfg`` for ``split``: pyramid levels, augmentation on
    the training split only, the synthetic world's size / trajectory / seed, GT-depth reading, the protocol's input
    region; ``cfg.data.extra`` last, so it overrides any of them."""
    d, train = cfg.data, split == "train"
    kw = {"num_scales": len(cfg.model.scales), "color_aug": d.color_aug and train, "flip": d.flip and train}
    if d.name == "synthetic":
        kw.update(num_scenes=d.num_scenes if train else d.val_scenes, mode=d.mode, seed=cfg.world_seed, cache=d.cache,
                  room_scale=tuple(d.room_scale),
                  frames_per_scene=d.frames_per_scene if train or not d.diagnostics.val_frames_per_scene
                  else d.diagnostics.val_frames_per_scene)
    elif d.name != "folder":  # a video / image folder has no depth to read
        kw["load_depth"] = not train if depth is None else bool(depth)
    if protocol is not None and protocol.input_crop is not None:
        kw["input_crop"] = protocol.input_crop
    return {**kw, **d.extra}


class EpochSampler(Sampler):
    """Shuffled order per epoch from (seed, epoch), sharded over ``world`` ranks, starting ``skip`` samples in."""

    def __init__(self, n: int, seed: int = 0, world: int = 1, rank: int = 0):
        self.n, self.seed, self.world, self.rank = n, seed, world, rank
        self.epoch, self.skip = 0, 0

    def set_epoch(self, epoch: int, skip: int = 0) -> None:
        self.epoch, self.skip = epoch, max(0, skip)

    def _order(self) -> list:
        g = torch.Generator().manual_seed(self.seed * 100003 + self.epoch)
        perm = torch.randperm(self.n, generator=g).tolist()
        per_rank = self.n // self.world  # drop the remainder so every rank takes the same number of steps
        return perm[self.rank * per_rank:(self.rank + 1) * per_rank]

    def __iter__(self):
        return iter(self._order()[self.skip:])

    def __len__(self) -> int:
        return self.n // self.world


class SeededView(Dataset):
    """Wraps a dataset so sample i of epoch e is drawn with ``default_rng([seed, e, i])``.

    Datasets that take an explicit generator implement ``get_sample(index, rng)``; for others the global NumPy,
    Python and torch generators are seeded before ``dataset[index]``.
    """

    def __init__(self, dataset, epoch: int, seed: int):
        self.dataset, self.epoch, self.seed = dataset, epoch, seed

    def __len__(self):
        return len(self.dataset)

    def __getitem__(self, i):
        rng = np.random.default_rng([self.seed, self.epoch, int(i)])
        if hasattr(self.dataset, "get_sample"):
            return self.dataset.get_sample(int(i), rng)
        s = int(rng.integers(2 ** 31))
        np.random.seed(s), random.seed(s), torch.manual_seed(s)
        return self.dataset[int(i)]


def make_loader(dataset, sampler, batch_size: int, num_workers: int, epoch: int, seed: int):
    return DataLoader(SeededView(dataset, epoch, seed), batch_size=batch_size, sampler=sampler,
                      num_workers=num_workers, drop_last=True, persistent_workers=False,
                      pin_memory=torch.cuda.is_available(),
                      generator=torch.Generator().manual_seed(seed * 7919 + epoch))  # keeps the global RNG untouched


def to_device(batch: dict, device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}

"""SyntheticDataset: rendered-on-the-fly furnished rooms with exact GT (MonoIndoor Sec. 1's two indoor challenges in a
controlled world: depth range varying ~5x across scenes, and hand-held rotation; the sample layout of Sec. 3.1).

Scenes: scene i of a split is ``make_scene(scene_seed(seed, split, i), t=size_schedule(i))``; the train / val / test
splits draw from disjoint seed streams, and the size schedule 0, 1, 0.5, 0.25, ... makes every split with >= 2 scenes
span bathroom to hall. Each scene has one trajectory of ``frames_per_scene`` kept frames.

Indexing: item ``index`` is (scene ``index // n``, target frame ``first + index % n``) with ``first = -min(frame_ids)``
and ``n = frames_per_scene - (max(frame_ids) - min(frame_ids))`` targets per scene, so every source frame exists.
Frame ids are offsets in *kept* frames (a kept frame is every ``stride``-th rendered frame).

Augmentation: ``color_aug`` jitters ("color_aug", f, s) only (p = 0.5, same parameters for all frames of a sample);
``flip`` mirrors the whole sample with p = 0.5 through ``make_sample``: images and depth are flipped, K's principal
point becomes cx' = W - 1 - cx, and the GT pose becomes F T F with F = diag(-1, 1, 1, 1), so warping the flipped
source with the flipped depth and pose still reproduces the flipped target.

Caching: rendering is deterministic, so rendered frames ((H, W, 3) uint8 RGB, (H, W) float32 depth) may be kept in an
in-memory LRU cache (``cache=True`` unbounded, an int = at most that many frames, False = none). Each DataLoader
worker holds its own cache.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
import torch

from mi_lib.data.common import check_resolution, make_sample
from mi_lib.data.synthetic.render import default_intrinsics, render_torch
from mi_lib.data.synthetic.scene import SPLITS, Scene, make_scene, scene_seed, size_schedule
from mi_lib.data.synthetic.trajectory import MODES, Trajectory, make_trajectory

__all__ = ["SyntheticDataset", "DEFAULT_NUM_SCENES", "DEFAULT_FRAMES"]

DEFAULT_NUM_SCENES = {"train": 16, "val": 4, "test": 4}
DEFAULT_FRAMES = 40


def _positive_int(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
        raise ValueError(f"{name} must be a positive integer; got {v!r}")
    return int(v)


class SyntheticDataset(torch.utils.data.Dataset):
    """Torch Dataset of samples in the common layout (see ``mi_lib.data.common``) rendered from synthetic rooms.

    Args:
        split: "train" | "val" | "test" (disjoint scenes).
        num_scenes: scenes in the split (None: 16 train, 4 val, 4 test).
        frames_per_scene: kept frames per scene's trajectory (None: 40); must exceed the span of ``frame_ids``.
        height, width: image size, positive multiples of 32. K is the NYU-like default scaled to it.
        mode: trajectory mode "handheld" | "mav" | "driving".
        frame_ids: target 0 and source offsets in kept frames, e.g. (0, -1, 1).
        num_scales: pyramid levels.
        color_aug, flip: augmentation (module docstring).
        seed: world seed (scenes, trajectories).
        stride, trans_per_frame, rot_per_frame, exposure_std: trajectory parameters (see ``make_trajectory``;
            None = the mode's default).
        cache: in-memory cache of rendered frames: True (all), False (none) or the max number of frames.
        aug_seed: seeds the per-item augmentation generator (None = fresh entropy per item).
        device: torch device the renderer runs on (samples are returned on the CPU).
        room_scale: (small, large) factors on the rooms' floor extents (``make_scene``; (1, 1): the default world).
    Items: dict with ("color", f, s), ("color_aug", f, s), ("K", s), ("inv_K", s), "depth_gt" (1, H, W) metres,
        ("T_gt", f) (4, 4) T_src_tgt for f != 0, "index" int, "scene" str; ("T_geo", f) (4, 4) the geometric
        initial pose when ``init_poses`` is set (:func:`mi_lib.data.geo_pose.attach_pose_table`).
    """

    def __init__(self, split: str = "train", num_scenes: int | None = None, frames_per_scene: int | None = None,
                 height: int = 96, width: int = 128, mode: str = "handheld", frame_ids=(0, -1, 1), num_scales: int = 4,
                 color_aug: bool = False, flip: bool = False, seed: int = 0, stride: int | None = None,
                 trans_per_frame: float | None = None, rot_per_frame: float | None = None,
                 exposure_std: float = 0.03, cache: bool | int = True, aug_seed: int | None = None, device="cpu",
                 room_scale: tuple = (1.0, 1.0)):
        if split not in SPLITS:
            raise ValueError(f"split must be one of {tuple(SPLITS)}; got {split!r}")
        if mode not in MODES:
            raise ValueError(f"unknown trajectory mode {mode!r}; expected one of {MODES}")
        check_resolution(height, width)
        self.num_scenes = _positive_int("num_scenes", DEFAULT_NUM_SCENES[split] if num_scenes is None else num_scenes)
        self.frames_per_scene = _positive_int("frames_per_scene",
                                              DEFAULT_FRAMES if frames_per_scene is None else frames_per_scene)
        self.frame_ids = tuple(int(f) for f in frame_ids)
        if 0 not in self.frame_ids:
            raise ValueError(f"frame_ids must contain 0 (the target); got {tuple(frame_ids)}")
        span = max(self.frame_ids) - min(self.frame_ids)
        if self.frames_per_scene <= span:
            raise ValueError(f"frames_per_scene={self.frames_per_scene} is too few for frame_ids {self.frame_ids}: "
                             f"need at least {span + 1} frames per scene")
        self.split, self.mode, self.seed = split, mode, int(seed)
        self.height, self.width, self.num_scales = int(height), int(width), _positive_int("num_scales", num_scales)
        self.color_aug, self.flip, self.aug_seed, self.device = bool(color_aug), bool(flip), aug_seed, device
        self.room_scale = tuple(float(v) for v in room_scale)
        self.traj_kwargs = dict(stride=stride, trans_per_frame=trans_per_frame, rot_per_frame=rot_per_frame,
                                exposure_std=exposure_std)
        self.K = default_intrinsics(self.height, self.width)  # (3, 3) at (height, width)
        self.first = -min(self.frame_ids)
        self.targets_per_scene = self.frames_per_scene - span
        self.cache_size = None if cache is True else int(cache)
        self._frames: OrderedDict = OrderedDict()
        self._scenes: dict = {}
        self._trajs: dict = {}
        # (len, n_src, 4, 4) T_src_tgt per item and source (mi_lib.data.geo_pose.attach_pose_table), or None
        self.init_poses = None
        self.trajectory(0)  # validate the trajectory parameters now, not inside a DataLoader worker

    # ---------------------------------------------------------------------------------------------- world
    def scene_name(self, i: int) -> str:
        return f"{self.split}-{i:03d}"

    def scene_seed(self, i: int) -> int:
        return scene_seed(self.seed, self.split, i)

    def scene(self, i: int) -> Scene:
        """The i-th scene of the split (built lazily, kept)."""
        if not 0 <= i < self.num_scenes:
            raise IndexError(f"scene {i} out of range [0, {self.num_scenes})")
        if i not in self._scenes:
            self._scenes[i] = make_scene(self.scene_seed(i), t=size_schedule(i), name=self.scene_name(i),
                                         room_scale=self.room_scale)
        return self._scenes[i]

    def trajectory(self, i: int) -> Trajectory:
        """The kept-frame trajectory of scene i."""
        if i not in self._trajs:
            self._trajs[i] = make_trajectory(self.scene(i), self.mode, self.frames_per_scene, seed=self.seed,
                                             **self.traj_kwargs)
        return self._trajs[i]

    def frame(self, i: int, k: int):
        """Kept frame k of scene i -> ((H, W, 3) uint8 RGB, (H, W) float32 z-depth metres, 0 = invalid)."""
        key = (i, k)
        hit = self._frames.get(key)
        if hit is not None:
            self._frames.move_to_end(key)
            return hit
        traj = self.trajectory(i)
        if not 0 <= k < len(traj):
            raise IndexError(f"frame {k} out of range [0, {len(traj)}) of scene {i}")
        out = render_torch(self.scene(i), traj.poses[k], self.K, self.height, self.width, float(traj.exposure[k]),
                           self.device)
        rgb = (out["rgb"].cpu().numpy() * 255 + 0.5).astype(np.uint8)  # numpy: single-threaded, no contention
        depth = out["depth"].cpu().numpy()
        if self.cache_size is None or self.cache_size > 0:
            self._frames[key] = (rgb, depth)
            if self.cache_size is not None and len(self._frames) > self.cache_size:
                self._frames.popitem(last=False)
        return rgb, depth

    def pose(self, i: int, k: int) -> np.ndarray:
        """(4, 4) float64 camera-to-world pose of kept frame k of scene i."""
        return self.trajectory(i).poses[k]

    # --------------------------------------------------------------------------------------------- indexing
    def __len__(self) -> int:
        return self.num_scenes * self.targets_per_scene

    def locate(self, index: int) -> tuple[int, int]:
        """Item index -> (scene index, target kept-frame index)."""
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range [0, {len(self)})")
        si, j = divmod(int(index), self.targets_per_scene)
        return si, self.first + j

    def __getitem__(self, index: int) -> dict:
        seed = None if self.aug_seed is None else (self.aug_seed, index)
        return self.get_sample(index, np.random.default_rng(seed))

    def get_sample(self, index: int, rng: np.random.Generator | None = None) -> dict:
        """Item ``index`` with its augmentation (flip, colour jitter) drawn from ``rng`` (reproducible training:
        ``mi_lib.data.loader.SeededView`` passes ``default_rng([seed, epoch, index])``)."""
        rng = np.random.default_rng() if rng is None else rng
        si, k = self.locate(index)
        frames, depth = {}, None
        for f in self.frame_ids:
            rgb, d = self.frame(si, k + f)
            frames[f] = rgb
            if f == 0:
                depth = d
        poses = {f: self.pose(si, k + f) for f in self.frame_ids}
        do_flip = self.flip and rng.random() < 0.5
        init = None
        if self.init_poses is not None:  # the geometric initial poses (model.recipe.pose_init = "geometry")
            init = dict(zip([f for f in self.frame_ids if f != 0], self.init_poses[index]))
        sample = make_sample(frames, self.K, self.height, self.width, self.num_scales, depth_gt=depth,
                             poses_c2w=poses, color_aug=self.color_aug, flip=do_flip, rng=rng, init_poses=init)
        sample["index"] = int(index)
        sample["scene"] = self.scene_name(si)
        return sample

    def __repr__(self) -> str:
        return (f"SyntheticDataset(split={self.split!r}, num_scenes={self.num_scenes}, frames_per_scene="
                f"{self.frames_per_scene}, {self.height}x{self.width}, mode={self.mode!r}, frame_ids={self.frame_ids}, "
                f"seed={self.seed}, items={len(self)})")

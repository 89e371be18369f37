"""Lesson data that several lesson modules share, one copy each (no lesson module imports another's private names).

* :func:`count_parameters` - trainable parameters of a module (the size tables of notebooks 04, 05, 06).
* :func:`image_array` - a batch-of-one image or map tensor as the array ``imshow`` takes (notebooks 01, 02, 03).
* :func:`sample_pair` - a dataset sample in the library's sample layout (``("color", f, 0)``, ``("K", 0)``,
  ``("T_gt", f)``, ``"depth_gt"``) as a (target, source) pair, batch of one (notebooks 01, 06, 08).
* :func:`load_rooms`, :func:`room_stats`, :func:`valid_depths`, :data:`ROOM_NAMES`, :data:`ROOM_COLORS` - the
  smallest and the largest synthetic room with GT depth (notebooks 04, 05).
"""
from __future__ import annotations

import numpy as np
import torch

from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.evaluate.figures import to_hwc

__all__ = ["count_parameters", "image_array", "sample_pair", "load_rooms", "room_stats", "valid_depths",
           "ROOM_NAMES", "ROOM_COLORS"]

ROOM_NAMES = ("bathroom", "hall")  # synthetic scenes 0 (size t = 0) and 1 (t = 1) of every split
ROOM_COLORS = {"bathroom": "tab:blue", "hall": "tab:orange"}  # one colour per room in every lesson's figures


def count_parameters(module: torch.nn.Module) -> int:
    """Number of parameters of ``module`` (all of them; the course's networks freeze none)."""
    return int(sum(p.numel() for p in module.parameters()))


def image_array(x) -> np.ndarray:
    """(1, 3, H, W) or (3, H, W) image tensor -> (H, W, 3) float array clipped to [0, 1]; (1, 1, H, W) map (error,
    depth, mask) -> (H, W) array, values unchanged (:func:`mi_lib.evaluate.figures.to_hwc`)."""
    a = to_hwc(x)
    return np.clip(a, 0, 1) if a.ndim == 3 else a


def sample_pair(sample: dict, source: int = 1) -> dict:
    """The target and source frame ``source`` of one dataset sample (the library's sample layout), batch of one.

    Returns {"target", "source": (1, 3, H, W) in [0, 1]; "depth": (1, 1, H, W) GT depth of the target, metres, 0 =
    invalid; "K", "inv_K": (1, 4, 4) at scale 0; "T_gt": (1, 4, 4) GT T_src_tgt (target-camera points to the
    source camera)}.
    """
    return {"target": sample[("color", 0, 0)][None], "source": sample[("color", source, 0)][None],
            "depth": sample["depth_gt"][None], "K": sample[("K", 0)][None], "inv_K": sample[("inv_K", 0)][None],
            "T_gt": sample[("T_gt", source)][None]}


def load_rooms(height: int = 96, width: int = 128, num_frames: int = 4, split: str = "test", seed: int = 0,
               candidates: int = 16, frame_step: int = 2, mode: str = "handheld") -> dict:
    """Frames of the smallest and largest synthetic rooms: scenes 0 (bathroom, t = 0) and 1 (hall, t = 1) of ``split``.

    Of ``candidates`` kept frames ``frame_step`` apart along each room's trajectory (``mode``), the ``num_frames``
    with the largest median GT depth are kept (views looking across the room rather than at a nearby wall), in
    trajectory order. Returns {"bathroom" | "hall": {"images": (F, 3, H, W) float [0, 1], "depths": (F, 1, H, W)
    metres, "frames": kept-frame indices, "size": (3,) room extents m, "scene": name}}.
    """
    if not 1 <= num_frames <= candidates:
        raise ValueError(f"need 1 <= num_frames <= candidates; got {num_frames}, {candidates}")
    n = (candidates - 1) * frame_step + 1
    ds = SyntheticDataset(split, num_scenes=2, frames_per_scene=max(n, 2), height=height, width=width, seed=seed,
                          frame_ids=(0,), mode=mode)
    rooms = {}
    for i, name in enumerate(ROOM_NAMES):
        ks = list(range(0, n, frame_step))
        frames = [ds.frame(i, k) for k in ks]
        med = [np.median(d[d > 0]) for _, d in frames]
        keep = sorted(np.argsort(med)[::-1][:num_frames].tolist())
        ims = [torch.from_numpy(frames[j][0]).permute(2, 0, 1).float() / 255.0 for j in keep]
        deps = [torch.from_numpy(frames[j][1])[None] for j in keep]
        rooms[name] = {"images": torch.stack(ims), "depths": torch.stack(deps), "frames": [ks[j] for j in keep],
                       "size": ds.scene(i).size.copy(), "scene": ds.scene_name(i)}
    return rooms


def valid_depths(depths) -> np.ndarray:
    """The valid (> 0) values of a depth tensor or array of any shape, as a flat float64 array (metres)."""
    d = depths.numpy() if hasattr(depths, "numpy") else np.asarray(depths)
    return d[d > 0].astype(np.float64)


def room_stats(rooms: dict) -> dict:
    """{room: {"min", "median", "p95", "max"}} of the valid GT depth over all its frames (:func:`load_rooms`),
    metres."""
    out = {}
    for name, r in rooms.items():
        d = valid_depths(r["depths"])
        out[name] = {"min": float(d.min()), "median": float(np.median(d)), "p95": float(np.percentile(d, 95)),
                     "max": float(d.max())}
    return out

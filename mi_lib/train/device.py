"""Where a training run computes: the device (``train.device``), this process's rank under ``torchrun`` (one GPU
per rank) and the precision of ``train.amp`` (float16 autocast + loss scaler on CUDA, bfloat16 on the CPU; depth,
poses, warps and losses stay float32, mi_lib/model.py "Precision"). Used by mi_lib/train/loop.py and mi_lib/experiments/bench.py.
"""
from __future__ import annotations

import os

import torch
import torch.distributed as dist

__all__ = ["pick_device", "dist_info", "run_device", "amp_dtype", "amp_context", "amp_scaler"]


def pick_device(name: str) -> torch.device:
    """``train.device`` -> a torch device ("auto": CUDA when available); ValueError for CUDA on a machine without."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("train.device=cuda was asked for but no CUDA device is available")
    return torch.device(name)


def dist_info() -> tuple[int, int, int]:
    """(world size, rank, local rank) from torchrun's environment; (1, 0, 0) in a plain process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return world, int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))


def run_device(tc):
    """(device, autocast dtype or None, world size, rank) of this process for the run settings ``tc``
    (``cfg.train``): joins the process group under torchrun (nccl on GPUs, gloo on CPUs), one GPU per local rank,
    ``train.threads`` CPU threads."""
    world, rank, local_rank = dist_info()
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    device = pick_device(tc.device)
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    half = amp_dtype(device, tc.amp)
    if tc.threads and device.type == "cpu":
        torch.set_num_threads(tc.threads)
    return device, half, world, rank


def amp_dtype(device: torch.device, amp: bool):
    """The autocast dtype of ``train.amp`` on ``device``, or None when off: float16 on CUDA (with a GradScaler),
    bfloat16 on the CPU (float32's range: no scaler; the same autocast path, so it can be checked without a GPU).
    Depth, poses, warps and losses stay float32 either way (mi_lib/model.py "Precision"). ValueError on another
    device type."""
    if not amp:
        return None
    if device.type not in ("cuda", "cpu"):
        raise ValueError(f"train.amp=true runs on cuda (float16) or cpu (bfloat16), not {device.type!r}; "
                         f"set train.amp=false")
    return torch.float16 if device.type == "cuda" else torch.bfloat16


def amp_context(device: torch.device, dtype):
    """``torch.autocast`` of ``dtype`` (:func:`amp_dtype`) on ``device``; a no-op context when ``dtype`` is None."""
    return torch.autocast(device.type, dtype=dtype, enabled=dtype is not None)


def amp_scaler(dtype) -> torch.amp.GradScaler:
    """The loss scaler of autocast ``dtype``: active for float16 only (bfloat16 and float32 need no scaling)."""
    return torch.amp.GradScaler("cuda", enabled=dtype == torch.float16)

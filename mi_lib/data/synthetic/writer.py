"""Write synthetic sequences to disk in the 7-Scenes layout (MonoIndoor Sec. 4.1 evaluates on 7-Scenes; the same
reader, ``mi_lib.data.sevenscenes``, then serves synthetic and real data).

Layout under ``out_dir``::

    seq-01/frame-000000.color.png   8-bit RGB
    seq-01/frame-000000.depth.png   uint16 millimetres, 0 = invalid (depth beyond 65.534 m is clipped)
    seq-01/frame-000000.pose.txt    4x4 camera-to-world T_w_c
    seq-01/camera-intrinsics.txt    3x3 K at the written resolution
    TrainSplit.txt | ValSplit.txt | TestSplit.txt   "sequence1", "sequence2", ...
    synthetic.json                  the manifest: generation parameters and the sequences (written last)

Each sequence is rendered into a hidden ``.seq-XX.partial`` folder and renamed to ``seq-XX`` only when complete, so an
interrupted run never leaves a folder that looks complete (the reader refuses ``.partial`` folders). The whole write
is bracketed by ``.synthetic.incomplete.json`` (written first, removed after the manifest): while it is there the
reader, ``mi_lib.data.sevenscenes``, refuses the folder, so a killed write (or a killed ``overwrite`` that replaced
only some sequences) is never read back as a dataset. With ``overwrite``, ``seq-XX`` folders that an earlier write
listed in its manifest (or marker) and this one does not make are removed; no other folder is touched.
"""
from __future__ import annotations

import collections
import contextlib
import json
import os
import re
import shutil
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from mi_lib.data.common import check_resolution
from mi_lib.data.io import write_text
from mi_lib.data.layout import SYNTHETIC_INCOMPLETE, SYNTHETIC_MANIFEST
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.render import limit_cpu_threads
from mi_lib.data.synthetic.scene import SPLITS
from mi_lib.data.synthetic.trajectory import MODES

__all__ = ["write_sequences", "SPLIT_FILES", "sequence_dir_name"]

SPLIT_FILES = {"train": "TrainSplit.txt", "val": "ValSplit.txt", "test": "TestSplit.txt"}
WORKERS = 2      # threads that render and write frames (torch and cv2 release the GIL; one CPU thread each)
MAX_PENDING = 4  # frames handed to the workers and not yet written (bounded memory)


def sequence_dir_name(i: int) -> str:
    """0-based sequence index -> 7-Scenes folder name ``seq-01``, ``seq-02``, ..."""
    return f"seq-{i + 1:02d}"


def _owned(out_dir: str) -> tuple[set, str | None]:
    """The ``seq-XX`` names an earlier write into ``out_dir`` made (its manifest's and unfinished marker's
    ``sequences``) and its split; an unreadable file counts as none (nothing will be deleted on its word)."""
    names, split = set(), None
    for fname in (SYNTHETIC_MANIFEST, SYNTHETIC_INCOMPLETE):
        try:
            with open(os.path.join(out_dir, fname)) as fh:
                meta = json.load(fh)
            names |= {n for n in meta.get("sequences", ()) if re.fullmatch(r"seq-\d{2,}", str(n))}
            split = split or meta.get("split")
        except (OSError, ValueError, AttributeError):
            continue
    return names, split


def _remove_stale(out_dir: str, owned: set, names: list, old_split: str | None, split: str) -> None:
    """Remove the sequence folders (and split file) of an earlier write that this write (``names``) did not replace."""
    for n in sorted(owned - set(names)):
        shutil.rmtree(os.path.join(out_dir, n), ignore_errors=True)
    if old_split in SPLIT_FILES and old_split != split:
        with contextlib.suppress(FileNotFoundError):
            os.remove(os.path.join(out_dir, SPLIT_FILES[old_split]))


def _fmt_matrix(M: np.ndarray) -> str:
    return "\n".join(" ".join(f"{v:.10e}" for v in row) for row in np.asarray(M, dtype=np.float64)) + "\n"


def _write_png(path, img):
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(path, img):
        raise OSError(f"could not write {path}")


def write_sequences(out_dir, num_scenes: int, frames: int, height: int, width: int, mode: str = "handheld",
                    seed: int = 0, split: str = "train", stride: int | None = None,
                    trans_per_frame: float | None = None, rot_per_frame: float | None = None,
                    exposure_std: float = 0.03, overwrite: bool = False, progress: bool = True) -> list[str]:
    """Render ``num_scenes`` sequences of ``frames`` kept frames at (height, width) into ``out_dir``.

    The frames are exactly those of ``SyntheticDataset(split, num_scenes, frames, height, width, mode, seed=seed,
    stride=..., ...)``: reading them back with ``SevenScenesDataset(out_dir, height=height, width=width)`` gives
    the same samples up to 8-bit colour (lossless) and 1 mm depth quantisation.

    Raises:
        ValueError: non-positive counts, a size that is not a positive multiple of 32, unknown mode or split, or an
            existing complete sequence folder without ``overwrite``.
    Returns:
        the written sequence folders.
    """
    for name, v in (("num_scenes", num_scenes), ("frames", frames)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    check_resolution(height, width)
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; expected one of {MODES}")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {tuple(SPLITS)}")
    out_dir = os.fspath(out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"output path exists and is not a folder: {out_dir}")
    names = [sequence_dir_name(i) for i in range(num_scenes)]
    existing = [n for n in names if os.path.exists(os.path.join(out_dir, n))]
    if existing and not overwrite:
        raise ValueError(f"{os.path.join(out_dir, existing[0])} already exists ({len(existing)} of {num_scenes} "
                         f"sequence folders); choose another output folder or pass overwrite=True (--overwrite)")
    ds = SyntheticDataset(split, num_scenes, frames, height, width, mode, frame_ids=(0,), seed=seed, stride=stride,
                          trans_per_frame=trans_per_frame, rot_per_frame=rot_per_frame, exposure_std=exposure_std,
                          cache=False)
    owned, old_split = _owned(out_dir) if os.path.isdir(out_dir) else (set(), None)
    marker = os.path.join(out_dir, SYNTHETIC_INCOMPLETE)
    write_text(marker, json.dumps({"generator": "mi_lib.data.synthetic.writer.write_sequences", "split": old_split or split,
                                   "sequences": sorted(owned | set(names))}) + "\n")  # the reader refuses until done
    from tqdm.auto import tqdm
    bar = tqdm(total=num_scenes * frames, desc=f"synthetic {split} ({mode})", unit="frame", disable=not progress)
    try:  # one torch CPU thread per worker, set once here (render_torch's own limit then changes nothing)
        with limit_cpu_threads(1, ds.device), ThreadPoolExecutor(WORKERS, thread_name_prefix="synthetic") as pool:
            written = [_write_sequence(ds, i, name, out_dir, frames, bar, pool) for i, name in enumerate(names)]
    finally:
        bar.close()
    _remove_stale(out_dir, owned, names, old_split, split)
    write_text(os.path.join(out_dir, SPLIT_FILES[split]), "".join(f"sequence{i + 1}\n" for i in range(num_scenes)))
    meta = {"generator": "mi_lib.data.synthetic.writer.write_sequences", "split": split, "mode": mode, "seed": int(seed),
            "num_scenes": int(num_scenes), "frames": int(frames), "height": int(height), "width": int(width),
            "stride": ds.trajectory(0).stride, "trans_per_frame": ds.trajectory(0).trans_per_frame,
            "rot_per_frame": ds.trajectory(0).rot_per_frame, "exposure_std": exposure_std,
            "sequences": {n: {"scene": ds.scene_name(i), "scene_seed": ds.scene_seed(i),
                              "room_size_m": [round(float(x), 4) for x in ds.scene(i).size]}
                          for i, n in enumerate(names)}}
    write_text(os.path.join(out_dir, SYNTHETIC_MANIFEST), json.dumps(meta, indent=1) + "\n")  # last: complete
    os.remove(marker)
    return written


def _write_frame(ds, i: int, k: int, stem: str) -> None:
    """Render kept frame k of sequence i of ``ds`` into its three files: ``stem.color.png`` (H, W, 3) uint8 RGB,
    ``stem.depth.png`` uint16 mm (z-depth rounded, clipped to 65.534 m; 0 stays invalid), ``stem.pose.txt`` the
    (4, 4) camera-to-world T_w_c."""
    rgb, depth = ds.frame(i, k)
    pose = ds.pose(i, k)
    mm = np.clip(np.round(depth.astype(np.float64) * 1000.0), 0, 65534).astype(np.uint16)
    _write_png(stem + ".color.png", rgb)
    _write_png(stem + ".depth.png", mm)
    with open(stem + ".pose.txt", "w") as fh:
        fh.write(_fmt_matrix(pose))


def _write_sequence(ds, i: int, name: str, out_dir: str, frames: int, bar, pool) -> str:
    """Render sequence ``i`` of ``ds`` into ``out_dir/.name.partial``, then swap it in as ``out_dir/name``.

    The frames render and are written in ``pool``'s threads (at most ``MAX_PENDING`` in flight), frame 0 first: it
    builds the scene's textures and tensors, which the others share. All frames are on disk, and a failed one has
    raised here, before the folder is swapped in.
    """
    final = os.path.join(out_dir, name)
    tmp = os.path.join(out_dir, f".{name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)  # leftovers of an interrupted run
    os.makedirs(tmp)
    with open(os.path.join(tmp, "camera-intrinsics.txt"), "w") as fh:
        fh.write(_fmt_matrix(ds.K))
    pending = collections.deque()
    try:
        for k in range(frames):
            pending.append(pool.submit(_write_frame, ds, i, k, os.path.join(tmp, f"frame-{k:06d}")))
            while pending and (k == 0 or len(pending) > MAX_PENDING or pending[0].done()):
                pending.popleft().result()  # re-raises a failed frame
                bar.update(1)
        while pending:
            pending.popleft().result()
            bar.update(1)
    finally:
        for f in pending:  # an error or Ctrl-C: drop the frames not yet written (the folder stays .partial)
            f.cancel()
    if os.path.exists(final):  # overwrite: swap in the new folder, then remove the old one
        old = os.path.join(out_dir, f".{name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)
    return final

"""Download and prepare NYU Depth v2 for MonoIndoor (Sec. 4.2): raw training scenes and the 654 labelled test images.

    python data_scripts/prepare_nyu.py --root data/nyu --download            # labelled .mat + splits.mat (2.8 GB)
    python data_scripts/prepare_nyu.py --root data/nyu --download-raw bedrooms_part1 kitchens_part1 ...
    python data_scripts/prepare_nyu.py --root data/nyu                       # prepare root/raw/* -> root/train/*
    python data_scripts/prepare_nyu.py --root data/nyu --splits-only         # (re)write the train / val lists only

Raw parts (``--download-raw``) are checked against the ``<part>.md5`` published beside each ``<part>.zip`` (fetched
first); a mismatch is one error and the part is not kept. Training: every raw scene folder under ``--raw`` (default
``root/raw``) whose scene is not among the test images' scenes (the official split: scenes of ``testNdxs`` in
splits.mat) is synchronised (depth->nearest RGB), subsampled ``--every`` 10 frames, undistorted with the toolbox's RGB
intrinsics/distortion, cropped ``--crop`` 16 px per side (608x448, principal point shifted) and written as
``root/train/<scene>/<NNNNNN>.png`` with ``K.txt``; ``frames.txt`` is written last and marks the scene complete.
Re-runs skip finished frames and scenes. Every file is atomic.

Validation: the paper holds out 33 of the 335 training sequences ("official training and validation splits ... 302
and 33 sequences", Sec. 4.2) without listing them, and no public list of those 33 was found (P2Net and StructDepth
validate on the test images). :func:`choose_val_scenes` therefore picks them deterministically: whole rooms (a room's
``a``/``b`` parts together, so no room is in both splits) in the order of ``md5("monoindoor-val:" + room)``, until 33
sequences (``round(n * 33 / 335)`` for n prepared sequences, at least 1 from 2 on). ``root/val_scenes.txt`` lists them,
``root/train_scenes.txt`` the others; both cover every prepared scene under ``root/train``.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import re
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from download import cli, download, extract  # noqa: E402

from mi_lib.data.io import read_rgb, write_png, write_text  # noqa: E402
from mi_lib.data.nyu import (EDGE_CROP, RGB_DIST, RGB_K, TRAIN_LIST, VAL_LIST, list_scene_frames, prepared_scenes,
                             scene_base, undistort_rgb)
from mi_lib.data.nyu_labeled import LabeledMat, read_split_indices

# Host of every NYU Depth v2 file, as linked from the dataset page https://cs.nyu.edu/~fergus/datasets/nyu_depth_v2.html
# (formerly https://cs.nyu.edu/~silberman/datasets/nyu_depth_v2.html): nyu_depth_v2/<file> for the labelled .mat and
# the raw parts (each with <part>.md5 beside it, "<md5>  <file>"), indoor_seg_sup/splits.mat for the official
# 795 / 654 train / test indices. The files publish no other checksum.
BASE = "http://horatio.cs.nyu.edu/mit/silberman"
FILES = {"nyu_depth_v2_labeled.mat": "nyu_depth_v2/nyu_depth_v2_labeled.mat",  # file -> its path under BASE
         "splits.mat": "indoor_seg_sup/splits.mat"}
#: The 38 raw-scene archives ("raw_parts" of the dataset page), ~428 GB in all. One public download script lists
#: dining_rooms_part3/4 and no classrooms instead; not confirmed against the live page (no access here).
RAW_PARTS = (["basements", "cafe", "classrooms", "furniture_stores", "home_offices", "libraries", "office_kitchens",
              "playrooms", "reception_rooms", "studies", "study_rooms"]
             + [f"bathrooms_part{i}" for i in range(1, 5)] + [f"bedrooms_part{i}" for i in range(1, 8)]
             + [f"bookstore_part{i}" for i in range(1, 4)] + [f"dining_rooms_part{i}" for i in range(1, 3)]
             + [f"kitchens_part{i}" for i in range(1, 4)] + [f"living_rooms_part{i}" for i in range(1, 5)]
             + [f"misc_part{i}" for i in range(1, 3)] + [f"offices_part{i}" for i in range(1, 3)])
PAPER_VAL, PAPER_TRAIN_TOTAL = 33, 335  # Sec. 4.2: 302 training + 33 validation sequences
_MD5_RE = re.compile(r"^[0-9a-fA-F]{32}$")


def read_md5(path: str) -> str:
    """The hex digest of an md5sum-style file (``<md5>  <file name>``, first token)."""
    with open(path) as fh:
        tokens = fh.read().split()
    if not tokens or not _MD5_RE.match(tokens[0]):
        raise ValueError(f"{path}: not an md5 checksum file (expected '<32 hex digits>  <file>')")
    return tokens[0].lower()


def download_raw_part(root: str, part: str, base: str = BASE, progress: bool = True) -> str:
    """``root/zips/<part>.zip``, checked against ``<part>.md5`` (downloaded beside it first). Returns the zip."""
    url = f"{base}/nyu_depth_v2/{part}"
    zips = os.path.join(root, "zips")
    md5_file = download(f"{url}.md5", os.path.join(zips, f"{part}.md5"), progress=False)
    try:
        md5 = read_md5(md5_file)
    except ValueError as e:
        os.remove(md5_file)  # e.g. an error page served as the checksum: fetch it again next time
        raise ValueError(f"{e}; removed it, re-run to fetch it again") from None
    return download(f"{url}.zip", os.path.join(zips, f"{part}.zip"), md5=md5, progress=progress)


def is_scene(path: str) -> bool:
    return os.path.isdir(path) and (os.path.isfile(os.path.join(path, "INDEX.txt")) or any(
        n.startswith("r-") and n.endswith(".ppm") for n in os.listdir(path)))


def find_scenes(raw_dir: str) -> list[str]:
    """Raw scene folders under ``raw_dir`` (one or two levels deep: parts unzip as <part>/<scene>/...)."""
    if not os.path.isdir(raw_dir):
        raise FileNotFoundError(f"NYU raw folder not found: {raw_dir} (download parts with --download-raw, or pass "
                                f"--raw DIR)")
    out = []
    for name in sorted(os.listdir(raw_dir)):
        p = os.path.join(raw_dir, name)
        if is_scene(p):
            out.append(p)
        elif os.path.isdir(p):
            out += [os.path.join(p, n) for n in sorted(os.listdir(p)) if is_scene(os.path.join(p, n))]
    return out


def test_scenes(root: str) -> set[str]:
    """Base names of the scenes of the 654 test images (the official split); writes test_files.txt/test_scenes.txt."""
    mat = LabeledMat(os.path.join(root, "nyu_depth_v2_labeled.mat"))
    idx = read_split_indices(os.path.join(root, "splits.mat"), "testNdxs")
    if idx.max() >= len(mat):
        raise ValueError(f"{root}/splits.mat: test index {idx.max() + 1} beyond the {len(mat)} labelled images")
    scenes = mat.scenes()
    names = sorted({scene_base(scenes[i]) for i in idx})
    write_text(os.path.join(root, "test_files.txt"), "".join(f"{i}\n" for i in idx))
    write_text(os.path.join(root, "test_scenes.txt"), "".join(f"{s}\n" for s in names))
    return set(names)


def prepare_scene(scene_dir: str, out_dir: str, every: int = 10, crop: int = EDGE_CROP, skip_bad: bool = False,
                  log=print) -> int:
    """Write the subsampled, undistorted frames of one raw scene. Returns the number of frames."""
    if os.path.isfile(os.path.join(out_dir, "frames.txt")):
        with open(os.path.join(out_dir, "frames.txt")) as fh:
            return sum(1 for ln in fh if ln.strip())
    frames = list_scene_frames(scene_dir)[::every]
    names, seen, K = [], set(), None
    for k, fr in enumerate(frames):
        if fr["rgb"] in seen:  # RGB slower than depth: skip repeated frames
            continue
        seen.add(fr["rgb"])
        name = f"{k:06d}.png"
        out = os.path.join(out_dir, name)
        try:
            img = read_rgb(fr["rgb"], size=(640, 480)) if not os.path.isfile(out) else None
        except ValueError as e:
            if not skip_bad:
                raise
            log(f"skip: {e}")
            continue
        if img is not None:
            und, K = undistort_rgb(img, RGB_K, RGB_DIST, crop)
            write_png(out, und)
        names.append(name)
    if not names:
        raise ValueError(f"{scene_dir}: no usable frame")
    if K is None:
        _, K = undistort_rgb(np.zeros((480, 640, 3), np.uint8), RGB_K, RGB_DIST, crop)
    write_text(os.path.join(out_dir, "K.txt"), "\n".join(" ".join(f"{v:.10g}" for v in row) for row in K) + "\n")
    write_text(os.path.join(out_dir, "frames.txt"), "".join(n + "\n" for n in names))
    return len(names)


def choose_val_scenes(scenes, n_val: int | None = None) -> list[str]:
    """Held-out validation sequences among ``scenes`` (prepared training sequence names), deterministic: whole rooms
    (:func:`scene_base`) in the order of ``md5("monoindoor-val:" + room)``, taken while they fit ``n_val`` sequences
    (default ``round(len(scenes) * 33 / 335)``, at least 1 from 2 sequences on; when no room fits, the first room,
    unless it is the only one). Returns them sorted."""
    scenes = sorted(set(scenes))
    if n_val is None:
        n_val = max(1, round(len(scenes) * PAPER_VAL / PAPER_TRAIN_TOTAL)) if len(scenes) >= 2 else 0
    rooms: dict[str, list[str]] = {}
    for s in scenes:
        rooms.setdefault(scene_base(s), []).append(s)
    order = sorted(rooms, key=lambda r: hashlib.md5(f"monoindoor-val:{r}".encode()).hexdigest())
    val: list[str] = []
    for room in order:
        if len(val) + len(rooms[room]) <= n_val:
            val += rooms[room]
    if not val and n_val and len(rooms) >= 2:  # no room small enough: hold out the first one rather than none
        val = rooms[order[0]]
    return sorted(val)


def write_splits(root: str) -> tuple[list[str], list[str]]:
    """``root/train_scenes.txt`` and ``root/val_scenes.txt`` over every prepared scene of ``root/train``."""
    tdir = os.path.join(root, "train")
    if not os.path.isdir(tdir):
        raise FileNotFoundError(f"{tdir} not found: prepare the training scenes first (prepare_nyu.py --root {root})")
    scenes = prepared_scenes(tdir)
    val = choose_val_scenes(scenes)
    train = [s for s in scenes if s not in set(val)]
    write_text(os.path.join(root, TRAIN_LIST), "".join(n + "\n" for n in train))
    write_text(os.path.join(root, VAL_LIST), "".join(n + "\n" for n in val))
    return train, val


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="data/nyu", help="dataset folder (default data/nyu)")
    p.add_argument("--raw", default=None, help="folder of raw scene folders (default ROOT/raw)")
    p.add_argument("--download", action="store_true", help="fetch nyu_depth_v2_labeled.mat and splits.mat")
    p.add_argument("--download-raw", nargs="*", default=None, metavar="PART",
                   help=f"fetch (md5-checked) and unzip raw parts into ROOT/raw ('all' = {len(RAW_PARTS)} parts, "
                        f"~428 GB)")
    p.add_argument("--base-url", default=BASE, help="NYU file host or a mirror of its layout")
    p.add_argument("--every", type=int, default=10, help="temporal subsampling (default 10)")
    p.add_argument("--crop", type=int, default=EDGE_CROP, help="border crop after undistortion, px per side")
    p.add_argument("--scenes", nargs="*", default=None, help="only these raw scene names")
    p.add_argument("--skip-bad", action="store_true", help="skip undecodable raw frames instead of stopping")
    p.add_argument("--splits-only", action="store_true",
                   help="only (re)write train_scenes.txt / val_scenes.txt from the prepared ROOT/train")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.every < 1 or a.crop < 0:
        raise ValueError(f"--every must be >= 1 and --crop >= 0, got {a.every} and {a.crop}")
    if not a.splits_only:
        fetch(a)
        total = prepare_training(a)
        print(f"prepared {total} frames in {os.path.join(a.root, 'train')}", file=sys.stderr)
    train, val = write_splits(a.root)
    print(f"train: {len(train)} scenes ({TRAIN_LIST}), val: {len(val)} held-out scenes ({VAL_LIST})")
    return 0


def fetch(a) -> None:
    """``--download`` (labelled set) and ``--download-raw`` (md5-checked raw parts, unzipped into the raw folder)."""
    base = a.base_url.rstrip("/")
    if a.download:
        for name, path in FILES.items():
            download(f"{base}/{path}", os.path.join(a.root, name), progress=not a.no_progress)
    if a.download_raw is None:
        return
    parts = RAW_PARTS if a.download_raw in ([], ["all"]) else a.download_raw
    unknown = sorted(set(parts) - set(RAW_PARTS))
    if unknown:
        raise ValueError(f"unknown NYU raw part(s) {', '.join(unknown)}; expected {', '.join(RAW_PARTS)}")
    for part in parts:
        extract(download_raw_part(a.root, part, base, progress=not a.no_progress), a.raw or os.path.join(a.root, "raw"))


def prepare_training(a) -> int:
    """Prepare every raw training scene (or ``--scenes``) into ``root/train``. Returns the number of frames."""
    from tqdm.auto import tqdm
    raw = a.raw or os.path.join(a.root, "raw")
    exclude = test_scenes(a.root)
    print(f"test: {len(exclude)} scenes of the 654 test images excluded from training", file=sys.stderr)
    scenes = find_scenes(raw)
    if a.scenes:
        unknown = sorted(set(a.scenes) - {os.path.basename(s) for s in scenes})
        if unknown:
            raise ValueError(f"unknown NYU raw scene(s) {', '.join(unknown)} (not under {raw})")
        scenes = [s for s in scenes if os.path.basename(s) in a.scenes]
    total = 0
    for s in tqdm(scenes, desc="scenes", disable=a.no_progress):
        name = os.path.basename(s)
        if scene_base(name) not in exclude:
            total += prepare_scene(s, os.path.join(a.root, "train", name), a.every, a.crop, a.skip_bad,
                                   log=lambda m: print(m, file=sys.stderr))
    return total


if __name__ == "__main__":
    cli(main)

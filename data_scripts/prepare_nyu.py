"""Download and prepare NYU Depth v2 for MonoIndoor (Sec. 4.2): raw training scenes and the 654 labelled test images.

    python data_scripts/prepare_nyu.py --root data/nyu --download            # labelled .mat + splits.mat (2.8 GB)
    python data_scripts/prepare_nyu.py --root data/nyu --download-raw bedrooms_part1 kitchens_part1 ...
    python data_scripts/prepare_nyu.py --root data/nyu                       # prepare root/raw/* -> root/train/*

Training: every raw scene folder under ``--raw`` (default ``root/raw``) whose scene is not among the test images'
scenes (the official split: scenes of ``testNdxs`` in splits.mat) is synchronised (depth->nearest RGB), subsampled
``--every`` 10 frames, undistorted with the toolbox's RGB intrinsics/distortion, cropped ``--crop`` 16 px per side
(608x448, principal point shifted) and written as ``root/train/<scene>/<NNNNNN>.png`` with ``K.txt``; ``frames.txt``
is written last and marks the scene complete. Re-runs skip finished frames and scenes. Every file is atomic.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from download import cli, download, extract  # noqa: E402

from mi_lib.data.io import read_rgb, write_png, write_text  # noqa: E402
from mi_lib.data.nyu import (EDGE_CROP, RGB_DIST, RGB_K, LabeledMat, list_scene_frames,  # noqa: E402
                             read_split_indices, scene_base, undistort_rgb)

BASE = "http://horatio.cs.nyu.edu/mit/silberman"
FILES = {"nyu_depth_v2_labeled.mat": f"{BASE}/nyu_depth_v2/nyu_depth_v2_labeled.mat",
         "splits.mat": f"{BASE}/indoor_seg_sup/splits.mat"}
#: Raw-scene archives as listed on the NYU Depth v2 page ("raw_parts"); ~428 GB in all.
RAW_PARTS = (["basements", "cafe", "classrooms", "furniture_stores", "home_offices", "libraries", "office_kitchens",
              "playrooms", "reception_rooms", "studies", "study_rooms"]
             + [f"bathrooms_part{i}" for i in range(1, 5)] + [f"bedrooms_part{i}" for i in range(1, 8)]
             + [f"bookstore_part{i}" for i in range(1, 4)] + [f"dining_rooms_part{i}" for i in range(1, 3)]
             + [f"kitchens_part{i}" for i in range(1, 4)] + [f"living_rooms_part{i}" for i in range(1, 5)]
             + [f"misc_part{i}" for i in range(1, 3)] + [f"offices_part{i}" for i in range(1, 3)])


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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="data/nyu", help="dataset folder (default data/nyu)")
    p.add_argument("--raw", default=None, help="folder of raw scene folders (default ROOT/raw)")
    p.add_argument("--download", action="store_true", help="fetch nyu_depth_v2_labeled.mat and splits.mat")
    p.add_argument("--download-raw", nargs="*", default=None, metavar="PART",
                   help=f"fetch and unzip raw parts into ROOT/raw ('all' = {len(RAW_PARTS)} parts, ~428 GB)")
    p.add_argument("--every", type=int, default=10, help="temporal subsampling (default 10)")
    p.add_argument("--crop", type=int, default=EDGE_CROP, help="border crop after undistortion, px per side")
    p.add_argument("--scenes", nargs="*", default=None, help="only these raw scene names")
    p.add_argument("--skip-bad", action="store_true", help="skip undecodable raw frames instead of stopping")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.every < 1 or a.crop < 0:
        raise ValueError(f"--every must be >= 1 and --crop >= 0, got {a.every} and {a.crop}")
    raw = a.raw or os.path.join(a.root, "raw")
    if a.download:
        for name, url in FILES.items():
            download(url, os.path.join(a.root, name), progress=not a.no_progress)
    if a.download_raw is not None:
        parts = RAW_PARTS if a.download_raw in ([], ["all"]) else a.download_raw
        unknown = sorted(set(parts) - set(RAW_PARTS))
        if unknown:
            raise ValueError(f"unknown NYU raw part(s) {', '.join(unknown)}; expected {', '.join(RAW_PARTS)}")
        for part in parts:
            z = download(f"{BASE}/nyu_depth_v2/{part}.zip", os.path.join(a.root, "zips", f"{part}.zip"),
                         progress=not a.no_progress)
            extract(z, raw)
    exclude = test_scenes(a.root)
    print(f"test: {len(exclude)} scenes of the 654 test images excluded from training", file=sys.stderr)
    scenes = find_scenes(raw)
    if a.scenes:
        unknown = sorted(set(a.scenes) - {os.path.basename(s) for s in scenes})
        if unknown:
            raise ValueError(f"unknown NYU raw scene(s) {', '.join(unknown)} (not under {raw})")
        scenes = [s for s in scenes if os.path.basename(s) in a.scenes]
    from tqdm.auto import tqdm
    total, used = 0, []
    for s in tqdm(scenes, desc="scenes", disable=a.no_progress):
        name = os.path.basename(s)
        if scene_base(name) in exclude:
            continue
        total += prepare_scene(s, os.path.join(a.root, "train", name), a.every, a.crop, a.skip_bad,
                               log=lambda m: print(m, file=sys.stderr))
        used.append(name)
    write_text(os.path.join(a.root, "train_scenes.txt"), "".join(n + "\n" for n in used))
    print(f"train: {len(used)} scenes, {total} frames in {os.path.join(a.root, 'train')}")
    return 0


if __name__ == "__main__":
    cli(main)

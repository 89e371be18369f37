"""Build the real clip shipped inside the package (``mi_lib/samples/tum_fr1_xyz``) from the shared TUM sample.

The 16 TUM RGB-D fr1/xyz frames of ``../shared/data/real/tum_fr1_xyz`` (CC BY 4.0) at half resolution, 320x240,
in the official TUM layout, so that :func:`mi_lib.data.tum.load_sequence` reads it unchanged:

* ``rgb/*.png``: 8-bit colour, 2x2 area average (``cv2.INTER_AREA``);
* ``depth/*.png``: uint16, metres = value / 5000, every second pixel (nearest: no averaging across invalid zeros
  or depth edges);
* ``rgb.txt``, ``depth.txt``: the sample's index files, unchanged (same file names);
* ``groundtruth.txt``: the mocap rows from 0.5 s before the first to 0.5 s after the last frame, unchanged;
* ``intrinsics.txt``: the ROS default K scaled by 0.5 (the library's convention, ``K[0] *= w / w0``), so the clip
  gives the same K as the 640x480 frames at any network resolution.

Usage: ``python data_scripts/make_embedded_clip.py [--src ../shared/data/real/tum_fr1_xyz] [--dst
mi_lib/samples/tum_fr1_xyz]``. The README and LICENSE beside the frames are written by hand and kept.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def _data_rows(path):
    with open(path) as fh:
        return [ln for ln in fh if ln.strip() and not ln.startswith("#")]


def build(src: str, dst: str, factor: int = 2) -> int:
    """Write the reduced clip; returns the number of frames. Files are written to a temporary folder first and
    moved into place (a failed run leaves the old clip intact)."""
    if not os.path.isfile(os.path.join(src, "rgb.txt")):
        raise FileNotFoundError(f"{src}: not a TUM sequence folder (no rgb.txt)")
    tmp = dst + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, "rgb"))
    os.makedirs(os.path.join(tmp, "depth"))
    for index in ("rgb.txt", "depth.txt"):
        shutil.copyfile(os.path.join(src, index), os.path.join(tmp, index))
        for row in _data_rows(os.path.join(src, index)):
            name = row.split()[1]
            img = cv2.imread(os.path.join(src, name), cv2.IMREAD_UNCHANGED)
            h, w = img.shape[:2]
            if index == "rgb.txt":
                small = cv2.resize(img, (w // factor, h // factor), interpolation=cv2.INTER_AREA)
            else:
                small = np.ascontiguousarray(img[::factor, ::factor])  # (H/2, W/2) uint16, nearest
            if not cv2.imwrite(os.path.join(tmp, name), small, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
                raise OSError(f"could not write {name}")
    stamps = [float(r.split()[0]) for r in _data_rows(os.path.join(src, "rgb.txt"))]
    lo, hi = min(stamps) - 0.5, max(stamps) + 0.5
    with open(os.path.join(src, "groundtruth.txt")) as fh, open(os.path.join(tmp, "groundtruth.txt"), "w") as out:
        for ln in fh:
            if ln.startswith("#") or lo <= float(ln.split()[0]) <= hi:
                out.write(ln)
    K = np.loadtxt(os.path.join(src, "intrinsics.txt"))
    K[:2] /= factor
    np.savetxt(os.path.join(tmp, "intrinsics.txt"), K, fmt="%.4f")
    for keep in ("README.md", "LICENSE"):  # hand-written, kept across rebuilds
        if os.path.isfile(os.path.join(dst, keep)):
            shutil.copyfile(os.path.join(dst, keep), os.path.join(tmp, keep))
    shutil.rmtree(dst, ignore_errors=True)
    os.replace(tmp, dst)
    return len(stamps)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--src", default=os.path.join(os.path.dirname(REPO), "shared", "data", "real", "tum_fr1_xyz"))
    p.add_argument("--dst", default=os.path.join(REPO, "mi_lib", "samples", "tum_fr1_xyz"))
    a = p.parse_args(argv)
    try:
        n = build(a.src, a.dst)
    except (FileNotFoundError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {n} frames to {a.dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

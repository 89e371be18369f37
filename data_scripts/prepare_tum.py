"""Download and prepare TUM RGB-D sequences (Sturm et al., IROS 2012): an extra indoor source beside Sec. 4's.

    python data_scripts/prepare_tum.py --root data/tum --download --sequences freiburg1_xyz freiburg1_desk

Per sequence: fetch ``rgbd_dataset_<name>.tgz`` (TUM publishes no checksum), unpack to ``root/rgbd_dataset_<name>``,
check the layout (rgb.txt, depth.txt, groundtruth.txt, images), and write ``associations.txt``: one row per RGB frame
matched one-to-one to the nearest depth frame within 0.02 s (TUM's associate.py), with the GT pose interpolated
at the RGB timestamp: ``rgb_ts rgb_file depth_ts depth_file tx ty tz qx qy qz qw`` (camera-to-world). Atomic writes;
re-runs skip finished downloads and extractions.
"""
from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from download import cli, download, extract  # noqa: E402

from mi_lib.data import tum  # noqa: E402
from mi_lib.data.quaternion import matrix_to_quat
from mi_lib.data.io import read_depth_png, read_rgb, write_text  # noqa: E402

# <cam>/rgbd_dataset_<name>.tgz under this folder, as linked from the TUM download page
# https://cvg.cit.tum.de/data/datasets/rgbd-dataset/download (TUM publishes no checksum).
BASE_URL = "https://cvg.cit.tum.de/rgbd/dataset"


def folder_name(name: str) -> str:
    name = name[len("rgbd_dataset_"):] if name.startswith("rgbd_dataset_") else name
    if not name.startswith(("freiburg1_", "freiburg2_", "freiburg3_")):
        raise ValueError(f"unknown TUM sequence {name!r}; expected e.g. freiburg1_xyz (freiburgN_<name>)")
    return "rgbd_dataset_" + name


def write_associations(seq_dir: str, check_images: bool = True) -> str:
    """Associate, interpolate, check the first frame decodes at the right bit depth, write associations.txt."""
    s = tum.load_sequence(seq_dir)
    if check_images:
        read_rgb(s.rgb[0])
        read_depth_png(s.depth[0], tum.DEPTH_SCALE)
    q = matrix_to_quat(s.poses[:, :3, :3])
    rel = lambda p: os.path.relpath(p, seq_dir)  # noqa: E731
    rgb_ts = s.extra["timestamps"]
    depth_list = tum.read_file_list(os.path.join(seq_dir, "depth.txt"))
    depth_ts = {os.path.normpath(os.path.join(seq_dir, v[0])): t for t, v in depth_list.items()}
    rows = [f"{t:.6f} {rel(r)} {depth_ts[os.path.normpath(d)]:.6f} {rel(d)} "
            + " ".join(f"{v:.6f}" for v in (*T[:3, 3], *qq)) + "\n"
            for t, r, d, T, qq in zip(rgb_ts, s.rgb, s.depth, s.poses, q)]
    out = os.path.join(seq_dir, "associations.txt")
    write_text(out, "# rgb_timestamp rgb_file depth_timestamp depth_file tx ty tz qx qy qz qw\n"
                    "# depth: one-to-one nearest (|dt| < 0.02 s); pose: groundtruth.txt interpolated at rgb_timestamp"
                    " (camera-to-world)\n" + "".join(rows))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="data/tum")
    p.add_argument("--sequences", nargs="+", default=["freiburg1_xyz"])
    p.add_argument("--download", action="store_true")
    p.add_argument("--base-url", default=BASE_URL)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    for name in a.sequences:
        folder = folder_name(name)
        seq_dir = os.path.join(a.root, folder)
        if a.download:
            cam = folder.split("_")[2]  # freiburgN
            z = download(f"{a.base_url}/{cam}/{folder}.tgz", os.path.join(a.root, "archives", f"{folder}.tgz"),
                         progress=not a.no_progress)
            extract(z, a.root)
        if not os.path.isdir(seq_dir):
            raise FileNotFoundError(f"TUM sequence folder not found: {seq_dir} (run with --download)")
        print(f"{folder}: {write_associations(seq_dir)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    cli(main)

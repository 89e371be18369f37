"""Download and prepare EuRoC MAV for MonoIndoor (Sec. 4.1; odometry in the appendix).

    python data_scripts/prepare_euroc.py --root data/euroc --download          # train + test + odometry sequences
    python data_scripts/prepare_euroc.py --root data/euroc --sequences V2_01   # only GT depth for V2_01

Per sequence: fetch ``<SEQ>.zip`` (ASL ETH server; ``--base-url`` for a mirror), unzip to ``root/<SEQ>/mav0``, check
the layout (cam0 data.csv + images, sensor.yaml, groundtruth), write ``root/<SEQ>/poses_T_WC.txt`` (TUM format
``t_s tx ty tz qx qy qz qw`` of the cam0 camera-to-world pose T_WC = T_WB @ T_BS, for evo) and, for the depth test
sequence V2_01 (``--depth``), GT depth by projecting the Vicon room scan ``pointcloud0/data.ply`` through T_WC into
the *rectified* 752x480 image (rectified K, z-buffer + visibility filter): ``root/<SEQ>/depth_gt/<t_ns>.png``
uint16 millimetres, 0 = no point, plus ``depth_gt/K.txt``. Gordon et al. 2019 rendered in the distorted image at
half resolution instead. Training images are rectified on the fly by mi_lib.data.euroc (no copy on disk).
Re-runs skip finished files; every file is written atomically.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from download import cli, download, extract  # noqa: E402

from mi_lib.data import euroc  # noqa: E402
from mi_lib.data.io import matrix_to_quat, write_png, write_text  # noqa: E402

BASE_URL = "http://robotics.ethz.ch/~asl-datasets/ijrr_euroc_mav_dataset"
ROOMS = {"MH": "machine_hall", "V1": "vicon_room1", "V2": "vicon_room2"}
DEFAULT = tuple(dict.fromkeys(euroc.SPLITS["train"] + euroc.SPLITS["test"] + euroc.SPLITS["odometry"]))


def full_name(name: str) -> str:
    full = [s for s in euroc.SEQUENCES if s == name or s.startswith(name + "_")]
    if not full:
        raise ValueError(f"unknown EuRoC sequence {name!r}; expected one of {', '.join(euroc.SEQUENCES)}")
    return full[0]


def url_for(seq: str, base: str = BASE_URL) -> str:
    return f"{base}/{ROOMS[seq[:2]]}/{seq}/{seq}.zip"


def write_poses(seq_dir: str) -> str:
    """``poses_T_WC.txt``: TUM-format camera-to-world poses at every cam0 frame with GT."""
    s = euroc.load_sequence(seq_dir)
    q = matrix_to_quat(s.poses[:, :3, :3])
    lines = [f"{t * 1e-9:.9f} " + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *qq)) + "\n"
             for t, T, qq in zip(s.extra["timestamps"], s.poses, q)]
    out = os.path.join(seq_dir, "poses_T_WC.txt")
    write_text(out, "# timestamp tx ty tz qx qy qz qw (cam0 camera-to-world, T_WC = T_WB @ T_BS)\n" + "".join(lines))
    return out


def scan_to_world(mav0: str) -> np.ndarray:
    """4x4 taking scan points to the Vicon world: the 4x4 matrix in pointcloud0/sensor.yaml (T_WR or T_BS) if any,
    else identity (the scan is given in the Vicon frame)."""
    import yaml
    path = os.path.join(mav0, "pointcloud0", "sensor.yaml")
    if not os.path.isfile(path):
        return np.eye(4)
    with open(path) as fh:
        y = yaml.safe_load(fh.read().replace("%YAML:1.0", "", 1)) or {}
    for key in ("T_WR", "T_BS"):
        if isinstance(y.get(key), dict) and "data" in y[key]:
            return np.array(y[key]["data"], dtype=np.float64).reshape(4, 4)
    return np.eye(4)


def write_depth(seq_dir: str, stride: int = 1, window: int = 5, progress: bool = True) -> int:
    """GT depth for every ``stride``-th frame from the Vicon scan. Returns the number of depth maps present."""
    from tqdm.auto import tqdm
    mav0 = os.path.join(seq_dir, "mav0")
    pts = euroc.read_ply_points(os.path.join(mav0, "pointcloud0", "data.ply"))
    T = scan_to_world(mav0)
    pts = pts @ T[:3, :3].T + T[:3, 3]
    s = euroc.load_sequence(seq_dir)
    W, H = s.extra["calib"]["size"]
    ddir = os.path.join(seq_dir, euroc.DEPTH_GT_DIR)
    write_text(os.path.join(ddir, "K.txt"), "\n".join(" ".join(f"{v:.10g}" for v in r) for r in s.K) + "\n")
    n = 0
    for t, T_WC in tqdm(list(zip(s.extra["timestamps"], s.poses))[::stride], desc=os.path.basename(seq_dir),
                        disable=not progress):
        out = os.path.join(ddir, f"{t}.png")
        if not os.path.isfile(out):
            d = euroc.render_depth(pts, T_WC, s.K, (W, H), window=window)
            write_png(out, np.clip(np.rint(d * euroc.DEPTH_GT_SCALE), 0, 65535).astype(np.uint16))
        n += 1
    return n


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="data/euroc")
    p.add_argument("--sequences", nargs="*", default=list(DEFAULT), help=f"default: {' '.join(DEFAULT)}")
    p.add_argument("--download", action="store_true", help="fetch and unzip the sequences' zips")
    p.add_argument("--base-url", default=BASE_URL, help="mirror of the EuRoC server")
    p.add_argument("--depth", nargs="*", default=list(euroc.SPLITS["test"]), metavar="SEQ",
                   help="sequences that get Vicon-scan GT depth (default V2_01; none: --depth)")
    p.add_argument("--depth-stride", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    seqs = [full_name(s) for s in a.sequences]
    depth = {full_name(s) for s in a.depth}
    for seq in seqs:
        seq_dir = os.path.join(a.root, seq)
        if a.download:
            z = download(url_for(seq, a.base_url), os.path.join(a.root, "zips", f"{seq}.zip"),
                         progress=not a.no_progress)
            extract(z, seq_dir)
        if not os.path.isdir(os.path.join(seq_dir, "mav0")):
            raise FileNotFoundError(f"{os.path.join(seq_dir, 'mav0')} not found (run with --download)")
        print(f"{seq}: poses -> {write_poses(seq_dir)}", file=sys.stderr)
        if seq in depth:
            n = write_depth(seq_dir, a.depth_stride, progress=not a.no_progress)
            print(f"{seq}: {n} GT depth maps in {os.path.join(seq_dir, euroc.DEPTH_GT_DIR)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    cli(main)

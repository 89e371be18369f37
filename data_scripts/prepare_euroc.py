"""Download and prepare EuRoC MAV for MonoIndoor (Sec. 4.1; odometry in the appendix).

    python data_scripts/prepare_euroc.py --root data/euroc --download          # train + test + odometry sequences
    python data_scripts/prepare_euroc.py --root data/euroc --sequences V2_01   # only GT depth for V2_01

Download (``--download``): EuRoC lives in the ETH Research Collection (DOI 10.3929/ethz-b-000690084) as one zip per
room (:data:`BUNDLES`: machine_hall.zip 12.7 GB, vicon_room1.zip 6.0 GB, vicon_room2.zip 6.0 GB), each holding
``<room>/<SEQ>/<SEQ>.zip`` (ASL format) and ``<SEQ>.bag`` per sequence. For the sequences asked for that are not
extracted yet, the script fetches the bundle(s) holding them (resumable, retried with backoff on HTTP 429 / 5xx,
MD5- and size-checked against the record), copies out only those ``<SEQ>.zip`` members (one at a time, to
``root/zips/<SEQ>.zip``), unpacks only their ``mav0/`` tree to ``root/<SEQ>/mav0``, deletes each inner zip once
unpacked and the bundle once all its sequences are (``--keep-bundles`` keeps it). A ``root/zips/<SEQ>.zip`` left by an
earlier version is unpacked without any download. ``--base-url`` points at a mirror of the record's bitstream API
(``<base>/<bitstream uuid>/content``).

Per sequence: check the layout (cam0 data.csv + images, sensor.yaml, groundtruth), write ``root/<SEQ>/poses_T_WC.txt``
(TUM format ``t_s tx ty tz qx qy qz qw`` of the cam0 camera-to-world pose T_WC = T_WB @ T_BS, for evo) and, for the
depth test sequence V2_01 (``--depth``), GT depth by projecting the Vicon room scan ``pointcloud0/data.ply`` through
T_WC into the *rectified* 752x480 image (rectified K, z-buffer + visibility filter): ``root/<SEQ>/depth_gt/<t_ns>.png``
uint16 millimetres, 0 = no point, plus ``depth_gt/K.txt``. Gordon et al. 2019 rendered in the distorted image at
half resolution instead. Training images are rectified on the fly by mi_lib.data.euroc (no copy on disk).
Re-runs skip finished files; every file is written atomically.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import zipfile
from typing import NamedTuple

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from download import cli, download, extract  # noqa: E402

from mi_lib.data import euroc  # noqa: E402
from mi_lib.data.io import atomic_path, write_png, write_text
from mi_lib.data.quaternion import matrix_to_quat  # noqa: E402

# The ETH Research Collection's DSpace REST bitstream API: a bundle is BASE_URL/<uuid>/content. Source: the EuRoC
# record https://doi.org/10.3929/ethz-b-000690084 (handle 20.500.11850/690084), the dataset's new home named in
# nvidia-isaac/cuVSLAM#34 after the old host (http://robotics.ethz.ch/~asl-datasets/ijrr_euroc_mav_dataset) stopped
# serving it (lukasvst/dm-vio-python-tools#9, ethz-asl/maplab#424). Scripted downloads get HTTP 429 when
# rate-limited: download() waits (Retry-After) and resumes.
BASE_URL = "https://www.research-collection.ethz.ch/server/api/core/bitstreams"


class Bundle(NamedTuple):
    """One room zip of the record: file name, DSpace bitstream uuid, size (bytes), MD5 (hex)."""
    name: str
    uuid: str
    size: int
    md5: str


#: Bitstream uuid, size and MD5 of each room bundle as the record's bitstream metadata lists them. Transcribed from
#: public code that quotes the record's REST API (two independent copies agree); not re-read from the live record
#: here (no access), so a changed upload shows up as a size / MD5 error, never as a silently wrong file. The record
#: also holds calibration_datasets.zip (uuid 5732e864-10f1-49e7-befb-669ee29ff770, 4,416,030,888 bytes), which
#: MonoIndoor does not need (every sequence carries its sensor.yaml files).
BUNDLES = {
    "MH": Bundle("machine_hall.zip", "7b2419c1-62b5-4714-b7f8-485e5fe3e5fe", 12_683_729_426,
                 "363f5c2502b469cdd97ef85997714806"),
    "V1": Bundle("vicon_room1.zip", "02ecda9a-298f-498b-970c-b7c44334d880", 6_042_263_426,
                 "5ce06b405827e453a82523d3ca9c2fd0"),
    "V2": Bundle("vicon_room2.zip", "ea12bc01-3677-4b4c-853d-87c7870b8c44", 6_013_384_949,
                 "c6347f4e0476aaa9a43a919c163c49c5"),
}
DEFAULT = tuple(dict.fromkeys(euroc.SPLITS["train"] + euroc.SPLITS["test"] + euroc.SPLITS["odometry"]))


def full_name(name: str) -> str:
    full = [s for s in euroc.SEQUENCES if s == name or s.startswith(name + "_")]
    if not full:
        raise ValueError(f"unknown EuRoC sequence {name!r}; expected one of {', '.join(euroc.SEQUENCES)}")
    return full[0]


def bundle_url(bundle: Bundle, base: str = BASE_URL) -> str:
    return f"{base.rstrip('/')}/{bundle.uuid}/content"


def is_extracted(root: str, seq: str) -> bool:
    """``root/<seq>/mav0`` is in place (unpacked by this script, which writes it atomically, or by hand)."""
    return os.path.isdir(os.path.join(root, seq, "mav0"))


def sequence_member(names, seq: str, bundle: str) -> str:
    """The one member of a room bundle named ``<seq>.zip`` (at any depth; macOS resource forks aside)."""
    hits = [n for n in names if n.rsplit("/", 1)[-1] == f"{seq}.zip" and not n.startswith("__MACOSX/")]
    if len(hits) != 1:
        raise ValueError(f"{bundle}: expected one {seq}.zip member, found {len(hits)} "
                         f"({', '.join(hits) or 'none'}): not the EuRoC room bundle layout")
    return hits[0]


def copy_member(bundle_path: str, seq: str, dest: str) -> str:
    """Copy ``<seq>.zip`` out of a room bundle to ``dest`` atomically (zipfile checks its CRC on the way)."""
    try:
        with zipfile.ZipFile(bundle_path) as z:
            member = sequence_member(z.namelist(), seq, bundle_path)
            with z.open(member) as src, atomic_path(dest) as tmp, open(tmp, "wb") as out:
                shutil.copyfileobj(src, out, 1 << 24)
    except zipfile.BadZipFile as e:
        raise ValueError(f"{bundle_path}: corrupt archive ({e})") from None
    return dest


def in_mav0(name: str) -> bool:
    """Members of an ASL ``<SEQ>.zip`` that a sequence needs: the ``mav0/`` tree."""
    return name.startswith("mav0/")


def unpack_sequence(inner_zip: str, root: str, seq: str) -> None:
    """``<seq>.zip`` -> ``root/<seq>/mav0`` (only the mav0/ tree, atomically), then delete the zip."""
    extract(inner_zip, os.path.join(root, seq), keep=in_mav0)
    os.remove(inner_zip)


def fetch_sequences(seqs, root: str, base_url: str = BASE_URL, keep_bundles: bool = False,
                    progress: bool = True) -> None:
    """Put ``root/<SEQ>/mav0`` in place for every sequence in ``seqs`` (full names) that lacks it."""
    todo = [s for s in seqs if not is_extracted(root, s)]
    for room, bundle in BUNDLES.items():
        group = [s for s in todo if s.startswith(room + "_")]
        inner = {s: os.path.join(root, "zips", f"{s}.zip") for s in group}
        for s in [s for s in group if os.path.isfile(inner[s])]:  # left by an earlier run or version
            unpack_sequence(inner[s], root, s)
        missing = [s for s in group if not is_extracted(root, s)]
        if not missing:
            continue
        path = download(bundle_url(bundle, base_url), os.path.join(root, "bundles", bundle.name), md5=bundle.md5,
                        size=bundle.size, progress=progress)
        for s in missing:
            unpack_sequence(copy_member(path, s, inner[s]), root, s)
            print(f"{s}: {os.path.join(root, s, 'mav0')}", file=sys.stderr)
        if not keep_bundles:
            os.remove(path)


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
    p.add_argument("--download", action="store_true",
                   help="fetch the room bundle(s) holding missing sequences and unpack only those sequences")
    p.add_argument("--base-url", default=BASE_URL,
                   help="bitstream API of the ETH Research Collection or a mirror (<base>/<uuid>/content)")
    p.add_argument("--keep-bundles", action="store_true", help="keep root/bundles/<room>.zip after unpacking")
    p.add_argument("--depth", nargs="*", default=list(euroc.SPLITS["test"]), metavar="SEQ",
                   help="sequences that get Vicon-scan GT depth (default V2_01; none: --depth)")
    p.add_argument("--depth-stride", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    seqs = [full_name(s) for s in a.sequences]
    depth = {full_name(s) for s in a.depth}
    if a.download:
        fetch_sequences(seqs, a.root, a.base_url, a.keep_bundles, progress=not a.no_progress)
    for seq in seqs:
        seq_dir = os.path.join(a.root, seq)
        if not os.path.isdir(os.path.join(seq_dir, "mav0")):
            raise FileNotFoundError(f"{os.path.join(seq_dir, 'mav0')} not found (run with --download)")
        print(f"{seq}: poses -> {write_poses(seq_dir)}", file=sys.stderr)
        if seq in depth:
            n = write_depth(seq_dir, a.depth_stride, progress=not a.no_progress)
            print(f"{seq}: {n} GT depth maps in {os.path.join(seq_dir, euroc.DEPTH_GT_DIR)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    cli(main)

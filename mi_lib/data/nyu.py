"""NYU Depth v2 reader (Silberman et al., ECCV 2012), the paper's Sec. 4.2 dataset (and 7-Scenes pre-training).

Raw scenes (``<scene>/INDEX.txt``, ``r-<t>-<n>.ppm`` 640x480 RGB, ``d-<t>-<n>.pgm`` Kinect disparity): depth frames are
paired with the nearest RGB frame in time (the toolbox's ``get_synched_frames``). Raw disparity ``d-*.pgm`` says
16-bit big-endian in its header but stores little-endian bytes (the toolbox ``swapbytes`` after ``imread``);
:func:`read_raw_depth` detects the order. metres = 351.3 / (1092.5 - raw), raw 2047 invalid. Raw depth is in the
depth camera's frame (not registered to RGB): training is self-supervised and uses RGB only.

Training data (``data_scripts/prepare_nyu.py``): raw scenes of the official training split, 10x temporal subsampling
(~20K frames), RGB undistorted with the toolbox's RGB intrinsics/distortion (:data:`RGB_K`, :data:`RGB_DIST`) and
cropped by :data:`EDGE_CROP` px per side (principal point shifted by the crop) -> 608x448, resized to 320x256 by
the dataset. Validation: the training sequences listed in ``root/val_scenes.txt`` (:data:`VAL_LIST`, 33 of the 335
for the full raw set, as the paper holds out; chosen by prepare_nyu.py), which training then leaves out. Test: the
654 labelled images of ``nyu_depth_v2_labeled.mat`` (HDF5 / MATLAB v7.3; h5py gives images (N, 3, W, H) uint8 and
depths (N, W, H) metres) at ``testNdxs`` (1-based) of ``splits.mat`` (MATLAB v5).

Test-time input (``NYUDataset(split="test", input_crop=...)``, chosen by the evaluation protocol,
:func:`mi_lib.data.registry.get_protocol`): the labelled images are already undistorted (with the white border that
undistortion leaves), so the region (y0, y1, x0, x1) of the 640x480 frame given as ``input_crop`` is cut from the
image *and* the GT before the network, and K's principal point shifts by (-x0, -y0). :data:`EDGE_REGION` (the
default) is exactly the training crop, so the focal lengths at the network match training; :data:`FULL_FRAME` is the
uncropped image (5-7 % shorter focal lengths at the network than training at 320x256); P2Net's protocol feeds
:data:`P2NET_CROP`.
"""
from __future__ import annotations

import os
import re

import cv2
import numpy as np

from mi_lib.data.io import read_matrix_txt, read_netpbm, read_rgb, require_dir, require_file
from mi_lib.data.nyu_labeled import LabeledMat, read_split_indices
from mi_lib.data.sequence import Sequence, SequenceDataset

__all__ = ["RGB_K", "RGB_DIST", "EDGE_CROP", "EDGE_REGION", "FULL_FRAME", "BIAN_CROP", "P2NET_CROP",
           "raw_depth_to_metres", "read_raw_depth", "parse_frame_name", "list_scene_frames", "undistort_rgb",
           "check_region", "crop_region", "crop_intrinsics", "scene_base", "TRAIN_LIST", "VAL_LIST", "read_list",
           "prepared_scenes", "held_out_scenes", "NYUDataset"]

RGB_K = np.array([[5.1885790117450188e+02, 0, 3.2558244941119034e+02],
                  [0, 5.1946961112127485e+02, 2.5373616633400465e+02], [0, 0, 1]], dtype=np.float64)
#: OpenCV order (k1, k2, p1, p2, k3), from the toolbox's camera_params.m.
RGB_DIST = np.array([2.0796615318809061e-01, -5.8613825163911781e-01, 7.2231363135888329e-04,
                     1.0479627195765181e-03, 4.9856986684705107e-01], dtype=np.float64)
EDGE_CROP = 16  # px removed on every side after undistortion (the white NYU border), as Monodepth2-NYU code does
#: Regions and crops are (y0, y1, x0, x1): rows y0:y1 and columns x0:x1 of the 640x480 frame.
FULL_FRAME = (0, 480, 0, 640)
EDGE_REGION = (EDGE_CROP, 480 - EDGE_CROP, EDGE_CROP, 640 - EDGE_CROP)  # what training keeps: 608x448
BIAN_CROP = (45, 471, 41, 601)  # evaluation crop of Bian et al. 2020 / sc_depth_pl (the paper follows it)
P2NET_CROP = (44, 471, 40, 601)  # P2Net's (Indoor-SfMLearner's) test crop: of the input image and of the GT
RAW_INVALID = 2047
TRAIN_LIST = "train_scenes.txt"  # root/<list>: one prepared sequence (root/train/<name>) per line
VAL_LIST = "val_scenes.txt"
_FRAME_RE = re.compile(r"^([rda])-(\d+(?:\.\d+)?)-(\d+)\.(ppm|pgm|dump)$")


def raw_depth_to_metres(raw: np.ndarray) -> np.ndarray:
    """Kinect disparity (H, W) uint16 -> (H, W) float32 metres = 351.3 / (1092.5 - raw); 2047 (and any value giving
    a non-positive depth) -> 0."""
    raw = np.asarray(raw, dtype=np.float64)
    with np.errstate(divide="ignore"):
        d = 351.3 / (1092.5 - raw)
    d[(raw >= RAW_INVALID) | ~np.isfinite(d) | (d <= 0)] = 0.0
    return d.astype(np.float32)


def read_raw_depth(path, byte_order: str = "auto") -> np.ndarray:
    """Raw ``d-*.pgm`` -> (H, W) uint16 11-bit disparity. byte_order "auto" picks the order whose values fit 11 bits
    (official files are little-endian despite the PGM header); ValueError if neither fits or the file is not 16-bit."""
    if byte_order in ("big", "little"):
        raw = read_netpbm(path, byte_order)
    elif byte_order == "auto":
        raw = read_netpbm(path, "little")
        if raw.max() > RAW_INVALID:
            swapped = raw.byteswap()
            if swapped.max() > RAW_INVALID:
                raise ValueError(f"{path}: values exceed 11 bits in both byte orders: not NYU raw Kinect disparity")
            raw = swapped
    else:
        raise ValueError(f"byte_order must be 'auto', 'big' or 'little', got {byte_order!r}")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"{path}: expected a 16-bit single-channel PGM (maxval > 255), got {raw.dtype} {raw.shape}")
    return raw


def parse_frame_name(name: str):
    """``r-1294439283.377657-2145571312.ppm`` -> ("r", 1294439283.377657); None for other names."""
    m = _FRAME_RE.match(os.path.basename(name))
    return (m.group(1), float(m.group(2))) if m else None


def list_scene_frames(scene_dir) -> list[dict]:
    """Synchronised frames of a raw scene: [{"t": depth time, "rgb": path, "depth": path}], sorted by time.

    File names come from ``INDEX.txt`` when present (every listed r-/d- file must exist: a partial extraction is an
    error), else from the folder listing. Each depth frame takes the RGB frame nearest in time.
    """
    scene_dir = require_dir(scene_dir, "NYU raw scene folder")
    index = os.path.join(scene_dir, "INDEX.txt")
    if os.path.isfile(index):
        with open(index) as fh:
            names = [ln.strip() for ln in fh if ln.strip()]
        missing = [n for n in names if n[:2] in ("r-", "d-") and not os.path.isfile(os.path.join(scene_dir, n))]
        if missing:
            raise FileNotFoundError(f"{index}: {len(missing)} listed frame file(s) missing (partial download or "
                                    f"extraction?), first {os.path.join(scene_dir, missing[0])}")
    else:
        names = sorted(os.listdir(scene_dir))
    rgb, depth = [], []
    for n in names:
        p = parse_frame_name(n)
        if p and p[0] == "r":
            rgb.append((p[1], os.path.join(scene_dir, n)))
        elif p and p[0] == "d":
            depth.append((p[1], os.path.join(scene_dir, n)))
    if not rgb or not depth:
        raise FileNotFoundError(f"{scene_dir}: expected NYU raw frames r-<time>-<n>.ppm and d-<time>-<n>.pgm, found "
                                f"{len(rgb)} RGB and {len(depth)} depth files")
    rgb.sort()
    depth.sort()
    t_rgb = np.array([t for t, _ in rgb])
    frames = []
    for t, dpath in depth:
        j = int(np.clip(np.searchsorted(t_rgb, t), 1, len(t_rgb) - 1)) if len(t_rgb) > 1 else 0
        if len(t_rgb) > 1 and abs(t_rgb[j - 1] - t) <= abs(t_rgb[j] - t):
            j -= 1
        frames.append({"t": t, "rgb": rgb[j][1], "depth": dpath})
    return frames


def undistort_rgb(img: np.ndarray, K: np.ndarray = RGB_K, dist: np.ndarray = RGB_DIST, crop: int = EDGE_CROP):
    """Undistort (H, W, 3) uint8 with OpenCV (new camera matrix = K), then crop ``crop`` px per side.
    Returns (image (H - 2c, W - 2c, 3), K (3, 3) with cx, cy shifted by -c)."""
    out = cv2.undistort(img, K, dist, None, K)
    h, w = out.shape[:2]
    region = (crop, h - crop, crop, w - crop)
    return np.ascontiguousarray(crop_region(out, region)), crop_intrinsics(K, region)


def check_region(region, hw=(480, 640)) -> tuple:
    """``region`` (y0, y1, x0, x1) as a tuple of ints inside an ``hw`` (H, W) image with y0 < y1, x0 < x1;
    ValueError otherwise."""
    try:
        y0, y1, x0, x1 = (int(v) for v in region)
    except (TypeError, ValueError):
        raise ValueError(f"a region is (y0, y1, x0, x1) in pixels, got {region!r}") from None
    if not (0 <= y0 < y1 <= hw[0] and 0 <= x0 < x1 <= hw[1]):
        raise ValueError(f"region {region!r} (y0, y1, x0, x1) is empty or leaves the {hw[1]}x{hw[0]} image")
    return y0, y1, x0, x1


def crop_region(img: np.ndarray, region) -> np.ndarray:
    """Rows y0:y1 and columns x0:x1 of an (H, W, ...) array (a view)."""
    y0, y1, x0, x1 = region
    return img[y0:y1, x0:x1]


def crop_intrinsics(K: np.ndarray, region) -> np.ndarray:
    """K (3, 3) of the full image -> K of its crop ``region`` (y0, y1, x0, x1): cx - x0, cy - y0 (float64 copy)."""
    K2 = np.asarray(K, dtype=np.float64).copy()
    K2[0, 2] -= region[2]
    K2[1, 2] -= region[0]
    return K2


def scene_base(name: str) -> str:
    """Scene id without a raw-part suffix: "kitchen_0033a" -> "kitchen_0033"."""
    m = re.match(r"^(.*_\d+)[a-z]?$", name)
    return m.group(1) if m else name


def read_list(path) -> list[str]:
    """Names listed one per line (a split list, frames.txt); blank lines and ``#`` comments skipped."""
    with open(path) as fh:
        return [ln.strip() for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]


def prepared_scenes(train_dir) -> list[str]:
    """Sorted names of the completely prepared sequences under ``train_dir`` (``<name>/frames.txt`` written last)."""
    return sorted(n for n in os.listdir(train_dir) if os.path.isfile(os.path.join(train_dir, n, "frames.txt")))


def held_out_scenes(root, required: bool = False) -> list[str]:
    """The validation sequences of a prepared NYU folder (``root/val_scenes.txt``); [] when absent, unless
    ``required`` (FileNotFoundError naming the command that writes it: a folder prepared by an older version)."""
    path = os.path.join(root, VAL_LIST)
    if os.path.isfile(path):
        return read_list(path)
    if required:
        raise FileNotFoundError(f"{path} not found: this NYU folder was prepared without a validation split (an "
                                f"older prepare_nyu.py); write it with: python data_scripts/prepare_nyu.py --root "
                                f"{root} --splits-only")
    return []


class NYUDataset(SequenceDataset):
    """NYUv2 in the common sample layout.

    split "train": prepared scenes ``root/train/<scene>/<NNNNNN>.png`` + ``K.txt`` (from prepare_nyu.py) except the
    held-out ones of ``root/val_scenes.txt``, triplets of consecutive (already 10x subsampled) frames, no depth, no
    poses. split "val": the held-out scenes of ``root/val_scenes.txt`` in the same layout (raw frames have no
    registered depth, so no ``depth_gt``). split "test": the 654 labelled images (``root/nyu_depth_v2_labeled.mat``
    + ``root/splits.mat``), frame_ids (0,); image and GT cut to ``input_crop`` (y0, y1, x0, x1) of the 640x480
    frame before resizing to ``height`` x ``width``: ``depth_gt_full`` (1, y1 - y0, x1 - x0) metres, pixel (r, c)
    = labelled depth (y0 + r, x0 + c); K = :data:`RGB_K` with the principal point shifted by (-x0, -y0).
    ``input_crop``: :data:`EDGE_REGION` (default: the training crop), :data:`FULL_FRAME` (the whole labelled image,
    as SC-Depth feeds it) or :data:`P2NET_CROP` (P2Net); the evaluation protocol must name the same region
    (:func:`mi_lib.data.registry.get_protocol`). Ignored by "train" / "val", whose prepared frames are cropped
    already. Other args: :class:`mi_lib.data.sequence.SequenceDataset`.
    """

    def __init__(self, root, split: str = "train", height: int = 256, width: int = 320, frame_ids=None,
                 input_crop=EDGE_REGION, **kw):
        if split not in ("train", "val", "test"):
            raise ValueError(f"NYU split must be 'train', 'val' or 'test', got {split!r}")
        self.input_crop = check_region(input_crop) if split == "test" else None
        frame_ids = frame_ids or ((0,) if split == "test" else (0, -1, 1))
        if split == "test":
            kw.setdefault("full_res_gt", True)
        super().__init__(height, width, frame_ids, **kw)
        root = require_dir(root, "NYU root")
        self.split, self._mat = split, None
        if split == "test":
            self.mat_path = require_file(os.path.join(root, "nyu_depth_v2_labeled.mat"), "NYU labelled .mat")
            idx = read_split_indices(os.path.join(root, "splits.mat"))
            n = len(LabeledMat(self.mat_path))
            if idx.max() >= n:
                raise ValueError(f"{root}/splits.mat: test index {idx.max() + 1} beyond the {n} labelled images")
            self.sequences = [Sequence("nyu_test", [int(i) for i in idx], crop_intrinsics(RGB_K, self.input_crop),
                                       depth=[int(i) for i in idx])]
        else:
            self.sequences = [self._scene(root, n) for n in self._scene_names(root, split)]
        self._finalize(f"NYU {root} ({split})")

    @staticmethod
    def _scene_names(root: str, split: str) -> list[str]:
        """Prepared sequences of "train" (all but the held-out ones) or "val" (the held-out list)."""
        tdir = require_dir(os.path.join(root, "train"), "NYU prepared training folder (run prepare_nyu.py)")
        val = held_out_scenes(root, required=split == "val")
        if split == "train":
            names = [n for n in prepared_scenes(tdir) if n not in set(val)]
            if not names:
                raise FileNotFoundError(f"{tdir}: no prepared training scene (<scene>/frames.txt); run "
                                        f"prepare_nyu.py")
            return names
        if not val:
            raise ValueError(f"{os.path.join(root, VAL_LIST)} lists no scene (fewer than 2 prepared training "
                             f"scenes); prepare more raw scenes with prepare_nyu.py")
        missing = [n for n in val if not os.path.isfile(os.path.join(tdir, n, "frames.txt"))]
        if missing:
            raise FileNotFoundError(f"{os.path.join(root, VAL_LIST)}: {len(missing)} listed scene(s) not prepared, "
                                    f"first {os.path.join(tdir, missing[0])} (re-run prepare_nyu.py)")
        return val

    @staticmethod
    def _scene(root: str, name: str) -> Sequence:
        sdir = os.path.join(root, "train", name)
        files = [os.path.join(sdir, n) for n in read_list(os.path.join(sdir, "frames.txt"))]
        return Sequence(name, files, read_matrix_txt(os.path.join(sdir, "K.txt")))

    def _labeled(self) -> LabeledMat:
        if self._mat is None:  # opened lazily, once per DataLoader worker
            self._mat = LabeledMat(self.mat_path)
        return self._mat

    def load_rgb(self, seq: Sequence, i: int) -> np.ndarray:
        """(H0, W0, 3) uint8: a prepared frame, or the test image's ``input_crop`` region."""
        if self.split != "test":
            return read_rgb(seq.rgb[i])
        return np.ascontiguousarray(crop_region(self._labeled().image(seq.rgb[i]), self.input_crop))

    def load_depth(self, seq: Sequence, i: int):
        """(H0, W0) float32 metres of the test image's ``input_crop`` region (the pixels the network sees); None
        for "train" / "val"."""
        if self.split != "test":
            return None
        return np.ascontiguousarray(crop_region(self._labeled().depth(seq.depth[i]), self.input_crop))

    def __getstate__(self):  # h5py handles do not pickle: reopen in each worker
        state = self.__dict__.copy()
        state["_mat"] = None
        return state

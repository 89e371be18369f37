"""``--data`` name -> dataset class, evaluation protocol and the paper's reported rows (Sec. 4, Tables 1-5, 7).

``get_dataset("nyu", root, split="train", height=256, width=320)`` returns a torch Dataset in the common sample
layout (:mod:`mi_lib.data.common`), so training, evaluation and the notebooks switch sources with one argument.
Splits: "train", "val" (= "test", except NYUv2: the held-out training scenes of val_scenes.txt), "test"; EuRoC also
"odometry".
Depth test splits use frame_ids (0,) (NYU's labelled images have no neighbours). "rgbd" (your own 7-Scenes-style
sequence, :mod:`mi_lib.data.rgbd`) trains on every frame and tests on one frame with depth in 30.

Evaluation (Sec. 4): per-image median scaling, GT in (min_depth, max_depth), predictions clamped to the same range.
Crops are (y0, y1, x0, x1) at 640x480 (``crop_ref_hw``); mi_lib.evaluate upsamples predictions to the GT
resolution and maps the crop onto it (:meth:`EvalProtocol.crop_at`).

NYUv2 test protocols, ``get_protocol("nyu", crop=..., input_crop=...)`` (``--crop`` / ``--input-crop`` of
``python -m mi_lib.evaluate``). ``input_crop`` is the region of the labelled 640x480 image that goes into the
network, GT cut the same way (:class:`mi_lib.data.nyu.NYUDataset`); ``crop`` is the evaluation crop of the 640x480
frame, applied inside that region. What the public code does (read in its repositories):

- SC-Depth / Bian et al. (JiawangBian/sc_depth_pl: datasets/test_folder.py, test.py, losses/loss_functions.py
  ``compute_errors``): the whole 640x480 test image rescaled to the training size, GT at 640x480, mask rows 45:471,
  columns 41:601, caps 0.1-10 m, median scaling -> ``crop="bian", input_crop="none"`` (this project's default before
  2026-12-16).
- P2Net (svip-lab/Indoor-SfMLearner: datasets/nyu_dataset.py ``NYUTestDataset``, evaluation/nyuv2_eval_depth.py):
  image and GT both cut to rows 44:471, columns 40:601 before the network, the whole cut GT scored
  -> ``crop="p2net"`` (input_crop "eval": the crop itself). P2Net upsamples with nearest neighbour and masks only
  gt > 0; here bilinear and the caps, as for every protocol.
- IndoorDepth (fcntes/IndoorDepth: evaluate_nyu_depth.py, whose dataset class is HalleyJiang/PLNet's
  datasets/nyu_dataset.py): image and GT cut 16 px per side like the training frames (K's principal point shifted),
  mask P2Net's crop mapped into the cut (``default_crop`` minus 16) -> ``crop="p2net", input_crop="edge"``.
- Default, ``crop="bian", input_crop="edge"``: the training crop at test time (as IndoorDepth; the focal lengths at
  the network equal training's) and Bian et al.'s crop, which the paper follows, mapped into it (rows 464:471 of
  Bian's crop lie outside the training crop and are not scored).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, replace

from mi_lib.data.nyu import BIAN_CROP, check_region, EDGE_REGION, FULL_FRAME, NYUDataset, P2NET_CROP
from mi_lib.data.samples import resolve_root
from mi_lib.data.euroc import EurocDataset
from mi_lib.data.folder import FolderDataset
from mi_lib.data.rgbd import is_sequence_dir, RGBDDataset
from mi_lib.data.sevenscenes import SevenScenesDataset, split_sequences
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.tum import TUMDataset

__all__ = ["DATASETS", "EvalProtocol", "scale_crop", "crop_within", "get_protocol", "get_dataset", "default_root",
           "NYU_CROPS", "NYU_INPUT_CROPS", "PAPER_ROWS", "PAPER_TABLES"]

DATASETS = ("synthetic", "nyu", "euroc", "7scenes", "tum", "rgbd", "folder")
_SIZES = {"synthetic": (96, 128), "nyu": (256, 320), "euroc": (256, 512), "7scenes": (256, 320),
          "tum": (256, 320), "rgbd": (256, 320), "folder": (256, 320)}


@dataclass(frozen=True)
class EvalProtocol:
    """Depth-evaluation rules of one dataset. crop: (y0, y1, x0, x1) rows/cols kept at ``crop_ref_hw`` or None.
    input_crop: the region (y0, y1, x0, x1) at ``crop_ref_hw`` that the dataset feeds to the network and whose GT
    it returns (NYUv2's test images, :class:`mi_lib.data.nyu.NYUDataset`), or None: the whole frame."""
    min_depth: float = 0.1
    max_depth: float = 10.0
    crop: tuple | None = None
    median_scaling: bool = True
    crop_ref_hw: tuple = (480, 640)
    test_every: int = 1
    note: str = ""
    input_crop: tuple | None = None

    def crop_at(self, height: int, width: int):
        """The crop on a ``height`` x ``width`` GT that covers ``input_crop`` (or the whole frame): the part of
        ``crop`` inside the region, in the region's pixels, scaled (rounded); None for no crop."""
        if self.input_crop is None:
            return scale_crop(self.crop, (height, width), self.crop_ref_hw)
        y0, y1, x0, x1 = self.input_crop
        return scale_crop(crop_within(self.crop, self.input_crop), (height, width), (y1 - y0, x1 - x0))


def scale_crop(crop, hw, ref_hw=(480, 640)):
    """A crop (y0, y1, x0, x1) given at ``ref_hw`` (H, W) scaled to an ``hw`` (H, W) image (rounded), or None."""
    if crop is None:
        return None
    sy, sx = hw[0] / ref_hw[0], hw[1] / ref_hw[1]
    y0, y1, x0, x1 = crop
    return (round(y0 * sy), round(y1 * sy), round(x0 * sx), round(x1 * sx))


def crop_within(crop, region):
    """The part of ``crop`` (y0, y1, x0, x1) inside ``region`` (same frame), in the region's pixels (origin at the
    region's corner); None for no crop. ValueError if they do not overlap."""
    if crop is None:
        return None
    y0, y1 = max(crop[0], region[0]) - region[0], min(crop[1], region[1]) - region[0]
    x0, x1 = max(crop[2], region[2]) - region[2], min(crop[3], region[3]) - region[2]
    if y0 >= y1 or x0 >= x1:
        raise ValueError(f"the evaluation crop {crop} lies outside the input region {region}")
    return y0, y1, x0, x1


#: NYUv2 evaluation crops (``get_protocol("nyu", crop=...)``) and input regions (``input_crop=...``; "eval": the
#: evaluation crop itself, as P2Net cuts its input). See the module docstring for which public code does what.
NYU_CROPS = {"bian": BIAN_CROP, "p2net": P2NET_CROP}
NYU_INPUT_CROPS = {"edge": EDGE_REGION, "eval": None, "none": FULL_FRAME}
_NYU_DEFAULT_INPUT = {"bian": "edge", "p2net": "eval"}
_NYU_NOTES = {("bian", "none"): "SC-Depth's protocol: whole image in, Bian et al.'s crop",
              ("bian", "edge"): "training crop in (as IndoorDepth), Bian et al.'s crop",
              ("p2net", "eval"): "P2Net's protocol: its crop of image and GT",
              ("p2net", "edge"): "IndoorDepth's protocol: training crop in, P2Net's crop"}

_PROTOCOLS = {
    "nyu": EvalProtocol(0.1, 10.0, note="654 labelled test images"),  # crop, input_crop: set by get_protocol
    "euroc": EvalProtocol(0.1, 10.0, None, True, note="V2_01, GT from the Vicon scan in the rectified 752x480 image"),
    "7scenes": EvalProtocol(0.1, 10.0, None, True, test_every=30, note="TestSplit sequences, one frame in 30"),
    "tum": EvalProtocol(0.1, 10.0, None, True, test_every=30, note="not in the paper; 7-Scenes-like protocol"),
    "rgbd": EvalProtocol(0.1, 10.0, None, True, test_every=30, note="your RGB-D sequence; one frame with depth in 30"),
    "synthetic": EvalProtocol(0.1, 20.0, None, True, note="the synthetic rooms' depth stays well below 20 m"),
}


def get_protocol(name: str, crop: str | None = None, input_crop: str | None = None) -> EvalProtocol:
    """Protocol for a ``--data`` name. NYUv2 only: ``crop`` "bian" (default) or "p2net" (:data:`NYU_CROPS`),
    ``input_crop`` "edge" (the training crop; default with "bian"), "eval" (the crop itself; default with "p2net")
    or "none" (the whole image) (:data:`NYU_INPUT_CROPS`); the module docstring says which public protocol each
    pair is."""
    if name == "folder":
        raise ValueError("the 'folder' source has no ground truth, so there is no evaluation protocol")
    if name not in _PROTOCOLS:
        raise ValueError(f"unknown dataset {name!r}; expected one of {', '.join(DATASETS)}")
    if name != "nyu":
        if crop not in (None, "bian") or input_crop is not None:
            raise ValueError(f"crop and input_crop choose NYUv2's protocol; {name!r} has one protocol")
        return _PROTOCOLS[name]
    crop = crop or "bian"
    if crop not in NYU_CROPS:
        raise ValueError(f"unknown crop {crop!r}; expected one of {', '.join(NYU_CROPS)}")
    input_crop = input_crop or _NYU_DEFAULT_INPUT[crop]
    if input_crop not in NYU_INPUT_CROPS:
        raise ValueError(f"unknown input_crop {input_crop!r}; expected one of {', '.join(NYU_INPUT_CROPS)}")
    region = check_region(NYU_INPUT_CROPS[input_crop] or NYU_CROPS[crop])
    note = _NYU_NOTES.get((crop, input_crop), f"input {input_crop}, crop {crop}")
    return replace(_PROTOCOLS["nyu"], crop=NYU_CROPS[crop], input_crop=region,
                   note=f"654 labelled test images; {note}")


def default_root(name: str) -> str:
    """``$MONOINDOOR_DATA/<name>`` if set, else ``<repo>/data/<name>`` (git-ignored)."""
    base = os.environ.get("MONOINDOOR_DATA") or os.path.join(os.path.dirname(os.path.dirname(
        os.path.dirname(os.path.abspath(__file__)))), "data")
    return os.path.join(base, name)


def get_dataset(name: str, root=None, split: str = "train", height: int | None = None, width: int | None = None,
                frame_ids=None, **kw):
    """Dataset for ``--data name``: the one dataset factory (:func:`mi_lib.data.loader.make_dataset` turns a config
    into these arguments). ``kw`` goes to the class (num_scales, color_aug, flip, seed, sequences, scenes,
    intrinsics, depth_scale, NYUv2's test ``input_crop``, the synthetic world's num_scenes / frames_per_scene / mode /
    cache, ...); "folder" needs ``root`` (a video or image folder) and ``intrinsics``, "rgbd"
    needs ``root`` (an RGB-D sequence folder or a tree of them). ``root`` may be
    ``embedded:<name>``, a clip shipped in the package (:mod:`mi_lib.data.samples`)."""
    if name not in DATASETS:
        raise ValueError(f"unknown dataset {name!r}; expected one of {', '.join(DATASETS)}")
    if split not in ("train", "val", "test", "odometry"):
        raise ValueError(f"unknown split {split!r}; expected train, val, test (or odometry for euroc)")
    h0, w0 = _SIZES[name]
    height, width = height or h0, width or w0
    root = resolve_root(root)  # "embedded:<name>" -> the clip shipped in the package
    if name == "synthetic":
        return SyntheticDataset(split=split, height=height, width=width, frame_ids=frame_ids or (0, -1, 1), **kw)
    if name == "folder":
        if root is None:
            raise ValueError("--data folder needs --root (a video file or an image folder) and intrinsics")
        return FolderDataset(root, kw.pop("intrinsics", None), height, width, frame_ids or (0, -1, 1), **kw)
    if name == "rgbd":  # val stays val: like test, but a sequence without usable depth is no error (rgbd.py)
        if root is None:
            raise ValueError("--data rgbd needs --root (an RGB-D sequence folder or a tree of them)")
        if split != "train":
            kw.setdefault("full_res_gt", True)
        return RGBDDataset(root, split, height, width, (frame_ids or (0, -1, 1)) if split == "train" else (0,), **kw)
    root = root or default_root(name)
    if split == "val" and name != "nyu":  # NYUv2 has held-out training scenes (prepare_nyu.py's val_scenes.txt)
        split = "test"
    if split == "odometry" and name != "euroc":
        raise ValueError(f"split 'odometry' exists for euroc only, not {name!r}")
    if split == "test":
        frame_ids = (0,)
    if name == "nyu":
        return NYUDataset(root, split, height, width, frame_ids, **kw)
    if name == "euroc":
        return EurocDataset(root, split, height, width, None if split == "odometry" else frame_ids, **kw)
    if name == "tum":
        return TUMDataset(root, split, height, width, frame_ids or (0, -1, 1), **kw)
    return _seven_scenes(root, split, height, width, frame_ids or (0, -1, 1), **kw)


SEVEN_SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")


def _seven_scenes(root, split, height, width, frame_ids, scenes=None, test_every: int = 30, **kw):
    """All prepared 7-Scenes scenes (or ``scenes``) under ``root``: the official TrainSplit / TestSplit sequences
    (read by mi_lib.data.sevenscenes); test keeps frames whose number is a multiple of ``test_every`` (one in 30).
    The sample's "scene" is "<scene>/seq-XX"."""
    if not os.path.isdir(root):
        raise FileNotFoundError(f"7-Scenes root not found: {root} (run data_scripts/prepare_7scenes.py)")
    if scenes is None:
        scenes = [s for s in SEVEN_SCENES if os.path.isdir(os.path.join(root, s))]
        if not scenes:
            _refuse_bare_sequence(root)
            raise FileNotFoundError(f"{root}: no 7-Scenes scene folder ({', '.join(SEVEN_SCENES)})")
    scenes = [scenes] if isinstance(scenes, str) else list(scenes)
    unknown = sorted(set(scenes) - set(SEVEN_SCENES))
    if unknown:
        raise ValueError(f"unknown 7-Scenes scene(s) {', '.join(unknown)}; expected {', '.join(SEVEN_SCENES)}")
    seqs = [(sc, d) for sc in scenes for d in split_sequences(os.path.join(root, sc), split)]
    if split == "test":
        kw.setdefault("full_res_gt", True)
    ds = SevenScenesDataset([d for _, d in seqs], None, height, width, frame_ids, **kw)
    for (sc, _), seq in zip(seqs, ds.sequences):
        seq.name = f"{sc}/{seq.name}"
    if split == "test":
        ds.items = [(si, i) for si, i in ds.items if ds.sequences[si].extra["frame_numbers"][i] % test_every == 0]
    return ds


def _refuse_bare_sequence(root) -> None:
    """ValueError pointing to ``--data rgbd`` when ``root`` (or a subfolder) is an RGB-D sequence folder."""
    if is_sequence_dir(root) or any(is_sequence_dir(os.path.join(root, d)) for d in os.listdir(root)):
        raise ValueError(f"{root}: an RGB-D sequence (frame-XXXXXX.color.png ...) but no 7-Scenes scene folder "
                         f"({', '.join(SEVEN_SCENES)}); for your own sequence use --data rgbd --root {root}")


def _row(*v, keys=("abs_rel", "rmse", "a1", "a2", "a3")):
    return {k: x for k, x in zip(keys, v) if x is not None}


#: Every table of the paper's Sec. 4 / appendix: {table: {row: {metric: value}}}. Metric keys as mi_lib.evaluate.metrics.
PAPER_TABLES = {
    "euroc_scale_ablation": {  # Table 1 (EuRoC V2_01; all rows with residual pose)
        "I. ScaleCNN +att +prob": _row(0.140, 0.518, 0.821, 0.956, 0.985),
        "II. ScaleNet +att +prob": _row(0.141, 0.519, 0.817, 0.959, 0.988),
        "III. ScaleRegressor": _row(0.139, 0.508, 0.817, 0.960, 0.987),
        "III. ScaleRegressor +att": _row(0.135, 0.501, 0.825, 0.964, 0.989),
        "III. ScaleRegressor +att +prob": _row(0.125, 0.466, 0.840, 0.965, 0.993)},
    "euroc": {  # Table 2 (EuRoC V2_01)
        "Monodepth2": _row(0.157, 0.567, 0.786, 0.941, 0.986),
        "MonoIndoor (DF)": _row(0.149, 0.535, 0.805, 0.955, 0.987),
        "MonoIndoor (RP)": _row(0.141, 0.518, 0.815, 0.961, 0.991),
        "MonoIndoor (DF + RP)": _row(0.125, 0.466, 0.840, 0.965, 0.993)},
    "nyu_ablation": {  # Table 3 (NYUv2; "RP xN" = N residual pose blocks)
        "Monodepth2": _row(0.16, 0.601, 0.767, 0.949, 0.988),
        "MonoIndoor (DF)": _row(0.152, 0.576, 0.792, 0.951, 0.987),
        "MonoIndoor (RP x1)": _row(0.142, 0.553, 0.813, 0.958, 0.988),
        "MonoIndoor (DF + RP x1)": _row(0.134, 0.526, 0.823, 0.958, 0.989),
        "MonoIndoor (RP x2)": _row(0.141, 0.548, 0.814, 0.958, 0.988),
        "MonoIndoor (DF + RP x2)": _row(0.141, 0.546, 0.818, 0.958, 0.989)},
    "nyu_comparison": {  # Table 4 (NYUv2; first block supervised)
        "Make3D (sup.)": _row(0.349, 1.214, 0.447, 0.745, 0.897),
        "Depth Transfer (sup.)": _row(0.349, 1.210),
        "Liu et al. 2014 (sup.)": _row(0.335, 1.060),
        "Ladicky et al. (sup.)": _row(None, None, 0.542, 0.829, 0.941),
        "Li et al. 2015 (sup.)": _row(0.232, 0.821, 0.621, 0.886, 0.968),
        "Roy et al. (sup.)": _row(0.187, 0.744),
        "Liu et al. 2015 (sup.)": _row(0.213, 0.759, 0.650, 0.906, 0.976),
        "Wang et al. (sup.)": _row(0.220, 0.745, 0.605, 0.890, 0.970),
        "Eigen et al. (sup.)": _row(0.158, 0.641, 0.769, 0.950, 0.988),
        "Chakrabarti et al. (sup.)": _row(0.149, 0.620, 0.806, 0.958, 0.987),
        "Laina et al. (sup.)": _row(0.127, 0.573, 0.811, 0.953, 0.988),
        "Li et al. 2017 (sup.)": _row(0.143, 0.635, 0.788, 0.958, 0.991),
        "DORN (sup.)": _row(0.115, 0.509, 0.828, 0.965, 0.992),
        "VNL (sup.)": _row(0.108, 0.416, 0.875, 0.976, 0.994),
        "Fang et al. (sup.)": _row(0.101, 0.412, 0.868, 0.958, 0.986),
        "Zhou et al.": _row(0.208, 0.712, 0.674, 0.900, 0.968),
        "Zhao et al.": _row(0.189, 0.686, 0.701, 0.912, 0.978),
        "Monodepth2": _row(0.160, 0.601, 0.767, 0.949, 0.988),
        "Bian et al.": _row(0.147, 0.536, 0.804, 0.950, 0.986),
        "MonoIndoor": _row(0.134, 0.526, 0.823, 0.958, 0.989)},
    "7scenes": {},  # Table 5, filled below: "<scene> <method> <before|after> FT" -> abs_rel, a1
    "euroc_odometry": {  # Table 7 (appendix): ATE m, RPE m, RPE deg
        "V1_03 Monodepth2": _row(0.0681, 0.0686, 1.3237, keys=("ate", "rpe_m", "rpe_deg")),
        "V1_03 MonoIndoor": _row(0.052, 0.0637, 0.7179, keys=("ate", "rpe_m", "rpe_deg")),
        "V2_01 Monodepth2": _row(0.0266, 0.0199, 1.1985, keys=("ate", "rpe_m", "rpe_deg")),
        "V2_01 MonoIndoor": _row(0.0222, 0.0109, 1.1974, keys=("ate", "rpe_m", "rpe_deg"))},
}
_7S = {"chess": (0.169, 0.719, 0.103, 0.880, 0.157, 0.750, 0.097, 0.888),
       "fire": (0.158, 0.758, 0.089, 0.916, 0.150, 0.768, 0.077, 0.939),
       "heads": (0.162, 0.749, 0.124, 0.862, 0.171, 0.727, 0.106, 0.889),
       "office": (0.132, 0.833, 0.096, 0.912, 0.130, 0.837, 0.083, 0.934),
       "pumpkin": (0.117, 0.857, 0.083, 0.946, 0.102, 0.895, 0.078, 0.945),
       "redkitchen": (0.151, 0.78, 0.101, 0.896, 0.144, 0.795, 0.094, 0.915),
       "stairs": (0.162, 0.765, 0.106, 0.855, 0.155, 0.753, 0.104, 0.857)}
for _scene, _v in _7S.items():
    for _k, (_m, _ft) in enumerate((("Bian et al.", "before"), ("Bian et al.", "after"), ("MonoIndoor", "before"),
                                     ("MonoIndoor", "after"))):
        PAPER_TABLES["7scenes"][f"{_scene} {_m} {_ft} FT"] = {"abs_rel": _v[2 * _k], "a1": _v[2 * _k + 1]}

#: Rows printed beside the project's numbers by mi_lib.evaluate, per ``--data`` name (depth) and "euroc_odometry".
PAPER_ROWS = {
    "nyu": {**PAPER_TABLES["nyu_ablation"], "Bian et al.": PAPER_TABLES["nyu_comparison"]["Bian et al."]},
    "euroc": dict(PAPER_TABLES["euroc"]),
    "7scenes": {k: v for k, v in PAPER_TABLES["7scenes"].items() if k.split()[1] == "MonoIndoor"},
    "euroc_odometry": dict(PAPER_TABLES["euroc_odometry"]),
}

"""Depth prediction on an image, a folder of images or a video (Sec. 3.2: depth = S x relative depth).

``python -m mi_lib.evaluate.predict PATH [--checkpoint CKPT | --shipped full] [--out DIR]`` writes, per frame, a colourised
``<name>_depth.png`` and the raw ``<name>_depth.npy`` (metres; up to the monocular scale ambiguity for models
trained from video alone). Images of a folder that share a name (``a.png``, ``a.jpg``) keep their extension in it
(``a_png_depth.png``, ``a_jpg_depth.png``): no input overwrites another's output. A folder's images are checked
before the first map is written; maps of frames larger than ``MAX_OUTPUT_SIDE`` are written at that long side.

Depth video (issue 32): for a video (or, with ``--video``, a folder of frames) it also writes ``<name>_depth.mp4``,
frame | colour-mapped depth side by side with ONE colour range for the whole clip, and prints the clip's temporal
stability (:mod:`mi_lib.evaluate.depth_video`), also stored in ``<name>_depth_video.json``. ``--backend onnxruntime
--onnx model.onnx`` runs a graph from ``python -m mi_lib.evaluate.export`` instead of a checkpoint (the network
runs without torch; this module still imports it).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm.auto import tqdm

from mi_lib.cli import description, user_errors
from mi_lib.data.folder import split_depth_images, VIDEO_EXTS
from mi_lib.data.io import atomic_path, check_writable, write_png
from mi_lib.checkpoint import load_model, shipped_checkpoint
from mi_lib.data.common import check_resolution
from mi_lib.data.image_files import check_decodes, image_complete, image_size
from mi_lib.evaluate.depth_video import (STATIC_RGB_CHANGE, clip_range, frame_change, range_sample, side_by_side,
                                         stability, static_mask, write_mp4)
from mi_lib.evaluate.export import OnnxDepth
from mi_lib.evaluate.figures import colorize_depth

__all__ = ["network_input", "predict_image", "frame_names", "iter_frames", "predict_path", "depth_to_mm",
           "write_depth_pngs", "clip_stats", "depth_video", "main"]

IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff"}
VIDEO_EXT = set(VIDEO_EXTS)  # the videos own_room and --data folder read
MAX_OUTPUT_SIDE = 2048  # depth maps of larger frames are written at this long side (the network sees 96x128 or so)


def _output_size(shape, max_side: int | None) -> tuple[int, int]:
    """(W, H) of the depth map of an (H0, W0, ...) frame: its own size, scaled down to ``max_side`` at most."""
    h0, w0 = shape[:2]
    s = 1.0 if not max_side else min(1.0, max_side / max(h0, w0))
    return max(1, round(w0 * s)), max(1, round(h0 * s))


@torch.no_grad()
def predict_image(model, rgb: np.ndarray, height: int, width: int, device="cpu",
                  max_side: int | None = None) -> np.ndarray:
    """(H0, W0, 3) uint8 RGB -> (H0, W0) float32 depth (metres), predicted at (height, width), resized back (to a
    long side of ``max_side`` at most, when given). ``model``: a MonoIndoor, or an :class:`OnnxDepth` graph."""
    x = network_input(rgb, height, width)
    if isinstance(model, OnnxDepth):  # --backend onnxruntime: numpy in, numpy out
        d = model(x)[0, 0]
    else:
        d = model.predict_depth(torch.from_numpy(x).to(device))[0, 0].float().cpu().numpy()
    return cv2.resize(d, _output_size(rgb.shape, max_side), interpolation=cv2.INTER_LINEAR)


def network_input(rgb: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H0, W0, 3) uint8 RGB -> the network's (1, 3, height, width) float32 input in [0, 1] (area-resized)."""
    check_resolution(height, width)
    x = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    return np.ascontiguousarray(x.transpose(2, 0, 1)[None])


def frame_names(files) -> list[str]:
    """Output names (without ``_depth.*``) of image ``files``, one each: the stem, or ``<stem>_<ext>`` where stems
    coincide (case-insensitively, as on macOS and Windows file systems). ValueError naming both inputs when two
    names still coincide (``a.png`` -> ``a_png`` next to ``a_png.bmp``)."""
    files = [Path(f) for f in files]
    stems = [f.stem.lower() for f in files]
    names = [f.stem if stems.count(f.stem.lower()) == 1 else f"{f.stem}_{f.suffix[1:].lower()}" for f in files]
    seen = {}
    for f, name in zip(files, names):
        other = seen.setdefault(name.lower(), f)
        if other is not f:
            raise ValueError(f"inputs {other.name} and {f.name} would both write {name}_depth.png/.npy; "
                             f"rename one of them")
    return names


def iter_frames(path):
    """Yield (name, RGB uint8) from an image file, a folder of images (sorted; ``*.depth.png`` skipped) or a video."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"input not found: {path}")
    if path.is_dir():
        files, depth = split_depth_images(sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXT))
        if depth:  # an RGB-D sequence folder (7-Scenes layout): its *.depth.png are GT, not frames
            print(f"note: {path}: skipping {len(depth)} depth images (*.depth.png); predicting the {len(files)} "
                  f"colour frames", file=sys.stderr)
        if not files:
            raise ValueError(f"no images ({', '.join(sorted(IMAGE_EXT))}) in folder {path}")
    elif path.suffix.lower() in VIDEO_EXT:
        cap = cv2.VideoCapture(str(path))
        i = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            yield f"{path.stem}_{i:06d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            i += 1
        cap.release()
        if i == 0:
            raise ValueError(f"video {path} has no readable frames")
        return
    else:
        files = [path]
    names = frame_names(files)
    check_images(files)
    for f, name in zip(files, names):
        bgr = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read image {f} (corrupt or not an image)")
        yield name, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def check_images(files) -> None:
    """ValueError naming the first of ``files`` cut short (:func:`mi_lib.data.image_files.image_complete`), whose
    header cannot be read, or damaged part-way (:func:`~mi_lib.data.image_files.check_decodes`): checked before the
    first depth map is written, not as the frames are reached."""
    for f in files:
        if not image_complete(f):
            raise ValueError(f"{f}: truncated image (the end of its data is missing: a copy or download cut short?);"
                             f" copy it again or move it out of the folder")
        try:
            image_size(f)
        except (OSError, ValueError, IndexError):
            raise ValueError(f"cannot read image {f} (corrupt or not an image)") from None
    check_decodes(files)


def predict_path(model, path, out_dir, height: int, width: int, device="cpu", progress: bool = True) -> int:
    """Predict every frame of ``path`` into ``out_dir`` (depth maps of at most ``MAX_OUTPUT_SIDE``, float32);
    returns the number of frames written. ValueError, before writing it, for a depth map holding NaN or inf."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = 0
    for name, rgb in tqdm(iter_frames(path), desc="predict", disable=not progress, unit="frame"):
        depth = predict_image(model, rgb, height, width, device, MAX_OUTPUT_SIDE)
        if not np.isfinite(depth).all():
            raise ValueError(f"{name}: the model predicted NaN or inf depth (a diverged checkpoint?); "
                             f"nothing written for it")
        write_png(out / f"{name}_depth.png", colorize_depth(depth))
        with atomic_path(out / f"{name}_depth.npy") as tmp:
            np.save(tmp, depth.astype(np.float32))
        n += 1
    return n


def depth_to_mm(depth: np.ndarray) -> np.ndarray:
    """(H, W) float depth in metres -> (H, W) uint16 millimetres (the 7-Scenes / ``--data rgbd`` depth PNG units);
    non-finite or non-positive -> 0 (invalid), clipped to 65534 (65535 is 7-Scenes' other invalid value)."""
    d = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.round(d * 1000.0), 0, 65534).astype(np.uint16)


def write_depth_pngs(out_dir, name: str, depth: np.ndarray) -> tuple[Path, Path]:
    """Write ``<name>_depth.png`` (colourised, :func:`mi_lib.evaluate.figures.colorize_depth`) and ``<name>_depth_mm.png``
    (16-bit millimetres, :func:`depth_to_mm`) of an (H, W) depth in metres into ``out_dir``, each atomically."""
    out = Path(out_dir)
    colour, mm = out / f"{name}_depth.png", out / f"{name}_depth_mm.png"
    write_png(colour, colorize_depth(depth))
    write_png(mm, depth_to_mm(depth))
    return colour, mm


def _saved_depths(path, out_dir):
    """Yield (name, RGB frame, depth) of every frame of ``path``, the depth read back from ``out_dir`` (the
    ``<name>_depth.npy`` that :func:`predict_path` wrote): the clip is decoded again, never held in memory."""
    for name, rgb in iter_frames(path):
        yield name, rgb, np.load(Path(out_dir) / f"{name}_depth.npy")


def clip_stats(path, out_dir) -> dict:
    """One pass over a predicted clip: its colour range (:func:`mi_lib.evaluate.depth_video.clip_range`) and temporal
    stability over static pixels (:func:`~mi_lib.evaluate.depth_video.stability`), with the all-pixel figure and the
    share of pixels that counted as static beside it."""
    samples, static, every, counted, total = [], [], [], 0, 0
    prev = None
    for _, rgb, depth in _saved_depths(path, out_dir):
        samples.append(range_sample(depth))
        frame = cv2.resize(rgb, depth.shape[::-1], interpolation=cv2.INTER_AREA)
        if prev is not None:
            change, n = frame_change(prev[1], depth, static_mask(prev[0], frame))
            static.append(change)
            every.append(frame_change(prev[1], depth)[0])
            counted, total = counted + n, total + depth.size
        prev = (frame, depth)
    vmin, vmax = clip_range(samples)
    return {"frames": len(samples), "range_m": [vmin, vmax], "range_percentiles": [2.0, 98.0],
            "stability": stability(static), "stability_all_pixels": stability(every),
            "static_fraction": counted / total if total else float("nan"),
            "static_rgb_change": STATIC_RGB_CHANGE}


def _source_fps(path, default: float) -> float:
    """The frame rate a video file states, else ``default`` (a folder of frames has none)."""
    if Path(path).suffix.lower() not in VIDEO_EXT:
        return default
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return float(fps) if np.isfinite(fps) and 0 < fps <= 1000 else default


def depth_video(path, out_dir, fps: float = 0.0) -> dict:
    """After :func:`predict_path`: ``out_dir/<name>_depth.mp4`` (frame | depth, one colour range for the clip) and
    ``<name>_depth_video.json`` (:func:`clip_stats` and the video's path); returns that dict. ``fps``: the video's
    frame rate (0: the input video's own, 10 for a folder of frames)."""
    out = Path(out_dir)
    stats = clip_stats(path, out)
    if stats["frames"] < 2:
        raise ValueError(f"{path}: a depth video needs at least 2 frames; got {stats['frames']}")
    vmin, vmax = stats["range_m"]
    video = out / f"{Path(path).stem}_depth.mp4"
    frames = (side_by_side(rgb, colorize_depth(d, vmin, vmax)) for _, rgb, d in _saved_depths(path, out))
    fps = fps or _source_fps(path, 10.0)
    write_mp4(frames, video, fps)
    stats.update(video=video.name, fps=fps)
    with atomic_path(out / f"{Path(path).stem}_depth_video.json") as tmp:
        Path(tmp).write_text(json.dumps(stats, indent=2) + "\n")
    return stats


def _print_video_summary(stats: dict, out_dir) -> None:
    lo, hi = stats["range_m"]
    print(f"wrote {Path(out_dir) / stats['video']}: {stats['frames']} frames, frame | depth, one colour range "
          f"{lo:.3f}-{hi:.3f} m for the whole clip (2nd-98th percentile of all frames)")
    print(f"temporal stability: {stats['stability']:.4f} = median over frame pairs of the median |d_t/med(d_t) - "
          f"d_t-1/med(d_t-1)| over static pixels (valid depth, RGB change < {stats['static_rgb_change'] * 255:.0f}/255;"
          f" {100 * stats['static_fraction']:.0f}% of pixels); over all pixels: {stats['stability_all_pixels']:.4f}")


def _backend(a) -> tuple:
    """(model, height, width, device) of the command line: a checkpoint under torch, or an ONNX graph."""
    if a.backend == "onnxruntime":
        if not a.onnx:
            raise ValueError("--backend onnxruntime needs --onnx MODEL.onnx (python -m mi_lib.evaluate.export writes one)")
        model = OnnxDepth(a.onnx)
        for flag, asked, have in (("--height", a.height, model.height), ("--width", a.width, model.width)):
            if asked and asked != have:
                raise ValueError(f"{flag} {asked}: {a.onnx} was exported at {model.height}x{model.width} "
                                 f"(export again with python -m mi_lib.evaluate.export --height --width)")
        return model, model.height, model.width, "cpu"
    if a.onnx:
        raise ValueError("--onnx is read only with --backend onnxruntime")
    model, cfg = load_model(a.checkpoint or shipped_checkpoint(a.shipped))
    device = "cuda" if torch.cuda.is_available() else "cpu"
    return model.to(device), a.height or cfg.data.height, a.width or cfg.data.width, device


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.evaluate.predict", description=description(__doc__))
    p.add_argument("path", help="an image, a folder of images, or a video")
    p.add_argument("--checkpoint", default=None, help="a checkpoint from mi_lib.train")
    p.add_argument("--shipped", default="full", help="name of a shipped checkpoint (used without --checkpoint)")
    p.add_argument("--out", default="runs/predict")
    p.add_argument("--height", type=int, default=0, help="network input height (default: the training height)")
    p.add_argument("--width", type=int, default=0)
    p.add_argument("--backend", choices=("torch", "onnxruntime"), default="torch",
                   help="torch: a checkpoint; onnxruntime: the graph of --onnx (the optional extra .[onnx])")
    p.add_argument("--onnx", default=None, help="an ONNX file from python -m mi_lib.evaluate.export")
    p.add_argument("--video", action=argparse.BooleanOptionalAction, default=None,
                   help="also write <name>_depth.mp4 (frame | depth, one colour range) and the stability figure "
                        "(default: on for a video input)")
    p.add_argument("--fps", type=float, default=0.0, help="the depth video's frame rate (default: the input's, or 10)")
    a = p.parse_args(argv)
    if Path(a.path).is_dir() and Path(a.out).resolve() == Path(a.path).resolve():
        raise ValueError(f"--out {a.out} is the input folder: its depth maps would be read as input next time; "
                         f"choose another folder")
    if a.fps < 0 or not np.isfinite(a.fps):
        raise ValueError(f"--fps must be positive; got {a.fps}")
    model, height, width, device = _backend(a)
    check_writable(a.out, "--out folder")
    n = predict_path(model, a.path, a.out, height, width, device)
    print(f"wrote {n} depth maps to {a.out}")
    if a.video if a.video is not None else Path(a.path).suffix.lower() in VIDEO_EXT:
        _print_video_summary(depth_video(a.path, a.out, a.fps), a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

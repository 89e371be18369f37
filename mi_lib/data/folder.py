"""Your own footage: a video file or an image folder with known intrinsics and no ground truth.

Self-supervised training (Sec. 3) needs only consecutive frames and K, so any handheld indoor video works.
``FolderDataset(path, intrinsics=...)`` takes a video (read with ``cv2.VideoCapture``; frames decoded once, resized
to the network size and kept in memory) or a folder of images (sorted by the numbers in their names). Intrinsics:
a 3x3 txt file, a (3, 3) array, (fx, fy, cx, cy) or "fx,fy,cx,cy", in pixels of the original frames (or of
``intrinsics_size=(W, H)`` when calibrated at another resolution). Samples have no ``depth_gt`` and no ``T_gt``.
The frames of a folder are checked at construction (:func:`mi_lib.data.image_files.check_frames`: a frame cut
short, an unreadable one or one of another size is named before training; PNG / JPEG from their headers and last
bytes).
A folder with ``*.depth.png`` files beside its frames is an RGB-D sequence (7-Scenes layout): it is refused here,
since its depth images are no frames; ``--data rgbd`` (:mod:`mi_lib.data.rgbd`) reads it.
"""
from __future__ import annotations

import os
import re

import cv2
import numpy as np

from mi_lib.data.io import check_intrinsics, parse_intrinsics, read_rgb, require_file
from mi_lib.data.image_files import check_frames
from mi_lib.data.sequence import Sequence, SequenceDataset

__all__ = ["IMAGE_EXTS", "VIDEO_EXTS", "DEPTH_SUFFIX", "split_depth_images", "list_images", "read_video",
           "FolderDataset"]

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff")
VIDEO_EXTS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
DEPTH_SUFFIX = ".depth.png"  # the depth images of a 7-Scenes-style RGB-D folder (frame-XXXXXX.depth.png)


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def split_depth_images(files) -> tuple[list, list]:
    """(colour, depth) of image ``files`` (paths or names, order kept): depth = names ending in ``.depth.png``."""
    is_depth = [os.path.basename(os.fspath(f)).lower().endswith(DEPTH_SUFFIX) for f in files]
    return [f for f, d in zip(files, is_depth) if not d], [f for f, d in zip(files, is_depth) if d]


def list_images(folder, skip_depth: bool = False) -> list[str]:
    """Image files of ``folder`` in natural order (frame2 before frame10). FileNotFoundError when there are none.

    ``*.depth.png`` files (an RGB-D sequence folder): ValueError pointing to ``--data rgbd``, or with ``skip_depth``
    left out of the list."""
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"image folder not found: {folder}")
    files = sorted((f for f in os.listdir(folder) if f.lower().endswith(IMAGE_EXTS)), key=_natural_key)
    files, depth = split_depth_images(files)
    if depth and not skip_depth:
        raise ValueError(f"{folder} is an RGB-D sequence folder ({len(depth)} *{DEPTH_SUFFIX} depth images beside "
                         f"{len(files)} colour frames), not a folder of frames: use --data rgbd --root {folder}")
    if not files:
        raise FileNotFoundError(f"{folder}: no images (expected files ending in {', '.join(IMAGE_EXTS)}"
                                f"{', depth images left out' if depth else ''})")
    return [os.path.join(folder, f) for f in files]


def read_video(path, stride: int = 1, max_frames: int | None = None, size: tuple[int, int] | None = None):
    """Decode a video -> (frames list of (H, W, 3) uint8 RGB, native (W, H)). Every ``stride``-th frame, at most
    ``max_frames``; ``size=(W, H)`` resizes while decoding (saves memory)."""
    path = require_file(path, "video")
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        raise ValueError(f"{path}: cannot open video (unsupported codec or not a video file)")
    frames, native, n = [], None, 0
    try:
        while max_frames is None or len(frames) < max_frames:
            ok, bgr = cap.read()
            if not ok:
                break
            if n % stride == 0:
                native = (bgr.shape[1], bgr.shape[0])
                if size is not None and native != tuple(size):
                    bgr = cv2.resize(bgr, tuple(size), interpolation=cv2.INTER_AREA)
                frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            n += 1
    finally:
        cap.release()
    if not frames:
        raise ValueError(f"{path}: no frame could be decoded")
    return frames, native


class FolderDataset(SequenceDataset):
    """Frames of one video or image folder in the common sample layout (no GT).

    Args:
        path: video file or image folder.
        intrinsics: see module docstring (required: self-supervision needs K).
        intrinsics_size: (W, H) the intrinsics refer to; default the frames' own size.
        stride: keep every ``stride``-th frame (raise it for slow-moving footage).
        max_frames: cap on the number of kept frames (videos are held in memory at height x width).
        Other args: :class:`mi_lib.data.sequence.SequenceDataset` (frame_ids default (0, -1, 1)).
    """

    def __init__(self, path, intrinsics, height: int = 256, width: int = 320, frame_ids=(0, -1, 1),
                 intrinsics_size: tuple[int, int] | None = None, stride: int = 1, max_frames: int | None = None, **kw):
        kw["load_depth"] = False
        super().__init__(height, width, frame_ids, **kw)
        if intrinsics is None:
            raise ValueError("FolderDataset needs intrinsics: a 3x3 txt file, (fx, fy, cx, cy) or 'fx,fy,cx,cy'")
        if stride < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        K = parse_intrinsics(intrinsics)
        path = os.fspath(path)
        self._frames = None
        if os.path.isdir(path):
            files = list_images(path)[::stride][:max_frames]
            h, w = check_frames(files)  # every frame whole and of one size before training (PNG / JPEG headers)
            native = (w, h)
            rgb = files
        elif os.path.isfile(path) and path.lower().endswith(VIDEO_EXTS):
            self._frames, native = read_video(path, stride, max_frames, size=(width, height))
            rgb = list(range(len(self._frames)))
        elif os.path.isfile(path):
            raise ValueError(f"{path}: expected an image folder or a video ({', '.join(VIDEO_EXTS)})")
        else:
            raise FileNotFoundError(f"video or image folder not found: {path}")
        ref = tuple(intrinsics_size) if intrinsics_size is not None else native
        check_intrinsics(K, ref[0], ref[1], f"intrinsics {intrinsics!r} for {path}")
        K = K.copy()
        if ref != native:  # calibrated at another resolution: rescale to the frames
            K[0] *= native[0] / ref[0]
            K[1] *= native[1] / ref[1]
        if self._frames is not None:  # frames were resized while decoding
            K[0] *= width / native[0]
            K[1] *= height / native[1]
        self.native_size = native
        self.sequences = [Sequence(os.path.basename(os.path.normpath(path)), rgb, K)]
        self._finalize(f"folder {path}")

    def load_rgb(self, seq: Sequence, i: int) -> np.ndarray:
        if self._frames is not None:
            return self._frames[seq.rgb[i]]
        img = read_rgb(seq.rgb[i])
        if (img.shape[1], img.shape[0]) != self.native_size:
            raise ValueError(f"{seq.rgb[i]}: image is {img.shape[1]}x{img.shape[0]}, expected "
                             f"{self.native_size[0]}x{self.native_size[1]} like the first frame")
        return img

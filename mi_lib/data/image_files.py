"""Image files checked from their bytes, before anything is decoded: the size from a PNG / JPEG header, whether a
file holds its end (a copy or download cut short keeps a readable header but loses its end), and one size for every
colour frame of a sequence; and, for the few frames of one's own footage, whether a JPEG decodes without damage
(:func:`check_decodes`). Used by every folder reader (:mod:`mi_lib.data.rgbd`,
:mod:`~mi_lib.data.paired`, :mod:`~mi_lib.data.folder`, :mod:`~mi_lib.data.tum`) and by :mod:`mi_lib.experiments.own_room`.
"""
from __future__ import annotations

import os
import struct
import tempfile

import cv2

from mi_lib.data.io import read_rgb

__all__ = ["image_size", "image_complete", "check_frames", "jpeg_damage", "check_decodes"]


def image_size(path) -> tuple[int, int]:
    """(W, H) of an image from its PNG / JPEG header (no decoding); other files are decoded."""
    with open(path, "rb") as fh:
        head = fh.read(24)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            return struct.unpack(">II", head[16:24])
        if head[:2] == b"\xff\xd8":
            fh.seek(2)
            while (seg := fh.read(4))[:1] == b"\xff" and len(seg) == 4:
                if 0xC0 <= seg[1] <= 0xCF and seg[1] not in (0xC4, 0xC8, 0xCC):  # start of frame
                    if len(sof := fh.read(5)) < 5:
                        break
                    h, w = struct.unpack(">xHH", sof)
                    return w, h
                fh.seek(struct.unpack(">H", seg[2:])[0] - 2, 1)
    img = read_rgb(path)
    return img.shape[1], img.shape[0]


def image_complete(path) -> bool:
    """Whether a PNG / JPEG file holds its end (the IEND chunk; an end-of-image marker after the last scan), read
    from its last bytes: a file cut short (a killed copy or download) keeps a readable header but loses its end.
    Other formats: True (they are decoded to be sized)."""
    with open(path, "rb") as fh:
        head = fh.read(8)
        fh.seek(max(0, fh.seek(0, 2) - 32))
        tail = fh.read()
        if head == b"\x89PNG\r\n\x1a\n":
            if b"IEND" in tail:
                return True
            fh.seek(0)
            return b"IEND" in fh.read()  # bytes after the IEND chunk
        if head[:2] == b"\xff\xd8":
            if b"\xff\xd9" in tail:
                return True
            fh.seek(0)
            data = fh.read()  # bytes after the image (a phone's motion photo): the end follows the last scan
            return data.rfind(b"\xff\xda") > 0 and b"\xff\xd9" in data[data.rfind(b"\xff\xda"):]
    return True


def check_frames(paths) -> tuple[int, int]:
    """(H, W) shared by every colour frame, from the file headers (PNG / JPEG are not decoded); ValueError naming
    the first frame that is cut short (:func:`image_complete`), unreadable, or of another size than the first."""
    sizes = []
    for p in paths:
        if not image_complete(p):
            raise ValueError(f"{p}: truncated image (the end of its data is missing: a copy or download cut "
                             f"short?); copy it again or delete it")
        sizes.append(image_size(p))
    for p, s in zip(paths, sizes):
        if s != sizes[0]:
            raise ValueError(f"{p}: colour frame is {s[0]}x{s[1]}, but {os.path.basename(paths[0])} is "
                             f"{sizes[0][0]}x{sizes[0][1]} (the frames of a sequence must share one size)")
    return sizes[0][1], sizes[0][0]


def jpeg_damage(path) -> str | None:
    """libjpeg's complaint while decoding the JPEG ``path`` ("Corrupt JPEG data: ..."), or None when it decodes
    cleanly or is no JPEG. A JPEG damaged mid-stream keeps its header and its end marker, and OpenCV decodes it
    with grey or smeared blocks, saying so only on the C library's stderr: that stream is read here."""
    with open(path, "rb") as fh:
        if fh.read(2) != b"\xff\xd8":
            return None
    with tempfile.TemporaryFile() as err:
        saved = os.dup(2)
        os.dup2(err.fileno(), 2)  # libjpeg writes its warnings to the process's fd 2
        try:
            img = cv2.imread(os.fspath(path), cv2.IMREAD_COLOR)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        err.seek(0)
        said = err.read().decode(errors="replace")
    lines = [ln.strip() for ln in said.splitlines() if "JPEG" in ln or "jpeg" in ln]
    if img is None:
        return lines[0] if lines else "cannot be decoded"
    return lines[0] if lines else None


def check_decodes(paths) -> None:
    """ValueError naming the first JPEG of ``paths`` that decodes with damage (:func:`jpeg_damage`); decodes each
    one, so it is for the frames of one clip (own_room, predict), not a whole dataset."""
    for p in paths:
        problem = jpeg_damage(p)
        if problem:
            raise ValueError(f"{p}: damaged image ({problem}): its data is corrupt part-way through; copy it again "
                             f"or move it out of the folder")

"""Shared readers for the real datasets (Sec. 4: NYUv2, EuRoC MAV, 7-Scenes; plus TUM RGB-D and user folders).

Image decoders (PNG / PPM / PGM, 8 and 16 bit), small text matrices and intrinsics and atomic writes; the
quaternions and pose interpolation (lerp position, slerp rotation) are in :mod:`mi_lib.data.quaternion`.
Every reader raises ValueError or
FileNotFoundError naming the file and what was expected, so a bad download or a wrong folder layout is a
clear message, never a crash deep inside a DataLoader worker.

Units: images (H, W, 3) uint8 RGB; depth (H, W) float32 metres with 0 = invalid; poses (4, 4) float64.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np


__all__ = ["read_rgb", "read_netpbm", "read_depth_png", "read_sun_depth", "read_matrix_txt", "parse_intrinsics",
           "check_intrinsics", "atomic_path", "write_png", "disk_full_named", "DISK_FULL_BYTES", "write_text",
           "require_file", "require_dir", "check_writable"]


def require_file(path, what: str = "file") -> str:
    """Return ``str(path)`` or raise FileNotFoundError naming the missing ``what``."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{what} not found: {path}")
    return path


def require_dir(path, what: str = "folder") -> str:
    path = os.fspath(path)
    if not os.path.isdir(path):
        raise FileNotFoundError(f"{what} not found: {path}")
    return path


# ----------------------------------------------------------------------------------------------------- images
def read_netpbm(path, byte_order: str = "big") -> np.ndarray:
    """Binary PGM (P5) / PPM (P6) -> (H, W) or (H, W, 3) uint8 / uint16.

    16-bit samples are big-endian by the Netpbm spec; ``byte_order="little"`` reads files that break it (NYUv2 raw
    ``d-*.pgm`` depth is stored little-endian: the NYU toolbox calls ``swapbytes`` after ``imread``).
    """
    path = require_file(path, "Netpbm image")
    with open(path, "rb") as fh:
        data = fh.read()
    # header: magic, width, height, maxval, separated by whitespace, '#' comments allowed, one whitespace byte after
    tokens, pos = [], 0
    while len(tokens) < 4:
        m = re.compile(rb"\s*(#[^\n]*\n\s*)*(\S+)").match(data, pos)
        if m is None:
            raise ValueError(f"{path}: truncated Netpbm header (expected 'P5|P6 width height maxval')")
        tokens.append(m.group(2))
        pos = m.end()
    pos += 1
    magic = tokens[0]
    if magic not in (b"P5", b"P6"):
        raise ValueError(f"{path}: expected a binary PGM (P5) or PPM (P6), got magic {magic[:8]!r}")
    try:
        w, h, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise ValueError(f"{path}: bad Netpbm header {b' '.join(tokens)[:60]!r}") from None
    ch = 3 if magic == b"P6" else 1
    if not 0 < maxval < 65536:
        raise ValueError(f"{path}: maxval {maxval} outside 1..65535")
    dt = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2" if byte_order == "big" else "<u2")
    need = w * h * ch * dt.itemsize
    if len(data) - pos < need:
        raise ValueError(f"{path}: truncated image data: {len(data) - pos} bytes, expected {need} for "
                         f"{w}x{h}x{ch} at maxval {maxval}")
    arr = np.frombuffer(data, dtype=dt, count=w * h * ch, offset=pos).reshape((h, w, ch) if ch == 3 else (h, w))
    return arr.astype(np.uint16) if dt.itemsize == 2 else arr.copy()


def read_rgb(path, size: tuple[int, int] | None = None) -> np.ndarray:
    """Colour (or grey, replicated to 3 channels) image file -> (H, W, 3) uint8 RGB.

    PPM / PGM go through :func:`read_netpbm`; everything else through OpenCV. 16-bit colour is scaled to 8 bit.
    ``size=(W, H)`` checks the image size (ValueError when it differs).
    """
    path = require_file(path, "image")
    if path.lower().endswith((".ppm", ".pgm")):
        img = read_netpbm(path)
    else:
        img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{path}: cannot decode image (corrupt or not an image file)")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        raise ValueError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, expected {size[0]}x{size[1]}")
    return np.ascontiguousarray(img)


def read_depth_png(path, scale: float, invalid: tuple[int, ...] = (0,), size: tuple[int, int] | None = None):
    """16-bit single-channel depth PNG -> (H, W) float32 metres = value / scale, listed ``invalid`` values -> 0.

    scale: 1000 for millimetres (7-Scenes), 5000 for TUM RGB-D. Raises ValueError for 8-bit or multi-channel files.
    """
    path = require_file(path, "depth image")
    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"{path}: cannot decode depth image (corrupt or not an image file)")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"{path}: expected a 16-bit single-channel depth PNG, got dtype {raw.dtype} with shape "
                         f"{raw.shape}")
    if size is not None and (raw.shape[1], raw.shape[0]) != tuple(size):
        raise ValueError(f"{path}: depth is {raw.shape[1]}x{raw.shape[0]}, expected {size[0]}x{size[1]}")
    depth = raw.astype(np.float32) / float(scale)
    for v in invalid:
        depth[raw == v] = 0.0
    return depth


def read_sun_depth(path) -> np.ndarray:
    """SUN RGB-D / SUN3D depth PNG (uint16 with a 3-bit rotation) -> (H, W) float32 metres = ((v >> 3) | (v << 13))
    / 1000 in 16-bit arithmetic, 0 = invalid."""
    path = require_file(path, "SUN depth image")
    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise ValueError(f"{path}: expected a 16-bit single-channel SUN depth PNG")
    v = ((raw >> 3) | (raw << 13)).astype(np.uint16)
    return v.astype(np.float32) / 1000.0


# ----------------------------------------------------------------------------------------------- text, intrinsics
def read_matrix_txt(path, shape=(3, 3)) -> np.ndarray:
    """Whitespace/comma separated numbers -> float64 array of ``shape`` (e.g. a 3x3 K or a 4x4 pose)."""
    path = require_file(path, "matrix text file")
    with open(path) as fh:
        text = "\n".join(line for line in fh if not line.lstrip().startswith("#"))
    try:
        vals = np.array([float(t) for t in re.split(r"[\s,]+", text.strip()) if t], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{path}: expected {shape[0]}x{shape[1]} numbers, found non-numeric text") from None
    if vals.size != int(np.prod(shape)):
        raise ValueError(f"{path}: expected {int(np.prod(shape))} numbers ({shape[0]}x{shape[1]}), got {vals.size}")
    return vals.reshape(shape)


def parse_intrinsics(spec) -> np.ndarray:
    """K (3, 3) float64 from a 3x3 txt file path, a (3, 3) array, (fx, fy, cx, cy), or the string "fx,fy,cx,cy"."""
    if isinstance(spec, (str, os.PathLike)) and os.path.exists(os.fspath(spec)):
        return read_matrix_txt(spec, (3, 3))
    if isinstance(spec, str):
        try:
            spec = [float(t) for t in re.split(r"[\s,]+", spec.strip()) if t]
        except ValueError:
            raise ValueError(f"intrinsics {spec!r}: expected a 3x3 txt file or 'fx,fy,cx,cy'") from None
    arr = np.asarray(spec, dtype=np.float64)
    if arr.shape == (3, 3):
        return arr.copy()
    if arr.shape == (4,):
        fx, fy, cx, cy = arr
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
    raise ValueError(f"intrinsics: expected a 3x3 matrix, a 3x3 txt file or (fx, fy, cx, cy); got shape {arr.shape}")


#: fx, fy as multiples of the image width: a horizontal field of view of about 0.6 to 170 degrees
FOCAL_RANGE = (0.05, 100.0)


def _fov(focal_over_width: float) -> float:
    """Horizontal field of view (degrees) of a focal length of ``focal_over_width`` x the image width."""
    return float(np.degrees(2 * np.arctan(0.5 / focal_over_width)))


def check_intrinsics(K: np.ndarray, width: int, height: int, source: str = "intrinsics", centre_tol: float = 0.25):
    """ValueError unless K is a finite pinhole matrix, fx and fy within ``FOCAL_RANGE`` x the width, whose principal
    point lies within ``centre_tol`` x size of the centre of a ``width`` x ``height`` image (intrinsics for another
    resolution fail this)."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape == (3, 3) and not np.isfinite(K).all():
        raise ValueError(f"{source}: K = {K.tolist()} holds NaN or inf: fx, fy, cx, cy must be finite numbers")
    if K.shape == (3, 3) and K[0, 0] > 0 and K[1, 1] > 0 and not all(
            FOCAL_RANGE[0] * width <= f <= FOCAL_RANGE[1] * width for f in (K[0, 0], K[1, 1])):
        raise ValueError(f"{source}: fx, fy = {K[0, 0]:g}, {K[1, 1]:g} give no plausible field of view for "
                         f"{width}x{height} images (fx, fy between {FOCAL_RANGE[0]:g} and {FOCAL_RANGE[1]:g} x the "
                         f"width: {_fov(FOCAL_RANGE[1]):.1f} to {_fov(FOCAL_RANGE[0]):.0f} deg horizontally)")
    ok = (K.shape == (3, 3) and K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1])
          and abs(K[0, 2] - width / 2) < centre_tol * width and abs(K[1, 2] - height / 2) < centre_tol * height)
    if not ok:
        raise ValueError(f"{source}: K = {np.round(K, 3).tolist()} does not match {width}x{height} images (expected "
                         f"fx, fy > 0, last row 0 0 1 and the principal point near the centre ({width / 2:g}, "
                         f"{height / 2:g}); intrinsics for another resolution?)")


# ------------------------------------------------------------------------------------------------ atomic writes
DISK_FULL_BYTES = 1 << 20  # less free space than this after a failed write: the disk is full


def check_writable(folder, what: str = "output folder") -> Path:
    """Create ``folder`` (with its parents) and check that this process may write into it. ValueError in one line
    naming it when not (a path below a file, no permission, a read-only file system). Returns it as a Path."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot write to the {what} {folder}: {e.strerror or e}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write to the {what} {folder}: permission denied or a read-only file system")
    return folder


def _disk_full(e: BaseException, folder) -> bool:
    """Whether write error ``e`` means a full disk: ENOSPC (EDQUOT, a quota), or a writer that reports it in
    its own words (numpy's "N requested and M written", torch's "file write failed") with the disk nearly full."""
    if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    try:
        return shutil.disk_usage(folder).free < DISK_FULL_BYTES
    except OSError:
        return False


@contextlib.contextmanager
def disk_full_named(path):
    """Turn a full disk while writing ``path`` (OSError, or a writer's RuntimeError) into OSError "disk full
    writing PATH" (errno ENOSPC), one line for :func:`mi_lib.cli.user_errors`; other errors pass unchanged."""
    try:
        yield
    except (OSError, RuntimeError) as e:
        if not _disk_full(e, os.path.dirname(os.path.abspath(os.fspath(path)))):
            raise
        err = OSError(f"disk full writing {os.fspath(path)}")
        err.errno = errno.ENOSPC
        raise err from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None):
    """Yield a temporary path in ``path``'s folder; on success it is renamed onto ``path`` (os.replace), on error
    removed, so a reader never sees a half-written file; it gets the permissions of a plain ``open`` (umask), and a
    full disk is "disk full writing PATH" (:func:`disk_full_named`). ``suffix`` defaults to the target's extension
    (OpenCV picks the encoder from it)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    suffix = os.path.splitext(path)[1] if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp" + suffix, dir=folder)
    os.close(fd)
    try:
        with disk_full_named(path):
            yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would hide it from the others sharing the folder
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


def write_png(path, img: np.ndarray) -> None:
    """Atomically write (H, W) uint8/uint16 or (H, W, 3) uint8 RGB as PNG."""
    img = np.asarray(img)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    with atomic_path(path, ".png") as tmp:
        if not cv2.imwrite(tmp, img):
            raise OSError(f"could not write {path}")


def write_text(path, text: str) -> None:
    """Atomically write a text file."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)

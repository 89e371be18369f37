"""Procedural material textures for the synthetic indoor world (MonoIndoor Sec. 3.1: the photometric loss needs
image gradients, so every surface carries detail at several scales; Sec. 1: real rooms also have weakly textured walls).

Every generator returns a small *periodic* (seamlessly tiling) albedo image ``(T, T, 3)`` float32 in [0, 1], built from
numpy only and fully determined by the ``np.random.Generator`` it is given. :func:`build_atlas` packs the textures of
a scene and their mip pyramids (2x2 box filter, levels T, T/2, ..., 1) into one 2-D atlas that the renderer samples
with trilinear filtering (see ``render.py``), so a texture looks the same at any image resolution.

Kinds: ``plaster`` (weak texture), ``paint`` (wallpaper stripes/diamonds), ``tiles``, ``wood``, ``brick``, ``carpet``,
``fabric`` (checker weave), ``concrete``, ``poster`` (non-repeating pictures, one copy per poster).
"""
from __future__ import annotations

import colorsys

import numpy as np

__all__ = ["TEXTURE_SIZE", "KINDS", "make_texture", "mip_pyramid", "build_atlas_2d", "fbm"]

TEXTURE_SIZE = 128
KINDS = ("plaster", "paint", "tiles", "wood", "brick", "carpet", "fabric", "concrete", "poster")


def fbm(rng: np.random.Generator, size: int = TEXTURE_SIZE, beta: float = 2.0, fmin: float = 1.0,
        fmax: float | None = None) -> np.ndarray:
    """Periodic fractal noise (size, size) float32, zero mean, unit std: white noise shaped by 1/f^(beta/2) in Fourier.

    ``fmin``/``fmax`` bound the spatial frequency in cycles per texture (so the detail scales are explicit).
    """
    fmax = size / 2 if fmax is None else fmax
    white = rng.standard_normal((size, size))
    fy = np.fft.fftfreq(size)[:, None] * size
    fx = np.fft.fftfreq(size)[None, :] * size
    f = np.sqrt(fx ** 2 + fy ** 2)
    amp = np.where((f >= fmin) & (f <= fmax), np.maximum(f, 1e-6) ** (-beta / 2), 0.0)
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * amp))
    return ((out - out.mean()) / (out.std() + 1e-12)).astype(np.float32)


def _color(rng, h=None, s=(0.2, 0.6), v=(0.45, 0.9)) -> np.ndarray:
    h = rng.random() if h is None else h
    return np.array(colorsys.hsv_to_rgb(h % 1.0, rng.uniform(*s), rng.uniform(*v)), dtype=np.float32)


def _grid(size):
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size  # (T, T) in [0, 1)
    return x, y


def _mix(a, b, w):
    """Blend colours a, b (3,) with weights w (T, T) -> (T, T, 3)."""
    return a[None, None] * (1 - w[..., None]) + b[None, None] * w[..., None]


def _plaster(rng, T):
    base = _color(rng, s=(0.02, 0.15), v=(0.6, 0.85))
    n = 0.025 * fbm(rng, T, 2.5, 1, 16) + 0.012 * fbm(rng, T, 1.0, 16)  # weak: ~2-3 % contrast
    return base[None, None] * (1 + n[..., None])


def _paint(rng, T):
    x, y = _grid(T)
    a = _color(rng)
    b = (a * rng.uniform(0.55, 0.75) if rng.random() < 0.5 else _color(rng)).astype(np.float32)
    k = int(rng.integers(4, 12))
    if rng.random() < 0.5:  # stripes
        w = 0.5 + 0.5 * np.sign(np.sin(2 * np.pi * k * x))
    else:  # diamonds
        w = ((np.abs(((k * (x + y)) % 1) - 0.5) + np.abs(((k * (x - y)) % 1) - 0.5)) < 0.5).astype(np.float32)
    img = _mix(a, b, 0.2 + 0.6 * w)
    return img * (1 + 0.08 * fbm(rng, T, 1.5, 2)[..., None])


def _tiles(rng, T):
    x, y = _grid(T)
    n = int(rng.choice([2, 4, 8]))
    base, grout = _color(rng, v=(0.55, 0.95)), _color(rng, s=(0.0, 0.1), v=(0.25, 0.5))
    ix, iy = np.floor(x * n).astype(int), np.floor(y * n).astype(int)
    jitter = rng.uniform(-0.12, 0.12, (n, n)).astype(np.float32)[iy, ix]
    gw = 0.04 * n / 4
    line = ((x * n) % 1 < gw) | ((y * n) % 1 < gw)
    img = base[None, None] * (1 + jitter[..., None] + 0.05 * fbm(rng, T, 1.5, 4)[..., None])
    img[line] = grout
    return img


def _wood(rng, T):
    x, y = _grid(T)
    dark, light = _color(rng, h=rng.uniform(0.04, 0.11), s=(0.45, 0.7), v=(0.25, 0.45)), \
        _color(rng, h=rng.uniform(0.06, 0.12), s=(0.35, 0.6), v=(0.55, 0.8))
    k = int(rng.integers(6, 16))
    warp = 0.6 * fbm(rng, T, 3.0, 1, 6)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (k * x + warp))
    img = _mix(dark, light, rings ** 2)
    return img * (1 + 0.08 * fbm(rng, T, 0.8, 20)[..., None])  # fine grain


def _brick(rng, T):
    x, y = _grid(T)
    rows, cols = int(rng.choice([4, 8])), int(rng.choice([2, 4]))
    brick, mortar = _color(rng, h=rng.uniform(0.0, 0.08), s=(0.4, 0.7), v=(0.4, 0.7)), \
        _color(rng, s=(0.0, 0.1), v=(0.6, 0.8))
    r = np.floor(y * rows).astype(int)
    xs = x * cols + 0.5 * (r % 2)
    c = np.floor(xs).astype(int) % cols
    jitter = rng.uniform(-0.15, 0.15, (rows, cols)).astype(np.float32)[r, c]
    line = ((y * rows) % 1 < 0.08) | (xs % 1 < 0.05)
    img = brick[None, None] * (1 + jitter[..., None] + 0.08 * fbm(rng, T, 1.2, 4)[..., None])
    img[line] = mortar
    return img


def _carpet(rng, T):
    a, b = _color(rng, s=(0.3, 0.7), v=(0.3, 0.6)), _color(rng, s=(0.3, 0.7), v=(0.3, 0.6))
    w = np.clip(0.5 + 0.25 * fbm(rng, T, 3.0, 1, 8) + 0.15 * fbm(rng, T, 0.5, 16), 0, 1)
    return _mix(a, b, w)


def _fabric(rng, T):
    x, y = _grid(T)
    k = int(rng.choice([4, 8, 16]))
    a, b = _color(rng), _color(rng)
    w = (((np.floor(x * k) + np.floor(y * k)) % 2) * 0.7 + 0.15).astype(np.float32)
    return _mix(a, b, w) * (1 + 0.07 * fbm(rng, T, 1.0, 8)[..., None])


def _concrete(rng, T):
    base = _color(rng, s=(0.0, 0.08), v=(0.45, 0.7))
    n = 0.12 * fbm(rng, T, 2.0, 1, 32) + 0.08 * (rng.random((T, T)) < 0.02)
    return base[None, None] * (1 + n[..., None] - 0.05 * fbm(rng, T, 3.0, 1, 4)[..., None])


def _poster(rng, T):
    x, y = _grid(T)
    img = _mix(_color(rng, v=(0.5, 1.0)), _color(rng, v=(0.2, 0.8)), y)  # gradient background
    for _ in range(int(rng.integers(4, 9))):
        col = _color(rng, s=(0.4, 1.0), v=(0.2, 1.0))
        cx, cy, r = rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9), rng.uniform(0.05, 0.3)
        if rng.random() < 0.5:
            m = (x - cx) ** 2 + (y - cy) ** 2 < r ** 2
        else:
            m = (np.abs(x - cx) < r) & (np.abs(y - cy) < r * rng.uniform(0.2, 1.0))
        img[m] = col
    for i in range(int(rng.integers(2, 6))):  # "text" lines
        y0 = rng.uniform(0.05, 0.3) + 0.06 * i
        m = (np.abs(y - y0) < 0.012) & (np.sin(2 * np.pi * 40 * x) > -0.3) & (x > 0.1) & (x < rng.uniform(0.4, 0.9))
        img[m] = 0.1
    photo = (np.abs(x - rng.uniform(0.3, 0.7)) < 0.2) & (np.abs(y - rng.uniform(0.5, 0.8)) < 0.15)
    img[photo] = np.clip(0.5 + 0.2 * np.stack([fbm(rng, T, 2.0, 2) for _ in range(3)], -1), 0, 1)[photo]
    img = img * (1 + 0.05 * fbm(rng, T, 1.0, 8)[..., None])  # paper grain
    frame = (x < 0.03) | (x > 0.97) | (y < 0.03) | (y > 0.97)  # uniform border: wrap-around filtering is harmless
    img[frame] = 0.95
    return img


_GENERATORS = {"plaster": _plaster, "paint": _paint, "tiles": _tiles, "wood": _wood, "brick": _brick,
               "carpet": _carpet, "fabric": _fabric, "concrete": _concrete, "poster": _poster}


def make_texture(kind: str, rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """One albedo texture of ``kind`` (see :data:`KINDS`): (size, size, 3) float32 in [0.02, 0.98], periodic
    (except ``poster``). ``size`` must be a power of two (for the mip pyramid)."""
    if kind not in _GENERATORS:
        raise ValueError(f"unknown texture kind {kind!r}; expected one of {KINDS}")
    if size < 2 or size & (size - 1):
        raise ValueError(f"texture size must be a power of two >= 2; got {size}")
    img = _GENERATORS[kind](rng, size)
    if kind not in ("plaster", "poster"):  # large-scale stains: one more scale of detail
        img = img * (1 + 0.07 * fbm(rng, size, 3.0, 1, 4)[..., None])
    return np.clip(img, 0.02, 0.98).astype(np.float32)


def mip_pyramid(tex: np.ndarray) -> list[np.ndarray]:
    """(T, T, 3) -> [level 0 (T, T, 3), level 1 (T/2, T/2, 3), ..., (1, 1, 3)] by 2x2 box filtering."""
    levels = [tex.astype(np.float32)]
    while levels[-1].shape[0] > 1:
        a = levels[-1]
        levels.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
    return levels


def build_atlas_2d(textures: list[np.ndarray]):
    """Pack textures (each (T, T, 3), same power-of-two T) and their mip pyramids into one 2-D atlas image.

    Material m occupies the row band y in [m (T + 2), (m + 1)(T + 2)); its level l sits at x offset
    sum_{j < l} (T_j + 2). Every tile is padded by one texel of wrapped content so bilinear taps wrap seamlessly.

    Returns:
        atlas: (H_a, W_a, 3) float32. tile_org: (M, L, 2) int64 (x, y) of each tile's padded corner. L = log2(T) + 1.
    """
    T = textures[0].shape[0]
    L = int(np.log2(T)) + 1
    widths = [(T >> l) + 2 for l in range(L)]
    atlas = np.zeros((len(textures) * (T + 2), sum(widths), 3), dtype=np.float32)
    org = np.zeros((len(textures), L, 2), dtype=np.int64)
    for m, tex in enumerate(textures):
        if tex.shape != (T, T, 3):
            raise ValueError(f"texture {m} has shape {tex.shape}, expected {(T, T, 3)}")
        x0 = 0
        for l, lev in enumerate(mip_pyramid(tex)):
            y0 = m * (T + 2)
            n = lev.shape[0] + 2
            atlas[y0:y0 + n, x0:x0 + n] = np.pad(lev, ((1, 1), (1, 1), (0, 0)), mode="wrap")
            org[m, l] = (x0, y0)
            x0 += widths[l]
    return atlas, org, L

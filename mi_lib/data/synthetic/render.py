"""Vectorised ray caster for the synthetic rooms (MonoIndoor Sec. 3.1: the view synthesis of Eq. 2-4 assumes a static
Lambertian world seen by a pinhole camera; this renderer produces exactly such images plus their metric GT).

One ray per pixel centre: pixel (u, v) at integer coordinates, direction ``R_wc K^-1 [u, v, 1]^T``. That direction has
unit camera-z, so the ray parameter of the hit *is* the z-depth (not the ray length). The same pixel convention as
``mi_lib.geometry`` (pixel centres at integers, ``scale_intrinsics`` for other resolutions), so warping rendered frames
with the GT depth and pose reproduces the target up to sampling. All rays are intersected with the room (exit face)
and with all furniture boxes in the view frustum at once (slab test on (N, P) tensors); shading is Lambertian:
``rgb = albedo * (ambient + (1 - ambient) * k * sum_l P_l max(0, n.l) / (1 + d_l^2 / r0^2)) * exposure``, a function of
the surface point only, so it is view independent (brightness constancy holds up to the per-frame exposure gain).
Albedo comes from the scene's textures by trilinear mip-mapped lookup (level from the pixel footprint on the surface,
plus ``LOD_BIAS``), so the images look alike at every resolution and carry no aliasing.
"""
from __future__ import annotations

import contextlib
import math
import time

import numpy as np
import torch
import torch.nn.functional as F

from ...geometry import scale_intrinsics
from .scene import Scene
from .textures import build_atlas_2d

__all__ = ["NYU_K", "BASE_SIZE", "default_intrinsics", "render_frame", "render_torch", "bench_render"]

#: NYU-like pinhole intrinsics at 640 x 480 (the default camera of the synthetic world).
NYU_K = np.array([[518.9, 0.0, 320.0], [0.0, 518.9, 240.0], [0.0, 0.0, 1.0]])
BASE_SIZE = (480, 640)  # (H, W) NYU_K refers to
_UV_AXES = torch.tensor([[1, 2], [0, 2], [0, 1]])
_LIGHT_R0 = 2.0
#: mip level bias: +1 level (2x wider texture filter) stands in for lens / sensor blur; it keeps near-Nyquist texture
#: content, which no bilinear warp can reproduce, low (warp residual ~0.1x the unwarped error instead of ~0.2x)
LOD_BIAS = 1.0
#: image rows per band of the box test: each band tests only the boxes whose projection reaches its rows
BAND_ROWS = 16
_RAY_CACHE: dict = {}


def default_intrinsics(height: int, width: int) -> np.ndarray:
    """(3, 3) float64 NYU-like K scaled to (height, width) with ``geometry.scale_intrinsics`` (fx * W/640, ...)."""
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive; got height={height}, width={width}")
    return scale_intrinsics(NYU_K, width / BASE_SIZE[1], height / BASE_SIZE[0])


def _scene_tensors(scene: Scene, device) -> dict:
    key = str(device)
    c = scene.cache.get(key)
    if c is None:
        atlas2d, tile_org, levels = build_atlas_2d(scene.textures)
        f32 = dict(device=device, dtype=torch.float32)
        lights = torch.tensor(scene.lights, **f32)
        power = torch.tensor(scene.light_power, **f32)
        # normalise the light so the brightest floor point gets shade ambient + 0.85 (1 - ambient)
        gx, gy = np.meshgrid(np.linspace(0.1, 0.9, 7) * scene.size[0], np.linspace(0.1, 0.9, 7) * scene.size[1])
        floor = torch.tensor(np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1), **f32)
        vec = lights[:, None] - floor[None]  # (NL, G, 3)
        d2 = (vec ** 2).sum(-1)
        irr = (power[:, None] * vec[..., 2] / d2.sqrt() / (1 + d2 / _LIGHT_R0 ** 2)).sum(0)
        c = dict(atlas2d=torch.from_numpy(atlas2d).permute(2, 0, 1)[None].contiguous().to(device),
                 tile_org=torch.from_numpy(tile_org.reshape(-1, 2)).float().to(device),
                 tile_size=torch.tensor([float(scene.textures[0].shape[0] >> l) for l in range(levels)], **f32),
                 levels=levels, T=scene.textures[0].shape[0], size=torch.tensor(scene.size, **f32),
                 lo=torch.tensor(scene.box_lo, **f32), hi=torch.tensor(scene.box_hi, **f32),
                 lo64=scene.box_lo, hi64=scene.box_hi,
                 surf=torch.tensor(scene.surfaces, **f32), mat=torch.tensor(scene.surfaces[:, 0], device=device).long(),
                 lights=lights, lightsT=lights.T.contiguous(), power=power * (0.85 / float(irr.max())), uv_axes=_UV_AXES.to(device))
        scene.cache[key] = c
    return c


def _camera_rays(K: np.ndarray, height: int, width: int, device) -> torch.Tensor:
    """(P, 3) float32 camera-frame ray directions with z = 1 for pixels in row-major order, P = H * W. Cached."""
    key = (height, width, tuple(np.round(np.asarray(K, float).ravel(), 9)), str(device))
    rays = _RAY_CACHE.get(key)
    if rays is None:
        v, u = np.mgrid[0:height, 0:width].astype(np.float64)
        pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 0)  # (3, P)
        r = np.linalg.inv(np.asarray(K, float)) @ pix
        rays = torch.tensor((r / r[2:3]).T, dtype=torch.float32, device=device)  # (P, 3)
        if len(_RAY_CACHE) > 32:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return rays


def _visible_boxes(c: dict, R: np.ndarray, o: np.ndarray, K: np.ndarray, height: int, width: int) -> np.ndarray:
    """Indices of boxes that may intersect the view frustum (all 8 corners outside one side plane -> culled)."""
    lo, hi = c["lo64"], c["hi64"]
    if len(lo) == 0:
        return np.zeros(0, dtype=np.int64)
    sel = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=float)  # (8, 3)
    corners = lo[:, None] + sel[None] * (hi - lo)[:, None]  # (N, 8, 3) world
    cam = (corners - o) @ R  # (N, 8, 3) camera frame (R = R_wc)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    planes = np.array([[fx, 0, cx + 0.5], [-fx, 0, width - 0.5 - cx], [0, fy, cy + 0.5],
                       [0, -fy, height - 0.5 - cy], [0, 0, 1.0]])  # inward normals of the view cone
    outside = (cam @ planes.T < -1e-6).all(axis=1).any(axis=1)  # (N,)
    return np.nonzero(~outside)[0]


def _box_rows(c: dict, vis: np.ndarray, R: np.ndarray, o: np.ndarray, K: np.ndarray, height: int) -> np.ndarray:
    """(N, 2) int rows [first, last + 1) of the image that boxes ``vis`` may cover: the rows of their 8 projected
    corners, 1 row of margin; all rows for a box with a corner not in front of the camera (its projection is then
    not bounded by the corners')."""
    lo, hi = c["lo64"][vis], c["hi64"][vis]
    sel = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=float)  # (8, 3)
    cam = (lo[:, None] + sel[None] * (hi - lo)[:, None] - o) @ R  # (N, 8, 3) camera frame (R = R_wc)
    z = cam[..., 2]
    front = (z > 1e-6).all(axis=1)
    v = K[1, 1] * cam[..., 1] / np.where(front[:, None], z, 1.0) + K[1, 2]  # (N, 8) pixel rows of the corners
    first = np.where(front, np.floor(v.min(axis=1)) - 1, 0).clip(0, height)
    last = np.where(front, np.ceil(v.max(axis=1)) + 2, height).clip(0, height)
    return np.stack([first, last], 1).astype(np.int64)


def _slab_nearest(lo_o: torch.Tensor, hi_o: torch.Tensor, invT: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test of (N, 3) boxes (corners relative to the camera centre) against (3, P) inverse ray directions ->
    (P,) distance to the nearest box entry (inf: none in front) and (P,) its index in 0..N-1 (the first on a tie)."""
    tnear = tfar = None
    for a in range(3):  # one axis at a time on (N, P) tensors
        t1 = torch.outer(lo_o[:, a], invT[a])  # (N, P)
        t2 = torch.outer(hi_o[:, a], invT[a])
        near, far = torch.minimum(t1, t2), torch.maximum(t1, t2)
        tnear = near if tnear is None else torch.maximum(tnear, near, out=tnear)
        tfar = far if tfar is None else torch.minimum(tfar, far, out=tfar)
    miss = (tnear > tfar) | (tnear <= 1e-4)
    return tnear.masked_fill_(miss, math.inf).min(0)


def _nearest_box(lo_o: torch.Tensor, hi_o: torch.Tensor, inv: torch.Tensor, rows: np.ndarray,
                 width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`_slab_nearest` over the (P, 3) rays of a row-major image ``width`` wide, band by band of
    ``BAND_ROWS`` rows, each band against only the boxes whose ``rows`` (from :func:`_box_rows`) reach it. A box
    left out cannot be hit in that band, so distances and indices are those of one test against all boxes."""
    P = inv.shape[0]
    invT = inv.T.contiguous()  # (3, P)
    tbox = torch.full((P,), math.inf, dtype=inv.dtype, device=inv.device)
    ib = torch.zeros(P, dtype=torch.long, device=inv.device)
    for r0 in range(0, P // width, BAND_ROWS):
        r1 = r0 + BAND_ROWS
        sel = np.nonzero((rows[:, 0] < r1) & (rows[:, 1] > r0))[0]  # ascending: a tie keeps the first box
        if len(sel):
            band = slice(r0 * width, r1 * width)
            sel_t = torch.from_numpy(sel).to(inv.device)
            tbox[band], i = _slab_nearest(lo_o.index_select(0, sel_t), hi_o.index_select(0, sel_t), invT[:, band])
            ib[band] = sel_t.index_select(0, i)
    return tbox, ib


def _sample(c, mat, level, u, v):
    """Bilinear, wrapping texture lookup at mip ``level`` (P,) long; u, v (P,) in texture repeats -> (P, 3).

    One ``grid_sample`` over the 2-D atlas: each tile carries a 1-texel wrapped border, so the 4 bilinear taps of a
    wrapped coordinate in [0, T_l) never leave their tile.
    """
    Tl = c["tile_size"].index_select(0, level)  # (P,) texels
    org = c["tile_org"].index_select(0, mat * c["levels"] + level)  # (P, 2) tile origin (x, y), texels
    x = torch.remainder(u * Tl - 0.5, Tl) + 1 + org[:, 0]
    y = torch.remainder(v * Tl - 0.5, Tl) + 1 + org[:, 1]
    Ha, Wa = c["atlas2d"].shape[-2:]
    grid = torch.stack([x * (2.0 / (Wa - 1)) - 1, y * (2.0 / (Ha - 1)) - 1], -1).view(1, 1, -1, 2)
    out = F.grid_sample(c["atlas2d"], grid, mode="bilinear", padding_mode="border", align_corners=True)
    return out[0, :, 0].T  # (P, 3)


@contextlib.contextmanager
def limit_cpu_threads(n, device):
    """Temporarily limit torch's CPU intra-op threads (restored afterwards)."""
    prev = torch.get_num_threads()
    if n is None or torch.device(device).type != "cpu" or prev <= n:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


def render_torch(scene: Scene, pose_c2w, K, height: int, width: int, exposure: float = 1.0,
                 device="cpu", num_threads: int | None = 1) -> dict:
    """Render one view; torch tensors on ``device``.

    Args:
        scene: the room. pose_c2w: (4, 4) camera-to-world T_w_c (world z up, camera x right / y down / z forward).
        K: (3, 3) intrinsics at (height, width), pixels. exposure: multiplicative gain on the linear image.
        num_threads: CPU intra-op threads while rendering (default 1: the tensors are small, and more threads slow
            rendering down by 10-40x when the cores are shared with other jobs or DataLoader workers; None = leave
            torch's setting).
    Returns:
        dict with "rgb" (H, W, 3) float32 in [0, 1], "depth" (H, W) float32 z-depth metres (0 where invalid),
        "valid" (H, W) bool (a surface was hit), "surface" (H, W) int64 surface id (module docstring of scene.py).
    """
    with limit_cpu_threads(num_threads, device):
        return _render(scene, pose_c2w, K, height, width, exposure, device)


@torch.no_grad()
def _render(scene: Scene, pose_c2w, K, height: int, width: int, exposure: float, device) -> dict:
    """:func:`render_torch` without the thread limit: cast the rays, find each one's first surface, shade it."""
    K, R, o = _check_view(K, pose_c2w, height, width)
    c = _scene_tensors(scene, device)
    ot = torch.tensor(o, dtype=torch.float32, device=device)
    d = _world_rays(K, R, height, width, device)  # (P, 3)
    inv = 1.0 / d
    t, axis, surf = _hit_room(c, ot, d, inv)
    vis = _visible_boxes(c, R, o, K, height, width)
    if len(vis):
        _hit_furniture(c, vis, _box_rows(c, vis, R, o, K, height), ot, d, inv, width, t, axis, surf)
    valid = torch.isfinite(t) & (t > 0)
    p = ot + t[:, None] * d  # (P, 3) world hit points
    d_ax = d.gather(1, axis[:, None])[:, 0]  # (P,) ray direction along the hit face's normal axis
    albedo = _albedo(c, p, surf, axis, _footprint(d, d_ax, t, K))
    rgb = (albedo * (_shade(c, p, axis, d_ax, scene.ambient) * exposure)[:, None]).clamp(0, 1)
    depth = torch.where(valid, t, torch.zeros_like(t))
    return {"rgb": rgb.view(height, width, 3), "depth": depth.view(height, width),
            "valid": valid.view(height, width), "surface": surf.view(height, width)}


def _check_view(K, pose_c2w, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated float64 (3, 3) K, (3, 3) R_wc and (3,) camera centre o (world metres) of a (4, 4) camera-to-world
    pose, for a positive (height, width)."""
    K = np.asarray(K, dtype=np.float64)[:3, :3]
    T = np.asarray(pose_c2w, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"pose_c2w must be a 4x4 camera-to-world matrix; got shape {T.shape}")
    if height <= 0 or width <= 0:
        raise ValueError(f"image size must be positive; got height={height}, width={width}")
    return K, T[:3, :3], T[:3, 3]


def _world_rays(K: np.ndarray, R: np.ndarray, height: int, width: int, device) -> torch.Tensor:
    """(P, 3) float32 world-frame ray directions ``R_wc K^-1 [u, v, 1]^T`` (unit camera-z, so the ray parameter of a
    hit is its z-depth), row-major pixels; components under 1e-9 in magnitude set to 1e-9 (finite inverses)."""
    Rt = torch.tensor(R, dtype=torch.float32, device=device)
    d = _camera_rays(K, height, width, device) @ Rt.T
    return torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)


def _hit_room(c: dict, ot: torch.Tensor, d: torch.Tensor, inv: torch.Tensor):
    """Exit face of the room box [0, L] (the camera ``ot`` is inside) along the (P, 3) rays ``d`` (``inv`` = 1 / d):
    (P,) float32 ray parameter (z-depth, metres), (P,) long normal axis 0..2 and (P,) long room surface 0..5."""
    pos = d > 0
    t_ax = (torch.where(pos, c["size"], torch.zeros_like(d)) - ot) * inv  # (P, 3)
    t, axis = t_ax.min(1)  # (P,)
    surf = 2 * axis + pos.gather(1, axis[:, None])[:, 0].long()
    return t, axis, surf


def _hit_furniture(c: dict, vis: np.ndarray, rows: np.ndarray, ot: torch.Tensor, d: torch.Tensor, inv: torch.Tensor,
                   width: int, t: torch.Tensor, axis: torch.Tensor, surf: torch.Tensor) -> None:
    """Slab test of the (P, 3) rays against the boxes ``vis`` (in the frustum; image ``rows`` from
    :func:`_box_rows`) at once; where a box is nearer than the room, overwrite the (P,) ``t`` (z-depth, metres),
    ``axis`` (entry face's normal axis) and ``surf`` (surface id 6 + 6 i + 2 axis + side) in place."""
    vis_t = torch.from_numpy(vis).to(d.device)
    lo_o, hi_o = c["lo"].index_select(0, vis_t) - ot, c["hi"].index_select(0, vis_t) - ot  # (N, 3)
    tbox, ib = _nearest_box(lo_o, hi_o, inv, rows, width)  # (P,)
    box = tbox < t
    if not bool(box.any()):
        return
    pix = torch.nonzero(box)[:, 0]
    ibw = ib.index_select(0, pix)
    inv_b = inv.index_select(0, pix)
    tw1 = lo_o.index_select(0, ibw) * inv_b  # (Pb, 3) the winner's slab entries
    tw2 = hi_o.index_select(0, ibw) * inv_b
    ax_b = torch.minimum(tw1, tw2).argmax(1)  # (Pb,) entry axis
    side = (d.index_select(0, pix).gather(1, ax_b[:, None])[:, 0] < 0).long()  # enters the high face
    t[pix] = tbox.index_select(0, pix)
    axis[pix] = ax_b
    surf[pix] = 6 + 6 * vis_t.index_select(0, ibw) + 2 * ax_b + side


def _footprint(d: torch.Tensor, d_ax: torch.Tensor, t: torch.Tensor, K: np.ndarray) -> torch.Tensor:
    """(P,) metres per pixel on the surface at ray parameter ``t``: the pixel's width at that distance over the
    square root of the incidence cosine (|d_ax| / |d|, at least 0.1)."""
    dnorm = d.norm(dim=1)
    cos = (d_ax.abs() / dnorm).clamp_min(0.1)
    return t * dnorm / math.sqrt(K[0, 0] * K[1, 1]) / cos.sqrt()


def _albedo(c: dict, p: torch.Tensor, surf: torch.Tensor, axis: torch.Tensor, footprint: torch.Tensor) -> torch.Tensor:
    """(P, 3) tinted albedo at the (P, 3) world hit points ``p`` of surfaces ``surf``: the surface's texture at its
    in-plane coordinates (repeats = metres * su + ou), trilinear between the two mip levels around
    log2(``footprint`` (metres / pixel) over the texel size) + LOD_BIAS."""
    S = c["surf"].index_select(0, surf)  # (P, 8)
    mat = c["mat"].index_select(0, surf)
    pc = p.gather(1, c["uv_axes"].index_select(0, axis))  # (P, 2) in-plane coordinates, metres
    u = pc[:, 0] * S[:, 1] + S[:, 3]
    v = -(pc[:, 1] * S[:, 2] + S[:, 4])  # texture rows run downwards
    lod = (torch.log2(footprint * (S[:, 1] * S[:, 2]).sqrt() * c["T"]) + LOD_BIAS).clamp(0, c["levels"] - 1)
    l0 = lod.floor().long()
    wl = (lod - l0)[:, None]
    l1 = (l0 + 1).clamp_max(c["levels"] - 1)
    albedo = _sample(c, mat, l0, u, v) * (1 - wl) + _sample(c, mat, l1, u, v) * wl
    return albedo * S[:, 5:8]


def _shade(c: dict, p: torch.Tensor, axis: torch.Tensor, d_ax: torch.Tensor, ambient: float) -> torch.Tensor:
    """(P,) Lambertian shade ``ambient + (1 - ambient) * sum_l P_l max(0, n.l) / (1 + d_l^2 / r0^2)`` at the (P, 3)
    hit points, normal n = -sign(d_ax) e_axis (facing the camera); l is the unit vector to light l, d_l its
    distance in metres."""
    sgn = -torch.sign(d_ax)
    Lw = c["lights"]  # (NL, 3)
    d2 = ((p * p).sum(1, keepdim=True) - 2 * p @ Lw.T + (Lw * Lw).sum(1)[None]).clamp_min(1e-6)  # (P, NL)
    n_l = sgn[:, None] * (c["lightsT"].index_select(0, axis) - p.gather(1, axis[:, None]))  # (P, NL) n . (light - p)
    irr = ((n_l.clamp_min(0) * d2.rsqrt() / (1 + d2 * (1 / _LIGHT_R0 ** 2))) @ c["power"])  # (P,)
    return ambient + (1 - ambient) * irr


def render_frame(scene: Scene, pose_c2w, K=None, height: int = 96, width: int = 128, exposure: float = 1.0,
                 device="cpu") -> dict:
    """Render one view as numpy arrays (see :func:`render_torch`).

    Args:
        scene: from ``make_scene``. pose_c2w: (4, 4) camera-to-world. K: (3, 3) at (height, width); None ->
            :func:`default_intrinsics`. exposure: gain.
    Returns:
        {"rgb": (H, W, 3) float32 [0, 1], "depth": (H, W) float32 metres z-depth (0 invalid), "valid": (H, W) bool,
        "surface": (H, W) int64}.
    """
    K = default_intrinsics(height, width) if K is None else K
    out = render_torch(scene, pose_c2w, K, height, width, exposure, device)
    return {k: v.cpu().numpy() for k, v in out.items()}


def bench_render(height: int = 128, width: int = 160, n_frames: int = 50, seed: int = 0, t: float = 0.5,
                 mode: str = "handheld", device="cpu") -> float:
    """Rendering throughput in frames/s for a furnished room (size parameter ``t``) along a ``mode`` trajectory.

    Renders one warm-up frame, then ``n_frames`` timed frames (RGB + depth at (height, width)); returns 1 / the median
    frame time, which is robust to other jobs briefly sharing the CPU.
    """
    from .scene import make_scene
    from .trajectory import make_trajectory
    if n_frames <= 0:
        raise ValueError(f"n_frames must be positive; got {n_frames}")
    scene = make_scene(seed, t=t)
    traj = make_trajectory(scene, mode, num_frames=n_frames + 1, seed=seed)
    K = default_intrinsics(height, width)
    render_torch(scene, traj.poses[0], K, height, width, device=device)
    times = []
    for i in range(1, n_frames + 1):
        start = time.perf_counter()
        render_torch(scene, traj.poses[i], K, height, width, float(traj.exposure[i]), device)
        if str(device).startswith("cuda"):
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return 1.0 / float(np.median(times))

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

The ray-box tests live in :mod:`.raycast`, the texture lookup and shading in :mod:`.shading`; this module casts the
rays, calls them in order (:func:`_render`) and returns the frame.
"""
from __future__ import annotations

import contextlib
import time

import numpy as np
import torch

from mi_lib.geometry import scale_intrinsics
from mi_lib.data.synthetic.raycast import box_rows, hit_furniture, hit_room, visible_boxes
from mi_lib.data.synthetic.scene import make_scene, Scene
from mi_lib.data.synthetic.shading import LIGHT_R0, surface_albedo, pixel_footprint, lambert_shade
from mi_lib.data.synthetic.textures import build_atlas_2d
from mi_lib.data.synthetic.trajectory import make_trajectory

__all__ = ["NYU_K", "BASE_SIZE", "default_intrinsics", "render_frame", "render_torch", "bench_render"]

#: NYU-like pinhole intrinsics at 640 x 480 (the default camera of the synthetic world).
NYU_K = np.array([[518.9, 0.0, 320.0], [0.0, 518.9, 240.0], [0.0, 0.0, 1.0]])
BASE_SIZE = (480, 640)  # (H, W) NYU_K refers to
_UV_AXES = torch.tensor([[1, 2], [0, 2], [0, 1]])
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
        irr = (power[:, None] * vec[..., 2] / d2.sqrt() / (1 + d2 / LIGHT_R0 ** 2)).sum(0)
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
    t, axis, surf = hit_room(c, ot, d, inv)
    vis = visible_boxes(c, R, o, K, height, width)
    if len(vis):
        hit_furniture(c, vis, box_rows(c, vis, R, o, K, height), ot, d, inv, width, t, axis, surf)
    valid = torch.isfinite(t) & (t > 0)
    p = ot + t[:, None] * d  # (P, 3) world hit points
    d_ax = d.gather(1, axis[:, None])[:, 0]  # (P,) ray direction along the hit face's normal axis
    albedo = surface_albedo(c, p, surf, axis, pixel_footprint(d, d_ax, t, K))
    rgb = (albedo * (lambert_shade(c, p, axis, d_ax, scene.ambient) * exposure)[:, None]).clamp(0, 1)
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

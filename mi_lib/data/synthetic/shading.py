"""Appearance of the synthetic rooms' ray hits (:mod:`.render`): albedo by trilinear mip-mapped texture lookup and
Lambertian shading under the room's point lights (MonoIndoor Sec. 3.1: a Lambertian world, so brightness constancy
holds up to the per-frame exposure gain).

``rgb = albedo * (ambient + (1 - ambient) * sum_l P_l max(0, n.l) / (1 + d_l^2 / r0^2)) * exposure``: a function of
the surface point only, so it is view independent. The mip level comes from the pixel footprint on the surface plus
``LOD_BIAS``, so the images look alike at every resolution and carry no aliasing.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["sample_texture", "pixel_footprint", "surface_albedo", "lambert_shade"]

#: light fall-off radius r0, metres
LIGHT_R0 = 2.0
#: mip level bias: +1 level (2x wider texture filter) stands in for lens / sensor blur; it keeps near-Nyquist texture
#: content, which no bilinear warp can reproduce, low (warp residual ~0.1x the unwarped error instead of ~0.2x)
LOD_BIAS = 1.0


def sample_texture(c, mat, level, u, v):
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


def pixel_footprint(d: torch.Tensor, d_ax: torch.Tensor, t: torch.Tensor, K: np.ndarray) -> torch.Tensor:
    """(P,) metres per pixel on the surface at ray parameter ``t``: the pixel's width at that distance over the
    square root of the incidence cosine (|d_ax| / |d|, at least 0.1)."""
    dnorm = d.norm(dim=1)
    cos = (d_ax.abs() / dnorm).clamp_min(0.1)
    return t * dnorm / math.sqrt(K[0, 0] * K[1, 1]) / cos.sqrt()


def surface_albedo(c: dict, p: torch.Tensor, surf: torch.Tensor, axis: torch.Tensor, footprint: torch.Tensor) -> torch.Tensor:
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
    albedo = sample_texture(c, mat, l0, u, v) * (1 - wl) + sample_texture(c, mat, l1, u, v) * wl
    return albedo * S[:, 5:8]


def lambert_shade(c: dict, p: torch.Tensor, axis: torch.Tensor, d_ax: torch.Tensor, ambient: float) -> torch.Tensor:
    """(P,) Lambertian shade ``ambient + (1 - ambient) * sum_l P_l max(0, n.l) / (1 + d_l^2 / r0^2)`` at the (P, 3)
    hit points, normal n = -sign(d_ax) e_axis (facing the camera); l is the unit vector to light l, d_l its
    distance in metres."""
    sgn = -torch.sign(d_ax)
    Lw = c["lights"]  # (NL, 3)
    d2 = ((p * p).sum(1, keepdim=True) - 2 * p @ Lw.T + (Lw * Lw).sum(1)[None]).clamp_min(1e-6)  # (P, NL)
    n_l = sgn[:, None] * (c["lightsT"].index_select(0, axis) - p.gather(1, axis[:, None]))  # (P, NL) n . (light - p)
    irr = ((n_l.clamp_min(0) * d2.rsqrt() / (1 + d2 * (1 / LIGHT_R0 ** 2))) @ c["power"])  # (P,)
    return ambient + (1 - ambient) * irr

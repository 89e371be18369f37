"""Ray-box intersection for the synthetic rooms' renderer (:mod:`.render`): the room's exit face and the nearest
furniture box along each pixel's ray, by the slab test on (N, P) tensors.

Frustum culling (:func:`visible_boxes`) drops boxes the view cannot see; each band of ``BAND_ROWS`` image rows is
then tested only against the boxes whose projected corners reach it (:func:`box_rows`, :func:`nearest_box`), which
gives the same distances and indices as one test of every ray against every box (tests/test_synthetic_writer.py).
Rays are in world metres with unit camera-z, so every ray parameter returned is a z-depth.
"""
from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["visible_boxes", "box_rows", "slab_nearest", "nearest_box", "hit_room", "hit_furniture"]

#: image rows per band of the box test: each band tests only the boxes whose projection reaches its rows
BAND_ROWS = 16


def visible_boxes(c: dict, R: np.ndarray, o: np.ndarray, K: np.ndarray, height: int, width: int) -> np.ndarray:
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



def box_rows(c: dict, vis: np.ndarray, R: np.ndarray, o: np.ndarray, K: np.ndarray, height: int) -> np.ndarray:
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



def slab_nearest(lo_o: torch.Tensor, hi_o: torch.Tensor, invT: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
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



def nearest_box(lo_o: torch.Tensor, hi_o: torch.Tensor, inv: torch.Tensor, rows: np.ndarray,
                 width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`slab_nearest` over the (P, 3) rays of a row-major image ``width`` wide, band by band of
    ``BAND_ROWS`` rows, each band against only the boxes whose ``rows`` (from :func:`box_rows`) reach it. A box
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
            tbox[band], i = slab_nearest(lo_o.index_select(0, sel_t), hi_o.index_select(0, sel_t), invT[:, band])
            ib[band] = sel_t.index_select(0, i)
    return tbox, ib



def hit_room(c: dict, ot: torch.Tensor, d: torch.Tensor, inv: torch.Tensor):
    """Exit face of the room box [0, L] (the camera ``ot`` is inside) along the (P, 3) rays ``d`` (``inv`` = 1 / d):
    (P,) float32 ray parameter (z-depth, metres), (P,) long normal axis 0..2 and (P,) long room surface 0..5."""
    pos = d > 0
    t_ax = (torch.where(pos, c["size"], torch.zeros_like(d)) - ot) * inv  # (P, 3)
    t, axis = t_ax.min(1)  # (P,)
    surf = 2 * axis + pos.gather(1, axis[:, None])[:, 0].long()
    return t, axis, surf



def hit_furniture(c: dict, vis: np.ndarray, rows: np.ndarray, ot: torch.Tensor, d: torch.Tensor, inv: torch.Tensor,
                   width: int, t: torch.Tensor, axis: torch.Tensor, surf: torch.Tensor) -> None:
    """Slab test of the (P, 3) rays against the boxes ``vis`` (in the frustum; image ``rows`` from
    :func:`box_rows`) at once; where a box is nearer than the room, overwrite the (P,) ``t`` (z-depth, metres),
    ``axis`` (entry face's normal axis) and ``surf`` (surface id 6 + 6 i + 2 axis + side) in place."""
    vis_t = torch.from_numpy(vis).to(d.device)
    lo_o, hi_o = c["lo"].index_select(0, vis_t) - ot, c["hi"].index_select(0, vis_t) - ot  # (N, 3)
    tbox, ib = nearest_box(lo_o, hi_o, inv, rows, width)  # (P,)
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

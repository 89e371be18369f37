"""Procedural furnished rooms: the synthetic indoor world (MonoIndoor Sec. 1, challenge (i): "the depth range of indoor
sequences varies a lot across different frames"; Sec. 3.2: a bathroom (~0.1-3 m) versus a lobby (~0.1-10 m)).

A room is the axis-aligned box [0, Lx] x [0, Ly] x [0, Lz] metres in a world frame with z up (floor z = 0). Its size is
set by a size parameter t in [0, 1], log-interpolated from a bathroom (2 x 2 x 2.4 m at t = 0) to a hall (12 x 8 x 4 m
at t = 1), so the maximum visible depth changes by ~5x across scenes. Furniture are axis-aligned boxes: cabinets,
tables (top + 4 legs), shelves (back, sides, boards), posters (2 cm thick) along a band by the walls, plus pillars and
tables standing free in large rooms. The camera may move only inside the *clearing* (the central rectangle free of
wall furniture) and away from free-standing objects (see ``trajectory.py``); objects reaching the clearing's edge are
the "close to the camera" ones.

Surfaces: room face ``f = 2 * axis + side`` (side 0 at the low coordinate, 1 at the high one: 0/1 walls x = 0 / Lx,
2/3 walls y = 0 / Ly, 4 floor, 5 ceiling); box ``i`` face ``f`` is surface ``6 + 6 * i + f``. Each surface row of
``Scene.surfaces`` is ``(material, su, sv, ou, ov, r, g, b)``: texture index, repeats per metre along the face's two
in-plane axes (x,y,z minus the normal axis, in order), offsets (repeats) and an RGB tint.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mi_lib.data.synthetic.textures import TEXTURE_SIZE, make_texture

__all__ = ["Scene", "make_scene", "scene_seed", "size_schedule", "SPLITS", "SMALL_ROOM", "LARGE_ROOM"]

SPLITS = {"train": 0, "val": 1, "test": 2}
SMALL_ROOM = (2.0, 2.0, 2.4)   # bathroom, t = 0
LARGE_ROOM = (12.0, 8.0, 4.0)  # lobby / hall, t = 1


@dataclass
class Scene:
    """A furnished room. Arrays are float64 metres unless stated.

    size: (3,) room extents (Lx, Ly, Lz). box_lo, box_hi: (N, 3) furniture boxes. kinds: (N,) str object kind.
    surfaces: (6 + 6N, 8) float64 surface table (see module docstring). textures: list of (T, T, 3) float32 albedo.
    lights: (NL, 3) point-light positions; light_power: (NL,); ambient: float.
    clearing: (2, 2) [[x0, y0], [x1, y1]] camera-allowed rectangle (before the camera margin); lane_y: the y of a
    straight aisle through the clearing with no free-standing object near it (driving mode).
    """
    name: str
    seed: int
    t: float
    size: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    kinds: list
    surfaces: np.ndarray
    textures: list
    lights: np.ndarray
    light_power: np.ndarray
    ambient: float
    clearing: np.ndarray
    lane_y: float
    cache: dict = field(default_factory=dict, repr=False, compare=False)  # per-device tensors (render.py)

    @property
    def num_boxes(self) -> int:
        return len(self.box_lo)


def scene_seed(seed: int, split: str, index: int) -> int:
    """Seed of scene ``index`` of ``split``; splits draw from disjoint SeedSequence streams (train/val/test)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {tuple(SPLITS)}; got {split!r}")
    return int(np.random.SeedSequence([int(seed), SPLITS[split], int(index)]).generate_state(1, np.uint64)[0] >> 1)


def size_schedule(index: int) -> float:
    """Room-size parameter of the i-th scene of a split: 0, 1, 0.5, 0.25, 0.75, ... (van der Corput after the two
    extremes), so any split with >= 2 scenes spans bathroom to hall. make_scene jitters it slightly."""
    if index == 0:
        return 0.0
    if index == 1:
        return 1.0
    n, denom, out = index - 1, 1.0, 0.0
    while n:
        denom *= 2
        n, r = divmod(n, 2)
        out += r / denom
    return out


class _Builder:
    def __init__(self, rng):
        self.rng = rng
        self.lo, self.hi, self.kinds, self.surf = [], [], [], []
        self.textures, self.repeat = [], []

    def material(self, kind, repeat):
        self.textures.append(make_texture(kind, self.rng, TEXTURE_SIZE))
        self.repeat.append(repeat)
        return len(self.textures) - 1

    def face_rows(self, mat, lo=None, size=None, fit=False):
        """6 surface rows for one material; ``fit`` maps the texture exactly once onto each face (posters)."""
        rows = []
        for f in range(6):
            a = f // 2
            u_ax, v_ax = [ax for ax in range(3) if ax != a]
            if fit:
                su, sv = 1.0 / size[u_ax], 1.0 / size[v_ax]
                ou, ov = -lo[u_ax] * su, -lo[v_ax] * sv
            else:
                su = sv = 1.0 / self.repeat[mat]
                ou, ov = self.rng.random(2)
            tint = self.rng.uniform(0.9, 1.1, 3)
            rows.append([mat, su, sv, ou, ov, *tint])
        return rows

    def box(self, lo, hi, kind, mat, fit=False):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if np.any(hi - lo <= 1e-3):
            return
        self.lo.append(lo)
        self.hi.append(hi)
        self.kinds.append(kind)
        self.surf.extend(self.face_rows(mat, lo, hi - lo, fit))


def _wall_frame(wall, L):
    """Wall w: returns (along-axis, normal-axis, normal-coordinate of the wall, inward sign)."""
    return [(0, 1, 0.0, 1), (0, 1, L[1], -1), (1, 0, 0.0, 1), (1, 0, L[0], -1)][wall]


def _place(b, along, normal, w0, depth_sign, s0, s1, d0, d1, z0, z1, kind, mat):
    lo, hi = np.zeros(3), np.zeros(3)
    lo[along], hi[along] = s0, s1
    n0, n1 = sorted((w0 + depth_sign * d0, w0 + depth_sign * d1))
    lo[normal], hi[normal] = n0, n1
    lo[2], hi[2] = z0, z1
    b.box(lo, hi, kind, mat)


def _wall_object(b, rng, wall, L, band, s0, s1, mats):
    along, normal, w0, sign = _wall_frame(wall, L)
    kind = rng.choice(["cabinet", "cabinet", "shelf", "table"])
    depth = rng.uniform(0.35, 1.0) * band if rng.random() < 0.6 else band  # some reach the clearing: close objects
    if kind == "cabinet":
        _place(b, along, normal, w0, sign, s0, s1, 0, depth, 0, rng.uniform(0.4, min(1.3, L[2] - 0.5)), kind,
               mats["furniture"][rng.integers(len(mats["furniture"]))])
    elif kind == "shelf":
        h, th = rng.uniform(1.5, min(2.3, L[2] - 0.1)), 0.03
        m = mats["furniture"][rng.integers(len(mats["furniture"]))]
        _place(b, along, normal, w0, sign, s0, s1, 0, th, 0, h, kind, m)  # back panel
        _place(b, along, normal, w0, sign, s0, s0 + th, 0, depth, 0, h, kind, m)  # sides
        _place(b, along, normal, w0, sign, s1 - th, s1, 0, depth, 0, h, kind, m)
        for zb in np.linspace(0.05, h - th, int(rng.integers(3, 5))):  # boards (the last is the top)
            _place(b, along, normal, w0, sign, s0, s1, 0, depth, zb, zb + th, kind,
                   mats["furniture"][rng.integers(len(mats["furniture"]))] if rng.random() < 0.3 else m)
    else:
        _table(b, rng, along, normal, w0, sign, s0, s1, 0.0, depth, mats)


def _table(b, rng, along, normal, w0, sign, s0, s1, d0, d1, mats):
    h, th, leg = rng.uniform(0.7, 0.8), 0.04, 0.05
    m = mats["furniture"][rng.integers(len(mats["furniture"]))]
    _place(b, along, normal, w0, sign, s0, s1, d0, d1, h - th, h, "table", m)
    for sa in ((s0, s0 + leg), (s1 - leg, s1)):
        for da in ((d0, d0 + leg), (d1 - leg, d1)):
            _place(b, along, normal, w0, sign, *sa, *da, 0, h - th, "table", m)


def make_scene(seed: int, t: float | None = None, name: str | None = None,
               room_scale: tuple = (1.0, 1.0)) -> Scene:
    """Build a furnished room, deterministic in ``seed``.

    Args:
        seed: any int (use :func:`scene_seed` for split-disjoint scenes).
        t: room-size parameter in [0, 1] (0 bathroom 2 x 2 x 2.4 m, 1 hall 12 x 8 x 4 m); None draws it from the seed.
            It is jittered by +-0.04 and the aspect by +-8 %, so no two scenes are the same size.
        name: label (default ``"scene-<seed>"``).
        room_scale: (small, large) factors on the floor extents (Lx, Ly) at t = 0 and t = 1, log-interpolated in
            between (height and furniture unchanged): (1, 1) is the world above; e.g. (0.8, 1.6) widens the mix of
            depth ranges (mi_lib/experiments/df_controlled.py). The size draws do not depend on it; the
            furniture, posters and lights that follow are drawn for the new extents.
    Returns:
        :class:`Scene`.
    """
    rng = np.random.default_rng(int(seed))  # every step below draws from it, in this order
    t, L = _room_size(rng, t, room_scale)
    band = float(np.clip(0.12 * min(L[0], L[1]) + 0.2, 0.45, 1.5))  # depth of the wall-furniture band, metres
    clearing = np.array([[band, band], [L[0] - band, L[1] - band]])
    b = _Builder(rng)
    room_mats, mats = _materials(b, rng)
    room_rows = _room_rows(b, room_mats)
    _wall_furniture(b, rng, L, band, mats)
    _posters(b, rng, L)
    lane_y = _islands(b, rng, L, clearing, mats)
    lights, power = _lights(rng, L)
    surfaces = np.array(room_rows + b.surf, dtype=np.float64)
    return Scene(name=name or f"scene-{seed}", seed=int(seed), t=t, size=L,
                 box_lo=np.array(b.lo).reshape(-1, 3), box_hi=np.array(b.hi).reshape(-1, 3), kinds=b.kinds,
                 surfaces=surfaces, textures=b.textures, lights=lights, light_power=power,
                 ambient=float(rng.uniform(0.3, 0.4)), clearing=clearing, lane_y=lane_y)


def _room_size(rng, t: float | None, room_scale: tuple = (1.0, 1.0)) -> tuple[float, np.ndarray]:
    """Jittered size parameter t in [0, 1] (drawn when None) and the (3,) room extents (Lx, Ly, Lz) in metres:
    log-interpolated from SMALL_ROOM to LARGE_ROOM (height linearly), aspect jittered, Lx >= Ly; the floor extents
    times ``room_scale[0] ** (1 - t) * room_scale[1] ** t`` (see :func:`make_scene`)."""
    lo, hi = (float(v) for v in room_scale)
    if not (lo > 0 and hi > 0):
        raise ValueError(f"room_scale must be two positive factors; got {tuple(room_scale)}")
    t = float(rng.random() if t is None else t)
    if not 0.0 <= t <= 1.0:
        raise ValueError(f"room-size parameter t must be in [0, 1]; got {t}")
    t = float(np.clip(t + rng.uniform(-0.04, 0.04), 0.0, 1.0))
    (sx, sy, sz), (bx, by, bz) = SMALL_ROOM, LARGE_ROOM
    Lx = sx * (bx / sx) ** t * rng.uniform(0.95, 1.08)
    Ly = sy * (by / sy) ** t * rng.uniform(0.95, 1.08)
    Lz = sz + (bz - sz) * t + rng.uniform(-0.05, 0.1)
    k = lo ** (1 - t) * hi ** t  # 1 for the default (1, 1): the shipped worlds unchanged
    Lx, Ly = Lx * k, Ly * k
    if Ly > Lx:
        Lx, Ly = Ly, Lx
    return t, np.array([Lx, Ly, Lz])


def _materials(b: _Builder, rng) -> tuple[list, dict]:
    """Draw the room's materials into ``b``: (6,) material indices of the room faces (walls x = 0 / Lx, y = 0 / Ly,
    floor, ceiling) and {"furniture": 3 indices, "pillar": index}. Texture repeats are in metres."""
    wall_kinds = ["plaster" if rng.random() < 0.2 else rng.choice(["paint", "brick", "tiles", "concrete", "paint"])
                  for _ in range(4)]
    reps = {"plaster": 2.0, "paint": rng.uniform(0.8, 2.0), "brick": rng.uniform(1.0, 1.6),
            "tiles": rng.uniform(0.6, 1.6), "concrete": rng.uniform(1.5, 3.0), "wood": rng.uniform(0.6, 1.2),
            "carpet": rng.uniform(1.0, 2.0), "fabric": rng.uniform(0.5, 1.0)}
    wall_mats = [b.material(k, reps[k]) for k in wall_kinds]
    floor_kind = rng.choice(["tiles", "wood", "carpet", "concrete"])
    floor_mat = b.material(floor_kind, reps[floor_kind])
    ceil_kind = rng.choice(["plaster", "tiles", "concrete"])
    ceil_mat = b.material(ceil_kind, reps[ceil_kind])
    mats = {"furniture": [b.material(k, reps[k]) for k in rng.choice(["wood", "fabric", "paint", "concrete", "tiles",
                                                                      "wood"], 3, replace=False)]}
    pillar_kind = rng.choice(["concrete", "brick", "paint"])
    mats["pillar"] = b.material(pillar_kind, reps[pillar_kind])
    return [*wall_mats, floor_mat, ceil_mat], mats


def _room_rows(b: _Builder, room_mats: list) -> list:
    """The 6 surface rows of the room faces f = 0..5 (module docstring), face f in material ``room_mats[f]``. Each
    face draws a full 6-row set and keeps row f (the random stream the shipped scenes were made with)."""
    rows = []
    for f in range(6):
        rows.extend(b.face_rows(room_mats[f])[f:f + 1])
    return rows


def _wall_furniture(b: _Builder, rng, L: np.ndarray, band: float, mats: dict) -> None:
    """Cabinets, shelves and tables along the 4 walls, inside the ``band`` (metres) outside the clearing: gaps and
    widths (metres) drawn along each wall, 80 % of the slots filled."""
    for wall in range(4):
        along, _, _, _ = _wall_frame(wall, L)
        s = rng.uniform(0.0, 0.6)
        end = L[along]
        while s < end - 0.3:
            width = min(rng.uniform(0.4, 0.8 + 0.12 * end), end - s)
            if rng.random() < 0.8 and width > 0.3:
                _wall_object(b, rng, wall, L, band, s, s + width, mats)
            s += width + rng.uniform(0.2, 0.6) * (1 + 0.3 * end)


def _posters(b: _Builder, rng, L: np.ndarray) -> None:
    """2 to 5 posters on the walls: 2 cm thick boxes 0.3-1.2 m wide, from 0.9 m up, texture fitted once."""
    for _ in range(int(rng.integers(2, 6))):
        wall = int(rng.integers(4))
        along, normal, w0, sign = _wall_frame(wall, L)
        pw = rng.uniform(0.3, min(1.2, 0.35 + 0.08 * L[along]))
        ph = pw * rng.uniform(0.6, 1.4)
        s0 = rng.uniform(0.1, max(0.11, L[along] - pw - 0.1))
        z0 = rng.uniform(0.9, max(0.91, L[2] - ph - 0.15))
        lo, hi = np.zeros(3), np.zeros(3)
        lo[along], hi[along] = s0, s0 + pw
        lo[normal], hi[normal] = sorted((w0, w0 + sign * 0.02))
        lo[2], hi[2] = z0, z0 + ph
        b.box(lo, hi, "poster", b.material("poster", 1.0), fit=True)


def _islands(b: _Builder, rng, L: np.ndarray, clearing: np.ndarray, mats: dict) -> float:
    """The driving lane's y (metres, 40-60 % across the (2, 2) ``clearing``), then free-standing pillars and tables
    in clearings at least 3 m wide, 0.8 m inside the clearing and more than 0.9 m beside the lane. Returns lane_y."""
    cw = clearing[1] - clearing[0]
    lane_y = float(clearing[0, 1] + cw[1] * rng.uniform(0.4, 0.6))
    if min(cw) < 3.0:
        return lane_y
    for _ in range(int(rng.integers(1, 2 + int(cw[0] * cw[1] / 12)))):
        kind = "pillar" if rng.random() < 0.6 else "table"
        hx, hy = (rng.uniform(0.15, 0.35),) * 2 if kind == "pillar" else rng.uniform([0.4, 0.3], [0.8, 0.5])
        for _try in range(20):
            cx = rng.uniform(clearing[0, 0] + 0.8 + hx, clearing[1, 0] - 0.8 - hx)
            cy = rng.uniform(clearing[0, 1] + 0.8 + hy, clearing[1, 1] - 0.8 - hy)
            if abs(cy - lane_y) > hy + 0.9:
                break
        else:
            continue  # no place off the lane: this island is left out
        if kind == "pillar":
            b.box([cx - hx, cy - hy, 0.0], [cx + hx, cy + hy, L[2]], "pillar", mats["pillar"])
        else:
            _table(b, rng, 0, 1, 0.0, 1, cx - hx, cx + hx, cy - hy, cy + hy, mats)
    return lane_y


def _lights(rng, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(NL, 3) point lights 0.25 m under the ceiling, metres, and their (NL,) powers in [0.8, 1.2]: n = one per
    15 m^2 of floor (1 to 6), on a gx x gy grid (gx * gy >= n) following the room's aspect, jittered by +-0.2 m."""
    Lx, Ly, Lz = L
    n_lights = int(np.clip(round(Lx * Ly / 15), 1, 6))
    gx = max(1, int(round(np.sqrt(n_lights * Lx / Ly))))
    gy = max(1, int(np.ceil(n_lights / gx)))
    xs, ys = (np.arange(gx) + 0.5) / gx * Lx, (np.arange(gy) + 0.5) / gy * Ly
    lights = np.array([[x + rng.uniform(-0.2, 0.2), y + rng.uniform(-0.2, 0.2), Lz - 0.25] for x in xs for y in ys])
    return lights, rng.uniform(0.8, 1.2, len(lights))

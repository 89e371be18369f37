"""Camera trajectories in the synthetic rooms (MonoIndoor Sec. 1, challenge (ii): "indoor sequences contain much more
rotational motions" because they are "captured by hand-held cameras or MAVs", whereas driving motion is "mostly
translational"; Sec. 3.3 residual pose estimation).

Four modes:

* ``handheld``: a person walking slowly and looking around: a smooth 3-D path at 1.2-1.7 m height, heading
  (yaw) sweeping left and right independently of the walking direction, pitch around -8 deg +-12 deg, roll +-5 deg.
* ``mav``: a small drone: a smooth 3-D path from 0.5 m above the floor to 0.5 m below the ceiling, level on average,
  with more roll (+-12 deg) and pitch (+-8 deg).
* ``driving``: for contrast, KITTI-like forward motion along a straight aisle of the room (``Scene.lane_y``) at a
  fixed height, heading fixed along +x up to a +-1.5 deg wobble; the aisle is traversed back and forth (the camera
  reverses without turning), so motion stays translational.
* ``walkthrough``: a camera at one end of the room filming across it, as NYUv2's Kinect sweeps do: the path stays
  in the third of the clearing at the low-x or high-x end (drawn per sequence), at the MAV's heights (0.5 m above
  the floor to 0.5 m below the ceiling), the heading sweeps +-20 deg around the room's long axis towards the far
  end, pitch -15 deg +-6 deg (the floor is in view), roll +-3 deg. Unlike
  ``handheld``, whose heading drifts so the camera often faces a near wall, the views share an indoor layout
  (floor near at the bottom, the far wall in the middle), the monocular cue a depth network learns first.

Translation and rotation per frame are set separately: the path is resampled at constant arc length
``trans_per_frame`` (metres per rendered frame) and the orientation process is time-warped so that the median
rotation between consecutive rendered frames is ``rot_per_frame`` (degrees). Every ``stride``-th rendered frame is
kept, so kept frames move ~``stride`` times as much. Defaults give 18 cm and ~3 deg (handheld), 14 cm and
~2.5 deg (mav), 18 cm and ~0.3 deg (driving), 18 cm and ~2 deg (walkthrough) per kept frame. At 128 px width that
is a median translation parallax of ~5-6 px (enough depth signal for self-supervision; 3-8 cm per frame gave only
1-3 px and did not train) against ~6 px (handheld) / ~0.6 px (driving) of rotation-induced pixel motion (see
``mi_lib.data.stats``).

Collision-free by construction: positions follow a uniform cubic B-spline whose control points lie in the scene's
clearing shrunk by ``margin``; a new control point is accepted only if the bounding box of its 4-point window
(which contains that spline segment) stays ``margin`` away from every box, so the camera never comes closer than
``margin`` to walls or furniture.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mi_lib.geometry import rotation_angle_deg
from mi_lib.data.synthetic.scene import Scene

__all__ = ["MODES", "MODE_DEFAULTS", "CAMERA_MARGIN", "Trajectory", "make_trajectory", "rotation_from_euler",
           "clearance"]

MODES = ("handheld", "mav", "driving", "walkthrough")
#: per-rendered-frame motion and kept-frame stride of each mode
MODE_DEFAULTS = {
    "handheld": {"trans_per_frame": 0.09, "rot_per_frame": 1.5, "stride": 2},
    "mav": {"trans_per_frame": 0.07, "rot_per_frame": 1.25, "stride": 2},
    "driving": {"trans_per_frame": 0.09, "rot_per_frame": 0.15, "stride": 2},
    "walkthrough": {"trans_per_frame": 0.09, "rot_per_frame": 1.0, "stride": 2},
}
CAMERA_MARGIN = 0.3
_MODE_CODE = {m: i for i, m in enumerate(MODES)}


@dataclass
class Trajectory:
    """Kept frames of a camera path. poses: (M, 4, 4) float64 camera-to-world T_w_c; exposure: (M,) gains.
    raw_poses / raw_exposure: every rendered frame before striding ((M - 1) * stride + 1 of them)."""
    mode: str
    stride: int
    trans_per_frame: float
    rot_per_frame: float
    poses: np.ndarray
    exposure: np.ndarray
    raw_poses: np.ndarray
    raw_exposure: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def rotation_from_euler(yaw, pitch, roll) -> np.ndarray:
    """Camera-to-world rotations (N, 3, 3) in the z-up world: forward = (cos p cos y, cos p sin y, sin p), camera x
    = right, y = down, then roll about the optical axis. Angles (N,) radians."""
    yaw, pitch, roll = (np.atleast_1d(np.asarray(a, float)) for a in (yaw, pitch, roll))
    f = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], -1)
    r = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], -1)
    dn = np.cross(f, r)
    R0 = np.stack([r, dn, f], -1)  # columns: camera axes in world
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.zeros((len(roll), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1
    return R0 @ Rz


def clearance(scene: Scene, positions: np.ndarray) -> np.ndarray:
    """(N,) distance in metres from each position (N, 3) to the nearest wall, floor, ceiling or furniture box."""
    p = np.asarray(positions, float).reshape(-1, 3)
    d = np.minimum(p, scene.size - p).min(1)
    if scene.num_boxes:
        gap = np.maximum(np.maximum(scene.box_lo[None] - p[:, None], p[:, None] - scene.box_hi[None]), 0)
        inside = np.all((p[:, None] > scene.box_lo[None]) & (p[:, None] < scene.box_hi[None]), -1)
        dist = np.where(inside, 0.0, np.linalg.norm(gap, axis=-1))
        d = np.minimum(d, dist.min(1))
    return d


def _sines(rng, n, wlo, whi):
    return rng.uniform(wlo, whi, n), rng.uniform(0, 2 * np.pi, n), rng.uniform(0.5, 1.0, n)


def _sum_sines(tau, params, integrate=False):
    w, ph, a = params
    a = a / np.sqrt((a ** 2).sum() / 2)  # unit RMS
    if integrate:
        return (-(a / w)[None] * np.cos(w[None] * tau[:, None] + ph[None])).sum(1)
    return (a[None] * np.sin(w[None] * tau[:, None] + ph[None])).sum(1)


def _orientation(rng, mode, n, rot_deg, yaw_centre=0.0):
    """(n, 3, 3) rotations; the process is time-warped so the median step angle is ``rot_deg``. Hand-held and MAV
    cameras start looking within +-60 deg of ``yaw_centre`` (towards the middle of the room)."""
    deg = np.pi / 180
    if mode == "driving":
        yaw0, spec = 0.0, {"yaw": 1.5, "pitch": (-2.0, 0.5), "roll": 0.5, "rate": 0.0}
    elif mode == "walkthrough":
        yaw0, spec = yaw_centre, {"yaw": 20.0, "pitch": (-15.0, 6.0), "roll": 3.0, "rate": 0.0}
    elif mode == "mav":
        yaw0, spec = yaw_centre + rng.uniform(-1, 1), {"yaw": 25.0, "pitch": (0.0, 8.0), "roll": 12.0, "rate": 40.0}
    else:
        yaw0, spec = yaw_centre + rng.uniform(-1, 1), {"yaw": 30.0, "pitch": (-8.0, 12.0), "roll": 5.0, "rate": 40.0}
    py, pp, pr, pb = (_sines(rng, 3, 0.5, 2.0) for _ in range(4))
    bias = rng.choice([-1, 1]) * rng.uniform(0.0, 0.5) * spec["rate"] * deg

    def rotations(c):
        tau = c * np.arange(n, dtype=float)
        yaw = yaw0 + spec["yaw"] * deg * _sum_sines(tau, py) + spec["rate"] * deg * _sum_sines(tau, pb, True) \
            + bias * tau
        pitch = spec["pitch"][0] * deg + spec["pitch"][1] * deg * _sum_sines(tau, pp) / 2
        roll = spec["roll"] * deg * _sum_sines(tau, pr) / 2
        return rotation_from_euler(yaw, pitch, roll)

    if rot_deg <= 0 or n < 2:
        return rotations(0.0)
    c = 0.05
    for _ in range(6):
        R = rotations(c)
        ang = _step_angles(R)
        med = np.median(ang)
        if med <= 0:
            break
        c *= rot_deg / med
    return rotations(c)


def _step_angles(R):
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])  # R_{k}^T R_{k+1}
    return rotation_angle_deg(rel)


def _bspline(ctrl, s):
    """Uniform cubic B-spline through control points (K, 3) at parameters s (N,) in [0, K - 3]."""
    i = np.clip(np.floor(s).astype(int), 0, len(ctrl) - 4)
    u = (s - i)[:, None]
    b = [(1 - u) ** 3 / 6, (3 * u ** 3 - 6 * u ** 2 + 4) / 6, (-3 * u ** 3 + 3 * u ** 2 + 3 * u + 1) / 6, u ** 3 / 6]
    return sum(b[j] * ctrl[i + j] for j in range(4))


def _free_window(scene, pts, margin):
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    if not scene.num_boxes:
        return True
    hit = np.all((lo[None] < scene.box_hi) & (hi[None] > scene.box_lo), axis=1)
    return not hit.any()


def _path(rng, scene, mode, length, margin, end=0):
    """Control points and arc-length table of a collision-free B-spline at least ``length`` metres long.
    ``walkthrough`` paths stay in the third of the clearing at the low-x (``end`` 0) or high-x (1) end."""
    L = scene.size
    lo_xy, hi_xy = scene.clearing[0] + margin, scene.clearing[1] - margin
    if mode == "walkthrough":
        third = max(hi_xy[0] - lo_xy[0], 0.0) / 3
        lo_xy, hi_xy = lo_xy.copy(), hi_xy.copy()
        if end == 0:
            hi_xy[0] = lo_xy[0] + third
        else:
            lo_xy[0] = hi_xy[0] - third
    zr = (1.2, min(1.7, L[2] - 0.5)) if mode == "handheld" else (0.5, L[2] - 0.5)
    lo, hi = np.array([*lo_xy, max(zr[0], margin)]), np.array([*hi_xy, max(min(zr[1], L[2] - margin), zr[0])])
    hi = np.maximum(hi, lo)
    ext = hi - lo
    start = None
    for _ in range(200):
        q = lo + rng.random(3) * ext
        if _free_window(scene, q[None], margin):
            start = q
            break
    if start is None:  # the driving aisle is always free
        start = np.array([(lo[0] + hi[0]) / 2, scene.lane_y, (lo[2] + hi[2]) / 2])
    ctrl = [start] * 3
    total = 0.0
    while True:
        for _ in range(16):
            prev = ctrl[-1]
            for _try in range(30):
                if rng.random() < 0.3:
                    q = lo + rng.random(3) * ext
                else:
                    step = rng.uniform(0.3, 1.2) * max(min(ext[:2].max(), 1.5), 0.3)
                    dirn = rng.standard_normal(3) * np.array([1, 1, 0.3 if mode == "handheld" else 0.8])
                    q = np.clip(prev + step * dirn / (np.linalg.norm(dirn) + 1e-12), lo, hi)
                if _free_window(scene, np.array(ctrl[-3:] + [q]), margin):
                    break
            else:
                q = prev  # a repeated control point keeps the hull (and the path) free
            ctrl.append(q)
        C = np.array(ctrl)
        s = np.linspace(0, len(C) - 3, 64 * (len(C) - 3) + 1)
        pts = _bspline(C, s)
        arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        total = arc[-1]
        if total >= length or len(C) > 4000:
            return C, s, arc


def _positions(rng, scene, mode, n, v, margin, end=0):
    if mode == "driving":
        x0, x1 = scene.clearing[0, 0] + margin, scene.clearing[1, 0] - margin
        span = max(x1 - x0, 1e-6)
        z = rng.uniform(1.0, min(1.4, scene.size[2] - 0.5))
        s = rng.uniform(0, span) + v * np.arange(n)
        tri = np.abs(((s / span) % 2.0) - 1.0)  # 1 -> 0 -> 1 triangle wave: back and forth along the aisle
        x = x1 - tri * span
        sway = 0.02 * np.sin(2 * np.pi * s / rng.uniform(3, 6) + rng.uniform(0, 2 * np.pi))
        return np.stack([x, scene.lane_y + sway, np.full(n, z)], 1)
    length = v * (n - 1)
    C, s, arc = _path(rng, scene, mode, length + 1e-6, margin, end)
    target = v * np.arange(n)
    if arc[-1] < length:  # pathological: path stalled; slow down rather than leave the free space
        target = target * (arc[-1] / max(length, 1e-12))
    return _bspline(C, np.interp(target, arc, s))


def make_trajectory(scene: Scene, mode: str = "handheld", num_frames: int = 50, stride: int | None = None,
                    trans_per_frame: float | None = None, rot_per_frame: float | None = None, seed: int = 0,
                    exposure_std: float = 0.03, margin: float = CAMERA_MARGIN) -> Trajectory:
    """A smooth, collision-free camera path with configurable translation and rotation per frame.

    Args:
        scene: the room. mode: "handheld" | "mav" | "driving" (module docstring).
        num_frames: number of kept frames M (>= 1).
        stride: keep every stride-th rendered frame (None: the mode's default, 2).
        trans_per_frame: metres between consecutive *rendered* frames (None: mode default).
        rot_per_frame: median degrees between consecutive *rendered* frames (None: mode default).
        seed: trajectory seed (combined with the scene seed and the mode).
        exposure_std: log-amplitude of the smooth per-frame exposure gain (0 disables it); at the default, gains
            span about +-5 % over a sequence and adjacent kept frames differ by < 1 % on average.
        margin: minimum distance in metres from the camera centre to any surface.
    Returns:
        :class:`Trajectory` with (M, 4, 4) camera-to-world poses and (M,) exposures.
    """
    if mode not in MODES:
        raise ValueError(f"unknown trajectory mode {mode!r}; expected one of {MODES}")
    d = MODE_DEFAULTS[mode]
    stride = d["stride"] if stride is None else stride
    v = d["trans_per_frame"] if trans_per_frame is None else float(trans_per_frame)
    rot = d["rot_per_frame"] if rot_per_frame is None else float(rot_per_frame)
    if not isinstance(num_frames, (int, np.integer)) or num_frames < 1:
        raise ValueError(f"num_frames must be a positive integer; got {num_frames!r}")
    if not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride must be a positive integer; got {stride!r}")
    if v < 0 or rot < 0 or exposure_std < 0 or margin <= 0:
        raise ValueError(f"trans_per_frame, rot_per_frame, exposure_std must be >= 0 and margin > 0; got {v}, {rot}, "
                         f"{exposure_std}, {margin}")
    if np.any(scene.clearing[1] - scene.clearing[0] < 2 * margin):
        raise ValueError(f"scene {scene.name}: clearing {scene.clearing.tolist()} is too small for margin {margin} m")
    rng = np.random.default_rng([scene.seed, int(seed), _MODE_CODE[mode]])
    n = (num_frames - 1) * stride + 1
    end = int(rng.integers(2)) if mode == "walkthrough" else 0
    pos = _positions(rng, scene, mode, n, v, margin, end)
    to_centre = scene.size[:2] / 2 - pos[0, :2]
    yaw_centre = float(np.pi * end) if mode == "walkthrough" else float(np.arctan2(to_centre[1], to_centre[0]))
    R = _orientation(rng, mode, n, rot, yaw_centre)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, pos
    w = rng.uniform(2 * np.pi / 200, 2 * np.pi / 60, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    expo = np.exp(exposure_std * np.sin(w[None] * np.arange(n)[:, None] + ph[None]).sum(1) / np.sqrt(1.5))
    return Trajectory(mode=mode, stride=int(stride), trans_per_frame=v, rot_per_frame=rot, poses=T[::stride].copy(),
                      exposure=expo[::stride].copy(), raw_poses=T, raw_exposure=expo)

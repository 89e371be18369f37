"""A geometric initial pose from OpenCV (issue 34, lever 1): ``model.recipe.pose_init = "geometry"``.

The pose networks of the CPU recipe do not beat the identity pose (``python -m mi_lib.evaluate.diagnose``), while the
essential matrix of tracked corners on the same pairs rendered at 3x the training size gets the rotation to about a
quarter of the motion (issue 34). So, as GasMono initialises from COLMAP poses and refines with a residual PoseNet:

* for every training triplet and source f, ``T_src_tgt`` (target-camera points -> source-camera points, the
  project's convention) is estimated once from the frames rendered at ``model.recipe.pose_init_upscale`` times the
  training size: Shi-Tomasi corners tracked by Lucas-Kanade (:func:`mi_lib.data.footage.track_points`),
  ``cv2.findEssentialMat`` (LMedS) and the rotation of E nearest the rotation-only (Kabsch) fit
  (``mi_lib.data.footage._essential_rotation``), the translation direction that fits the epipolar constraint with that
  rotation (least squares over E's inliers), with the sign that puts most
  triangulated points in front of both cameras (no distance cut: ``recoverPose`` drops every point farther than 50
  baselines, i.e. most of a room at 9 cm per frame), its length the world's known speed times the frame gap;
* the table is cached in a file (atomic write), keyed by everything that decides the frames, so training pays for
  it once per world;
* :class:`mi_lib.model.MonoIndoor` takes the batch's ``("T_geo", f)`` as the initial pose ``A_0``: without residual
  blocks (monodepth2, df) it replaces the PoseNet; with them (rp, full) the residual PoseNet refines it (Sec. 3.3).

A pair whose essential matrix fails (too few tracked inliers) gets the rotation-only fit and no translation (or the
identity when nothing tracks); :func:`pose_table` counts them ("fallback").
Synthetic world only for now: the frames are re-rendered at the larger size (a real dataset would read its
full-resolution frames; not built yet).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import cv2
import numpy as np

from mi_lib.data import footage
from mi_lib.data.io import atomic_path
from mi_lib.data.synthetic.dataset import SyntheticDataset

__all__ = ["POSE_INITS", "CACHE_ENV", "METHOD_VERSION", "pair_pose", "pose_table", "table_key", "world_speed",
           "attach_pose_table"]

POSE_INITS = ("posenet", "geometry")
#: where the tables are cached (default ``runs/geo_pose`` under the working directory)
CACHE_ENV = "MI_LIB_GEO_POSE_CACHE"
#: bump when the estimate changes, so old cache files are not reused
METHOD_VERSION = 1


def _cheirality_sign(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> float:
    """+1 or -1: the sign of the unit ``t`` for which more of the matches triangulate in front of both cameras
    (camera 0 = [I | 0], camera 1 = [R | t])."""
    P0 = K @ np.c_[np.eye(3), np.zeros(3)]
    best, sign = -1, 1.0
    for s in (1.0, -1.0):
        P1 = K @ np.c_[R, s * t]
        X = cv2.triangulatePoints(P0, P1, p0.T.astype(np.float64), p1.T.astype(np.float64))
        X = X[:3] / np.where(np.abs(X[3:]) < 1e-12, 1e-12, X[3:])
        z0, z1 = X[2], (R @ X + s * t[:, None])[2]
        n = int(((z0 > 0) & (z1 > 0)).sum())
        if n > best:
            best, sign = n, s
    return sign


def _translation_direction(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The unit t (sign open) of the epipolar constraint b1 . (t x R b0) = 0 given R: the least-squares null vector
    of the rows (R b0) x b1, with b0, b1 the bearings of the (N, 2) pixels p0, p1."""
    Ki = np.linalg.inv(K)
    b0, b1 = ((Ki @ np.c_[p, np.ones(len(p))].T).T for p in (p0, p1))
    A = np.cross(b0 @ R.T, b1)
    t = np.linalg.svd(A, full_matrices=False)[2][-1]
    return t / max(np.linalg.norm(t), 1e-12)


def pair_pose(rgb_tgt: np.ndarray, rgb_src: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, str]:
    """``T_src_tgt`` (4, 4) float64 with a unit translation (its direction only) from two frames, and how it was
    found: "essential" (E + cheirality), "rotation" (too few inliers: the Kabsch rotation, zero translation) or
    "identity" (nothing tracked).

    rgb_tgt, rgb_src: (H, W, 3) uint8 RGB or (H, W) grey of one size; K (3, 3) at that size."""
    grey = [f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in (rgb_tgt, rgb_src)]
    p0, p1 = footage.track_points(*grey)  # target pixels -> source pixels
    T = np.eye(4)
    if len(p0) < 3:
        return T, "identity"
    prior = footage._kabsch_rotation(p0, p1, K)
    found = footage._essential_rotation(p0, p1, K, prior=prior) if len(p0) >= footage.MIN_MATCHES else None
    if found is None:
        T[:3, :3] = prior
        return T, "rotation"
    R, inl = found
    t = _translation_direction(p0[inl], p1[inl], K, R)
    T[:3, :3] = R
    T[:3, 3] = _cheirality_sign(p0[inl], p1[inl], K, R, t) * t
    return T, "essential"


def world_speed(dataset) -> float:
    """The synthetic world's known camera speed, metres per kept frame (``trans_per_frame`` x ``stride``: the path
    is resampled at that constant arc length, :mod:`mi_lib.data.synthetic.trajectory`)."""
    tr = dataset.trajectory(0)
    return float(tr.trans_per_frame * tr.stride)


def table_key(dataset, upscale: int) -> dict:
    """Everything that decides a dataset's table: the world (split, seed, rooms, frames, mode, trajectory), the
    frame ids, the geometry's resolution and the method's version."""
    return {"split": dataset.split, "seed": dataset.seed, "num_scenes": dataset.num_scenes,
            "frames_per_scene": dataset.frames_per_scene, "mode": dataset.mode, "frame_ids": list(dataset.frame_ids),
            "traj": {k: v for k, v in dataset.traj_kwargs.items()}, "height": dataset.height * upscale,
            "width": dataset.width * upscale, "version": METHOD_VERSION}


def _cache_path(key: dict) -> Path:
    h = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return Path(os.environ.get(CACHE_ENV, "runs/geo_pose")) / f"{key['split']}_{key['mode']}_s{key['seed']}_{h}.npz"


def pose_table(dataset, upscale: int = 3, speed: float | None = None, progress: bool = False) -> dict:
    """The geometric ``T_src_tgt`` of every item and source of a :class:`SyntheticDataset`, cached.

    Returns {"T": (len(dataset), n_src, 4, 4) float32 (sources in ``dataset.frame_ids`` order without 0),
    "method": (len, n_src) str array, "path": the cache file}. ``speed``: metres per kept frame the unit
    translation is scaled by (times |f|); default :func:`world_speed`."""
    key = table_key(dataset, upscale)
    speed = world_speed(dataset) if speed is None else float(speed)
    key["speed"] = speed
    path = _cache_path(key)
    if path.is_file():
        z = np.load(path, allow_pickle=False)
        if json.loads(str(z["key"])) == key:
            return {"T": z["T"], "method": z["method"], "path": str(path)}
    hi = SyntheticDataset(dataset.split, num_scenes=dataset.num_scenes, frames_per_scene=dataset.frames_per_scene,
                          height=key["height"], width=key["width"], mode=dataset.mode, frame_ids=dataset.frame_ids,
                          seed=dataset.seed, cache=2 * (max(dataset.frame_ids) - min(dataset.frame_ids) + 1),
                          **dataset.traj_kwargs)
    sources = [f for f in dataset.frame_ids if f != 0]
    pairs: dict = {}  # (scene, a, b) a < b -> (T_b_a unit-translation, method)

    def pose_ab(si: int, a: int, b: int):
        if (si, a, b) not in pairs:
            pairs[(si, a, b)] = pair_pose(hi.frame(si, a)[0], hi.frame(si, b)[0], hi.K)
        return pairs[(si, a, b)]

    n = len(dataset)
    T = np.zeros((n, len(sources), 4, 4), np.float32)
    method = np.empty((n, len(sources)), dtype="<U9")
    it = range(n)
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(it, desc="geometric poses", unit="item")
    for index in it:
        si, k = dataset.locate(index)
        for j, f in enumerate(sources):
            a, b = min(k, k + f), max(k, k + f)
            Tba, m = pose_ab(si, a, b)  # frame a's points -> frame b's
            Tba = Tba.copy()
            Tba[:3, 3] *= speed * abs(f)
            T[index, j] = Tba if f > 0 else np.linalg.inv(Tba)  # f < 0: the source is a: T_a_k = inv(T_k_a)
            method[index, j] = m
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, T=T, method=method, key=json.dumps(key))
    return {"T": T, "method": method, "path": str(path)}


def attach_pose_table(dataset, upscale: int = 3, speed: float | None = None, progress: bool = False):
    """Give a :class:`SyntheticDataset` its geometric poses (:func:`pose_table`): its samples then carry
    ``("T_geo", f)`` (flipped with the sample). Returns the dataset. ValueError for any other dataset."""
    if not hasattr(dataset, "trajectory") or not hasattr(dataset, "init_poses"):
        raise ValueError(f"model.recipe.pose_init = 'geometry' is built for the synthetic world only; got "
                         f"{type(dataset).__name__}")
    tab = pose_table(dataset, upscale, speed, progress)
    dataset.init_poses = tab["T"]
    dataset.init_pose_methods = tab["method"]
    return dataset

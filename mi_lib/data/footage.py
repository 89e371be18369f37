"""How the camera moved in your footage, and which frame gap to train with (MonoIndoor Sec. 3.1 / 3.3).

The photometric loss (Eq. 2-4) learns depth only from the *depth-dependent* part of the image motion: the part a
rotation cannot explain. A pure rotation moves every pixel by the infinite homography ``K R K^-1``, whatever its
depth, so it carries no depth signal at all (Sec. 1: indoor hand-held footage is rotation-heavy). This module
measures, for frame pairs (i, i + g) and candidate gaps g in ``GAPS``:

* the rotation R between the frames: Shi-Tomasi corners (``cv2.goodFeaturesToTrack``) tracked by pyramidal
  Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``, forward-backward checked), ``cv2.findEssentialMat`` (LMedS) and
  ``cv2.recoverPose`` with K. Of E's rotations the one nearest a rotation-only fit of the bearings (Kabsch) is kept,
  which also holds for a pure rotation, where E's translation is noise but any E = [t]x R has the right R;
* the rotation-compensated parallax: the median over the inlier matches of ``|p1 - pi(K R K^-1 p0)|``, in pixels
  at the network width (pixels scale with the width): the translation parallax of ``mi_lib.data.stats``, measured
  without GT. On the synthetic rooms it is within ~25 % of the GT value (slightly low at large gaps).

:func:`choose_gap` picks the smallest gap whose median parallax reaches ``PARALLAX_TARGET_PX``.
Units: angles in degrees, parallax in pixels at the network width, K (3, 3) in pixels of the frames given.
"""
from __future__ import annotations

import math
import os
from typing import Callable, Sequence

import cv2
import numpy as np
from tqdm.auto import tqdm
from mi_lib.data.io import check_intrinsics
from mi_lib.data.layout import find_intrinsics, INTRINSICS_FILE
from mi_lib.geometry import rotation_angle_deg as angle

__all__ = ["GAPS", "PARALLAX_TARGET_PX", "PARALLAX_FLOOR_PX", "TOO_LITTLE_TRANSLATION",
           "FOV_DEG", "track_points", "rotation_angle_deg", "pair_motion", "measure_motion", "choose_gap",
           "frame_budget_gaps", "too_few_frames", "MIN_TARGET_SHARE", "detect_corners", "footage_warnings",
           "MIN_TARGETS", "MIN_TRACKED_SHARE",
           "allowed_gaps", "assumed_intrinsics", "footage_intrinsics", "k_spec", "network_size", "markdown_table"]

#: candidate frame gaps (the training triplet is frames (i - g, i, i + g))
GAPS = (1, 2, 3, 4, 6, 8)
#: target median parallax (px at the network width). The photometric loss needs a few pixels of depth-dependent
#: motion to tell near from far: sub-pixel motion is blurred away by bilinear sampling and the 3x3 SSIM window,
#: and on the synthetic world 1-3 px of parallax barely trained where ~5 px did (mi_lib/data/synthetic/
#: trajectory.py). Larger gaps cost training triplets and add occlusion and tracking failures, so the smallest gap
#: reaching 2 px is taken.
PARALLAX_TARGET_PX = 2.0
#: hard floor: below it at every gap there is no depth signal to learn (a pure rotation measures 0.05-0.15 px, the
#: tracking noise), so the command stops with exit code 3 rather than train a constant depth map for minutes
PARALLAX_FLOOR_PX = 0.5
#: short clips: training triplets are the scarce resource. A gap g leaves N - 2 g of N frames as targets, and on the
#: two real clips measured (16 and 20 frames) the gap that reached the parallax target (4 and 8) left 8 and 4 targets
#: and trained worse than the constant depth, where gap 2 (12 and 16 targets) beat it; so a gap must keep at least
#: this share of the frames as targets (mi_lib/checkpoints/README.md, "Your own room")
MIN_TARGET_SHARE = 0.75
#: what the user is told when the parallax stays below the target
TOO_LITTLE_TRANSLATION = "too little translation: move the camera sideways (or walk), do not only turn it"
#: fewer training targets than this (N - 2 g of N frames): "too few frames". On the real clips measured, 12 and 16
#: targets beat the constant depth (TUM gap 2, redkitchen gap 2); 8, 4 and 3 did not (TUM gap 4, redkitchen gap 8,
#: NYU dining's 5 frames at gap 1)
MIN_TARGETS = 12
#: a smaller median share of the corners tracked from frame i to i + 1 means frames too far apart for the
#: photometric loss (a set of photos, not a video): video clips measured 0.91-1.00 (TUM, redkitchen, EuRoC), the NYU
#: dining set, 0.2-0.7 m between frames, 0.37
MIN_TRACKED_SHARE = 0.6
FOV_DEG = 60.0      # horizontal field of view assumed for footage without intrinsics
MAX_PAIRS = 10      # frame pairs measured per gap (evenly spread over the footage)
MIN_MATCHES = 12    # fewer tracked inliers: the pair is skipped
STILL_PX = 1e-3     # every track moved less (a duplicated frame, a camera at rest): no motion, no essential matrix


def detect_corners(gray: np.ndarray, max_corners: int = 400) -> np.ndarray | None:
    """Up to ``max_corners`` Shi-Tomasi corners of an (H, W) uint8 image, (N, 1, 2) float32 pixels, or None."""
    return cv2.goodFeaturesToTrack(gray, max_corners, 0.005, max(3.0, gray.shape[1] / 80.0), blockSize=5)


def track_points(gray0: np.ndarray, gray1: np.ndarray, max_corners: int = 400,
                 corners: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Corners of (H, W) uint8 ``gray0`` (``corners`` from :func:`detect_corners`, else detected here) tracked into
    ``gray1`` -> (p0, p1), each (N, 2) float64 pixels.

    Tracks that fail the forward-backward check (> 1 px round-trip error) are dropped."""
    h, w = gray0.shape
    pts = detect_corners(gray0, max_corners) if corners is None else corners
    if pts is None or len(pts) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    lk = dict(winSize=(21, 21), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(gray0, gray1, pts, None, **lk)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(gray1, gray0, p1, None, **lk)
    ok = (st1[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=2)[:, 0] < 1.0)
    inside = (p1[:, 0, 0] >= 0) & (p1[:, 0, 0] <= w - 1) & (p1[:, 0, 1] >= 0) & (p1[:, 0, 1] <= h - 1)
    ok &= inside
    return pts[ok, 0].astype(np.float64), p1[ok, 0].astype(np.float64)


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a (3, 3) rotation matrix, degrees (:func:`mi_lib.geometry.rotation_angle_deg`)."""
    return float(angle(R))


def _rotate_points(p0: np.ndarray, K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of frame 0 moved by the infinite homography K R K^-1 -> (N, 2) pixels of frame 1."""
    q = (K @ R @ np.linalg.inv(K) @ np.c_[p0, np.ones(len(p0))].T).T
    return q[:, :2] / q[:, 2:3]


def _kabsch_rotation(p0: np.ndarray, p1: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) best aligning the bearings of p0 to those of p1 (b1 ~ R b0, least squares)."""
    Ki = np.linalg.inv(K)
    b0, b1 = ((Ki @ np.c_[p, np.ones(len(p))].T).T for p in (p0, p1))
    b0, b1 = b0 / np.linalg.norm(b0, axis=1, keepdims=True), b1 / np.linalg.norm(b1, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(b1.T @ b0)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _essential_rotation(p0: np.ndarray, p1: np.ndarray, K: np.ndarray, prior: np.ndarray):
    """(R (3, 3), inlier mask (N,)) from ``cv2.findEssentialMat`` and ``cv2.recoverPose``, or None. Least median of
    squares (LMedS, no threshold; the forward-backward-checked tracks have far fewer than 50 % outliers) gave 2-5x
    smaller rotation errors than RANSAC at 0.5 or 1 px on the synthetic rooms at 320x240.

    The inliers are LMedS's (recoverPose's cheirality mask drops every point farther than 50 baselines, i.e. all
    of them for a small step). Of the rotations of E, the one nearest ``prior`` (the rotation-only fit) is kept:
    for distant points the cheirality test may pick the 180-degree "twisted pair". Degenerate matches (OpenCV's
    polynomial solver asserting on them): None."""
    try:
        E, mask = cv2.findEssentialMat(p0, p1, K, cv2.LMEDS, 0.999)
    except cv2.error:
        return None
    if E is None or E.shape[0] < 3:
        return None
    inl = mask[:, 0] > 0
    if inl.sum() < MIN_MATCHES:
        return None
    _, R, _, _ = cv2.recoverPose(E[:3], p0[inl], p1[inl], K)
    R1, R2, _ = cv2.decomposeEssentialMat(E[:3])
    return min((R, R1, R2), key=lambda r: rotation_angle_deg(r.T @ prior)), inl


def pair_motion(rgb0: np.ndarray, rgb1: np.ndarray, K: np.ndarray, px_scale: float = 1.0) -> dict | None:
    """Rotation and rotation-compensated parallax from frame 0 to frame 1 (module docstring).

    Args:
        rgb0, rgb1: (H, W, 3) uint8 RGB (or (H, W) grey) frames of one size. K: (3, 3) at that size.
        px_scale: network width / frame width (the parallax is reported in network pixels).
    Returns:
        {"rotation_deg", "parallax_px", "matches" (essential-matrix inliers), "tracked" (share of the detected
        corners tracked into frame 1)}, or None when too few points track or E fails; the same frame twice (every
        track moved less than ``STILL_PX``) measures 0 and 0.
    """
    grey = [f if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in (rgb0, rgb1)]
    corners = detect_corners(grey[0])
    p0, p1 = track_points(*grey, corners=corners)
    if len(p0) < MIN_MATCHES:
        return None
    tracked = len(p0) / len(corners)  # share of the corners followed into frame 1 (low: frames too far apart)
    if np.abs(p1 - p0).max() < STILL_PX:  # the same frame twice: no rotation, no parallax (E is undefined)
        return {"rotation_deg": 0.0, "parallax_px": 0.0, "matches": len(p0), "tracked": tracked}
    found = _essential_rotation(p0, p1, K, prior=_kabsch_rotation(p0, p1, K))
    if found is None:
        return None
    R, inl = found
    parallax = float(np.median(np.linalg.norm(p1[inl] - _rotate_points(p0[inl], K, R), axis=1))) * px_scale
    return {"rotation_deg": rotation_angle_deg(R), "parallax_px": parallax, "matches": int(inl.sum()),
            "tracked": tracked}


def allowed_gaps(num_frames: int, gaps: Sequence[int] = GAPS) -> list[int]:
    """The gaps g with a full training triplet (i - g, i, i + g): 2 g + 1 <= ``num_frames``."""
    return [g for g in gaps if 2 * g + 1 <= num_frames]


def measure_motion(frame: Callable[[int], np.ndarray], num_frames: int, K: np.ndarray, px_scale: float = 1.0,
                   gaps: Sequence[int] = GAPS, progress: bool = True) -> list[dict]:
    """Per allowed gap g: the medians over up to ``MAX_PAIRS`` pairs (i, i + g) spread over the footage.

    ``frame(i)`` returns frame i as (H, W, 3) uint8 RGB; K (3, 3) at that size. Returns rows {"gap", "pairs",
    "rotation_deg", "parallax_px", "matches", "tracked"} (NaN where no pair tracked; "tracked" is the median over the
    attempted pairs, a failed pair counting 0). ValueError when no gap fits."""
    use = allowed_gaps(num_frames, gaps)
    if not use:
        raise ValueError(f"{num_frames} frames: training needs at least {2 * min(gaps) + 1} (frames i - g, i, i + g "
                         f"for a gap g >= {min(gaps)})")
    jobs = [(g, int(i)) for g in use for i in np.unique(np.linspace(0, num_frames - 1 - g, MAX_PAIRS).round())]
    cache: dict[int, np.ndarray] = {}
    get = lambda i: cache[i] if i in cache else cache.setdefault(i, frame(i))  # noqa: E731
    found: dict[int, list] = {g: [] for g in use}
    tracked: dict[int, list] = {g: [] for g in use}  # per attempted pair; 0 where the pair failed
    for g, i in tqdm(jobs, desc="measure motion", unit="pair", disable=not progress):
        m = pair_motion(get(i), get(i + g), K, px_scale)
        tracked[g].append(0.0 if m is None else m["tracked"])
        if m is not None:
            found[g].append(m)
    rows = []
    for g in use:
        ms = found[g]
        med = (lambda k: float(np.median([m[k] for m in ms])) if ms else float("nan"))  # noqa: E731
        rows.append({"gap": g, "pairs": len(ms), "rotation_deg": med("rotation_deg"), "parallax_px": med("parallax_px"),
                     "matches": int(med("matches")) if ms else 0, "tracked": float(np.median(tracked[g]))})
    return rows


def footage_warnings(rows: list[dict], gap: int, num_frames: int) -> list[str]:
    """What else the footage lacks at the chosen ``gap`` (besides parallax, :func:`choose_gap`): frames too far apart
    to track (``MIN_TRACKED_SHARE`` at gap 1, the closest frames) and too few training targets (``MIN_TARGETS``)."""
    out = []
    first = rows[0] if rows else None  # the smallest gap: the closest frames
    if first is not None and first["tracked"] < MIN_TRACKED_SHARE:
        out.append(f"frames too far apart: only {first['tracked']:.0%} of the corners could be followed from one "
                   f"frame to the next (a set of photos rather than a video?); film continuously and move slowly, "
                   f"a few cm per frame")
    targets = num_frames - 2 * gap
    if targets < MIN_TARGETS:
        out.append(f"too few frames: {targets} of {num_frames} frames are training targets at gap {gap}; film at "
                   f"least {MIN_TARGETS + 2 * gap} frames (a 10 s walk at 30 fps is 300)")
    return out


def frame_budget_gaps(num_frames: int, gaps: Sequence[int] = GAPS, share: float = MIN_TARGET_SHARE) -> list[int]:
    """The gaps that keep at least ``share`` of ``num_frames`` as training targets (N - 2 g >= share N), and at
    least gap 1 when the footage allows a triplet at all."""
    keep = [g for g in allowed_gaps(num_frames, gaps) if num_frames - 2 * g >= share * num_frames]
    return keep or allowed_gaps(num_frames, gaps)[:1]


def too_few_frames(num_frames: int, gap: int) -> str:
    """The warning for footage too short for the gap its parallax needs."""
    return (f"too few frames for the parallax: the gap that reaches the target ({gap}) would leave {num_frames - 2 * gap}"
            f" of {num_frames} frames as training targets; film longer (at least {int(8 * gap)} frames) or move the "
            f"camera further sideways between frames")


def choose_gap(rows: list[dict], target: float = PARALLAX_TARGET_PX, floor: float = PARALLAX_FLOOR_PX,
               num_frames: int | None = None) -> dict:
    """The smallest gap whose median parallax reaches ``target`` and whose next larger gap does too (parallax grows
    with the gap for smooth motion, so a lone hit followed by a dip is taken for estimation noise: on the TUM clip
    gap 2 measured 2.2 px, gap 3 1.8 px, GT ~1.0 and ~1.5 px); else the smallest lone hit; else the gap of the
    largest parallax, with the warning.

    With ``num_frames``, only the gaps of :func:`frame_budget_gaps` are chosen from; when a larger gap would have
    reached the target the warning is :func:`too_few_frames`'s.

    Returns {"gap", "parallax_px", "warning" (``TOO_LITTLE_TRANSLATION``, too few frames, or None), "below_floor" (bool: even the
    best gap is under ``floor`` px, or no pair could be tracked)}."""
    if num_frames is not None:  # only gaps that keep enough training targets (MIN_TARGET_SHARE)
        budget = set(frame_budget_gaps(num_frames, [r["gap"] for r in rows]))
        inside = choose_gap([r for r in rows if r["gap"] in budget], target, floor)
        if inside["warning"] == TOO_LITTLE_TRANSLATION:
            outside = choose_gap(rows, target, floor)
            if outside["warning"] is None:  # a larger gap would reach the target: the clip is too short for it
                inside["warning"] = too_few_frames(num_frames, outside["gap"])
        return inside
    ok = [r for r in rows if np.isfinite(r["parallax_px"])]
    if not ok:
        return {"gap": rows[0]["gap"] if rows else 1, "parallax_px": float("nan"), "below_floor": True,
                "warning": "no frame pair could be tracked (too little texture, or frames too different)"}
    hit = [r for r in ok if r["parallax_px"] >= target]
    steady = [r for r, nxt in zip(ok, ok[1:] + [None]) if r in hit and (nxt is None or nxt in hit)]
    best = (steady or hit)[0] if hit else max(ok, key=lambda r: r["parallax_px"])
    return {"gap": best["gap"], "parallax_px": best["parallax_px"], "below_floor": best["parallax_px"] < floor,
            "warning": None if hit else TOO_LITTLE_TRANSLATION}


# ------------------------------------------------------------------------------------ camera and network size
def assumed_intrinsics(width: int, height: int, fov_deg: float = FOV_DEG) -> np.ndarray:
    """K (3, 3) of a ``width`` x ``height`` pinhole camera with a ``fov_deg`` horizontal field of view, square
    pixels, principal point at the centre ((W - 1) / 2, (H - 1) / 2: pixel centres at integers)."""
    f = (width / 2) / math.tan(math.radians(fov_deg / 2))
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]], dtype=np.float64)


def footage_intrinsics(folder, spec, width: int, height: int) -> tuple[np.ndarray, str]:
    """(K (3, 3) at (width, height), its source): ``spec`` ("fx,fy,cx,cy" or a txt file), else
    ``folder/camera-intrinsics.txt``, else :func:`assumed_intrinsics` (the source says so). ValueError when K does
    not fit the image size (:func:`mi_lib.data.io.check_intrinsics`)."""
    if spec is not None or os.path.isfile(os.path.join(folder, INTRINSICS_FILE)):
        K, source = find_intrinsics(folder, spec, root=folder)
    else:
        K, source = assumed_intrinsics(width, height), (f"assumed: {FOV_DEG:g} deg horizontal field of view (no "
                                                        f"{INTRINSICS_FILE} and no --intrinsics)")
    check_intrinsics(K, width, height, f"intrinsics ({source})")
    return K, source


def k_spec(K: np.ndarray) -> str:
    """K (3, 3) -> "fx,fy,cx,cy"."""
    return ",".join(f"{float(v):.6g}" for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))


def network_size(width: int, height: int, pixels: int = 96 * 128) -> tuple[int, int]:
    """(h, w) multiples of 32 with about ``pixels`` pixels at the footage's aspect ratio width / height: the CPU
    recipe's 96x128 for 4:3, 96x160 for 16:9, 128x96 for portrait 3:4 (non-uniform resizing; K is scaled per axis)."""
    a = width / height
    return (max(32, 32 * round(math.sqrt(pixels / a) / 32)), max(32, 32 * round(math.sqrt(pixels * a) / 32)))


def markdown_table(head: Sequence[str], rows: Sequence[Sequence]) -> list[str]:
    """Lines of a Markdown table (floats with 3 decimals, NaN / None as "-"), e.g. of :func:`measure_motion` rows."""
    def cell(v) -> str:
        return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else \
            f"{v:.3f}" if isinstance(v, float) else str(v)
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
        "| " + " | ".join(cell(v) for v in row) + " |" for row in rows]

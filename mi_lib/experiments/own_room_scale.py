"""Metres for ``own_room`` from one known number (issue 32): ``--speed M_PER_S`` (with the clip's frame rate),
``--travelled METRES``, or for an RGB-D / TUM folder ``--anchor depth|poses``; without one, everything stays up to
scale and says so.

The factor (metres per model unit, :mod:`mi_lib.evaluate.metric_scale`) is one number for the clip; it multiplies
the depth maps, the point cloud and the room's size. With GT depth the report scores the depth with NO median
scaling beside the paper's per-image median scaling and beside a constant depth at the true median. With
``--anchor depth`` the factor itself comes from the sensor, so that metric AbsRel measures the shape and the
frame-to-frame consistency of the scale, not the scale; ``--anchor poses``, ``--speed`` and ``--travelled`` are
independent of the depth GT.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from mi_lib.evaluate import metric_scale as ms
from mi_lib.evaluate.protocols import evaluate_depth_model, protocol_for

__all__ = ["check_anchor", "speed_per_frame", "footage_scale", "depth_metrics", "gt_room", "UP_TO_SCALE",
           "summary_lines", "report_lines"]

KINDS = {"video": "a video", "images": "a folder of images", "rgbd": "an RGB-D folder", "tum": "a TUM folder"}
UP_TO_SCALE = ("up to scale: no known number was given, so depths, the point cloud and the sizes are in the "
               "model's own units (give --speed M_PER_S, --travelled METRES or, for an RGB-D or TUM folder, "
               "--anchor depth|poses for metres)")


def check_anchor(a, fo) -> dict | None:
    """The anchor asked for on the command line, checked against the footage before anything runs: None (no
    anchor) or {"anchor", and "travelled_m" (+ "speed_m_per_s", "fps", "duration_s") for --speed / --travelled}.
    ValueError with one clear message for a combination that cannot work."""
    given = [f"--{k}" for k in ("speed", "travelled") if getattr(a, k) is not None] + ["--anchor"] * bool(a.anchor)
    if len(given) > 1:
        raise ValueError(f"give one scale anchor, not {' and '.join(given)}")
    if a.fps is not None and a.speed is None:
        raise ValueError("--fps is the clip's frame rate for --speed: give --speed M_PER_S with it")
    if a.train_speed and not (a.speed is not None or a.travelled is not None or a.anchor == "poses"):
        raise ValueError("--train-speed trains with the camera's known speed: give --speed, --travelled or "
                         "--anchor poses with it")
    if a.anchor == "depth" and not fo.has_depth:
        raise ValueError(f"--anchor depth needs the frames' own depth: this input ({KINDS[fo.kind]}) has none (an "
                         f"RGB-D or TUM sequence folder has it); give --speed or --travelled")
    if a.anchor == "poses" and fo.poses is None:
        raise ValueError(f"--anchor poses needs GT camera poses: this input ({KINDS[fo.kind]}) has none (a TUM "
                         f"folder's groundtruth.txt, 7-Scenes pose files, pose.txt); give --speed or --travelled")
    if a.anchor:
        return {"anchor": a.anchor}
    if a.travelled is not None:
        return {"anchor": "travelled", "travelled_m": float(a.travelled)}
    if a.speed is None:
        return None
    fps = a.fps / fo.stride if a.fps is not None else fo.fps
    if fps is None:
        where = {"video": "the video file gives none", "images": "a folder of images has none"}.get(
            fo.kind, f"{KINDS[fo.kind]} has no timestamps")
        raise ValueError(f"--speed needs the clip's frame rate and {where}: give --fps FRAMES_PER_S (or "
                         f"--travelled METRES, the camera's path over the clip)")
    duration = (len(fo) - 1) / fps
    return {"anchor": "speed", "speed_m_per_s": float(a.speed), "fps": round(fps, 4), "duration_s": round(duration, 4),
            "travelled_m": float(a.speed) * duration}


def speed_per_frame(anchor: dict, fo, gap: int) -> float:
    """``train.known_speed`` (metres per kept frame) from the anchor: the path over the clip / (frames - 1), or the
    GT poses' mean distance over the pairs (i, i + gap) / gap."""
    if anchor["anchor"] == "poses":
        return float(ms.gt_pair_translations(fo.poses, gap).mean() / gap)
    return anchor["travelled_m"] / (len(fo) - 1)


def footage_scale(anchor: dict | None, fo, model, images: list, K: np.ndarray, gap: int, device, median_res) -> dict:
    """The report's "scale": {"metric", "factor" (metres per model unit; 1 without an anchor), "units", and how it
    was measured}. ``images``: every frame at the network size, ``K`` (3, 3) at it; ``median_res``: the
    median-scaled evaluation of the eval set (its per-image ratios), needed for --anchor depth."""
    if anchor is None:
        return {"metric": False, "factor": 1.0, "units": "model units", "note": UP_TO_SCALE}
    out = {"metric": True, "units": "metres", **anchor}
    if anchor["anchor"] == "depth":
        out["factor"] = ms.scale_from_depth(median_res["ratios"])
        out["frames"] = len(median_res["ratios"])
        out["note"] = ("one factor for the clip: the median over frames of median(sensor) / median(predicted); the "
                       "metric AbsRel below then measures the shape and the scale's consistency, not the scale")
        return out
    norms = ms.pair_translations(model, images, K, gap, device)
    out["pairs"], out["gap"] = len(norms), gap
    out["predicted_path"] = round(ms.path_length(norms, gap, len(fo)), 5)  # model units
    if anchor["anchor"] == "poses":
        gt = ms.gt_pair_translations(fo.poses, gap)
        out["factor"] = ms.scale_from_poses(norms, gt)
        out["gt_path_m"] = round(ms.path_length(gt, gap, len(fo)), 5)
        out["note"] = f"GT camera-centre distances over {len(norms)} frame pairs (i, i + {gap}) / the predicted ones"
    else:
        out["factor"] = ms.scale_from_path(norms, gap, len(fo), anchor["travelled_m"])
        out["note"] = (f"{anchor['travelled_m']:.3f} m over the clip / the predicted path (the mean predicted "
                       f"translation over {len(norms)} pairs (i, i + {gap}), per frame, x {len(fo) - 1} frames)")
    return out


def depth_metrics(model, eval_set, data_name: str, device, scale: dict | None, median_res: dict) -> dict:
    """report.json's "metrics": the per-image median-scaled errors (the paper's protocol) beside a median-scaled
    constant; with a metric ``scale`` also the depth x the factor with NO median scaling (``scaling: none``) beside
    a constant at the eval set's true median depth, unscaled (the reference a metric model must beat)."""
    m = {"scaling": "median", "model": median_res["model"], "constant_depth": median_res["constant_depth"],
         "n": median_res["n"]}
    if scale is None or not scale["metric"]:
        return m
    true_median = float(np.median(median_res["constant_ratios"]))
    res = evaluate_depth_model(model, eval_set, protocol_for(data_name), device, scale=scale["factor"],
                               constant=true_median, progress=False)
    return {"scaling": "none", "scale": scale["factor"], "model": res["model"], "constant_depth": res["constant_depth"],
            "model (median-scaled)": median_res["model"], "constant_depth (median-scaled)": median_res["constant_depth"],
            "true_median_m": round(true_median, 4), "n": res["n"]}


def _gt_depth(fo, i: int) -> np.ndarray | None:
    """Frame i's GT depth (H, W) metres at the working size (0 = none), or None."""
    path = fo.depth_files[i] if fo.depth_files else None
    if path is None:
        return None
    d = fo.depth_reader(path)
    w, h = fo.frame(i).shape[1::-1]
    return d if d.shape == (h, w) else cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST)


def gt_room(fo, frames, keys) -> dict | None:
    """The GT room's size (:func:`mi_lib.evaluate.metric_scale.room_size`) from the sensor's depth of ``frames``
    and the GT point cloud of the keyframes ``keys`` (with GT poses), or None without GT depth."""
    if not fo.has_depth:
        return None
    depths = [d for d in (_gt_depth(fo, int(i)) for i in frames) if d is not None]
    key_depths = [_gt_depth(fo, k) for k in keys]
    xyz = None
    if fo.poses is not None and all(d is not None for d in key_depths):
        xyz = ms.gt_point_cloud(key_depths, fo.work_K, fo.poses[list(keys)])
    return ms.room_size(depths, xyz) if depths else None


def _size_text(s: dict, units: str) -> str:
    u = " m" if units == "metres" else " (model units)"
    ext = " x ".join(f"{v:.2f}" for v in s["extent_m"]) if "extent_m" in s else None
    return (f"median depth {s['median_depth_m']:.2f}{u}, farthest wall (95th pct) {s['far_wall_m']:.2f}{u}"
            + (f", point cloud {ext}{u} (x y z, 2nd-98th pct)" if ext else ""))


def summary_lines(r: dict) -> list[str]:
    """The printed summary's scale lines: the factor and the room's size (or that it is up to scale), the GT room
    and the metric AbsRel where there is GT."""
    s, room, m = r["scale"], r["room"], r.get("metrics") or {}
    if not s["metric"]:
        lines = [UP_TO_SCALE, f"room (model units): {_size_text(room['model'], 'model units')}"]
    else:
        flag = f"anchor {s['anchor']}" if s["anchor"] in ("depth", "poses") else s["anchor"]
        lines = [f"scale: {s['factor']:.4g} m per model unit from --{flag}", f"room: {_size_text(room['model'], 'metres')}"]
    if room.get("gt"):
        lines.append(f"GT room: {_size_text(room['gt'], 'metres')}")
    if m.get("scaling") == "none":
        lines.append(f"AbsRel, no median scaling: {m['model']['abs_rel']:.3f} (median-scaled "
                     f"{m['model (median-scaled)']['abs_rel']:.3f}; a constant at the true median "
                     f"{m['true_median_m']:.2f} m: {m['constant_depth']['abs_rel']:.3f})")
    elif m:
        lines.append(f"AbsRel, median-scaled per image: {m['model']['abs_rel']:.3f} (constant "
                     f"{m['constant_depth']['abs_rel']:.3f}); no metric AbsRel without an anchor")
    return lines


def report_lines(r: dict, table) -> list[str]:
    """report.md's "Scale" section (``table``: a markdown table writer, headers and rows -> lines)."""
    s, room = r["scale"], r["room"]
    L = ["## Scale and the room's size", ""]
    if not s["metric"]:
        L += [f"**{UP_TO_SCALE}.**", ""]
    else:
        names = {"speed_m_per_s": "speed (m/s)", "fps": "frames per second", "duration_s": "duration (s)",
                 "travelled_m": "path (m)", "gt_path_m": "GT path (m)", "predicted_path": "predicted path (model "
                 "units)", "frames": "frames"}
        how = ", ".join(f"{v} {s[k]:.4g}" for k, v in names.items() if k in s)
        L += [f"- anchor: {s['anchor']} ({how})",
              f"- factor: {s['factor']:.4g} metres per model unit: {s['note']}", ""]
    rows = [["model", room["model"]]] + ([["GT (sensor, GT poses)", room["gt"]]] if room.get("gt") else [])
    unit = "m" if s["metric"] else "model units"
    L += table(["", f"median depth ({unit})", f"farthest wall, 95th pct ({unit})", f"point cloud x y z ({unit})"],
               [[k, v["median_depth_m"], v["far_wall_m"], " x ".join(map(str, v.get("extent_m", [])))]
                for k, v in rows]) + [""]
    return L


def finite_positive(*values) -> bool:
    """Every value None or a finite number > 0 (the --speed, --travelled, --fps check)."""
    return all(v is None or (math.isfinite(v) and v > 0) for v in values)

"""Your own room: from your footage to depth maps, a point cloud and a report in one command (MonoIndoor Sec. 3 as
test-time training: self-supervised on the clip itself; ground truth, when there is some, is only scored).

``python -m mi_lib.experiments.own_room INPUT --out DIR [--minutes 3] [--intrinsics fx,fy,cx,cy] [--depth-scale 1000]
[--export DIR] [--speed M_PER_S [--fps F] | --travelled METRES | --anchor depth|poses] [--train-speed]
[--checkpoint CKPT]``

INPUT (or ``embedded:<name>``, a clip shipped in the package): a video; an image folder (K: ``--intrinsics``, else
``camera-intrinsics.txt`` in it (beside a video), else a 60 deg horizontal field of view, said so); an RGB-D sequence
folder (7-Scenes layout, :mod:`mi_lib.data.rgbd`, or ``color/`` + ``depth/`` sub-folders, :mod:`mi_lib.data.paired`)
or a TUM sequence folder. It measures the motion and picks the frame gap g (:mod:`mi_lib.data.footage`), trains
``configs/real_clip.yaml`` with frame_ids (0, -g, g) for ``--minutes`` at 96x128 (4:3; else
:func:`mi_lib.data.footage.network_size`), and writes into DIR: ``depth/`` (``*_depth.png`` colour, ``*_depth_mm.png``
16-bit mm in the model's scale), ``room.ply`` (:mod:`mi_lib.evaluate.pointcloud`), ``loss.png``, ``train/``, and last
``report.md`` + ``report.json`` (with GT depth: AbsRel, RMS, d1 median scaled per image, beside the median-scaled
constant depth of mi_lib.evaluate.protocols.evaluate_depth_model). ``--export DIR``: also a small shipped model with the report
(never into an existing shipped model). DIR holds exactly one run: one holding an earlier run is refused unless
``--overwrite``, and the new run is written beside it and replaces it whole at the end (mi_lib/experiments/run_folder.py).
Scale: up to an unknown factor unless one known number is given (:mod:`mi_lib.experiments.own_room_scale`): then
the depth maps, ``room.ply`` and the report's room size are in metres, and with GT depth the report scores AbsRel
with no median scaling too. ``--checkpoint``: a trained model used as it is, nothing trained.
Exit codes: 0 done; 2 bad input (one ``error:`` line); 3 parallax below ``footage.PARALLAX_FLOOR_PX`` at every gap
(report written, nothing trained; ``--force`` trains anyway); 130 Ctrl-C (nothing written, an earlier run kept).
Atomic writes; ``OMP_NUM_THREADS`` sets the threads.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from mi_lib.data import footage as fm, rgbd, tum
from mi_lib.cli import description, user_errors
from mi_lib.checkpoint import check_not_shipped, export_checkpoint, load_model
from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data.folder import list_images, read_video, VIDEO_EXTS
from mi_lib.data.image_files import check_decodes, check_frames, image_size
from mi_lib.data.io import atomic_path, read_rgb, write_text
from mi_lib.data.registry import get_dataset
from mi_lib.data.rgbd import is_sequence_dir
from mi_lib.data.samples import resolve_root
from mi_lib.evaluate.export import resolve_checkpoint
from mi_lib.evaluate.metric_scale import room_size
from mi_lib.evaluate.pointcloud import fuse_keyframes, keyframes, write_ply
from mi_lib.evaluate.predict import predict_image, write_depth_pngs
from mi_lib.evaluate.protocols import evaluate_depth_model, protocol_for
from mi_lib.experiments import own_room_scale as osc
from mi_lib.experiments.run_folder import check_replaceable, staged_run
from mi_lib.geometry import scale_intrinsics
from mi_lib.train.log import read_log
from mi_lib.train.loop import train

__all__ = ["Footage", "load_footage", "make_config", "run", "main"]

WORK_WIDTH = 320          # frames wider than this are downscaled for tracking and the outputs
MAX_VIDEO_FRAMES = 300    # a longer video is subsampled to about this many frames (held in memory)
MAX_DEPTH_MAPS = 24       # depth maps written, evenly spread over the footage
EXIT_NO_PARALLAX = 3      # exit code: the footage barely moves (a user error is mi_lib.cli's exit 2)


@dataclass
class Footage:
    """``frames``: paths, or (H, W, 3) uint8 RGB already at the working size; K (3, 3) at the ``native`` (W, H)
    size; ``data``: data.name / root / extra of the training config."""
    kind: str
    frames: list
    K: np.ndarray
    native: tuple
    intrinsics_source: str
    data: dict
    has_depth: bool = False
    notes: list = field(default_factory=list)
    poses: np.ndarray | None = None   # (N, 4, 4) GT camera-to-world T_w_c, or None
    depth_files: list | None = None   # GT depth per frame (None where a frame has none), read by depth_reader
    depth_reader: object = None
    fps: float | None = None          # kept frames per second (video metadata, TUM timestamps), or None
    stride: int = 1                   # every stride-th frame of the source kept

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def work_K(self) -> np.ndarray:
        """K (3, 3) at the working size (width <= ``WORK_WIDTH``)."""
        s = min(1.0, WORK_WIDTH / self.native[0])
        return scale_intrinsics(self.K, s, s)

    def frame(self, i: int) -> np.ndarray:
        """Frame i as (H, W, 3) uint8 RGB at the working size."""
        if isinstance(self.frames[i], np.ndarray):
            return self.frames[i]
        img, size = read_rgb(self.frames[i]), _work_size(self.native)
        return img if size == img.shape[1::-1] else cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def _work_size(native: tuple) -> tuple[int, int]:
    """(W, H) of the working frames: ``native`` (W, H) scaled down to ``WORK_WIDTH`` at most."""
    s = min(1.0, WORK_WIDTH / native[0])
    return round(native[0] * s), round(native[1] * s)


def _video(path: str, spec) -> Footage:
    cap = cv2.VideoCapture(path)
    stride = max(1, math.ceil((cap.get(cv2.CAP_PROP_FRAME_COUNT) if cap.isOpened() else 0) / MAX_VIDEO_FRAMES))
    fps = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
    cap.release()
    _, native = read_video(path, max_frames=1)  # ValueError when it cannot be decoded
    K, source = fm.footage_intrinsics(os.path.dirname(os.path.abspath(path)), spec, *native)
    frames, _ = read_video(path, stride, MAX_VIDEO_FRAMES, size=_work_size(native))
    extra = {"intrinsics": fm.k_spec(K), "stride": stride, "max_frames": MAX_VIDEO_FRAMES}
    return Footage("video", frames, K, native, source, {"name": "folder", "root": path, "extra": extra},
                   notes=[f"every {stride}th video frame kept"] if stride > 1 else [],
                   fps=fps / stride if math.isfinite(fps) and fps > 0 else None, stride=stride)


def _images(path: str, spec) -> Footage:
    files = list_images(path)
    h, w = check_frames(files)  # every frame whole and of one size (ValueError naming the first that is not)
    check_decodes(files)  # and none damaged part-way (OpenCV would decode it with only libjpeg's warning)
    K, source = fm.footage_intrinsics(path, spec, w, h)
    return Footage("images", files, K, (w, h), source,
                   {"name": "folder", "root": path, "extra": {"intrinsics": fm.k_spec(K)}})


def _sequence(path: str, spec, depth_scale: float, is_tum: bool) -> Footage:
    """A TUM or an RGB-D (7-Scenes layout) sequence folder, read by its loader (which checks it)."""
    extra = {"intrinsics": spec} if spec is not None else {}
    if is_tum:
        seq, own = tum.load_sequence(path, spec), os.path.join(path, "intrinsics.txt")
        source = (f"--intrinsics {spec}" if spec is not None else own if os.path.isfile(own)
                  else f"TUM ROS default {tum.TUM_INTRINSICS['ros']}")
    else:
        seq = rgbd.load_sequence(path, spec, depth_scale, root=path)
        source = seq.extra["intrinsics_source"]
        extra["depth_scale"] = float(depth_scale)
    check_decodes(seq.rgb)  # no frame damaged part-way (its header and end are checked by the loader)
    name, t = "tum" if is_tum else "rgbd", seq.extra.get("timestamps")
    fps = (len(t) - 1) / (t[-1] - t[0]) if t is not None and len(t) > 1 and t[-1] > t[0] else None
    return Footage(name, seq.rgb, seq.K, image_size(seq.rgb[0]), source,
                   {"name": name, "root": path, "extra": extra}, has_depth=seq.depth is not None,
                   poses=seq.poses, depth_files=seq.depth, depth_reader=seq.depth_reader, fps=fps)


def load_footage(path, intrinsics=None, depth_scale: float = 1000.0) -> Footage:
    """INPUT (module docstring) -> :class:`Footage`. ValueError / FileNotFoundError naming what is wrong."""
    spec, path = os.fspath(path), resolve_root(os.fspath(path))  # "embedded:tum_fr1_xyz": a clip in the package
    if os.path.isfile(path) and path.lower().endswith(VIDEO_EXTS):
        return _video(path, intrinsics)
    if os.path.isfile(os.path.join(path, "rgb.txt")) or is_sequence_dir(path):
        fo = _sequence(path, intrinsics, depth_scale, os.path.isfile(os.path.join(path, "rgb.txt")))
        fo.data["root"] = spec  # the config keeps "embedded:<name>", valid on any installation
        return fo
    if os.path.isdir(path):
        return _images(path, intrinsics)
    raise ValueError(f"{path}: expected a video ({', '.join(VIDEO_EXTS)}), an image folder, an RGB-D or a TUM "
                     f"sequence folder") if os.path.isfile(path) else FileNotFoundError(f"input not found: {path}")


def make_config(fo: Footage, gap: int, size: tuple[int, int], minutes: float, steps: int, out_dir,
                known_speed: float = 0.0):
    """The ``real_clip`` recipe on this footage: frame_ids (0, -gap, gap), ``size`` (h, w), the budgets;
    ``known_speed`` > 0: metres per kept frame, PackNet-SfM's velocity term in the loss (``train.known_speed``)."""
    over = {"data.name": fo.data["name"], "data.root": fo.data["root"], "data.extra": dict(fo.data["extra"]),
            "train.known_speed": float(known_speed), "data.height": size[0], "data.width": size[1], "model.frame_ids": [0, -gap, gap],
            "train.max_minutes": minutes, "train.max_steps": steps, "train.out_dir": str(out_dir),
            "train.batch_size": min(4, len(fo) - 2 * gap), "train.log_every": 5}
    if os.environ.get("OMP_NUM_THREADS", "").isdigit():
        over["train.threads"] = int(os.environ["OMP_NUM_THREADS"])
    return check_config(resolve(None, "real_clip", over))


def _eval_set(fo: Footage, size):
    """Up to ~30 frames with GT depth as an evaluation set (ValueError for a bad depth PNG), or None."""
    if not fo.has_depth:
        return None
    ds = get_dataset(fo.data["name"], fo.data["root"], "test", size[0], size[1],
                     test_every=max(1, math.ceil(len(fo) / 30)), **fo.data["extra"])
    if len(ds):
        ds[0]  # reads a depth PNG: a wrong export (8-bit, another size) fails now, not after training
    return ds


def _loss_plot(log_csv: Path, path: Path) -> list:
    """``loss.png`` of the training log (atomic); returns its (step, loss) rows."""
    from matplotlib.figure import Figure
    rows = [(r["step"], r["loss"]) for r in read_log(log_csv) if r.get("split") == "train" and "loss" in r]
    fig = Figure(figsize=(5, 3), layout="tight")
    ax = fig.add_subplot(xlabel="step", ylabel="training loss (Eq. 7)")
    ax.plot([r[0] for r in rows], [r[1] for r in rows], marker=".")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    return rows


def _net_frames(fo: Footage, cfg) -> tuple[list, np.ndarray]:
    """Every frame (h, w, 3) uint8 at the network size, and K (3, 3) at that size."""
    h, w = cfg.data.height, cfg.data.width
    hw = fo.frame(0).shape[:2]
    imgs = [cv2.resize(fo.frame(i), (w, h), interpolation=cv2.INTER_AREA) for i in range(len(fo))]
    return imgs, scale_intrinsics(fo.work_K, w / hw[1], h / hw[0])


def _outputs(fo: Footage, model, cfg, gap: int, out: Path, device, net: tuple, scale: dict) -> dict:
    """depth/ maps and room.ply, each x ``scale["factor"]`` (metres per model unit with a scale anchor, else 1),
    and the room's size (the model's, and the GT's where the input has depth); returns what was written.
    ``net``: (frames at the network size, K at it) of :func:`_net_frames`."""
    factor = scale["factor"]
    from tqdm.auto import tqdm
    h, w = cfg.data.height, cfg.data.width
    idx = np.unique(np.linspace(0, len(fo) - 1, min(MAX_DEPTH_MAPS, len(fo))).round().astype(int))
    depths = []
    for i in tqdm(idx, desc="depth maps", unit="frame"):
        depths.append(predict_image(model, fo.frame(int(i)), h, w, device) * factor)
        write_depth_pngs(out / "depth", f"frame_{i:06d}", depths[-1])
    keys = keyframes(len(fo), gap)
    xyz, rgb = fuse_keyframes(model, [net[0][k] for k in keys], net[1], device)
    xyz = (xyz * factor).astype(np.float32)
    n = write_ply(out / "room.ply", xyz, rgb)
    room = {"model": room_size(depths, xyz), "gt": osc.gt_room(fo, idx, keys)}
    return {"depth_maps": len(idx), "room": room,
            "point_cloud": {"file": "room.ply", "vertices": n, "keyframes": keys, "units": scale["units"], "poses": "the model's pose network, chained"}}


def _write_report(r: dict, out: Path) -> None:
    """``report.md`` from the report dict, then ``report.json`` (last: its presence means the run completed)."""
    g, t, m, pc = r["gap"], r.get("training"), r.get("metrics"), r.get("point_cloud")
    L = [f"# Your own room: {r['input']}", "", f"- footage: {r['kind']}, {r['frames']} frames of "
         f"{r['native_size'][0]}x{r['native_size'][1]}{''.join('; ' + n for n in r['notes'])}",
         f"- intrinsics: {r['intrinsics']['source']} (fx,fy,cx,cy = {r['intrinsics']['fx_fy_cx_cy']})",
         f"- network resolution: {r['resolution'][0]}x{r['resolution'][1]} (h x w)", f"- frame gap: {g} (frame_ids "
         f"[0, -{g}, {g}]); target parallax {r['parallax_target_px']} px", f"- status: {r['status']}", ""]
    L += [line for w in r.get("warnings", []) for line in (f"**Warning: {w}**", "")]
    L += ["## Camera motion", "", "Medians over frame pairs (i, i + gap): rotation from the essential matrix; "
          "parallax: the motion left after removing it (K R K^-1), pixels at the network width.", ""]
    L += fm.markdown_table(["gap", "pairs", "rotation (deg)", "parallax (px)", "matches", "corners tracked"], [
        [x["gap"], x["pairs"], x["rotation_deg"], x["parallax_px"], x["matches"], f"{x['tracked']:.0%}"]
        for x in r["motion"]]) + [""]
    if t:
        L += ["## Training", "", f"{t['steps']} steps in {t['seconds']:.0f} s ({t['stopped']}), batch "
              f"{t['batch_size']}, loss {t['loss_first']} -> {t['loss_last']}" + (
                  f"; known speed {t['known_speed']:.4g} m per frame in the loss" if t.get("known_speed") else ""),
              "", "![loss](loss.png)", ""]
    elif r.get("checkpoint"):
        L += ["## Model", "", f"not trained here: {r['checkpoint']}", ""]
    if "room" in r:
        L += osc.report_lines(r, fm.markdown_table)
    if m:
        L += ["## Depth against GT (used only for this score)", ""] + fm.markdown_table(
            ["", "AbsRel", "RMS", "d1"], [[k, v["abs_rel"], v["rmse"], v["a1"]] for k, v in m.items()
                                          if isinstance(v, dict)])
        L += ["", f"{m['n']} frames, GT in (0.1, 10) m. " + (
            f"model: the depth x the scale factor, NO median scaling; constant_depth: a constant at the true median "
            f"depth ({m['true_median_m']} m), unscaled; (median-scaled): per image, the paper's protocol."
            if m["scaling"] == "none" else "Median scaled per image; constant_depth: a constant map, median scaled "
            "(the reference to beat)."), ""]
    if pc:
        units = "metres" if r["scale"]["metric"] else "the model's scale, up to an unknown factor"
        L += ["## Outputs", "", f"- depth/: {r['depth_maps']} frames (colour and 16-bit mm PNG, {units})",
              f"- room.ply: {pc['vertices']} points ({pc['units']}), keyframes {pc['keyframes']}, poses: {pc['poses']}",
              ""]
    write_text(out / "report.md", "\n".join(L))
    write_text(out / "report.json", json.dumps(r, indent=2, default=float))


def _measure(a: argparse.Namespace, fo: Footage, size: tuple[int, int]) -> dict:
    """The motion table and the chosen gap: the first part of the report. Prints the warning."""
    if a.gap and 2 * a.gap + 1 > len(fo):
        raise ValueError(f"{len(fo)} frames: --gap {a.gap} needs at least {2 * a.gap + 1} (frames i - g, i, i + g)")
    rows = fm.measure_motion(fo.frame, len(fo), fo.work_K, size[1] / fo.frame(0).shape[1],
                             (a.gap,) if a.gap else fm.GAPS)
    pick = fm.choose_gap(rows, num_frames=None if a.gap else len(fo))
    if pick["warning"]:
        print(f"warning: {pick['warning']} (median parallax {pick['parallax_px']:.2f} px at gap {pick['gap']}, "
              f"target {fm.PARALLAX_TARGET_PX} px)", file=sys.stderr)
    more = fm.footage_warnings(rows, pick["gap"], len(fo))
    for w in more:
        print(f"warning: {w}", file=sys.stderr)
    warnings = [pick["warning"]] * bool(pick["warning"]) + more
    return {"input": str(a.input), "kind": fo.kind, "frames": len(fo), "native_size": list(fo.native),
            "notes": fo.notes, "intrinsics": {"source": fo.intrinsics_source, "fx_fy_cx_cy": fm.k_spec(fo.K)},
            "resolution": list(size), "motion": rows, "gap": pick["gap"], "parallax_px": pick["parallax_px"],
            "warning": "; ".join(warnings) or None, "warnings": warnings, "below_floor": pick["below_floor"],
            "status": "done",
            "parallax_target_px": fm.PARALLAX_TARGET_PX, "parallax_floor_px": fm.PARALLAX_FLOOR_PX}


RUN_FILES = ("depth", "room.ply", "loss.png", "train", "report.md", "report.json")  # what an --out holds


class Interrupted(KeyboardInterrupt):
    """Ctrl-C while training (mi_lib.train returned "interrupted"): the run is dropped, --out keeps what it held."""


def _check_paths(a: argparse.Namespace) -> Path:
    """``--out`` and ``--export`` checked before anything is written: not the input (nor a folder holding it), not
    a shipped model, no earlier run without ``--overwrite``, no files of anything else. Returns ``--out``."""
    out, src = Path(a.out).resolve(), Path(resolve_root(os.fspath(a.input))).resolve()
    if out == src or out in src.parents:
        raise ValueError(f"--out {a.out} is the input folder (or holds it): its outputs would become input, and "
                         f"replacing it would delete the footage; choose another folder")
    check_not_shipped(out, "--out")
    if a.export:
        check_not_shipped(a.export, "--export")
    check_replaceable(out, RUN_FILES, a.overwrite)
    return out


def _train(a: argparse.Namespace, fo: Footage, r: dict, size, stage: Path, anchor: dict | None):
    """Train into ``stage/train`` (with the known speed in the loss for ``--train-speed``); (model, config). The
    report dict ``r`` gets "training". Interrupted when training was stopped by Ctrl-C."""
    speed = osc.speed_per_frame(anchor, fo, r["gap"]) if a.train_speed else 0.0
    cfg = make_config(fo, r["gap"], size, a.minutes, a.steps, stage / "train", speed)
    s = train(cfg, resume=False)
    if s["stopped"] == "interrupted":
        raise Interrupted(f"interrupted at step {s['step']} of training")
    loss = _loss_plot(stage / "train" / "log.csv", stage / "loss.png")
    r["training"] = {"steps": s["step"], "seconds": s["seconds"], "stopped": s["stopped"], "minutes": a.minutes,
                     "batch_size": cfg.train.batch_size, "frame_ids": list(cfg.model.frame_ids),
                     "known_speed": speed, "loss_first": round(loss[0][1], 4) if loss else None,
                     "loss_last": round(loss[-1][1], 4) if loss else None}
    return s["model"].eval(), cfg


def _train_outputs(a: argparse.Namespace, fo: Footage, r: dict, size, eval_set, stage: Path, anchor: dict | None,
                   given=None) -> None:
    """Train (or take the ``--checkpoint`` model, ``given`` = (model, config)), fix the scale from the anchor, and
    write the outputs and the report into ``stage`` (the report dict ``r`` grows)."""
    model, cfg = given if given is not None else _train(a, fo, r, size, stage, anchor)
    device = next(model.parameters()).device
    net = _net_frames(fo, cfg)
    median = None
    if eval_set is not None:  # the paper's per-image median scaling first: its ratios are --anchor depth's factor
        median = evaluate_depth_model(model, eval_set, protocol_for(fo.data["name"]), device, progress=False)
    r["scale"] = osc.footage_scale(anchor, fo, model, *net, r["gap"], device, median)
    if median is not None:
        r["metrics"] = osc.depth_metrics(model, eval_set, fo.data["name"], device, r["scale"], median)
    r.update(_outputs(fo, model, cfg, r["gap"], stage, device, net, r["scale"]))
    _write_report(r, stage)


def _settle_config(out: Path) -> None:
    """``out/train/config.yaml`` with ``train.out_dir`` = where the run now lies (it was trained in the staging
    folder)."""
    import yaml
    path = out / "train" / "config.yaml"
    if path.is_file():
        d = yaml.safe_load(path.read_text())
        d["train"]["out_dir"] = str(out / "train")
        write_text(path, yaml.safe_dump(d, sort_keys=False))


def _given_model(a: argparse.Namespace):
    """``--checkpoint``: (model, config) of a trained model, used as it is (nothing trained); its frame gap and
    resolution become ``a.gap`` and ``a.size``. None without it."""
    if not a.checkpoint:
        return None
    if a.export or a.train_speed:
        raise ValueError("--checkpoint uses a trained model as it is: --export and --train-speed need a training here")
    model, cfg = load_model(resolve_checkpoint(a.checkpoint))
    gaps = sorted({abs(f) for f in cfg.model.frame_ids if f})
    if not gaps or (a.gap and a.gap not in gaps):
        raise ValueError(f"--checkpoint {a.checkpoint}: its frame_ids {list(cfg.model.frame_ids)} have no source"
                         + (f" {a.gap} frames away (--gap)" if gaps else ""))
    a.gap, a.size = a.gap or gaps[-1], (cfg.data.height, cfg.data.width)
    return model, cfg


def run(a: argparse.Namespace) -> int:
    """The command (module docstring) with parsed arguments; ValueError / OSError for bad input, Interrupted for
    Ctrl-C in training. ``--out`` is written only at the end (:func:`mi_lib.experiments.run_folder.staged_run`)."""
    fo = load_footage(a.input, a.intrinsics, a.depth_scale)
    anchor = osc.check_anchor(a, fo)  # a scale anchor the footage cannot give fails now
    given = _given_model(a)
    size = a.size or fm.network_size(*fo.native)
    eval_set = _eval_set(fo, size)  # first: a bad depth PNG fails before anything is measured or written
    out = _check_paths(a)
    r = _measure(a, fo, size)
    r["checkpoint"] = str(a.checkpoint) if given else None
    stop = r["below_floor"] and not a.force
    with staged_run(out, lock_subdirs=("train",)) as stage:
        if stop:
            r["status"] = f"stopped: parallax below {fm.PARALLAX_FLOOR_PX} px at every gap, nothing trained (--force)"
            _write_report(r, stage)
        else:
            _train_outputs(a, fo, r, size, eval_set, stage, anchor, given)
    if stop:
        print(f"{r['status']}; wrote {out / 'report.md'}", file=sys.stderr)
        return EXIT_NO_PARALLAX
    _settle_config(out)
    print(f"wrote {out / 'report.md'}, room.ply ({r['point_cloud']['vertices']} points), {r['depth_maps']} depth maps")
    print("\n".join(osc.summary_lines(r)))
    if a.export:
        _export(out, Path(a.export), getattr(a, "command", ""))
    return 0


def _export(out: Path, dst: Path, command: str) -> None:
    """A shipped model of this run (:func:`mi_lib.checkpoint.export_checkpoint`: float16 weights, config, log)
    with the report, its JSON and the loss plot beside it."""
    import shutil
    export_checkpoint(out / "train" / "last.pt", dst, command)
    for name in ("report.md", "report.json", "loss.png"):
        shutil.copyfile(out / name, dst / name)
    print(f"exported the model and the report to {dst}")


def _size(text: str) -> tuple[int, int]:
    """``--size`` "96x128" -> (96, 128); two positive multiples of 32."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 and int(p) % 32 == 0 for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r}: expected HxW, two positive multiples of 32 (e.g. 96x128)")
    return int(parts[0]), int(parts[1])


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.own_room", description=description(__doc__))
    p.add_argument("input", help="a video, an image folder, an RGB-D (7-Scenes layout) or a TUM sequence folder")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--minutes", type=float, default=3.0, help="training budget (wall clock)")
    p.add_argument("--intrinsics", default=None, help="fx,fy,cx,cy in pixels of the frames, or a 3x3 txt file")
    p.add_argument("--depth-scale", type=float, default=1000.0, help="RGB-D depth PNG units per metre")
    p.add_argument("--steps", type=int, default=0, help="stop after this many training steps (0: only --minutes)")
    p.add_argument("--gap", type=int, default=0, help="use this frame gap instead of the measured one")
    p.add_argument("--size", type=_size, default=None, help="network HxW (default: from the aspect ratio)")
    p.add_argument("--force", action="store_true", help="train even when the parallax is below the hard floor")
    p.add_argument("--export", default=None, metavar="DIR", help="also write a small shipped model and the report "
                   "into DIR (mi_lib/checkpoints/<new name> for a shipped one; an existing shipped one is refused)")
    p.add_argument("--overwrite", action="store_true", help="replace the earlier run in --out (at the end, whole)")
    p.add_argument("--speed", type=float, default=None, metavar="M_PER_S", help="scale anchor: the camera's mean "
                   "speed, metres per second (with the clip's frame rate: the video's, TUM timestamps, or --fps)")
    p.add_argument("--fps", type=float, default=None, help="the clip's frame rate for --speed (a folder of images)")
    p.add_argument("--travelled", type=float, default=None, metavar="METRES",
                   help="scale anchor: the camera's path length over the clip, metres")
    p.add_argument("--anchor", default=None, choices=("depth", "poses"), help="scale anchor of an RGB-D or TUM "
                   "folder: its depth frames (one factor for the clip) or its GT camera poses")
    p.add_argument("--train-speed", action="store_true", help="also train with the known speed (PackNet-SfM's "
                   "velocity term, train.known_speed) from --speed, --travelled or --anchor poses")
    p.add_argument("--checkpoint", default=None, help="use this trained model (a checkpoint or a shipped name, "
                   "e.g. own_room_tum) instead of training: its gap and resolution")
    a = p.parse_args(argv)
    threads = os.environ.get("OMP_NUM_THREADS", "")
    a.command = (f"OMP_NUM_THREADS={threads} " if threads else "") + "python -m mi_lib.experiments.own_room " + " ".join(
        sys.argv[1:] if argv is None else map(str, argv))
    if (not (math.isfinite(a.minutes) and math.isfinite(a.depth_scale)) or a.minutes < 0 or a.steps < 0
            or a.gap < 0 or not a.minutes + a.steps > 0 or not a.depth_scale > 0):
        raise ValueError("--minutes, --steps, --gap must be finite and >= 0 (one budget > 0) and --depth-scale a "
                         "finite number > 0")
    if not osc.finite_positive(a.speed, a.travelled, a.fps):
        raise ValueError("--speed, --travelled and --fps must be finite numbers > 0")
    try:
        return run(a)
    except KeyboardInterrupt as e:
        print(f"{e or 'interrupted'}: nothing written to {a.out} (an earlier run there is kept); re-run the "
              f"command to start again", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""Depth factorization, controlled (MonoIndoor Sec. 3.2, Eq. 8): does a fixed-range decoder have to spend its
sigmoid on rooms whose depth ranges differ ~10x, and does S x r free it?

The paper's rationale for DF: Monodepth2's decoder maps its sigmoid sigma to depth with one fixed range,
d = 1 / (1/max + (1/min - 1/max) sigma) (Eq. 8), "an inaccurate guidance" when a bathroom (~0.1-3 m) and a lobby
(~0.1-10 m) share one network; DF lets the decoder predict relative depth r and a scale network the per-image
global scale S, depth = S x r. This experiment isolates that claim:

* **the world**: the synthetic walkthrough rooms with ``data.room_scale`` widened to (0.8, 1.8) (a 1.6 m closet to a
  22 x 14 m hall), 96 training rooms; the 8 test rooms' far depth (per-image 95th percentile) spans 1.3-15.2 m
  (11.6x), their median depth 1.05-6.5 m (6.2x) (:func:`room_mix` states it per room);
* **two arms identical except the depth side**: ``monodepth2`` (fixed range [0.1, 20] m, the world's and the
  protocol's range) and ``df`` (S x r, the scale switches below), both tiny (width 16), 64x96, the CPU recipe of
  ``configs/demo_synthetic.yaml`` in one stage, the same steps, seeds and data;
* **GT poses** (``model.diagnostics.oracle_pose``): the pose side is identical and correct in both arms, and the
  metric GT translation ties the depth, hence S, to metres, so the metric AbsRel (no scaling) is meaningful;
* **measured per test room and arm**: the sigmoid range each room uses (the 5-95 % span of sigma per image, its
  position, the share of saturated pixels; for ``monodepth2`` also the range the room's GT depth would need under
  Eq. 8), the relative-depth AbsRel (per-image median scaling, the paper's protocol), the metric AbsRel, and for
  ``df`` S against the image's GT median (Spearman, span). Three seeds; paired bootstrap over rooms and the
  per-seed paired differences (:mod:`mi_lib.experiments.statistics`).

Which ``df``: with the paper's scale head (probabilistic, ReLU FCs, dropout 0.5) the head dies in these CPU runs
(S one constant, the decoder carries the metres in r: a fixed-range decoder with another range, not S x r); with
``rel_normalize`` (r divided by its geometric mean, so S is the image's geometric-mean depth), a leaky FC stack, a
log head and no dropout S follows the room (:data:`DF_SWITCHES`; the pilot in docs/results.md, "DF, controlled").

``python -m mi_lib.experiments.df_controlled --out runs/df_controlled [--seeds 0,1,2] [--steps N] [--ship DIR]``
trains every (arm, seed) with :func:`mi_lib.train.loop.train` (resumable), scores them on the same test rooms
(world seed 0) and writes ``results.json``; ``--ship`` copies it with the command and the training logs.
"""
from __future__ import annotations

import argparse
import shlex
import shutil
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mi_lib.cli import description, parse_seeds, user_errors
from mi_lib.config.loading import resolve
from mi_lib.data.io import write_text
from mi_lib.data.loader import make_dataset
from mi_lib.config.loading import unaugmented
from mi_lib.evaluate.diagnose import input_dependence, layout_prior, sigmoid_use, spearman
from mi_lib.evaluate.metrics import evaluate_depth
from mi_lib.evaluate.protocols import protocol_for, write_json
from mi_lib.experiments.statistics import bootstrap_diff, room_means, scoring_config, seed_summary
from mi_lib.geometry import depth_to_disp
from mi_lib.train.loop import train

__all__ = ["ARMS", "DEFAULT_ARMS", "COMMON", "DF_SWITCHES", "ROOM_SCALE", "arm_config", "room_mix", "range_use",
           "score_arm", "references", "summarize", "format_summary", "run", "ship", "main"]

ROOM_SCALE = (0.8, 1.8)
#: the scale switches of the honest S x r arm (mi_lib/config/schema.py; mi_lib/checkpoints/README.md, "Does S learn")
DF_SWITCHES = ("model.recipe.rel_normalize=true", "model.recipe.scale_fc_act=leaky", "model.scale_head=log",
               "model.scale_dropout=0")
#: arm -> (preset, its own overrides): the depth side is the only difference
ARMS = {"monodepth2": ("monodepth2,tiny", ()), "df": ("df,tiny", DF_SWITCHES),
        "df_paper": ("df,tiny", ())}  # the pilot's third arm: DF with the paper's scale head
DEFAULT_ARMS = ("monodepth2", "df")
#: both arms: the CPU recipe in one stage, GT poses, the widened room mix, the world's depth range
COMMON = ("train.recipe.pose_stage_steps=0", "train.threads=1", "train.val_every=-1", "train.keep_every=0",
          "model.diagnostics.oracle_pose=true", "model.min_depth=0.1", "model.max_depth=20", "model.d_max=20",
          f"data.room_scale=[{ROOM_SCALE[0]},{ROOM_SCALE[1]}]")
CONFIG = "demo_synthetic"
METRICS = ("abs_rel", "abs_rel_metric", "abs_rel_metric_level", "sigma_span", "sigma_p05", "sigma_p95",
           "sigma_median", "saturated")


def arm_config(arm: str, seed: int, steps: int, out, train_rooms: int = 96, frames: int = 40, extra=()):
    """The Config of ``arm`` (:data:`ARMS`) for training seed ``seed``: :data:`COMMON`, the arm's overrides,
    ``steps`` optimiser steps, ``train_rooms`` rooms of ``frames`` frames, out_dir ``out/arm/seed<k>``."""
    if arm not in ARMS:
        raise ValueError(f"unknown arm {arm!r}; expected one of {', '.join(ARMS)}")
    preset, own = ARMS[arm]
    over = [*COMMON, *own, f"train.seed={int(seed)}", f"train.max_steps={int(steps)}",
            f"data.num_scenes={int(train_rooms)}", f"data.frames_per_scene={int(frames)}",
            f"train.out_dir={Path(out) / arm / f'seed{int(seed)}'}", *extra]
    return resolve(preset, CONFIG, over)


def _quantiles(x: torch.Tensor, qs=(0.05, 0.5, 0.95)) -> list:
    return [float(v) for v in torch.quantile(x.double(), torch.tensor(qs, dtype=torch.float64))]


def room_mix(test, min_depth: float = 0.1, max_depth: float = 20.0, fixed=(0.1, 20.0)) -> dict:
    """{room: {"t", "size" [Lx, Ly, Lz] m, "gt_median", "gt_p05", "gt_p95" (per image, averaged over the room's
    images), "gt_sigma_p05", "gt_sigma_p95": the sigmoid range the GT would need under Eq. 8 on ``fixed``}} of the
    synthetic dataset ``test`` (valid pixels: ``min_depth`` < GT < ``max_depth``)."""
    rows: dict = {}
    for i in range(len(test)):
        si, _ = test.locate(i)
        gt = test[i]["depth_gt"][0]  # (H, W) metres
        v = gt[(gt > min_depth) & (gt < max_depth)]
        need = depth_to_disp(v.clamp(*fixed), *fixed)  # the sigma giving the GT depth, Eq. 8
        p05, p50, p95 = _quantiles(v)
        s05, _, s95 = _quantiles(need)
        rows.setdefault(test.scene_name(si), {"si": si, "vals": []})["vals"].append([p50, p05, p95, s95 - s05, s05,
                                                                                     s95])
    out = {}
    for room, r in rows.items():
        sc = test.scene(r["si"])
        m = np.mean(r["vals"], axis=0)
        out[room] = {"t": float(sc.t), "size": [round(float(x), 3) for x in sc.size], "images": len(r["vals"]),
                     **dict(zip(("gt_median", "gt_p05", "gt_p95", "gt_sigma_span", "gt_sigma_p05", "gt_sigma_p95"),
                                map(float, m)))}
    return out


def range_use(sigma: torch.Tensor, eps: float = 0.01) -> dict:
    """One image's sigmoid output sigma (any shape, in [0, 1]) -> {"sigma_p05", "sigma_median", "sigma_p95",
    "sigma_span" (p95 - p05: the fraction of the sigmoid's range the image uses), "saturated" (share within
    ``eps`` of 0 or 1)}: :func:`mi_lib.evaluate.diagnose.sigmoid_use` plus the median."""
    u = sigmoid_use(sigma, eps)
    med = float(sigma.double().flatten().median())
    return {"sigma_p05": u["p05"], "sigma_median": med, "sigma_p95": u["p95"], "sigma_span": u["p95"] - u["p05"],
            "saturated": u["saturated"]}


@torch.no_grad()
def _images(model, test, lo: float, hi: float, batch_size: int = 8) -> list:
    """Per test image: room, GT median, S (None without a scale net), the prediction's median, :func:`range_use`
    of the scale-0 sigmoid, AbsRel median scaled (the paper's protocol) and metric (as predicted); and the
    predictions and GT, (N, H, W) metres."""
    model.eval()
    rows, preds, gts = [], [], []
    for start in range(0, len(test), batch_size):
        samples = [test[i] for i in range(start, min(len(test), start + batch_size))]
        out = model.depth_forward(torch.stack([s[("color", 0, 0)] for s in samples]))  # images (b, 3, H, W)
        S = out["scale"][:, 0].tolist() if "scale" in out else [None] * len(samples)
        for s, sig, d, sc in zip(samples, out[("disp", 0)], out[("depth", 0, 0)], S):
            gt = s["depth_gt"][0]  # (H, W)
            p = F.interpolate(d[None], gt.shape, mode="bilinear", align_corners=False)[0, 0]
            med, ratio = evaluate_depth(gt, p, lo, hi, None, True)
            metric, _ = evaluate_depth(gt, p, lo, hi, None, False)
            valid = (gt > lo) & (gt < hi)
            preds.append(p), gts.append(gt)
            rows.append({"room": s["scene"], "gt_median": float(gt[valid].median()), "S": sc, "ratio": float(ratio),
                         "pred_median": float(p[valid].median()),
                         "abs_rel": med["abs_rel"], "abs_rel_metric": metric["abs_rel"], **range_use(sig)})
    return rows, torch.stack(preds), torch.stack(gts)


def score_arm(model, test) -> dict:
    """``model`` on the test rooms: {"rooms": {room: mean of :data:`METRICS` over its images}, "images": the
    per-image rows (room, gt_median, S, metrics), "level_m" (the median of the images' median predictions) and
    "abs_rel_metric_level" (per image and room: the metric AbsRel of that one depth everywhere, the control that
    tells a better global level from depth that follows the room), "input_dependence"
    (:func:`mi_lib.evaluate.diagnose.input_dependence`), "scale": for a scale net {"spearman" S vs the image's GT
    median, "spearman_rooms" room means, "span_5_95", "span" max/min, "median_m"}}."""
    proto = protocol_for("synthetic")
    lo, hi = proto.min_depth, proto.max_depth
    rows, preds, gts = _images(model, test, lo, hi)
    level = float(np.median([r["pred_median"] for r in rows]))  # the arm's own typical depth, metres
    for r, g in zip(rows, gts):  # the control of the metric AbsRel: that one depth for every pixel of every image
        r["abs_rel_metric_level"] = evaluate_depth(g, torch.full_like(g, level), lo, hi, None, False)[0]["abs_rel"]
    rooms: dict = {}
    for r in rows:
        rooms.setdefault(r["room"], []).append(r)
    per_room = {k: {m: float(np.mean([r[m] for r in v])) for m in METRICS} for k, v in rooms.items()}
    res = {"rooms": per_room, "images": rows, "level_m": level,
           "input_dependence": input_dependence(preds, gts, lo, hi)}
    if rows[0]["S"] is not None:
        S, med = np.array([r["S"] for r in rows]), np.array([r["gt_median"] for r in rows])
        rS = [np.mean([r["S"] for r in v]) for v in rooms.values()]
        rM = [np.mean([r["gt_median"] for r in v]) for v in rooms.values()]
        res["scale"] = {"spearman": spearman(S, med), "spearman_rooms": spearman(rS, rM),
                        "span_5_95": float(np.quantile(S, 0.95) / np.quantile(S, 0.05)),
                        "span": float(S.max() / S.min()), "median_m": float(np.median(S))}
    return res


@torch.no_grad()
def references(test, prior) -> dict:
    """The references each arm has to beat, per test room: "constant" (one depth, median scaled per image),
    "layout_prior" (``prior``, the training split's mean relative depth map, median scaled) and "constant_metric"
    (no scaling: the test images' median GT median, a constant that knows the world's typical depth, "constant_m")."""
    proto = protocol_for("synthetic")
    lo, hi = proto.min_depth, proto.max_depth
    items = [test[i] for i in range(len(test))]
    c = float(np.median([float(s["depth_gt"][0][(s["depth_gt"][0] > lo) & (s["depth_gt"][0] < hi)].median())
                         for s in items]))
    rooms: dict = {}
    for s in items:
        gt = s["depth_gt"][0]  # (H, W)
        lp = prior.predict_depth(s[("color", 0, 0)][None])[0, 0]  # (H, W)
        rooms.setdefault(s["scene"], []).append([
            evaluate_depth(gt, torch.ones_like(gt), lo, hi, None, True)[0]["abs_rel"],
            evaluate_depth(gt, lp, lo, hi, None, True)[0]["abs_rel"],
            evaluate_depth(gt, torch.full_like(gt, c), lo, hi, None, False)[0]["abs_rel"]])
    return {"constant_m": c, "rooms": {r: dict(zip(("constant", "layout_prior", "constant_metric"),
                                                   map(float, np.mean(v, axis=0)))) for r, v in rooms.items()}}


def _range_shift(per_room: dict, mix: dict) -> float:
    """Spearman over rooms of the sigma median against the room's GT median: -1 when the decoder moves its output
    along the sigmoid with the room's depth (a fixed range), ~0 when the room's size does not place it."""
    rooms = sorted(set(per_room) & set(mix))
    return spearman([per_room[r]["sigma_median"] for r in rooms], [mix[r]["gt_median"] for r in rooms])


def summarize(results: dict, n_boot: int = 4000) -> dict:
    """``results`` ({"rooms": :func:`room_mix`, "runs": {arm: {seed: :func:`score_arm`}}}) -> {"arms": {arm: {metric:
    :func:`~mi_lib.experiments.statistics.seed_summary`, "range_shift": per seed (:func:`_range_shift`), "scale":
    per seed}}, "paired": {metric: df - monodepth2 as a paired bootstrap over rooms of the seed means
    (:func:`~mi_lib.experiments.statistics.bootstrap_diff`) and per seed (mean over rooms), over the seeds both
    arms have}}."""
    runs, mix = {a: v for a, v in results["runs"].items() if v}, results["rooms"]  # arms scored so far
    seeds = sorted(set.intersection(*(set(v) for v in runs.values())), key=int)
    arms: dict = {}
    for arm, by_seed in runs.items():
        per_seed = [by_seed[s]["rooms"] for s in seeds]
        arms[arm] = {m: seed_summary(per_seed, m) for m in METRICS}
        arms[arm]["range_shift"] = [_range_shift(r, mix) for r in per_seed]
        arms[arm]["input_dependence"] = [by_seed[s].get("input_dependence") for s in seeds]
        if "scale" in by_seed[seeds[0]]:
            arms[arm]["scale"] = [by_seed[s]["scale"] for s in seeds]
    paired = {}
    if {"monodepth2", "df"} <= set(runs):
        a = [runs["monodepth2"][s]["rooms"] for s in seeds]
        b = [runs["df"][s]["rooms"] for s in seeds]
        for m in METRICS:
            bd = bootstrap_diff(room_means(a, m), room_means(b, m), n_boot=n_boot) if len(mix) > 1 else {}
            d = [float(np.mean([y[r][m] - x[r][m] for r in x])) for x, y in zip(a, b)]
            paired[m] = {**bd, "per_seed": d, "mean": float(np.mean(d)),
                         "std": float(np.std(d, ddof=1)) if len(d) > 1 else 0.0}
    refs = results.get("references", {}).get("rooms", {})
    ref_means = {k: float(np.mean([v[k] for v in refs.values()])) for k in next(iter(refs.values()), {})}
    return {"seeds": seeds, "arms": arms, "paired": paired, "references": ref_means}


def _mean_text(values, fmt: str) -> str:
    """The mean of the finite ``values`` in format ``fmt``; "-" when there is none (e.g. a constant S's Spearman)."""
    v = [float(x) for x in values if x is not None and np.isfinite(x)]
    return format(float(np.mean(v)), fmt) if v else "-"


def format_summary(results: dict) -> str:
    """The room mix, the per-room sigmoid range of each arm (mean over seeds) and the arms' table, as text."""
    mix, summ = results["rooms"], results["summary"]
    runs = {a: v for a, v in results["runs"].items() if a in summ["arms"]}
    seeds = summ["seeds"]
    lines = [f"DF, controlled: {len(mix)} test rooms, seeds {', '.join(seeds)}, {results['steps']} steps per run",
             f"{'room':<10}{'GT median':>10}{'GT p05-p95 m':>15}{'GT needs (md2)':>17}"
             + "".join(f"{a + ' sigma p05-p95':>27}" for a in runs)]
    for room in sorted(mix, key=lambda r: mix[r]["gt_median"]):
        g = mix[room]
        cells = ""
        for arm, by_seed in runs.items():
            lo = np.mean([by_seed[s]["rooms"][room]["sigma_p05"] for s in seeds])
            hi = np.mean([by_seed[s]["rooms"][room]["sigma_p95"] for s in seeds])
            cells += f"{f'{lo:.3f}-{hi:.3f} ({hi - lo:.3f})':>27}"
        rng = f"{g['gt_p05']:.2f}-{g['gt_p95']:.2f}"
        need = f"{g['gt_sigma_p05']:.3f}-{g['gt_sigma_p95']:.3f}"
        lines.append(f"{room:<10}{g['gt_median']:10.2f}{rng:>15}{need:>17}{cells}")
    lines.append(f"{'arm':<12}{'AbsRel (median)':>22}{'AbsRel (metric)':>22}{'sigma span':>18}{'shift rho':>11}"
                 f"{'S rho / span':>16}{'input dep.':>12}")
    for arm, s in summ["arms"].items():
        cell = lambda m: f"{s[m]['mean']:.3f} +- {s[m]['std']:.3f}"  # noqa: E731
        sc = s.get("scale")
        scs = "-" if not sc else (f"{_mean_text([x['spearman'] for x in sc], '+.2f')} / "
                                  f"{_mean_text([x['span_5_95'] for x in sc], '.2f')}x")
        lines.append(f"{arm:<12}{cell('abs_rel'):>22}{cell('abs_rel_metric'):>22}{cell('sigma_span'):>18}"
                     f"{_mean_text(s['range_shift'], '+.2f'):>11}{scs:>16}"
                     f"{_mean_text(s['input_dependence'], '.3f'):>12}")
    ref = summ.get("references") or {}
    if ref:
        lines.append(f"references (median scaled): constant {ref['constant']:.3f}, layout prior "
                     f"{ref['layout_prior']:.3f}; metric: a constant {results['references']['constant_m']:.2f} m "
                     f"{ref['constant_metric']:.3f}")
    lines.append("metric AbsRel of each arm's own typical depth as one constant: " + ", ".join(
        f"{arm} {s['abs_rel_metric_level']['mean']:.3f}" for arm, s in summ["arms"].items()))
    for m, p in summ["paired"].items():
        if m in ("abs_rel", "abs_rel_metric", "sigma_span"):
            each = " / ".join(f"{d:+.3f}" for d in p["per_seed"])
            iv = f"[{p['lo']:+.3f}, {p['hi']:+.3f}] over {p['rooms']} rooms" if "lo" in p else ""
            lines.append(f"df - monodepth2 {m}: {p['diff'] if 'diff' in p else p['mean']:+.3f} {iv}; per seed {each}")
    return "\n".join(lines)


def run(out, seeds=(0, 1, 2), steps: int = 600, train_rooms: int = 96, frames: int = 40, test_rooms: int = 8,
        test_frames: int = 20, arms=DEFAULT_ARMS, extra=(), progress: bool = True, command: str = "",
        results_name: str = "results.json") -> dict:
    """Train (resumably) and score every (arm, seed) on the same ``test_rooms`` test rooms of world seed 0
    (``test_frames`` frames each); ``results_name`` in ``out`` is rewritten after each run (the pilot writes
    pilot.json beside the main results.json, sharing its runs). Returns the results with their "summary"
    (:func:`summarize`)."""
    out = Path(out)
    results = {"command": command, "steps": int(steps), "config": CONFIG, "common": list(COMMON),
               "arms": {a: [ARMS[a][0], list(ARMS[a][1])] for a in arms}, "extra": list(extra),
               "train_rooms": int(train_rooms), "test_rooms": int(test_rooms), "test_frames": int(test_frames),
               "runs": {a: {} for a in arms}}
    test = None
    for seed in seeds:
        for arm in arms:
            cfg = arm_config(arm, seed, steps, out, train_rooms, frames, extra)
            summary = train(cfg, resume=True, progress=progress)
            if summary.get("stopped") != "done":
                raise RuntimeError(f"run {cfg.train.out_dir} stopped early ({summary.get('stopped')}): re-run to "
                                   f"continue it")
            if test is None:
                test = make_dataset(scoring_config(cfg, test_rooms, test_frames), "test")
                results["rooms"] = room_mix(test)
                prior = layout_prior(make_dataset(unaugmented(scoring_config(cfg, test_rooms)), "train", depth=True))
                results["references"] = references(test, prior)
            results["runs"][arm][str(seed)] = score_arm(summary["model"], test)
            write_json(results, out / results_name)
    results["summary"] = summarize(results)
    write_json(results, out / results_name)
    return results


def ship(out, dest, command: str) -> list:
    """Copy ``out``'s results.json (and pilot.json when there), each run's log.csv and config.yaml (as
    logs/<arm>_seed<k>.*) and ``command`` (command.txt) into ``dest``; no weights. Returns the files written."""
    out, dest = Path(out), Path(dest)
    (dest / "logs").mkdir(parents=True, exist_ok=True)
    written = []
    for name in ("results.json", "pilot.json"):
        if (out / name).is_file():
            shutil.copyfile(out / name, dest / name)
            written.append(dest / name)
    for run_dir in sorted(out.glob("*/seed*")):
        for name in ("log.csv", "config.yaml"):
            if (run_dir / name).is_file():
                target = dest / "logs" / f"{run_dir.parent.name}_{run_dir.name}.{name.split('.')[-1]}"
                shutil.copyfile(run_dir / name, target)
                written.append(target)
    if (out / "run.log").is_file():
        shutil.copyfile(out / "run.log", dest / "logs" / "run.log")
        written.append(dest / "logs" / "run.log")
    write_text(dest / "command.txt", command + "\n")
    return written + [dest / "command.txt"]


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.df_controlled", description=description(__doc__))
    p.add_argument("--out", default="runs/df_controlled", help="the runs' folder (resumable)")
    p.add_argument("--seeds", default="0,1,2", help="training seeds, comma-separated")
    p.add_argument("--steps", type=int, default=600, help="optimiser steps per (arm, seed)")
    p.add_argument("--train-rooms", type=int, default=96)
    p.add_argument("--frames", type=int, default=40, help="frames per training room")
    p.add_argument("--test-rooms", type=int, default=8)
    p.add_argument("--test-frames", type=int, default=20)
    p.add_argument("--arms", default=",".join(DEFAULT_ARMS), help=f"comma-separated, of {', '.join(ARMS)}")
    p.add_argument("--results", default="results.json", help="the results file's name in --out (the pilot: pilot.json)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="overrides applied to both arms")
    p.add_argument("--ship", default=None, help="also copy results.json, command.txt and the logs here")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    a = p.parse_args(argv)
    if a.steps < 1 or a.train_rooms < 1 or a.test_rooms < 2 or a.frames < 4 or a.test_frames < 4:
        raise ValueError("--steps and --train-rooms must be >= 1, --test-rooms >= 2, --frames and --test-frames >= 4")
    command = "python -m mi_lib.experiments.df_controlled " + " ".join(shlex.quote(x) for x in
                                                                        (sys.argv[1:] if argv is None else argv))
    arms = [x for x in a.arms.split(",") if x]
    bad = [x for x in arms if x not in ARMS]
    if bad or not arms:
        raise ValueError(f"--arms must name arms of {', '.join(ARMS)}; got {a.arms!r}")
    if Path(a.results).name != a.results or not a.results.endswith(".json"):
        raise ValueError(f"--results must be a file name ending in .json; got {a.results!r}")
    res = run(a.out, parse_seeds(a.seeds), a.steps, a.train_rooms, a.frames, a.test_rooms, a.test_frames,
              arms=arms, extra=a.set, progress=not a.quiet, command=command, results_name=a.results)
    print(format_summary(res))
    if a.ship:
        ship(a.out, a.ship, command)
        print(f"shipped into {a.ship}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

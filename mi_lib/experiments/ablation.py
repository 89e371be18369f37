"""The ablations: Tables 2 and 3 (monodepth2 / df / rp / full) and Table 1 (the scale-network designs, all with
residual pose), each row trained on the same budget and data and evaluated alike.

``python -m mi_lib.experiments.ablation --out runs/ablation [--steps N] [--table 3|2|1] [--config NAME] [--set KEY=VALUE ...]``
trains each row's preset with ``mi_lib.train`` (resumable: re-running continues unfinished rows; with the config's
``train.recipe.pose_stage_steps`` each row is the two-stage recipe), evaluates on the config's test split and prints a
table shaped like the paper's, with the budget stated and the paper's rows beside. ``--shipped`` evaluates the
shipped checkpoints (Tables 2-3 rows) instead of training. ``--seeds ... --ship DIR`` also copies the seeds' scores
and training logs into DIR (how mi_lib/checkpoints/seeds/<world>/ was made); ``--seeds ... --diagnose`` adds the
diagnosis table of issue 34 (layout prior, input dependence, metric AbsRel, rotation against the initial pose and the
identity, S; t intervals over seeds, every seed on the same rooms).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mi_lib.checkpoint import load_model, shipped_checkpoint
from mi_lib.cli import description, user_errors
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.diagnose import diagnose
from mi_lib.evaluate.protocols import evaluate_poses, synthetic_pose_sequences, write_json
from mi_lib.train.loop import train
from mi_lib.evaluate.diagnose import config_layout_prior
from mi_lib.data.io import atomic_path
from mi_lib.data.registry import PAPER_TABLES
from mi_lib.experiments.statistics import format_seed_table, per_room, scoring_config, seed_interval
from mi_lib.train.log import train_log_series

__all__ = ["ABLATION_ROWS", "TABLE1_LABELS", "DIAG_FIELDS", "run_ablation", "seed_models", "run_seeds",
           "diagnose_seeds", "format_diagnosis_table", "evaluate_rows", "format_ablation", "paper_block", "shipped_name", "seed_run_dir", "pose_stage_shares", "ship_seeds", "main"]

# (preset, depth factorization, residual pose blocks) as the paper's Table 3
ABLATION_ROWS = (("monodepth2", False, 0), ("df", True, 0), ("rp", False, 1), ("full", True, 1))
#: Table 1's rows (EuRoC V2_01, every row with DF and one residual pose block): preset -> the paper's row name
TABLE1_LABELS = {"scalecnn": "I. ScaleCNN +att +prob", "scalenet": "II. ScaleNet +att +prob",
                 "regressor_plain": "III. ScaleRegressor", "regressor_attn": "III. ScaleRegressor +att",
                 "full": "III. ScaleRegressor +att +prob"}
#: the paper's table printed beside each ablation: (PAPER_TABLES key, caption)
_PAPER = {1: ("euroc_scale_ablation", "paper (EuRoC V2_01, Table 1)"), 2: ("euroc", "paper (EuRoC V2_01, Table 2)"),
          3: ("nyu_ablation", "paper (NYUv2, Table 3)")}


def evaluate_rows(models: dict, cfg, eval_samples: int = 64, progress: bool = False) -> dict:
    """{preset: model} -> {preset: mean errors} on the test split, plus the two references a row must beat,
    "layout_prior" (the training split's mean relative depth map, one map for every image) and "constant_depth".
    Each model's row also holds ``input_dependence``, ``abs_rel_metric`` (AbsRel of the depth as predicted, no
    median scaling) and, where the split has GT poses, ``rot_err_deg`` and ``identity_rot_deg`` (the GT motion: the
    error of predicting none), from :func:`mi_lib.evaluate.diagnose.diagnose`."""
    prior = config_layout_prior(cfg)
    rows, rep = {}, None
    for name, model in models.items():
        rep = diagnose(model, cfg, "test", eval_samples, progress, prior=prior)
        rows[name] = {**rep["errors"], "input_dependence": rep["input_dependence"],
                      "abs_rel_metric": rep["abs_rel_metric"]}
        if "pose" in rep:
            rows[name].update(rot_err_deg=rep["pose"]["rot_err_deg"], identity_rot_deg=rep["pose"]["gt_rot_deg"])
    rows["layout_prior"] = rep["errors_layout_prior"]  # the same for every model (they depend only on the GT)
    rows["constant_depth"] = rep["errors_constant"]
    return rows


def format_ablation(rows: dict, budget: str, table: int = 3, data: str = "synthetic") -> str:
    """Rows {preset: errors} as the paper's table: DF / RP columns (Tables 2-3) or the design's name (Table 1)."""
    flags = {p: (df, k) for p, df, k in ABLATION_ROWS}
    w = 32 if table == 1 else 16  # Table 1's design names are long
    world = "the synthetic world" if data == "synthetic" else data
    diag = any("input_dependence" in m for m in rows.values())  # rows of evaluate_rows: two diagnostic columns
    lines = [f"{'Table 1 (scale networks): ' if table == 1 else ''}Ablation on {world} ({budget})",
             f"{'Model':<{w}}{'DF':>4}{'RP':>4} {'AbsRel':>8}{'SqRel':>8}{'RMS':>8}{'d1':>8}{'d2':>8}{'d3':>8}"
             + (f"{'dep.':>7}{'rot/id':>8}{'metric':>8}" if diag else "")]
    for name, m in rows.items():
        df, k = flags.get(name, (None, None))
        if table == 1 and name in TABLE1_LABELS:
            name, df, k = TABLE1_LABELS[name], True, 1
        mark = lambda b: "-" if b is None else ("x" if b else "")  # noqa: E731
        line = (f"{name:<{w}}{mark(df):>4}{'' if k is None else k:>4} {m['abs_rel']:8.3f}{m['sq_rel']:8.3f}"
                f"{m['rmse']:8.3f}{m['a1']:8.3f}{m['a2']:8.3f}{m['a3']:8.3f}")
        if diag:
            dep = f"{m['input_dependence']:7.2f}" if "input_dependence" in m else f"{'-':>7}"
            rot = f"{m['rot_err_deg'] / m['identity_rot_deg']:8.2f}" if "rot_err_deg" in m else f"{'-':>8}"
            metric = f"{m['abs_rel_metric']:8.3f}" if "abs_rel_metric" in m else f"{'-':>8}"
            line += dep + rot + metric
        lines.append(line)
    if diag:
        lines.append("dep.: input dependence (0: one map for every image, 1: as varied as the GT); rot/id: rotation "
                     "error over the identity pose's (above 1: worse than predicting no motion); metric: AbsRel of the "
                     "depth as predicted, without median scaling")
    return "\n".join(lines)


def paper_block(table: int) -> str:
    """The paper's rows of that table (:data:`mi_lib.data.registry.PAPER_TABLES`), in the same columns."""
    key, caption = _PAPER[table]
    cols = ("abs_rel", "rmse", "a1", "a2", "a3")
    lines = [caption, f"{'':<32}{'':>8} {'AbsRel':>8}{'':>8}{'RMS':>8}{'d1':>8}{'d2':>8}{'d3':>8}"]
    for name, m in PAPER_TABLES[key].items():
        v = [f"{m[c]:8.3f}" if c in m else f"{'-':>8}" for c in cols]
        lines.append(f"{name:<32}{'':>8} {v[0]}{'':>8}{v[1]}{v[2]}{v[3]}{v[4]}")
    return "\n".join(lines)


def table_presets(table: int) -> list:
    """The presets of Table 1 (scale networks) or of Tables 2-3 (DF x RP), in the paper's row order."""
    if table not in _PAPER:
        raise ValueError(f"--table must be 1, 2 or 3; got {table}")
    return list(TABLE1_LABELS) if table == 1 else [p for p, _, _ in ABLATION_ROWS]


def run_ablation(out_dir="runs/ablation", steps: int = 0, width_preset: str = "tiny", config: str = "demo_synthetic",
                 presets=None, eval_samples: int = 64, progress: bool = True, table: int = 3, overrides=()) -> dict:
    """Train (resumably) and evaluate the rows of ``table``; ``steps`` 0 = the config's own budget
    (``train.max_steps``); ``overrides``: "key=value" strings applied to every row (e.g. a smaller world)."""
    out = Path(out_dir)
    models, cfg = {}, None
    for preset in table_presets(table):
        if presets and preset not in presets:
            continue
        over = [*overrides, f"train.out_dir={out / preset}", *([f"train.max_steps={steps}"] if steps else [])]
        cfg = resolve(f"{preset},{width_preset}" if width_preset else preset, config, over)
        models[preset] = train(cfg, resume=True, progress=progress)["model"].eval()
    rows = evaluate_rows(models, cfg, eval_samples, progress)
    write_json(rows, out / "ablation.json")
    return rows


def shipped_name(token: str, preset: str) -> str:
    """The shipped checkpoint of seed token "shipped" (``preset``) or "shipped:<world>" (``<world>_<preset>``)."""
    return f"{token.split(':', 1)[1]}_{preset}" if ":" in token else preset


def seed_models(token: str, out_dir, steps: int = 0, width_preset: str = "tiny", config: str = "demo_synthetic",
                overrides=(), progress: bool = True) -> tuple:
    """The four Tables 2-3 rows of one seed: ``token`` "shipped" (the shipped checkpoints,
    mi_lib/checkpoints/<preset>), "shipped:<world>" (mi_lib/checkpoints/<world>_<preset>, e.g. "shipped:handheld")
    or an integer k, trained resumably in ``out_dir``/<preset> (k = 0, the layout of :func:`run_ablation`) or
    ``out_dir``/seed<k>/<preset> with ``train.seed=k``. Returns ({preset: model}, the last config)."""
    models, cfg = {}, None
    for preset, _, _ in ABLATION_ROWS:
        if token.startswith("shipped"):
            models[preset], cfg = load_model(shipped_checkpoint(shipped_name(token, preset)))
            continue
        k = int(token)
        d = seed_run_dir(out_dir, preset, k)
        over = [*overrides, f"train.out_dir={d}", f"train.seed={k}", *([f"train.max_steps={steps}"] if steps else [])]
        cfg = resolve(f"{preset},{width_preset}" if width_preset else preset, config, over)
        models[preset] = train(cfg, resume=True, progress=progress)["model"].eval()
    return models, cfg


def run_seeds(seeds, out_dir="runs/ablation", eval_rooms: int = 32, eval_frames: int = 10, pose_rooms: int = 4,
              pose_frames: int = 12, diagnose_rooms: int = 0, **kw) -> tuple[dict, dict]:
    """Every row for every seed token (:func:`seed_models`), each scored per room on the same ``eval_rooms`` test
    rooms (:func:`mi_lib.experiments.statistics.scoring_config`) and as odometry on the same ``pose_rooms`` test sequences
    of ``pose_frames`` frames (:func:`mi_lib.evaluate.protocols.evaluate_poses`: ATE, RPE m, RPE deg per frame). Returns
    ({preset: [{room: errors} per seed]} plus "constant_depth": [{room: errors}] (the reference, once),
    {preset: [pose errors per seed]}), both written to ``out_dir``/ablation_seeds.json ("per_room", "pose") with
    the seed tokens. ``diagnose_rooms`` > 0: the same models also diagnosed (:func:`diagnose_seeds`), written to
    ``out_dir``/ablation_diagnosis.json."""
    stats: dict = {p: [] for p, _, _ in ABLATION_ROWS}
    pose: dict = {p: [] for p, _, _ in ABLATION_ROWS}
    loaded = {}
    for token in seeds:
        models, cfg = loaded[token] = seed_models(token, out_dir, **kw)
        test = make_dataset(scoring_config(cfg, eval_rooms, eval_frames), "test")
        seqs = synthetic_pose_sequences(scoring_config(cfg, pose_rooms), num_scenes=pose_rooms, frames=pose_frames)
        for preset, model in models.items():
            rooms, const = per_room(model, test)
            stats[preset].append(rooms)
            pose[preset].append(evaluate_poses(model, seqs))
        stats["constant_depth"] = [const]  # the same for every model and seed: it depends on the GT only
    write_json({"seeds": list(seeds), "eval_rooms": eval_rooms, "eval_frames": eval_frames, "per_room": stats,
                "pose_rooms": pose_rooms, "pose_frames": pose_frames, "pose": pose},
               Path(out_dir) / "ablation_seeds.json")
    if diagnose_rooms:
        diagnose_seeds(loaded, out_dir, diagnose_rooms)
    return stats, pose


#: the figures of :func:`diagnose_seeds` kept per row and seed: (name, path into the diagnose report)
DIAG_FIELDS = (("abs_rel", ("abs_rel",)), ("over_prior", ("abs_rel_over_layout_prior",)),
               ("abs_rel_metric", ("abs_rel_metric",)), ("abs_rel_global", ("abs_rel_global",)),
               ("input_dependence", ("input_dependence",)), ("rot_err_deg", ("pose", "rot_err_deg")),
               ("rot_init_deg", ("pose_initial", "rot_err_deg")), ("identity_rot_deg", ("pose", "gt_rot_deg")),
               ("trans_cos", ("pose", "trans_cos")), ("s_spearman", ("scale", "spearman")),
               ("s_span", ("scale", "span_5_95")), ("loss_over_gt", ("model_loss_over_gt",)))


def _pick(rep: dict, path) -> float | None:
    for key in path:
        if not isinstance(rep, dict) or key not in rep:
            return None
        rep = rep[key]
    return None if rep is None else float(rep)


def diagnose_seeds(loaded: dict, out_dir="runs/ablation", eval_rooms: int = 4, eval_samples: int = 0) -> dict:
    """Every Tables 2-3 row of every seed, each diagnosed (:func:`mi_lib.evaluate.diagnose.diagnose`) on the same
    test split: ``eval_rooms`` rooms of world seed 0 (:func:`mi_lib.experiments.statistics.scoring_config`),
    against one layout prior (world 0's training rooms). ``loaded``: {seed token: (:func:`seed_models`' models, its
    config)}, as :func:`run_seeds` loads them. Returns {"seeds", "rows": {preset: {field: [value per seed]}} (fields
    :data:`DIAG_FIELDS`; None where a row has no such figure), "layout_prior", "constant": AbsRel of the two
    references, "images", "eval_rooms"}, also written to ``out_dir``/ablation_diagnosis.json."""
    rows: dict = {p: {f: [] for f, _ in DIAG_FIELDS} for p, _, _ in ABLATION_ROWS}
    prior = ref = None
    for models, cfg in loaded.values():
        cfg = scoring_config(cfg, eval_rooms)
        prior = prior or config_layout_prior(cfg)
        for preset, model in models.items():
            ref = diagnose(model, cfg, "test", eval_samples, False, prior=prior)
            for f, path in DIAG_FIELDS:
                rows[preset][f].append(_pick(ref, path))
    out = {"seeds": list(loaded), "rows": rows, "layout_prior": ref["abs_rel_layout_prior"],
           "constant": ref["abs_rel_constant"], "images": ref["n"], "eval_rooms": eval_rooms}
    write_json(out, Path(out_dir) / "ablation_diagnosis.json")
    return out


def format_diagnosis_table(diag: dict, reference: str = "monodepth2") -> str:
    """:func:`diagnose_seeds`' result as a table: per row the mean over seeds of each figure, AbsRel over the
    layout prior with its t interval over seeds (95 %), the paired difference to ``reference`` (same seed, same
    rooms) with its t interval, the lowest input dependence over seeds (a collapsed seed reads ~0), and the
    rotation error over the initial pose's and over the identity's (the GT motion)."""
    # a figure missing in a seed (None), or undefined there (NaN: the Spearman of a constant S), shows as "-"
    m = lambda v: None if not v or any(x is None or x != x for x in v) else float(np.mean(v))  # noqa: E731
    f = lambda x, fmt="{:.3f}": "-" if x is None else fmt.format(x)  # noqa: E731
    n = len(diag["seeds"])
    lines = [f"Rows over seeds {', '.join(map(str, diag['seeds']))}, each diagnosed on the same {diag['images']} test "
             f"images ({diag['eval_rooms']} unseen rooms of world 0): layout prior AbsRel {diag['layout_prior']:.3f}, "
             f"constant {diag['constant']:.3f}",
             f"{'Model':<12}{'AbsRel':>8}{'/prior':>8}  {'95% (seeds)':<14}{'vs ' + reference:>10}  {'95% (seeds)':<16}"
             f"{'metric':>8}{'dep.min':>8}{'rot':>7}{'/init':>7}{'/id':>7}{'S rho':>7}{'S span':>8}"]
    ref = diag["rows"].get(reference)
    for name, r in diag["rows"].items():
        ci = seed_interval(r["over_prior"]) if n > 1 else None
        ci_s = f"[{ci['lo']:.2f}, {ci['hi']:.2f}]" if ci else "-"
        pair = ""
        if ref is not None and name != reference:
            d = seed_interval([b - a for a, b in zip(ref["abs_rel"], r["abs_rel"])])
            pair = f"{d['mean']:+10.3f}  [{d['lo']:+.3f}, {d['hi']:+.3f}]" if n > 1 else f"{d['mean']:+10.3f}"
        rot, init, ident = m(r["rot_err_deg"]), m(r["rot_init_deg"]), m(r["identity_rot_deg"])
        deps = [x for x in r["input_dependence"] if x is not None]
        lines.append(f"{name:<12}{f(m(r['abs_rel'])):>8}{f(m(r['over_prior']), '{:.2f}'):>8}  "
                     f"{ci_s:<14}"
                     f"{pair:<28}{f(m(r['abs_rel_metric'])):>8}{f(min(deps) if deps else None, '{:.2f}'):>8}"
                     f"{f(rot, '{:.2f}'):>7}{f(rot / init if rot and init else None, '{:.2f}'):>7}"
                     f"{f(rot / ident if rot and ident else None, '{:.2f}'):>7}{f(m(r['s_spearman']), '{:.2f}'):>7}"
                     f"{f(m(r['s_span']), '{:.2f}x'):>8}".rstrip())
    lines.append("/prior: AbsRel (median scaled) over the layout prior's (below 1 beats the average room); vs "
                 f"{reference}: paired difference (negative: better); metric: AbsRel without median scaling; "
                 "dep.min: the lowest input dependence over seeds (0: one map for every image); rot: rotation "
                 "error (deg), over the initial pose's and the identity's (the GT motion); S rho / span: the "
                 "scale's Spearman with the GT median depth and its 5-95 % span")
    return "\n".join(lines)


def seed_run_dir(out_dir, preset: str, k: int) -> Path:
    """Where :func:`seed_models` trains seed ``k`` of ``preset``: ``out_dir``/<preset> (k = 0) or
    ``out_dir``/seed<k>/<preset>."""
    return Path(out_dir) / (preset if k == 0 else f"seed{k}/{preset}")


def pose_stage_shares(out_dir, seeds, last: int = 10) -> dict:
    """{preset: [final pose-stage auto-mask share per seed]}: the mean ``automask_frac`` of the last ``last`` logged
    train rows (250 steps) of each seed's pose stage (``stage1/log.csv``; a "shipped" token: ``log_stage1.csv``
    beside that checkpoint), None where a seed has no such log. Near 0.5: the pose trap (no motion learned);
    with the motion learned it falls (0.15-0.25 on the walkthrough world)."""
    out = {}
    for preset, _, _ in ABLATION_ROWS:
        out[preset] = []
        for token in seeds:
            log = (shipped_checkpoint(shipped_name(token, preset)).parent / "log_stage1.csv"
                   if token.startswith("shipped") else seed_run_dir(out_dir, preset, int(token)) / "stage1" / "log.csv")
            try:
                out[preset].append(float(train_log_series(log)["automask_frac"][-last:].mean()))
            except (OSError, ValueError):  # no pose stage (a one-stage recipe) or no auto-mask column
                out[preset].append(None)
    return out


def ship_seeds(out_dir, seeds, dst, command: str) -> Path:
    """Copy ``out_dir``/ablation_seeds.json and, for every integer seed k of ``seeds``, each row's training logs
    (``log.csv``, ``config.yaml``, the pose stage's ``stage1/log.csv`` as ``log_stage1.csv`` where the run has one,
    ``provenance.json`` where present) and, when written, ``ablation_diagnosis.json`` into
    ``dst``/seed<k>/<preset>/, plus ``dst``/command.txt = ``command``; no weights (the scores are in the JSON).
    "shipped" tokens are skipped: their logs lie beside the shipped checkpoints. Every file is written atomically.
    Returns ``dst``. Raises FileNotFoundError naming the first missing file."""
    import shutil
    files = [(Path(out_dir) / "ablation_seeds.json", Path(dst) / "ablation_seeds.json")]
    if (Path(out_dir) / "ablation_diagnosis.json").is_file():  # written by --diagnose
        files.append((Path(out_dir) / "ablation_diagnosis.json", Path(dst) / "ablation_diagnosis.json"))
    for token in seeds:
        if not token.isdigit():
            continue
        for preset, _, _ in ABLATION_ROWS:
            run, to = seed_run_dir(out_dir, preset, int(token)), Path(dst) / f"seed{token}" / preset
            files += [(run / "log.csv", to / "log.csv"), (run / "config.yaml", to / "config.yaml")]
            if (run / "stage1").is_dir():  # the two-stage recipe's pose stage (a one-stage run has none)
                files.append((run / "stage1" / "log.csv", to / "log_stage1.csv"))
            if (run / "provenance.json").is_file():  # the code's commit the run read (mi_lib/train/run_files.py)
                files.append((run / "provenance.json", to / "provenance.json"))
    missing = [str(src) for src, _ in files if not src.is_file()]
    if missing:
        raise FileNotFoundError(f"--ship: {missing[0]} is missing (train that seed first)"
                                + (f"; {len(missing) - 1} more" if len(missing) > 1 else ""))
    for src, to in files:
        with atomic_path(to) as tmp:
            shutil.copyfile(src, tmp)
    with atomic_path(Path(dst) / "command.txt") as tmp:
        Path(tmp).write_text(command + "\n")
    return Path(dst)


def _seeds_main(a: argparse.Namespace, argv_used) -> int:
    """``--seeds``: train (resumably) and score every seed, print the seed table, every seed's rotation error and
    pose-stage auto-mask share; with ``--ship``, copy the scores and logs (the command line ``argv_used`` beside)."""
    seeds = [s for s in a.seeds.split(",") if s]
    bad = [s for s in seeds if not (s == "shipped" or s.startswith("shipped:") or s.isdigit())]
    if bad:
        raise ValueError(f"--seeds takes non-negative integers, 'shipped' or 'shipped:<world>'; got {', '.join(bad)}")
    stats, pose = run_seeds(seeds, a.out, a.eval_rooms, a.eval_frames, diagnose_rooms=a.diagnose_rooms if a.diagnose
                            else 0, steps=a.steps, width_preset=a.width, config=a.config, overrides=a.set)
    if a.diagnose:
        print(format_diagnosis_table(json.loads((Path(a.out) / "ablation_diagnosis.json").read_text())))
    print(f"Ablation over seeds {', '.join(seeds)}: each seed scored on the same {a.eval_rooms} test rooms")
    print(format_seed_table(stats, seeds=seeds))
    print("Rotation error (RPE, deg per frame) on the same 4 test sequences, per seed (mi_lib.evaluate):")
    for preset, vals in pose.items():
        print(f"{preset:<16}" + " / ".join(f"{v['rpe_deg']:.3f}" for v in vals))
    shares = pose_stage_shares(a.out, seeds)
    if any(v is not None for vals in shares.values() for v in vals):
        print("Pose stage's final auto-mask share (last 250 steps), per seed (near 0.5: the pose trap):")
        for preset, vals in shares.items():
            print(f"{preset:<16}" + " / ".join("-" if v is None else f"{v:.2f}" for v in vals))
    if a.ship:
        print(f"shipped to {ship_seeds(a.out, seeds, a.ship, 'python -m mi_lib.experiments.ablation ' + ' '.join(argv_used))}")
    return 0


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.ablation", description=description(__doc__))
    p.add_argument("--out", default="runs/ablation")
    p.add_argument("--steps", type=int, default=0,
                   help="optimiser steps per preset, the shared budget (default: the config's train.max_steps)")
    p.add_argument("--config", default="demo_synthetic")
    p.add_argument("--presets", default="", help="comma list (default: all four rows)")
    p.add_argument("--shipped", action="store_true", help="evaluate the shipped checkpoints, no training")
    p.add_argument("--eval-samples", type=int, default=64)
    p.add_argument("--table", type=int, default=3, choices=(1, 2, 3),
                   help="3 / 2: DF x RP rows (Tables 3, 2); 1: the scale-network designs (Table 1)")
    p.add_argument("--width", default="tiny", help="width preset added to each row ('tiny'; '' for the paper's 64)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides for every row")
    p.add_argument("--seeds", default="", help="comma list of training seeds ('shipped' = the shipped checkpoints, "
                   "'shipped:handheld' those of mi_lib/checkpoints/handheld_<row>/): "
                   "mean +- std over seeds and 95%% bootstrap intervals over test rooms (mi_lib.experiments.statistics)")
    p.add_argument("--eval-rooms", type=int, default=32, help="with --seeds: test rooms scored (world seed 0)")
    p.add_argument("--eval-frames", type=int, default=10, help="with --seeds: frames rendered per test room")
    p.add_argument("--ship", default="", metavar="DIR", help="with --seeds: copy the scores (ablation_seeds.json) "
                   "and each trained seed's logs into DIR (e.g. mi_lib/checkpoints/seeds/walkthrough)")
    p.add_argument("--diagnose", action="store_true", help="with --seeds: also the diagnosis table (layout prior, "
                   "input dependence, metric AbsRel, rotation vs the initial pose and the identity, S; t intervals "
                   "over seeds), written to OUT/ablation_diagnosis.json")
    p.add_argument("--diagnose-rooms", type=int, default=4, help="with --diagnose: test rooms of world 0 diagnosed")
    a = p.parse_args(argv)
    if a.diagnose and not a.seeds:
        raise ValueError("--diagnose reports over seeds: give --seeds too")
    unknown = [s for s in a.presets.split(",") if s and s not in table_presets(a.table)]
    if unknown:
        raise ValueError(f"--presets {','.join(unknown)}: not a row of Table {a.table} (its rows: "
                         f"{', '.join(table_presets(a.table))})")
    if a.seeds:
        return _seeds_main(a, sys.argv[1:] if argv is None else argv)
    if a.ship:
        raise ValueError("--ship copies the scores of --seeds: give --seeds too")
    if a.shipped and a.table == 1:
        raise ValueError("no shipped checkpoints for Table 1's rows: train them (drop --shipped)")
    if a.shipped:
        models = {}
        for preset, _, _ in ABLATION_ROWS:
            models[preset], cfg = load_model(shipped_checkpoint(preset))
        rows = evaluate_rows(models, cfg, a.eval_samples, True)
        budget = "shipped checkpoints, see mi_lib/checkpoints/README.md"
    else:
        rows = run_ablation(a.out, a.steps, a.width, config=a.config, table=a.table, overrides=a.set,
                            presets=[s for s in a.presets.split(",") if s] or None, eval_samples=a.eval_samples)
        tc = resolve(None, a.config).train
        stage1 = f"{tc.recipe.pose_stage_steps} pose-stage + " if tc.recipe.pose_stage_steps else ""
        budget = f"{stage1}{a.steps or tc.max_steps} steps per preset, config {a.config}"
    print(format_ablation(rows, budget, a.table, cfg.data.name if a.shipped else resolve(None, a.config).data.name))
    print()
    print(paper_block(a.table))
    return 0


if __name__ == "__main__":
    sys.exit(main())

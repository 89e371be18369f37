"""The ablation (Tables 2 and 3): monodepth2 / df / rp / full trained on the same budget and data, evaluated alike.

``python -m mi_lib.ablation --out runs/ablation [--steps N]`` trains each preset with ``mi_lib.train`` (resumable:
re-running continues unfinished rows; with the config's ``train.pose_stage_steps`` each row is the two-stage
recipe), evaluates on the synthetic test split and prints a table shaped like the paper's, with the budget stated.
``--shipped`` evaluates the shipped checkpoints instead of training.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .checkpoint import CheckpointError, load_model, shipped_checkpoint
from .config import resolve
from .data.loader import make_dataset
from .evaluate import evaluate_depth_model, protocol_for, write_json
from .train import train

__all__ = ["ABLATION_ROWS", "run_ablation", "evaluate_rows", "format_ablation", "main"]

# (preset, depth factorization, residual pose blocks) as the paper's Table 3
ABLATION_ROWS = (("monodepth2", False, 0), ("df", True, 0), ("rp", False, 1), ("full", True, 1))


def evaluate_rows(models: dict, cfg, eval_samples: int = 64, progress: bool = False) -> dict:
    """{preset: model} -> {preset: mean errors} on the synthetic test split, plus "constant_depth"."""
    test = make_dataset(cfg, "test")
    rows, const = {}, None
    for name, model in models.items():
        res = evaluate_depth_model(model, test, protocol_for(cfg.data.name), max_samples=eval_samples,
                                   progress=progress)
        rows[name] = res["model"]
        const = res["constant_depth"]  # the same for every model (it depends only on the GT)
    rows["constant_depth"] = const
    return rows


def format_ablation(rows: dict, budget: str) -> str:
    flags = {p: (df, k) for p, df, k in ABLATION_ROWS}
    lines = [f"Ablation on the synthetic world ({budget})",
             f"{'Model':<16}{'DF':>4}{'RP':>4} {'AbsRel':>8}{'SqRel':>8}{'RMS':>8}{'d1':>8}{'d2':>8}{'d3':>8}"]
    for name, m in rows.items():
        df, k = flags.get(name, (None, None))
        mark = lambda b: "-" if b is None else ("x" if b else "")
        lines.append(f"{name:<16}{mark(df):>4}{'' if k is None else k:>4} {m['abs_rel']:8.3f}{m['sq_rel']:8.3f}"
                     f"{m['rmse']:8.3f}{m['a1']:8.3f}{m['a2']:8.3f}{m['a3']:8.3f}")
    return "\n".join(lines)


def run_ablation(out_dir="runs/ablation", steps: int = 0, width_preset: str = "tiny", config: str = "demo_synthetic",
                 presets=None, eval_samples: int = 64, progress: bool = True) -> dict:
    """Train (resumably) and evaluate the rows; ``steps`` 0 = the config's own budget (``train.max_steps``)."""
    out = Path(out_dir)
    models, cfg = {}, None
    for preset, _, _ in ABLATION_ROWS:
        if presets and preset not in presets:
            continue
        over = {"train.out_dir": str(out / preset), **({"train.max_steps": steps} if steps else {})}
        cfg = resolve(f"{preset},{width_preset}", config, over)
        models[preset] = train(cfg, resume=True, progress=progress)["model"].eval()
    rows = evaluate_rows(models, cfg, eval_samples, progress)
    write_json(rows, out / "ablation.json")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.ablation", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/ablation")
    p.add_argument("--steps", type=int, default=0,
                   help="optimiser steps per preset, the shared budget (default: the config's train.max_steps)")
    p.add_argument("--config", default="demo_synthetic")
    p.add_argument("--presets", default="", help="comma list (default: all four rows)")
    p.add_argument("--shipped", action="store_true", help="evaluate the shipped checkpoints, no training")
    p.add_argument("--eval-samples", type=int, default=64)
    a = p.parse_args(argv)
    try:
        if a.shipped:
            models = {}
            for preset, _, _ in ABLATION_ROWS:
                models[preset], cfg = load_model(shipped_checkpoint(preset))
            rows = evaluate_rows(models, cfg, a.eval_samples, True)
            budget = "shipped checkpoints, see mi_lib/checkpoints/README.md"
        else:
            rows = run_ablation(a.out, a.steps, config=a.config,
                                presets=[s for s in a.presets.split(",") if s] or None, eval_samples=a.eval_samples)
            tc = resolve(None, a.config).train
            stage1 = f"{tc.pose_stage_steps} pose-stage + " if tc.pose_stage_steps else ""
            budget = f"{stage1}{a.steps or tc.max_steps} steps per preset, config {a.config}"
    except (ValueError, FileNotFoundError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(format_ablation(rows, budget))
    return 0


if __name__ == "__main__":
    sys.exit(main())

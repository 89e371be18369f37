"""``make demo``, the main job: train MonoIndoor (full, tiny width) on the synthetic world, evaluate on the
synthetic test split next to a constant-depth reference (median scaled), write figures and runs/demo/metrics.json.

By default the run starts from the shipped ``full`` checkpoint (trained by ``mi_lib.train`` with the same config
for longer, see mi_lib/checkpoints/README.md) and continues training for the demo budget, because self-supervised
training from scratch needs more than ten CPU minutes. ``--from-scratch`` trains from random weights instead.

``python -m mi_lib.demo [--minutes 6] [--from-scratch] [--out runs/demo]``
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import torch

from .checkpoint import CheckpointError, shipped_checkpoint
from .config import resolve
from .data.loader import make_dataset
from .evaluate import evaluate_depth_model, format_table, protocol_for, write_json
from .train import train

__all__ = ["run_demo", "main", "DEMO_CONFIG"]

DEMO_CONFIG = "demo_synthetic"  # mi_lib/configs/demo_synthetic.yaml (the same recipe the shipped checkpoints use)


def run_demo(out_dir="runs/demo", minutes: float = 6.0, from_scratch: bool = False, preset: str = "full,tiny",
             eval_samples: int = 0, progress: bool = True) -> dict:
    out = Path(out_dir)
    over = {"train.out_dir": str(out / "train"), "train.max_minutes": minutes, "train.max_steps": 0,
            "train.pose_stage_steps": 0}  # one stage: the budget is the demo's minutes
    init = None
    over["train.threads"] = 0  # the demo has the machine to itself: all cores (the recipe's runs share it)
    if not from_scratch:
        init = shipped_checkpoint(preset.split(",")[0])
        base = resolve(preset, DEMO_CONFIG).train
        over["train.init_from"] = str(init)
        over["train.lr"] = base.lr * base.lr_decay ** len(base.lr_decay_epochs)  # continue at the final rate
        over["train.lr_decay_epochs"] = []
    cfg = resolve(preset, DEMO_CONFIG, over)
    if (out / "train").exists():
        shutil.rmtree(out / "train")  # the demo is a fresh run each time
    print(f"demo: preset {preset}, {cfg.data.height}x{cfg.data.width}, {minutes:g} min budget, "
          f"{'from scratch' if from_scratch else f'starting from {init}'}")
    summary = train(cfg, resume=False, progress=progress)
    model = summary["model"].eval()
    test = make_dataset(cfg, "test")
    res = evaluate_depth_model(model, test, protocol_for("synthetic"), max_samples=eval_samples,
                               keep_predictions=4, progress=progress)
    name = cfg.preset.replace(",", "_")
    rows = {name: res["model"], "constant_depth": res["constant_depth"]}
    print(format_table(rows, title=f"synthetic test split, {res['n']} images, median-scaled, after "
                                   f"{summary['step']} demo steps"))
    write_json({**rows, "_info": {"steps": summary["step"], "minutes": minutes, "from_scratch": from_scratch,
                                  "init_from": str(init) if init else None, "images": res["n"]}},
               out / "metrics.json")
    from .viz import save_depth_figures
    save_depth_figures(res["predictions"], out / "figures")
    better = res["model"]["abs_rel"] < res["constant_depth"]["abs_rel"]
    print(f"wrote {out / 'metrics.json'} and {out / 'figures'}; AbsRel {res['model']['abs_rel']:.3f} vs "
          f"constant {res['constant_depth']['abs_rel']:.3f}: {'beats' if better else 'does NOT beat'} the reference")
    return {"rows": rows, "summary": summary, "better": better}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--minutes", type=float, default=6.0)
    p.add_argument("--from-scratch", action="store_true")
    p.add_argument("--preset", default="full,tiny")
    a = p.parse_args(argv)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    try:
        run_demo(a.out, a.minutes, a.from_scratch, a.preset)
    except (ValueError, FileNotFoundError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

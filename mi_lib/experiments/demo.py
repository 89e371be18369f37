"""``make demo``, the main job: train MonoIndoor (full, tiny width) on the synthetic world, evaluate on the
synthetic test split next to a constant-depth reference (median scaled), write figures and runs/demo/metrics.json.

By default the run continues the shipped ``full`` checkpoint (mi_lib/checkpoints/full/model.pt, trained by
``mi_lib.train`` with the same config for longer, see mi_lib/checkpoints/README.md) for the demo budget, because
self-supervised training from scratch needs more than ten CPU minutes. The checkpoint is scored on the test split
first, so the final table shows it before and after the continuation (row ``shipped_before`` of metrics.json).
``--from-scratch`` trains from random weights instead (no "before" row). The progress bar counts the budget's
seconds (``--minutes 0``: no time limit, the trainer's step bar over the recipe's epochs instead).

``python -m mi_lib.experiments.demo [--minutes 6] [--from-scratch] [--out runs/demo] [--eval-samples N]``
"""
from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import torch
from tqdm.auto import tqdm

from mi_lib.checkpoint import load_model, shipped_checkpoint
from mi_lib.cli import description, user_errors
from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.protocols import evaluate_depth_model, format_table, protocol_for, write_json
from mi_lib.train.loop import train
from mi_lib.evaluate.figures import save_depth_figures

__all__ = ["run_demo", "main", "DEMO_CONFIG", "DEMO_MARKER", "BudgetBar"]

DEMO_MARKER = ".mi_lib_demo_run"  # written into out/train: marks a folder the demo made (and may replace)
DEMO_CONFIG = "demo_synthetic"  # mi_lib/configs/demo_synthetic.yaml (the same recipe the shipped checkpoints use)
COMPARED = (("abs_rel", "AbsRel"), ("rmse", "RMS"), ("a1", "d1"))  # the before -> after line of the printout


class BudgetBar:
    """The demo's progress bar over its wall-clock budget; pass it as ``train(..., callback=bar)``.

    The bar's total is the budget in seconds (``minutes * 60``) and its position the seconds since the bar was made,
    clamped to [0, total]: it moves at every logged step (every ``train.log_every`` steps, each call shows the step
    and the loss) and :meth:`finish` moves it to the time the run ended, so a run stopped by the time budget ends
    at the total. ``clock`` (seconds, monotonic) is injectable for tests. Made just before ``train``: the trainer's
    own clock starts after its data and model set-up (well under a second), so the bar runs a little ahead of it.
    """

    def __init__(self, minutes: float, progress: bool = True, clock=time.monotonic):
        if minutes <= 0:
            raise ValueError(f"a budget bar needs a time budget, got {minutes:g} minutes")
        self.total = float(minutes) * 60.0
        self.clock, self.t0 = clock, clock()
        self.n, self.step = 0.0, 0
        self.bar = tqdm(total=self.total, desc="demo budget", unit="s", disable=not progress, dynamic_ncols=True,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                                   "[{elapsed}<{remaining}{postfix}]")

    def position(self, elapsed: float) -> float:
        """Seconds elapsed -> the bar's position in seconds, in [0, total] (the last step and the final checkpoint
        save run past the budget; a clock read before the start counts as 0)."""
        return min(max(float(elapsed), 0.0), self.total)

    def advance(self) -> float:
        """Move the bar to the current elapsed time (never backwards). Returns the position in seconds."""
        new = self.position(self.clock() - self.t0)
        if new > self.n:
            self.bar.update(new - self.n)
            self.n = new
        return self.n

    def __call__(self, step: int, row: dict) -> None:
        """``train``'s callback: ``row`` holds the mean loss terms of the last logged steps."""
        self.step = step
        self.advance()
        self.bar.set_postfix_str(f"step {step}" + (f", loss {row['loss']:.4f}" if "loss" in row else ""))

    def finish(self, step: int, stopped: str) -> float:
        """After ``train`` returns: the final position (seconds), step and why the run stopped; closes the bar."""
        self.step = step
        self.advance()
        self.bar.set_postfix_str(f"step {step}, stopped: {stopped}")
        self.bar.close()
        return self.n


def _shown(path) -> str:
    """A path as the user should read it: relative to the working directory when inside it."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _steps(n: int) -> str:
    return f"{n} step" + ("" if n == 1 else "s")


def _budget_line(minutes: float) -> str:
    return f"{minutes:g} min budget" if minutes > 0 else "no time budget (the recipe's epochs)"


def _change_line(before: dict, after: dict) -> str:
    """'AbsRel 0.176 -> 0.173, RMS ...' for the metrics of :data:`COMPARED` (lower AbsRel/RMS, higher d1 is better)."""
    return ", ".join(f"{label} {before[k]:.3f} -> {after[k]:.3f}" for k, label in COMPARED)


def _fresh_train_dir(path) -> Path:
    """Make ``path`` an empty demo training folder holding only :data:`DEMO_MARKER`. A folder the demo made before
    (it holds the marker) is replaced, an empty one is used as is; anything else is refused with ValueError, so the
    demo never deletes what it did not create (e.g. ``--out data/synthetic`` next to a dataset's ``train`` split)."""
    path = Path(path)
    if path.is_dir() and (path / DEMO_MARKER).is_file():
        shutil.rmtree(path)  # the demo's own previous run: a fresh run each time
    elif path.exists() and not (path.is_dir() and not any(path.iterdir())):
        raise ValueError(f"{_shown(path)} exists and is not a demo run folder (no {DEMO_MARKER} file): refusing to "
                         f"delete it; pass another --out (or delete it yourself if it is an older demo run)")
    path.mkdir(parents=True, exist_ok=True)
    (path / DEMO_MARKER).write_text("made by python -m mi_lib.experiments.demo; the next demo run into this folder replaces it\n")
    return path


def _train(cfg, minutes: float, progress: bool):
    """Run ``train``; a time budget draws a :class:`BudgetBar`, otherwise the trainer's step bar (its total is
    then the real bound). Returns (summary, bar seconds or None)."""
    if minutes <= 0:
        return train(cfg, resume=False, progress=progress), None
    bar = BudgetBar(minutes, progress)
    summary = {"step": 0, "stopped": "error"}
    try:
        summary = train(cfg, resume=False, progress=False, callback=bar)
    finally:
        seconds = bar.finish(summary["step"], summary["stopped"])
    return summary, seconds


def run_demo(out_dir="runs/demo", minutes: float = 6.0, from_scratch: bool = False, preset: str = "full,tiny",
             eval_samples: int = 0, progress: bool = True) -> dict:
    """The demo: score the shipped checkpoint (unless ``from_scratch``), train for ``minutes`` (0: no time limit),
    score the result next to the constant-depth reference, write ``out_dir``/metrics.json and figures.

    Returns {"rows": the metrics.json rows, "summary": train's summary, "better": beats the reference,
    "bar_seconds": the budget bar's final position in seconds (None without a time budget)}. Ctrl-C during training
    (which saves the checkpoint and stops) raises KeyboardInterrupt: nothing is evaluated or written after it.
    """
    out = Path(out_dir)
    over = {"train.out_dir": str(out / "train"), "train.max_minutes": minutes, "train.max_steps": 0,
            "train.recipe.pose_stage_steps": 0}  # one stage: the budget is the demo's minutes
    init, arch = None, preset.split(",")[0]
    over["train.threads"] = 0  # the demo has the machine to itself: all cores (the recipe's runs share it)
    if not from_scratch:
        init = shipped_checkpoint(arch)
        base = resolve(preset, DEMO_CONFIG).train
        over["train.init_from"] = str(init)
        over["train.lr"] = base.lr * base.lr_decay ** len(base.lr_decay_epochs)  # continue at the final rate
        over["train.lr_decay_epochs"] = []
    cfg = check_config(resolve(preset, DEMO_CONFIG, over))
    _fresh_train_dir(out / "train")
    print(f"demo: preset {preset}, {cfg.data.height}x{cfg.data.width}, {_budget_line(minutes)}")
    test, protocol = make_dataset(cfg, "test"), protocol_for("synthetic")
    before = None
    if from_scratch:
        print("demo: --from-scratch: training from random weights, so there is no 'before' score")
    else:
        print(f"demo: continues the shipped {arch!r} checkpoint {_shown(init)} (the same recipe, trained for longer) "
              f"at lr {cfg.train.lr:g}; scoring it on the test split first")
        shipped, _ = load_model(init, config=cfg)
        before = evaluate_depth_model(shipped, test, protocol, max_samples=eval_samples, progress=progress)["model"]
        del shipped
    summary, bar_seconds = _train(cfg, minutes, progress)
    if summary["stopped"] == "interrupted":
        raise KeyboardInterrupt(f"after {_steps(summary['step'])} (checkpoint {_shown(summary['checkpoint'])})")
    model = summary["model"].eval()
    res = evaluate_depth_model(model, test, protocol, max_samples=eval_samples, keep_predictions=4,
                               progress=progress)
    name = cfg.preset.replace(",", "_")
    rows = {**({"shipped_before": before} if before else {}), name: res["model"],
            "constant_depth": res["constant_depth"]}
    labels = {"shipped_before": f"shipped {arch}, before", name: f"{name}, after {_steps(summary['step'])}",
              "constant_depth": "constant depth"}
    start = "from scratch" if from_scratch else f"from {_shown(init)}"
    print(format_table({labels[k]: v for k, v in rows.items()},
                       title=f"synthetic test split, {res['n']} images, median-scaled; {_steps(summary['step'])} "
                             f"of demo training ({summary['stopped']}), {start}"))
    if before:
        print(f"continuing the shipped checkpoint: {_change_line(before, res['model'])} (d1: higher is better)")
    write_json({**rows, "_info": {"steps": summary["step"], "minutes": minutes, "from_scratch": from_scratch,
                                  "init_from": str(init) if init else None, "images": res["n"],
                                  "stopped": summary["stopped"]}},
               out / "metrics.json")
    save_depth_figures(res["predictions"], out / "figures")
    better = res["model"]["abs_rel"] < res["constant_depth"]["abs_rel"]
    print(f"wrote {out / 'metrics.json'} and {out / 'figures'}; AbsRel {res['model']['abs_rel']:.3f} vs "
          f"constant {res['constant_depth']['abs_rel']:.3f}: {'beats' if better else 'does NOT beat'} the reference")
    return {"rows": rows, "summary": summary, "better": better, "bar_seconds": bar_seconds}


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.demo", description=description(__doc__))
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--minutes", type=float, default=6.0,
                   help="training budget in minutes (fractions allowed; 0: no limit, the recipe's epochs)")
    p.add_argument("--from-scratch", action="store_true", help="random weights instead of the shipped checkpoint")
    p.add_argument("--preset", default="full,tiny")
    p.add_argument("--eval-samples", type=int, default=0, help="test images to score (0: the whole split)")
    a = p.parse_args(argv)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    try:
        run_demo(a.out, a.minutes, a.from_scratch, a.preset, a.eval_samples)
    except KeyboardInterrupt as e:  # Ctrl-C: one line, no evaluation of a half-trained model, exit 130
        print(f"demo: interrupted{' ' + str(e) if str(e) else ''}; nothing evaluated, no metrics written",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

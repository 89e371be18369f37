"""The GPU check (``make gpu-check`` = ``python -m mi_lib.experiments.gpu_check``): the paper's configuration run end to end on a
CUDA device in ~5 minutes, printed as one table with the card's name.

1. ``step fp32`` / ``step amp``: the faithful ``full`` training step (ResNet-18 at width 64, 256x320, batch 12,
   frames 0/-1/+1, 4 scales, all losses, Adam; :func:`mi_lib.experiments.bench.time_train_step`) without and with
   ``train.amp``, from the same weights: a few warm-up steps, then ~20 timed; images/s and
   ``torch.cuda.max_memory_allocated``. The AMP step's first loss must agree with float32's (``--amp-tol``).
2. ``train``: ``mi_lib.train.loop.train`` on the synthetic world at width 64 (random init: no weight file is needed),
   a few hundred steps, stopped and resumed from its checkpoint part-way (the resume reads the checkpoint on the
   CPU and moves it to the device), with validation; images/s over the whole run, data loading included.
3. ``eval``: ``mi_lib.evaluate.protocols.evaluate_depth_model`` of the trained model on the synthetic test split.

It needs nothing outside the repository (no download). A failed check prints ``FAIL`` in the last column and
exits 1. Without CUDA it prints one line and exits 3 (nothing checked). ``--device cpu --quick`` runs the same code
path tiny on the CPU (AMP there is bfloat16 autocast) in well under a minute: the tests run it.
"""
from __future__ import annotations

import argparse
import gc
import math
import sys
import tempfile
import time
from dataclasses import dataclass, replace

import torch

from mi_lib.experiments.bench import _peak_mb, _table, time_train_step
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.protocols import evaluate_depth_model, protocol_for
from mi_lib.train.loop import train

__all__ = ["Sizes", "FULL", "QUICK", "check_steps", "check_training", "check_evaluation", "run_checks", "report",
           "main"]

NO_CUDA = 3  # exit status without a CUDA device: nothing was checked


@dataclass(frozen=True)
class Sizes:
    """What each check runs: ``step_*`` the timed step (height, width, batch, model width, warm-up, timed steps),
    ``train_*`` the training run (steps in all, resumed after ``train_resume_at``; synthetic scenes, loader workers,
    validation every ``val_every`` steps), ``eval_samples`` test images from ``eval_scenes`` scenes."""
    step_hw: tuple = (256, 320)
    step_batch: int = 12
    width: int = 64
    warmup: int = 5
    steps: int = 20
    train_hw: tuple = (128, 160)
    train_batch: int = 12
    train_steps: int = 300
    train_resume_at: int = 200
    num_scenes: int = 16
    frames_per_scene: int = 40
    num_workers: int = 6
    val_every: int = 100
    eval_scenes: int = 2
    eval_samples: int = 48
    max_minutes: float = 2.5  # the training run's own time budget (a guard: the check reports where it stopped)


FULL = Sizes()
QUICK = Sizes(step_hw=(64, 64), step_batch=2, width=8, warmup=0, steps=1, train_hw=(64, 64), train_batch=2,
              train_steps=2, train_resume_at=1, num_scenes=1, frames_per_scene=6, num_workers=1, val_every=1,
              eval_scenes=1, eval_samples=2, max_minutes=1.0)


def _free(device) -> None:
    """Release the previous check's memory so each peak is its own."""
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def _finite(*values) -> bool:
    return all(isinstance(v, float) and math.isfinite(v) for v in values)


def check_steps(sizes: Sizes, device, amp_tol: float) -> list[dict]:
    """Rows ``step fp32`` and ``step amp``: the faithful ``full`` step from the same seed without / with AMP. The AMP
    row passes when its first loss is within ``amp_tol`` (relative) of float32's."""
    (h, w), rows = sizes.step_hw, []
    for amp in (False, True):
        _free(device)
        r = time_train_step("full", sizes.step_batch, h, w, device, sizes.steps, sizes.warmup, amp=amp,
                            overrides={"model.width": sizes.width})
        rows.append({"check": "step amp" if amp else "step fp32", "setting": f"{r['size']} b{r['batch']} "
                     f"w{sizes.width}", "img_per_s": r["img_per_s"], "peak_mb": r["peak_mb"], "loss": r["loss0"],
                     "result": f"first loss {r['loss0']:.4f}", "ok": _finite(r["loss0"])})
    ref, amp_row = rows[0]["loss"], rows[1]
    rel = abs(amp_row["loss"] - ref) / max(abs(ref), 1e-12)
    amp_row["result"] += f" ({rel:.2%} from fp32, tolerance {amp_tol:.0%})"
    amp_row["ok"] = amp_row["ok"] and rel <= amp_tol
    return rows


def _train_config(sizes: Sizes, device, out_dir: str, steps: int):
    """The training run's config: ``full`` at ``sizes.width`` on the synthetic world, random init; its val / test
    splits have ``eval_scenes`` scenes of ``eval_samples / eval_scenes`` targets each."""
    h, w = sizes.train_hw
    frames = -(-sizes.eval_samples // sizes.eval_scenes) + 2  # + the span of the frame ids (0, -1, 1)
    return resolve("full", overrides={
        "model.width": sizes.width, "model.pretrained": False, "data.name": "synthetic", "data.height": h,
        "data.width": w, "data.num_scenes": sizes.num_scenes, "data.frames_per_scene": sizes.frames_per_scene,
        "data.val_scenes": sizes.eval_scenes, "data.diagnostics.val_frames_per_scene": frames,
        "train.batch_size": sizes.train_batch, "train.max_steps": steps, "train.max_minutes": sizes.max_minutes,
        "train.num_workers": sizes.num_workers, "train.val_every": sizes.val_every, "train.log_every": 1,
        "train.ckpt_every": 10 ** 6, "train.device": str(device), "train.out_dir": out_dir})


def check_training(sizes: Sizes, device, out_dir: str):
    """Row ``train``: ``train`` for ``train_resume_at`` steps, then resumed to ``train_steps``. Passes when both
    parts finish with finite losses. Returns (row, trained model, config)."""
    _free(device)
    losses, t = [], time.perf_counter()
    s1 = train(_train_config(sizes, device, out_dir, sizes.train_resume_at), progress=False,
               callback=lambda step, row: losses.append(row["loss"]))
    cfg = _train_config(sizes, device, out_dir, sizes.train_steps)
    s2 = train(cfg, resume=True, progress=False, callback=lambda step, row: losses.append(row["loss"]))
    seconds = time.perf_counter() - t
    # resumed, not restarted: one logged row per step over both parts
    done = s1["stopped"] == s2["stopped"] == "done" and s2["step"] == len(losses) == sizes.train_steps
    k = max(1, len(losses) // 10)  # the means of the first and the last tenth of the steps
    first, last = sum(losses[:k]) / k, sum(losses[-k:]) / k
    h, w = sizes.train_hw
    row = {"check": "train", "setting": f"{h}x{w} b{sizes.train_batch} w{sizes.width} {s2['step']} steps",
           "img_per_s": s2["step"] * sizes.train_batch / seconds, "peak_mb": _peak_mb(device),
           "result": f"loss {first:.4f}->{last:.4f}" + ("" if done else f" ({s2['stopped']})"),
           "ok": done and _finite(*losses)}
    return row, s2["model"], cfg


def check_evaluation(model, cfg, sizes: Sizes, device) -> dict:
    """Row ``eval``: median-scaled depth errors of ``model`` on the synthetic test split; passes when finite."""
    _free(device)
    data = make_dataset(cfg, "test")
    t = time.perf_counter()
    res = evaluate_depth_model(model, data, protocol_for("synthetic"), device, max_samples=sizes.eval_samples,
                               batch_size=sizes.train_batch, progress=False)
    seconds = time.perf_counter() - t
    abs_rel, const = res["model"]["abs_rel"], res["constant_depth"]["abs_rel"]
    return {"check": "eval", "setting": f"{res['n']} test images", "img_per_s": res["n"] / seconds,
            "peak_mb": _peak_mb(device), "result": f"AbsRel {abs_rel:.3f} (const {const:.3f})",
            "ok": _finite(abs_rel, const)}


def run_checks(device, sizes: Sizes = FULL, amp_tol: float = 0.02) -> list[dict]:
    """All rows in order (step fp32, step amp, train, eval), each with ``ok``."""
    rows = check_steps(sizes, device, amp_tol)
    with tempfile.TemporaryDirectory(prefix="mi_gpu_check_") as out:
        row, model, cfg = check_training(sizes, device, out)
        rows.append(row)
        rows.append(check_evaluation(model, cfg, sizes, device))
    return rows


def _device_name(device) -> str:
    if device.type == "cuda":
        return f"{torch.cuda.get_device_name(device)}, CUDA {torch.version.cuda}"
    return f"CPU, {torch.get_num_threads()} threads"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.gpu_check",
                                description=" ".join(__doc__.split("\n\n")[0].split()))  # the first paragraph
    p.add_argument("--device", default="cuda", help="cuda (default) | cuda:N | cpu (with --quick only)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: the same code path in seconds")
    p.add_argument("--amp-tol", type=float, default=0.02, help="largest relative AMP - fp32 first-loss difference")
    p.add_argument("--train-steps", type=int, default=0, help="steps of the training run (default 300; resumed at "
                   "two thirds)")
    a = p.parse_args(argv)
    device = torch.device(a.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print(f"gpu-check: no CUDA device (torch {torch.__version__}, torch.cuda.is_available() is False): nothing "
              f"checked (exit {NO_CUDA}); `python -m mi_lib.experiments.gpu_check --device cpu --quick` runs the same path tiny")
        return NO_CUDA
    if device.type != "cuda" and not a.quick:
        print(f"error: --device {a.device} runs only with --quick (the full sizes are for a GPU)", file=sys.stderr)
        return 2
    threads = torch.get_num_threads()
    if device.type == "cpu":  # a path check, not a benchmark: one thread is fastest on shared cores (10x here)
        torch.set_num_threads(1)
    try:
        print(f"# mi_lib gpu-check on {_device_name(device)}, torch {torch.__version__}"
              f"{' (quick sizes)' if a.quick else ''}")
        t = time.perf_counter()
        sizes = QUICK if a.quick else FULL
        if a.train_steps > 0:
            sizes = replace(sizes, train_steps=a.train_steps, train_resume_at=max(1, 2 * a.train_steps // 3))
        rows = run_checks(device, sizes, a.amp_tol)
    finally:
        torch.set_num_threads(threads)
    print(report(rows, time.perf_counter() - t))
    return 0 if all(r["ok"] for r in rows) else 1


def report(rows: list[dict], seconds: float) -> str:
    """The table (check, setting, images/s, peak MiB, ok | FAIL), then each check's result line."""
    table = [{**r, "status": "ok" if r["ok"] else "FAIL"} for r in rows]
    fmt = {"img_per_s": "{:.1f}", "peak_mb": "{:.0f}"}
    lines = [_table(table, ["check", "setting", "img_per_s", "peak_mb", "status"], fmt)]
    lines += [f"{r['check']:>12}: {r['result']}" for r in rows]
    lines.append(f"({seconds:.0f} s; peak_mb: torch.cuda.max_memory_allocated per check on CUDA, the process "
                 f"high-water mark on the CPU)")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())

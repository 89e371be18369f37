"""Benchmarks (``make bench`` = ``python -m mi_lib.experiments.bench``): printed tables, never timed tests.

1. The Monodepth2-equivalent training step (ResNet-18 depth + pose, frames 0/-1/+1, 4 scales, all losses, Adam):
   seconds/step, images/s, peak memory, at 256x320 batch 4 and 96x128 batch 8.
2. Every preset's step time relative to ``monodepth2`` (256x320 batch 4), parameter counts, tiny vs ResNet-18.
3. Depth-network inference images/s.
4. Synthetic rendering frames/s (128x160, 256x320) and data-loader samples/s with 0 and 2 workers.
5. ``data_scripts/make_synthetic.py`` end to end (a fresh process, start-up included) in frames/s of wall clock and
   of CPU time, beside the renderer alone in the same run (on shared cores only the ratio compares across runs).
6. The CPU recipe's training (``configs/demo_synthetic.yaml``: the trainer's own model, optimiser, data and step) in
   steps/s at 1 and 2 threads, without the synthetic cache, with a loader worker, channels_last and torch.compile,
   each beside the default in the same run, with the first steps' losses compared (a faster setting must train the
   same thing).
Runs unchanged on CUDA (``--device cuda``), where peak memory is torch.cuda.max_memory_allocated. The GPU check
(faithful step with and without AMP, a short training run, one evaluation) is ``python -m mi_lib.experiments.gpu_check``.
"""
from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from mi_lib.checkpoint import build_model
from mi_lib.config.loading import resolve
from mi_lib.data.common import make_sample
from mi_lib.data.loader import EpochSampler, make_dataset, make_loader, to_device
from mi_lib.train.device import amp_dtype, amp_scaler
from mi_lib.train.run import model_and_optimizer, seed_everything
from mi_lib.train.step import train_step
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.render import bench_render

__all__ = ["fake_batch", "time_train_step", "time_inference", "time_make_synthetic", "RECIPE_VARIANTS", "time_recipe",
           "main"]

MAKE_SYNTHETIC = Path(__file__).resolve().parents[2] / "data_scripts" / "make_synthetic.py"


def fake_batch(batch_size: int, height: int, width: int, device, frame_ids=(0, -1, 1), seed: int = 0) -> dict:
    """A batch in the sample layout from smooth random images (for timing only)."""
    rng = np.random.default_rng(seed)
    K = np.array([[0.8 * width, 0, width / 2], [0, 0.8 * width, height / 2], [0, 0, 1]])
    base = rng.random((height // 8, width // 8, 3))
    samples = []
    for _ in range(batch_size):
        frames = {f: (np.kron(np.roll(base, f, axis=1), np.ones((8, 8, 1))) * 255).astype(np.uint8) for f in frame_ids}
        samples.append(make_sample(frames, K, height, width))
    return to_device({k: torch.stack([s[k] for s in samples]) for k in samples[0]}, device)  # the trainer's move


def _peak_mb(device) -> float:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2 ** 20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # process high-water mark (Linux: KiB)


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_train_step(preset: str, batch_size: int, height: int, width: int, device, steps: int = 3,
                    warmup: int = 1, amp: bool = False, overrides: dict | None = None, seed: int = 0) -> dict:
    """Median time of the training step of ``preset`` (+ ``overrides``) on a ``fake_batch``: the trainer's own
    :func:`mi_lib.train.step.train_step` (forward, the preset's Eq. 7 loss, backward, Adam), with ``train.amp``'s handling (autocast float16 + loss scaler on CUDA, bfloat16 on
    the CPU). The model starts from ``seed``, so runs that differ only in ``amp`` start from the same weights and
    their ``loss0`` (the first step's loss, before any update) compare. Peak memory: ``_peak_mb``."""
    cfg = resolve(preset, overrides={"data.height": height, "data.width": width, **(overrides or {})})
    torch.manual_seed(seed)
    model = build_model(cfg).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    half, batch = amp_dtype(device, amp), fake_batch(batch_size, height, width, device, cfg.model.frame_ids)
    scaler = amp_scaler(half)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    times, loss0 = [], None
    for i in range(warmup + steps):
        _sync(device)
        t = time.perf_counter()
        loss = train_step(model, batch, opt, cfg, scaler, half)["loss"]  # the preset's own step and loss
        _sync(device)
        if i >= warmup:
            times.append(time.perf_counter() - t)
        if i == 0:
            loss0 = float(loss.detach())
    sec = float(np.median(times))
    return {"preset": preset, "size": f"{height}x{width}", "batch": batch_size, "s_per_step": sec,
            "img_per_s": batch_size / sec, "peak_mb": _peak_mb(device), "loss0": loss0,
            "params_m": sum(p.numel() for p in model.parameters()) / 1e6}


@torch.no_grad()
def time_inference(preset: str, batch_size: int, height: int, width: int, device, reps: int = 5) -> float:
    model = build_model(resolve(preset)).to(device).eval()
    x = torch.rand(batch_size, 3, height, width, device=device)
    model.predict_depth(x)
    _sync(device)
    t = time.perf_counter()
    for _ in range(reps):
        model.predict_depth(x)
    _sync(device)
    return batch_size * reps / (time.perf_counter() - t)


def _table(rows, cols, fmt) -> str:
    """Rows (dicts) as right-aligned columns ``cols``, each at least 12 characters wide; ``fmt`` per column."""
    cells = [[fmt.get(c, "{}").format(r[c]) for c in cols] for r in rows]
    widths = [max([12, len(c)] + [len(row[j]) for row in cells]) for j, c in enumerate(cols)]
    lines = [cols] + cells
    return "\n".join(" ".join(f"{v:>{w}}" for v, w in zip(line, widths)) for line in lines)


def bench_data(quick: bool) -> None:
    print("\n## Synthetic rendering (furnished room)")
    for h, w in ((128, 160), (256, 320)):
        print(f"{h}x{w}: {bench_render(h, w, 10 if quick else 40):.1f} frames/s")
    print("\n## Data loader (96x128, frames 0/-1/+1, 4 scales, colour aug, no cache)")
    ds = SyntheticDataset(split="train", num_scenes=2, frames_per_scene=20, height=96, width=128, color_aug=True,
                          flip=True, cache=False)
    for workers in (0, 2):
        dl = DataLoader(ds, batch_size=4, shuffle=True, num_workers=workers)
        n, t = 0, time.perf_counter()
        for b in dl:
            n += 4
            if n >= (16 if quick else 64):
                break
        print(f"num_workers={workers}: {n / (time.perf_counter() - t):.1f} samples/s")


def time_make_synthetic(scenes: int = 6, frames: int = 10, height: int = 256, width: int = 320) -> dict:
    """Run ``data_scripts/make_synthetic.py`` in a fresh Python process (imports and start-up included), writing
    ``scenes`` x ``frames`` frames at (height, width) into a temporary folder. Returns the frame count, wall seconds,
    frames/s of wall clock and frames per CPU-second (the child's user + system time, less sensitive to other jobs
    on the cores)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, str(MAKE_SYNTHETIC), "--out", str(Path(tmp) / "out"), "--scenes", str(scenes),
               "--frames", str(frames), "--height", str(height), "--width", str(width), "--quiet"]
        before, t = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall, after = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    n = scenes * frames
    return {"frames": n, "wall_s": wall, "frames_per_s": n / wall, "frames_per_cpu_s": n / cpu}


def bench_make_synthetic(quick: bool) -> None:
    """Section 5: make_synthetic.py end to end at 256x320 against the renderer alone, measured in the same run."""
    if not MAKE_SYNTHETIC.is_file():
        print(f"\n(make_synthetic benchmark skipped: {MAKE_SYNTHETIC} not found)")
        return
    scenes, frames = (2, 5) if quick else (6, 10)
    print(f"\n## data_scripts/make_synthetic.py end to end ({scenes} scenes x {frames} frames, 256x320, start-up "
          f"included)")
    render = bench_render(256, 320, 10 if quick else 40)
    r = time_make_synthetic(scenes, frames)
    print(f"renderer alone: {render:.1f} frames/s")
    print(f"make_synthetic: {r['frames_per_s']:.1f} frames/s ({r['frames']} frames in {r['wall_s']:.1f} s), "
          f"{r['frames_per_cpu_s']:.1f} frames per CPU-second; {r['frames_per_s'] / render:.2f}x the renderer alone")


#: section 6's settings, each against the default (1 thread, the synthetic cache on, no loader worker)
RECIPE_VARIANTS = {
    "default": {},
    "2 threads": {"threads": 2},
    "no synthetic cache": {"cache": False},
    "1 loader worker": {"workers": 1},
    "channels_last": {"channels_last": True},
    "torch.compile": {"compile": True},
}


def time_recipe(threads: int = 1, cache: bool = True, workers: int = 0, channels_last: bool = False,
                compile: bool = False, steps: int = 20, rooms: int = 2, config: str = "demo_synthetic") -> dict:
    """Steps/s of the CPU recipe's training: the trainer's model and Adam (:func:`mi_lib.train.run.model_and_optimizer`),
    data (``make_dataset`` on ``rooms`` rooms, the trainer's loader) and :func:`mi_lib.train.step.train_step`, from
    ``train.seed``. One epoch runs first (it renders the frames, and fills the cache when on); the next ``steps``
    are timed. Returns {"steps_per_s", "losses": the first 3 steps' losses, "first_epoch_s"}."""
    cfg = resolve(None, config, {"train.threads": threads, "data.cache": cache, "train.num_workers": workers,
                                 "data.num_scenes": rooms, "data.frames_per_scene": 20})
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        seed_everything(cfg.train.seed)
        model, opt = model_and_optimizer(cfg, torch.device("cpu"), from_checkpoint=False)
        model = model.to(memory_format=torch.channels_last) if channels_last else model
        step_model = torch.compile(model) if compile else model
        data = make_dataset(cfg, "train")
        sampler, losses, t_epoch, times, epoch = EpochSampler(len(data), cfg.train.seed), [], time.perf_counter(), [], 0
        while len(times) < steps:
            sampler.set_epoch(epoch)
            t = time.perf_counter()
            for batch in make_loader(data, sampler, cfg.train.batch_size, workers, epoch, cfg.train.seed):
                model.train()
                loss = float(train_step(step_model, batch, opt, cfg)["loss"].detach())
                losses.append(loss)
                if epoch > 0:
                    times.append(time.perf_counter() - t)
                    if len(times) >= steps:
                        break
                t = time.perf_counter()
            if epoch == 0:
                t_epoch = time.perf_counter() - t_epoch
            epoch += 1
    finally:
        torch.set_num_threads(old_threads)
    return {"steps_per_s": 1.0 / float(np.median(times)), "losses": losses[:3], "first_epoch_s": t_epoch}


def bench_recipe(quick: bool) -> None:
    """Section 6: each of RECIPE_VARIANTS beside the default, in one run."""
    steps = 8 if quick else 30
    print(f"\n## The CPU recipe's training step (configs/demo_synthetic.yaml, 2 rooms, median of {steps} steps after "
          f"one epoch)")
    rows, base = [], None
    for name, kw in RECIPE_VARIANTS.items():
        try:
            r = time_recipe(steps=steps, **kw)
        except Exception as e:  # noqa: BLE001 - a setting this machine cannot run is a row, not a crash
            rows.append({"setting": name, "steps_per_s": float("nan"), "rel": float("nan"), "first_epoch_s": float("nan"),
                         "loss_diff": f"failed: {type(e).__name__}"})
            continue
        base = r if base is None else base
        diff = max(abs(a - b) / abs(b) for a, b in zip(r["losses"], base["losses"]))
        rows.append({"setting": name, "steps_per_s": r["steps_per_s"], "rel": r["steps_per_s"] / base["steps_per_s"],
                     "first_epoch_s": r["first_epoch_s"], "loss_diff": f"{diff:.1e}"})
    print(_table(rows, ["setting", "steps_per_s", "rel", "first_epoch_s", "loss_diff"],
                 {"steps_per_s": "{:.2f}", "rel": "{:.2f}x", "first_epoch_s": "{:.1f}"}))
    print("(loss_diff: the largest relative difference of the first 3 steps' losses from the default's)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.bench",
                                description=" ".join(__doc__.split("\n\n")[0].split()))  # the first paragraph
    p.add_argument("--device", default="auto")
    p.add_argument("--quick", action="store_true", help="fewer steps and presets")
    p.add_argument("--only", default="", help="comma list of sections: step,presets,inference,data,write,recipe")
    a = p.parse_args(argv)
    device = torch.device("cuda" if a.device == "auto" and torch.cuda.is_available() else
                          ("cpu" if a.device == "auto" else a.device))
    only = set(a.only.split(",")) if a.only else {"step", "presets", "inference", "data", "write", "recipe"}
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    print(f"# mi_lib benchmark on {name}, torch {torch.__version__}")
    steps = 2 if a.quick else 3
    fmt = {"s_per_step": "{:.3f}", "img_per_s": "{:.1f}", "peak_mb": "{:.0f}", "params_m": "{:.2f}", "rel": "{:.2f}x"}
    if "step" in only:
        print("\n## Monodepth2-equivalent training step (ResNet-18, frames 0/-1/+1, 4 scales, all losses, Adam)")
        rows = [time_train_step("monodepth2", 4, 256, 320, device, steps),
                time_train_step("monodepth2", 8, 96, 128, device, steps)]
        print(_table(rows, ["preset", "size", "batch", "s_per_step", "img_per_s", "peak_mb"], fmt))
        print("(CPU peak memory is the process high-water mark so far)")
    if "presets" in only:
        print("\n## Presets at 256x320 batch 4, step time relative to monodepth2")
        presets = ["monodepth2", "df", "rp", "full"] if a.quick else \
            ["monodepth2", "df", "rp", "full", "rp2", "scalecnn", "scalenet", "monodepth2,tiny", "full,tiny"]
        rows = [time_train_step(pr, 4, 256, 320, device, steps) for pr in presets]
        base = rows[0]["s_per_step"]
        for r in rows:
            r["rel"] = r["s_per_step"] / base
        print(_table(rows, ["preset", "params_m", "s_per_step", "rel", "img_per_s"], fmt))
    if "inference" in only:
        print("\n## Depth inference (predict_depth), images/s")
        for pr, (h, w) in (("full", (256, 320)), ("full,tiny", (256, 320)), ("full,tiny", (96, 128))):
            print(f"{pr:>12} {h}x{w} batch 4: {time_inference(pr, 4, h, w, device):.1f} img/s")
    if "data" in only:
        bench_data(a.quick)
    if "write" in only:
        bench_make_synthetic(a.quick)
    if "recipe" in only:
        bench_recipe(a.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Notebook 08, section 9: the ablation retrained with other seeds (MonoIndoor Tables 2-3 rows, three training
seeds each), from the scores and logs shipped in ``mi_lib/checkpoints/seeds/<world>/``.

* :func:`seed_folder`, :func:`load_seed_scores` - the shipped per-room scores of every seed
  (``python -m mi_lib.experiments.ablation --seeds shipped,1,2 ... --ship mi_lib/checkpoints/seeds/walkthrough``; the hand-held
  world: ``--seeds shipped:handheld,1,2 --set data.mode=handheld ... --ship mi_lib/checkpoints/seeds/handheld``).
* :func:`seed_stage1_logs` - every seed's pose-stage log (seed "shipped": beside the shipped checkpoint).
* :func:`draw_seed_spread` - each row's AbsRel (and rotation error) per seed against the constant, and every seed's
  pose-stage auto-mask share.
* :func:`load_diagnosis`, :func:`draw_diagnosis` - the geometric-initial-pose recipe's rows (issue 34), every seed
  diagnosed on one world's test rooms (``python -m mi_lib.experiments.ablation --seeds 0,1,2 --diagnose ... --ship
  mi_lib/checkpoints/seeds/geometry_<world>``): AbsRel over the layout prior and the rotation error per seed.

The statistics themselves (seed mean and spread, the paired bootstrap over rooms) are written in the notebook and
checked against :mod:`mi_lib.experiments.statistics`. Figures are created with pyplot and returned; nothing is shown.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mi_lib.experiments.ablation import shipped_name
from mi_lib.checkpoint import shipped_checkpoint
from mi_lib.train.log import train_log_series

__all__ = ["seed_folder", "load_seed_scores", "seed_stage1_logs", "draw_seed_spread", "load_diagnosis",
           "draw_diagnosis"]


def seed_folder(world: str = "walkthrough") -> Path:
    """``mi_lib/checkpoints/seeds/<world>/`` (FileNotFoundError naming the command that makes it if absent)."""
    d = Path(__file__).resolve().parents[1] / "checkpoints" / "seeds" / world
    if not (d / "ablation_seeds.json").is_file() and world.startswith("geometry_"):
        raise FileNotFoundError(f"no shipped seed scores in {d}: the command is in mi_lib/checkpoints/README.md "
                                f"(section seeds/geometry_<world>)")
    if not (d / "ablation_seeds.json").is_file():
        seeds = "shipped,1,2" if world == "walkthrough" else f"shipped:{world},1,2 --set data.mode={world}"
        raise FileNotFoundError(f"no shipped seed scores in {d}: python -m mi_lib.experiments.ablation --seeds {seeds} "
                                f"--eval-rooms 32 --eval-frames 10 --ship {d}")
    return d


def load_seed_scores(world: str = "walkthrough") -> dict:
    """The shipped ``ablation_seeds.json`` of ``world``: {"seeds": [token per seed], "eval_rooms", "eval_frames",
    "per_room": {row: [{room: errors} per seed]} (the constant reference: one entry)}."""
    return json.loads((seed_folder(world) / "ablation_seeds.json").read_text())


def seed_stage1_logs(world: str, seeds, rows) -> dict:
    """{row: [pose-stage log series per seed]} (:func:`~mi_lib.lessons.n08_evaluation.train_log_series`, column
    ``automask_frac``). A seed token "shipped" / "shipped:<world>" reads the log beside that shipped checkpoint
    (:func:`mi_lib.experiments.ablation.shipped_name`); an integer k reads ``seeds/<world>/seed<k>/<row>/log_stage1.csv``."""
    d = seed_folder(world)
    out = {}
    for row in rows:
        paths = [shipped_checkpoint(shipped_name(s, row)).parent / "log_stage1.csv" if s.startswith("shipped")
                 else d / f"seed{s}" / row / "log_stage1.csv" for s in seeds]
        out[row] = [train_log_series(p, ("automask_frac",)) for p in paths]
    return out


def draw_seed_spread(seed_means: dict, constant: float, logs: dict, residual=(), rpe=None, figsize=(12, 3.8)):
    """Left: each row's AbsRel (mean over test rooms) per seed (dots) and its mean over seeds (a short line), the
    constant reference dashed. Middle (with ``rpe``): each row's rotation error per seed alike. Right: the
    pose-stage auto-mask share of every seed against the step, one colour per row, rows with a residual pose block
    (``residual``) solid, the others dashed.

    seed_means: {row: [AbsRel per seed]}; rpe: {row: [RPE, deg per frame, per seed]} or None; logs: {row: [series
    per seed]} (:func:`seed_stage1_logs`).
    """
    import matplotlib.pyplot as plt
    panels = [seed_means] if rpe is None else [seed_means, rpe]
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=figsize,
                             gridspec_kw={"width_ratios": [1] * len(panels) + [1.4]})
    for ax, values in zip(axes, panels):
        names = list(values)
        for x, n in enumerate(names):
            v = np.asarray(values[n])  # (seeds,)
            ax.hlines(v.mean(), x - 0.3, x + 0.3, color=f"C{x + 1}", lw=3, alpha=0.6)
            ax.plot(np.full(len(v), x) + np.linspace(-0.12, 0.12, len(v)), v, "o", color=f"C{x + 1}")
        ax.set_xticks(range(len(names)), names)
    ax = axes[0]
    ax.axhline(constant, color="k", ls="--", lw=1, label=f"constant depth ({constant:.3f})")
    lo = min(min(v) for v in seed_means.values())
    ax.set_ylim(lo - 0.03, constant + 0.015)
    ax.set_ylabel("AbsRel (mean over test rooms)")
    ax.set_title("each seed (dots) and the mean over seeds (line)", fontsize=10)
    ax.legend(fontsize=8, loc="lower left")
    if rpe is not None:
        axes[1].set_ylim(0, 1.15 * max(max(v) for v in rpe.values()))
        axes[1].set_ylabel("RPE (deg per frame)")
        axes[1].set_title("rotation error of each seed", fontsize=10)
    bx = axes[-1]
    for x, n in enumerate(logs):
        for k, s in enumerate(logs[n]):
            bx.plot(s["step"], s["automask_frac"], color=f"C{x + 1}", lw=1, alpha=0.8,
                    ls="-" if n in residual else "--", label=n if k == 0 else None)
    bx.set_xlabel("pose-stage step")
    bx.set_ylabel("auto-mask share")
    bx.set_title("pose stage of every seed (solid: residual pose block)", fontsize=10)
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8)
    fig.tight_layout()
    return fig


def load_diagnosis(world: str = "geometry_walkthrough") -> dict:
    """The shipped ``ablation_diagnosis.json`` of ``seeds/<world>/`` (:func:`mi_lib.experiments.ablation.diagnose_seeds`:
    {"seeds", "rows": {row: {figure: [value per seed]}}, "layout_prior", "constant", "images", "eval_rooms"})."""
    return json.loads((seed_folder(world) / "ablation_diagnosis.json").read_text())


def draw_diagnosis(diag: dict, goal: float = 0.85, figsize=(11, 3.6)):
    """Left: each row's AbsRel over the layout prior per seed (dots) and its mean (a short line), with 1 (the average
    room) and ``goal`` (the issue's 0.85x) dashed. Right: each row's rotation error per seed, its initial pose's
    (open circles, rows with a residual block) and the identity's (the GT motion, dashed)."""
    import matplotlib.pyplot as plt
    rows = diag["rows"]
    names = list(rows)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=figsize)
    for x, n in enumerate(names):
        v = np.asarray(rows[n]["over_prior"], dtype=float)  # (seeds,)
        jit = np.linspace(-0.12, 0.12, len(v))
        ax.hlines(v.mean(), x - 0.3, x + 0.3, color=f"C{x + 1}", lw=3, alpha=0.6)
        ax.plot(x + jit, v, "o", color=f"C{x + 1}")
        r = np.asarray(rows[n]["rot_err_deg"], dtype=float)
        r0 = np.asarray(rows[n]["rot_init_deg"], dtype=float)
        bx.plot(x + jit, r, "o", color=f"C{x + 1}", label="final" if x == 0 else None)
        if not np.allclose(r, r0):
            bx.plot(x + jit, r0, "o", mfc="none", color=f"C{x + 1}", label="initial pose" if x == len(names) - 1 else None)
    ax.axhline(1.0, color="k", ls="--", lw=1, label=f"layout prior (AbsRel {diag['layout_prior']:.3f})")
    ax.axhline(goal, color="0.5", ls=":", lw=1, label=f"goal {goal:.2f}x")
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel("AbsRel / layout prior's")
    ax.set_title("every seed (dots) and the mean (line)", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    ident = float(np.mean([x for n in names for x in rows[n]["identity_rot_deg"] if x is not None]))
    bx.axhline(ident, color="k", ls="--", lw=1, label=f"identity (GT motion, {ident:.2f} deg)")
    bx.set_xticks(range(len(names)), names)
    bx.set_ylim(0, 1.15 * ident)
    bx.set_ylabel("rotation error (deg)")
    bx.set_title("pose of every seed against standing still", fontsize=10)
    bx.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig

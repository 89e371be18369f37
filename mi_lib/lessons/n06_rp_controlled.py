"""Notebook 06: the controlled residual-pose experiment (MonoIndoor Sec. 3.3, Eq. 12-15), from the result shipped
in ``mi_lib/checkpoints/controlled/rp/`` (``python -m mi_lib.experiments.rp_controlled --out runs/rp_controlled
--seeds 0,1,2 --ship mi_lib/checkpoints/controlled/rp``): GT depth, pose only, the most-rotated pairs; PoseNet alone
against PoseNet + residual PoseNet, and the control whose residual net sees the un-warped source.

* :func:`load_rp_controlled` - the shipped ``results.json`` (``controlled/rp``; ``name="rp_spoiled"``: the residual
  step from a start spoiled by a known rotation, ``--arms spoiled,spoiled_source,spoiled_zero_init``).
* :func:`rp_figures` - the figures a notebook prints and asserts on: each arm and composition step's mean rotation
  and translation error (train and test), the identity pose's, and the paired differences with their intervals.
* :func:`draw_rp_controlled` - rotation error per composition step, the arms side by side, each seed's dot, the
  identity pose (the GT motion) as a line; train and test pairs in two panels.

Figures are created with pyplot and returned; nothing is shown.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["SHIPPED", "rp_folder", "load_rp_controlled", "rp_figures", "draw_rp_controlled", "ARM_LABELS"]

ARM_LABELS = {"posenet": "PoseNet alone", "residual": "PoseNet + residual (synthesized view)",
              "residual_source": "control: residual on the un-warped source",
              "spoiled": "spoiled start + residual (synthesized view)",
              "spoiled_source": "control: residual on the un-warped source",
              "spoiled_zero_init": "control: residual head started at zero"}


#: the shipped results: folder name under mi_lib/checkpoints/controlled/ -> the arguments that made it
SHIPPED = {"rp": "--seeds 0,1,2 --steps 600",
           "rp_spoiled": "--seeds 0,1,2 --steps 2000 --arms spoiled,spoiled_source,spoiled_zero_init"}


def rp_folder(name: str = "rp") -> Path:
    """``mi_lib/checkpoints/controlled/<name>/`` (FileNotFoundError naming the command that makes it if absent)."""
    d = Path(__file__).resolve().parents[1] / "checkpoints" / "controlled" / name
    if not (d / "results.json").is_file():
        raise FileNotFoundError(f"no shipped controlled RP result in {d}: python -m mi_lib.experiments.rp_controlled "
                                f"--out runs/{name} {SHIPPED.get(name, '')} --ship {d}")
    return d


def load_rp_controlled(path=None, name: str = "rp") -> dict:
    """The shipped ``results.json`` of ``controlled/<name>`` (or the one at ``path``, a file or its folder)."""
    p = rp_folder(name) / "results.json" if path is None else Path(path)
    p = p / "results.json" if p.is_dir() else p
    return json.loads(p.read_text())


def rp_figures(results: dict) -> dict:
    """The numbers a notebook prints: {"steps": optimiser steps, "seeds", "criterion": {split: threshold, mean GT
    rotation}, "identity": {split: {"rot_deg", "trans_m"}}, "arms": {arm: {split: {"rot_deg": [per step mean over
    seeds], "trans_m": [...], "rot_deg_per_seed": [[per step] per seed]}}}, "comparisons": {name: {split: {"diff",
    "seed_lo", "seed_hi", "room_lo", "room_hi", "relative_pct"}}} (rotation, deg, b - a), "goal": {...}}."""
    s = results["summary"]
    out = {"steps": results["steps"], "seeds": results["seeds"], "goal": s.get("goal"),
           "goal_spoiled": s.get("goal_spoiled"), "spoil_deg": results["study_switches"].get("spoil_deg"),
           "criterion": {sp: {k: results["criterion"][sp][k] for k in ("threshold_deg", "mean_deg", "n")}
                         for sp in ("train", "test")},
           "identity": {sp: next(iter(s["arms"].values()))[sp]["identity"] for sp in ("train", "test")},
           "arms": {}, "comparisons": {}}
    for arm, splits in s["arms"].items():
        out["arms"][arm] = {sp: {"rot_deg": v["rot_deg"]["mean"], "trans_m": v["trans_m"]["mean"],
                                 "rot_deg_per_seed": v["rot_deg"]["per_seed"]} for sp, v in splits.items()}
    for name, c in s["comparisons"].items():
        out["comparisons"][name] = {sp: {"diff": v["rot_deg"]["seeds"]["mean"], "seed_lo": v["rot_deg"]["seeds"]["lo"],
                                         "seed_hi": v["rot_deg"]["seeds"]["hi"], "room_lo": v["rot_deg"]["rooms"]["lo"],
                                         "room_hi": v["rot_deg"]["rooms"]["hi"],
                                         "relative_pct": v["rot_deg"]["relative_pct"]} for sp, v in c.items()}
    return out


def _step_names(n: int) -> list:
    return ["initial A_0"] + [f"after residual {i}" for i in range(1, n)]


def draw_rp_controlled(results: dict, figsize=(12, 4)):
    """Two panels (train pairs, unseen test pairs): for each composition step (initial, after residual 1, ...) a bar
    per arm of the mean rotation error over seeds, each seed's value a dot, the identity pose's error (the GT
    rotation) a dashed line. Returns the figure."""
    import matplotlib.pyplot as plt
    fig_data = rp_figures(results)
    arms = list(fig_data["arms"])
    n_steps = max(len(fig_data["arms"][a]["test"]["rot_deg"]) for a in arms)
    fig, axes = plt.subplots(1, 2, figsize=figsize, sharey=True)
    width = 0.8 / len(arms)
    for ax, split in zip(axes, ("train", "test")):
        for j, arm in enumerate(arms):
            v = fig_data["arms"][arm][split]
            xs = np.arange(len(v["rot_deg"])) + (j - (len(arms) - 1) / 2) * width
            ax.bar(xs, v["rot_deg"], width * 0.9, color=f"C{j}", alpha=0.75, label=ARM_LABELS.get(arm, arm))
            per_seed = np.asarray(v["rot_deg_per_seed"])  # (seeds, steps)
            for k in range(per_seed.shape[1]):
                ax.plot(np.full(len(per_seed), xs[k]), per_seed[:, k], "k.", ms=4)
        ident = fig_data["identity"][split]["rot_deg"]
        ax.axhline(ident, color="k", ls="--", lw=1, label=f"identity pose = the GT rotation ({ident:.2f} deg)")
        ax.set_xticks(range(n_steps), _step_names(n_steps))
        c = fig_data["criterion"][split]
        ax.set_title(f"{split} pairs ({'unseen rooms' if split == 'test' else 'training rooms'}; top third, "
                     f">= {c['threshold_deg']:.2f} deg)", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    top = max(max(max(x) for x in np.asarray(v[sp]["rot_deg_per_seed"])) for v in fig_data["arms"].values()
              for sp in ("train", "test"))
    axes[0].set_ylim(0, 1.45 * top)  # room for the legend above the bars
    axes[0].set_ylabel("rotation error (deg, geodesic)")
    for ax in axes:
        ax.legend(fontsize=7, loc="upper center", ncol=2)
    fig.suptitle(f"GT depth, pose only: rotation error per step of the composition ({fig_data['steps']} steps, "
                 f"{len(fig_data['seeds'])} seeds)", fontsize=11)
    fig.tight_layout()
    return fig

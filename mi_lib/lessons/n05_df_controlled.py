"""Notebook 05, the controlled depth-factorization experiment (MonoIndoor Sec. 3.2, Eq. 8;
:mod:`mi_lib.experiments.df_controlled`): its shipped result, summarized and drawn.

* :func:`load_results` - the shipped ``mi_lib/checkpoints/controlled/df/results.json`` (or another file).
* :func:`room_table` - per test room (sorted by GT median depth): the GT depth range, the sigmoid range the GT would
  need under Monodepth2's fixed range, and each arm's sigmoid range used (mean over seeds).
* :func:`arm_table` - per arm: AbsRel median scaled (the paper's protocol) and metric (no scaling), mean and std over
  seeds, the sigmoid span; the paired df - monodepth2 differences with their bootstrap intervals over rooms.
* :func:`draw_range_use` - each room's 5-95 % sigmoid range, both arms side by side (and the GT's need under Eq. 8).
* :func:`draw_abs_rel` - AbsRel median scaled and metric per arm, each seed a dot.
* :func:`draw_scale_vs_room` - the df arm's S against each test image's GT median depth, one colour per room.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mi_lib.checkpoint import SHIPPED_ROOT
from mi_lib.experiments.df_controlled import format_summary

__all__ = ["SHIPPED", "load_results", "room_table", "arm_table", "format_results", "draw_range_use",
           "draw_abs_rel", "draw_scale_vs_room"]

SHIPPED = SHIPPED_ROOT / "controlled" / "df" / "results.json"
_ARM_COLORS = {"monodepth2": "tab:gray", "df": "tab:purple", "df_paper": "tab:olive"}


def load_results(path=None) -> dict:
    """The results of ``python -m mi_lib.experiments.df_controlled`` (default: the shipped ones, :data:`SHIPPED`)."""
    path = Path(path or SHIPPED)
    if not path.is_file():
        raise FileNotFoundError(f"no DF-controlled results at {path}: run python -m mi_lib.experiments.df_controlled "
                                f"--ship {path.parent}")
    return json.loads(path.read_text())


def _rooms_by_depth(res: dict) -> list:
    return sorted(res["rooms"], key=lambda r: res["rooms"][r]["gt_median"])


def room_table(res: dict) -> list:
    """[{"room", "gt_median", "gt_p05", "gt_p95", "need_p05", "need_p95" (Eq. 8's sigma for the GT), and per arm
    "<arm>_p05", "<arm>_p95", "<arm>_span", "<arm>_median" (mean over seeds)}] sorted by GT median."""
    seeds = res["summary"]["seeds"]
    rows = []
    for room in _rooms_by_depth(res):
        g = res["rooms"][room]
        row = {"room": room, "gt_median": g["gt_median"], "gt_p05": g["gt_p05"], "gt_p95": g["gt_p95"],
               "need_p05": g["gt_sigma_p05"], "need_p95": g["gt_sigma_p95"]}
        for arm, by_seed in res["runs"].items():
            for k in ("p05", "p95", "span", "median"):
                row[f"{arm}_{k}"] = float(np.mean([by_seed[s]["rooms"][room][f"sigma_{k}"] for s in seeds]))
        rows.append(row)
    return rows


def arm_table(res: dict) -> dict:
    """{arm: {"abs_rel", "abs_rel_metric", "sigma_span": (mean, std over seeds), "per_seed": {metric: [...]}}},
    "paired": {metric: (diff, lo, hi)} of df - monodepth2 over rooms (negative: df lower) and "references":
    {"constant", "layout_prior" (median scaled), "constant_metric"}: mean over rooms."""
    out = {}
    for arm, s in res["summary"]["arms"].items():
        out[arm] = {m: (s[m]["mean"], s[m]["std"]) for m in ("abs_rel", "abs_rel_metric", "sigma_span")}
        out[arm]["per_seed"] = {m: s[m]["per_seed"] for m in ("abs_rel", "abs_rel_metric", "sigma_span")}
    out["paired"] = {m: (p["diff"], p["lo"], p["hi"]) for m, p in res["summary"]["paired"].items() if "diff" in p}
    out["references"] = dict(res["summary"].get("references", {}))
    return out


def format_results(res: dict) -> str:
    """The experiment's text summary (:func:`mi_lib.experiments.df_controlled.format_summary`)."""
    return format_summary(res)


def draw_range_use(res: dict, figsize=(11, 4.2)):
    """One row per test room (bottom: smallest GT median): each arm's mean 5-95 % sigmoid range as a bar, the range
    the GT would need under Monodepth2's Eq. 8 as a hatched outline, each arm's median sigma as a tick. Returns the
    figure."""
    import matplotlib.pyplot as plt
    rows = room_table(res)
    arms = list(res["runs"])
    fig, axes = plt.subplots(1, len(arms), figsize=figsize, sharey=True)
    axes = np.atleast_1d(axes)
    for ax, arm in zip(axes, arms):
        for i, r in enumerate(rows):
            ax.barh(i, r[f"{arm}_p95"] - r[f"{arm}_p05"], left=r[f"{arm}_p05"], height=0.6,
                    color=_ARM_COLORS.get(arm, "tab:blue"))
            ax.plot(r[f"{arm}_median"], i, "k|", ms=12, mew=2)  # visible where the span is a sliver
            if arm == "monodepth2":
                ax.barh(i, r["need_p95"] - r["need_p05"], left=r["need_p05"], height=0.8, fill=False, hatch="//",
                        edgecolor="k", lw=0.6, label="GT needs (Eq. 8)" if i == 0 else None)
        ax.set_xlim(0, 1)
        ax.set_xlabel("sigmoid output sigma (5-95 % per image)")
        ax.set_title(f"{arm}: mean span {np.mean([r[f'{arm}_span'] for r in rows]):.3f}")
        ax.grid(alpha=0.3)
        if arm == "monodepth2":
            ax.legend(fontsize=8, loc="lower right")
    axes[0].set_yticks(range(len(rows)))
    axes[0].set_yticklabels([f"{r['room']} ({r['gt_median']:.1f} m)" for r in rows])
    fig.suptitle("The sigmoid range each test room uses (rooms by GT median depth)")
    fig.tight_layout()
    return fig


def draw_abs_rel(res: dict, figsize=(8, 3.4)):
    """AbsRel median scaled (the paper's protocol) and metric (as predicted) per arm: bars the mean over seeds,
    dots each seed; the references as lines (constant and layout prior median scaled, a constant at the world's
    typical depth unscaled). Returns the figure."""
    import matplotlib.pyplot as plt
    t = arm_table(res)
    arms = list(res["runs"])
    fig, axes = plt.subplots(1, 2, figsize=figsize)
    for ax, m, title in zip(axes, ("abs_rel", "abs_rel_metric"), ("AbsRel, median scaled", "AbsRel, metric")):
        for i, arm in enumerate(arms):
            ax.bar(i, t[arm][m][0], color=_ARM_COLORS.get(arm, "tab:blue"), alpha=0.7)
            ax.plot([i] * len(t[arm]["per_seed"][m]), t[arm]["per_seed"][m], "k.", ms=8)
        refs = (("constant", "constant"), ("layout_prior", "layout prior")) if m == "abs_rel" else \
            (("constant_metric", "constant (typical depth)"),)
        for (k, label), ls in zip(refs, ("--", ":")):
            if k in t["references"]:
                ax.axhline(t["references"][k], color="k", ls=ls, lw=1, label=label)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
        ax.set_xticks(range(len(arms)))
        ax.set_xticklabels(arms)
        ax.set_title(title)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def draw_scale_vs_room(res: dict, arm: str = "df", figsize=(5.5, 4.2)):
    """The ``arm``'s S of every test image (all seeds) against its GT median depth, one colour per room, with the
    line S = GT median (under ``rel_normalize`` S is the geometric-mean depth, a little below the median where the
    depth spreads). Returns the figure."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter, ScalarFormatter
    seeds = res["summary"]["seeds"]
    fig, ax = plt.subplots(figsize=figsize)
    cmap = plt.get_cmap("viridis")
    rooms = _rooms_by_depth(res)
    for j, room in enumerate(rooms):
        pts = [(r["gt_median"], r["S"]) for s in seeds for r in res["runs"][arm][s]["images"] if r["room"] == room]
        x, y = np.array(pts).T
        ax.scatter(x, y, s=8, color=cmap(j / max(1, len(rooms) - 1)), label=room)
    lim = [0.5, 1.2 * max(r["gt_median"] for s in seeds for r in res["runs"][arm][s]["images"])]
    ax.plot(lim, lim, "k--", lw=0.8, label="S = GT median")
    sc = res["summary"]["arms"][arm]["scale"]
    ax.set_title(f"{arm}: S vs the room (Spearman {np.mean([x['spearman'] for x in sc]):+.2f}, "
                 f"span {np.mean([x['span_5_95'] for x in sc]):.2f}x)")
    ax.set_xscale("log"), ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("GT median depth of the image (m)")
    ax.set_ylabel("S (m)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig

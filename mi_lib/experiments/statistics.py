"""Statistics of the ablation (Tables 2-3 rows, several training seeds): mean and spread over seeds, and a paired
bootstrap over test rooms for the difference between two rows.

Why both. A row's AbsRel moves with the training seed (initialisation, batch order, augmentation and, in the
synthetic world, the training rooms drawn unless ``data.world_seed`` fixes them: by default the world follows ``train.seed``), and with the test rooms it is
measured on. The seed spread says how much a retrain would move the row; the room bootstrap says how much the
difference between two rows depends on which rooms were tested. A difference the text interprets should be larger
than both.

Every seed is evaluated on the *same* test rooms (the test split of world seed 0, ``rooms`` of them), so the
comparison between rows is paired room by room:

    d_r = mean over seeds of AbsRel_B(room r) - mean over seeds of AbsRel_A(room r)
    bootstrap: draw R rooms with replacement, mean of d over the draw; repeat ``n_boot`` times; percentile interval.

``python -m mi_lib.experiments.ablation --seeds 0,1,2 --eval-rooms 32`` trains (resumably) and prints the table; the
constant-depth reference (right scale per image, no structure) is scored on the same rooms as a row of its own.
"""
from __future__ import annotations

import copy

import numpy as np
from scipy import stats as sp_stats

from mi_lib.evaluate.protocols import evaluate_depth_model, per_scene_errors, protocol_for

__all__ = ["scoring_config", "per_room", "seed_summary", "bootstrap_diff", "seed_interval", "room_means", "collapsed_seeds",
           "format_seed_table"]


def scoring_config(cfg, rooms: int, frames: int = 0):
    """``cfg`` with the evaluation world fixed: world seed 0, ``rooms`` test rooms of ``frames`` frames (0: the
    config's own), so every training seed is scored on the same rooms."""
    c = copy.deepcopy(cfg)
    c.data.world_seed = 0
    c.data.val_scenes = int(rooms)
    if frames:
        c.data.diagnostics.val_frames_per_scene = int(frames)
    return c


def per_room(model, test, max_samples: int = 0) -> tuple[dict, dict]:
    """({room: mean errors} of ``model``, {room: mean errors} of the constant-depth reference) on dataset ``test``
    under the synthetic protocol (caps 0.1-20 m, per-image median scaling)."""
    res = evaluate_depth_model(model, test, protocol_for("synthetic"), max_samples=max_samples, progress=False)
    const = {**res, "per_image": res["per_image_constant"]}
    return per_scene_errors(res), per_scene_errors(const)


def room_means(per_seed: list, metric: str = "abs_rel") -> dict:
    """[{room: errors} per seed] -> {room: mean over seeds of ``metric``} (rooms present in every seed)."""
    common = set.intersection(*(set(d) for d in per_seed))
    return {r: float(np.mean([d[r][metric] for d in per_seed])) for r in sorted(common)}


def seed_summary(per_seed: list, metric: str = "abs_rel") -> dict:
    """[{room: errors} per seed] -> {"mean", "std" (over seeds, ddof=1; 0 for one seed), "n", "per_seed"}: each
    seed's value is the mean over rooms."""
    vals = [float(np.mean([e[metric] for e in d.values()])) for d in per_seed]
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
            "n": len(vals), "per_seed": vals}


def bootstrap_diff(a: dict, b: dict, n_boot: int = 4000, level: float = 0.95, seed: int = 0) -> dict:
    """Paired bootstrap over rooms of mean(b - a). ``a``, ``b``: {room: value} (e.g. :func:`room_means`).

    Returns {"diff": mean over rooms of b - a, "lo", "hi": the percentile interval at ``level``, "rooms": R,
    "p_better": share of bootstrap draws with b < a}.
    """
    rooms = sorted(set(a) & set(b))
    if len(rooms) < 2:
        raise ValueError(f"a bootstrap over rooms needs at least 2 shared rooms; got {len(rooms)}")
    d = np.array([b[r] - a[r] for r in rooms])  # (R,)
    rng = np.random.default_rng(seed)
    draws = d[rng.integers(0, len(d), size=(n_boot, len(d)))].mean(axis=1)  # (n_boot,)
    q = (1 - level) / 2
    return {"diff": float(d.mean()), "lo": float(np.quantile(draws, q)), "hi": float(np.quantile(draws, 1 - q)),
            "rooms": len(rooms), "p_better": float((draws < 0).mean())}


def seed_interval(values, level: float = 0.95) -> dict:
    """{"mean", "lo", "hi"}: a t interval over seeds of paired differences ``values`` (one per seed)."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) < 2:
        return {"mean": float(v.mean()), "lo": float("-inf"), "hi": float("inf")}
    half = sp_stats.t.ppf(0.5 + level / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return {"mean": float(v.mean()), "lo": float(v.mean() - half), "hi": float(v.mean() + half)}


def collapsed_seeds(per_seed: list, constant: dict, tol: float = 1e-3, metric: str = "abs_rel") -> list:
    """Indices of the seeds whose depth collapsed to a constant map: they score the constant-depth reference's
    ``metric`` (within ``tol``) in every room. per_seed: [{room: errors} per seed]; constant: {room: errors}."""
    return [k for k, d in enumerate(per_seed) if max(abs(d[r][metric] - constant[r][metric]) for r in d) < tol]


def format_seed_table(stats: dict, reference: str = "monodepth2", metric: str = "abs_rel", seeds=None) -> str:
    """stats {preset: [{room: errors} per seed]} -> a table: mean +- std over seeds, each seed's value, and each
    row's difference to ``reference`` with its 95 % bootstrap interval over rooms (negative = better than the
    reference). With a "constant_depth" entry, a row also names its collapsed seeds (:func:`collapsed_seeds`;
    ``seeds``: their tokens, default their indices)."""
    lines = [f"{'Model':<16}{'seeds':>6}{metric:>10}{'+- std':>9}   {'per seed':<24}{'vs ' + reference:>12}  "
             f"95% interval (rooms)"]
    ref = room_means(stats[reference], metric) if reference in stats else None
    const = stats["constant_depth"][0] if "constant_depth" in stats else None
    for name, per_seed in stats.items():
        s = seed_summary(per_seed, metric)
        cmp = ""
        if ref is not None and name != reference:
            bd = bootstrap_diff(ref, room_means(per_seed, metric))
            cmp = f"{bd['diff']:+12.3f}  [{bd['lo']:+.3f}, {bd['hi']:+.3f}] over {bd['rooms']} rooms"
        dead = [] if const is None or name == "constant_depth" else collapsed_seeds(per_seed, const, metric=metric)
        if dead:
            names = ", ".join(str(seeds[k]) if seeds else str(k) for k in dead)
            cmp = f"{cmp:<44}   collapsed (the constant's score in every room): seed {names}"
        each = " / ".join(f"{v:.3f}" for v in s["per_seed"])
        lines.append(f"{name:<16}{s['n']:>6}{s['mean']:10.3f}{s['std']:9.3f}   {each:<24}{cmp}".rstrip())
    return "\n".join(lines)

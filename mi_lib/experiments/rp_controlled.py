"""RP, controlled: does the residual PoseNet correct the initial pose from the synthesized view? (MonoIndoor
Sec. 3.3, Eq. 12-15: ``T_src_tgt = A_0 @ A_1 @ ... @ A_k``, residual net i on (I_t, V_i)).

The depth side is taken out: the GT depth replaces the depth network (``model.diagnostics.oracle_depth``, so the
synthesized views V_i are warped with the GT depth and the photometric loss, Eq. 1-3 as :func:`mi_lib.losses.total`
computes it, trains the pose networks alone). The world is the CPU recipe's (``demo_synthetic``: the walkthrough
rooms, tiny width, 64x96, the correlation pose encoder); the training and test pairs are the samples with the most
rotation (:func:`select_pairs`: the top third by the mean GT rotation angle of the sample's two sources), training
rooms of world seed 0, test rooms from the disjoint test split (unseen). Three arms, the same optimiser steps, data
order and loss, through :func:`mi_lib.train.fit.fit`:

* ``posenet``: the initial PoseNet alone (``model.num_residual = 0``, Monodepth2's pose network);
* ``residual``: PoseNet + ``num_residual`` residual PoseNets on the synthesized views (the paper);
* ``residual_source``: the control, the same networks but each residual net sees the un-warped source instead of
  the synthesized view (``model.diagnostics.residual_input = "source"``): what remains of the gain is capacity.

Two more arms isolate the residual step itself, on an initial pose that is good but wrong by a known amount: A_0 is
the GT relative pose turned by ``--spoil-deg`` degrees about a random axis (drawn per sample and per epoch in
training, fixed per pair in scoring; :class:`PairSubset`), fed through the geometric-initialisation slot
(``model.recipe.pose_init = "geometry"`` reads the batch's ("T_geo", f)), so only the residual PoseNet learns:

* ``spoiled``: the residual PoseNet on the synthesized view (the paper's block): can it see and undo the error?
* ``spoiled_source``: its control, the residual net on the un-warped source (it cannot see the error's effect).
* ``spoiled_zero_init``: ``spoiled`` with the residual head started at the identity (``model.residual_zero_init``,
  the library's default; the two arms above use Monodepth2's random head init). A zero head passes no gradient to
  the layers below it, and the gradient of its own weights is the batch's mean of (correction x features): with
  errors about random axes the corrections average out, so the head stays at zero and nothing below it learns.

Scored on the un-augmented pairs (:func:`composition_errors`): the geodesic rotation error (deg) and the translation
error (m) of the pose after each step of the composition (initial A_0, A_0 A_1, ...), against the GT relative pose,
next to the identity pose (standing still: its error is the GT motion itself, the right reference).
:func:`summarize` gives each arm and step's mean over seeds and the paired differences (residual step vs initial,
arm vs arm) with a 95 % interval over seeds (t) and a paired bootstrap over test rooms
(:func:`mi_lib.experiments.statistics.bootstrap_diff`).

``python -m mi_lib.experiments.rp_controlled --out runs/rp_controlled [--seeds 0,1,2] [--steps N]
[--ship mi_lib/checkpoints/controlled/rp]``; each finished (seed, arm) is kept in ``out/runs/`` and skipped on a rerun.
"""
from __future__ import annotations

import argparse
import copy
import json
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch

from mi_lib.checkpoint import build_model
from mi_lib.cli import description, parse_seeds, user_errors
from mi_lib.config.loading import apply_overrides, config_to_dict, resolve, unaugmented
from mi_lib.config.schema import Config
from mi_lib.data.io import write_text
from mi_lib.data.loader import make_dataset
from mi_lib.experiments.statistics import bootstrap_diff, seed_interval
from mi_lib import losses
from mi_lib.geometry import rotation_angle_deg
from mi_lib.model import gt_poses
from mi_lib.networks.residual_pose import compose_residual
from mi_lib.train.fit import fit
from mi_lib.train.step import loss_weights
from mi_lib.train.run import seed_everything

__all__ = ["ARMS", "SPOILED", "DEFAULT_ARMS", "SPOIL_DEG", "GOALS", "spoil", "STUDY", "study_config", "pair_angles", "select_pairs", "PairSubset", "composition_errors",
           "evaluate_pairs", "reference_photometric", "run_arm", "summarize", "format_summary", "main"]

#: arm -> its model overrides (module docstring); ``num_residual`` of the residual arms is set by ``study_config``
ARMS = {"posenet": {"model.num_residual": 0},
        "residual": {"model.diagnostics.residual_input": "view"},
        "residual_source": {"model.diagnostics.residual_input": "source"},
        "spoiled": {"model.recipe.pose_init": "geometry", "model.diagnostics.residual_input": "view",
                    "model.residual_zero_init": False},
        "spoiled_source": {"model.recipe.pose_init": "geometry", "model.diagnostics.residual_input": "source",
                           "model.residual_zero_init": False},
        "spoiled_zero_init": {"model.recipe.pose_init": "geometry", "model.diagnostics.residual_input": "view",
                              "model.residual_zero_init": True}}
#: the arms whose initial pose is the spoiled GT pose (module docstring), and the CLI's default arms
SPOILED = ("spoiled", "spoiled_source", "spoiled_zero_init")
DEFAULT_ARMS = ("posenet", "residual", "residual_source")
#: the spoiled arms' initial rotation error (deg): about the top third's GT motion (1.45 deg on the test pairs)
SPOIL_DEG = 1.5
#: the study's switches on top of demo_synthetic: GT depth, pose only (no smoothness or consistency term: there is
#: no predicted depth), world seed 0 for every training seed, 8 test rooms
STUDY = {"model.diagnostics.oracle_depth": True, "train.tau": 0.0, "train.gamma": 0.0, "train.seed": 0,
         "data.val_scenes": 8, "train.num_workers": 0, "train.threads": 1}
TOP_FRACTION = 1 / 3


def study_config(arm: str, num_residual: int = 1, config: str = "demo_synthetic", overrides=()) -> Config:
    """The demo config with :data:`STUDY` and the arm's switches (``num_residual`` residual nets for the residual
    arms), then ``overrides`` ("key=value" strings)."""
    if arm not in ARMS:
        raise ValueError(f"unknown arm {arm!r}; expected one of {tuple(ARMS)}")
    cfg = resolve(None, config, [])
    cfg = apply_overrides(cfg, {**STUDY, "model.num_residual": num_residual, **ARMS[arm]})
    return apply_overrides(cfg, list(overrides))


def pair_angles(ds) -> np.ndarray:
    """(N,) the mean over a synthetic dataset's sources of the GT rotation angle (deg) between target and source, per
    item, from the trajectories (no rendering)."""
    out = np.zeros(len(ds))
    for i in range(len(ds)):
        si, k = ds.locate(i)
        T_w_0 = ds.pose(si, k)  # (4, 4) camera-to-world
        out[i] = np.mean([rotation_angle_deg(np.linalg.inv(ds.pose(si, k + f)) @ T_w_0)
                          for f in ds.frame_ids if f != 0])
    return out


def select_pairs(angles, fraction: float = TOP_FRACTION) -> dict:
    """The items with the most rotation: the ``ceil(fraction * N)`` largest of ``angles`` (N,).
    Returns {"indices" (sorted ascending), "threshold_deg" (the smallest angle kept), "mean_deg" (of those kept),
    "all_mean_deg" (of every item), "n", "of"}."""
    a = np.asarray(angles, dtype=np.float64)
    if not 0 < fraction <= 1 or a.ndim != 1 or not len(a):
        raise ValueError(f"select_pairs needs a non-empty 1-d array and 0 < fraction <= 1; got {a.shape}, {fraction}")
    n = int(np.ceil(fraction * len(a)))
    keep = np.sort(np.argsort(-a, kind="stable")[:n])
    return {"indices": keep.tolist(), "threshold_deg": float(a[keep].min()), "mean_deg": float(a[keep].mean()),
            "all_mean_deg": float(a.mean()), "n": n, "of": len(a)}


def spoil(T_gt: torch.Tensor, deg: float, rng) -> torch.Tensor:
    """(4, 4) ``T_gt @ R``: the pose ``T_gt`` (``T_src_tgt``) turned by exactly ``deg`` degrees about an axis drawn
    uniformly on the sphere from ``rng`` (its geodesic rotation error against ``T_gt`` is ``deg``; translation kept)."""
    axis = rng.standard_normal(3)
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.deg2rad(deg)
    R = np.eye(4)
    R[:3, :3] = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K  # Rodrigues
    return T_gt @ torch.as_tensor(R, dtype=T_gt.dtype)


class PairSubset(torch.utils.data.Dataset):
    """The items ``indices`` of a dataset with ``get_sample(index, rng)`` (the trainer's seeded augmentation,
    :class:`mi_lib.data.loader.SeededView`), re-indexed 0..len-1. ``spoil_deg`` > 0: each sample also carries
    ("T_geo", f) = :func:`spoil` of its ("T_gt", f) (after the flip, so the two agree), the axis drawn from the
    sample's ``rng`` (a new one per epoch in training) or, by index, the same every time it is scored."""

    def __init__(self, dataset, indices, spoil_deg: float = 0.0):
        self.dataset, self.indices, self.spoil_deg = dataset, [int(i) for i in indices], float(spoil_deg)

    def __len__(self) -> int:
        return len(self.indices)

    def get_sample(self, i: int, rng=None) -> dict:
        s = self.dataset.get_sample(self.indices[i], rng)
        if self.spoil_deg > 0:
            rng = rng if rng is not None else np.random.default_rng([1, i])
            for f in self.dataset.frame_ids:
                if f != 0:
                    s[("T_geo", f)] = spoil(s[("T_gt", f)], self.spoil_deg, rng)
        return s

    def __getitem__(self, i: int) -> dict:
        return self.get_sample(i, np.random.default_rng([0, i]))


def composition_errors(T_init: torch.Tensor, residuals, T_gt: torch.Tensor) -> dict:
    """The error of each step of the composition (Eq. 15): step 0 is ``A_0`` = T_init, step i is
    ``A_0 @ A_1 @ ... @ A_i`` (:func:`mi_lib.networks.residual_pose.compose_residual`).

    Args: T_init (N, 4, 4), residuals: list of (N, 4, 4) ``A_i``, T_gt (N, 4, 4), all ``T_src_tgt``.
    Returns: {"rot_deg": (k+1, N) geodesic angle of R_gt^T R_step, "trans_m": (k+1, N) |t_step - t_gt|,
    "identity_rot_deg": (N,) the GT rotation angle, "identity_trans_m": (N,) |t_gt|} float64 numpy."""
    Tg = T_gt.double()
    steps = [compose_residual(T_init.double(), [A.double() for A in residuals[:i]]) for i in range(len(residuals) + 1)]
    rot = torch.stack([rotation_angle_deg(torch.linalg.inv(Tg) @ T) for T in steps])  # (k+1, N)
    trans = torch.stack([(T[:, :3, 3] - Tg[:, :3, 3]).norm(dim=1) for T in steps])  # (k+1, N)
    return {"rot_deg": rot.numpy(), "trans_m": trans.numpy(), "identity_rot_deg": rotation_angle_deg(Tg).numpy(),
            "identity_trans_m": Tg[:, :3, 3].norm(dim=1).numpy()}


def _batches(subset: PairSubset, batch_size: int):
    for start in range(0, len(subset), batch_size):
        items = [subset[i] for i in range(start, min(len(subset), start + batch_size))]
        yield ({k: torch.stack([it[k] for it in items]) for k in items[0] if torch.is_tensor(items[0][k])},
               [it["scene"] for it in items])


def _split_result(err: dict, rooms: list) -> dict:
    """Means of :func:`composition_errors`'s arrays over the pairs, and per room."""
    out = {"n_pairs": len(rooms), "rot_deg": err["rot_deg"].mean(1).tolist(),
           "trans_m": err["trans_m"].mean(1).tolist(),
           "identity": {"rot_deg": float(err["identity_rot_deg"].mean()),
                        "trans_m": float(err["identity_trans_m"].mean())}, "per_room": {}}
    rooms = np.array(rooms)
    for r in sorted(set(rooms.tolist())):
        m = rooms == r
        out["per_room"][r] = {"rot_deg": err["rot_deg"][:, m].mean(1).tolist(),
                              "trans_m": err["trans_m"][:, m].mean(1).tolist(),
                              "identity_rot_deg": float(err["identity_rot_deg"][m].mean()), "n_pairs": int(m.sum())}
    return out


@torch.no_grad()
def evaluate_pairs(model, subset: PairSubset, cfg: Config, batch_size: int = 16) -> dict:
    """The model's pose network on every (target, source) pair of ``subset`` (un-augmented), the GT depth in place
    of the depth network: :func:`composition_errors` per step, averaged over the pairs and per room
    ({"n_pairs", "rot_deg": [per step], "trans_m": [per step], "identity": {...}, "per_room": {...}})."""
    model.eval()
    sources = [f for f in cfg.model.frame_ids if f != 0]
    acc, rooms = [], []
    for batch, scenes in _batches(subset, batch_size):
        out = model(batch, compute_source_depth=False, depth=batch["depth_gt"])
        k = model.pose_net.num_residual
        for f in sources:
            acc.append(composition_errors(out[("T_init", f)], [out[("T_res", f, i)] for i in range(k)],
                                          batch[("T_gt", f)]))
            rooms += scenes
    err = {key: np.concatenate([a[key] for a in acc], axis=-1) for key in acc[0]}
    return _split_result(err, rooms)


@torch.no_grad()
def reference_photometric(subset: PairSubset, cfg: Config, batch_size: int = 16) -> dict:
    """The photometric term of Eq. 7 (:func:`mi_lib.losses.total` with the study's weights, GT depth) on the
    un-augmented pairs of ``subset`` for two fixed poses: {"gt_pose": the GT relative poses (the loss's target),
    "identity": standing still}, each the mean over batches. What the trained arms' loss (their log) sits between."""
    model = build_model(cfg).eval()
    sums, n = {"gt_pose": 0.0, "identity": 0.0}, 0
    for batch, _ in _batches(subset, batch_size):
        gt = gt_poses(batch, cfg.model.frame_ids)
        for name, poses in (("gt_pose", gt), ("identity", {f: torch.eye(4).expand_as(T) for f, T in gt.items()})):
            out = model(batch, compute_source_depth=False, poses=poses, depth=batch["depth_gt"])
            sums[name] += float(losses.total(batch, out, **loss_weights(cfg))["photometric"])
        n += 1
    return {k: v / n for k, v in sums.items()}


def _pairs(cfg: Config, split: str, fraction: float):
    """(the unaugmented dataset of ``split``, its augmented training copy or None, the selection). A spoiled arm's
    data are the PoseNet arms' (its ("T_geo", f) come from :class:`PairSubset`, not from OpenCV)."""
    if cfg.model.recipe.pose_init == "geometry":
        cfg = apply_overrides(copy.deepcopy(cfg), {"model.recipe.pose_init": "posenet"})  # (it sets in place)
    ds = make_dataset(unaugmented(cfg), split)
    sel = select_pairs(pair_angles(ds), fraction)
    aug = make_dataset(cfg, split) if split == "train" else None
    return ds, aug, sel


def run_arm(arm: str, seed: int, steps: int, num_residual: int = 1, fraction: float = TOP_FRACTION, lr: float = 1e-3,
            overrides=(), progress: bool = False, spoil_deg: float = SPOIL_DEG) -> dict:
    """One arm and training seed: the pose network trained ``steps`` Adam steps (lr ``lr``, 10x lower for the last
    quarter) on the training selection by :func:`mi_lib.train.fit.fit` (Eq. 7's photometric term, GT depth), then
    scored on the training and test selections. A spoiled arm's initial pose is the GT turned by ``spoil_deg``
    (:class:`PairSubset`). Returns {"train", "test": :func:`evaluate_pairs`, "log": fit's rows, "criterion": {split:
    the selection without its indices}, "seconds"} (and "spoil_deg" for a spoiled arm)."""
    cfg = study_config(arm, num_residual, overrides=overrides)
    t0 = time.time()
    train_ds, train_aug, train_sel = _pairs(cfg, "train", fraction)
    test_ds, _, test_sel = _pairs(cfg, "test", fraction)
    if train_sel["n"] < cfg.train.batch_size:  # fit() drops the last partial batch: no step would ever run
        raise ValueError(f"the training selection holds {train_sel['n']} samples, fewer than train.batch_size = "
                         f"{cfg.train.batch_size}: give more rooms (data.num_scenes) or frames")
    seed_everything(seed)
    torch.set_num_threads(max(1, cfg.train.threads))
    model = build_model(cfg)
    opt = torch.optim.Adam(model.pose_net.parameters(), lr=lr)
    sp = spoil_deg if arm in SPOILED else 0.0
    log = fit(model, opt, PairSubset(train_aug, train_sel["indices"], sp), cfg, steps, seed=seed, progress=progress,
              lr_at=lambda k: lr * (0.1 if k >= 0.75 * steps else 1.0), log_every=max(1, steps // 10),
              desc=f"{arm} seed {seed}")
    res = {"train": evaluate_pairs(model, PairSubset(train_ds, train_sel["indices"], sp), cfg),
           "test": evaluate_pairs(model, PairSubset(test_ds, test_sel["indices"], sp), cfg), "log": log,
           "criterion": {s: {k: v for k, v in sel.items() if k != "indices"}
                         for s, sel in (("train", train_sel), ("test", test_sel))}}
    if sp:
        res["spoil_deg"] = sp
    res["seconds"] = round(time.time() - t0, 1)
    return res


#: the paired comparisons of :func:`summarize`: name -> ((arm, step) a, (arm, step) b), the difference is b - a
#: (negative: b has the smaller error); step 0 is the initial pose A_0, -1 the arm's final composed pose
COMPARISONS = {
    "residual step (residual arm: final - initial)": (("residual", 0), ("residual", -1)),
    "residual arm - posenet arm (final poses)": (("posenet", -1), ("residual", -1)),
    "initial nets: residual arm's A_0 - posenet arm": (("posenet", 0), ("residual", 0)),
    "control step (residual_source arm: final - initial)": (("residual_source", 0), ("residual_source", -1)),
    "control arm - posenet arm (final poses)": (("posenet", -1), ("residual_source", -1)),
    "synthesized view - un-warped source (final poses)": (("residual_source", -1), ("residual", -1)),
    "spoiled start: residual step (final - initial)": (("spoiled", 0), ("spoiled", -1)),
    "spoiled start: control step (final - initial)": (("spoiled_source", 0), ("spoiled_source", -1)),
    "spoiled start: view - source (final poses)": (("spoiled_source", -1), ("spoiled", -1)),
    "spoiled start: random - zero head init (final poses)": (("spoiled_zero_init", -1), ("spoiled", -1)),
}
#: the comparison each goal reads: the residual step's relative change of the test rotation error
GOALS = {"goal": "residual step (residual arm: final - initial)",
         "goal_spoiled": "spoiled start: residual step (final - initial)"}
METRICS = ("rot_deg", "trans_m")


def _value(runs: dict, seed: str, arm: str, split: str, metric: str, step: int, room: str | None = None) -> float:
    res = runs[seed][arm][split]
    return float((res if room is None else res["per_room"][room])[metric][step])


def _arm_summary(runs: dict, seeds: list, arm: str, split: str) -> dict:
    """{metric: {"mean": [per step, over seeds], "per_seed": [[per step] per seed]}, "identity": {metric: mean}}."""
    out = {}
    for metric in METRICS:
        per_seed = [list(runs[s][arm][split][metric]) for s in seeds]
        out[metric] = {"mean": np.mean(per_seed, axis=0).tolist(), "per_seed": per_seed}
    out["identity"] = {m: float(np.mean([runs[s][arm][split]["identity"][m] for s in seeds])) for m in METRICS}
    return out


def _comparison(runs: dict, seeds: list, a: tuple, b: tuple, split: str, metric: str) -> dict:
    """b - a per seed (a t interval over seeds) and per room (seed means, a paired bootstrap over rooms)."""
    va = [_value(runs, s, *a[:1], split, metric, a[1]) for s in seeds]
    vb = [_value(runs, s, *b[:1], split, metric, b[1]) for s in seeds]
    rooms = sorted(runs[seeds[0]][a[0]][split]["per_room"])
    ra = {r: float(np.mean([_value(runs, s, a[0], split, metric, a[1], r) for s in seeds])) for r in rooms}
    rb = {r: float(np.mean([_value(runs, s, b[0], split, metric, b[1], r) for s in seeds])) for r in rooms}
    ma, mb = float(np.mean(va)), float(np.mean(vb))
    return {"a": list(a), "b": list(b), "mean_a": ma, "mean_b": mb, "per_seed": [y - x for x, y in zip(va, vb)],
            "seeds": seed_interval([y - x for x, y in zip(va, vb)]), "rooms": bootstrap_diff(ra, rb),
            "relative_pct": 100.0 * (mb - ma) / ma if ma else float("nan")}


def summarize(runs: dict, goal_pct: float = 30.0) -> dict:
    """``runs`` {seed: {arm: :func:`run_arm`}} -> {"arms": {arm: {split: :func:`_arm_summary`}}, "comparisons":
    {name: {split: {metric: ...}}} (:data:`COMPARISONS` whose arms were run), "goal": the residual step's relative
    change of the test rotation error against ``-goal_pct`` (the issue's >= 30 % reduction on unseen pairs)}."""
    seeds = sorted(runs, key=int)
    arms = [a for a in ARMS if all(a in runs[s] for s in seeds)]
    out = {"seeds": [int(s) for s in seeds], "arms": {a: {sp: _arm_summary(runs, seeds, a, sp)
                                                          for sp in ("train", "test")} for a in arms},
           "comparisons": {}}
    for name, (a, b) in COMPARISONS.items():
        if a[0] in arms and b[0] in arms:
            out["comparisons"][name] = {sp: {m: _comparison(runs, seeds, a, b, sp, m) for m in METRICS}
                                        for sp in ("train", "test")}
    for key, name in GOALS.items():
        step = out["comparisons"].get(name)
        if step is not None:
            rel = step["test"]["rot_deg"]["relative_pct"]
            out[key] = {"target_pct": -goal_pct, "test_rot_relative_pct": rel, "met": bool(rel <= -goal_pct),
                        "comparison": name}
    return out


def format_summary(summary: dict) -> str:
    """The tables of :func:`summarize`: rotation (deg) and translation (cm) per arm and step, train and test, next
    to the identity pose, then each comparison's mean difference with its two 95 % intervals."""
    lines = []
    for split in ("train", "test"):
        ident = next(iter(summary["arms"].values()))[split]["identity"]
        lines.append(f"{split} pairs: identity pose (the GT motion) {ident['rot_deg']:.3f} deg, "
                     f"{100 * ident['trans_m']:.2f} cm")
        for arm, s in summary["arms"].items():
            names = ["initial"] + [f"after residual {i}" for i in range(1, len(s[split]["rot_deg"]["mean"]))]
            cells = "  ".join(f"{n} {r:.3f} deg / {100 * t:.2f} cm" for n, r, t in
                              zip(names, s[split]["rot_deg"]["mean"], s[split]["trans_m"]["mean"]))
            lines.append(f"  {arm:<16} {cells}")
    lines.append("paired differences b - a (rotation, deg): mean [95 % over seeds] [95 % bootstrap over rooms] rel.")
    for name, c in summary["comparisons"].items():
        for split in ("train", "test"):
            r = c[split]["rot_deg"]
            lines.append(f"  {name:<54}{split:>6} {r['seeds']['mean']:+.3f} [{r['seeds']['lo']:+.3f}, "
                         f"{r['seeds']['hi']:+.3f}] [{r['rooms']['lo']:+.3f}, {r['rooms']['hi']:+.3f}] "
                         f"{r['relative_pct']:+.1f} %")
    for key in GOALS:
        if key in summary:
            g = summary[key]
            start = " from the spoiled start" if key == "goal_spoiled" else ""
            lines.append(f"goal (residual step{start} <= {g['target_pct']:.0f} % test rotation error): "
                         f"{g['test_rot_relative_pct']:+.1f} % -> {'met' if g['met'] else 'NOT met'}")
    return "\n".join(lines)


def _run_all(out: Path, seeds: list, arms: list, steps: int, num_residual: int, overrides, log,
             spoil_deg: float = SPOIL_DEG) -> dict:
    """Every (seed, arm) run, each kept in ``out/runs/<seed>_<arm>.json`` (a finished one is read back)."""
    runs = {}
    for seed in seeds:
        for arm in arms:
            path = out / "runs" / f"{seed}_{arm}.json"
            if path.exists():
                res = json.loads(path.read_text())
                if res.get("steps") != steps or (arm in SPOILED and res.get("spoil_deg") != spoil_deg):
                    raise ValueError(f"{path} holds a run of {res.get('steps')} steps (spoil "
                                     f"{res.get('spoil_deg')} deg), not {steps} ({spoil_deg}): use another --out")
            else:
                res = {"steps": steps, **run_arm(arm, seed, steps, num_residual, overrides=overrides,
                                                 spoil_deg=spoil_deg)}
                write_text(path, json.dumps(res, indent=1))
            runs.setdefault(str(seed), {})[arm] = res
            log(f"seed {seed} {arm:<16} {res['seconds']:6.1f} s  test rot " +
                " -> ".join(f"{v:.3f}" for v in res["test"]["rot_deg"]) +
                f" deg (identity {res['test']['identity']['rot_deg']:.3f})")
    return runs


def ship(out: Path, dest: Path) -> list:
    """Copy results.json, command.txt and log.txt of ``out`` into ``dest`` (no weights)."""
    dest.mkdir(parents=True, exist_ok=True)
    copied = []
    for name in ("results.json", "command.txt", "log.txt"):
        shutil.copyfile(out / name, dest / name)
        copied.append(dest / name)
    return copied


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.experiments.rp_controlled", description=description(__doc__))
    p.add_argument("--out", required=True, help="output folder (runs/, results.json, command.txt, log.txt)")
    p.add_argument("--seeds", default="0,1,2", help="training seeds, comma separated")
    p.add_argument("--steps", type=int, default=600, help="optimiser steps per arm and seed")
    p.add_argument("--residual", type=int, default=1, help="residual PoseNets of the residual arms")
    p.add_argument("--arms", default=",".join(DEFAULT_ARMS), help=f"arms to run, comma separated, of {', '.join(ARMS)}")
    p.add_argument("--spoil-deg", type=float, default=SPOIL_DEG, help="the spoiled arms' initial rotation error, deg")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides")
    p.add_argument("--ship", default=None, help="also copy results.json, command.txt and log.txt into this folder")
    a = p.parse_args(argv)
    seeds, arms = parse_seeds(a.seeds), [x.strip() for x in a.arms.split(",") if x.strip()]
    if a.steps < 1 or a.residual < 1 or not arms or any(x not in ARMS for x in arms):
        raise ValueError(f"--steps and --residual must be >= 1 and --arms a list of {tuple(ARMS)}; got {a.steps}, "
                         f"{a.residual}, {a.arms!r}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = []

    def log(msg):
        print(msg, flush=True)
        lines.append(msg)
    command = "python -m mi_lib.experiments.rp_controlled " + " ".join(shlex.quote(x) for x in
                                                                         (sys.argv[1:] if argv is None else argv))
    if not a.spoil_deg > 0:
        raise ValueError(f"--spoil-deg must be > 0; got {a.spoil_deg}")
    runs = _run_all(out, seeds, arms, a.steps, a.residual, a.set, log, a.spoil_deg)
    summary = summarize(runs)
    log(format_summary(summary))
    first = runs[str(seeds[0])][arms[0]]
    cfg = study_config(DEFAULT_ARMS[0], a.residual, overrides=a.set)
    ref = {}
    for split in ("train", "test"):
        ds, _, sel = _pairs(cfg, split, TOP_FRACTION)
        ref[split] = reference_photometric(PairSubset(ds, sel["indices"]), cfg)
        log(f"{split} photometric term: GT pose {ref[split]['gt_pose']:.4f}, identity {ref[split]['identity']:.4f}; "
            f"the arms' last logged training loss " + ", ".join(
                f"{arm} {np.mean([runs[str(s)][arm]['log'][-1]['photometric'] for s in seeds]):.4f}" for arm in arms))
    results = {"command": command, "steps": a.steps, "num_residual": a.residual, "seeds": seeds, "arms": arms,
               "criterion": {"rule": f"top {TOP_FRACTION:.4f} of the samples by the mean GT rotation angle of their "
                             f"two sources (world seed 0; test = the unseen test rooms)", **first["criterion"]},
               "study_switches": {**STUDY, "arms": ARMS, "lr": 1e-3, "lr_decay": "x0.1 from 75 % of the steps",
                              "spoil_deg": a.spoil_deg},
               "config": config_to_dict(cfg), "reference_photometric": ref, "runs": runs, "summary": summary}
    write_text(out / "results.json", json.dumps(results, indent=1))
    write_text(out / "command.txt", command + "\n")
    write_text(out / "log.txt", "\n".join(lines) + "\n")
    if a.ship:
        log(f"shipped {', '.join(str(x) for x in ship(out, Path(a.ship)))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluation with the paper's protocol (Sec. 4): per-image median scaling, depth caps and crops per dataset, the
metrics table in the paper's layout, pose evaluation (ATE, RPE m, RPE deg; appendix "Odometry Evaluation").

``python -m mi_lib.evaluate --checkpoint runs/x/last.pt --data synthetic [--root DIR] [--out DIR]`` (default
``--out``: ``runs/eval/<run>`` under the working directory, never beside the checkpoint, which may lie in the package)
prints the depth table beside the paper's rows; for 7-Scenes also per scene beside Table 5; ``--data euroc --split
odometry`` prints ATE / RPE per sequence (V1_03, V2_01) beside Table 7. NYUv2's test protocol: ``--crop bian``
(default) or ``p2net``, ``--input-crop edge`` (the training crop, default with bian), ``eval`` (P2Net's: the crop
itself, default with p2net) or ``none`` (SC-Depth's whole image); :mod:`mi_lib.data.registry` says which public code
does what.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Subset
from tqdm.auto import tqdm

from mi_lib.cli import description, user_errors
from mi_lib.data.registry import EvalProtocol, get_protocol, PAPER_ROWS, PAPER_TABLES
from mi_lib.evaluate.metrics import (average_errors, compute_ate, compute_rpe, evaluate_depth,
                                     relative_poses_to_trajectory)

from mi_lib.checkpoint import load_model
from mi_lib.config.loading import apply_overrides, unaugmented
from mi_lib.data.geo_pose import attach_pose_table
from mi_lib.data.io import check_writable
from mi_lib.data.loader import make_dataset
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.evaluate.figures import save_depth_figures
__all__ = ["validate", "Protocol", "protocol_for", "evaluate_depth_model", "SCALINGS", "evaluate_scaled", "synthetic_pose_sequences", "evaluate_poses",
           "format_table", "main",
           "TABLE_COLUMNS", "default_out"]

TABLE_COLUMNS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")


#: the one protocol type (caps, crop at 640x480, median scaling): :class:`mi_lib.data.registry.EvalProtocol`
Protocol = EvalProtocol


def protocol_for(name: str, crop: str | None = None, input_crop: str | None = None) -> Protocol:
    """The evaluation protocol of ``--data name`` (:func:`mi_lib.data.registry.get_protocol`; synthetic: caps
    0.1-20 m; NYUv2: ``crop`` "bian" | "p2net", ``input_crop`` "edge" | "eval" | "none", the region of the test
    image fed to the network)."""
    return get_protocol(name, crop, input_crop)


def _check_input_region(dataset, protocol: Protocol) -> None:
    """ValueError when ``dataset`` feeds another input region than ``protocol`` maps its crop into (a NYUv2 test
    set built for one protocol, scored under another)."""
    region = getattr(dataset, "input_crop", None)
    if region is not None and protocol.input_crop is not None and tuple(region) != tuple(protocol.input_crop):
        raise ValueError(f"the dataset feeds the region {tuple(region)} of each test image, the protocol expects "
                         f"{tuple(protocol.input_crop)}: build it with make_dataset(cfg, split, protocol=protocol)")


@torch.no_grad()
def evaluate_depth_model(model, dataset, protocol: Protocol | None = None, device="cpu", max_samples: int = 0,
                         batch_size: int = 4, progress: bool = True, keep_predictions: int = 0,
                         scale: float | None = None, constant: float | None = None) -> dict:
    """Depth metrics of ``model`` on every sample with "depth_gt" (metres), and the constant-depth reference.

    Predictions are upsampled (bilinear) to the GT size; crops given at 640x480 are mapped onto it
    (:meth:`Protocol.crop_at`: into the protocol's ``input_crop`` region, which must be the one ``dataset`` feeds).
    ``scale``: score ``scale`` x the prediction, without per-image median scaling (1.0: the depth as predicted, in
    metres; None: the protocol's per-image median scaling). ``constant``: the constant reference at that depth,
    unscaled (None: a constant median scaled per image, the strongest constant).
    Returns {"model": mean errors, "constant_depth": mean errors of the constant prediction,
    "ratios": per-image median ratios (1 with ``scale``), "constant_ratios": each image's GT median, "n": images,
    "predictions": first ``keep_predictions`` (image, pred, gt), "per_image" / "per_image_constant": each image's
    errors, "scenes": each image's scene}.
    """
    protocol = protocol or Protocol()
    _check_input_region(dataset, protocol)
    model = model.to(device).eval()
    n = len(dataset) if max_samples <= 0 else min(max_samples, len(dataset))
    errs, const, ratios, const_ratios, kept, scenes = [], [], [], [], [], []
    lo, hi = protocol.min_depth, protocol.max_depth
    for start in tqdm(range(0, n, batch_size), desc="evaluate", disable=not progress, leave=False):
        samples = [dataset[i] for i in range(start, min(n, start + batch_size))]
        img = torch.stack([s[("color", 0, 0)] for s in samples]).to(device)
        pred = model.predict_depth(img).cpu()
        for s, p, im in zip(samples, pred, img.cpu()):
            gt = s.get("depth_gt_full", s["depth_gt"])[0]  # native resolution when the loader keeps it
            p = F.interpolate(p[None], gt.shape, mode="bilinear", align_corners=False)[0, 0]
            crop = protocol.crop_at(*gt.shape)
            if scale is None:
                e, r = evaluate_depth(gt, p, lo, hi, crop, protocol.median_scaling)
            else:
                e, r = evaluate_depth(gt, p * scale, lo, hi, crop, False)[0], float(scale)
            c, rc = evaluate_depth(gt, torch.ones_like(p), lo, hi, crop, True)  # rc: the image's GT median
            if constant is not None:
                c = evaluate_depth(gt, torch.full_like(p, float(constant)), lo, hi, crop, False)[0]
            errs.append(e), const.append(c), ratios.append(r), const_ratios.append(rc), scenes.append(s.get("scene"))
            if len(kept) < keep_predictions:
                kept.append((im.permute(1, 2, 0).numpy(), (p * r).numpy(), gt.numpy()))
    if not errs:
        raise ValueError("the evaluation set has no samples with ground-truth depth")
    return {"model": average_errors(errs), "constant_depth": average_errors(const), "ratios": ratios, "n": len(errs),
            "constant_ratios": const_ratios, "predictions": kept, "per_image": errs, "per_image_constant": const,
            "scenes": scenes}


#: ``--scaling``: per-image median scaling (Sec. 4's protocol), none (the depth as predicted: metric only if the
#: model is), global (one scale for the whole split: the median of the per-image ratios)
SCALINGS = ("median", "none", "global")


def evaluate_scaled(model, dataset, protocol: Protocol, scaling: str = "median", **kw) -> dict:
    """:func:`evaluate_depth_model` under ``scaling`` (:data:`SCALINGS`). For "none" and "global" a first pass
    measures the per-image ratios: the result holds the median-scaled errors too ("model_median"), "scale" (the
    factor applied: 1 or the median ratio) and a constant reference at the split's median GT depth, unscaled."""
    if scaling not in SCALINGS:
        raise ValueError(f"scaling must be one of {', '.join(SCALINGS)}; got {scaling!r}")
    first = evaluate_depth_model(model, dataset, protocol, **kw)
    if scaling == "median":
        return {**first, "scaling": "median", "scale": None}
    g = 1.0 if scaling == "none" else float(np.median(first["ratios"]))
    res = evaluate_depth_model(model, dataset, protocol, scale=g, constant=float(np.median(first["constant_ratios"])),
                               **kw)
    return {**res, "scaling": scaling, "scale": g, "model_median": first["model"],
            "constant_median": first["constant_depth"]}


def per_scene_errors(res: dict) -> dict:
    """:func:`evaluate_depth_model`'s per-image errors averaged per scene: {scene: mean errors}, the scene being the
    first part of each sample's "scene" ("chess/seq-03" -> "chess"), in order of first appearance (Table 5)."""
    groups: dict = {}
    for e, sc in zip(res["per_image"], res["scenes"]):
        groups.setdefault(str(sc).split("/")[0], []).append(e)
    return {sc: average_errors(es) for sc, es in groups.items()}


def seven_scenes_rows(res: dict, name: str) -> dict:
    """Table 5 rows: per scene, this model's errors and the paper's MonoIndoor before / after fine-tuning."""
    rows = {}
    for sc, e in per_scene_errors(res).items():
        rows[f"{sc}: {name}"] = e
        for ft in ("before", "after"):
            paper = PAPER_TABLES["7scenes"].get(f"{sc} MonoIndoor {ft} FT")
            if paper:
                rows[f"{sc}: paper MonoIndoor, {ft} FT"] = paper
    return rows


def odometry_rows(model, dataset, name: str, device="cpu") -> dict:
    """Table 7 rows: per sequence of ``dataset`` (samples with frame ids (0, 1) in order, grouped by "scene"), ATE
    and RPE (:func:`evaluate_poses`), then the paper's Monodepth2 and MonoIndoor rows for that sequence."""
    seqs: dict = {}
    for i in range(len(dataset)):
        s = dataset[i]
        seqs.setdefault(str(s.get("scene")), []).append(s)
    rows = {}
    for sc, samples in seqs.items():
        rows[f"{sc}: {name}"] = evaluate_poses(model, [samples], device)
        short = "_".join(sc.split("_")[:2])  # "V1_03_difficult" -> "V1_03"
        for method in ("Monodepth2", "MonoIndoor"):
            if f"{short} {method}" in PAPER_TABLES["euroc_odometry"]:
                rows[f"{short}: paper {method}"] = PAPER_TABLES["euroc_odometry"][f"{short} {method}"]
    return rows


def synthetic_pose_sequences(cfg, num_scenes: int = 2, frames: int = 12, split: str = "test") -> list:
    """Short synthetic sequences for :func:`mi_lib.evaluate.protocols.evaluate_poses`: per scene, the list of consecutive
    samples with frame ids (0, 1) (sample j's target is frame j), at the model's resolution, trajectory mode and
    trajectory parameters (``cfg.data.extra``, e.g. the recipe's ``stride: 1``: the motion per frame it trained on).
    With ``model.recipe.pose_init = "geometry"`` the samples carry the geometric initial pose ("T_geo", 1), as the
    model trained on (:func:`mi_lib.data.geo_pose.attach_pose_table`)."""
    ds = SyntheticDataset(split=split, num_scenes=num_scenes, frames_per_scene=frames, height=cfg.data.height,
                          width=cfg.data.width, mode=cfg.data.mode, frame_ids=(0, 1), seed=cfg.world_seed,
                          **dict(cfg.data.extra or {}))
    if cfg.model.recipe.pose_init == "geometry":
        attach_pose_table(ds, cfg.model.recipe.pose_init_upscale, cfg.train.known_speed or None)
    n = ds.targets_per_scene
    return [[ds[i * n + j] for j in range(n)] for i in range(num_scenes)]


@torch.no_grad()
def evaluate_poses(model, sequences, device="cpu") -> dict:
    """Frame-to-frame odometry on sequences of samples with frame ids (0, +1) and ("T_gt", 1).

    ``sequences``: list of lists of consecutive samples (sample j's target is frame j of the sequence). The
    predicted ``T_src_tgt`` for the next frame is ``T_c(j+1)_cj``; chaining ``T_w_c(j+1) = T_w_cj @ inv(T)`` gives
    trajectories for ATE (Sim(3)-aligned, the monocular scale is unknown) and RPE (with the per-sequence scale).
    A model whose initial pose is geometric (``model.recipe.pose_init = "geometry"``) starts from each sample's
    ("T_geo", 1) (:func:`synthetic_pose_sequences` attaches them), as in training.
    """
    model = model.to(device).eval()
    geometric = model.config.recipe.pose_init == "geometry"
    rows = []
    for seq in sequences:
        rel_gt, rel_pr = [], []  # T_src_tgt of (target j, source j + 1) = T_c(j+1)_cj
        for s in seq:
            batch = {k: v[None].to(device) for k, v in s.items() if isinstance(v, torch.Tensor)}
            d = model.depth_forward(batch[("color", 0, 0)])[("depth", 0, 0)]
            if geometric and ("T_geo", 1) not in batch:
                raise ValueError("a model with model.recipe.pose_init = 'geometry' needs the samples' ('T_geo', 1): "
                                 "build the sequences with synthetic_pose_sequences(cfg) of the model's config")
            init = {"init": batch[("T_geo", 1)]} if geometric else {}
            out = model.pose_net(batch[("color", 0, 0)], batch[("color", 1, 0)], torch.tensor([True], device=device),
                                 d, batch[("K", 0)], batch[("inv_K", 0)], **init)
            rel_gt.append(batch[("T_gt", 1)][0].double().cpu().numpy())
            rel_pr.append(out["T"][0].double().cpu().numpy())
        gt, pr = relative_poses_to_trajectory(rel_gt), relative_poses_to_trajectory(rel_pr)  # (N+1, 4, 4)
        ate = compute_ate(gt[:, :3, 3], pr[:, :3, 3], align="sim3")
        rpe_m, rpe_deg = compute_rpe(gt, pr, align_scale=True)
        rows.append({"ate": ate, "rpe_m": rpe_m, "rpe_deg": rpe_deg})
    return {k: float(np.mean([r[k] for r in rows])) for k in ("ate", "rpe_m", "rpe_deg")}


def format_table(rows: dict, columns=TABLE_COLUMNS, title: str = "") -> str:
    """Rows {name: {metric: value}} as a fixed-width table in the paper's column order."""
    names = {"abs_rel": "AbsRel", "sq_rel": "SqRel", "rmse": "RMS", "rmse_log": "RMSlog", "a1": "d1", "a2": "d2",
             "a3": "d3", "ate": "ATE(m)", "rpe_m": "RPE(m)", "rpe_deg": "RPE(deg)"}
    w = max([len(r) for r in rows] + [10])
    lines = [title] if title else []
    lines.append(f"{'':{w}} " + " ".join(f"{names.get(c, c):>8}" for c in columns))
    for r, vals in rows.items():
        lines.append(f"{r:{w}} " + " ".join(f"{vals[c]:8.3f}" if c in vals else f"{'-':>8}" for c in columns))
    return "\n".join(lines)


def write_json(obj, path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    os.replace(tmp, path)


def default_out(checkpoint) -> Path:
    """``evaluate``'s folder without ``--out``: ``runs/eval/<run>`` relative to the working directory, ``<run>`` the
    checkpoint's folder name (plus ``_<stem>`` unless it is last.pt / model.pt). Never beside the checkpoint: the
    shipped ones lie inside the installed package (mi_lib/checkpoints/<name>/model.pt -> runs/eval/<name>)."""
    p = Path(checkpoint).resolve()
    run = p.parent.name if p.stem in ("last", "model") else f"{p.parent.name}_{p.stem}"
    return Path("runs") / "eval" / run


def _check_counts(a) -> None:
    """ValueError for a negative ``--max-samples`` (0 means all) or ``--figures``."""
    for flag, value in (("--max-samples", a.max_samples), ("--figures", a.figures)):
        if value < 0:
            raise ValueError(f"{flag} must be >= 0{' (0: every sample)' if flag == '--max-samples' else ''}; "
                             f"got {value}")


def _print_depth(cfg, split: str, res: dict, protocol: Protocol) -> dict:
    """The depth table beside the paper's rows (per scene for 7-Scenes, Table 5); returns metrics.json's content
    (with the protocol: crop and input region at 640x480, None = none / the whole frame)."""
    scaling = res.get("scaling", "median")
    rows = {cfg.preset: res["model"], "constant_depth": res["constant_depth"]}
    if scaling != "median":  # the median-scaled figures beside: how much of the error is the scale
        rows.update({f"{cfg.preset} (median-scaled)": res["model_median"],
                     "constant_depth (median-scaled)": res["constant_median"]})
    rows.update({f"paper: {name}": vals for name, vals in PAPER_ROWS.get(cfg.data.name, {}).items()})
    how = {"median": "median-scaled", "none": "no scaling (as predicted; constant at the split's median GT depth)",
           "global": f"one global scale x{res.get('scale') or 1:.3f} (constant at the split's median GT depth)"}
    print(format_table(rows, title=f"{cfg.data.name} {split}, {res['n']} images, {how[scaling]} ({protocol.note})"))
    out = {cfg.preset: res["model"], "constant_depth": res["constant_depth"], "n": res["n"], "scaling": scaling,
           "protocol": {"note": protocol.note, "crop": protocol.crop, "input_crop": protocol.input_crop}}
    if scaling != "median":
        out.update({"scale": res["scale"], f"{cfg.preset} (median-scaled)": res["model_median"],
                    "constant_depth (median-scaled)": res["constant_median"]})
    if cfg.data.name == "7scenes":
        scenes = seven_scenes_rows(res, cfg.preset)
        print(format_table(scenes, ("abs_rel", "a1"), title="\nTable 5, per scene (paper: after fine-tuning on "
                                                               "7-Scenes from the NYUv2 model)"))
        out["per_scene"] = per_scene_errors(res)
    return out


def _evaluate(a, model, cfg, out: Path) -> int:
    """Depth (``--split train | val | test``) or odometry (``--split odometry``, EuRoC: Table 7) -> files in ``out``."""
    if a.split == "odometry":
        ds = make_dataset(cfg, "odometry", depth=False)  # poses only: no GT depth to render
        rows = odometry_rows(model, ds, cfg.preset)
        print(format_table(rows, ("ate", "rpe_m", "rpe_deg"), title=f"{cfg.data.name} odometry, frame to frame "
                           "(Table 7: ATE Sim(3)-aligned, RPE with the per-sequence scale)"))
        write_json(rows, out / "odometry.json")
        print(f"wrote {out / 'odometry.json'}")
        return 0
    protocol = protocol_for(cfg.data.name, a.crop, a.input_crop)
    ds = make_dataset(cfg, a.split, depth=True, protocol=protocol)  # GT depth even on the train split
    res = evaluate_scaled(model, ds, protocol, a.scaling, max_samples=a.max_samples, keep_predictions=a.figures)
    write_json(_print_depth(cfg, a.split, res, protocol), out / "metrics.json")
    if res["predictions"]:
        save_depth_figures(res["predictions"], out / "figures")
    print(f"wrote {out / 'metrics.json'}" + (f" and {out / 'figures'}" if res["predictions"] else ""))
    return 0


def validate(model, dataset, device, max_samples: int = 16, max_depth: float = 20.0) -> dict:
    """Mean abs_rel / rmse / a1 (prefixed ``val_``) of ``model`` on up to ``max_samples`` samples with depth_gt,
    evenly spaced over the split (so every validation room is seen, not only the first)."""
    n = len(dataset)
    if 0 < max_samples < n:
        dataset = Subset(dataset, [i * n // max_samples for i in range(max_samples)])
    was_training = model.training
    try:
        res = evaluate_depth_model(model, dataset, Protocol(0.1, max_depth), device, progress=False)
    except (KeyError, ValueError):  # no ground truth in this dataset: nothing to report
        return {}
    finally:
        model.train(was_training)
    return {f"val_{k}": round(v, 5) for k, v in res["model"].items() if k in ("abs_rel", "rmse", "a1")}


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.evaluate", description=description(__doc__))
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", default=None, help="dataset name (default: the checkpoint's)")
    p.add_argument("--root", default=None)
    p.add_argument("--split", default="test", help="test (default), val, train; odometry: EuRoC ATE / RPE (Table 7)")
    p.add_argument("--max-samples", type=int, default=0, help="images to score (0: the whole split)")
    p.add_argument("--out", default=None, help="folder for metrics.json and figures (default: runs/eval/<run>)")
    p.add_argument("--figures", type=int, default=4, help="qualitative figures to write")
    p.add_argument("--crop", default=None, choices=("bian", "p2net"),
                   help="NYUv2 evaluation crop: bian (default; Bian et al. / SC-Depth, the paper's) or p2net")
    p.add_argument("--input-crop", default=None, choices=("edge", "eval", "none"),
                   help="NYUv2 test input region: edge (the training crop; default with bian), eval (the crop "
                        "itself: P2Net, default with p2net), none (the whole image: SC-Depth)")
    p.add_argument("--scaling", default="median", choices=SCALINGS,
                   help="median (per image, the paper's protocol; default), none (the depth as predicted, metres), "
                        "global (one scale for the split); none and global print the median-scaled rows beside")
    a = p.parse_args(argv)
    _check_counts(a)
    model, cfg = load_model(a.checkpoint)
    out = check_writable(a.out or default_out(a.checkpoint), "--out folder")
    if a.data:
        apply_overrides(cfg, {"data.name": a.data})
    if a.root:
        apply_overrides(cfg, {"data.root": a.root})
    cfg = unaugmented(cfg)  # evaluate on the frames as they are
    return _evaluate(a, model, cfg, out)


if __name__ == "__main__":
    sys.exit(main())

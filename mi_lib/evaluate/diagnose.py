"""Does a trained model learn from the image? The diagnostics of issue 34, for any checkpoint, each number next to
the reference it has to beat: ``python -m mi_lib.evaluate.diagnose CHECKPOINT [--split test]``.

On the model's own world (the checkpoint's config; the synthetic world by default), the test split:

* **depth** (Sec. 4.1's protocol: AbsRel, median scaled per image; also without it: as predicted, the metric
  AbsRel, and with one dataset-level scale) next to a constant depth and the **layout
  prior**, the training split's mean relative depth map, one map for every image
  (:func:`mi_lib.experiments.upper_bound.layout_prior`); a row that does not beat the layout prior ignores its input;
* **input dependence**: the per-pixel spread across the test images of the median-normalised prediction, over the
  same of the GT depth (0: one map for every image; 1: as varied as the rooms);
* **sigmoid use**: the 5-95 % range of the decoder's sigma (Eq. 8, or the relative depth's sigmoid with DF) and
  the share of pixels within 0.01 of either end (saturated);
* **pose** (Sec. 3.3, Eq. 12-15): the geodesic rotation error of the final pose, and of the initial PoseNet's with
  residual stages, next to the GT inter-frame rotation, which is the error of predicting no motion (the identity);
  the cosine between the predicted and GT translation directions;
* **photometric loss** (Eq. 3 with the per-pixel minimum and auto-mask, Eq. 1; GT poses, scale 0) of the predicted
  depth, of the layout prior and of the constant over that of the GT depth: how far the depth is from what the
  images can teach;
* **scale S** (Sec. 3.2, DF models): Spearman with the GT median depth and its 5-95 % span.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from mi_lib import geometry, losses
from mi_lib.checkpoint import load_model, shipped_checkpoint
from mi_lib.cli import description, user_errors
from mi_lib.config.loading import apply_overrides, unaugmented
from mi_lib.data.loader import make_dataset
from mi_lib.evaluate.metrics import average_errors, evaluate_depth
from mi_lib.evaluate.protocols import evaluate_depth_model, protocol_for
from mi_lib.model import gt_poses

__all__ = ["LayoutPrior", "layout_prior", "config_layout_prior", "spearman", "scale_vs_room", "input_dependence", "sigmoid_use", "pose_errors",
           "photometric_ratio", "median_scaled", "metric_errors", "diagnose",
           "format_diagnosis", "main"]


# ---- the references a prediction must beat, and S against the room
class LayoutPrior(torch.nn.Module):
    """A second trivial reference: one fixed relative-depth map for every image (the training set's layout).

    ``predict_depth(images (B, 3, H, W)) -> (B, 1, H, W)``, the map resized to the images' size (bilinear). Under
    median scaling it beats the constant only when the views share a layout (floor near at the bottom, ...).
    """

    def __init__(self, rel_depth: torch.Tensor):
        super().__init__()
        self.register_buffer("rel_depth", rel_depth.reshape(1, 1, *rel_depth.shape[-2:]))  # (1, 1, H, W)

    @torch.no_grad()
    def predict_depth(self, images: torch.Tensor) -> torch.Tensor:
        m = torch.nn.functional.interpolate(self.rel_depth, images.shape[-2:], mode="bilinear", align_corners=False)
        return m.to(images).expand(len(images), -1, -1, -1)


def layout_prior(dataset, min_depth: float = 0.1, max_depth: float = 20.0, max_samples: int = 512) -> LayoutPrior:
    """The per-pixel geometric mean of depth / median depth over up to ``max_samples`` items of ``dataset``
    (spread over it; "depth_gt" (1, H, W) metres, pixels outside (min_depth, max_depth) left out)."""
    n = len(dataset)
    idx = range(n) if n <= max_samples else (torch.arange(max_samples) * n // max_samples).tolist()
    logsum, count = None, None
    for i in idx:
        gt = dataset[i]["depth_gt"][0]  # (H, W) metres
        ok = (gt > min_depth) & (gt < max_depth)
        if not ok.any():
            continue
        e = torch.where(ok, (gt.clamp_min(min_depth) / gt[ok].median()).log(), torch.zeros_like(gt))  # (H, W)
        logsum = e if logsum is None else logsum + e
        count = ok.float() if count is None else count + ok.float()
    if logsum is None:
        raise ValueError("layout_prior: the dataset has no valid ground-truth depth")
    return LayoutPrior((logsum / count.clamp_min(1)).exp())  # pixels never valid: relative depth 1


def config_layout_prior(cfg) -> LayoutPrior:
    """:func:`layout_prior` of ``cfg``'s training split as the frames are (un-augmented: a flip would mirror the
    map), with its GT depth, between the protocol's depth caps."""
    proto = protocol_for(cfg.data.name)
    return layout_prior(make_dataset(unaugmented(cfg), "train", depth=True), proto.min_depth, proto.max_depth)


def spearman(a, b) -> float:
    """Spearman rank correlation of two 1-D sequences (average ranks for ties); nan for fewer than 2 values or a
    constant input."""
    from scipy.stats import spearmanr
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if len(a) < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


@torch.no_grad()
def scale_vs_room(model, dataset, min_depth: float = 0.1, max_depth: float = 20.0, max_samples: int = 0,
                  batch_size: int = 8, progress: bool = True, every: int = 1) -> dict:
    """S against the room on ``dataset`` (samples with ("color", 0, 0) and "depth_gt", metres), every ``every``-th
    item (up to ``max_samples`` of them, 0 = all).

    Returns {"S" (N,) metres or None without a scale net, "gt_median" (N,) metres, "ratios" (N,) per-image
    median-scaling ratios, "spearman" S vs GT median, "span" max(S)/min(S), "consistency" std(log ratios),
    "global_ratio" median of the ratios, "per_image" errors with per-image median scaling, "global" errors with
    the one global ratio, "n"}.
    """
    model = model.eval()
    idx = list(range(0, len(dataset), max(1, int(every))))
    idx = idx if max_samples <= 0 else idx[:max_samples]
    S, med, ratios, preds, gts = [], [], [], [], []
    for start in tqdm(range(0, len(idx), batch_size), desc="scale report", disable=not progress, leave=False):
        samples = [dataset[i] for i in idx[start:start + batch_size]]
        img = torch.stack([s[("color", 0, 0)] for s in samples])  # (b, 3, H, W)
        out = model.depth_forward(img)
        depth = out[("depth", 0, 0)]  # (b, 1, H, W) metres
        if "scale" in out:
            S.extend(out["scale"][:, 0].tolist())
        for s, p in zip(samples, depth):
            gt = s.get("depth_gt_full", s["depth_gt"])[0]  # (H0, W0)
            p = F.interpolate(p[None], gt.shape, mode="bilinear", align_corners=False)[0, 0]
            valid = (gt > min_depth) & (gt < max_depth)
            med.append(float(gt[valid].median()))
            ratios.append(evaluate_depth(gt, p, min_depth, max_depth, None, True)[1])
            preds.append(p), gts.append(gt)
    if not gts:
        raise ValueError("the dataset has no samples with ground-truth depth")
    ratios = np.asarray(ratios)
    g = float(np.median(ratios))
    per_image = average_errors([evaluate_depth(t, p, min_depth, max_depth, None, True)[0] for p, t in zip(preds, gts)])
    glob = average_errors([evaluate_depth(t, p * g, min_depth, max_depth, None, False)[0] for p, t in zip(preds, gts)])
    S = np.asarray(S) if S else None
    return {"S": S, "gt_median": np.asarray(med), "ratios": ratios, "n": len(gts),
            "spearman": spearman(S, med) if S is not None else float("nan"),
            "span": float(S.max() / max(S.min(), 1e-9)) if S is not None else float("nan"),
            "consistency": float(np.std(np.log(ratios))), "global_ratio": g, "per_image": per_image, "global": glob}


def _batches(dataset, n: int, batch_size: int = 8):
    """Stacked batches of the first ``n`` items of ``dataset`` (every key of the common sample layout)."""
    for start in range(0, n, batch_size):
        items = [dataset[i] for i in range(start, min(n, start + batch_size))]
        yield {k: torch.stack([it[k] for it in items]) for k in items[0] if torch.is_tensor(items[0][k])}


def input_dependence(preds: torch.Tensor, gts: torch.Tensor, min_depth: float, max_depth: float) -> float:
    """preds, gts (N, H, W) metres -> mean per-pixel std over the N images of depth / median (valid pixels of every
    image), predicted over GT. 0 when the model puts out one map (up to scale) for every image."""
    valid = ((gts > min_depth) & (gts < max_depth)).all(0)  # (H, W) valid in every image
    if valid.sum() < 2 or len(preds) < 2:
        return float("nan")

    def spread(d):  # (N, H, W) -> mean over the valid pixels of the std over images of d / median(d)
        v = d[:, valid]  # (N, P)
        return float((v / v.median(dim=1, keepdim=True).values).std(0).mean())

    return spread(preds.double()) / max(spread(gts.double()), 1e-12)


def sigmoid_use(sigmas: torch.Tensor, eps: float = 0.01) -> dict:
    """sigma (any shape) in [0, 1] -> {"p05", "p95" (quantiles), "saturated" (share within ``eps`` of 0 or 1)}."""
    s = sigmas.flatten().double()
    q = torch.quantile(s[torch.randperm(len(s), generator=torch.Generator().manual_seed(0))[:100_000]],
                       torch.tensor([0.05, 0.95], dtype=torch.float64))
    return {"p05": float(q[0]), "p95": float(q[1]), "saturated": float(((s < eps) | (s > 1 - eps)).double().mean())}


def pose_errors(T_pred: torch.Tensor, T_gt: torch.Tensor) -> dict:
    """T_src_tgt (N, 4, 4) predicted and GT -> {"rot_err_deg" mean geodesic error, "gt_rot_deg" mean GT rotation
    (= the identity pose's error), "trans_cos" mean cosine of the translation directions}."""
    Tp, Tg = T_pred.double(), T_gt.double()
    err = geometry.rotation_angle_deg(torch.linalg.inv(Tg) @ Tp)  # (N,) angle of R_gt^T R_pred
    tp, tg = Tp[:, :3, 3], Tg[:, :3, 3]
    cos = (tp * tg).sum(1) / (tp.norm(dim=1) * tg.norm(dim=1)).clamp_min(1e-12)
    return {"rot_err_deg": float(err.mean()), "gt_rot_deg": float(geometry.rotation_angle_deg(Tg).mean()),
            "trans_cos": float(cos.mean())}


def photometric_ratio(batch: dict, depth: torch.Tensor, frame_ids=(0, -1, 1)) -> float:
    """Eq. 3 minimum reprojection with auto-mask (Eq. 1) of ``depth`` (B, 1, H, W) under the batch's GT poses, at
    scale 0: the mean per-pixel loss (no noise on the identity errors)."""
    target, K, inv_K = batch[("color", 0, 0)], batch[("K", 0)], batch[("inv_K", 0)]
    T = gt_poses(batch, frame_ids)
    warped = [geometry.warp(batch[("color", f, 0)], depth, T[f], K, inv_K)[0] for f in T]
    reproj = torch.cat([losses.photometric_error(w, target) for w in warped], 1)  # (B, n_src, H, W)
    identity = torch.cat([losses.photometric_error(batch[("color", f, 0)], target) for f in T], 1)
    loss, _ = losses.min_reprojection(reproj, identity, automask=True, noise=0.0)
    return float(loss.mean())


def median_scaled(depth: torch.Tensor, gt: torch.Tensor, min_depth: float = 0.1, max_depth: float = 20.0):
    """depth (B, 1, H, W) times each image's median GT over its median prediction (valid GT pixels): the
    evaluation's median scaling, so a warp with the metric GT poses sees the prediction at the room's scale."""
    valid = (gt > min_depth) & (gt < max_depth)
    r = [g[v].median() / d[v].median() for d, g, v in zip(depth, gt, valid)]
    return depth * torch.stack(r).view(-1, 1, 1, 1)


def metric_errors(pred: torch.Tensor, gt: torch.Tensor, ratios, min_depth: float, max_depth: float,
                  crop=None) -> dict:
    """AbsRel without per-image median scaling: preds, gts (N, H, W) metres of one size; ``ratios`` the per-image
    median ratios median(gt) / median(pred); ``crop`` (y0, y1, x0, x1) at that size or None. {"abs_rel_metric": as
    predicted (scale 1), "abs_rel_global": times one dataset-level scale, the median of the ratios,
    "scale_ratio_median": that scale (1: metric)}."""
    g = float(np.median(np.asarray(ratios, dtype=np.float64)))
    out = {}
    for name, k in (("abs_rel_metric", 1.0), ("abs_rel_global", g)):
        errs = [evaluate_depth(t, p * k, min_depth, max_depth, crop, False)[0]["abs_rel"] for p, t in zip(pred, gt)]
        out[name] = float(np.mean(errs))
    out["scale_ratio_median"] = g
    return out


@torch.no_grad()
def _collect(model, prior, test, n: int, min_depth: float, max_depth: float) -> dict:
    """One pass over the first ``n`` test items: predictions, sigmas, GT, poses and each batch's Eq. 3 losses of
    the prediction, the GT, the layout prior and the constant (each median scaled per image)."""
    out = {k: [] for k in ("pred", "gt", "sigma", "T", "T_init", "T_gt", "batch")}
    out["loss"] = {k: [] for k in ("model", "gt", "layout_prior", "constant")}
    sources = model.frame_ids[1:]
    for batch in _batches(test, n):
        # a split without source frames or GT poses (NYUv2's labelled test images): depth diagnostics only
        paired = all(("color_aug", f, 0) in batch and ("T_gt", f) in batch for f in sources)
        o = model(batch, compute_source_depth=False) if paired else model.depth_forward(batch[("color", 0, 0)])
        depth, gt = o[("depth", 0, 0)], batch["depth_gt"]  # (b, 1, H, W)
        out["pred"].append(depth[:, 0]), out["gt"].append(gt[:, 0]), out["sigma"].append(o[("disp", 0)])
        out["batch"].append(len(depth))
        if not paired:
            continue
        for f in sources:
            out["T"].append(o[("T", f)]), out["T_init"].append(o[("T_init", f)]), out["T_gt"].append(batch[("T_gt", f)])
        maps = {"model": depth, "gt": gt.clamp_min(min_depth), "constant": torch.ones_like(depth),
                "layout_prior": prior.predict_depth(batch[("color", 0, 0)])}
        for k, d in maps.items():
            d = d if k == "gt" else median_scaled(d, gt, min_depth, max_depth)
            out["loss"][k].append(photometric_ratio(batch, d, model.frame_ids))
    return out


def diagnose(model, cfg, split: str = "test", max_samples: int = 0, progress: bool = False, prior=None) -> dict:
    """Every diagnostic of the module docstring for ``model`` (trained with ``cfg``) on ``split``, as a dict (also
    the full errors of the model, the layout prior and the constant: "errors", "errors_layout_prior",
    "errors_constant"). ``prior``: a layout prior already made from ``cfg``'s training split (several models of one
    world share it)."""
    cfg = unaugmented(cfg)  # the frames as they are (the training split feeds the layout prior)
    proto = protocol_for(cfg.data.name)
    test = make_dataset(cfg, split, depth=True)
    n = len(test) if max_samples <= 0 else min(max_samples, len(test))
    prior = prior or config_layout_prior(cfg)
    res = evaluate_depth_model(model, test, proto, max_samples=n, progress=progress)
    res_prior = evaluate_depth_model(prior, test, proto, max_samples=n, progress=False)
    c = _collect(model.eval(), prior, test, n, proto.min_depth, proto.max_depth)
    pred, gt = torch.cat(c["pred"]), torch.cat(c["gt"])
    rep = {"n": n, "abs_rel": res["model"]["abs_rel"], "abs_rel_constant": res["constant_depth"]["abs_rel"],
           "abs_rel_layout_prior": res_prior["model"]["abs_rel"], "errors": res["model"],
           "errors_layout_prior": res_prior["model"], "errors_constant": res["constant_depth"],
           "input_dependence": input_dependence(pred, gt, proto.min_depth, proto.max_depth),
           "sigmoid": sigmoid_use(torch.cat(c["sigma"]))}
    if c["loss"]["gt"]:
        w = c["batch"][:len(c["loss"]["gt"])]
        loss = {k: float(np.average(v, weights=w)) for k, v in c["loss"].items()}  # per image
        rep.update({f"{k}_loss_over_gt": loss[k] / loss["gt"] for k in ("model", "layout_prior", "constant")})
    rep["abs_rel_over_layout_prior"] = rep["abs_rel"] / rep["abs_rel_layout_prior"]
    rep.update(metric_errors(pred, gt, res["ratios"], proto.min_depth, proto.max_depth, proto.crop_at(*gt.shape[-2:])))
    if c["T"]:
        rep["pose"] = pose_errors(torch.cat(c["T"]), torch.cat(c["T_gt"]))
        rep["pose_initial"] = pose_errors(torch.cat(c["T_init"]), torch.cat(c["T_gt"]))
    if getattr(model, "scale_net", None) is not None:
        sc = scale_vs_room(model, test, proto.min_depth, proto.max_depth, max_samples=n, progress=False)
        S = sc["S"]
        rep["scale"] = {"spearman": sc["spearman"], "span_5_95": float(np.quantile(S, 0.95) / np.quantile(S, 0.05)),
                        "median_m": float(np.median(S))}
    return rep


def format_diagnosis(rep: dict, name: str = "model") -> str:
    """The report as a few lines of text, each figure beside its reference."""
    f3 = lambda x: "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"  # noqa: E731
    lines = [f"{name}: {rep['n']} test images",
             f"  depth AbsRel {f3(rep['abs_rel'])}  | layout prior {f3(rep['abs_rel_layout_prior'])} "
             f"(model / prior {f3(rep['abs_rel_over_layout_prior'])}), constant {f3(rep['abs_rel_constant'])}",
             f"  without median scaling: AbsRel {f3(rep.get('abs_rel_metric'))} as predicted, "
             f"{f3(rep.get('abs_rel_global'))} with one global scale (x{f3(rep.get('scale_ratio_median'))}; 1: metric)",
             f"  input dependence {f3(rep['input_dependence'])}  (0: one map for every image, 1: as varied as GT)",
             f"  sigmoid 5-95 % {f3(rep['sigmoid']['p05'])}-{f3(rep['sigmoid']['p95'])}, saturated "
             f"{100 * rep['sigmoid']['saturated']:.1f} % of pixels"]
    if "model_loss_over_gt" in rep:
        lines.append(f"  photometric loss over the GT depth's (GT poses): model {f3(rep['model_loss_over_gt'])}, "
                     f"layout prior {f3(rep['layout_prior_loss_over_gt'])}, constant {f3(rep['constant_loss_over_gt'])}")
    if "pose" in rep:
        p, q = rep["pose"], rep["pose_initial"]
        lines.append(f"  rotation error {p['rot_err_deg']:.2f} deg (initial pose {q['rot_err_deg']:.2f}) | identity "
                     f"(GT motion) {p['gt_rot_deg']:.2f} deg; translation cosine {f3(p['trans_cos'])}")
    if "scale" in rep:
        s = rep["scale"]
        lines.append(f"  scale S: median {s['median_m']:.2f} m, 5-95 % span {s['span_5_95']:.2f}x, Spearman with "
                     f"the GT median {f3(s['spearman'])}")
    return "\n".join(lines)


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.evaluate.diagnose", description=description(__doc__))
    p.add_argument("checkpoint", help="a checkpoint file or run folder, or a shipped name (full, rp, df, monodepth2)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--max-samples", type=int, default=0, help="images to score (0: the whole split)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides of the world")
    p.add_argument("--json", default=None, help="also write the report to this file")
    a = p.parse_args(argv)
    path = Path(a.checkpoint)
    model, cfg = load_model(path if path.exists() or path.suffix or "/" in a.checkpoint
                            else shipped_checkpoint(a.checkpoint))
    apply_overrides(cfg, a.set)
    rep = diagnose(model, cfg, a.split, a.max_samples, progress=True)
    print(format_diagnosis(rep, Path(str(a.checkpoint)).name))
    if a.json:
        Path(a.json).write_text(json.dumps(rep, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

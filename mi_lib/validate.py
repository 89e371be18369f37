"""Periodic validation during training: median-scaled depth errors on a few validation samples."""
from __future__ import annotations

from torch.utils.data import Subset

__all__ = ["validate"]


def validate(model, dataset, device, max_samples: int = 16, max_depth: float = 20.0) -> dict:
    """Mean abs_rel / rmse / a1 (prefixed ``val_``) of ``model`` on up to ``max_samples`` samples with depth_gt,
    evenly spaced over the split (so every validation room is seen, not only the first)."""
    from .evaluate import Protocol, evaluate_depth_model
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

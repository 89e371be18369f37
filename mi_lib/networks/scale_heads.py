"""Scale regression heads, MonoIndoor Sec. 3.2 "Probabilistic Scale Regression Head" (Eq. 11) and the direct
regression alternative the paper found unstable (ablation Sec. 4.1.1, Table "Prob. Reg." column).

The global scale S (B, 1) is in metres: the depth of the far point (the relative depth map lies in (d_min_rel, 1]).
Both heads return ``(S (B, 1), probs (B, num_bins) or None)``, in float32 or float64 even under autocast (AMP):
only the FC layer runs in half precision.
"""
from __future__ import annotations

import math
from typing import Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from mi_lib.networks.layers import full_precision


class ProbabilisticScaleHead(nn.Module):
    """Eq. 11: ``S = sum_s s * softmax(S~)_s`` over bins ``s = linspace(0, d_max, num_bins)`` (with the defaults
    exactly the integer bins 0, 1, ..., D_max = 10 of the paper).

    The logits S~ come from one FC layer ``in_features -> num_bins`` (the third FC of the regressor). Weights start at
    N(0, 1e-3^2) and bias at 0, so the initial distribution is near-uniform and S ~ d_max / 2.

    ``forward(x (B, in_features))`` -> ``(S (B, 1) in [0, d_max], probs (B, num_bins) summing to 1)``.
    ``bins`` is a buffer ``(num_bins,)``.
    """

    def __init__(self, in_features: int, num_bins: int = 11, d_max: float = 10.0):
        super().__init__()
        if int(num_bins) < 2:
            raise ValueError(f"num_bins must be >= 2, got {num_bins!r}")
        if not d_max > 0:
            raise ValueError(f"d_max must be > 0, got {d_max!r}")
        self.num_bins = int(num_bins)
        self.d_max = float(d_max)
        self.fc = nn.Linear(int(in_features), self.num_bins)
        nn.init.normal_(self.fc.weight, std=1e-3)
        nn.init.zeros_(self.fc.bias)
        self.register_buffer("bins", torch.linspace(0.0, self.d_max, self.num_bins))

    @torch.no_grad()
    def init_scale(self, depth: float, width: float | None = None) -> float:
        """Start at S = ``depth`` metres (0 < depth < d_max): logit biases ``-(s - c)^2 / (2 width^2)`` (``width``
        default d_max / 5), a broad bump over the bins instead of the uniform start at d_max / 2, its centre c found
        by bisection so that the expectation (Eq. 11) of a zero input is ``depth``. Returns that initial S."""
        if not 0 < depth < self.d_max:
            raise ValueError(f"init_scale: depth must be in (0, d_max={self.d_max}), got {depth!r}")
        width = self.d_max / 5 if width is None else float(width)
        bins = self.bins.double()
        mean = lambda c: float((torch.softmax(-((bins - c) ** 2) / (2 * width ** 2), 0) * bins).sum())  # noqa: E731
        lo, hi = -2 * self.d_max, 3 * self.d_max
        for _ in range(60):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if mean(mid) < depth else (lo, mid)
        self.fc.bias.copy_((-((bins - (lo + hi) / 2) ** 2) / (2 * width ** 2)).to(self.fc.bias.dtype))
        return float((torch.softmax(self.fc.bias, 0) * self.bins).sum())

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        probs = torch.softmax(full_precision(self.fc(x)), dim=1)  # (B, NB), float32 under AMP too
        scale = (probs * self.bins.to(probs.dtype)).sum(1, keepdim=True)  # (B, 1)
        return scale, probs


class DirectScaleHead(nn.Module):
    """Direct regression ``S = softplus(fc(x)) + eps`` (positive). The bias starts at ``softplus^-1(d_max / 2)`` and
    the weights at N(0, 1e-3^2), so the initial S ~ d_max / 2.

    ``forward(x (B, in_features))`` -> ``(S (B, 1) > 0, None)``.
    """

    def __init__(self, in_features: int, d_max: float = 10.0, eps: float = 1e-3):
        super().__init__()
        if not d_max > 0:
            raise ValueError(f"d_max must be > 0, got {d_max!r}")
        self.d_max = float(d_max)
        self.eps = float(eps)
        self.fc = nn.Linear(int(in_features), 1)
        nn.init.normal_(self.fc.weight, std=1e-3)
        target = self.d_max / 2 - self.eps
        with torch.no_grad():
            self.fc.bias.fill_(target + math.log(-math.expm1(-target)))  # softplus^-1(target), stable form

    @torch.no_grad()
    def init_scale(self, depth: float, width: float | None = None) -> float:
        """Start at S = ``depth`` metres (bias ``softplus^-1(depth - eps)``); ``width`` is unused. Returns it."""
        target = max(float(depth) - self.eps, 1e-3)
        self.fc.bias.fill_(target + math.log(-math.expm1(-target)))
        return float(F.softplus(self.fc.bias)[0] + self.eps)

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        return F.softplus(full_precision(self.fc(x))) + self.eps, None  # (B, 1)


class LogScaleHead(nn.Module):
    """Log-space regression ``S = exp(fc(x))`` (a CPU-recipe head, not in the paper). Every step of the optimiser
    changes S by a factor, whatever S is, and nothing saturates: the probabilistic head's softmax can become
    one-hot, where it passes no gradient (:func:`mi_lib.experiments.scale_report.head_health`), and the direct head's step is
    in metres whether the room is 1 m or 9 m deep. The bias starts at log(d_max / 2), the weights at
    N(0, 1e-3^2). ``forward(x (B, in_features))`` -> ``(S (B, 1) > 0, None)``.
    """

    def __init__(self, in_features: int, d_max: float = 10.0):
        super().__init__()
        if not d_max > 0:
            raise ValueError(f"d_max must be > 0, got {d_max!r}")
        self.d_max = float(d_max)
        self.fc = nn.Linear(int(in_features), 1)
        nn.init.normal_(self.fc.weight, std=1e-3)
        nn.init.constant_(self.fc.bias, math.log(self.d_max / 2))

    @torch.no_grad()
    def init_scale(self, depth: float, width: float | None = None) -> float:
        """Start at S = ``depth`` metres (bias log(depth)); ``width`` is unused. Returns it."""
        if not depth > 0:
            raise ValueError(f"init_scale: depth must be > 0, got {depth!r}")
        self.fc.bias.fill_(math.log(float(depth)))
        return float(self.fc.bias.exp()[0])

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        return full_precision(self.fc(x)).clamp(-10.0, 10.0).exp(), None  # (B, 1)


HEADS = ("prob", "direct", "log")


def build_head(head: str, in_features: int, num_bins: int = 11, d_max: float = 10.0) -> nn.Module:
    """``head="prob"`` -> ``ProbabilisticScaleHead`` (Eq. 11); ``"direct"`` -> ``DirectScaleHead``; ``"log"`` ->
    ``LogScaleHead`` (CPU recipe)."""
    if head == "prob":
        return ProbabilisticScaleHead(in_features, num_bins=num_bins, d_max=d_max)
    if head == "direct":
        return DirectScaleHead(in_features, d_max=d_max)
    if head == "log":
        return LogScaleHead(in_features, d_max=d_max)
    raise ValueError(f"head must be one of {', '.join(HEADS)}, got {head!r}")

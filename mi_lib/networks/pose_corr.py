"""A cost-volume pose encoder: a drop-in replacement for the two-image ResNet pose encoder (``model.recipe.pose_encoder =
"correlation"``), for the CPU recipe. Not in the paper, whose PoseNet is Monodepth2's (Sec. 3.3, appendix).

Why. Trained from random initialisation, Monodepth2's pose encoder has to discover motion from two stacked images by
itself; on the synthetic world it did not learn the rotation within ~1000 steps even when supervised directly with
the GT poses (``mi_lib/checkpoints/README.md``). This encoder hands the motion over explicitly: a local correlation
(cost volume, as in FlowNetC / PWC-Net) between the two frames' features at 1/2 and 1/4 resolution, so that a small
CNN only has to map displacement evidence to a pose. It keeps the interface of ``ResnetEncoder(num_input_images=2)``
(a (B, 6, H, W) input, a list of features whose last is (B, num_ch_enc[-1], H/32, W/32)), so ``PoseDecoder`` and the
residual pose module (shared encoder, own heads) are unchanged.
"""
from __future__ import annotations

from typing import List

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["local_correlation", "CorrelationPoseEncoder"]


def local_correlation(a: torch.Tensor, b: torch.Tensor, radius: int) -> torch.Tensor:
    """Cost volume: ``out[:, k, y, x] = mean_c a[:, c, y, x] * b[:, c, y + dy_k, x + dx_k]``.

    Args:
        a, b: (B, C, H, W) feature maps of the two frames.
        radius: displacements dy, dx in [-radius, radius] (zero outside ``b``), row-major, dy outer.
    Returns:
        (B, (2 radius + 1)^2, H, W).
    """
    if a.shape != b.shape or a.dim() != 4:
        raise ValueError(f"local_correlation expects two (B, C, H, W) maps of one shape, got {tuple(a.shape)} and "
                         f"{tuple(b.shape)}")
    H, W = a.shape[-2:]
    bp = F.pad(b, (radius, radius, radius, radius))  # (B, C, H + 2r, W + 2r)
    n = 2 * radius + 1
    return torch.cat([(a * bp[:, :, dy:dy + H, dx:dx + W]).mean(1, keepdim=True)
                      for dy in range(n) for dx in range(n)], 1)  # (B, n * n, H, W)


def _conv(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.ReLU(inplace=True))


class CorrelationPoseEncoder(nn.Module):
    """(B, 6, H, W) frame pair (first frame's RGB, then the second's, in [0, 1]) -> list of 5 feature maps.

    Per frame, a shared two-conv feature net gives (B, c, H/2, W/2), L2-normalised over channels; cost volumes of
    radius ``radius`` at 1/2 and (average-pooled) 1/4 resolution cover displacements up to 2 r and 4 r pixels.
    A strided CNN on [cost volumes, first frame's features] gives features at 1/2 ... 1/32 with channels
    ``num_ch_enc = [c, 2c, 4c, 8c, 8c]`` (c = ``width``).

    Args:
        width: base channel count c (16 for the tiny preset).
        radius: correlation radius r in pixels of each level.
    """

    def __init__(self, width: int = 16, radius: int = 3):
        super().__init__()
        c, self.radius = int(width), int(radius)
        n = (2 * self.radius + 1) ** 2
        self.num_ch_enc = [c, 2 * c, 4 * c, 8 * c, 8 * c]
        self.features = nn.Sequential(_conv(3, c, 2), nn.Conv2d(c, c, 3, 1, 1))
        self.down = nn.ModuleList([
            _conv(n + c, 2 * c, 2),            # 1/2 -> 1/4
            _conv(2 * c + n, 4 * c, 2),        # [x, cost volume at 1/4] -> 1/8
            _conv(4 * c, 8 * c, 2),            # 1/16
            _conv(8 * c, 8 * c, 2),            # 1/32
        ])

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        if x.dim() != 4 or x.shape[1] != 6:
            raise ValueError(f"CorrelationPoseEncoder expects a (B, 6, H, W) frame pair, got {tuple(x.shape)}")
        B = x.shape[0]
        f = self.features((torch.cat([x[:, :3], x[:, 3:]]) - 0.45) / 0.225)  # (2B, c, H/2, W/2)
        f = F.normalize(f, dim=1)
        fa, fb = f[:B], f[B:]
        r = self.radius
        cv1 = local_correlation(fa, fb, r) * 10  # (B, n, H/2, W/2); x10: cosine values to O(1) activations
        cv2 = local_correlation(F.avg_pool2d(fa, 2), F.avg_pool2d(fb, 2), r) * 10  # (B, n, H/4, W/4)
        feats = [fa]
        h = self.down[0](torch.cat([cv1, fa], 1))  # (B, 2c, H/4, W/4)
        feats.append(h)
        h = self.down[1](torch.cat([h, cv2], 1))  # (B, 4c, H/8, W/8)
        feats.append(h)
        h = self.down[2](h)  # (B, 8c, H/16, W/16)
        feats.append(h)
        feats.append(self.down[3](h))  # (B, 8c, H/32, W/32)
        return feats

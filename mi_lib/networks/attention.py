"""Self-attention (non-local) block of the scale network, MonoIndoor Sec. 3.2 "Scale Network", Eq. 9-10
(appendix table "Scale regressor": query/key/value are 1x1 convs with 512 output channels on econv5).

Eq. 9:  psi(F) = W_psi F (query),  phi(F) = W_phi F (key),  h(F) = W_h F (value).
        G_F = softmax(F^T W_psi^T W_phi F) h(F)   i.e.  A[i, j] = softmax_j(<psi(F)_i, phi(F)_j>),  G_i = sum_j A[i, j] h(F)_j
Eq. 10: S_F = W_{S_F} G_F + F.
"""
from __future__ import annotations

import math
from typing import Tuple

import torch
import torch.nn as nn

from mi_lib.networks.layers import full_precision


class SelfAttention(nn.Module):
    """Non-local self-attention block (Wang et al., CVPR 2018, embedded-Gaussian form), Eq. 9-10.

    Args:
        channels: C, channels of F; query, key, value and output convs are all 1x1 C -> C (with bias).
        zero_init: zero-initialise the output conv W_{S_F} so that the block starts as the identity (S_F == F), as
            the non-local paper does with its zero-initialised BN. Default True.
        scaled: divide the logits by sqrt(C) (transformer-style). Default False = the paper's Eq. 9, unscaled.

    Under autocast (AMP) the logits and the softmax stay float32: unscaled, a sum over C = 512 channels, they can pass
    float16's largest value (65504) and turn the attention into NaN.

    ``forward(F (B, C, h, w))`` -> ``(S_F (B, C, h, w), attention (B, h*w, h*w))``; positions are flattened row-major
    (index ``y * w + x``); row i of ``attention`` is the distribution over positions j that query position i
    attends to (rows sum to 1).
    """

    def __init__(self, channels: int, zero_init: bool = True, scaled: bool = False):
        super().__init__()
        c = int(channels)
        self.channels = c
        self.scaled = bool(scaled)
        self.query = nn.Conv2d(c, c, 1)  # W_psi
        self.key = nn.Conv2d(c, c, 1)  # W_phi
        self.value = nn.Conv2d(c, c, 1)  # W_h
        self.out = nn.Conv2d(c, c, 1)  # W_{S_F}
        if zero_init:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)

    def forward(self, feat: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        if feat.dim() != 4 or feat.shape[1] != self.channels:
            raise ValueError(f"SelfAttention expects (B, {self.channels}, h, w), got shape {tuple(feat.shape)}")
        b, c, h, w = feat.shape
        q = self.query(feat).flatten(2)  # (B, C, N)
        k = self.key(feat).flatten(2)  # (B, C, N)
        v = self.value(feat).flatten(2)  # (B, C, N)
        with torch.autocast(feat.device.type, enabled=False):  # the logits in full precision, even under AMP
            logits = torch.bmm(full_precision(q).transpose(1, 2), full_precision(k))  # (B, N, N): <psi_i, phi_j>
            if self.scaled:
                logits = logits / math.sqrt(c)
            attn = torch.softmax(logits, dim=-1)  # (B, N, N), rows sum to 1
        g = torch.bmm(v, attn.transpose(1, 2))  # (B, C, N): G[:, i] = sum_j A[i, j] v[:, j]
        s = self.out(g.view(b, c, h, w)) + feat  # (B, C, h, w), Eq. 10
        return s, attn

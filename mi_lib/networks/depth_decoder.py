"""Depth decoder (Monodepth2 ``networks/depth_decoder.py``). In MonoIndoor (Sec. 3.2) its sigmoid output is the
*relative* depth cue; the global scale comes from the scale network (``scale_net.py``).
"""
from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import torch
import torch.nn as nn

from mi_lib.networks.layers import Conv3x3, ConvBlock, upsample

MONODEPTH2_DEC_CHANNELS = (16, 32, 64, 128, 256)


def decoder_channels(width: int = 64) -> List[int]:
    """Monodepth2's decoder channels ``[16, 32, 64, 128, 256]`` scaled by ``width / 64`` (at least 1 each);
    ``decoder_channels(16) == [4, 8, 16, 32, 64]``."""
    return [max(1, int(round(c * width / 64))) for c in MONODEPTH2_DEC_CHANNELS]


class DepthDecoder(nn.Module):
    """Monodepth2 U-Net decoder with skip connections and sigmoid outputs.

    Args:
        num_ch_enc: the encoder's 5 channel counts (``ResnetEncoder.num_ch_enc``).
        scales: output scales s (0 = full resolution of the encoder input).
        num_output_channels: channels of each output map (1 for disparity).
        use_skips: concatenate encoder feature ``i - 1`` at decoder level ``i > 0``.
        num_ch_dec: 5 decoder channel counts; default Monodepth2's ``[16, 32, 64, 128, 256]``
            (use ``decoder_channels(width)`` for narrow encoders).

    Per level ``i = 4..0``: ``ConvBlock`` -> nearest x2 upsample -> concat skip -> ``ConvBlock``; at ``i in scales`` a
    ``Conv3x3`` + sigmoid gives the output. Module order in ``self.decoder`` equals Monodepth2's (checkpoint keys
    ``decoder.<k>.conv.conv.weight`` match).

    ``forward(features)``: list of 5 tensors ``(B, num_ch_enc[i], H/2^(i+1), W/2^(i+1))`` ->
    ``{("disp", s): (B, num_output_channels, H/2^s, W/2^s)}`` with values in (0, 1).
    """

    def __init__(self, num_ch_enc: Sequence[int], scales: Iterable[int] = range(4), num_output_channels: int = 1,
                 use_skips: bool = True, num_ch_dec: Optional[Sequence[int]] = None):
        super().__init__()
        self.num_ch_enc = [int(c) for c in num_ch_enc]
        if len(self.num_ch_enc) != 5:
            raise ValueError(f"num_ch_enc must have 5 entries, got {len(self.num_ch_enc)}: {self.num_ch_enc}")
        self.num_ch_dec = [int(c) for c in (num_ch_dec if num_ch_dec is not None else MONODEPTH2_DEC_CHANNELS)]
        if len(self.num_ch_dec) != 5:
            raise ValueError(f"num_ch_dec must have 5 entries, got {len(self.num_ch_dec)}: {self.num_ch_dec}")
        self.scales = tuple(int(s) for s in scales)
        if any(s < 0 or s > 4 for s in self.scales):
            raise ValueError(f"scales must lie in 0..4, got {self.scales}")
        self.num_output_channels = int(num_output_channels)
        self.use_skips = bool(use_skips)

        self._index: Dict[Tuple, int] = {}
        mods: List[nn.Module] = []

        def add(key: Tuple, module: nn.Module) -> None:
            self._index[key] = len(mods)
            mods.append(module)

        for i in range(4, -1, -1):
            c_in = self.num_ch_enc[-1] if i == 4 else self.num_ch_dec[i + 1]
            add(("upconv", i, 0), ConvBlock(c_in, self.num_ch_dec[i]))
            c_in = self.num_ch_dec[i] + (self.num_ch_enc[i - 1] if self.use_skips and i > 0 else 0)
            add(("upconv", i, 1), ConvBlock(c_in, self.num_ch_dec[i]))
        for s in self.scales:
            add(("dispconv", s), Conv3x3(self.num_ch_dec[s], self.num_output_channels))
        self.decoder = nn.ModuleList(mods)
        self.sigmoid = nn.Sigmoid()

    def conv(self, key: Tuple) -> nn.Module:
        """The layer Monodepth2 calls ``self.convs[key]``, e.g. ``("upconv", 4, 0)`` or ``("dispconv", 0)``."""
        return self.decoder[self._index[key]]

    def _check_features(self, features: Sequence[torch.Tensor]) -> None:
        if len(features) != 5:
            raise ValueError(f"DepthDecoder expects 5 encoder features, got {len(features)}")
        got = [int(f.shape[1]) for f in features]
        if got != self.num_ch_enc:
            raise ValueError(f"DepthDecoder expects feature channels {self.num_ch_enc}, got {got}")

    def forward(self, features: Sequence[torch.Tensor]) -> Dict[Tuple[str, int], torch.Tensor]:
        self._check_features(features)
        outputs: Dict[Tuple[str, int], torch.Tensor] = {}
        x = features[-1]  # (B, c4, H/32, W/32)
        for i in range(4, -1, -1):
            x = self.conv(("upconv", i, 0))(x)  # (B, d_i, H/2^(i+1), W/2^(i+1))
            xs = [upsample(x)]  # (B, d_i, H/2^i, W/2^i)
            if self.use_skips and i > 0:
                xs.append(features[i - 1])  # (B, c_{i-1}, H/2^i, W/2^i)
            x = self.conv(("upconv", i, 1))(torch.cat(xs, 1))  # (B, d_i, H/2^i, W/2^i)
            if i in self.scales:
                outputs[("disp", i)] = self.sigmoid(self.conv(("dispconv", i))(x))  # (B, n_out, H/2^i, W/2^i)
        return outputs

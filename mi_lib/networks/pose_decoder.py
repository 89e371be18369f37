"""Pose decoder (Monodepth2 ``networks/pose_decoder.py``). MonoIndoor (Sec. 3.3 and appendix) uses it both for the
initial pose and, with independent parameters on a shared pose encoder, for each residual pose.
"""
from __future__ import annotations

from typing import List, Sequence, Tuple, Union

import torch
import torch.nn as nn

Features = Sequence[torch.Tensor]


class PoseDecoder(nn.Module):
    """Monodepth2 pose head: per input feature set a 1x1 ``squeeze`` conv (c4 -> hidden) + ReLU, concat, two 3x3
    convs + ReLU, a 1x1 conv to ``6 * F``, mean over (H, W), times 0.01 (``rot_scale`` / ``trans_scale``).

    Args:
        num_ch_enc: encoder channel counts (only the last, ``num_ch_enc[-1]``, is used).
        num_input_features: number of encoder feature lists concatenated after squeezing (1 for Monodepth2's
            "separate_resnet" pose net, whose encoder already sees both frames).
        num_frames_to_predict_for: F poses predicted.
        stride: stride of the two 3x3 convs.
        zero_init: zero the last conv (weight and bias) so the initial output is exactly the identity pose --
            useful for residual pose heads.
        hidden: channels of the hidden convs (256 in Monodepth2).
        rot_scale, trans_scale: output factors of the axis-angle (radians) and translation (depth units) halves;
            0.01 each in Monodepth2. A larger ``trans_scale`` makes translation as cheap to express as rotation.

    Module names (``net.0`` squeeze, ``net.1..3`` pose convs) follow Monodepth2's ``self.net`` ModuleList.

    ``forward(features)``: a list of ``num_input_features`` encoder feature lists (Monodepth2's calling convention),
    or, when ``num_input_features == 1``, a single feature list; each last feature is ``(B, c4, h, w)``.
    Returns ``(axisangle (B, F, 1, 3), translation (B, F, 1, 3))``.
    """

    def __init__(self, num_ch_enc: Sequence[int], num_input_features: int = 1, num_frames_to_predict_for: int = 1,
                 stride: int = 1, zero_init: bool = False, hidden: int = 256, rot_scale: float = 0.01,
                 trans_scale: float = 0.01):
        super().__init__()
        self.rot_scale, self.trans_scale = float(rot_scale), float(trans_scale)
        self.num_ch_enc = [int(c) for c in num_ch_enc]
        self.num_input_features = int(num_input_features)
        self.num_frames_to_predict_for = int(num_frames_to_predict_for)
        self.hidden = int(hidden)
        self.net = nn.ModuleList([
            nn.Conv2d(self.num_ch_enc[-1], self.hidden, 1),  # squeeze
            nn.Conv2d(self.num_input_features * self.hidden, self.hidden, 3, stride, 1),  # ("pose", 0)
            nn.Conv2d(self.hidden, self.hidden, 3, stride, 1),  # ("pose", 1)
            nn.Conv2d(self.hidden, 6 * self.num_frames_to_predict_for, 1),  # ("pose", 2)
        ])
        self.relu = nn.ReLU()
        if zero_init:
            nn.init.zeros_(self.net[3].weight)
            nn.init.zeros_(self.net[3].bias)

    def _feature_sets(self, features: Union[Features, Sequence[Features]]) -> List[Features]:
        if len(features) > 0 and isinstance(features[0], torch.Tensor):
            sets = [features]
        else:
            sets = list(features)
        if len(sets) != self.num_input_features:
            raise ValueError(f"PoseDecoder expects {self.num_input_features} feature list(s), got {len(sets)}")
        for f in sets:
            if f[-1].shape[1] != self.num_ch_enc[-1]:
                raise ValueError(f"PoseDecoder expects last features with {self.num_ch_enc[-1]} channels, "
                                 f"got shape {tuple(f[-1].shape)}")
        return sets

    def raw(self, features: Union[Features, Sequence[Features]]) -> torch.Tensor:
        """The conv output before averaging and the output factors: ``(B, 6F, h', w')``."""
        sets = self._feature_sets(features)
        squeeze, pose0, pose1, pose2 = self.net
        x = torch.cat([self.relu(squeeze(f[-1])) for f in sets], 1)  # (B, n * hidden, h, w)
        x = self.relu(pose0(x))  # (B, hidden, h', w')
        x = self.relu(pose1(x))  # (B, hidden, h', w')
        return pose2(x)  # (B, 6F, h', w')

    def forward(self, features: Union[Features, Sequence[Features]]) -> Tuple[torch.Tensor, torch.Tensor]:
        out = self.raw(features).mean(3).mean(2)  # (B, 6F)
        out = out.view(-1, self.num_frames_to_predict_for, 1, 6)  # (B, F, 1, 6)
        return self.rot_scale * out[..., :3], self.trans_scale * out[..., 3:]

"""Scale networks of the depth factorization module, MonoIndoor Sec. 3.2 ("Scale Network", Eq. 9-11), appendix
table "Scale regressor", and the three backbones of the ablation in Sec. 4.1.1 (Table "design choices"):

I.   ``ScaleCNN``:       own ResNet-18 on the image + a group of Conv-BN-ReLU layers + FC head.
II.  ``ScaleNet``:       own ResNet-18 on the image + two residual blocks + FC head.
III. ``ScaleRegressor``: two residual blocks + FC head on the depth encoder's shared econv5 (the paper's choice).

All three: [self-attention (Eq. 9-10)] -> ConvBlock1 (two 3x3 convs, C1) -> ConvBlock2 (1x1 stride-2 conv, C2) ->
ConvBlock3 (two 3x3 convs, C2) -> global average pool -> FC1-F-ReLU-Dropout -> FC2-F-ReLU-Dropout -> head (Eq. 11
probabilistic, or direct). Faithful sizes C1 = 512, C2 = F = 1024; all scale with ``width_mult``.

Choices the paper leaves open (documented here): every conv is followed by BatchNorm (``SafeBatchNorm2d``) and ReLU;
the residual blocks are torchvision ``BasicBlock``s (conv-BN-ReLU-conv-BN, + identity, ReLU; a 1x1 conv-BN projection
when the input channels differ from C1); ConvBlock2 is conv-BN-ReLU; the FC layers use ReLU. ScaleCNN uses the same
layers without the skip connections, so the ablation varies only the backbone/residual structure. Convs use
Kaiming-normal (fan-out) init as torchvision's ResNet. A 1-pixel-wide map stays 1 pixel wide under the stride-2 conv,
and ``SafeBatchNorm2d`` handles one value per channel (batch 1 at 1x1), so 64x64 inputs work.

``forward`` returns ``{"scale": (B, 1) metres, "probs": (B, num_bins) or None, "attention": (B, N, N) or None}``
with ``N = h * w`` of the attention input (econv5, 1/32 resolution).
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence, Union

import torch
import torch.nn as nn
from torchvision.models.resnet import BasicBlock

from mi_lib.networks.attention import SelfAttention
from mi_lib.networks.layers import SafeBatchNorm2d, conv_bn_relu
from mi_lib.networks.resnet_encoder import ResnetEncoder
from mi_lib.networks.scale_heads import build_head


#: activations of the FC stack (FC1, FC2): the paper's ReLU, or the CPU recipe's leaky ReLU (no dead units)
FC_ACTS = {"relu": lambda: nn.ReLU(inplace=True), "leaky": lambda: nn.LeakyReLU(0.1, inplace=True)}


def _ch(c: int, width_mult: float) -> int:
    return max(1, int(round(c * width_mult)))


class ScaleTrunk(nn.Module):
    """Attention + conv blocks + FC layers + head, on a feature map ``(B, in_channels, h, w)``.

    Args:
        in_channels: channels of the input feature map.
        attention: use the ``SelfAttention`` block first (Eq. 9-10).
        head: ``"prob"`` (Eq. 11) or ``"direct"``.
        num_bins, d_max: probabilistic head bins ``linspace(0, d_max, num_bins)``; ``d_max`` also sets the direct
            head's initial value d_max / 2.
        dropout: dropout rate after FC1 and FC2 (0.5 in the paper).
        width_mult: scales C1 = 512, C2 = 1024 and the FC width 1024.
        residual: ConvBlock1 / ConvBlock3 are residual ``BasicBlock``s (True) or plain Conv-BN-ReLU pairs (False).
        fc_act: activation of FC1 and FC2: ``"relu"`` (the paper) or ``"leaky"`` (LeakyReLU(0.1), a CPU-recipe
            switch: a ReLU unit that is off for every image passes no gradient, and the whole FC stack of the
            first shipped ``full`` model died so; see :func:`mi_lib.experiments.scale_report.head_health`).

    ``forward(x)``: feature tensor ``(B, in_channels, h, w)`` or a list of encoder features (the last is used).
    """

    uses_shared_features = True

    def __init__(self, in_channels: int = 512, attention: bool = True, head: str = "prob", num_bins: int = 11,
                 d_max: float = 10.0, dropout: float = 0.5, width_mult: float = 1.0, residual: bool = True,
                 fc_act: str = "relu"):
        super().__init__()
        if fc_act not in FC_ACTS:
            raise ValueError(f"fc_act must be one of {sorted(FC_ACTS)}, got {fc_act!r}")
        if not width_mult > 0:
            raise ValueError(f"width_mult must be > 0, got {width_mult!r}")
        self.in_channels = int(in_channels)
        c1, c2, fc = _ch(512, width_mult), _ch(1024, width_mult), _ch(1024, width_mult)
        self.channels = (c1, c2, fc)
        self.residual = bool(residual)
        self.attention = SelfAttention(self.in_channels) if attention else None
        if residual:
            proj = None
            if self.in_channels != c1:
                proj = nn.Sequential(nn.Conv2d(self.in_channels, c1, 1, bias=False), SafeBatchNorm2d(c1))
            self.block1 = BasicBlock(self.in_channels, c1, downsample=proj, norm_layer=SafeBatchNorm2d)
            self.block2 = conv_bn_relu(c1, c2, kernel_size=1, stride=2)
            self.block3 = BasicBlock(c2, c2, norm_layer=SafeBatchNorm2d)
        else:
            self.block1 = nn.Sequential(conv_bn_relu(self.in_channels, c1), conv_bn_relu(c1, c1))
            self.block2 = conv_bn_relu(c1, c2, kernel_size=1, stride=2)
            self.block3 = nn.Sequential(conv_bn_relu(c2, c2), conv_bn_relu(c2, c2))
        for blk in (self.block1, self.block2, self.block3):
            for m in blk.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                elif isinstance(m, nn.BatchNorm2d):
                    nn.init.ones_(m.weight)
                    nn.init.zeros_(m.bias)
        self.pool = nn.AdaptiveAvgPool2d(1)
        act = FC_ACTS[fc_act]
        self.fc = nn.Sequential(
            nn.Linear(c2, fc), act(), nn.Dropout(dropout),  # FC1-1024-Dropout
            nn.Linear(fc, fc), act(), nn.Dropout(dropout),  # FC2-1024-Dropout
        )
        self.head = build_head(head, fc, num_bins=num_bins, d_max=d_max)  # "Scale Regression"
        self.head_type = head

    def forward(self, x: Union[torch.Tensor, Sequence[torch.Tensor]]) -> Dict[str, Optional[torch.Tensor]]:
        if isinstance(x, (list, tuple)):
            x = x[-1]
        if not isinstance(x, torch.Tensor) or x.dim() != 4 or x.shape[1] != self.in_channels:
            got = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"{type(self).__name__} expects features (B, {self.in_channels}, h, w), got {got}")
        attn = None
        if self.attention is not None:
            x, attn = self.attention(x)  # (B, C, h, w), (B, h*w, h*w)
        x = self.block1(x)  # (B, C1, h, w)
        x = self.block2(x)  # (B, C2, ceil(h/2), ceil(w/2))
        x = self.block3(x)  # (B, C2, ceil(h/2), ceil(w/2))
        x = self.fc(self.pool(x).flatten(1))  # (B, F)
        scale, probs = self.head(x)  # (B, 1), (B, NB) or None
        return {"scale": scale, "probs": probs, "attention": attn}


class ScaleRegressor(ScaleTrunk):
    """III. The paper's scale regressor on the depth encoder's econv5 (appendix table "Scale regressor").

    ``ScaleRegressor(in_channels=512, attention=True, head="prob", num_bins=11, d_max=10.0, dropout=0.5,
    width_mult=1.0)``; for the tiny width-16 encoder use ``in_channels=128, width_mult=0.25``.
    ``forward(features list or econv5 (B, in_channels, H/32, W/32))`` -> dict (see module docstring).
    """

    uses_shared_features = True

    def __init__(self, in_channels: int = 512, attention: bool = True, head: str = "prob", num_bins: int = 11,
                 d_max: float = 10.0, dropout: float = 0.5, width_mult: float = 1.0, fc_act: str = "relu"):
        super().__init__(in_channels=in_channels, attention=attention, head=head, num_bins=num_bins, d_max=d_max,
                         dropout=dropout, width_mult=width_mult, residual=True, fc_act=fc_act)

    @classmethod
    def from_config(cls, cfg, in_channels: int, pretrained: bool | None = None) -> "ScaleRegressor":
        """The regressor of a :class:`mi_lib.config.schema.ModelConfig` on ``in_channels`` shared econv5 features, its
        widths scaled by ``cfg.width / 64``. ``pretrained`` is unused (no encoder of its own)."""
        return cls(in_channels=in_channels, width_mult=cfg.width / 64, **_trunk_kwargs(cfg))


class _ImageScaleNet(nn.Module):
    """Own ResNet encoder on the image + ``ScaleTrunk``. ``forward(image (B, 3, H, W) in [0, 1])`` -> dict."""

    uses_shared_features = False
    _residual = True

    def __init__(self, num_layers: int = 18, pretrained: bool = False, width: int = 64, attention: bool = True,
                 head: str = "prob", num_bins: int = 11, d_max: float = 10.0, dropout: float = 0.5,
                 width_mult: Optional[float] = None, fc_act: str = "relu"):
        super().__init__()
        self.encoder = ResnetEncoder(num_layers, pretrained=pretrained, num_input_images=1, width=width)
        wm = width / 64 if width_mult is None else width_mult
        self.regressor = ScaleTrunk(in_channels=self.encoder.num_ch_enc[-1], attention=attention, head=head,
                                    num_bins=num_bins, d_max=d_max, dropout=dropout, width_mult=wm,
                                    residual=self._residual, fc_act=fc_act)

    @classmethod
    def from_config(cls, cfg, in_channels: int | None = None, pretrained: bool | None = None) -> "_ImageScaleNet":
        """The network of a :class:`mi_lib.config.schema.ModelConfig`: its own ResNet-18 (Table 1 rows I-II) of width
        ``cfg.width``, ImageNet-initialised when ``pretrained`` (``None``: ``cfg.pretrained``). ``in_channels`` is
        unused (it reads the image)."""
        imagenet = cfg.pretrained if pretrained is None else bool(pretrained)
        return cls(num_layers=18, width=cfg.width, pretrained=imagenet, **_trunk_kwargs(cfg))

    def forward(self, image: torch.Tensor) -> Dict[str, Optional[torch.Tensor]]:
        return self.regressor(self.encoder(image)[-1])  # encoder's last feature (B, c4, H/32, W/32)


class ScaleCNN(_ImageScaleNet):
    """I. ResNet-``num_layers`` (``pretrained`` ImageNet as in the paper) on the image + Conv-BN-ReLU layers
    (same layers as the regressor, no skips) + FC head. ``width_mult`` defaults to ``width / 64``.
    ``forward(image (B, 3, H, W))`` -> dict."""

    _residual = False


class ScaleNet(_ImageScaleNet):
    """II. ResNet-``num_layers`` on the image + two residual blocks + FC head. ``width_mult`` defaults to
    ``width / 64``. ``forward(image (B, 3, H, W))`` -> dict."""

    _residual = True


SCALE_NETS = {"regressor": ScaleRegressor, "cnn": ScaleCNN, "resnet": ScaleNet}


def _trunk_kwargs(cfg) -> dict:
    """The trunk's keyword arguments from a :class:`mi_lib.config.schema.ModelConfig` (its scale fields)."""
    return dict(attention=cfg.scale_attention, head=cfg.scale_head, num_bins=cfg.scale_bins, d_max=cfg.d_max,
                dropout=cfg.scale_dropout, fc_act=cfg.recipe.scale_fc_act)


def scale_net_from_config(cfg, in_channels: int, pretrained: bool | None = None) -> nn.Module:
    """The scale network ``cfg.scale_net`` of a :class:`mi_lib.config.schema.ModelConfig`: the regressor on
    ``in_channels`` econv5 features, or ScaleCNN / ScaleNet with their own ResNet-18 on the image, ImageNet-initialised
    when ``pretrained`` (``None``: ``cfg.pretrained``; Table 1 rows I-II: "pre-trained ResNet-18")."""
    if cfg.scale_net not in SCALE_NETS:
        raise ValueError(f"model.scale_net must be one of {sorted(SCALE_NETS)}, got {cfg.scale_net!r}")
    return SCALE_NETS[cfg.scale_net].from_config(cfg, in_channels=in_channels, pretrained=pretrained)


def build_scale_net(kind: str = "regressor", **kw) -> nn.Module:
    """``kind``: ``"regressor"`` (III, shared econv5: kwargs of ``ScaleRegressor``), ``"cnn"`` (I, ``ScaleCNN``) or
    ``"resnet"`` (II, ``ScaleNet``). Check ``net.uses_shared_features`` to know whether to feed encoder features
    (True) or the image (False)."""
    if kind not in SCALE_NETS:
        raise ValueError(f"kind must be one of {sorted(SCALE_NETS)}, got {kind!r}")
    return SCALE_NETS[kind](**kw)

"""Networks of MonoIndoor (Ji et al., ICCV 2021), built on Monodepth2's.

- ``ResnetEncoder`` / ``DepthDecoder`` / ``PoseDecoder``: Monodepth2's depth and pose networks (Sec. 3.1, appendix).
- ``CorrelationPoseEncoder``: a cost-volume pose encoder with the ResNet pose encoder's interface (CPU recipe).
- ``SelfAttention``, ``ProbabilisticScaleHead``, ``DirectScaleHead``, ``ScaleRegressor``, ``ScaleCNN``, ``ScaleNet``,
  ``build_scale_net``, ``scale_net_from_config``: the scale network of the depth factorization module (Sec. 3.2,
  Eq. 9-11; ablation Sec. 4.1.1).
"""
from .attention import SelfAttention
from .depth_decoder import DepthDecoder, decoder_channels
from .layers import Conv3x3, ConvBlock, SafeBatchNorm2d, full_precision, upsample
from .pose_corr import CorrelationPoseEncoder, local_correlation
from .pose_decoder import PoseDecoder
from .resnet_encoder import (ImageNetWeightsUnavailable, ResNetBackbone, ResnetEncoder, imagenet_backbone_state,
                             imagenet_weights_location, load_imagenet_state_dict)
from .scale_heads import DirectScaleHead, ProbabilisticScaleHead, build_head
from .scale_net import (SCALE_NETS, ScaleCNN, ScaleNet, ScaleRegressor, ScaleTrunk, build_scale_net,
                        scale_net_from_config)

__all__ = [
    "ResnetEncoder", "ResNetBackbone", "imagenet_weights_location", "load_imagenet_state_dict",
    "imagenet_backbone_state", "ImageNetWeightsUnavailable",
    "DepthDecoder", "decoder_channels", "PoseDecoder", "CorrelationPoseEncoder", "local_correlation",
    "SelfAttention", "ProbabilisticScaleHead", "DirectScaleHead", "build_head",
    "ScaleTrunk", "ScaleRegressor", "ScaleCNN", "ScaleNet", "SCALE_NETS", "build_scale_net", "scale_net_from_config",
    "Conv3x3", "ConvBlock", "SafeBatchNorm2d", "full_precision", "upsample",
]

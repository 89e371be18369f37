"""Networks of MonoIndoor (Ji et al., ICCV 2021), built on Monodepth2's.

- ``ResnetEncoder`` / ``DepthDecoder`` / ``PoseDecoder``: Monodepth2's depth and pose networks (Sec. 3.1, appendix).
- ``CorrelationPoseEncoder``: a cost-volume pose encoder with the ResNet pose encoder's interface (CPU recipe).
- ``SelfAttention``, ``ProbabilisticScaleHead``, ``DirectScaleHead``, ``ScaleRegressor``, ``ScaleCNN``, ``ScaleNet``,
  ``build_scale_net``, ``scale_net_from_config``: the scale network of the depth factorization module (Sec. 3.2,
  Eq. 9-11; ablation Sec. 4.1.1).
"""

"""Residual pose estimation (MonoIndoor Sec. 3.3, Eq. 12-15 of the paper's LaTeX source).

Frame conventions (``mi_lib.geometry``): ``T_src_tgt`` maps target-camera points to source-camera points, which is
what ``warp`` needs (the paper's ``T_{t->t'} = T^{-1}_{t'->t}``). Compose right to left.

* Stage 0, the initial PoseNet, sees (I_t, I_src) in temporal order and predicts ``A_0 = T_src_tgt`` (inverted
  for an earlier source, as Monodepth2). Warping the source with it gives the first virtual view
  ``V_1 = I_src<proj(D_t, A_0)>`` (Eq. 12).
* ``V_i`` is the source re-rendered as if seen from a virtual camera ``v_i``: the one that would coincide with the
  target if all poses so far were right. The residual PoseNet i sees (I_t, V_i) and predicts
  ``A_i = T_vi_tgt``, target-camera points -> virtual-camera-i points; the next view is
  ``V_{i+1} = V_i<proj(D_t, A_i)>`` (Eq. 13-14, the paper's ``T^{res -1}_{t'_i -> t}``).
* Since ``A_0 = T_src_v1`` and ``A_i = T_vi_v(i+1)`` with ``v_(k+1)`` the target itself, the final pose is the
  product (Eq. 15, ``T_{t->t'} = T^{-1}_{t'_0->t} ... T^{-1}_{t'_k->t}``)::

      T_src_tgt = A_0 @ A_1 @ ... @ A_k

  Example: an initial pose spoiled by an error E, ``A_0 = T_gt @ E``, is corrected exactly by ``A_1 = E^-1``.

The intermediate views are warps of warps, as the paper writes them (they are the residual nets' inputs and the
"intermediate synthesized views" figure); the training loss warps the *original* source once with the final
composed pose.

Gradients. A view ``V_i`` is an *input* of residual net i: it is synthesized from the detached depth and poses, so
no gradient flows from a residual net's input back into the depth network or the earlier pose nets. They are all
trained by the loss on the final composed pose (the poses through Eq. 15, the depth through the final warp).
Without this, the residual nets' inputs became a second path into the depth: on the synthetic world the ``rp`` row's
depth network died within 60 steps (constant 0.12 m) and the ``full`` row's disparity turned rough (smoothness term
0.14 against 0.004 for ``df``).
"""
from __future__ import annotations

import torch
from torch import nn

from mi_lib.geometry import pose_vec_to_mat, warp
from mi_lib.networks.pose_corr import CorrelationPoseEncoder
from mi_lib.networks.pose_decoder import PoseDecoder
from mi_lib.networks.resnet_encoder import ResnetEncoder
from mi_lib.networks.layers import full_precision

__all__ = ["ResidualPoseNet", "compose_residual", "full_precision_warp", "full_precision_pose"]


def full_precision_warp(image: torch.Tensor, depth: torch.Tensor, T_src_tgt: torch.Tensor, K: torch.Tensor,
                        inv_K: torch.Tensor):
    """:func:`mi_lib.geometry.warp` with autocast off and half-precision inputs made float32 (AMP).

    Under autocast the projection's matmuls run in half precision: at 256x320 the source pixel coordinates are then
    off by up to 0.36 px in float16 and 2.6 px in bfloat16 (measured), so the geometry never runs in it. Arguments
    and returns as ``warp`` (image (B, C, H, W), depth (B, 1, H, W) metres, T (B, 4, 4), K / inv_K (B, 4, 4)),
    float32 or float64."""
    with torch.autocast(image.device.type, enabled=False):
        return warp(*map(full_precision, (image, depth, T_src_tgt, K, inv_K)))


def full_precision_pose(axisangle: torch.Tensor, translation: torch.Tensor, invert: bool = False) -> torch.Tensor:
    """:func:`mi_lib.geometry.pose_vec_to_mat` ((B, 1, 3) each -> (B, 4, 4)) with autocast off and float32 inputs:
    the pose heads' 0.01-scaled outputs lose their small rotations in half precision (cos(0.01) rounds to 1)."""
    with torch.autocast(axisangle.device.type, enabled=False):
        return pose_vec_to_mat(full_precision(axisangle), full_precision(translation), invert=invert)


def compose_residual(A0: torch.Tensor, residuals) -> torch.Tensor:
    """Eq. 15: ``T_src_tgt = A_0 @ A_1 @ ... @ A_k``. A0 (B, 4, 4); residuals: sequence of (B, 4, 4) ``T_vi_tgt``."""
    T = A0
    for A in residuals:
        T = T @ A
    return T


class ResidualPoseNet(nn.Module):
    """Initial PoseNet plus ``num_residual`` residual PoseNets sharing one pose encoder (appendix, "Network Details").

    Args:
        num_layers, width, pretrained: the shared two-image ResNet pose encoder.
        num_residual: k, the number of residual blocks (0 = Monodepth2's single PoseNet).
        zero_init_residual: residual heads start at the identity pose (the initial estimate is kept at first).
        encoder: "resnet" (Monodepth2's two-image ResNet, the paper) or "correlation" (a cost-volume encoder,
            :class:`mi_lib.networks.pose_corr.CorrelationPoseEncoder`, for the CPU recipe; same interface).
        zero_init_initial: the initial PoseNet's head starts at the identity pose too (Monodepth2: random init).
        rot_scale, trans_scale: the heads' output factors (:class:`PoseDecoder`; 0.01 each in Monodepth2).
        residual_input: "view" (the paper: residual net i sees (I_t, V_i)) or "source" (a control,
            ``model.diagnostics.residual_input``: it sees (I_t, I_src), the un-warped source, so a gain that remains
            is the extra capacity, not the synthesized view; mi_lib.experiments.rp_controlled).
    """

    def __init__(self, num_layers: int = 18, width: int = 64, num_residual: int = 1, pretrained: bool = False,
                 zero_init_residual: bool = True, encoder: str = "resnet", zero_init_initial: bool = False,
                 rot_scale: float = 0.01, trans_scale: float = 0.01, residual_input: str = "view"):
        super().__init__()
        if residual_input not in ("view", "source"):
            raise ValueError(f"residual_input must be 'view' or 'source'; got {residual_input!r}")
        self.residual_input = residual_input
        if encoder == "resnet":
            self.encoder = ResnetEncoder(num_layers, pretrained=pretrained, num_input_images=2, width=width)
        elif encoder == "correlation":
            if pretrained:
                raise ValueError("pretrained weights exist only for the resnet pose encoder, not 'correlation'")
            self.encoder = CorrelationPoseEncoder(width)
        else:
            raise ValueError(f"unknown pose encoder {encoder!r}; expected 'resnet' or 'correlation'")
        hidden = max(16, 256 * width // 64)
        head = dict(hidden=hidden, rot_scale=rot_scale, trans_scale=trans_scale)
        self.decoder = PoseDecoder(self.encoder.num_ch_enc, 1, 1, zero_init=zero_init_initial, **head)
        self.residual_decoders = nn.ModuleList(
            PoseDecoder(self.encoder.num_ch_enc, 1, 1, zero_init=zero_init_residual, **head)
            for _ in range(num_residual))

    @classmethod
    def from_config(cls, cfg, pretrained: bool | None = None) -> "ResidualPoseNet":
        """The pose network of a :class:`mi_lib.config.schema.ModelConfig`: its ``num_layers``, ``num_residual``,
        ``residual_zero_init``, ``recipe.pose_encoder`` and ``diagnostics`` (pose width, initial head's zero init,
        output factors, the residual nets' input). ``pretrained``: ImageNet init of the ResNet pose encoder (``None``: ``cfg.pretrained``)."""
        d = cfg.diagnostics
        return cls(num_layers=cfg.num_layers, width=d.pose_width or cfg.width, num_residual=cfg.num_residual,
                   pretrained=cfg.pretrained if pretrained is None else bool(pretrained),
                   zero_init_residual=cfg.residual_zero_init, encoder=cfg.recipe.pose_encoder,
                   zero_init_initial=d.pose_zero_init, rot_scale=d.pose_rot_scale, trans_scale=d.pose_trans_scale,
                   residual_input=d.residual_input)

    @property
    def num_residual(self) -> int:
        return len(self.residual_decoders)

    def initial(self, target: torch.Tensor, source: torch.Tensor, later: torch.Tensor) -> torch.Tensor:
        """Stage 0. target, source: (B, 3, H, W); later: (B,) bool, True when the source comes after the target.

        Returns ``A_0 = T_src_tgt`` (B, 4, 4): pairs are fed in temporal order and the pose is inverted for earlier
        sources, as Monodepth2 does.
        """
        l4 = later.view(-1, 1, 1, 1)
        first, second = torch.where(l4, target, source), torch.where(l4, source, target)
        aa, t = self.decoder(self.encoder(torch.cat([first, second], 1)))  # (B, 1, 1, 3) each
        T_fwd = full_precision_pose(aa[:, 0], t[:, 0])  # T_second_first
        T_inv = full_precision_pose(aa[:, 0], t[:, 0], invert=True)
        return torch.where(later.view(-1, 1, 1), T_fwd, T_inv)

    def residual(self, i: int, target: torch.Tensor, virtual: torch.Tensor) -> torch.Tensor:
        """Residual block i on (I_t, V_i) -> ``A_i = T_vi_tgt`` (B, 4, 4)."""
        aa, t = self.residual_decoders[i](self.encoder(torch.cat([target, virtual], 1)))
        return full_precision_pose(aa[:, 0], t[:, 0])

    def forward(self, target: torch.Tensor, source: torch.Tensor, later: torch.Tensor, depth: torch.Tensor | None,
                K: torch.Tensor, inv_K: torch.Tensor, init: torch.Tensor | None = None) -> dict:
        """Estimate ``T_src_tgt`` for a batch of (target, source) pairs.

        Args:
            target, source: (B, 3, H, W) images in [0, 1] (the network inputs, e.g. colour-augmented).
            later: (B,) bool, source after target in time.
            depth: (B, 1, H, W) target depth, metres (needed when num_residual > 0).
            K, inv_K: (B, 4, 4) intrinsics at (H, W).
            init: (B, 4, 4) ``A_0`` given (the geometric initial pose, ``model.recipe.pose_init = "geometry"``,
                mi_lib/data/geo_pose.py): the initial PoseNet is not run and the residual blocks refine ``init``.
        Returns:
            dict with "T" (B, 4, 4) the final composed ``T_src_tgt`` (Eq. 15), "T_init" ``A_0``,
            "T_res" list of ``A_i``, "views" list of the intermediate synthesized views ``V_1..V_k`` (B, 3, H, W).
        """
        A0 = self.initial(target, source, later) if init is None else full_precision(init)
        out = {"T_init": A0, "T_res": [], "views": []}
        if self.num_residual and depth is None:
            raise ValueError("residual pose estimation needs the target depth (B, 1, H, W)")
        view, A = source, A0
        for i in range(self.num_residual):
            # V_{i+1} = V_i<proj(D_t, A_i)> (Eq. 13-14), V_0 = I_src; an input: no gradient into D_t or A_i
            view, _ = full_precision_warp(view, depth.detach(), A.detach(), K, inv_K)
            out["views"].append(view)
            A = self.residual(i, target, view if self.residual_input == "view" else source)
            out["T_res"].append(A)
        with torch.autocast(A0.device.type, enabled=False):  # float32 products (Eq. 15)
            out["T"] = compose_residual(A0, out["T_res"])
        return out

"""MonoIndoor: the networks composed for one batch (Sec. 3, Fig. 2). No losses, no optimiser.

Depth. The Monodepth2 depth decoder's sigmoid output sigma (B, 1, H_s, W_s) is turned into depth either
* as Monodepth2 (``depth_factorization=False``): depth = 1 / (1/max + (1/min - 1/max) sigma), a fixed [min, max]
  range (Eq. 8), or
* factorized (Sec. 3.2): relative depth r = 1 / (1 + (1/rel_min - 1) sigma) in [rel_min, 1] and depth = S * r, with
  S (B, 1) metres the global scale of the image from the scale network. S is therefore the depth of the far point
  (sigma = 0) and depth >= rel_min * S.
  With ``recipe.rel_normalize`` (a CPU-recipe switch) r is divided by its geometric mean over the image, so S is the
  image's geometric-mean depth: otherwise the decoder can put the metres into r itself (r spans 100x) and leave S
  a constant, which is what the first shipped models did (``python -m mi_lib.experiments.scale_report``).
Pose. ``ResidualPoseNet`` (Sec. 3.3) gives the final ``T_src_tgt`` per source (with ``recipe.pose_init =
"geometry"`` its initial pose ``A_0`` is the batch's ("T_geo", f), OpenCV's essential matrix, mi_lib/data/geo_pose.py); the synthesized views used by the
loss warp the original source once with that pose (Eq. 2, 4), for each scale's depth upsampled to full size
(Monodepth2), or, with ``recipe.v1_multiscale``, the source at scale s with the depth at scale s (Monodepth v1).
``forward(..., poses=...)`` takes the poses from elsewhere instead (the GT ones of :func:`gt_poses`, for the
diagnostics and the scale stage: ``model.diagnostics.oracle_pose``, supplied by :func:`mi_lib.train.step.train_step`);
``forward(..., depth=...)`` takes the target depth from elsewhere instead of the depth network (the GT one, for the
pose-only study ``mi_lib.experiments.rp_controlled``: ``model.diagnostics.oracle_depth``).

Precision. Under ``torch.autocast`` (``train.amp``) the networks run in half precision, but depth, scale, poses and
every warp are computed in float32 with autocast off (:func:`mi_lib.networks.residual_pose.full_precision_warp`): a
half-precision projection puts the sampled pixels up to 0.36 px (float16) or 2.6 px (bfloat16) off at 256x320. The
losses are float32 too (:func:`mi_lib.losses.total`).

Initialisation. ``config.pretrained`` starts every ResNet encoder (depth, pose, ScaleCNN/ScaleNet's own) from
torchvision's ImageNet weights, as Monodepth2 and the paper do (:func:`mi_lib.networks.resnet_encoder.load_imagenet_state_dict`).
With PyTorch's default init the sigmoid starts near 0.5, i.e. depth ~0.2 m (Monodepth2's range) or
~0.02 S (factorized): far nearer than any indoor scene, so the first updates push every pixel far, and a large
learning rate drives the sigmoid into saturation, where depth is constant and the gradient is gone (measured on the
synthetic world, oracle poses, lr 1e-3: constant depth within 100 steps). ``recipe.init_depth`` sets the disparity
convs' biases so that training starts at a plausible depth instead (see :meth:`MonoIndoor.init_depth_bias`).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mi_lib.config.schema import ModelConfig
from mi_lib.geometry import depth_to_disp, disp_to_depth
from mi_lib.networks.depth_decoder import DepthDecoder, decoder_channels
from mi_lib.networks.resnet_encoder import ResnetEncoder
from mi_lib.networks.layers import full_precision
from mi_lib.networks.scale_net import scale_net_from_config
from mi_lib.networks.residual_pose import ResidualPoseNet, full_precision_warp

__all__ = ["MonoIndoor", "depth_from_sigmoid", "gt_poses"]


def gt_poses(inputs: dict, frame_ids=(0, -1, 1)) -> dict:
    """{f: the batch's GT ``T_src_tgt`` ("T_gt", f) (B, 4, 4)} for every source f of ``frame_ids``: the poses
    :meth:`MonoIndoor.forward` takes in place of the pose network's (``model.diagnostics.oracle_pose``)."""
    return {f: inputs[("T_gt", f)] for f in frame_ids if f != 0}


def depth_from_sigmoid(disp: torch.Tensor, scale: torch.Tensor | None, config: ModelConfig) -> torch.Tensor:
    """The depth decoder's sigmoid sigma (N, 1, H, W) -> depth (N, 1, H, W) metres.

    Without a scale network (``scale`` None): Eq. 8 on [``min_depth``, ``max_depth``]. With depth factorization
    (Sec. 3.2): relative depth = Eq. 8 on [``rel_min``, 1] (with ``recipe.rel_normalize``: divided by its geometric
    mean per image, so that S carries the whole scale), times the global scale S (N, 1) metres."""
    if scale is None:
        return disp_to_depth(disp, config.min_depth, config.max_depth)[1]
    rel = disp_to_depth(disp, config.rel_min, 1.0)[1]  # (N, 1, H, W) in [rel_min, 1]
    if config.recipe.rel_normalize:  # geometric mean 1 per image: S carries the whole scale
        rel = rel / rel.log().mean(dim=(1, 2, 3), keepdim=True).exp()
    return scale.clamp_min(1e-3).view(-1, 1, 1, 1) * rel  # the bins start at 0: keep depth > 0


class MonoIndoor(nn.Module):
    """Depth network (+ scale network) and residual pose network.

    ``forward(inputs, compute_source_depth=True, poses=None, depth=None)`` takes a batch in the sample layout
    (``mi_lib.data.common``) and returns the outputs dict: ("disp", s), ("depth", 0, s), ("color", f, s), ("T", f),
    ("depth_src", f), "scale", "scale_probs", "attention", ("T_init", f), ("T_res", f, i), ("color_stage", f, i).
    """

    def __init__(self, config: ModelConfig | None = None, *, load_imagenet: bool | None = None):
        """``load_imagenet``: start the ResNet encoders (depth, pose, ScaleCNN/ScaleNet's own) from torchvision's
        ImageNet weights; ``None`` follows ``config.pretrained``. Pass ``False`` when a checkpoint's weights replace
        them at once (evaluation, resume, fine-tuning), so the ImageNet file is not needed there."""
        super().__init__()
        self.config = cfg = config or ModelConfig()
        self.scales = tuple(cfg.scales)
        self.frame_ids = tuple(cfg.frame_ids)
        if self.frame_ids[0] != 0:
            raise ValueError(f"frame_ids must start with the target 0; got {self.frame_ids}")
        imagenet = cfg.pretrained if load_imagenet is None else bool(load_imagenet)
        self.depth_encoder = ResnetEncoder(cfg.num_layers, pretrained=imagenet, num_input_images=1, width=cfg.width)
        self.depth_decoder = DepthDecoder(self.depth_encoder.num_ch_enc, self.scales,
                                          num_ch_dec=decoder_channels(cfg.width))
        self.scale_net = None  # the regressor on econv5, or ScaleCNN / ScaleNet with their own ImageNet ResNet-18
        if cfg.depth_factorization:
            self.scale_net = scale_net_from_config(cfg, in_channels=self.depth_encoder.num_ch_enc[-1],
                                                   pretrained=imagenet)
        self.pose_net = ResidualPoseNet.from_config(cfg, pretrained=imagenet)
        if cfg.recipe.init_depth > 0:
            self.init_depth_bias(cfg.recipe.init_depth)

    def init_depth_bias(self, depth: float) -> float:
        """Set every disparity conv's bias to logit(sigma0), where sigma0 is the sigmoid value giving ``depth`` metres.

        Factorized: the scale head starts near the mean of its bins, S0 ~ d_max / 2, so sigma0 is the one of relative
        depth ``depth / S0`` (clamped to [rel_min, 1]); otherwise the one of ``depth`` in [min_depth, max_depth].
        Returns sigma0.
        """
        c = self.config
        if self.scale_net is not None and c.recipe.rel_normalize:  # depth = S x shape: start S itself at ``depth``
            head = getattr(self.scale_net, "regressor", self.scale_net).head
            head.init_scale(depth)
            return 0.5  # the decoder's sigmoid keeps its start (any constant map is normalised to 1)
        if self.scale_net is not None:
            lo, hi, d = c.rel_min, 1.0, depth / (c.d_max / 2)
        else:
            lo, hi, d = c.min_depth, c.max_depth, depth
        d = min(max(d, lo * 1.001), hi * 0.999)
        sigma0 = depth_to_disp(d, lo, hi)
        logit = float(torch.logit(torch.tensor(sigma0, dtype=torch.float64)))
        for s in self.scales:
            nn.init.constant_(self.depth_decoder.conv(("dispconv", s)).conv.bias, logit)
        return sigma0

    # ----------------------------------------------------------------------------------------------- depth
    def _to_depth(self, disp: torch.Tensor, scale: torch.Tensor | None) -> torch.Tensor:
        """sigma (N, 1, H, W) -> depth (N, 1, H, W) metres, :func:`depth_from_sigmoid` of this model's config, in
        float32 even under autocast (AMP): the depth feeds the full-precision warps
        (:func:`mi_lib.networks.residual_pose.full_precision_warp`)."""
        with torch.autocast(disp.device.type, enabled=False):
            return depth_from_sigmoid(full_precision(disp), None if scale is None else full_precision(scale),
                                      self.config)

    def depth_forward(self, images: torch.Tensor) -> dict:
        """images (N, 3, H, W) in [0, 1] -> {("disp", s), ("depth", 0, s) full-res metres, "scale", ...}."""
        feats = self.depth_encoder(images)
        out = dict(self.depth_decoder(feats))
        scale = None
        if self.scale_net is not None:
            s_out = self.scale_net(feats if self.scale_net.uses_shared_features else images)
            scale = s_out["scale"]  # (N, 1)
            out["scale"] = scale
            if s_out.get("probs") is not None:
                out["scale_probs"] = s_out["probs"]
            if s_out.get("attention") is not None:
                out["attention"] = s_out["attention"]
        H, W = images.shape[-2:]
        for s in self.scales:
            disp = full_precision(out[("disp", s)])  # float32 under AMP
            if s and not self.config.recipe.v1_multiscale:  # v1: ("depth", 0, s) stays at (H/2^s, W/2^s)
                disp = F.interpolate(disp, (H, W), mode="bilinear", align_corners=False)
            out[("depth", 0, s)] = self._to_depth(disp, scale)
        return out

    @torch.no_grad()
    def predict_depth(self, images: torch.Tensor) -> torch.Tensor:
        """Inference: images (B, 3, H, W) in [0, 1] -> depth (B, 1, H, W) metres (scale 0)."""
        return self.depth_forward(images)[("depth", 0, 0)]

    # ----------------------------------------------------------------------------------------------- batch
    def _init_poses(self, inputs: dict) -> torch.Tensor | None:
        """(B * n_src, 4, 4) the batch's geometric initial poses ("T_geo", f), sources in order, when
        ``recipe.pose_init`` is "geometry" (mi_lib/data/geo_pose.py); None with the PoseNet (the paper)."""
        if self.config.recipe.pose_init != "geometry":
            return None
        sources = [f for f in self.frame_ids if f != 0]
        missing = [f for f in sources if ("T_geo", f) not in inputs]
        if missing:
            raise ValueError(f"model.recipe.pose_init = 'geometry' needs the batch's ('T_geo', f) for sources "
                             f"{missing}: build the dataset with mi_lib.data.loader.make_dataset (it attaches "
                             f"mi_lib.data.geo_pose's table)")
        return torch.cat([inputs[("T_geo", f)] for f in sources])

    def _depth_outputs(self, inputs: dict, compute_source_depth: bool) -> dict:
        """("disp", s), ("depth", 0, s) of the target, "scale" (, "scale_probs", "attention") and, with
        ``compute_source_depth``, ("depth_src", f): the depth network on the target and the sources in one batch."""
        target = inputs[("color_aug", 0, 0)]
        B = target.shape[0]
        sources = [f for f in self.frame_ids if f != 0]
        imgs = [target] + ([inputs[("color_aug", f, 0)] for f in sources] if compute_source_depth else [])
        d = self.depth_forward(torch.cat(imgs))  # targets first, then each source: (B * n, ...)
        outputs = {}
        for s in self.scales:
            outputs[("disp", s)] = d[("disp", s)][:B]
            outputs[("depth", 0, s)] = d[("depth", 0, s)][:B]
        for key in ("scale", "scale_probs", "attention"):
            if key in d:
                outputs[key] = d[key][:B]
        if compute_source_depth:
            for j, f in enumerate(sources):
                outputs[("depth_src", f)] = d[("depth", 0, 0)][B * (j + 1):B * (j + 2)]
        return outputs

    def _given_depth_outputs(self, depth: torch.Tensor) -> dict:
        """("depth", 0, s) and ("disp", s) = 1 / depth from a given target depth (B, 1, H, W) metres (the GT,
        ``model.diagnostics.oracle_depth``), at least ``min_depth`` (a GT 0 = invalid would put points at the camera
        centre); with ``recipe.v1_multiscale`` scale s is its nearest-neighbour (H/2^s, W/2^s) copy."""
        depth = full_precision(depth).clamp_min(self.config.min_depth)  # (B, 1, H, W)
        H, W = depth.shape[-2:]
        outputs = {}
        for s in self.scales:
            d = depth
            if s and self.config.recipe.v1_multiscale:
                d = F.interpolate(depth, (H // 2 ** s, W // 2 ** s), mode="nearest")  # (B, 1, H_s, W_s)
            outputs[("depth", 0, s)], outputs[("disp", s)] = d, 1.0 / d
        return outputs

    def forward(self, inputs: dict, compute_source_depth: bool = True, poses: dict | None = None,
                depth: torch.Tensor | None = None) -> dict:
        """The outputs dict of a batch (see the class docstring). ``compute_source_depth``: also the sources' depth
        ("depth_src", f), for Eq. 6. ``poses``: {f: ``T_src_tgt`` (B, 4, 4)} for every source f, used in place of the
        pose network (e.g. :func:`gt_poses`); then ("T", f) = ("T_init", f) = poses[f] and there are no residual
        stages. ``depth``: the target depth (B, 1, H, W) metres used in place of the depth network (the GT,
        ``model.diagnostics.oracle_depth``, a pose-only study): no depth network runs, no ("depth_src", f)."""
        target = inputs[("color_aug", 0, 0)]
        B = target.shape[0]
        sources = [f for f in self.frame_ids if f != 0]
        outputs = (self._depth_outputs(inputs, compute_source_depth) if depth is None
                   else self._given_depth_outputs(depth))
        if not sources:
            return outputs

        # all sources in one batch: (B * n_src, ...)
        n = len(sources)
        K, inv_K = inputs[("K", 0)].repeat(n, 1, 1), inputs[("inv_K", 0)].repeat(n, 1, 1)
        later = torch.tensor([f > 0 for f in sources], device=target.device).repeat_interleave(B)
        src_aug = torch.cat([inputs[("color_aug", f, 0)] for f in sources])
        if poses is not None:  # given (e.g. the GT relative poses): the pose network is not run
            T_given = torch.cat([poses[f] for f in sources])
            pose = {"T": T_given, "T_init": T_given, "T_res": [], "views": []}
        else:
            init = self._init_poses(inputs)  # the geometric A_0, or None: the initial PoseNet runs
            pose = self.pose_net(target.repeat(n, 1, 1, 1), src_aug, later,
                                 outputs[("depth", 0, 0)].repeat(n, 1, 1, 1), K, inv_K,
                                 **({} if init is None else {"init": init}))
        v1 = self.config.recipe.v1_multiscale
        for j, f in enumerate(sources):
            sl = slice(B * j, B * (j + 1))
            outputs[("T", f)] = pose["T"][sl]
            outputs[("T_init", f)] = pose["T_init"][sl]
            for i, (A, V) in enumerate(zip(pose["T_res"], pose["views"])):
                outputs[("T_res", f, i)] = A[sl]
                outputs[("color_stage", f, i)] = V[sl]
        for s in self.scales:
            ks = s if v1 else 0  # v1: the source, depth and intrinsics of scale s
            src = torch.cat([inputs[("color", f, ks)] for f in sources])  # (B * n, 3, H_s, W_s)
            K_s, inv_K_s = K, inv_K
            if ks:
                K_s, inv_K_s = inputs[("K", ks)].repeat(n, 1, 1), inputs[("inv_K", ks)].repeat(n, 1, 1)
            warped, _ = full_precision_warp(src, outputs[("depth", 0, s)].repeat(n, 1, 1, 1), pose["T"], K_s, inv_K_s)
            for j, f in enumerate(sources):
                outputs[("color", f, s)] = warped[B * j:B * (j + 1)]
        return outputs

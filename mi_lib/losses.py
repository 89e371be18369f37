"""Self-supervised training losses (MonoIndoor, Ji et al. ICCV 2021, Sec. 3.1, Eq. 1-7).

All functions are pure, follow the input's device and dtype and match Monodepth2
(Godard et al. 2019) numerically:

- :func:`dssim`               structural dissimilarity (the SSIM part of Eq. 3).
- :func:`photometric_error`   rho(I_t, I_t'->t), Eq. 3.
- :func:`min_reprojection`    per-pixel minimum over sources + auto-masking (Eq. 1, Monodepth2).
- :func:`smoothness_loss`     edge-aware smoothness on mean-normalised disparity, Eq. 5.
- :func:`depth_consistency`   SC-SfMLearner depth consistency, Eq. 6 (as SC-SfMLearner, Bian et al. 2019).
- :func:`total`               the overall objective L = L_A + tau L_s + gamma L_c, Eq. 7.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import torch
import torch.nn.functional as F

from mi_lib import geometry

__all__ = [
    "box_filter3",
    "dssim",
    "photometric_error",
    "min_reprojection",
    "smoothness_loss",
    "depth_consistency",
    "depth_consistency_loss",
    "total",
    "NonFiniteLoss",
    "known_speed_loss",
]

class NonFiniteLoss(RuntimeError):
    """A loss term of a training step is NaN or inf; the step was not taken."""


SSIM_C1 = 0.01 ** 2
SSIM_C2 = 0.03 ** 2


def _check_4d(name: str, x: torch.Tensor) -> None:
    if not torch.is_tensor(x) or x.dim() != 4:
        shape = tuple(x.shape) if torch.is_tensor(x) else type(x).__name__
        raise ValueError(f"{name}: expected a (B, C, H, W) tensor, got {shape}")


def box_filter3(x: torch.Tensor) -> torch.Tensor:
    """3x3 mean of an already padded map, as a separable (1x3 then 3x1) box filter.

    Equal to ``F.avg_pool2d(x, 3, stride=1)`` (no padding) but cheaper: 4 additions per
    pixel instead of 8, and no im2col.

    Args:
        x: (B, C, H+2, W+2) padded map.
    Returns:
        (B, C, H, W) local 3x3 means.
    """
    h = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]  # (B, C, H+2, W)
    v = h[..., :-2, :] + h[..., 1:-1, :] + h[..., 2:, :]  # (B, C, H, W)
    return v / 9.0


def dssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Structural dissimilarity clamp((1 - SSIM(x, y)) / 2, 0, 1) (Eq. 3, SSIM term).

    Exactly Monodepth2's ``SSIM`` module: 3x3 local statistics on reflection-padded
    (pad 1) inputs, C1 = 0.01**2, C2 = 0.03**2 (images in [0, 1]).

    Args:
        x, y: (B, C, H, W) images in [0, 1].
    Returns:
        (B, C, H, W) per-pixel, per-channel dissimilarity in [0, 1] (0 = identical).
    """
    _check_4d("dssim x", x)
    _check_4d("dssim y", y)
    if x.shape != y.shape:
        raise ValueError(f"dssim: x and y must have the same shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    c = x.shape[1]
    xp = F.pad(x, (1, 1, 1, 1), mode="reflect")  # (B, C, H+2, W+2)
    yp = F.pad(y, (1, 1, 1, 1), mode="reflect")
    # one box filter over the five statistics at once
    stats = box_filter3(torch.cat([xp, yp, xp * xp, yp * yp, xp * yp], dim=1))  # (B, 5C, H, W)
    mu_x, mu_y, e_xx, e_yy, e_xy = torch.split(stats, c, dim=1)
    sigma_x = e_xx - mu_x ** 2
    sigma_y = e_yy - mu_y ** 2
    sigma_xy = e_xy - mu_x * mu_y
    ssim_n = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    ssim_d = (mu_x ** 2 + mu_y ** 2 + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return torch.clamp((1 - ssim_n / ssim_d) / 2, 0, 1)


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Photometric reconstruction error rho (Eq. 3), Monodepth2's ``compute_reprojection_loss``.

    rho = alpha * mean_c DSSIM(pred, target) + (1 - alpha) * mean_c |pred - target|,
    where DSSIM = (1 - SSIM) / 2 (so alpha/2 (1 - SSIM) as written in Eq. 3).

    Args:
        pred: (B, C, H, W) synthesized image I_t'->t in [0, 1].
        target: (B, C, H, W) target image I_t in [0, 1].
        alpha: SSIM weight (0.85). alpha == 0 skips the SSIM computation (pure L1).
    Returns:
        (B, 1, H, W) per-pixel error.
    """
    _check_4d("photometric_error pred", pred)
    _check_4d("photometric_error target", target)
    if pred.shape != target.shape:
        raise ValueError(
            f"photometric_error: pred and target must have the same shape, got {tuple(pred.shape)} "
            f"and {tuple(target.shape)}"
        )
    l1 = (target - pred).abs().mean(1, keepdim=True)  # (B, 1, H, W)
    if alpha == 0:
        return l1
    ssim = dssim(pred, target).mean(1, keepdim=True)  # (B, 1, H, W)
    return alpha * ssim + (1 - alpha) * l1


def min_reprojection(
    reproj: torch.Tensor,
    identity: torch.Tensor | None = None,
    automask: bool = True,
    noise: float = 1e-5,
    min_reprojection: bool = True,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel minimum reprojection with auto-masking (Eq. 1; Monodepth2 ``compute_losses``).

    Monodepth2 semantics: identity (un-warped source) errors get ``randn * noise`` added to
    break ties, are concatenated *before* the warped errors, and the per-pixel minimum over
    all candidates is taken. A pixel is kept (automask True) when a warped source wins.
    With ``min_reprojection=False`` the sources are averaged first (Monodepth2's
    ``--avg_reprojection``), and the identity errors too.

    Args:
        reproj: (B, S, H, W) photometric errors of the S warped sources.
        identity: (B, S, H, W) errors of the un-warped sources vs the target, or None.
        automask: use the identity errors (ignored, i.e. False, when ``identity`` is None).
        noise: std of the tie-break noise added to ``identity``.
        min_reprojection: minimum over sources (True) or average (False).
        generator: optional torch.Generator for the noise (must live on the input's device).
    Returns:
        loss: (B, 1, H, W) per-pixel loss to average.
        mask: (B, 1, H, W) bool, True where a warped source won (all True without automask).
    """
    _check_4d("min_reprojection reproj", reproj)
    use_identity = automask and identity is not None
    if use_identity:
        _check_4d("min_reprojection identity", identity)
        if identity.shape != reproj.shape:
            raise ValueError(
                f"min_reprojection: identity must match reproj {tuple(reproj.shape)}, got {tuple(identity.shape)}"
            )
    rep = reproj if min_reprojection else reproj.mean(1, keepdim=True)  # (B, S|1, H, W)
    if not use_identity:
        loss = rep.min(1, keepdim=True)[0] if rep.shape[1] > 1 else rep
        return loss, torch.ones_like(loss, dtype=torch.bool)
    idt = identity if min_reprojection else identity.mean(1, keepdim=True)
    if noise:
        idt = idt + torch.randn(
            idt.shape, device=idt.device, dtype=idt.dtype, generator=generator
        ) * noise
    combined = torch.cat([idt, rep], dim=1)  # (B, 2S|2, H, W)
    loss, idx = combined.min(1, keepdim=True)  # (B, 1, H, W)
    return loss, idx >= idt.shape[1]


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness (Eq. 5) on mean-normalised disparity d* = d / mean(d).

    Monodepth2: ``norm_disp = disp / (disp.mean((2, 3)) + 1e-7)`` then ``get_smooth_loss``:
    mean |dx d*| exp(-mean_c |dx I|) + mean |dy d*| exp(-mean_c |dy I|)
    (forward differences, means over all valid difference positions).

    Args:
        disp: (B, 1, H, W) disparity (e.g. sigmoid output), any positive scale.
        image: (B, C, H, W) image at the same resolution, in [0, 1].
    Returns:
        scalar loss (not yet weighted by tau or 1/2**s).
    """
    _check_4d("smoothness_loss disp", disp)
    _check_4d("smoothness_loss image", image)
    if disp.shape[-2:] != image.shape[-2:] or disp.shape[0] != image.shape[0]:
        raise ValueError(
            f"smoothness_loss: disp {tuple(disp.shape)} and image {tuple(image.shape)} must share B, H, W"
        )
    d = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)  # (B, 1, H, W)
    gdx = (d[:, :, :, :-1] - d[:, :, :, 1:]).abs()  # (B, 1, H, W-1)
    gdy = (d[:, :, :-1, :] - d[:, :, 1:, :]).abs()  # (B, 1, H-1, W)
    gix = (image[:, :, :, :-1] - image[:, :, :, 1:]).abs().mean(1, keepdim=True)
    giy = (image[:, :, :-1, :] - image[:, :, 1:, :]).abs().mean(1, keepdim=True)
    return (gdx * torch.exp(-gix)).mean() + (gdy * torch.exp(-giy)).mean()


# ---- Eq. 6, depth consistency (as SC-SfMLearner, Bian et al. 2019): the target depth moved into the source view
# against the source depth sampled there, in the source frame (SC-SfMLearner's code, the default) or in the target
# frame (the paper's wording).
def depth_consistency(
    depth_tgt: torch.Tensor,
    depth_src: torch.Tensor,
    T_src_tgt: torch.Tensor,
    K: torch.Tensor,
    inv_K: torch.Tensor,
    frame: str = "source",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel depth consistency (Eq. 6), as SC-SfMLearner (Bian et al. 2019).

    Every target pixel is back-projected with D_t and moved into the source camera;
    its z there is D~ (the target depth expressed in the source view, ``computed_depth``).
    The source depth sampled bilinearly at the projected pixel is D' (``projected_depth``).
    ``frame="source"`` (default, SC-SfMLearner's code): diff = |D~ - D'| / (D~ + D'), in [0, 1].
    ``frame="target"`` (the paper's wording, "in the target frame"): the sampled source point D' K^-1 p' is moved
    back into the target camera, its z there D'_t, and diff = |D_t - D'_t| / (D_t + D'_t). Both are 0 for
    consistent depths and poses and equal for the identity pose; they weigh a depth error differently under motion.

    Args:
        depth_tgt: (B, 1, H, W) target depth D_t, metres.
        depth_src: (B, 1, H, W) source depth D_t', metres.
        T_src_tgt: (B, 4, 4) maps target-camera points to source-camera points.
        K, inv_K: (B, 4, 4) or (B, 3, 3) intrinsics at this resolution.
    Returns:
        diff: (B, 1, H, W) normalised depth difference.
        valid: (B, 1, H, W) bool, True where the point projects inside the source image
        and in front of the source camera.
    """
    _check_4d("depth_consistency depth_tgt", depth_tgt)
    _check_4d("depth_consistency depth_src", depth_src)
    if depth_tgt.shape != depth_src.shape or depth_tgt.shape[1] != 1:
        raise ValueError(
            f"depth_consistency: expected two (B, 1, H, W) depths of the same shape, got "
            f"{tuple(depth_tgt.shape)} and {tuple(depth_src.shape)}"
        )
    if frame not in ("source", "target"):
        raise ValueError(f"depth_consistency: frame must be 'source' or 'target', got {frame!r}")
    z, sampled, valid = geometry.warp_depth(depth_src, depth_tgt, T_src_tgt, K, inv_K)  # (B, 1, H, W) x3
    a, b = z, sampled  # the source-frame form
    if frame == "target":
        a, b = depth_tgt, _source_depth_in_target(depth_tgt, sampled, T_src_tgt, K, inv_K)
    # a + b > 0 wherever valid; the guard only keeps invalid pixels (z <= 0) finite
    diff = ((a - b).abs() / (a + b).clamp_min(1e-7)).clamp(0, 1)
    return diff, valid.bool()


def _source_depth_in_target(depth_tgt, sampled, T_src_tgt, K, inv_K) -> torch.Tensor:
    """z in the target camera of the source points D'(p') K^-1 p' (p': each target pixel's source pixel), (B, 1, H, W)."""
    B, _, H, W = depth_tgt.shape
    pix, _ = geometry.project(geometry.backproject(depth_tgt, inv_K), K, T_src_tgt)  # (B, H*W, 2)
    rays = geometry.to_4x4(inv_K)[:, :3, :3] @ torch.cat([pix.permute(0, 2, 1), pix.new_ones(B, 1, H * W)], 1)
    X_src = torch.cat([rays * sampled.view(B, 1, H * W), pix.new_ones(B, 1, H * W)], 1)  # (B, 4, H*W)
    return (geometry.invert_pose(T_src_tgt) @ X_src)[:, 2].view(B, 1, H, W)


def depth_consistency_loss(
    depth_tgt: torch.Tensor,
    depth_src: torch.Tensor,
    T_src_tgt: torch.Tensor,
    K: torch.Tensor,
    inv_K: torch.Tensor,
    frame: str = "source",
) -> torch.Tensor:
    """Scalar L_c (Eq. 6): :func:`depth_consistency` (in ``frame``) averaged over valid pixels (0 if none)."""
    diff, valid = depth_consistency(depth_tgt, depth_src, T_src_tgt, K, inv_K, frame)
    return torch.where(valid, diff, torch.zeros_like(diff)).sum() / valid.sum().clamp_min(1).to(diff.dtype)


def _get(d: Mapping, key, name: str) -> torch.Tensor:
    """d[key] as at least float32 (SSIM statistics and E[x^2] - mu^2 are unreliable in half precision)."""
    if key not in d:
        raise ValueError(f"total: {name} has no key {key!r} (needed for the requested frame_ids/scales)")
    x = d[key]
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def total(
    inputs: Mapping,
    outputs: Mapping,
    frame_ids: Sequence[int] = (0, -1, 1),
    scales: Sequence[int] = (0, 1, 2, 3),
    tau: float = 1e-3,
    gamma: float = 0.05,
    alpha: float = 0.85,
    per_pixel_min: bool = True,
    automask: bool = True,
    v1_multiscale: bool = False,
    consistency_frame: str = "source",
) -> dict[str, torch.Tensor]:
    """Overall objective L = L_A + tau L_s + gamma L_c (Eq. 7), Monodepth2 multi-scale semantics.

    Per scale s (Monodepth2 ``compute_losses``): photometric errors of
    ``outputs[("color", f, s)]`` (B,3,H,W) against ``inputs[("color", 0, 0)]``; identity
    errors of ``inputs[("color", f, 0)]`` (+ randn*1e-5 tie-break, fresh per scale);
    per-pixel min (:func:`min_reprojection`); smoothness of ``outputs[("disp", s)]``
    (B,1,H_s,W_s) vs ``inputs[("color", 0, s)]`` weighted tau / 2**s. Terms are averaged over
    scales. Consistency (Eq. 6) at scale 0 only, from ``outputs[("depth", 0, 0)]``,
    ``outputs[("depth_src", f)]``, ``outputs[("T", f)]``, ``inputs[("K", 0)]``,
    ``inputs[("inv_K", 0)]``, averaged over valid pixels then over sources; 0 when
    gamma == 0 or any of those keys is absent. ``consistency_frame``: Eq. 6 in the source frame (SC-SfMLearner's
    code, the default) or the target frame (the paper's wording), see :func:`depth_consistency`.

    ``per_pixel_min``: the minimum over sources (Eq. 1, default) or their average (Monodepth2's
    ``--avg_reprojection``; the config's ``train.min_reprojection``).

    ``v1_multiscale=True`` is Monodepth2's ``--v1_multiscale`` (Monodepth v1): at scale s the warped views
    ``outputs[("color", f, s)]`` are (B, 3, H/2^s, W/2^s) and are compared with ``inputs[("color", 0, s)]``, the
    identity errors use ``inputs[("color", f, s)]``. A pixel of error at scale 3 is 8 full-resolution pixels, so
    the loss basin around the right depth and pose is 8x wider (used by the CPU recipe to bootstrap training).

    Half-precision tensors (e.g. from ``torch.autocast``) are upcast to float32 and autocast is
    disabled inside, so the loss is always computed in float32 or float64.

    Returns:
        dict with scalars "loss" (to backprop) = photometric + tau * smoothness + gamma * consistency,
        "photometric" (mean over scales), "smoothness" (mean over scales of L_s / 2**s, unweighted
        by tau), "consistency" (L_c), "automask_frac" (detached fraction of pixels where an identity
        error won, at the first scale), and per-scale "loss/{s}" (Monodepth2's per-scale loss) and
        "photometric/{s}".
    """
    sources = [f for f in frame_ids if f != 0]
    if not sources:
        raise ValueError(f"total: frame_ids must contain at least one source besides 0, got {tuple(frame_ids)}")
    if not scales:
        raise ValueError("total: scales must be non-empty")
    target = _get(inputs, ("color", 0, 0), "inputs")  # (B, 3, H, W)
    with torch.autocast(target.device.type, enabled=False):
        return _total(inputs, outputs, sources, scales, tau, gamma, alpha, per_pixel_min, automask, target,
                      v1_multiscale, consistency_frame)


def _identity_errors(inputs, sources, s, target, alpha):
    """(B, S, H_s, W_s) photometric errors of the un-warped sources at scale s against ``target``."""
    return torch.cat([photometric_error(_get(inputs, ("color", f, s), "inputs"), target, alpha) for f in sources], 1)


def _total(inputs, outputs, sources, scales, tau, gamma, alpha, per_pixel_min, automask, target,
           v1_multiscale=False, consistency_frame="source"):
    """Body of :func:`total` (autocast disabled)."""
    identity = _identity_errors(inputs, sources, 0, target, alpha) if automask else None  # same at every scale

    out: dict[str, torch.Tensor] = {}
    photo_terms, smooth_terms = [], []
    automask_frac = None
    for s in scales:
        tgt, idt = target, identity
        if v1_multiscale and s:  # compare at this scale's resolution
            tgt = _get(inputs, ("color", 0, s), "inputs")  # (B, 3, H_s, W_s)
            idt = _identity_errors(inputs, sources, s, tgt, alpha) if automask else None
        reproj = torch.cat(
            [photometric_error(_get(outputs, ("color", f, s), "outputs"), tgt, alpha) for f in sources], 1
        )  # (B, S, H, W)
        per_pixel, mask = min_reprojection(
            reproj, idt, automask=automask, min_reprojection=per_pixel_min
        )
        photo = per_pixel.mean()
        disp, color = _get(outputs, ("disp", s), "outputs"), _get(inputs, ("color", 0, s), "inputs")
        smooth = smoothness_loss(disp, color) / (2 ** s)
        if automask_frac is None:
            automask_frac = 1.0 - mask.detach().to(photo.dtype).mean() if automask else photo.new_zeros(())
        photo_terms.append(photo)
        smooth_terms.append(smooth)
        out[f"photometric/{s}"] = photo
        out[f"loss/{s}"] = photo + tau * smooth

    photometric = torch.stack(photo_terms).mean()
    smoothness = torch.stack(smooth_terms).mean()
    consistency = photometric.new_zeros(())
    if gamma:
        depth_key = ("depth", 0, 0)
        have = depth_key in outputs and ("K", 0) in inputs and ("inv_K", 0) in inputs
        if have and all(("depth_src", f) in outputs and ("T", f) in outputs for f in sources):
            terms = [
                depth_consistency_loss(
                    _get(outputs, depth_key, "outputs"), _get(outputs, ("depth_src", f), "outputs"),
                    _get(outputs, ("T", f), "outputs"), _get(inputs, ("K", 0), "inputs"),
                    _get(inputs, ("inv_K", 0), "inputs"), consistency_frame,
                )
                for f in sources
            ]
            consistency = torch.stack(terms).mean()

    out["photometric"] = photometric
    out["smoothness"] = smoothness
    out["consistency"] = consistency
    out["automask_frac"] = automask_frac
    out["loss"] = photometric + tau * smoothness + gamma * consistency
    return out


def known_speed_loss(outputs: Mapping, frame_ids: Sequence[int], speed: float) -> torch.Tensor:
    """PackNet-SfM's weak velocity supervision: the mean over sources f and the batch of |‖t‖ - speed |f|| (metres),
    for the initial ``outputs[("T_init", f)]`` and the composed ``outputs[("T", f)]`` translation (each (B, 4, 4)
    ``T_src_tgt``; the initial one once when they are the same tensor). ``speed``: the camera's known speed, metres
    per frame of ``frame_ids`` offset (``train.known_speed``). With it the translation, and so the depth and S,
    are metric. 0-dim float32 tensor."""
    terms = []
    for f in frame_ids:
        if f == 0:
            continue
        T, T0 = _get(outputs, ("T", f), "outputs"), outputs.get(("T_init", f))
        for M in ([T] if T0 is None or T0 is T else [T0, T]):
            t = M[:, :3, 3].float()
            terms.append((t.norm(dim=1) - float(speed) * abs(f)).abs().mean())
    if not terms:
        raise ValueError(f"known_speed_loss: frame_ids must contain a source besides 0, got {tuple(frame_ids)}")
    return torch.stack(terms).mean()

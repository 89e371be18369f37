"""Known-answer tests for mi_lib.losses (MonoIndoor Eq. 1-7, Monodepth2 semantics)."""
import math

import pytest
import torch
import torch.nn.functional as F

from mi_lib import losses

C1, C2 = 0.01 ** 2, 0.03 ** 2


def _dssim_from_definition(x, y):
    """(1 - SSIM) / 2 clamped to [0, 1], written from the SSIM paper's definition (Wang, Bovik, Sheikh, Simoncelli,
    IEEE TIP 2004, Eq. 6-16) pixel by pixel in float64: a 3x3 window of uniform weights w_i = 1/9 around each pixel,
    the image mirrored at its border without repeating the edge pixel (index -1 reads 1, index H reads H - 2), the
    weighted statistics mu = sum w x, sigma^2 = sum w (x - mu)^2, sigma_xy = sum w (x - mu_x)(y - mu_y), and SSIM as
    the product of luminance l, contrast c and structure s with C3 = C2 / 2 (the paper's Eq. 13 follows from it)."""
    B, C, H, W = x.shape
    xs, ys = x.detach().double().tolist(), y.detach().double().tolist()
    mirror = lambda i, n: -i if i < 0 else (2 * (n - 1) - i if i >= n else i)  # noqa: E731
    C3 = C2 / 2
    out = torch.zeros(B, C, H, W, dtype=torch.float64)
    for b in range(B):
        for ch in range(C):
            for i in range(H):
                for j in range(W):
                    win = [(mirror(i + di, H), mirror(j + dj, W)) for di in (-1, 0, 1) for dj in (-1, 0, 1)]
                    a = [xs[b][ch][r][c] for r, c in win]
                    v = [ys[b][ch][r][c] for r, c in win]
                    mx, my = sum(a) / 9, sum(v) / 9
                    vx = sum((t - mx) ** 2 for t in a) / 9
                    vy = sum((t - my) ** 2 for t in v) / 9
                    cxy = sum((t - mx) * (u - my) for t, u in zip(a, v)) / 9
                    sx, sy = math.sqrt(vx), math.sqrt(vy)
                    lum = (2 * mx * my + C1) / (mx ** 2 + my ** 2 + C1)
                    con = (2 * sx * sy + C2) / (vx + vy + C2)
                    struct = (cxy + C3) / (sx * sy + C3)
                    out[b, ch, i, j] = min(max((1 - lum * con * struct) / 2, 0.0), 1.0)
    return out.to(x.dtype)


def _K(b, fx, fy, cx, cy, dtype=torch.float64):
    K = torch.eye(4, dtype=dtype).repeat(b, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = fx, fy, cx, cy
    return K, torch.linalg.inv(K)


def _translation(b, t, dtype=torch.float64):
    T = torch.eye(4, dtype=dtype).repeat(b, 1, 1)
    T[:, :3, 3] = torch.tensor(t, dtype=dtype)
    return T


# ------------------------------------------------------------------------------------------------ SSIM
def test_box_filter_equals_avg_pool():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 11, 17, generator=g)
    xp = torch.nn.ReflectionPad2d(1)(x)
    ref = F.avg_pool2d(xp, 3, 1)
    out = losses.box_filter3(xp)
    assert out.shape == x.shape
    assert torch.allclose(out, ref, atol=1e-6, rtol=0)


def test_dssim_zero_symmetric_and_matches_the_definition():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(2, 3, 12, 16, generator=g, dtype=torch.float64)
    y = (x + 0.2 * torch.randn(x.shape, generator=g, dtype=torch.float64)).clamp(0, 1)
    assert losses.dssim(x, x).abs().max() < 1e-12
    d = losses.dssim(x, y)
    assert d.shape == x.shape
    assert torch.allclose(d, losses.dssim(y, x), atol=1e-12)
    assert torch.allclose(d, _dssim_from_definition(x, y), atol=1e-10)
    assert (d >= 0).all() and (d <= 1).all() and d.max() > 0.01
    # float32 stays close to the reference too
    assert torch.allclose(losses.dssim(x.float(), y.float()), _dssim_from_definition(x.float(), y.float()), atol=1e-4)


def test_dssim_constant_images_analytic():
    a, b = 0.3, 0.5
    x = torch.full((1, 1, 5, 6), a, dtype=torch.float64)
    y = torch.full((1, 1, 5, 6), b, dtype=torch.float64)
    # sigmas are 0 -> SSIM = (2ab + C1) / (a^2 + b^2 + C1)
    expect = (a - b) ** 2 / (2 * (a * a + b * b + C1))
    assert torch.allclose(losses.dssim(x, y), torch.full_like(x, expect), atol=1e-12)
    assert torch.allclose(_dssim_from_definition(x, y), torch.full_like(x, expect), atol=1e-12)  # the oracle too


def test_dssim_of_an_offset_image_is_the_luminance_term_alone():
    """y = x + d leaves every local variance and covariance as it is: c * s = 1, so SSIM = l of the local means."""
    g = torch.Generator().manual_seed(4)
    x = 0.2 + 0.5 * torch.rand(1, 1, 6, 7, generator=g, dtype=torch.float64)
    d = 0.1
    mu = F.avg_pool2d(F.pad(x, (1, 1, 1, 1), mode="reflect"), 3, 1)  # the 3x3 local means
    lum = (2 * mu * (mu + d) + C1) / (mu ** 2 + (mu + d) ** 2 + C1)
    assert torch.allclose(losses.dssim(x, x + d), (1 - lum) / 2, atol=1e-12)
    assert torch.allclose(_dssim_from_definition(x, x + d), (1 - lum) / 2, atol=1e-12)


def test_dssim_rejects_bad_shapes():
    with pytest.raises(ValueError, match="same shape"):
        losses.dssim(torch.rand(1, 3, 4, 4), torch.rand(1, 3, 4, 5))
    with pytest.raises(ValueError, match=r"\(B, C, H, W\)"):
        losses.dssim(torch.rand(3, 4, 4), torch.rand(3, 4, 4))


# ---------------------------------------------------------------------------------------- photometric
def test_photometric_error_identical_and_constant_offset():
    g = torch.Generator().manual_seed(2)
    x = torch.rand(2, 3, 8, 10, generator=g, dtype=torch.float64)
    p = losses.photometric_error(x, x)
    assert p.shape == (2, 1, 8, 10) and p.abs().max() < 1e-12
    # L1 only: exactly the offset
    off = 0.1
    assert torch.allclose(losses.photometric_error(x + off, x, alpha=0.0), torch.full_like(p, off), atol=1e-12)
    # constant images: alpha * (a-b)^2 / (2 (a^2 + b^2 + C1)) + (1 - alpha) |a - b|
    a, b, alpha = 0.2, 0.45, 0.85
    xa = torch.full((1, 3, 6, 7), a, dtype=torch.float64)
    xb = torch.full((1, 3, 6, 7), b, dtype=torch.float64)
    expect = alpha * (a - b) ** 2 / (2 * (a * a + b * b + C1)) + (1 - alpha) * abs(a - b)
    got = losses.photometric_error(xa, xb, alpha)
    assert torch.allclose(got, torch.full((1, 1, 6, 7), expect, dtype=torch.float64))


def test_photometric_error_matches_the_definition_and_gradcheck():
    g = torch.Generator().manual_seed(3)
    x = torch.rand(1, 2, 5, 6, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.rand(1, 2, 5, 6, generator=g, dtype=torch.float64)
    ref = 0.85 * _dssim_from_definition(x, y).mean(1, True) + 0.15 * (x - y).abs().mean(1, True)
    assert torch.allclose(losses.photometric_error(x, y), ref, atol=1e-10)
    assert torch.autograd.gradcheck(lambda a: losses.photometric_error(a, y), (x,), eps=1e-6, atol=1e-5)


# ----------------------------------------------------------------------------------- min reprojection
def test_min_reprojection_picks_minimum_and_automask():
    # 1 batch, 2 sources, 1x4 pixels
    reproj = torch.tensor([[[[0.5, 0.1, 0.9, 0.4]], [[0.3, 0.8, 0.7, 0.6]]]])
    identity = torch.tensor([[[[0.2, 0.9, 0.9, 0.9]], [[0.9, 0.9, 0.6, 0.35]]]])
    loss, mask = losses.min_reprojection(reproj, identity, noise=0.0)
    assert loss.shape == (1, 1, 1, 4) and mask.shape == (1, 1, 1, 4) and mask.dtype == torch.bool
    assert torch.allclose(loss[0, 0, 0], torch.tensor([0.2, 0.1, 0.6, 0.35]))
    assert mask[0, 0, 0].tolist() == [False, True, False, False]
    # the default 1e-5 tie-break noise does not change these decisions
    loss_n, mask_n = losses.min_reprojection(reproj, identity)
    assert torch.equal(mask_n, mask) and torch.allclose(loss_n, loss, atol=1e-4)
    # no automask: plain per-pixel minimum over sources, every pixel kept
    loss2, mask2 = losses.min_reprojection(reproj, identity, automask=False)
    assert torch.allclose(loss2[0, 0, 0], torch.tensor([0.3, 0.1, 0.7, 0.4])) and mask2.all()
    loss3, mask3 = losses.min_reprojection(reproj, None)
    assert torch.equal(loss3, loss2) and mask3.all()
    # average reprojection (Monodepth2 --avg_reprojection): mean over sources, identity averaged too
    loss4, mask4 = losses.min_reprojection(reproj, identity, noise=0.0, min_reprojection=False)
    avg_r = reproj.mean(1)[0, 0]  # [0.4, 0.45, 0.8, 0.5]
    avg_i = identity.mean(1)[0, 0]  # [0.55, 0.9, 0.75, 0.625]
    assert torch.allclose(loss4[0, 0, 0], torch.minimum(avg_r, avg_i))
    assert mask4[0, 0, 0].tolist() == [True, True, False, True]
    loss5, _ = losses.min_reprojection(reproj, None, min_reprojection=False)
    assert torch.allclose(loss5[0, 0, 0], avg_r)


def test_min_reprojection_noise_follows_dtype():
    r = torch.ones(1, 1, 2, 2, dtype=torch.float64)
    loss, mask = losses.min_reprojection(r, r.clone())  # exact tie, broken by noise
    assert loss.dtype == torch.float64 and (loss - 1).abs().max() < 1e-4


# ----------------------------------------------------------------------------------------- smoothness
def test_smoothness_constant_and_ramp():
    H, W = 5, 8
    img = torch.full((1, 3, H, W), 0.5, dtype=torch.float64)
    assert losses.smoothness_loss(torch.full((1, 1, H, W), 0.3, dtype=torch.float64), img) < 1e-12
    a, b = 0.2, 0.05
    ramp = (a + b * torch.arange(W, dtype=torch.float64)).view(1, 1, 1, W).expand(1, 1, H, W).contiguous()
    mean = a + b * (W - 1) / 2
    expect = b / (mean + 1e-7)  # |dx d*| constant, dy = 0, flat image -> weight 1
    assert math.isclose(losses.smoothness_loss(ramp, img).item(), expect, rel_tol=1e-10)
    # a vertical step edge (all channels jump by 0.4 between columns 3 and 4) down-weights that difference by e^-0.4
    edge = img.clone()
    edge[..., 4:] += 0.4
    expect_edge = expect * ((W - 2) + math.exp(-0.4)) / (W - 1)
    assert math.isclose(losses.smoothness_loss(ramp, edge).item(), expect_edge, rel_tol=1e-10)
    # scale invariance of the mean-normalised disparity
    assert math.isclose(losses.smoothness_loss(3 * ramp, edge).item(), expect_edge, rel_tol=1e-6)


def test_smoothness_gradcheck():
    g = torch.Generator().manual_seed(4)
    disp = (torch.rand(1, 1, 4, 5, generator=g, dtype=torch.float64) + 0.1).requires_grad_()
    img = torch.rand(1, 3, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(losses.smoothness_loss, (disp, img), eps=1e-6, atol=1e-5)


# ---------------------------------------------------------------------------------- depth consistency
def test_depth_consistency_identity_pose_is_zero():
    g = torch.Generator().manual_seed(5)
    depth = torch.rand(2, 1, 6, 8, generator=g, dtype=torch.float64) + 0.5
    K, inv_K = _K(2, 5.0, 5.0, 3.5, 2.5)
    diff, valid = losses.depth_consistency(depth, depth, _translation(2, [0, 0, 0]), K, inv_K)
    assert diff.shape == valid.shape == (2, 1, 6, 8) and valid.dtype == torch.bool
    # (geometry.project divides by z + 1e-7, hence ~1e-7 pixel offsets on a random depth map)
    assert valid.all() and diff.abs().max() < 1e-5


def test_depth_consistency_forward_translation_analytic():
    H, W, d, tz = 6, 8, 2.0, 0.5
    K, inv_K = _K(1, 6.0, 6.0, 3.5, 2.5)
    depth_t = torch.full((1, 1, H, W), d, dtype=torch.float64)
    T = _translation(1, [0, 0, tz])  # target points move 0.5 m further away in the source camera
    # consistent: the fronto-parallel plane is at d + tz in the source view
    diff, valid = losses.depth_consistency(depth_t, torch.full_like(depth_t, d + tz), T, K, inv_K)
    assert valid.all() and diff.abs().max() < 1e-9
    # inconsistent: the source predicts the plane at c
    c = 1.5
    diff, valid = losses.depth_consistency(depth_t, torch.full_like(depth_t, c), T, K, inv_K)
    expect = abs(d + tz - c) / (d + tz + c)
    assert valid.all() and torch.allclose(diff, torch.full_like(diff, expect), atol=1e-9)
    loss = losses.depth_consistency_loss(depth_t, torch.full_like(depth_t, c), T, K, inv_K)
    assert math.isclose(loss.item(), expect, rel_tol=1e-9)


def test_depth_consistency_lateral_translation_valid_mask():
    H, W, d, fx = 4, 10, 2.0, 10.0
    K, inv_K = _K(1, fx, fx, 4.5, 1.5)
    depth_t = torch.full((1, 1, H, W), d, dtype=torch.float64)
    T = _translation(1, [0.55, 0, 0])  # shifts projections by fx * tx / d = 2.75 px to the right
    c = 3.0
    diff, valid = losses.depth_consistency(depth_t, torch.full_like(depth_t, c), T, K, inv_K)
    # columns 7, 8, 9 land at u' >= 9.75, outside the image (beyond both W - 1 and the pixel extent W - 0.5)
    expect_valid = torch.tensor([True] * 7 + [False] * 3).expand(H, W)
    assert torch.equal(valid[0, 0], expect_valid)
    assert torch.allclose(diff[valid], torch.full_like(diff[valid], (c - d) / (c + d)))
    loss = losses.depth_consistency_loss(depth_t, torch.full_like(depth_t, c), T, K, inv_K)
    assert math.isclose(loss.item(), (c - d) / (c + d), rel_tol=1e-9)


# --------------------------------------------------------------------------------------------- total
def _toy_batch(B=2, H=16, W=24, scales=(0, 1, 2, 3), seed=0, grad=True):
    g = torch.Generator().manual_seed(seed)
    inputs, outputs = {}, {}
    for f in (0, -1, 1):
        for s in scales:
            inputs[("color", f, s)] = torch.rand(B, 3, H // 2 ** s, W // 2 ** s, generator=g)
    K, inv_K = _K(B, 20.0, 20.0, (W - 1) / 2, (H - 1) / 2, dtype=torch.float32)
    inputs[("K", 0)], inputs[("inv_K", 0)] = K, inv_K
    for s in scales:
        outputs[("disp", s)] = (torch.rand(B, 1, H // 2 ** s, W // 2 ** s, generator=g) + 0.05).requires_grad_(grad)
        for f in (-1, 1):
            outputs[("color", f, s)] = torch.rand(B, 3, H, W, generator=g).requires_grad_(grad)
    outputs[("depth", 0, 0)] = (torch.rand(B, 1, H, W, generator=g) + 1.0).requires_grad_(grad)
    for f in (-1, 1):
        outputs[("depth_src", f)] = (torch.rand(B, 1, H, W, generator=g) + 1.0).requires_grad_(grad)
        outputs[("T", f)] = _translation(B, [0.02 * f, 0.0, 0.05 * f], dtype=torch.float32)
    return inputs, outputs


def _monodepth2_reference(inputs, outputs, scales, tau):
    """Monodepth2's compute_losses (default options) written out independently."""
    def reproj(pred, target):
        return 0.85 * _dssim_from_definition(pred, target).mean(1, True) + 0.15 * (target - pred).abs().mean(1, True)

    total = 0
    target = inputs[("color", 0, 0)]
    for s in scales:
        r = torch.cat([reproj(outputs[("color", f, s)], target) for f in (-1, 1)], 1)
        i = torch.cat([reproj(inputs[("color", f, 0)], target) for f in (-1, 1)], 1)
        to_opt, _ = torch.min(torch.cat([i, r], 1), 1)
        disp = outputs[("disp", s)]
        norm = disp / (disp.mean(2, True).mean(3, True) + 1e-7)
        gx = (norm[..., :-1] - norm[..., 1:]).abs()
        gy = (norm[..., :-1, :] - norm[..., 1:, :]).abs()
        color = inputs[("color", 0, s)]
        ix = (color[..., :-1] - color[..., 1:]).abs().mean(1, True)
        iy = (color[..., :-1, :] - color[..., 1:, :]).abs().mean(1, True)
        smooth = (gx * torch.exp(-ix)).mean() + (gy * torch.exp(-iy)).mean()
        total = total + to_opt.mean() + tau * smooth / 2 ** s
    return total / len(scales)


def test_total_named_terms_gradients_and_monodepth2_match():
    scales = (0, 1, 2, 3)
    inputs, outputs = _toy_batch(scales=scales)
    out = losses.total(inputs, outputs, scales=scales, tau=1e-3, gamma=0.05)
    for k in ("loss", "photometric", "smoothness", "consistency", "automask_frac"):
        assert out[k].dim() == 0 and torch.isfinite(out[k]), k
    assert 0 <= out["automask_frac"].item() <= 1 and not out["automask_frac"].requires_grad
    assert out["consistency"].item() > 0
    expect = out["photometric"] + 1e-3 * out["smoothness"] + 0.05 * out["consistency"]
    assert torch.allclose(out["loss"], expect)
    ref = _monodepth2_reference(inputs, outputs, scales, 1e-3)
    assert abs((out["loss"] - 0.05 * out["consistency"]).item() - ref.item()) < 1e-4  # tie-break noise only
    out["loss"].backward()
    for key in [("disp", 0), ("disp", 3), ("color", -1, 2), ("depth", 0, 0), ("depth_src", 1)]:
        grad = outputs[key].grad
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0, key


def test_total_consistency_skipped_and_automask_extremes():
    inputs, outputs = _toy_batch(scales=(0,), grad=False)
    assert losses.total(inputs, outputs, scales=(0,), gamma=0.0)["consistency"].item() == 0.0
    del outputs[("depth_src", 1)]
    assert losses.total(inputs, outputs, scales=(0,), gamma=0.05)["consistency"].item() == 0.0
    # perfect reconstruction: warped views equal the target -> photometric ~ 0 and no pixel masked
    for f in (-1, 1):
        outputs[("color", f, 0)] = inputs[("color", 0, 0)].clone()
    out = losses.total(inputs, outputs, scales=(0,))
    assert out["photometric"].item() < 1e-6 and out["automask_frac"].item() == 0.0
    # static camera: sources equal the target, warped views are garbage -> identity wins everywhere
    for f in (-1, 1):
        inputs[("color", f, 0)] = inputs[("color", 0, 0)].clone()
        outputs[("color", f, 0)] = 1 - inputs[("color", 0, 0)]
    out = losses.total(inputs, outputs, scales=(0,))
    assert out["automask_frac"].item() == 1.0 and out["photometric"].item() < 1e-4
    out = losses.total(inputs, outputs, scales=(0,), automask=False)
    assert out["automask_frac"].item() == 0.0 and out["photometric"].item() > 0.1


def test_total_rejects_no_sources():
    inputs, outputs = _toy_batch(scales=(0,), grad=False)
    with pytest.raises(ValueError, match="source"):
        losses.total(inputs, outputs, frame_ids=(0,), scales=(0,))
    del inputs[("color", 1, 0)]
    with pytest.raises(ValueError, match="inputs has no key"):
        losses.total(inputs, outputs, scales=(0,))


def test_total_upcasts_half_precision():
    inputs, outputs = _toy_batch(B=1, H=8, W=8, scales=(0,), grad=False)
    ref = losses.total(inputs, outputs, scales=(0,))
    half = {k: (v.bfloat16() if k[0] in ("color", "disp", "depth", "depth_src") else v) for k, v in outputs.items()}
    out = losses.total(inputs, half, scales=(0,))
    assert out["loss"].dtype == torch.float32 and torch.isfinite(out["loss"])
    assert abs(out["loss"].item() - ref["loss"].item()) < 0.02 * ref["loss"].item()


def test_depth_consistency_source_and_target_forms():
    """Eq. 6 in SC-SfMLearner's source frame (the default) and in the paper's target frame: both 0 for consistent
    depth under pure forward translation, equal for the identity pose, and each equal to its closed form for a
    source depth wrong by a factor s: source |1 - s| / (1 + s), target |(1 - s)(z - t)| / ((1 + s)(z - t) + 2t)."""
    from mi_lib.geometry import make_T
    B, H, W, t = 1, 6, 8, 0.3
    K = torch.tensor([[[20.0, 0, 3.5, 0], [0, 20.0, 2.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]], dtype=torch.float64)
    inv_K = torch.inverse(K)
    z = torch.full((B, 1, H, W), 2.0, dtype=torch.float64)  # a fronto-parallel wall at 2 m
    fwd = make_T(torch.eye(3, dtype=torch.float64)[None], torch.tensor([[0.0, 0.0, -t]], dtype=torch.float64))
    # the camera moves forward by t: the wall is at z - t in the source, same pixel rays at the centre
    for frame in ("source", "target"):
        diff, valid = losses.depth_consistency(z, z - t, fwd, K, inv_K, frame)
        assert valid.sum() > H * W // 2 and diff[valid].abs().max() < 1e-9, frame  # the border leaves the view
        eye = torch.eye(4, dtype=torch.float64)[None]
        d_id, _ = losses.depth_consistency(z, 1.3 * z, eye, K, inv_K, frame)
        torch.testing.assert_close(d_id, torch.full_like(z, 0.3 / 2.3))
    s = 1.2
    src, valid = losses.depth_consistency(z, s * (z - t), fwd, K, inv_K, "source")
    tgt, _ = losses.depth_consistency(z, s * (z - t), fwd, K, inv_K, "target")
    torch.testing.assert_close(src[valid], torch.full_like(src[valid], abs(1 - s) / (1 + s)))
    want = abs((1 - s) * (2 - t)) / ((1 + s) * (2 - t) + 2 * t)
    torch.testing.assert_close(tgt[valid], torch.full_like(tgt[valid], want))
    with pytest.raises(ValueError, match="frame must be"):
        losses.depth_consistency(z, z, fwd, K, inv_K, "world")

"""The cost-volume pose encoder (``model.recipe.pose_encoder = "correlation"``): known answers, shapes, gradients."""
import pytest
import torch

from mi_lib.config.loading import resolve
from mi_lib.model import MonoIndoor
from mi_lib.networks.pose_corr import CorrelationPoseEncoder, local_correlation
from mi_lib.networks.pose_decoder import PoseDecoder
from mi_lib.networks.residual_pose import ResidualPoseNet


def test_local_correlation_finds_a_known_shift():
    g = torch.Generator().manual_seed(0)
    a = torch.nn.functional.normalize(torch.randn(2, 8, 12, 16, generator=g), dim=1)
    dy, dx, r = 1, -2, 3
    b = torch.roll(a, shifts=(dy, dx), dims=(2, 3))  # b(y + dy, x + dx) = a(y, x)
    cv = local_correlation(a, b, r)  # (2, 49, 12, 16)
    assert cv.shape == (2, (2 * r + 1) ** 2, 12, 16)
    k = (dy + r) * (2 * r + 1) + (dx + r)  # row-major, dy outer
    inner = cv[:, :, r:-r, r:-r]
    assert (inner.argmax(1) == k).all()
    torch.testing.assert_close(inner[:, k], torch.full_like(inner[:, k], 1 / 8))  # mean over C of |a|^2 = 1/C


def test_local_correlation_zero_padding_and_bad_shapes():
    a = torch.ones(1, 2, 4, 5)
    cv = local_correlation(a, a, 1)
    assert cv[0, 4].eq(1).all()  # zero displacement everywhere
    assert cv[0, 0, 0, 0] == 0 and cv[0, 0, 1, 1] == 1  # (-1, -1) falls outside at the corner only
    with pytest.raises(ValueError, match="one shape"):
        local_correlation(a, torch.ones(1, 2, 4, 6), 1)


def test_local_correlation_gradcheck_float64():
    g = torch.Generator().manual_seed(1)
    a = torch.randn(1, 2, 4, 5, dtype=torch.float64, generator=g, requires_grad=True)
    b = torch.randn(1, 2, 4, 5, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, y: local_correlation(x, y, 1), (a, b))


def test_encoder_interface_matches_the_resnet_pose_encoder():
    enc = CorrelationPoseEncoder(width=16)
    feats = enc(torch.rand(2, 6, 64, 96))
    assert [f.shape[1] for f in feats] == enc.num_ch_enc
    assert [f.shape[-2:] for f in feats] == [(64 // 2 ** (i + 1), 96 // 2 ** (i + 1)) for i in range(5)]
    aa, t = PoseDecoder(enc.num_ch_enc, 1, 1, hidden=64)(feats)
    assert aa.shape == t.shape == (2, 1, 1, 3)
    with pytest.raises(ValueError, match="frame pair"):
        enc(torch.rand(2, 3, 64, 96))


def test_residual_pose_net_with_correlation_encoder_trains():
    torch.manual_seed(0)
    net = ResidualPoseNet(width=16, num_residual=1, encoder="correlation")
    tgt, src = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    K = torch.tensor([[[60.0, 0, 47.5, 0], [0, 60.0, 31.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]]).repeat(2, 1, 1)
    out = net(tgt, src, torch.tensor([True, False]), torch.full((2, 1, 64, 96), 2.0), K, torch.linalg.inv(K))
    assert out["T"].shape == (2, 4, 4) and len(out["views"]) == 1
    out["T"][:, :3, 3].sum().backward()
    assert net.encoder.features[0][0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="unknown pose encoder"):
        ResidualPoseNet(width=16, encoder="flow")
    with pytest.raises(ValueError, match="pretrained"):
        ResidualPoseNet(width=16, pretrained=True, encoder="correlation")


def test_config_switch_builds_the_correlation_encoder():
    m = MonoIndoor(resolve("full,tiny", None, ["model.recipe.pose_encoder=correlation"]).model)
    assert isinstance(m.pose_net.encoder, CorrelationPoseEncoder)

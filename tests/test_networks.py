"""Tests for mi_lib.networks: Monodepth2 encoder/decoders and MonoIndoor's scale networks (Sec. 3.2, Eq. 9-11)."""
import os

import pytest
import torch
import torchvision

from mi_lib.networks.depth_decoder import DepthDecoder, decoder_channels
from mi_lib.networks.scale_heads import DirectScaleHead, ProbabilisticScaleHead
from mi_lib.networks.pose_decoder import PoseDecoder
from mi_lib.networks.resnet_encoder import ResnetEncoder, imagenet_weights_location
from mi_lib.networks.layers import SafeBatchNorm2d
from mi_lib.networks.scale_net import ScaleCNN, ScaleNet, ScaleRegressor, build_scale_net
from mi_lib.networks.attention import SelfAttention


def n_params(m):
    return sum(p.numel() for p in m.parameters())


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def tiny_features():
    torch.manual_seed(0)
    enc = ResnetEncoder(18, width=16).eval()
    with torch.no_grad():
        return enc, enc(torch.rand(2, 3, 64, 96))


# ---------------------------------------------------------------- encoder
@pytest.mark.parametrize("width,n_img", [(64, 1), (64, 2), (16, 1), (16, 2)])
def test_encoder_shapes(width, n_img):
    enc = ResnetEncoder(18, width=width, num_input_images=n_img)
    assert enc.num_ch_enc == [width, width, 2 * width, 4 * width, 8 * width]
    assert enc.encoder.conv1.in_channels == 3 * n_img
    feats = enc(torch.rand(2, 3 * n_img, 64, 96))
    assert len(feats) == 5
    for i, (f, c) in enumerate(zip(feats, enc.num_ch_enc)):
        assert f.shape == (2, c, 64 // 2 ** (i + 1), 96 // 2 ** (i + 1))


def test_encoder_resnet50_channels():
    enc = ResnetEncoder(50, width=16)
    assert enc.num_ch_enc == [16, 64, 128, 256, 512]
    assert [f.shape[1] for f in enc(torch.rand(1, 3, 64, 64))] == enc.num_ch_enc
    assert ResnetEncoder(18).num_ch_enc == [64, 64, 128, 256, 512]


def test_encoder_keys_and_weights_match_torchvision():
    tv = torchvision.models.resnet18().eval()
    tv_state = {k: v for k, v in tv.state_dict().items() if not k.startswith("fc.")}
    enc = ResnetEncoder(18, width=64).eval()
    assert list(enc.encoder.state_dict().keys()) == list(tv_state.keys())
    enc.encoder.load_state_dict(tv_state)  # strict
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        feats = enc(x)
        y = (x - 0.45) / 0.225
        y = tv.layer1(tv.maxpool(tv.relu(tv.bn1(tv.conv1(y)))))
        y = tv.layer4(tv.layer3(tv.layer2(y)))
    torch.testing.assert_close(feats[-1], y)
    assert n_params(enc) == n_params(tv) - 512 * 1000 - 1000  # 11,176,512


def test_encoder_normalisation_applied():
    enc = ResnetEncoder(18, width=16).eval()
    x = torch.rand(1, 3, 32, 32)
    e = enc.encoder
    with torch.no_grad():
        expected = e.relu(e.bn1(e.conv1((x - 0.45) / 0.225)))
        raw = e.relu(e.bn1(e.conv1(x)))
        got = enc(x)[0]
    torch.testing.assert_close(got, expected)
    assert not torch.allclose(got, raw)


def test_encoder_bad_inputs():
    enc = ResnetEncoder(18, width=16)
    with pytest.raises(ValueError, match=r"H=60, W=64"):
        enc(torch.rand(1, 3, 60, 64))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\).*\(1, 6, 64, 64\)"):
        enc(torch.rand(1, 6, 64, 64))
    with pytest.raises(ValueError, match="width=64"):
        ResnetEncoder(18, pretrained=True, width=16)
    with pytest.raises(ValueError, match="num_layers"):
        ResnetEncoder(101)


def test_pretrained_offline_fails_clearly(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))

    def no_network(*a, **k):
        raise OSError("network unreachable")

    monkeypatch.setattr(torch.hub, "download_url_to_file", no_network)
    path, url = imagenet_weights_location(18)
    assert path == os.path.join(str(tmp_path), "checkpoints", "resnet18-f37072fd.pth")
    with pytest.raises(RuntimeError) as err:
        ResnetEncoder(18, pretrained=True)
    assert path in str(err.value) and url in str(err.value)


def test_pretrained_loads_from_cache_and_widens_conv1(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    monkeypatch.setattr(torch.hub, "download_url_to_file", lambda *a, **k: pytest.fail("must not download"))
    tv_state = torchvision.models.resnet18().state_dict()
    path, _ = imagenet_weights_location(18)
    os.makedirs(os.path.dirname(path))
    torch.save(tv_state, path)
    enc = ResnetEncoder(18, pretrained=True, num_input_images=2)
    w = tv_state["conv1.weight"]
    torch.testing.assert_close(enc.encoder.conv1.weight, torch.cat([w, w], 1) / 2)
    torch.testing.assert_close(enc.encoder.layer4[1].conv2.weight, tv_state["layer4.1.conv2.weight"])


# ---------------------------------------------------------------- decoders
def test_depth_decoder_outputs(tiny_features):
    enc, feats = tiny_features
    dec = DepthDecoder(enc.num_ch_enc, num_ch_dec=decoder_channels(16))
    assert dec.num_ch_dec == [4, 8, 16, 32, 64] and decoder_channels(64) == [16, 32, 64, 128, 256]
    out = dec(feats)
    assert sorted(out.keys()) == [("disp", s) for s in range(4)]
    for s in range(4):
        d = out[("disp", s)]
        assert d.shape == (2, 1, 64 // 2 ** s, 96 // 2 ** s)
        assert (d > 0).all() and (d < 1).all()
    with pytest.raises(ValueError, match="channels"):
        dec(feats[:4] + [feats[4][:, :3]])


def test_depth_decoder_monodepth2_size():
    # Monodepth2's ResNet-18 depth decoder has 3,152,724 parameters.
    assert n_params(DepthDecoder([64, 64, 128, 256, 512])) == 3152724


def test_pose_decoder_shapes_and_scaling(tiny_features):
    enc, feats = tiny_features
    dec = PoseDecoder(enc.num_ch_enc, num_input_features=1, num_frames_to_predict_for=2, hidden=32)
    aa, t = dec([feats])  # Monodepth2 calling convention
    assert aa.shape == (2, 2, 1, 3) and t.shape == (2, 2, 1, 3)
    raw_mean = dec.raw(feats).mean(dim=(2, 3)).view(2, 2, 1, 6)  # single feature list also accepted
    torch.testing.assert_close(torch.cat([aa, t], -1), 0.01 * raw_mean)
    zero = PoseDecoder(enc.num_ch_enc, zero_init=True, hidden=32)
    aa0, t0 = zero(feats)
    assert torch.equal(aa0, torch.zeros(2, 1, 1, 3)) and torch.equal(t0, torch.zeros(2, 1, 1, 3))
    # zero init still lets the last layer learn
    (aa0.sum() + t0.sum()).backward()
    assert zero.net[3].bias.grad.abs().sum() > 0


def test_pose_decoder_output_factors(tiny_features):
    enc, feats = tiny_features
    torch.manual_seed(0)
    dec = PoseDecoder(enc.num_ch_enc, hidden=32, rot_scale=0.002, trans_scale=0.05)
    aa, t = dec(feats)
    raw_mean = dec.raw(feats).mean(dim=(2, 3)).view(2, 1, 1, 6)
    torch.testing.assert_close(aa, 0.002 * raw_mean[..., :3])
    torch.testing.assert_close(t, 0.05 * raw_mean[..., 3:])


# ---------------------------------------------------------------- attention (Eq. 9-10)
def test_attention_rows_sum_to_one_and_identity_start():
    att = SelfAttention(8)  # zero-initialised output conv
    f = torch.randn(2, 8, 3, 4)
    s, a = att(f)
    assert a.shape == (2, 12, 12)
    torch.testing.assert_close(a.sum(-1), torch.ones(2, 12))
    assert torch.equal(s, f)  # W_{S_F} = 0 -> S_F == F exactly


def _set_1x1(conv, weight):
    with torch.no_grad():
        conv.weight.copy_(weight.view(*weight.shape, 1, 1))
        conv.bias.zero_()


def test_attention_hand_set_weights():
    c = 4
    att = SelfAttention(c, zero_init=False)
    eye = torch.eye(c)
    # zero query/key -> uniform attention; identity value/output -> S_F = mean_j F_j + F
    _set_1x1(att.query, torch.zeros(c, c))
    _set_1x1(att.key, torch.zeros(c, c))
    _set_1x1(att.value, eye)
    _set_1x1(att.out, eye)
    f = torch.randn(1, c, 2, 2)
    s, a = att(f)
    torch.testing.assert_close(a, torch.full((1, 4, 4), 0.25))
    torch.testing.assert_close(s, f + f.mean(dim=(2, 3), keepdim=True))
    # one-hot features and large identity query/key -> each position attends to itself (row i peaks at i)
    _set_1x1(att.query, 10 * eye)
    _set_1x1(att.key, eye)
    f = torch.eye(4).view(1, 4, 2, 2)  # position y*2+x has one-hot channel y*2+x
    s, a = att(f)
    assert torch.equal(a[0].argmax(-1), torch.arange(4))
    torch.testing.assert_close(s, 2 * f, atol=1e-3, rtol=0)


# ---------------------------------------------------------------- heads (Eq. 11)
def test_probabilistic_head():
    head = ProbabilisticScaleHead(16)
    torch.testing.assert_close(head.bins, torch.arange(11, dtype=torch.float32))  # s = 0..D_max
    x = torch.randn(5, 16) * 100
    s, p = head(x)
    assert s.shape == (5, 1) and p.shape == (5, 11)
    torch.testing.assert_close(p.sum(1), torch.ones(5))
    torch.testing.assert_close(s, (p * head.bins).sum(1, keepdim=True))
    assert (s >= 0).all() and (s <= 10).all()
    s0, _ = head(torch.randn(5, 16))  # near-uniform at init
    assert ((s0 - 5).abs() < 0.1).all()
    with torch.no_grad():
        head.fc.weight.zero_()
    s_u, p_u = head(x)  # uniform logits
    torch.testing.assert_close(s_u, torch.full((5, 1), 5.0))
    torch.testing.assert_close(p_u, torch.full((5, 11), 1 / 11))
    head2 = ProbabilisticScaleHead(16, num_bins=5, d_max=4.0).double()
    torch.testing.assert_close(head2.bins, torch.tensor([0.0, 1.0, 2.0, 3.0, 4.0], dtype=torch.float64))
    assert head2(torch.randn(2, 16, dtype=torch.float64))[0].dtype == torch.float64


def test_direct_head_positive_and_mid_range():
    head = DirectScaleHead(16, d_max=10.0)
    s, p = head(torch.randn(4, 16))
    assert p is None and s.shape == (4, 1)
    assert ((s - 5).abs() < 0.1).all()
    with torch.no_grad():
        head.fc.bias.fill_(-100.0)
    s, _ = head(torch.randn(4, 16))
    assert (s > 0).all()


# ---------------------------------------------------------------- scale networks
@pytest.mark.parametrize("attention,head", [(True, "prob"), (False, "prob"), (True, "direct"), (False, "direct")])
def test_scale_regressor_outputs_and_gradients(tiny_features, attention, head):
    enc, feats = tiny_features
    net = ScaleRegressor(in_channels=128, attention=attention, head=head, width_mult=0.25).train()
    assert net.uses_shared_features
    econv5 = feats[-1].clone().requires_grad_(True)  # (2, 128, 2, 3)
    out = net(feats[:-1] + [econv5])
    assert out["scale"].shape == (2, 1) and (out["scale"] > 0).all()
    assert (out["probs"].shape == (2, 11)) if head == "prob" else out["probs"] is None
    assert (out["attention"].shape == (2, 6, 6)) if attention else out["attention"] is None
    out["scale"].sum().backward()
    assert econv5.grad is not None and econv5.grad.abs().sum() > 0
    with pytest.raises(ValueError, match=r"\(B, 128, h, w\)"):
        net(torch.rand(2, 64, 2, 3))


def test_scale_regressor_tiny_inputs_batch_one():
    net = ScaleRegressor(in_channels=16, width_mult=1 / 32).train()
    for hw in [(2, 2), (1, 1), (1, 3)]:  # 64x64 -> 2x2 at 1/32 -> 1x1 at 1/64; 1-pixel-wide maps
        out = net(torch.rand(1, 16, *hw))
        assert out["scale"].shape == (1, 1)
        assert out["attention"].shape == (1, hw[0] * hw[1], hw[0] * hw[1])
    bn = SafeBatchNorm2d(3).train()
    torch.testing.assert_close(bn(torch.ones(1, 3, 1, 1)), torch.ones(1, 3, 1, 1) / (1 + bn.eps) ** 0.5)
    assert torch.equal(bn.running_mean, torch.zeros(3))


def test_scale_regressor_faithful_parameter_count():
    # Appendix table, by hand: attention 4 x (512*512 + 512) = 1,050,624; ConvBlock1 2 x 512*512*9 + 2 BN x 1024
    # = 4,720,640; ConvBlock2 512*1024 + BN 2048 = 526,336; ConvBlock3 2 x 1024*1024*9 + 2 BN x 2048 = 18,878,464;
    # FC1, FC2 2 x (1024*1024 + 1024) = 2,099,200; prob head 1024*11 + 11 = 11,275.
    expected = 1050624 + 4720640 + 526336 + 18878464 + 2099200 + 11275
    assert n_params(ScaleRegressor()) == expected == 27286539
    assert n_params(ScaleRegressor(attention=False, head="direct")) == expected - 1050624 - 11275 + 1025


@pytest.mark.parametrize("cls", [ScaleCNN, ScaleNet])
@pytest.mark.parametrize("attention,head", [(True, "prob"), (False, "direct")])
def test_image_scale_nets(cls, attention, head):
    net = cls(width=16, attention=attention, head=head).train()
    assert not net.uses_shared_features and net.regressor.residual == (cls is ScaleNet)
    img = torch.rand(2, 3, 64, 64, requires_grad=True)
    out = net(img)
    assert out["scale"].shape == (2, 1)
    assert (out["attention"].shape == (2, 4, 4)) if attention else out["attention"] is None
    assert (out["probs"] is None) == (head == "direct")
    out["scale"].sum().backward()
    assert img.grad.abs().sum() > 0


def test_build_scale_net():
    assert isinstance(build_scale_net("regressor", in_channels=32, width_mult=1 / 16), ScaleRegressor)
    assert isinstance(build_scale_net("cnn", width=8), ScaleCNN)
    assert isinstance(build_scale_net("resnet", width=8), ScaleNet)
    with pytest.raises(ValueError, match="kind"):
        build_scale_net("mlp")
    with pytest.raises(ValueError, match="head"):
        ScaleRegressor(head="softmax")


def test_attention_gradcheck_float64():
    att = SelfAttention(3, zero_init=False).double()
    f = torch.randn(1, 3, 2, 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: att(x)[0], (f,))

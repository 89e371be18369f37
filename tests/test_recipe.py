"""The CPU training-recipe switches: ``model.recipe.init_depth`` (disparity bias start), ``model.recipe.v1_multiscale``, the pose
heads' output factors, spread validation and fixed-size validation/test rooms."""
import pytest
import torch
from torch.utils.data import default_collate

from mi_lib import losses
from mi_lib.checkpoint import build_model
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.geometry import disp_to_depth, warp
from mi_lib.model import MonoIndoor
from mi_lib.evaluate.protocols import validate


@pytest.fixture(scope="module")
def batch():
    ds = SyntheticDataset("val", num_scenes=2, frames_per_scene=6, height=64, width=96, cache=True)
    return default_collate([ds[0], ds[3]])


def _model(*overrides):
    torch.manual_seed(0)
    return MonoIndoor(resolve("full,tiny", None, list(overrides)).model)


@pytest.mark.parametrize("df", [True, False])
def test_init_depth_sets_the_starting_depth(batch, df):
    over = ["model.recipe.init_depth=2.5"] + ([] if df else ["model.depth_factorization=false"])
    m = _model(*over).eval()
    c = m.config
    sigma0 = m.init_depth_bias(2.5)
    lo, hi = (c.rel_min, 1.0) if df else (c.min_depth, c.max_depth)
    want = 2.5 / (c.d_max / 2) if df else 2.5
    assert disp_to_depth(torch.tensor(sigma0, dtype=torch.float64), lo, hi)[1].item() == pytest.approx(want, rel=1e-6)
    bias = m.depth_decoder.conv(("dispconv", 0)).conv.bias
    assert torch.sigmoid(bias.double()).item() == pytest.approx(sigma0, rel=1e-5)
    with torch.no_grad():
        med = m.predict_depth(batch[("color", 0, 0)]).median().item()
    assert 1.5 < med < 4.0, med  # PyTorch's default init starts near 0.2 m (Monodepth2) / 0.1 m (factorized)
    default = _model(*([] if df else ["model.depth_factorization=false"])).eval()
    with torch.no_grad():
        assert default.predict_depth(batch[("color", 0, 0)]).median().item() < 0.5


def test_v1_multiscale_equals_default_at_scale_0(batch):
    m = _model("model.recipe.init_depth=2.5")
    out = m(batch)
    torch.manual_seed(1)
    a = losses.total(batch, out, scales=(0,))
    torch.manual_seed(1)
    b = losses.total(batch, out, scales=(0,), v1_multiscale=True)
    for k in ("loss", "photometric", "smoothness", "automask_frac"):
        assert torch.equal(a[k], b[k]), k


def test_v1_multiscale_model_and_loss(batch):
    m = _model("model.recipe.init_depth=2.5", "model.recipe.v1_multiscale=true")
    out = m(batch)
    B, _, H, W = batch[("color", 0, 0)].shape
    for s in m.scales:
        assert out[("depth", 0, s)].shape == (B, 1, H // 2 ** s, W // 2 ** s)
        for f in (-1, 1):
            assert out[("color", f, s)].shape == (B, 3, H // 2 ** s, W // 2 ** s)
    terms = losses.total(batch, out, v1_multiscale=True)
    # an independent evaluation of the scale-3 term: min over identity and warped errors at 8x12
    s = 3
    tgt = batch[("color", 0, s)]
    rep = torch.cat([losses.photometric_error(out[("color", f, s)], tgt) for f in (-1, 1)], 1)
    idt = torch.cat([losses.photometric_error(batch[("color", f, s)], tgt) for f in (-1, 1)], 1)
    ref = torch.cat([idt, rep], 1).min(1)[0].mean()
    assert terms["photometric/3"].item() == pytest.approx(ref.item(), abs=1e-4)  # tie-break noise only
    terms["loss"].backward()
    g = m.depth_decoder.conv(("dispconv", 3)).conv.weight.grad
    assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0
    with pytest.raises(ValueError, match="no key"):  # v1 needs the sources at every scale
        del batch[("color", 1, 2)]
        losses.total({k: v for k, v in batch.items()}, out, v1_multiscale=True)


def test_v1_multiscale_widens_the_basin():
    """With GT depth and pose, a 1.6x depth-scale error loses a smaller share of the warp's gain at scale 3 (8x8
    full-resolution pixels per pixel) than at full resolution: the reason the CPU recipe uses v1_multiscale."""
    ds = SyntheticDataset("val", num_scenes=2, frames_per_scene=6, height=64, width=96, cache=True)
    b = default_collate([ds[i] for i in range(4)])
    gt = b["depth_gt"].clamp_min(0.1)
    lost = {}
    for s in (0, 3):
        tgt, src = b[("color", 0, s)], b[("color", 1, s)]
        K, inv_K = b[("K", s)], b[("inv_K", s)]
        d = torch.nn.functional.interpolate(gt, scale_factor=0.5 ** s, mode="nearest") if s else gt
        err = {}
        for name, k in (("gt", 1.0), ("wrong", 1.6)):
            w, _ = warp(src, d * k, b[("T_gt", 1)], K, inv_K)
            err[name] = losses.photometric_error(w, tgt).mean().item()
        err["identity"] = losses.photometric_error(src, tgt).mean().item()
        assert err["gt"] < err["wrong"] < err["identity"], (s, err)
        lost[s] = (err["wrong"] - err["gt"]) / (err["identity"] - err["gt"])
    assert lost[3] < lost[0], lost


def test_pose_output_factors_reach_the_model_heads():
    cfg = resolve("full", overrides={"model.width": 8, "model.diagnostics.pose_rot_scale": 0.003, "model.diagnostics.pose_trans_scale": 0.05})
    net = build_model(cfg).pose_net
    heads = [net.decoder, *net.residual_decoders]
    assert [(h.rot_scale, h.trans_scale) for h in heads] == [(0.003, 0.05)] * len(heads) and len(heads) == 2


def test_validation_samples_are_spread_over_the_split():
    seen = []

    class Rooms(torch.utils.data.Dataset):  # 4 "rooms" of 10 samples; only the index is recorded
        def __len__(self):
            return 40

        def __getitem__(self, i):
            seen.append(i)
            g = torch.full((1, 8, 8), 2.0)
            return {("color", 0, 0): torch.rand(3, 8, 8), "depth_gt": g}

    class Const(torch.nn.Module):
        def predict_depth(self, x):
            return torch.ones(x.shape[0], 1, *x.shape[-2:])

    out = validate(Const(), Rooms(), "cpu", max_samples=8)
    assert seen == [0, 5, 10, 15, 20, 25, 30, 35]  # every room, not the first 8 samples of room 0
    assert out["val_abs_rel"] == pytest.approx(0.0)


def test_val_frames_per_scene_keeps_the_test_split_fixed():
    over = {"data.height": 64, "data.width": 64, "data.num_scenes": 3, "data.frames_per_scene": 4,
            "data.val_scenes": 2, "data.diagnostics.val_frames_per_scene": 7}
    cfg = resolve("full", overrides=over)
    assert len(make_dataset(cfg, "train")) == 3 * (4 - 2)  # frame ids (0, -1, 1): 2 targets per scene
    assert len(make_dataset(cfg, "test")) == len(make_dataset(cfg, "val")) == 2 * (7 - 2)
    cfg0 = resolve("full", overrides={**over, "data.diagnostics.val_frames_per_scene": 0})
    assert len(make_dataset(cfg0, "test")) == 2 * (4 - 2)  # 0: same as the training rooms

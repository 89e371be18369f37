"""ImageNet initialisation (issue 15, item 1): every ResNet encoder of a paper config starts from torchvision's
ImageNet weights, read through torchvision's weight API from the torch hub cache ($TORCH_HOME/hub/checkpoints), and
a missing file is one clear error naming the path and the URL.

The weight file here is a fake: ``torchvision.models.resnet18()`` from a fixed seed, saved where torchvision looks,
so the tests need no network and can tell its tensors from any random initialisation."""
import pytest
import torch
import torchvision

from mi_lib.checkpoint import build_model
from mi_lib.config.loading import list_config_files, resolve
from mi_lib.model import MonoIndoor
from mi_lib.networks.resnet_encoder import ImageNetWeightsUnavailable, ResnetEncoder, imagenet_weights_location
from mi_lib.networks.scale_net import ScaleCNN, ScaleNet
from mi_lib.train.loop import main as train_main

URL = "https://download.pytorch.org/models/resnet18-f37072fd.pth"
CPU_RECIPES = {"demo_synthetic", "real_clip"}
PAPER_PREFIXES = ("nyu_", "euroc_", "7scenes_")


def _no_download(*a, **k):
    raise OSError("network unreachable (test)")


@pytest.fixture
def empty_cache(tmp_path, monkeypatch):
    """An empty $TORCH_HOME and no network: torch.hub's download raises."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    monkeypatch.setattr(torch.hub, "download_url_to_file", _no_download)
    return tmp_path / "torch_home" / "hub" / "checkpoints" / "resnet18-f37072fd.pth"


@pytest.fixture
def fake_weights(empty_cache):
    """A seeded torchvision resnet18 state dict placed in the empty cache; returns it (fc included, as the real file)."""
    torch.manual_seed(1234)
    state = torchvision.models.resnet18().state_dict()
    for k, v in state.items():  # BN statistics and affine parameters unlike any fresh initialisation
        if v.is_floating_point() and ("bn" in k or "downsample.1" in k):
            v.copy_(torch.rand_like(v) + 0.5)
    empty_cache.parent.mkdir(parents=True)
    torch.save(state, empty_cache)
    return state


def _assert_backbone_is(backbone, state, num_input_images=1):
    """Every tensor of ``backbone`` equals the file's; conv1 follows Monodepth2's multi-image rule."""
    own = backbone.state_dict()
    assert set(own) == {k for k in state if not k.startswith("fc.")}
    for k, v in own.items():
        want = state[k]
        if k == "conv1.weight":
            want = torch.cat([want] * num_input_images, 1) / num_input_images
        assert torch.equal(v, want), k


def test_the_cache_path_is_torchvisions(empty_cache):
    path, url = imagenet_weights_location(18)
    assert (path, url) == (str(empty_cache), URL)
    assert url == torchvision.models.ResNet18_Weights.IMAGENET1K_V1.url


def test_depth_and_pose_encoders_load_exactly_the_cached_weights(fake_weights):
    depth = ResnetEncoder(18, pretrained=True)
    pose = ResnetEncoder(18, pretrained=True, num_input_images=2)
    _assert_backbone_is(depth.encoder, fake_weights)
    _assert_backbone_is(pose.encoder, fake_weights, num_input_images=2)
    x = torch.rand(1, 3, 64, 64)  # the rule's point: a pair of identical images = the single image
    depth.eval(), pose.eval()
    with torch.no_grad():
        torch.testing.assert_close(pose(torch.cat([x, x], 1))[-1], depth(x)[-1], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("cls", [ScaleCNN, ScaleNet])
def test_scale_cnn_and_scale_net_load_the_cached_weights(fake_weights, cls):
    _assert_backbone_is(cls(pretrained=True).encoder.encoder, fake_weights)


@pytest.mark.parametrize("name, scale_encoder", [("nyu_full", False), ("euroc_scalecnn", True),
                                                 ("euroc_scalenet", True)])
def test_paper_models_start_every_resnet_from_imagenet(fake_weights, name, scale_encoder):
    model = build_model(resolve(None, name))
    _assert_backbone_is(model.depth_encoder.encoder, fake_weights)
    _assert_backbone_is(model.pose_net.encoder.encoder, fake_weights, num_input_images=2)
    assert hasattr(model.scale_net, "encoder") == scale_encoder
    if scale_encoder:  # Table 1 rows I-II: "pre-trained ResNet-18"
        _assert_backbone_is(model.scale_net.encoder.encoder, fake_weights)


def test_without_imagenet_nothing_is_read(empty_cache):
    cfg = resolve(None, "euroc_scalecnn", overrides={"model.pretrained": False})
    model = build_model(cfg)  # an empty cache and no network: fine when no weights are asked for
    assert not empty_cache.exists()
    kept = MonoIndoor(resolve(None, "euroc_scalecnn").model, load_imagenet=False)  # a checkpoint will fill it
    assert set(kept.state_dict()) == set(model.state_dict()) and not empty_cache.exists()


def test_one_download_into_the_cache_when_online(empty_cache, monkeypatch, fake_weights):
    state = {k: v.clone() for k, v in fake_weights.items()}
    empty_cache.unlink()
    calls = []

    def fake_download(url, dst, hash_prefix=None, progress=True):
        calls.append((url, dst, hash_prefix))
        torch.save(state, dst)
    monkeypatch.setattr(torch.hub, "download_url_to_file", fake_download)
    _assert_backbone_is(ResnetEncoder(18, pretrained=True).encoder, state)
    ResnetEncoder(18, pretrained=True)  # the second one reads the cached file
    assert calls == [(URL, str(empty_cache), "f37072fd")]  # torchvision's hash check of the download is on


def test_offline_without_cache_is_one_clear_error(empty_cache):
    with pytest.raises(ImageNetWeightsUnavailable) as err:
        ResnetEncoder(18, pretrained=True)
    msg = str(err.value)
    assert isinstance(err.value, FileNotFoundError)  # the CLIs print OSErrors as one line
    assert str(empty_cache) in msg and URL in msg and "network unreachable" in msg
    assert f"curl -L -o {empty_cache} {URL}" in msg and "model.pretrained=false" in msg
    assert not empty_cache.exists()


@pytest.mark.parametrize("content", [b"<html>captive portal</html>", "other network"])
def test_a_broken_cached_file_is_named(empty_cache, content):
    empty_cache.parent.mkdir(parents=True)
    if isinstance(content, bytes):
        empty_cache.write_bytes(content)
    else:  # a real state dict of another network under resnet18's name
        torch.save(torchvision.models.resnet34().state_dict(), empty_cache)
    with pytest.raises(ImageNetWeightsUnavailable, match="could not be read") as err:
        ResnetEncoder(18, pretrained=True)
    assert str(empty_cache) in str(err.value) and "delete it" in str(err.value) and URL in str(err.value)


def test_train_cli_without_weights_prints_one_error_line_and_exits_2(empty_cache, tmp_path, capsys):
    out = tmp_path / "run"
    tiny_data = ["data.height=64", "data.width=64", "data.num_scenes=1", "data.frames_per_scene=4",
                 "train.val_every=-1", "train.batch_size=1", "train.max_steps=1"]
    assert train_main(["--config", "nyu_full", "--data", "synthetic", "--out", str(out), "--set", *tiny_data]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert "Traceback" not in err and len(lines) == 1, err
    assert str(empty_cache) in lines[0] and URL in lines[0]
    assert not (out / "config.yaml").exists() and not (out / "last.pt").exists()


def test_every_paper_config_is_imagenet_initialised_and_cpu_recipes_are_not():
    names = list_config_files()
    paper = [n for n in names if n.startswith(PAPER_PREFIXES)]
    assert set(names) == set(paper) | CPU_RECIPES, "a new config file: classify it here"
    assert len(paper) == 17  # 15 + the two plain Monodepth2 rows (nyu_, euroc_monodepth2_plain)
    for n in paper:
        m = resolve(None, n).model
        assert m.pretrained and m.width == 64 and m.num_layers == 18 and m.recipe.pose_encoder == "resnet", n
    for n in CPU_RECIPES:
        assert not resolve(None, n).model.pretrained, n


def test_imagenet_needs_the_faithful_width(empty_cache):
    with pytest.raises(ValueError, match="width=64.*model.pretrained=false"):  # before any file is looked for
        build_model(resolve("full,tiny", overrides={"model.pretrained": True}))


def test_loading_a_paper_model_needs_no_imagenet_file(tmp_path, empty_cache):
    """A checkpoint holds every weight: load_model builds with load_imagenet=False, so evaluating a model trained
    from a paper config works offline with an empty torch cache."""
    from mi_lib.checkpoint import load_model, save_checkpoint
    cfg = resolve(None, "nyu_full")
    assert cfg.model.pretrained
    with pytest.raises(ImageNetWeightsUnavailable):
        build_model(cfg)  # a fresh paper model does need the file (and says so)
    saved = build_model(cfg, load_imagenet=False)
    save_checkpoint(tmp_path / "m.pt", saved, cfg)
    model, _ = load_model(tmp_path / "m.pt")
    for k, v in saved.state_dict().items():
        assert torch.equal(model.state_dict()[k], v), k

"""The config's layout: the paper's fields at the top of each section, the CPU recipe's switches under ``recipe``, the
diagnostic knobs under ``diagnostics`` (mi_lib/config/schema.py); one spelling per key (a flat key of before the split
is refused, naming the key now); configs saved before the split migrated when read, by one function; each network
built from the config by keyword; each diagnostic knob doing what its comment says."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

import mi_lib
import mi_lib.config
from mi_lib.checkpoint import build_model, load_checkpoint
from mi_lib.config.schema import SUBSECTIONS, Config
from mi_lib.config.loading import (apply_overrides, config_from_dict, config_to_dict, get_key, list_config_files,
                                   load_config_file, migrate_saved_config, resolve)
from mi_lib.networks.pose_corr import CorrelationPoseEncoder
from mi_lib.networks.resnet_encoder import ResnetEncoder
from mi_lib.networks.scale_net import ScaleCNN, ScaleNet, ScaleRegressor
from mi_lib.networks.residual_pose import ResidualPoseNet

CKPTS = Path(mi_lib.__file__).parent / "checkpoints"
SHIPPED = sorted(p.name for p in CKPTS.iterdir() if (p / "model.pt").is_file())


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) and k != "extra" else {f"{prefix}{k}": v})
    return out


# ------------------------------------------------------------------------------ one spelling, and the migration
#: the 18 fields of the sub-sections, written out (not derived from the code under test)
NESTED = {"model.recipe.pose_encoder", "model.recipe.init_depth", "model.recipe.v1_multiscale",
          "model.recipe.rel_normalize", "model.recipe.scale_fc_act", "model.recipe.pose_init",
          "model.recipe.pose_init_upscale", "model.diagnostics.pose_zero_init",
          "model.diagnostics.pose_rot_scale", "model.diagnostics.pose_trans_scale", "model.diagnostics.pose_width",
          "model.diagnostics.oracle_pose", "model.diagnostics.oracle_depth", "model.diagnostics.residual_input",
          "train.recipe.pose_stage_steps", "train.diagnostics.pose_lr_mult",
          "train.diagnostics.warmup_steps", "data.diagnostics.val_frames_per_scene"}


def _flat_name(key: str) -> str:
    sec, _, name = key.split(".")
    return f"{sec}.{name}"


def test_the_sub_sections_hold_exactly_the_recipe_and_diagnostic_fields():
    assert {k for k in _flat(config_to_dict(Config())) if k.count(".") == 2} == NESTED


@pytest.mark.parametrize("new", sorted(NESTED))
def test_a_flat_key_is_refused_with_its_name_now(new):
    """One spelling: ``--set``, presets and YAML files use the nested key; the flat one of before the split is a
    ValueError naming the key to use (no alias that reads or writes the nested field)."""
    with pytest.raises(ValueError, match=f"is spelled {new.replace('.', '[.]')}"):
        apply_overrides(Config(), {_flat_name(new): get_key(Config(), new)})
    with pytest.raises(ValueError, match="is spelled"):
        config_from_dict({new.split(".")[0]: {new.split(".")[2]: get_key(Config(), new)}})
    sec, sub, name = new.split(".")
    assert not hasattr(getattr(Config(), sec), name)  # no flat attribute either
    with pytest.raises(TypeError):
        type(getattr(Config(), sec))(**{name: get_key(Config(), new)})


def test_migrate_saved_config_moves_each_flat_field_into_its_sub_section():
    flat = {"preset": "full,tiny", "model": {"width": 16, "init_depth": 2.5, "pose_width": 8, "oracle_pose": True},
            "train": {"lr": 0.5, "pose_stage_steps": 30, "warmup_steps": 4}, "data": {"val_frames_per_scene": 7}}
    want = {"preset": "full,tiny",
            "model": {"width": 16, "recipe": {"init_depth": 2.5}, "diagnostics": {"pose_width": 8, "oracle_pose": True}},
            "train": {"lr": 0.5, "recipe": {"pose_stage_steps": 30}, "diagnostics": {"warmup_steps": 4}},
            "data": {"diagnostics": {"val_frames_per_scene": 7}}}
    assert migrate_saved_config(flat) == want
    assert migrate_saved_config(want) == want  # today's layout comes back equal
    cfg = config_from_dict(migrate_saved_config(flat))
    assert (cfg.model.recipe.init_depth, cfg.model.diagnostics.pose_width, cfg.train.diagnostics.warmup_steps) == \
        (2.5, 8, 4)
    assert config_from_dict(config_to_dict(cfg)) == cfg


def _dump(tmp_path, d) -> Path:
    p = tmp_path / "nested.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_a_base_file_s_sub_sections_are_updated_key_by_key(tmp_path):
    (tmp_path / "child.yaml").write_text(f"base: {tmp_path / 'base.yaml'}\nmodel: {{recipe: {{init_depth: 1.5}}}}\n")
    (tmp_path / "base.yaml").write_text("model: {width: 16, recipe: {init_depth: 2.5, pose_encoder: correlation}}\n"
                                        "data: {extra: {stride: 1}}\n")
    cfg = resolve(None, str(tmp_path / "child.yaml"))
    assert (cfg.model.width, cfg.model.recipe.init_depth, cfg.model.recipe.pose_encoder) == (16, 1.5, "correlation")
    assert load_config_file(str(tmp_path / "child.yaml"))["data"] == {"extra": {"stride": 1}}


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_configs_in_the_old_layout_load_as_their_values(name):
    """config.yaml and the config inside model.pt (flat, written before the split) give the same Config once migrated,
    every old value in its new place."""
    old = yaml.safe_load((CKPTS / name / "config.yaml").read_text())
    cfg = config_from_dict(migrate_saved_config(old))
    assert cfg == config_from_dict(migrate_saved_config(load_checkpoint(CKPTS / name / "model.pt")["config"]))
    nested = {_flat_name(k): k for k in NESTED}
    for key, value in _flat(old).items():
        if key != "preset":
            want = tuple(value) if isinstance(value, list) else value
            assert get_key(cfg, nested.get(key, key)) == want, key


def test_the_paper_is_the_default_and_no_shipped_file_sets_a_diagnostic():
    paper = Config()
    for sec in ("model", "train", "data"):
        for sub in SUBSECTIONS:
            part = getattr(getattr(paper, sec), sub, None)
            if part is not None:
                assert part == type(part)(), (sec, sub)  # the defaults: the paper's choices
    files = [load_config_file(n) for n in list_config_files()]
    files += [migrate_saved_config(yaml.safe_load((CKPTS / n / "config.yaml").read_text())) for n in SHIPPED]
    for d in files:
        cfg = config_from_dict(d)
        assert cfg.model.diagnostics == type(cfg.model.diagnostics)()
        assert cfg.train.diagnostics == type(cfg.train.diagnostics)()
        assert cfg.data.diagnostics == type(cfg.data.diagnostics)()
    recipe = resolve(None, "demo_synthetic")
    assert recipe.model.recipe != type(recipe.model.recipe)() and recipe.train.recipe.pose_stage_steps == 3000
    assert resolve(None, "nyu_full").model.recipe == type(recipe.model.recipe)()  # the paper's configs: no recipe


def test_unknown_nested_keys_are_refused():
    for bad in ("model.recipe.width", "model.nothing.init_depth", "model.recipe", "train.recipe.pose_stage_step"):
        with pytest.raises(ValueError, match="unknown config key|config keys look like"):
            apply_overrides(Config(), {bad: 1})


# --------------------------------------------------------------------------------------- networks from the config
def _model_cfg(**over):
    return resolve("full", overrides={"model.width": 16, **over}).model


def test_the_pose_network_is_built_from_the_config_fields():
    m = _model_cfg(**{"model.num_residual": 2, "model.residual_zero_init": False,
                      "model.recipe.pose_encoder": "correlation", "model.diagnostics.pose_width": 8,
                      "model.diagnostics.pose_rot_scale": 0.003, "model.diagnostics.pose_trans_scale": 0.05})
    net = ResidualPoseNet.from_config(m)
    assert isinstance(net.encoder, CorrelationPoseEncoder) and net.encoder.num_ch_enc[0] == 8  # pose_width
    assert net.num_residual == 2
    for head in (net.decoder, *net.residual_decoders):
        assert (head.rot_scale, head.trans_scale) == (0.003, 0.05)
    assert all(d.net[3].weight.abs().sum() > 0 for d in net.residual_decoders)  # residual_zero_init off
    plain = ResidualPoseNet.from_config(_model_cfg())
    assert isinstance(plain.encoder, ResnetEncoder) and plain.encoder.num_ch_enc[0] == 16  # 0: the depth width
    assert all(int(torch.count_nonzero(d.net[3].weight)) == 0 for d in plain.residual_decoders)


@pytest.mark.parametrize("kind, cls", [("regressor", ScaleRegressor), ("cnn", ScaleCNN), ("resnet", ScaleNet)])
def test_the_scale_network_is_built_from_the_config_fields(kind, cls):
    m = _model_cfg(**{"model.scale_net": kind, "model.scale_head": "direct", "model.scale_dropout": 0.0,
                      "model.recipe.scale_fc_act": "leaky", "model.scale_attention": False})
    net = build_model(Config(model=m)).scale_net
    trunk = getattr(net, "regressor", net)
    assert type(net) is cls and trunk.attention is None and trunk.head_type == "direct"
    assert isinstance(trunk.fc[1], torch.nn.LeakyReLU) and trunk.fc[2].p == 0.0


# ------------------------------------------------------------------------------------------ the diagnostic knobs
def test_pose_zero_init_starts_the_initial_pose_at_the_identity():
    torch.manual_seed(0)
    x = torch.rand(2, 3, 64, 64)
    later = torch.tensor([True, False])
    for zero in (True, False):
        net = ResidualPoseNet.from_config(_model_cfg(**{"model.diagnostics.pose_zero_init": zero})).eval()
        with torch.no_grad():
            A0 = net.initial(x, x.flip(-1), later)
        assert torch.equal(A0, torch.eye(4).expand(2, 4, 4)) == zero


def test_pose_lr_mult_sets_the_pose_networks_learning_rate(tmp_path):
    from mi_lib.train.run import model_and_optimizer
    cfg = resolve("full", overrides={"model.width": 8, "train.lr": 1e-3, "train.diagnostics.pose_lr_mult": 5})
    model, opt = model_and_optimizer(cfg, "cpu", from_checkpoint=False)
    depth_group, pose_group = opt.param_groups
    assert depth_group["lr"] == 1e-3 and pose_group["lr"] == pytest.approx(5e-3)
    assert {id(p) for p in pose_group["params"]} == {id(p) for p in model.pose_net.parameters()}


def test_oracle_pose_gives_the_gt_poses_to_the_model_and_leaves_the_pose_network_unused(monkeypatch):
    from mi_lib.data.synthetic.dataset import SyntheticDataset
    from mi_lib.train.step import oracle_poses, train_step
    ds = SyntheticDataset("train", num_scenes=1, frames_per_scene=4, height=64, width=64, mode="handheld",
                          frame_ids=(0, -1, 1), num_scales=4, seed=1)
    batch = torch.utils.data.default_collate([{k: v for k, v in ds[i].items() if k != "scene"} for i in (0, 1)])
    cfg = resolve("full", overrides={"model.width": 8, "model.diagnostics.oracle_pose": True})
    assert oracle_poses(batch, resolve("full")) is None
    model = build_model(cfg).train()
    monkeypatch.setattr(model.pose_net, "forward", lambda *a, **k: pytest.fail("the pose network ran"))
    seen = {}
    forward = model.forward
    monkeypatch.setattr(model, "forward", lambda *a, **k: seen.setdefault("out", forward(*a, **k)))
    train_step(model, batch, torch.optim.Adam(model.parameters(), lr=1e-4), cfg)
    for f in (-1, 1):
        assert torch.equal(seen["out"][("T", f)], batch[("T_gt", f)])

"""The config's layout: the paper's fields at the top of each section, the CPU recipe's switches under ``recipe``, the
diagnostic knobs under ``diagnostics`` (mi_lib/config/schema.py); the flat keys of before the split migrated by one table
(``LEGACY_KEYS``) wherever they are set; each network built from the config by keyword; each diagnostic knob doing
what its comment says."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
import yaml

import mi_lib
import mi_lib.config
from mi_lib.checkpoint import build_model, load_checkpoint
from mi_lib.config.schema import LEGACY_KEYS, Config
from mi_lib.config.schema import SUBSECTIONS
from mi_lib.config.loading import (apply_overrides, config_from_dict, config_to_dict, get_key, list_config_files,
                                   load_config_file, resolve)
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


# ------------------------------------------------------------------------------------------- the migration table
def test_every_field_of_a_sub_section_has_its_flat_key_and_nothing_else_does():
    nested = [k for k in _flat(config_to_dict(Config())) if k.count(".") == 2]
    assert sorted(LEGACY_KEYS.values()) == sorted(nested) and len(nested) == 14
    for old, new in LEGACY_KEYS.items():
        sec, sub, name = new.split(".")
        assert old == f"{sec}.{name}" and sub in SUBSECTIONS


@pytest.mark.parametrize("old", sorted(LEGACY_KEYS))
def test_a_flat_key_sets_reads_and_writes_the_nested_field(old):
    new = LEGACY_KEYS[old]
    sec, sub, name = new.split(".")
    default = get_key(Config(), new)
    strings = {"pose_encoder": "correlation", "scale_fc_act": "leaky"}
    value = strings[name] if isinstance(default, str) else (not default if isinstance(default, bool) else default + 3)
    a, b = apply_overrides(Config(), {old: value}), apply_overrides(Config(), [f"{new}={value}"])
    assert a == b and get_key(a, new) == value != default
    assert getattr(getattr(a, sec), name) == value == getattr(getattr(getattr(a, sec), sub), name)  # attribute
    c = Config()
    setattr(getattr(c, sec), name, value)  # writing the flat attribute writes the nested field
    assert c == a and name not in vars(getattr(c, sec))


def test_the_constructors_and_dataclasses_replace_take_the_flat_names_too():
    m = resolve("full").model
    n = dataclasses.replace(m, rel_min=0.2, rel_normalize=True)  # as notebook 05's check does
    assert (n.rel_min, n.recipe.rel_normalize, m.recipe.rel_normalize) == (0.2, True, False)  # m unchanged
    assert mi_lib.config.schema.ModelConfig(init_depth=2.5).recipe.init_depth == 2.5
    assert mi_lib.config.schema.TrainConfig(warmup_steps=3) == apply_overrides(Config(), {"train.warmup_steps": 3}).train
    with pytest.raises(TypeError):
        mi_lib.config.schema.DataConfig(init_depth=1.0)  # a model key is not a data key


def test_old_flat_files_and_new_nested_files_give_one_config(tmp_path):
    flat = {"preset": "full,tiny", "model": {"init_depth": 2.5, "pose_width": 8, "oracle_pose": True},
            "train": {"pose_stage_steps": 30, "warmup_steps": 4}, "data": {"val_frames_per_scene": 7}}
    cfg = config_from_dict(flat)
    assert (cfg.model.recipe.init_depth, cfg.model.diagnostics.pose_width, cfg.model.diagnostics.oracle_pose) == \
        (2.5, 8, True)
    assert (cfg.train.recipe.pose_stage_steps, cfg.train.diagnostics.warmup_steps) == (30, 4)
    assert cfg.data.diagnostics.val_frames_per_scene == 7
    saved = config_to_dict(cfg)
    assert saved["model"]["recipe"]["init_depth"] == 2.5 and "init_depth" not in saved["model"]
    assert config_from_dict(saved) == cfg
    (tmp_path / "flat.yaml").write_text(yaml.safe_dump(flat))
    assert resolve(None, str(tmp_path / "flat.yaml")) == resolve(None, str(_dump(tmp_path, saved)))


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
    """config.yaml and the config inside model.pt (flat, written before the split) give the same Config, every old
    value in its new place."""
    old = yaml.safe_load((CKPTS / name / "config.yaml").read_text())
    cfg = config_from_dict(old)
    assert cfg == config_from_dict(load_checkpoint(CKPTS / name / "model.pt")["config"])
    for key, value in _flat(old).items():
        if key != "preset":
            want = tuple(value) if isinstance(value, list) else value
            assert get_key(cfg, key) == want, key


def test_the_paper_is_the_default_and_no_shipped_file_sets_a_diagnostic():
    paper = Config()
    for sec in ("model", "train", "data"):
        for sub in SUBSECTIONS:
            part = getattr(getattr(paper, sec), sub, None)
            if part is not None:
                assert part == type(part)(), (sec, sub)  # the defaults: the paper's choices
    files = [load_config_file(n) for n in list_config_files()]
    files += [yaml.safe_load((CKPTS / n / "config.yaml").read_text()) for n in SHIPPED]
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
    cfg = resolve("full", overrides={"model.width": 8, "model.oracle_pose": True})
    assert oracle_poses(batch, resolve("full")) is None
    model = build_model(cfg).train()
    monkeypatch.setattr(model.pose_net, "forward", lambda *a, **k: pytest.fail("the pose network ran"))
    seen = {}
    forward = model.forward
    monkeypatch.setattr(model, "forward", lambda *a, **k: seen.setdefault("out", forward(*a, **k)))
    train_step(model, batch, torch.optim.Adam(model.parameters(), lr=1e-4), cfg)
    for f in (-1, 1):
        assert torch.equal(seen["out"][("T", f)], batch[("T_gt", f)])

"""The scale stage (mi_lib.experiments.scale_stage): only a fresh scale network trains, on the trained model's frozen depth
shape, with the stage's switches; the CLI writes a loadable run whose config has no oracle pose."""
import math

import pytest
import torch

from mi_lib.checkpoint import load_model, load_pretrained
from mi_lib.config.loading import get_key
from mi_lib.experiments.scale_stage import STAGE_SWITCHES, main, scale_model, stage_config, train_scale
from mi_lib.train.run import seed_everything


@pytest.fixture(scope="module")
def shipped():
    return load_pretrained("full")


def _tiny(cfg):
    return stage_config(cfg, rooms=1, frames=6, seed=0)


def test_stage_config_sets_the_switches(shipped):
    cfg = _tiny(shipped[1])
    for key, v in STAGE_SWITCHES.items():
        assert get_key(cfg, key) == v, key
    assert cfg.train.gamma == 0.0 and cfg.data.num_scenes == 1 and cfg.data.frames_per_scene == 6
    assert shipped[1].model.diagnostics.oracle_pose is False  # the input config is not modified


def test_scale_model_freezes_the_trained_shape_and_trains_a_fresh_scale_net(shipped):
    model, cfg = shipped[0], _tiny(shipped[1])
    seed_everything(0)
    m = scale_model(cfg, model)
    for name in ("depth_encoder", "depth_decoder", "pose_net"):
        a, b = getattr(m, name).state_dict(), getattr(model, name).state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a)
        assert not any(p.requires_grad for p in getattr(m, name).parameters())
    assert all(p.requires_grad for p in m.scale_net.parameters())
    assert type(m.scale_net.head).__name__ != type(model.scale_net.head).__name__  # log head, not the bins


def test_scale_stage_refuses_a_model_without_factorization():
    mono, cfg = load_pretrained("monodepth2")
    with pytest.raises(ValueError, match="depth factorization"):
        scale_model(stage_config(cfg), mono)


def test_train_scale_moves_only_the_scale_net_and_S_is_the_geometric_mean(shipped):
    cfg = _tiny(shipped[1])
    seed_everything(0)
    m = scale_model(cfg, shipped[0])
    before = {k: v.clone() for k, v in m.state_dict().items()}
    seen = []
    log = train_scale(m, cfg, steps=4, lr=1e-2, log_every=2, progress=False, callback=lambda s, _: seen.append(s))
    assert [r["step"] for r in log] == [2, 4] == seen and all(math.isfinite(r["loss"]) for r in log)
    assert log[-1]["lr"] == pytest.approx(1e-3)  # the 10x decay for the last quarter
    after = m.state_dict()
    moved = {k for k in after if after[k].is_floating_point() and not torch.equal(after[k], before[k])}
    assert moved and all(k.startswith("scale_net.") for k in moved)
    x = torch.rand(2, 3, cfg.data.height, cfg.data.width)
    with torch.no_grad():
        out = m.eval().depth_forward(x)
    gm = out[("depth", 0, 0)].log().mean(dim=(1, 2, 3)).exp()
    assert torch.allclose(gm, out["scale"][:, 0], rtol=1e-4)  # rel_normalize: S is the geometric-mean depth


def test_cli_writes_a_loadable_run_without_the_oracle_pose(tmp_path, capsys):
    out = tmp_path / "stage"
    assert main(["--shipped", "full", "--out", str(out), "--steps", "2", "--rooms", "1", "--frames", "6",
                 "--export", str(tmp_path / "exported")]) == 0
    for name in ("last.pt", "log.csv", "config.yaml", "command.txt"):
        assert (out / name).is_file()
    model, cfg = load_model(tmp_path / "exported" / "model.pt")
    assert cfg.model.diagnostics.oracle_pose is False and cfg.model.recipe.rel_normalize and cfg.model.scale_head == "log"
    assert "--steps 2" in (tmp_path / "exported" / "command.txt").read_text()
    assert main(["--shipped", "full", "--out", str(tmp_path / "x"), "--steps", "0"]) == 2
    assert "must be positive" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()

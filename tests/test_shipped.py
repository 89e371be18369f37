"""The shipped checkpoints are what the recipe (configs/demo_synthetic.yaml) and its two stages produce."""
import pytest
import torch

from mi_lib.ablation import ABLATION_ROWS
from mi_lib.checkpoint import load_pretrained, shipped_checkpoint
from mi_lib.config import resolve
from mi_lib.logging import read_log


@pytest.mark.parametrize("name", [p for p, _, _ in ABLATION_ROWS])
def test_shipped_checkpoint_matches_the_recipe(name):
    folder = shipped_checkpoint(name).parent
    for f in ("model.pt", "config.yaml", "log.csv", "log_stage1.csv", "command.txt"):
        assert (folder / f).is_file(), f
    recipe = resolve(f"{name},tiny", "demo_synthetic")
    model, cfg = load_pretrained(name)
    assert cfg.preset == recipe.preset and cfg.model == recipe.model
    d, r = cfg.data, recipe.data
    assert (d.mode, d.height, d.width, d.num_scenes, d.frames_per_scene, d.extra) == \
           (r.mode, r.height, r.width, r.num_scenes, r.frames_per_scene, r.extra)
    step = torch.load(shipped_checkpoint(name), weights_only=True)["step"]
    log, log1 = read_log(folder / "log.csv"), read_log(folder / "log_stage1.csv")
    assert step == recipe.train.max_steps == int(log[-1]["step"])
    assert int(log1[-1]["step"]) == recipe.train.pose_stage_steps  # the pose stage it started from
    assert cfg.train.init_pose_from  # stage 2 started from a pose network
    cmd = (folder / "command.txt").read_text()
    assert f"--preset {name},tiny" in cmd and "train.init_pose_from=" in cmd

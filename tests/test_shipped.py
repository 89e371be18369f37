"""The shipped checkpoints are what the recipe (configs/demo_synthetic.yaml) and its two stages produce."""
import pytest
import torch

from mi_lib.experiments.ablation import ABLATION_ROWS
from mi_lib.checkpoint import load_pretrained, shipped_checkpoint
from mi_lib.config.loading import resolve
from mi_lib.train.log import read_log

SPEARMAN_MIN = 0.7  # full_metric measured +0.82 on all 152 test images, +0.81 on every second one (README)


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
    assert int(log1[-1]["step"]) == recipe.train.recipe.pose_stage_steps  # the pose stage it started from
    assert cfg.train.init_pose_from  # stage 2 started from a pose network
    cmd = (folder / "command.txt").read_text()
    assert f"--preset {name},tiny" in cmd and "train.init_pose_from=" in cmd


def test_full_metric_is_the_shipped_full_after_the_scale_stage():
    """mi_lib/checkpoints/full_metric: the shipped full's depth shape and pose network, unchanged, with a scale net
    trained by the scale stage (mi_lib.experiments.scale_stage), its switches in the config and the command beside it."""
    folder = shipped_checkpoint("full_metric").parent
    for f in ("model.pt", "config.yaml", "log.csv", "command.txt"):
        assert (folder / f).is_file(), f
    (metric, mcfg), (full, _) = load_pretrained("full_metric"), load_pretrained("full")
    for name in ("depth_encoder", "depth_decoder", "pose_net"):
        a, b = getattr(metric, name).state_dict(), getattr(full, name).state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
    assert mcfg.model.recipe.rel_normalize and mcfg.model.scale_head == "log" and mcfg.model.recipe.scale_fc_act == "leaky"
    assert mcfg.model.diagnostics.oracle_pose is False  # the GT poses were the stage's anchor, not part of the model
    assert "mi_lib.experiments.scale_stage --shipped full" in (folder / "command.txt").read_text()
    assert all(b["step"] > a["step"] for a, b in zip(read_log(folder / "log.csv"), read_log(folder / "log.csv")[1:]))


def test_full_metric_S_follows_unseen_rooms_where_full_does_not():
    """The stored result of the scale stage, with margins (mi_lib/checkpoints/README.md, "Does S learn the room?"):
    on every second image of the test split (4 unseen rooms), S of full_metric ranks the images by their GT median
    depth and spans > 3x, and one dataset-level scale scores far better than full's; full's S is one constant."""
    from mi_lib.config.loading import unaugmented
    from mi_lib.data.loader import make_dataset
    from mi_lib.evaluate.diagnose import scale_vs_room
    (metric, mcfg), (full, _) = load_pretrained("full_metric"), load_pretrained("full")
    test = make_dataset(unaugmented(mcfg), "test")
    m, f = (scale_vs_room(x, test, 0.1, 20.0, every=2, progress=False) for x in (metric, full))
    assert m["spearman"] > SPEARMAN_MIN and m["span"] > 3.0  # measured 3.9x on these 76 images
    assert f["span"] < 1.001  # the shipped full: one S for every image
    assert m["global"]["abs_rel"] < 0.8 * f["global"]["abs_rel"]
    assert m["consistency"] < 0.9 * f["consistency"]
    assert abs(m["per_image"]["abs_rel"] - f["per_image"]["abs_rel"]) < 0.01  # median scaling is blind to S


@pytest.mark.parametrize("name", [p for p, _, _ in ABLATION_ROWS])
def test_handheld_rows_are_the_recipe_on_the_handheld_world(name):
    """mi_lib/checkpoints/handheld_<row>: the same recipe and budget on the hand-held world (issue 13, item 3)."""
    folder = shipped_checkpoint(f"handheld_{name}").parent
    for f in ("model.pt", "config.yaml", "log.csv", "log_stage1.csv", "command.txt"):
        assert (folder / f).is_file(), f
    recipe = resolve(f"{name},tiny", "demo_synthetic", ["data.mode=handheld"])
    _, cfg = load_pretrained(f"handheld_{name}")
    assert cfg.preset == recipe.preset and cfg.model == recipe.model and cfg.data.mode == "handheld"
    d, r = cfg.data, recipe.data
    assert (d.height, d.width, d.num_scenes, d.frames_per_scene, d.extra) == \
           (r.height, r.width, r.num_scenes, r.frames_per_scene, r.extra)
    log, log1 = read_log(folder / "log.csv"), read_log(folder / "log_stage1.csv")
    step = torch.load(shipped_checkpoint(f"handheld_{name}"), weights_only=True)["step"]
    assert step == recipe.train.max_steps == int(log[-1]["step"])
    assert int(log1[-1]["step"]) == recipe.train.recipe.pose_stage_steps
    assert "--set data.mode=handheld" in (folder / "command.txt").read_text()

"""One dataset factory (issue 16, item 2): ``registry.get_dataset`` builds every dataset, and ``loader.make_dataset``
only turns a config into its keywords. The synthetic world built from a config must be what the former synthetic
branch of make_dataset built, sample for sample; that branch is written out below as the reference."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from mi_lib.config.checks import check_config
from mi_lib.config.loading import apply_overrides, resolve
from mi_lib.data import loader
from mi_lib.data.registry import get_protocol
from mi_lib.data.synthetic.dataset import SyntheticDataset


def former_synthetic_branch(cfg, split):
    """make_dataset's synthetic branch before issue 16 (its own SyntheticDataset call), kept as the reference."""
    d, m = cfg.data, cfg.model
    train = split == "train"
    n = d.num_scenes if train else d.val_scenes
    frames = d.frames_per_scene if train or not d.diagnostics.val_frames_per_scene else d.diagnostics.val_frames_per_scene
    return SyntheticDataset(split=split, num_scenes=n, frames_per_scene=frames, height=d.height, width=d.width,
                            mode=d.mode, frame_ids=tuple(m.frame_ids), num_scales=len(m.scales),
                            color_aug=d.color_aug and train, flip=d.flip and train, seed=cfg.train.seed,
                            cache=d.cache, **d.extra)


def assert_same_samples(a, b):
    assert len(a) == len(b) > 0
    for i in range(len(a)):
        sa, sb = a.get_sample(i, np.random.default_rng([3, i])), b.get_sample(i, np.random.default_rng([3, i]))
        assert sa.keys() == sb.keys()
        for k in sa:
            assert torch.equal(sa[k], sb[k]) if torch.is_tensor(sa[k]) else sa[k] == sb[k], (i, k)


@pytest.mark.parametrize("overrides", [{}, {"data.diagnostics.val_frames_per_scene": 6, "data.mode": "mav",
                                            "train.seed": 7, "model.frame_ids": [0, -2, 2]}])
@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_synthetic_from_config_equals_the_former_branch(split, overrides):
    cfg = resolve("full", overrides={"data.height": 64, "data.width": 96, "data.num_scenes": 2,
                                     "data.frames_per_scene": 5, "data.val_scenes": 1, **overrides})
    new, old = loader.make_dataset(cfg, split), former_synthetic_branch(cfg, split)
    assert isinstance(new, SyntheticDataset)
    assert (new.num_scenes, new.frames_per_scene) == (old.num_scenes, old.frames_per_scene)
    assert_same_samples(new, old)


def test_keywords_of_real_datasets():
    cfg = resolve("full", overrides={"data.name": "nyu", "data.extra": {"load_depth": False, "frame_step": 2}})
    train, test = loader.dataset_kwargs(cfg, "train"), loader.dataset_kwargs(cfg, "test", depth=True)
    assert train == {"num_scales": 4, "color_aug": True, "flip": True, "load_depth": False, "frame_step": 2}
    assert test["color_aug"] is test["flip"] is False and test["load_depth"] is False  # data.extra has the last word
    apply_overrides(cfg, {"data.extra": {}})
    assert loader.dataset_kwargs(cfg, "test")["load_depth"] is True and "input_crop" not in loader.dataset_kwargs(
        cfg, "test")
    assert loader.dataset_kwargs(cfg, "test", protocol=get_protocol("nyu", "p2net"))["input_crop"] == (44, 471, 40,
                                                                                                          601)
    assert "input_crop" not in loader.dataset_kwargs(cfg, "test", protocol=get_protocol("euroc"))
    apply_overrides(cfg, {"data.name": "folder"})
    assert "load_depth" not in loader.dataset_kwargs(cfg, "train")  # a video / image folder has no depth


def test_world_seed_fixes_the_rooms_across_training_seeds():
    """data.world_seed = -1 (default): the world follows train.seed (each seed its own rooms, as every shipped seed
    run); >= 0: the same rooms and trajectories whatever train.seed, so seeds are paired on one world."""
    base = ["data.height=32", "data.width=64", "data.num_scenes=2", "data.frames_per_scene=4", "data.val_scenes=2"]

    def first_scene(*over):
        ds = loader.make_dataset(resolve("monodepth2,tiny", None, [*base, *over]), "train")
        return ds.scene_seed(0), ds.scene(0).size.copy()

    assert first_scene("train.seed=1") != first_scene("train.seed=0")[0]  # follows the seed
    a, b = first_scene("train.seed=1", "data.world_seed=0"), first_scene("train.seed=0")
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    assert first_scene("train.seed=5", "data.world_seed=3")[0] == first_scene("train.seed=3")[0]
    for bad in ("-2", "1.5", "true"):
        with pytest.raises(ValueError, match="data.world_seed"):
            check_config(resolve(None, None, [f"data.world_seed={bad}"]))

"""Config dataclasses, presets, experiment files and overrides."""
import pytest

from mi_lib.config.schema import PRESETS, Config
from mi_lib.config.loading import apply_overrides, config_from_dict, config_to_dict, list_config_files, resolve


def test_paper_defaults():
    c = Config()
    assert (c.train.epochs, c.train.lr, c.train.lr_decay_epochs, c.train.lr_decay) == (40, 1e-4, (20,), 0.1)
    assert (c.train.tau, c.train.gamma, c.train.alpha) == (1e-3, 0.05, 0.85)
    assert c.model.frame_ids == (0, -1, 1) and c.model.scales == (0, 1, 2, 3)
    assert c.model.depth_factorization and c.model.num_residual == 1 and c.model.scale_dropout == 0.5
    assert c.train.min_reprojection and c.train.automask


@pytest.mark.parametrize("preset,df,k", [("monodepth2", False, 0), ("df", True, 0), ("rp", False, 1),
                                         ("full", True, 1), ("rp2", False, 2)])
def test_ablation_presets(preset, df, k):
    c = resolve(preset)
    assert (c.model.depth_factorization, c.model.num_residual) == (df, k)


def test_combined_presets_and_overrides():
    c = resolve("rp,tiny", overrides=["train.lr=3e-4", "data.height=64"])
    assert c.model.width == 16 and not c.model.depth_factorization and c.train.lr == 3e-4 and c.data.height == 64
    assert resolve("scalecnn").model.scale_net == "cnn"


def test_round_trip_through_dict():
    c = resolve("full,tiny", overrides={"train.lr_decay_epochs": [5, 9]})
    c2 = config_from_dict(config_to_dict(c))
    assert c2 == c and c2.train.lr_decay_epochs == (5, 9)


def test_shipped_experiment_files_resolve():
    names = list_config_files()
    for n in ("nyu_full", "euroc_full", "7scenes_finetune", "nyu_monodepth2", "euroc_scalecnn"):
        assert n in names
    for n in names:
        resolve(config_file=n)
    c = resolve(config_file="euroc_full")
    assert (c.data.name, c.data.width, c.data.height) == ("euroc", 512, 256)
    r = resolve(config_file="nyu_rp")
    assert r.data.name == "nyu" and not r.model.depth_factorization and r.train.out_dir == "runs/nyu_rp"


def test_user_errors_are_clear():
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        resolve("nope")
    with pytest.raises(ValueError, match="unknown config key 'model.widht'"):
        resolve(overrides=["model.widht=3"])
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(Config(), ["train.lr"])
    with pytest.raises(FileNotFoundError, match="not found"):
        resolve(config_file="no_such_experiment")
    assert set(PRESETS) >= {"monodepth2", "df", "rp", "full", "rp2", "tiny"}


def test_plain_monodepth2_row_drops_only_the_depth_consistency():
    """Two labelled rows: "monodepth2" is MonoIndoor without DF and RP (keeps L_c, gamma 0.05); "monodepth2_plain" is
    Monodepth2 itself (gamma 0); everything else equal, also in the paper experiment files."""
    a, b = resolve("monodepth2"), resolve("monodepth2_plain")
    assert a.train.gamma == 0.05 and b.train.gamma == 0.0
    assert a.model == b.model and {**config_to_dict(a)["train"], "gamma": 0.0} == config_to_dict(b)["train"]
    for data in ("nyu", "euroc"):
        plain, row = resolve(None, f"{data}_monodepth2_plain"), resolve(None, f"{data}_monodepth2")
        assert plain.train.gamma == 0.0 and row.train.gamma == 0.05 and plain.model == row.model
        assert plain.model.pretrained and plain.train.out_dir == f"runs/{data}_monodepth2_plain"


def test_consistency_frame_is_checked():
    from mi_lib.config.checks import check_config
    assert resolve().train.consistency_frame == "source"  # SC-SfMLearner's form, the default
    check_config(resolve(overrides={"train.consistency_frame": "target"}))
    with pytest.raises(ValueError, match="train.consistency_frame = 'world': must be 'source' or 'target'"):
        check_config(resolve(overrides={"train.consistency_frame": "world"}))

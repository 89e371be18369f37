"""The ablation's statistics (mi_lib.ablation_stats): known answers for the bootstrap and the seed summary, and the
``--seeds`` CLI on a fake trainer (the real training is covered by the ablation CLI test)."""
import json

import numpy as np
import pytest
import torch

from mi_lib import ablation
from mi_lib.ablation_stats import bootstrap_diff, format_seed_table, room_means, seed_summary, scoring_config
from mi_lib.config import resolve
from mi_lib.checkpoint import build_model


def test_bootstrap_of_a_constant_difference_is_that_difference_with_no_width():
    a = {f"r{i}": 0.2 + 0.01 * i for i in range(10)}
    b = {r: v - 0.03 for r, v in a.items()}
    bd = bootstrap_diff(a, b)
    assert bd["diff"] == pytest.approx(-0.03) and bd["lo"] == pytest.approx(-0.03) and bd["hi"] == pytest.approx(-0.03)
    assert bd["rooms"] == 10 and bd["p_better"] == 1.0


def test_bootstrap_interval_matches_the_normal_theory_width():
    rng = np.random.default_rng(1)
    d = rng.normal(0.5, 1.0, size=400)  # (R,) per-room differences
    a = {i: 0.0 for i in range(400)}
    b = {i: float(x) for i, x in enumerate(d)}
    bd = bootstrap_diff(a, b, n_boot=4000)
    half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))  # the mean's 95 % interval half-width
    assert bd["lo"] < d.mean() < bd["hi"]
    assert (bd["hi"] - bd["lo"]) / 2 == pytest.approx(half, rel=0.1)
    assert bd["lo"] > 0  # a real difference of 0.5 sigma over 400 rooms is detected


def test_bootstrap_pairs_rooms_and_needs_two():
    a = {"x": 1.0, "y": 2.0, "z": 9.0}
    b = {"x": 1.5, "y": 2.5}  # z is not in b: only the shared rooms are compared
    assert bootstrap_diff(a, b)["diff"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="at least 2 shared rooms"):
        bootstrap_diff({"x": 1.0}, {"x": 2.0})


def test_seed_summary_and_room_means():
    per_seed = [{"r0": {"abs_rel": 0.1}, "r1": {"abs_rel": 0.3}},
                {"r0": {"abs_rel": 0.2}, "r1": {"abs_rel": 0.4}, "r2": {"abs_rel": 9.0}}]
    s = seed_summary(per_seed)
    assert s["per_seed"] == pytest.approx([0.2, 0.2 + 3.0]) and s["n"] == 2
    assert s["std"] == pytest.approx(np.std([0.2, 3.2], ddof=1))
    assert room_means(per_seed) == pytest.approx({"r0": 0.15, "r1": 0.35})  # r2 is in one seed only
    assert seed_summary(per_seed[:1])["std"] == 0.0


def test_test_config_fixes_the_evaluation_world():
    cfg = resolve("full,tiny", "demo_synthetic", ["train.seed=3"])
    c = scoring_config(cfg, 12, 6)
    assert (c.train.seed, c.data.val_scenes, c.data.val_frames_per_scene) == (0, 12, 6)
    assert cfg.train.seed == 3 and cfg.data.val_scenes == 4  # the caller's config is not changed


def test_seeds_cli_trains_each_seed_in_its_own_folder_and_scores_the_same_rooms(tmp_path, capsys, monkeypatch):
    seen = []

    def fake_train(cfg, resume=True, progress=True):  # the rows' configs, without minutes of training
        seen.append((cfg.preset.split(",")[0], cfg.train.seed, cfg.train.out_dir))
        torch.manual_seed(cfg.train.seed)
        return {"model": build_model(cfg)}
    monkeypatch.setattr(ablation, "train", fake_train)
    out = tmp_path / "ab"
    rc = ablation.main(["--seeds", "0,1", "--out", str(out), "--eval-rooms", "2", "--eval-frames", "4",
                        "--set", "data.num_scenes=1", "data.frames_per_scene=4"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert [s[1] for s in seen] == [0] * 4 + [1] * 4
    assert seen[0][2] == str(out / "monodepth2") and seen[4][2] == str(out / "seed1" / "monodepth2")
    saved = json.loads((out / "ablation_seeds.json").read_text())
    assert saved["seeds"] == ["0", "1"] and saved["eval_rooms"] == 2
    assert list(saved["per_room"]) == ["monodepth2", "df", "rp", "full", "constant_depth"]
    for preset, per_seed in saved["per_room"].items():
        assert len(per_seed) == (1 if preset == "constant_depth" else 2)
        assert all(set(d) == {"test-000", "test-001"} for d in per_seed)
    # different seeds are different random networks, so their rows differ; the table shows both seeds
    assert saved["per_room"]["full"][0] != saved["per_room"]["full"][1]
    assert "vs monodepth2" in text and "over 2 rooms" in text
    assert format_seed_table({k: v for k, v in saved["per_room"].items()}) in text


def test_seeds_cli_rejects_a_bad_token(capsys):
    assert ablation.main(["--seeds", "0,x"]) == 2
    assert "--seeds takes non-negative integers, 'shipped'" in capsys.readouterr().err

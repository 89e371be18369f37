"""The ablation's statistics (mi_lib.experiments.statistics): known answers for the bootstrap and the seed summary, and the
``--seeds`` CLI on a fake trainer (the real training is covered by the ablation CLI test)."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mi_lib.experiments import ablation
from mi_lib.experiments.statistics import (bootstrap_diff, collapsed_seeds, format_seed_table, room_means, seed_interval,
                                           scoring_config, seed_summary)
from mi_lib.config.loading import resolve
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


def test_collapsed_seeds_are_those_that_score_the_constant_in_every_room():
    const = {"r0": {"abs_rel": 0.20}, "r1": {"abs_rel": 0.30}}
    per_seed = [{"r0": {"abs_rel": 0.2004}, "r1": {"abs_rel": 0.2999}},  # the constant's score in every room
                {"r0": {"abs_rel": 0.2004}, "r1": {"abs_rel": 0.2500}},  # in one room only: not collapsed
                {"r0": {"abs_rel": 0.1000}, "r1": {"abs_rel": 0.1000}}]
    assert collapsed_seeds(per_seed, const) == [0]
    assert collapsed_seeds(per_seed, const, tol=1e-4) == []
    assert collapsed_seeds(per_seed, const, tol=0.06) == [0, 1]
    table = format_seed_table({"monodepth2": per_seed, "constant_depth": [const]}, seeds=["shipped", "1", "2"])
    assert table.splitlines()[1].endswith("collapsed (the constant's score in every room): seed shipped")
    assert "collapsed" not in table.splitlines()[2] and len(table.splitlines()) == 3
    assert " 0.250 / 0.225 / 0.100 " in table.splitlines()[1]  # each seed's mean over rooms


def test_test_config_fixes_the_evaluation_world():
    cfg = resolve("full,tiny", "demo_synthetic", ["train.seed=3"])
    c = scoring_config(cfg, 12, 6)
    assert (c.world_seed, c.data.val_scenes, c.data.diagnostics.val_frames_per_scene) == (0, 12, 6)
    assert cfg.world_seed == 3 and cfg.data.val_scenes == 4  # the caller's config is not changed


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
    # the odometry of every row and seed on the same test sequences (4 rooms of 12 frames)
    assert (saved["pose_rooms"], saved["pose_frames"]) == (4, 12) and list(saved["pose"]) == list(saved["per_room"])[:4]
    assert all(len(v) == 2 and all(np.isfinite(e["rpe_deg"]) and e["ate"] >= 0 for e in v)
               for v in saved["pose"].values())
    assert saved["pose"]["full"][0] != saved["pose"]["full"][1]
    assert "Rotation error (RPE, deg per frame)" in text
    # different seeds are different random networks, so their rows differ; the table shows both seeds
    assert saved["per_room"]["full"][0] != saved["per_room"]["full"][1]
    assert "vs monodepth2" in text and "over 2 rooms" in text
    assert format_seed_table({k: v for k, v in saved["per_room"].items()}, seeds=["0", "1"]) in text


def test_ship_copies_the_scores_and_each_trained_seeds_logs(tmp_path, capsys, monkeypatch):
    def fake_train(cfg, resume=True, progress=True):  # writes the files a real run leaves, tagged with its folder
        run = Path(cfg.train.out_dir)
        (run / "stage1").mkdir(parents=True, exist_ok=True)
        for name in ("log.csv", "stage1/log.csv", "config.yaml"):
            (run / name).write_text(f"{run.relative_to(out)}/{name}\n")
        torch.manual_seed(cfg.train.seed)
        return {"model": build_model(cfg)}
    monkeypatch.setattr(ablation, "train", fake_train)
    out, dst = tmp_path / "ab", tmp_path / "ship" / "walkthrough"
    argv = ["--seeds", "0,2", "--out", str(out), "--eval-rooms", "2", "--eval-frames", "4",
            "--set", "data.num_scenes=1", "data.frames_per_scene=4", "--ship", str(dst)]
    assert ablation.main(argv) == 0, capsys.readouterr()
    assert json.loads((dst / "ablation_seeds.json").read_text()) == json.loads((out / "ablation_seeds.json").read_text())
    assert (dst / "command.txt").read_text() == "python -m mi_lib.experiments.ablation " + " ".join(argv) + "\n"
    for preset in ("monodepth2", "df", "rp", "full"):  # seed 0 trains in out/<preset>, seed 2 in out/seed2/<preset>
        for k, src in ((0, preset), (2, f"seed2/{preset}")):
            assert (dst / f"seed{k}" / preset / "log.csv").read_text() == f"{src}/log.csv\n"
            assert (dst / f"seed{k}" / preset / "log_stage1.csv").read_text() == f"{src}/stage1/log.csv\n"
            assert (dst / f"seed{k}" / preset / "config.yaml").read_text() == f"{src}/config.yaml\n"
    assert not list(dst.rglob("*.pt")) and not list(dst.rglob("*.tmp"))  # scores and logs, no weights
    # a seed whose logs are missing: one error naming the file, nothing half-copied
    (out / "seed2" / "rp" / "stage1" / "log.csv").unlink()
    monkeypatch.setattr(ablation, "train", lambda cfg, **kw: {"model": build_model(cfg)})  # trained: writes nothing
    assert ablation.main([*argv[:-1], str(tmp_path / "ship2")]) == 2
    err = capsys.readouterr().err
    assert "seed2/rp/stage1/log.csv is missing" in err and not (tmp_path / "ship2").exists()
    assert ablation.main(["--ship", str(dst)]) == 2
    assert "give --seeds too" in capsys.readouterr().err


def test_seeds_cli_prints_each_seeds_final_pose_stage_auto_mask_share(tmp_path, capsys, monkeypatch):
    from mi_lib.train.log import MetricsLog

    def fake_train(cfg, resume=True, progress=True):  # a pose-stage log whose share ends at 0.1 * (seed + 1)
        k, run = cfg.train.seed, Path(cfg.train.out_dir)
        if not (cfg.preset.startswith("rp") and k == 1):  # rp's seed 1: a one-stage run, no pose-stage log
            (run / "stage1").mkdir(parents=True, exist_ok=True)
            log = MetricsLog(run / "stage1" / "log.csv")
            for step in range(25, 501, 25):  # 20 rows; the last 10 average to the share
                log.write(step=step, split="train", automask_frac=0.9 if step <= 250 else 0.1 * (k + 1))
            log.write(step=500, split="val", val_abs_rel=0.2)
        return {"model": build_model(cfg)}
    monkeypatch.setattr(ablation, "train", fake_train)
    out = tmp_path / "ab"
    assert ablation.main(["--seeds", "0,1", "--out", str(out), "--eval-rooms", "2", "--eval-frames", "4",
                          "--set", "data.num_scenes=1", "data.frames_per_scene=4"]) == 0
    text = capsys.readouterr().out
    assert "Pose stage's final auto-mask share (last 250 steps), per seed" in text
    lines = {ln.split()[0]: ln.split()[1:] for ln in text.splitlines()[-4:]}
    assert lines == {"monodepth2": ["0.10", "/", "0.20"], "df": ["0.10", "/", "0.20"], "rp": ["0.10", "/", "-"],
                     "full": ["0.10", "/", "0.20"]}
    assert ablation.pose_stage_shares(out, ["0", "1"], last=20)["full"] == pytest.approx([0.5, 0.55])


def test_seeds_cli_rejects_a_bad_token(capsys):
    assert ablation.main(["--seeds", "0,x"]) == 2
    assert "--seeds takes non-negative integers, 'shipped'" in capsys.readouterr().err


def test_shipped_seed_tokens_name_the_shipped_folders():
    assert ablation.shipped_name("shipped", "rp") == "rp"
    assert ablation.shipped_name("shipped:handheld", "full") == "handheld_full"


def test_seed_interval_is_the_t_interval_of_the_mean():
    """Known answer: values 1, 2, 3 (mean 2, s.d. 1, n 3): half width t(0.975, 2) / sqrt(3) = 4.3027 / 1.7321."""
    ci = seed_interval([1.0, 2.0, 3.0])
    assert ci["mean"] == pytest.approx(2.0) and ci["hi"] - 2.0 == pytest.approx(2.4841, abs=1e-4)
    assert ci["lo"] == pytest.approx(2.0 - 2.4841, abs=1e-4)
    one = seed_interval([0.5])
    assert one["mean"] == 0.5 and one["lo"] == -np.inf and one["hi"] == np.inf


def _diag(rows: dict, seeds=("0", "1", "2")) -> dict:
    full = {f: [None] * len(seeds) for f, _ in ablation.DIAG_FIELDS}
    return {"seeds": list(seeds), "rows": {k: {**full, **v} for k, v in rows.items()}, "layout_prior": 0.2,
            "constant": 0.25, "images": 152, "eval_rooms": 4}


def test_diagnosis_table_reports_intervals_over_seeds_and_ratios_to_the_references():
    diag = _diag({"monodepth2": {"abs_rel": [0.14, 0.16, 0.18], "over_prior": [0.7, 0.8, 0.9],
                                 "input_dependence": [0.5, 0.01, 0.6], "rot_err_deg": [0.2, 0.2, 0.2],
                                 "rot_init_deg": [0.2, 0.2, 0.2], "identity_rot_deg": [1.0, 1.0, 1.0]},
                  "full": {"abs_rel": [0.13, 0.14, 0.15], "over_prior": [0.65, 0.7, 0.75],
                           "input_dependence": [0.5, 0.5, 0.5], "rot_err_deg": [0.15, 0.15, 0.15],
                           "rot_init_deg": [0.2, 0.2, 0.2], "identity_rot_deg": [1.0, 1.0, 1.0],
                           "s_spearman": [0.9, 0.8, 0.7], "s_span": [1.5, 1.5, 1.5]}})
    lines = ablation.format_diagnosis_table(diag).splitlines()
    assert "layout prior AbsRel 0.200, constant 0.250" in lines[0] and "152 test images" in lines[0]
    md2, full = lines[2].split(), lines[3].split()
    # mean 0.80, t interval 0.80 -+ 4.3027 * 0.1 / sqrt(3) = [0.55, 1.05]; the collapsed seed shows in dep.min
    assert md2[:5] == ["monodepth2", "0.160", "0.80", "[0.55,", "1.05]"] and "0.01" in md2
    # full - monodepth2 per seed: -0.01, -0.02, -0.03: mean -0.020, interval -0.02 -+ 4.3027 * 0.01 / sqrt(3)
    assert full[:8] == ["full", "0.140", "0.70", "[0.58,", "0.82]", "-0.020", "[-0.045,", "+0.005]"]
    # dep.min, rot, rot / initial, rot / identity, S rho, S span
    assert full[-6:] == ["0.50", "0.15", "0.75", "0.15", "0.80", "1.50x"]
    assert md2[-6:] == ["0.01", "0.20", "1.00", "0.20", "-", "-"]  # no S without DF


def test_seeds_cli_diagnose_scores_every_seed_on_world_zero_and_ships_it(tmp_path, capsys, monkeypatch):
    def fake_train(cfg, resume=True, progress=True):  # a one-stage run's files (no stage1), tagged with its folder
        run = Path(cfg.train.out_dir)
        run.mkdir(parents=True, exist_ok=True)
        for name in ("log.csv", "config.yaml", "provenance.json"):
            (run / name).write_text(f"{name}\n")
        torch.manual_seed(cfg.train.seed)
        return {"model": build_model(cfg)}
    monkeypatch.setattr(ablation, "train", fake_train)
    out, dst = tmp_path / "ab", tmp_path / "ship"
    argv = ["--seeds", "0,1", "--out", str(out), "--eval-rooms", "2", "--eval-frames", "4", "--diagnose",
            "--diagnose-rooms", "2", "--set", "data.num_scenes=1", "data.frames_per_scene=4", "data.world_seed=3",
            "--ship", str(dst)]
    assert ablation.main(argv) == 0
    text = capsys.readouterr().out
    saved = json.loads((out / "ablation_diagnosis.json").read_text())
    assert saved["seeds"] == ["0", "1"] and saved["eval_rooms"] == 2 and saved["images"] == 4  # 2 rooms x 2 targets
    for preset, r in saved["rows"].items():
        assert all(len(v) == 2 for v in r.values())
        assert r["over_prior"] == pytest.approx([a / saved["layout_prior"] for a in r["abs_rel"]])
        assert all(x > 0 for x in r["identity_rot_deg"])  # the GT motion of the test pairs
        assert (r["s_spearman"][0] is None) == (preset in ("monodepth2", "rp"))  # S only where DF is
    assert r["abs_rel"][0] != r["abs_rel"][1]  # two seeds, two networks
    assert ablation.format_diagnosis_table(saved) in text
    assert json.loads((dst / "ablation_diagnosis.json").read_text()) == saved
    assert (dst / "seed1" / "full" / "provenance.json").is_file() and not list(dst.rglob("log_stage1.csv"))
    assert ablation.main(["--diagnose"]) == 2 and "give --seeds too" in capsys.readouterr().err


def test_diagnosis_table_shows_an_undefined_figure_as_a_dash():
    """A constant S has no rank correlation (NaN): the S column shows "-", never "nan"."""
    diag = _diag({"monodepth2": {"abs_rel": [0.2] * 3, "over_prior": [1.0] * 3},
                  "df": {"abs_rel": [0.2] * 3, "over_prior": [1.0] * 3, "s_spearman": [0.5, float("nan"), 0.4],
                         "s_span": [1.0, 1.0, 1.0]}})
    text = ablation.format_diagnosis_table(diag)
    assert "nan" not in text.lower() and text.splitlines()[3].split()[-2:] == ["-", "1.00x"]

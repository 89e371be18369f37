"""The controlled residual-pose experiment (mi_lib.experiments.rp_controlled): pair selection, the error per step of
the composition, the GT-depth / residual-input switches, a tiny CLI run, and the shipped results' consistency."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mi_lib.config.checks import check_config
from mi_lib.config.loading import apply_overrides
from mi_lib.experiments import rp_controlled as rc
from mi_lib.geometry import axis_angle_to_matrix, rotation_angle_deg
from mi_lib.networks.residual_pose import ResidualPoseNet
from mi_lib.lessons.n06_rp_controlled import draw_rp_controlled, load_rp_controlled, rp_figures
from mi_lib.train.step import oracle_depth, photometric_objective

SHIPPED = Path(__file__).resolve().parents[1] / "mi_lib" / "checkpoints" / "controlled" / "rp"


def _T(axis, deg, t=(0.0, 0.0, 0.0)):
    """(1, 4, 4) float64 rotation of ``deg`` about unit ``axis``, then translation ``t``."""
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = axis_angle_to_matrix(torch.tensor([axis], dtype=torch.float64) * math.radians(deg))[0]
    T[:3, 3] = torch.tensor(t, dtype=torch.float64)
    return T[None]


def test_select_pairs_keeps_the_most_rotated_third():
    angles = np.array([0.5, 3.0, 1.0, 2.5, 0.1, 4.0, 0.2, 1.5, 0.3])
    sel = rc.select_pairs(angles)
    assert sel["indices"] == [1, 3, 5]  # 3.0, 2.5, 4.0: the three largest of nine, in index order
    assert sel["threshold_deg"] == 2.5 and sel["n"] == 3 and sel["of"] == 9
    assert sel["mean_deg"] == pytest.approx((3.0 + 2.5 + 4.0) / 3)
    assert sel["all_mean_deg"] == pytest.approx(angles.mean())
    assert rc.select_pairs(angles, 0.5)["indices"] == [1, 2, 3, 5, 7]  # ceil(4.5) = 5: 4.0, 3.0, 2.5, 1.5, 1.0
    with pytest.raises(ValueError):
        rc.select_pairs(angles, 0.0)


def test_pair_angles_match_the_samples_gt_poses():
    cfg = rc.study_config("posenet", overrides=["data.num_scenes=1", "data.frames_per_scene=6"])
    ds = rc.make_dataset(rc.unaugmented(cfg), "train")
    angles = rc.pair_angles(ds)
    assert angles.shape == (len(ds),) and (angles > 0).all()
    for i in range(len(ds)):
        s = ds.get_sample(i)
        gt = np.mean([float(rc.rotation_angle_deg(s[("T_gt", f)].double())) for f in (-1, 1)])
        assert angles[i] == pytest.approx(gt, abs=1e-3)  # the samples' poses are float32


def test_composition_errors_on_a_hand_built_composition():
    T_gt = _T((0, 0, 1), 2.0, (0.1, 0.0, 0.0))
    E = _T((1, 0, 0), 1.5)  # the initial net's error: A_0 = T_gt @ E is 1.5 deg off
    A0 = T_gt @ E
    A1 = torch.linalg.inv(E) @ _T((0, 1, 0), 0.5)  # corrects E, leaves 0.5 deg about y
    A2 = _T((0, 1, 0), -0.5)  # corrects the rest
    err = rc.composition_errors(A0, [A1, A2], T_gt)
    assert err["rot_deg"].shape == (3, 1)
    # acos near 1 in float64: ~1e-6 deg at the exact answer
    np.testing.assert_allclose(err["rot_deg"][:, 0], [1.5, 0.5, 0.0], atol=1e-5)
    assert err["identity_rot_deg"][0] == pytest.approx(2.0, abs=1e-9)
    assert err["identity_trans_m"][0] == pytest.approx(0.1)
    # A_0's rotation error moves its translation: t(T_gt @ E) = t_gt (E has no translation), so 0; A_1 alike
    np.testing.assert_allclose(err["trans_m"][:, 0], 0.0, atol=1e-9)
    shifted = rc.composition_errors(T_gt @ _T((1, 0, 0), 0.0, (0.0, 0.03, 0.04)), [], T_gt)
    assert shifted["trans_m"][0, 0] == pytest.approx(0.05)


def test_gt_depth_switch_and_source_control_run_the_model():
    cfg = rc.study_config("residual_source", overrides=["data.num_scenes=1", "data.frames_per_scene=4"])
    check_config(cfg)
    model = rc.build_model(cfg)
    assert model.pose_net.residual_input == "source"
    batch = rc.PairSubset(rc.make_dataset(cfg, "train"), [0, 1]).get_sample(0, np.random.default_rng(0))
    batch = {k: v[None] for k, v in batch.items() if torch.is_tensor(v)}
    assert oracle_depth(batch, cfg) is batch["depth_gt"]
    out = model(batch, compute_source_depth=False, depth=batch["depth_gt"])
    assert torch.equal(out[("depth", 0, 0)], batch["depth_gt"].clamp_min(cfg.model.min_depth))
    assert out[("depth", 0, 3)].shape[-2:] == (8, 12)  # v1 multiscale: the GT at the scale's own size
    assert ("T_res", -1, 0) in out and "scale" not in out  # no depth network ran
    for f in (-1, 1):  # the final pose is the composition the study scores step by step
        assert torch.allclose(out[("T", f)], out[("T_init", f)] @ out[("T_res", f, 0)], atol=1e-6)
    terms = photometric_objective(model, batch, cfg)
    terms["loss"].backward()
    assert all(p.grad is None for p in model.depth_encoder.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.pose_net.parameters())
    with pytest.raises(ValueError, match="residual_input"):
        check_config(apply_overrides(cfg, {"model.diagnostics.residual_input": "views"}))


def test_rp_controlled_cli_smoke_run(tmp_path):
    out, ship = tmp_path / "run", tmp_path / "ship"
    args = ["--out", str(out), "--seeds", "0,1", "--steps", "3", "--ship", str(ship),
            "--set", "data.num_scenes=2", "data.frames_per_scene=8", "data.val_scenes=2"]
    assert rc.main(args) == 0
    res = json.loads((ship / "results.json").read_text())
    assert sorted(res["runs"]) == ["0", "1"] and res["arms"] == list(rc.DEFAULT_ARMS)
    assert len(res["runs"]["0"]["residual"]["test"]["rot_deg"]) == 2  # initial, after residual 1
    assert len(res["runs"]["0"]["posenet"]["test"]["rot_deg"]) == 1
    assert (ship / "command.txt").read_text().startswith("python -m mi_lib.experiments.rp_controlled --out")
    _check_results(res)
    figs = rp_figures(load_rp_controlled(ship))
    assert figs["arms"]["residual"]["test"]["rot_deg"] == res["summary"]["arms"]["residual"]["test"]["rot_deg"]["mean"]
    assert figs["identity"]["test"]["rot_deg"] == pytest.approx(res["criterion"]["test"]["mean_deg"], rel=1e-3)
    fig = draw_rp_controlled(res)
    assert len(fig.axes) == 2 and len(fig.axes[1].patches) == 5  # test panel: 1 + 2 + 2 bars (arm x step)
    assert rc.main(args) == 0  # the finished runs are read back, not retrained
    assert rc.main(["--out", str(out), "--seeds", "0", "--steps", "4"]) == 2  # a different budget: a user error


def _check_results(res):
    runs, summary = res["runs"], res["summary"]
    seeds = [str(s) for s in res["seeds"]]
    for arm, splits in summary["arms"].items():
        for split, s in splits.items():
            for metric in rc.METRICS:
                per_seed = [runs[k][arm][split][metric] for k in seeds]
                assert s[metric]["per_seed"] == per_seed
                np.testing.assert_allclose(s[metric]["mean"], np.mean(per_seed, axis=0), rtol=1e-9)
            for k in seeds:  # a split's mean is the pair-weighted mean of its rooms
                r = runs[k][arm][split]
                rooms = r["per_room"].values()
                w = np.array([x["n_pairs"] for x in rooms])
                np.testing.assert_allclose(np.array([x["rot_deg"] for x in rooms]).T @ w / w.sum(), r["rot_deg"],
                                           rtol=1e-6)
                assert r["n_pairs"] == w.sum()
    for name, c in summary["comparisons"].items():
        (arm_a, step_a), (arm_b, step_b) = rc.COMPARISONS[name]
        for split in ("train", "test"):
            d = c[split]["rot_deg"]
            diffs = [runs[k][arm_b][split]["rot_deg"][step_b] - runs[k][arm_a][split]["rot_deg"][step_a] for k in seeds]
            np.testing.assert_allclose(d["per_seed"], diffs, rtol=1e-9, atol=1e-12)
            assert d["seeds"]["lo"] <= d["seeds"]["mean"] <= d["seeds"]["hi"]
            assert d["rooms"]["lo"] <= d["rooms"]["diff"] <= d["rooms"]["hi"]
            assert d["relative_pct"] == pytest.approx(100 * (d["mean_b"] - d["mean_a"]) / d["mean_a"])
    goals = [k for k in rc.GOALS if k in summary]
    assert goals
    for key in goals:
        g = summary[key]
        step = summary["comparisons"][rc.GOALS[key]]["test"]["rot_deg"]
        assert g["test_rot_relative_pct"] == step["relative_pct"] and g["met"] == (step["relative_pct"] <= -30)


@pytest.mark.parametrize("name, arms", [("rp", rc.DEFAULT_ARMS), ("rp_spoiled", rc.SPOILED)])
def test_shipped_results_are_consistent(name, arms):
    folder = SHIPPED.parent / name
    if not (folder / "results.json").exists():
        pytest.skip(f"no shipped controlled RP result in {folder}")
    res = json.loads((folder / "results.json").read_text())
    assert res["seeds"] == [0, 1, 2] and set(res["arms"]) == set(arms)
    assert set(res["runs"]) == {"0", "1", "2"}
    for split in ("train", "test"):
        c = res["criterion"][split]
        assert c["threshold_deg"] <= c["mean_deg"] and c["all_mean_deg"] < c["mean_deg"]
    _check_results(res)
    for split in ("train", "test"):  # the loss's own minimum is the GT pose, well below standing still
        ref = res["reference_photometric"][split]
        assert ref["gt_pose"] < 0.5 * ref["identity"]
    assert (folder / "command.txt").read_text().startswith("python -m mi_lib.experiments.rp_controlled")
    assert sum(p.stat().st_size for p in folder.iterdir()) < 2_000_000


def test_the_source_control_feeds_the_residual_net_the_unwarped_source():
    torch.manual_seed(0)
    net = ResidualPoseNet(width=16, num_residual=1, encoder="correlation", zero_init_residual=False)
    ctrl = ResidualPoseNet(width=16, num_residual=1, encoder="correlation", zero_init_residual=False,
                           residual_input="source")
    ctrl.load_state_dict(net.state_dict())
    net.eval(), ctrl.eval()
    tgt, src = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    depth, K = torch.full((2, 1, 64, 96), 2.0), torch.eye(4).repeat(2, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = 80.0, 80.0, 47.5, 31.5
    later = torch.tensor([True, False])
    with torch.no_grad():
        a, b = net(tgt, src, later, depth, K, torch.linalg.inv(K)), ctrl(tgt, src, later, depth, K, torch.linalg.inv(K))
        assert torch.allclose(b["T_init"], a["T_init"])  # the same initial net
        assert torch.allclose(b["T_res"][0], ctrl.residual(0, tgt, src))  # on (I_t, I_src)
        assert torch.allclose(a["T_res"][0], net.residual(0, tgt, a["views"][0]))  # on (I_t, V_1)
        assert not torch.allclose(a["T_res"][0], b["T_res"][0])
    with pytest.raises(ValueError, match="residual_input"):
        ResidualPoseNet(width=16, encoder="correlation", residual_input="warped")


def test_the_arms_of_a_seed_start_from_one_initial_posenet():
    nets = {}
    for arm in rc.ARMS:
        rc.seed_everything(0)
        nets[arm] = rc.build_model(rc.study_config(arm)).pose_net
    for arm in ("residual", "residual_source"):
        for name, w in nets["posenet"].state_dict().items():
            assert torch.equal(w, nets[arm].state_dict()[name]), name


def test_spoil_turns_the_pose_by_exactly_the_angle_about_a_drawn_axis():
    T = _T([0.0, 0.6, 0.8], 2.0, (0.05, -0.02, 0.09))[0].float()
    a, b = rc.spoil(T, 1.5, np.random.default_rng(0)), rc.spoil(T, 1.5, np.random.default_rng(1))
    for S in (a, b):
        assert float(rotation_angle_deg(torch.linalg.inv(T.double()) @ S.double())) == pytest.approx(1.5, abs=1e-4)
        assert torch.equal(S[:3, 3], T[:3, 3])  # T @ R keeps the translation of T_src_tgt
    assert not torch.allclose(a, b)  # another draw, another axis


def test_spoiled_pairs_carry_the_gt_turned_by_the_angle_fixed_when_scored_redrawn_in_training():
    cfg = rc.study_config("spoiled", overrides=["data.num_scenes=1", "data.frames_per_scene=6", "data.val_scenes=1",
                                                "data.flip=true"])
    assert cfg.model.recipe.pose_init == "geometry" and cfg.model.num_residual == 1
    assert not cfg.model.residual_zero_init and rc.study_config("spoiled_zero_init").model.residual_zero_init
    ds, aug, sel = rc._pairs(cfg, "train", 1.0)
    assert not hasattr(ds, "init_poses") or ds.init_poses is None  # no OpenCV table: PairSubset supplies A_0
    sub = rc.PairSubset(ds, sel["indices"], 1.5)
    s0, again, s1 = sub[0], sub[0], sub[1]
    for f in (-1, 1):
        assert torch.equal(s0[("T_geo", f)], again[("T_geo", f)])  # the same pair scores the same start
        err = rotation_angle_deg(torch.linalg.inv(s0[("T_gt", f)].double()) @ s0[("T_geo", f)].double())
        assert float(err) == pytest.approx(1.5, abs=1e-3)
    # in training the axis is redrawn with the sample's augmentation generator, flips included
    augsub = rc.PairSubset(aug, sel["indices"], 1.5)
    t = [augsub.get_sample(0, np.random.default_rng(k)) for k in range(6)]
    assert not torch.allclose(t[0][("T_geo", 1)], t[1][("T_geo", 1)])
    for s in t:
        err = rotation_angle_deg(torch.linalg.inv(s[("T_gt", 1)].double()) @ s[("T_geo", 1)].double())
        assert float(err) == pytest.approx(1.5, abs=1e-3)
    assert ("T_geo", 1) not in rc.PairSubset(ds, sel["indices"])[0]  # the other arms: no spoiled start


def test_rp_controlled_cli_spoiled_arms_start_at_the_spoil_angle(tmp_path):
    out = tmp_path / "run"
    args = ["--out", str(out), "--seeds", "0,1", "--steps", "2", "--arms", "spoiled,spoiled_source,spoiled_zero_init",
            "--spoil-deg", "2.0", "--set", "data.num_scenes=2", "data.frames_per_scene=8", "data.val_scenes=2"]
    assert rc.main(args) == 0
    res = json.loads((out / "results.json").read_text())
    for arm in ("spoiled", "spoiled_source", "spoiled_zero_init"):
        for split in ("train", "test"):
            assert res["runs"]["0"][arm][split]["rot_deg"][0] == pytest.approx(2.0, abs=1e-3)  # A_0's error
            assert len(res["runs"]["0"][arm][split]["rot_deg"]) == 2
    g = res["summary"]["goal_spoiled"]
    step = res["summary"]["comparisons"]["spoiled start: residual step (final - initial)"]["test"]["rot_deg"]
    assert g["test_rot_relative_pct"] == step["relative_pct"] and "goal" not in res["summary"]
    assert rc.main([*args[:8], "--spoil-deg", "1.0", *args[10:]]) == 2  # another spoil angle: another --out
    assert rc.main(["--out", str(out), "--spoil-deg", "0"]) == 2

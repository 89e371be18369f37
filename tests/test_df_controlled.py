"""The controlled depth-factorization experiment (mi_lib/experiments/df_controlled.py): the room mix has the depth
ranges it claims, the range-use measure reads a hand-built sigmoid map right, the CLI runs end to end into a
folder, and the shipped results.json agrees with itself and with its command."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import mi_lib
from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.scene import make_scene
from mi_lib.experiments import df_controlled as dfc
from mi_lib.geometry import depth_to_disp
from mi_lib.lessons import n05_df_controlled as lesson

SHIPPED = Path(mi_lib.__file__).parent / "checkpoints" / "controlled" / "df"


# ------------------------------------------------------------------------------------------ the room mix
@pytest.mark.parametrize("t", [0.0, 0.3, 1.0])
def test_room_scale_multiplies_the_floor_extents_and_leaves_the_rest(t):
    """(1, 1) is the world as made (the same scene, bit for bit); (a, b) scales Lx, Ly by a^(1-t') b^t' (t' the
    jittered size parameter) and leaves the height and the size parameter alone (the furniture follows the room)."""
    base, same = make_scene(7, t=t), make_scene(7, t=t, room_scale=(1.0, 1.0))
    assert np.array_equal(base.size, same.size) and np.array_equal(base.surfaces, same.surfaces)
    wide = make_scene(7, t=t, room_scale=(0.8, 1.8))
    k = 0.8 ** (1 - base.t) * 1.8 ** base.t
    np.testing.assert_allclose(wide.size[:2], base.size[:2] * k, rtol=1e-12)
    assert wide.size[2] == base.size[2] and wide.t == base.t


def test_room_scale_is_a_checked_config_key_that_reaches_the_world():
    cfg = resolve("monodepth2,tiny", None, ["data.room_scale=[0.8,1.8]", "data.height=64", "data.width=96",
                                             "data.val_scenes=2", "data.frames_per_scene=4"])
    ds = make_dataset(cfg, "test")
    assert ds.room_scale == (0.8, 1.8)
    assert ds.scene(1).size[0] > make_scene(ds.scene_seed(1), t=1.0).size[0] * 1.7  # the hall, 1.8x wider
    for bad in ("[0,1]", "[1]", "[1,-2]"):
        with pytest.raises(ValueError, match="data.room_scale"):
            check_config(resolve(None, None, [f"data.room_scale={bad}"]))


def test_room_mix_spans_a_bathroom_to_a_hall_with_ten_times_the_far_depth():
    """The experiment's two extreme test rooms (size schedule 0 and 1, room_scale (0.8, 1.8)): far depth (per-image
    95th percentile) 1.3 m against 15 m measured (ratio 11.6), medians 1.05 / 6.5 m; and the sigmoid range the GT
    needs under Eq. 8 on [0.1, 20] m is that of the GT's own quantiles."""
    ds = SyntheticDataset("test", num_scenes=2, frames_per_scene=6, height=64, width=96, mode="walkthrough",
                          room_scale=dfc.ROOM_SCALE, stride=1)
    mix = dfc.room_mix(ds)
    small, hall = mix["test-000"], mix["test-001"]
    assert small["images"] == hall["images"] == 4
    assert hall["gt_p95"] / small["gt_p95"] > 8 and hall["gt_median"] / small["gt_median"] > 4
    assert small["size"][0] < 2.0 < 15.0 < hall["size"][0]
    for r in (small, hall):  # sigma is decreasing in depth: the far quantile needs the low sigma (interpolation ~1%)
        assert r["gt_sigma_p05"] == pytest.approx(float(depth_to_disp(torch.tensor(r["gt_p95"]), 0.1, 20.0)), rel=0.1)
        assert r["gt_sigma_p95"] == pytest.approx(float(depth_to_disp(torch.tensor(r["gt_p05"]), 0.1, 20.0)), rel=0.1)
    assert hall["gt_sigma_p95"] < small["gt_sigma_p05"] + 0.05  # the fixed range puts the hall below the bathroom


# ------------------------------------------------------------------------------------------ range use
def test_range_use_of_a_hand_built_sigmoid_map():
    sigma = torch.linspace(0.2, 0.6, 10001).view(1, 1, 73, 137)  # 5 % / 50 % / 95 %: 0.22 / 0.40 / 0.58
    u = dfc.range_use(sigma)
    assert u["sigma_p05"] == pytest.approx(0.22, abs=1e-4) and u["sigma_p95"] == pytest.approx(0.58, abs=1e-4)
    assert u["sigma_span"] == pytest.approx(0.36, abs=2e-4) and u["sigma_median"] == pytest.approx(0.40, abs=1e-4)
    assert u["saturated"] == 0.0
    half = torch.cat([torch.zeros(500), torch.full((500,), 0.5)])  # half the pixels at the sigmoid's floor
    assert dfc.range_use(half)["saturated"] == pytest.approx(0.5)
    assert dfc.range_use(torch.full((1, 8, 8), 0.3))["sigma_span"] == 0.0


def test_range_shift_is_minus_one_when_the_output_follows_the_room():
    mix = {f"r{i}": {"gt_median": m} for i, m in enumerate((1.0, 2.0, 4.0))}
    follows = {f"r{i}": {"sigma_median": s} for i, s in enumerate((0.10, 0.05, 0.02))}
    assert dfc._range_shift(follows, mix) == pytest.approx(-1.0)


# ------------------------------------------------------------------------------------------ the CLI
def test_cli_smoke_run_writes_results_and_ships(tmp_path):
    out, ship = tmp_path / "runs", tmp_path / "ship"
    rc = dfc.main(["--out", str(out), "--seeds", "0", "--steps", "2", "--train-rooms", "2", "--frames", "4",
                   "--test-rooms", "2", "--test-frames", "4", "--quiet", "--ship", str(ship),
                   "--set", "train.batch_size=2"])
    assert rc == 0
    res = json.loads((out / "results.json").read_text())
    assert set(res["runs"]) == {"monodepth2", "df"} and set(res["rooms"]) == {"test-000", "test-001"}
    for arm in res["runs"]:
        rooms = res["runs"][arm]["0"]["rooms"]
        assert set(rooms) == set(res["rooms"]) and all(0 <= r["sigma_span"] <= 1 for r in rooms.values())
    assert "scale" in res["runs"]["df"]["0"] and "scale" not in res["runs"]["monodepth2"]["0"]
    assert res["summary"]["paired"]["abs_rel"]["per_seed"]
    refs = res["references"]["rooms"]
    assert set(refs) == set(res["rooms"])
    assert all(0 < v["constant"] < 1 and v["layout_prior"] > 0 for v in refs.values())
    assert (ship / "results.json").is_file() and (ship / "logs" / "df_seed0.csv").is_file()
    assert "--steps 2" in (ship / "command.txt").read_text()
    assert "DF, controlled" in lesson.format_results(lesson.load_results(ship / "results.json"))


def test_cli_refuses_an_unknown_arm(capsys):
    assert dfc.main(["--arms", "nope"]) == 2
    assert "--arms" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ the shipped result
@pytest.fixture(scope="module")
def shipped():
    return json.loads((SHIPPED / "results.json").read_text())


def test_shipped_results_are_three_seeds_of_both_arms_on_the_same_rooms(shipped):
    assert shipped["summary"]["seeds"] == ["0", "1", "2"]
    assert set(shipped["runs"]) == {"monodepth2", "df"}
    for by_seed in shipped["runs"].values():
        for r in by_seed.values():
            assert set(r["rooms"]) == set(shipped["rooms"])
    cmd = (SHIPPED / "command.txt").read_text()
    assert f"--steps {shipped['steps']}" in cmd and "--seeds 0,1,2" in cmd
    assert sum(p.stat().st_size for p in SHIPPED.rglob("*") if p.is_file()) < 2_000_000
    assert not list(SHIPPED.rglob("*.pt"))


def test_shipped_summary_is_recomputed_from_its_per_image_rows(shipped):
    """Each room's figures are the mean of its images', and the stored summary is :func:`summarize` of the runs."""
    for by_seed in shipped["runs"].values():
        for r in by_seed.values():
            for room, vals in r["rooms"].items():
                imgs = [i for i in r["images"] if i["room"] == room]
                for m in ("abs_rel", "abs_rel_metric", "sigma_span"):
                    assert vals[m] == pytest.approx(np.mean([i[m] for i in imgs]), rel=1e-9)
    again = dfc.summarize(shipped)
    for m in ("abs_rel", "abs_rel_metric", "sigma_span"):
        assert again["paired"][m]["diff"] == pytest.approx(shipped["summary"]["paired"][m]["diff"], rel=1e-9)
        for arm in shipped["runs"]:
            assert again["arms"][arm][m]["mean"] == pytest.approx(shipped["summary"]["arms"][arm][m]["mean"])
    sc = shipped["summary"]["arms"]["df"]["scale"]
    assert len(sc) == 3 and all(s["span_5_95"] >= 1.0 for s in sc)


def test_the_lesson_draws_the_shipped_result(shipped):
    import matplotlib
    matplotlib.use("Agg")
    rows = lesson.room_table(shipped)
    assert [r["gt_median"] for r in rows] == sorted(r["gt_median"] for r in rows)
    t = lesson.arm_table(shipped)
    assert set(t["paired"]) >= {"abs_rel", "abs_rel_metric"}
    for fig in (lesson.draw_range_use(shipped), lesson.draw_abs_rel(shipped), lesson.draw_scale_vs_room(shipped)):
        assert fig.axes

"""The shipped seeds of the ablation (mi_lib/checkpoints/seeds/<world>/, issue 13 item 5): every seed is the recipe
with its own ``train.seed``, trained through both stages, and the shipped scores are those of the shipped models.
Also the figure of notebook 08's section 9 (mi_lib.lessons.n08_seeds)."""
import dataclasses
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mi_lib.experiments.ablation import ABLATION_ROWS, shipped_name  # noqa: E402
from mi_lib.experiments.statistics import per_room, scoring_config  # noqa: E402
from mi_lib.checkpoint import load_pretrained  # noqa: E402
from mi_lib.config.loading import resolve  # noqa: E402
from mi_lib.data.loader import make_dataset  # noqa: E402
from mi_lib.evaluate.protocols import evaluate_poses, synthetic_pose_sequences  # noqa: E402
from mi_lib.lessons import n08_seeds as LS  # noqa: E402
from mi_lib.evaluate.tolerances import (DEPTH_ACCURACY, DEPTH_ERROR, FLOAT16_SPREAD, FLOAT16_WEIGHTS,  # noqa: E402
                                       POSE_DEGREES, POSE_METRES, assert_close_to_stored)
from mi_lib.train.log import read_log  # noqa: E402

ROWS = [p for p, _, _ in ABLATION_ROWS]
# world -> (the shipped rows' seed token, overrides of the recipe)
WORLDS = {"walkthrough": ("shipped", []), "handheld": ("shipped:handheld", ["data.mode=handheld"])}


@pytest.mark.parametrize("world", list(WORLDS))
def test_shipped_scores_cover_every_row_and_seed_on_the_same_rooms(world):
    s = LS.load_seed_scores(world)
    assert s["seeds"] == [WORLDS[world][0], "1", "2"]
    assert (s["eval_rooms"], s["eval_frames"]) == (32, 10)
    assert list(s["per_room"]) == [*ROWS, "constant_depth"]
    rooms = {f"test-{i:03d}" for i in range(32)}
    for row, per_seed in s["per_room"].items():
        assert len(per_seed) == (1 if row == "constant_depth" else 3), row
        assert all(set(d) == rooms for d in per_seed), row
        # positive and finite (a hand-held room facing a near wall scores 1.16 even for the constant)
        assert all(0 < e["abs_rel"] < 2 for d in per_seed for e in d.values()), row
    assert (s["pose_rooms"], s["pose_frames"]) == (4, 12) and list(s["pose"]) == ROWS
    assert all(len(v) == 3 and all(0 < e["rpe_deg"] < 10 and e["ate"] > 0 for e in v) for v in s["pose"].values())
    # three different trainings: no two seeds of a row score alike
    for row in ROWS:
        v = [tuple(d[r]["abs_rel"] for r in sorted(rooms)) for d in s["per_room"][row]]
        assert len(set(v)) == 3, row


@pytest.mark.parametrize("world", list(WORLDS))
@pytest.mark.parametrize("seed", [1, 2])
def test_each_shipped_seed_is_the_recipe_with_its_seed_through_both_stages(world, seed):
    _, over = WORLDS[world]
    folder = LS.seed_folder(world)
    cmd = (folder / "command.txt").read_text()
    assert cmd.startswith("python -m mi_lib.experiments.ablation --seeds ") and f"--ship {folder.relative_to(folder.parents[3])}" in cmd
    for row in ROWS:
        run = folder / f"seed{seed}" / row
        recipe = resolve(f"{row},tiny", "demo_synthetic", [*over, f"train.seed={seed}"])
        cfg = resolve(None, str(run / "config.yaml"))
        assert cfg.preset == recipe.preset and cfg.model == recipe.model and cfg.data == recipe.data, row
        assert dataclasses.replace(cfg.train, out_dir="", init_pose_from="") == \
            dataclasses.replace(recipe.train, out_dir="", init_pose_from=""), row
        assert cfg.train.seed == seed and cfg.train.init_pose_from.endswith(f"seed{seed}/{row}/stage1/last.pt")
        log, log1 = read_log(run / "log.csv"), read_log(run / "log_stage1.csv")
        assert int(log[-1]["step"]) == recipe.train.max_steps, row
        assert int(log1[-1]["step"]) == recipe.train.recipe.pose_stage_steps, row


@pytest.mark.slow
@pytest.mark.parametrize("world", list(WORLDS))
def test_the_shipped_seeds_scores_are_the_shipped_models(world):
    """The file's first seed is the shipped checkpoints: scoring one of them again gives the file's numbers."""
    token, _ = WORLDS[world]
    s = LS.load_seed_scores(world)
    model, cfg = load_pretrained(shipped_name(token, "full"))
    rooms, const = per_room(model, make_dataset(scoring_config(cfg, s["eval_rooms"], s["eval_frames"]), "test"))
    # recomputed on this CPU, not bit-for-bit the file's: within the measured spread (mi_lib.evaluate.tolerances)
    for row, got, want in (("full", rooms, s["per_room"]["full"][0]),
                           ("constant_depth", const, s["per_room"]["constant_depth"][0])):
        assert_close_to_stored(got, want, DEPTH_ERROR, f"{world} {row}, per room", metrics=("abs_rel", "rmse"))
        assert_close_to_stored(got, want, DEPTH_ACCURACY, f"{world} {row}, per room", metrics=("a1",))
    seqs = synthetic_pose_sequences(scoring_config(cfg, s["pose_rooms"]), s["pose_rooms"], s["pose_frames"])
    got, want = evaluate_poses(model, seqs), s["pose"]["full"][0]
    assert_close_to_stored(got, want, POSE_METRES, f"{world} full, odometry", metrics=("ate", "rpe_m"))
    assert_close_to_stored(got, want, POSE_DEGREES, f"{world} full, odometry", metrics=("rpe_deg",))


@pytest.mark.parametrize("world", list(WORLDS))
def test_seed_logs_and_the_figure(world):
    s = LS.load_seed_scores(world)
    logs = LS.seed_stage1_logs(world, s["seeds"], ROWS)
    assert list(logs) == ROWS and all(len(v) == 3 for v in logs.values())
    assert all(int(x["step"][-1]) == 3000 and x["automask_frac"].shape == x["step"].shape
               for v in logs.values() for x in v)
    means = {r: [float(np.mean([e["abs_rel"] for e in d.values()])) for d in s["per_room"][r]] for r in ROWS}
    fig = LS.draw_seed_spread(means, 0.23, logs, residual=("rp", "full"), figsize=(8, 3))
    ax, bx = fig.axes
    assert len(bx.get_lines()) == 12 and sum(ln.get_linestyle() == "--" for ln in bx.get_lines()) == 6
    assert len(ax.collections) == 4  # one mean line per row
    assert [len(ln.get_xdata()) for ln in ax.get_lines()][:4] == [3] * 4  # three seeds per row
    fig.canvas.draw()
    plt.close(fig)
    rpe = {r: [e["rpe_deg"] for e in s["pose"][r]] for r in ROWS}
    fig = LS.draw_seed_spread(means, 0.23, logs, residual=("rp", "full"), rpe=rpe, figsize=(10, 3))
    ax, cx, bx = fig.axes
    assert len(cx.collections) == 4 and len(bx.get_lines()) == 12
    assert np.allclose(cx.get_lines()[3].get_ydata(), rpe["full"])  # the dots are the seeds' RPE
    fig.canvas.draw()
    plt.close(fig)


def test_a_world_without_shipped_seeds_names_the_command():
    with pytest.raises(FileNotFoundError, match="--ship .*seeds/nowhere"):
        LS.load_seed_scores("nowhere")


def test_diagnosis_figure_draws_every_seed_against_the_references():
    rows = {n: {"over_prior": [0.7 + 0.01 * k, 0.75, 0.8], "rot_err_deg": [0.2, 0.21, 0.22],
                "rot_init_deg": [0.2, 0.21, 0.22] if n in ("monodepth2", "df") else [0.25, 0.25, 0.25],
                "identity_rot_deg": [0.97] * 3} for k, n in enumerate(ROWS)}
    diag = {"rows": rows, "layout_prior": 0.214, "seeds": ["0", "1", "2"]}
    fig = LS.draw_diagnosis(diag)
    ax, bx = fig.axes
    assert len(ax.collections) == 4  # one mean line per row
    assert np.allclose(ax.get_lines()[3].get_ydata(), rows["full"]["over_prior"])  # the dots are the seeds
    # final pose per row, the initial pose only where it differs (the residual rows), the identity line
    assert len(bx.get_lines()) == 4 + 2 + 1
    assert bx.get_lines()[-1].get_ydata()[0] == pytest.approx(0.97)
    assert "layout prior (AbsRel 0.214)" in [t.get_text() for t in ax.get_legend().get_texts()]
    fig.canvas.draw()
    plt.close(fig)


# ------------------------------------------------------------------ the geometric-initial-pose rows (issue 34)
GEO = Path(LS.__file__).resolve().parents[1] / "checkpoints" / "seeds" / "geometry_walkthrough"
#: the recipe's switches on top of demo_synthetic, as command.txt gives them
GEO_SET = ["train.recipe.pose_stage_steps=0", "model.recipe.pose_init=geometry", "data.world_seed=0",
           "data.mode=walkthrough", "train.threads=1", "train.max_steps=4000"]
geo = pytest.mark.skipif(not (GEO / "ablation_diagnosis.json").is_file(), reason="no shipped geometry seeds")


@geo
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_each_geometry_seed_is_the_recipe_with_its_seed_on_world_zero(seed):
    cmd = (GEO / "command.txt").read_text()
    assert cmd.startswith("python -m mi_lib.experiments.ablation --seeds 0,1,2 ") and "--diagnose" in cmd
    assert all(s in cmd.split() for s in GEO_SET)
    for row in ROWS:
        run = GEO / f"seed{seed}" / row
        recipe = resolve(f"{row},tiny", "demo_synthetic", [*GEO_SET, f"train.seed={seed}"])
        cfg = resolve(None, str(run / "config.yaml"))
        assert cfg.preset == recipe.preset and cfg.model == recipe.model and cfg.data == recipe.data, row
        assert dataclasses.replace(cfg.train, out_dir="") == dataclasses.replace(recipe.train, out_dir=""), row
        assert cfg.world_seed == 0 and cfg.train.seed == seed
        assert int(read_log(run / "log.csv")[-1]["step"]) == 4000 and not (run / "log_stage1.csv").exists()


@geo
def test_geometry_diagnosis_covers_every_row_and_seed_on_one_world():
    d = LS.load_diagnosis("geometry_walkthrough")
    assert d["seeds"] == ["0", "1", "2"] and list(d["rows"]) == ROWS and (d["images"], d["eval_rooms"]) == (152, 4)
    assert d["layout_prior"] < d["constant"]  # the walkthrough rooms share a layout
    for row, r in d["rows"].items():
        assert all(len(v) == 3 for v in r.values()), row
        assert r["over_prior"] == pytest.approx([a / d["layout_prior"] for a in r["abs_rel"]])
        assert len(set(r["abs_rel"])) == 3, row  # three trainings
        assert (r["s_span"][0] is None) == (row in ("monodepth2", "rp"))
        # without a residual block the pose is the geometry itself: final = initial in every seed
        if row in ("monodepth2", "df"):
            assert r["rot_err_deg"] == pytest.approx(r["rot_init_deg"])
    # the geometric pose is the same for every row and seed (it is computed from the frames)
    inits = {round(x, 6) for r in d["rows"].values() for x in r["rot_init_deg"]}
    assert len(inits) == 1, inits


@geo
@pytest.mark.slow
@pytest.mark.parametrize("row", ROWS)
def test_the_shipped_geometry_model_is_seed_zero_of_the_diagnosis(row):
    """mi_lib/checkpoints/geometry_<row> is seed 0 of the file (exported in float16): diagnosing it again on this CPU
    gives the file's figures, within the float16 export's measured spread (mi_lib.evaluate.tolerances)."""
    from mi_lib.evaluate.diagnose import diagnose
    d = LS.load_diagnosis("geometry_walkthrough")
    model, cfg = load_pretrained(f"geometry_{row}")
    assert cfg.world_seed == 0 and cfg.train.seed == 0 and cfg.model.recipe.pose_init == "geometry"
    rep = diagnose(model, scoring_config(cfg, d["eval_rooms"]), "test")
    want = d["rows"][row]
    assert rep["n"] == d["images"]
    assert_close_to_stored(rep["abs_rel"], want["abs_rel"][0], FLOAT16_WEIGHTS, f"geometry_{row} AbsRel")
    assert_close_to_stored(rep["abs_rel_layout_prior"], d["layout_prior"], DEPTH_ERROR, "the layout prior")
    assert_close_to_stored(rep["input_dependence"], want["input_dependence"][0], FLOAT16_SPREAD,
                           f"geometry_{row} input dependence")
    assert_close_to_stored(rep["pose"]["rot_err_deg"], want["rot_err_deg"][0], POSE_DEGREES,
                           f"geometry_{row} rotation error (deg)")

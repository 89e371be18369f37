"""The main job and the benchmark run end to end (tiny budgets; the real figures are in the README)."""
import json

import pytest
import torch

from mi_lib.experiments import bench, demo
from mi_lib.checkpoint import load_pretrained, shipped_checkpoint
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset
from mi_lib.experiments.demo import BudgetBar, run_demo
from mi_lib.evaluate.protocols import evaluate_depth_model, protocol_for

METRICS = {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}


def _table_line(text, label):
    """The printed table row that starts with ``label`` -> its numbers."""
    lines = [ln for ln in text.splitlines() if ln.startswith(label)]
    assert len(lines) == 1, f"no single table row {label!r} in:\n{text}"
    return [float(v) for v in lines[0][len(label):].split()]


def test_budget_bar_maps_elapsed_seconds_onto_the_budget(capsys):
    now = [100.0]
    bar = BudgetBar(0.5, progress=True, clock=lambda: now[0])
    assert bar.total == 30.0 and bar.bar.total == 30.0 and bar.n == 0.0
    assert bar.position(-2.0) == 0.0 and bar.position(12.5) == 12.5 and bar.position(31.0) == 30.0
    now[0] = 110.0
    bar(25, {"loss": 0.1234, "photometric": 0.1})
    assert bar.n == 10.0 and bar.bar.n == pytest.approx(10.0)
    now[0] = 105.0  # a clock read out of order: the bar never moves back
    bar(50, {"loss": 0.1})
    assert bar.n == 10.0 and bar.step == 50
    now[0] = 145.0  # the last step and the checkpoint save run past the budget: the bar ends at its total
    assert bar.finish(60, "time budget") == 30.0 and bar.bar.n == pytest.approx(30.0)
    err = capsys.readouterr().err
    assert "10/30 s" in err and "step 25, loss 0.1234" in err
    assert "30/30 s" in err and "step 60, stopped: time budget" in err
    with pytest.raises(ValueError, match="needs a time budget"):
        BudgetBar(0)


def test_the_demo_bar_follows_the_budget_kind(monkeypatch):
    seen = {}

    def fake_train(cfg, resume, progress, callback=None):
        seen.update(progress=progress, callback=callback)
        return {"step": 7, "stopped": "done"}
    monkeypatch.setattr(demo, "train", fake_train)
    assert demo._train(None, 0, True) == ({"step": 7, "stopped": "done"}, None)
    assert seen == {"progress": True, "callback": None}  # no time limit: the trainer's step bar is the real bound
    summary, seconds = demo._train(None, 0.5, True)
    assert seen["progress"] is False and isinstance(seen["callback"], BudgetBar)
    assert seen["callback"].total == 30.0 and 0.0 <= seconds < 30.0  # stopped on steps, well before the budget


def test_demo_continues_the_shipped_model_and_writes_metrics(tmp_path, capsys):
    out = tmp_path / "demo"
    res = run_demo(out, minutes=0.05, eval_samples=2, progress=True)
    text = capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) >= {"shipped_before", "full_tiny", "constant_depth"}
    for row in ("shipped_before", "full_tiny", "constant_depth"):
        assert set(m[row]) >= METRICS
    assert m["_info"]["init_from"] == str(shipped_checkpoint("full"))
    assert (out / "figures" / "sample_000.png").is_file()
    assert res["summary"]["step"] >= 1 and res["summary"]["stopped"] == "time budget"
    assert set(res["rows"]) == {"shipped_before", "full_tiny", "constant_depth"}
    # the "before" row is the shipped checkpoint itself on the same test images
    cfg = resolve("full,tiny", demo.DEMO_CONFIG)
    shipped, _ = load_pretrained("full")
    ref = evaluate_depth_model(shipped, make_dataset(cfg, "test"), protocol_for("synthetic"), max_samples=2,
                               progress=False)
    for k in METRICS:
        assert m["shipped_before"][k] == pytest.approx(ref["model"][k])
        assert m["constant_depth"][k] == pytest.approx(ref["constant_depth"][k])
    # the printout: what is continued, then before / after / reference in one table (AbsRel SqRel RMS ... d1 ...)
    assert "continues the shipped 'full' checkpoint" in text.out and "checkpoints/full/model.pt" in text.out
    steps = res["summary"]["step"]
    for label, row in (("shipped full, before", "shipped_before"),
                       (f"full_tiny, after {steps} step{'' if steps == 1 else 's'}", "full_tiny"), ("constant depth", "constant_depth")):
        got = _table_line(text.out, label)
        want = [m[row][k] for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")]
        assert got == pytest.approx(want, abs=5e-4)
    assert f"AbsRel {m['shipped_before']['abs_rel']:.3f} -> {m['full_tiny']['abs_rel']:.3f}" in text.out
    # the bar counts the budget's 3 seconds, and a run stopped by time ends it at the total
    assert res["bar_seconds"] == 3.0
    assert "demo budget" in text.err and "3/3 s" in text.err and "stopped: time budget" in text.err
    assert "train full,tiny" not in text.err  # not the trainer's step bar (a step total the run never reaches)


def test_demo_from_scratch_has_no_before_row(tmp_path, capsys):
    out = tmp_path / "scratch"
    res = run_demo(out, minutes=0.02, from_scratch=True, eval_samples=1, progress=False)
    text = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert "shipped_before" not in m and set(m) >= {"full_tiny", "constant_depth"}
    assert m["_info"]["init_from"] is None and m["_info"]["from_scratch"] is True
    assert "no 'before' score" in text and "shipped full, before" not in text and "continues the shipped" not in text
    assert "from scratch" in text and res["bar_seconds"] == pytest.approx(1.2)


def test_bench_pieces_run():
    r = bench.time_train_step("monodepth2,tiny", 1, 64, 64, torch.device("cpu"), steps=1, warmup=0)
    assert r["s_per_step"] > 0 and r["params_m"] > 0
    assert bench.time_inference("full,tiny", 1, 64, 64, torch.device("cpu"), reps=1) > 0


def test_ablation_cli_trains_rows_on_one_budget_and_prints_the_table(tmp_path, capsys):
    from mi_lib.experiments import ablation
    cfg = tmp_path / "small.yaml"
    cfg.write_text("base: demo_synthetic\n"
                   "data: {num_scenes: 1, frames_per_scene: 6, val_scenes: 1}\n"
                   "train: {max_steps: 2, recipe: {pose_stage_steps: 1}, val_every: -1, log_every: 1}\n")
    rc = ablation.main(["--config", str(cfg), "--presets", "monodepth2,full", "--out", str(tmp_path / "abl"),
                        "--eval-samples", "2"])
    out = capsys.readouterr().out
    assert rc == 0 and "1 pose-stage + 2 steps per preset" in out
    rows = json.loads((tmp_path / "abl" / "ablation.json").read_text())
    assert set(rows) == {"monodepth2", "full", "layout_prior", "constant_depth"}  # both references a row must beat
    assert all(0 <= rows[n]["input_dependence"] and rows[n]["identity_rot_deg"] > 0 for n in ("monodepth2", "full"))
    assert "layout_prior" in out and "rot/id" in out
    for name in ("monodepth2", "full"):
        assert torch.load(tmp_path / "abl" / name / "last.pt", weights_only=True)["step"] == 2
        assert torch.load(tmp_path / "abl" / name / "stage1" / "last.pt", weights_only=True)["step"] == 1
        assert f"{name:<16}" in out


def test_time_recipe_trains_the_recipe_and_a_loader_worker_changes_nothing_trained():
    """Section 6 of ``make bench`` times the trainer's own step on the recipe's data; a setting it compares must
    train the same thing: with one loader worker the first losses equal the in-process loader's (same order, same
    augmentation draws), and the step time is positive."""
    a = bench.time_recipe(steps=2, rooms=1)
    b = bench.time_recipe(steps=2, rooms=1, workers=1)
    assert a["steps_per_s"] > 0 and b["steps_per_s"] > 0 and len(a["losses"]) == 3
    assert a["losses"] == pytest.approx(b["losses"], rel=1e-6)

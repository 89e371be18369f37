"""The main job and the benchmark run end to end (tiny budgets; the real figures are in the README)."""
import json

import torch

from mi_lib import bench
from mi_lib.checkpoint import shipped_checkpoint
from mi_lib.demo import run_demo


def test_demo_continues_the_shipped_model_and_writes_metrics(tmp_path):
    out = tmp_path / "demo"
    res = run_demo(out, minutes=0.05, eval_samples=2, progress=False)
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) >= {"full_tiny", "constant_depth"}
    for row in ("full_tiny", "constant_depth"):
        assert set(m[row]) >= {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"}
    assert m["_info"]["init_from"] == str(shipped_checkpoint("full"))
    assert (out / "figures" / "sample_000.png").is_file()
    assert res["summary"]["step"] >= 1


def test_bench_pieces_run():
    r = bench.time_train_step("monodepth2,tiny", 1, 64, 64, torch.device("cpu"), steps=1, warmup=0)
    assert r["s_per_step"] > 0 and r["params_m"] > 0
    assert bench.time_inference("full,tiny", 1, 64, 64, torch.device("cpu"), reps=1) > 0


def test_ablation_cli_trains_rows_on_one_budget_and_prints_the_table(tmp_path, capsys):
    from mi_lib import ablation
    cfg = tmp_path / "small.yaml"
    cfg.write_text("base: demo_synthetic\n"
                   "data: {num_scenes: 1, frames_per_scene: 6, val_scenes: 1}\n"
                   "train: {max_steps: 2, pose_stage_steps: 1, val_every: -1, log_every: 1}\n")
    rc = ablation.main(["--config", str(cfg), "--presets", "monodepth2,full", "--out", str(tmp_path / "abl"),
                        "--eval-samples", "2"])
    out = capsys.readouterr().out
    assert rc == 0 and "1 pose-stage + 2 steps per preset" in out
    rows = json.loads((tmp_path / "abl" / "ablation.json").read_text())
    assert set(rows) == {"monodepth2", "full", "constant_depth"}
    for name in ("monodepth2", "full"):
        assert torch.load(tmp_path / "abl" / name / "last.pt", weights_only=True)["step"] == 2
        assert torch.load(tmp_path / "abl" / name / "stage1" / "last.pt", weights_only=True)["step"] == 1
        assert f"{name:<16}" in out

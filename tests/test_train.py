"""Trainer: schedule, exact resume, clean stops, non-finite detection, CLI errors, two-process gloo DDP."""
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

import mi_lib

from mi_lib.checkpoint import load_checkpoint, load_model
from mi_lib.config.loading import resolve
from mi_lib.train.log import read_log
from mi_lib.train.schedule import epoch_lr as _lr_at
from mi_lib.train.loop import main, train
from mi_lib.train.schedule import warmup_factor

TINY = {"data.height": 64, "data.width": 64, "data.num_scenes": 2, "data.frames_per_scene": 6, "data.val_scenes": 1,
        "train.batch_size": 2, "train.log_every": 1, "train.ckpt_every": 1000, "model.width": 8, "train.threads": 1,
        "train.val_every": -1}


def _cfg(tmp_path, name="run", preset="full", **kw):
    return resolve(preset, overrides={**TINY, "train.out_dir": str(tmp_path / name), **kw})


def test_paper_schedule_decays_exactly_after_epoch_20():
    cfg = resolve("full")
    assert _lr_at(cfg, 0) == 1e-4 and _lr_at(cfg, 19) == 1e-4
    assert abs(_lr_at(cfg, 20) - 1e-5) < 1e-12 and abs(_lr_at(cfg, 39) - 1e-5) < 1e-12


def test_resume_is_exact(tmp_path):
    full = train(_cfg(tmp_path, "a", **{"train.max_steps": 4}), progress=False)
    train(_cfg(tmp_path, "b", **{"train.max_steps": 2}), progress=False)
    resumed = train(_cfg(tmp_path, "b", **{"train.max_steps": 4}), progress=False)
    assert resumed["step"] == 4
    a, b = full["model"].state_dict(), resumed["model"].state_dict()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    rows = read_log(tmp_path / "b" / "log.csv")
    assert [r["step"] for r in rows] == [1, 2, 3, 4]
    assert {"loss", "photometric", "smoothness", "consistency", "automask_frac"} <= set(rows[0])
    ckpt = load_checkpoint(tmp_path / "b" / "last.pt")  # weights_only=True load
    assert ckpt["step"] == 4 and ckpt["config"]["train"]["max_steps"] == 4
    assert (tmp_path / "b" / "config.yaml").is_file()
    starts = json.loads((tmp_path / "b" / "provenance.json").read_text())  # one entry per start: the run, its resume
    assert [s["from_step"] for s in starts] == [0, 2]
    assert all(s["code"] == str(Path(mi_lib.__file__).resolve().parent) for s in starts)
    assert all(s["commit"] is None or len(s["commit"]) == 40 for s in starts)
    model, cfg = load_model(tmp_path / "b" / "last.pt")
    assert cfg.model.width == 8 and not model.training


def test_lr_schedule_applied_per_epoch(tmp_path):
    cfg = _cfg(tmp_path, "s", **{"train.epochs": 3, "train.lr_decay_epochs": [1], "train.lr": 1e-3})
    out = train(cfg, progress=False)
    lrs = {r["epoch"]: r["lr"] for r in read_log(tmp_path / "s" / "log.csv")}
    assert lrs[0] == pytest.approx(1e-3) and lrs[1] == pytest.approx(1e-4) and lrs[2] == pytest.approx(1e-4)
    assert out["epoch"] == 3


def test_warmup_factor_known_answers():
    assert warmup_factor(0, 0) == 1.0 and warmup_factor(10, 0) == 1.0  # off: the paper
    assert [warmup_factor(s, 4) for s in range(6)] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]


def test_warmup_ramps_the_logged_lr_then_follows_the_schedule(tmp_path):
    cfg = _cfg(tmp_path, "w", **{"train.max_steps": 6, "train.lr": 1e-3, "train.diagnostics.warmup_steps": 4})
    train(cfg, progress=False)
    lrs = [r["lr"] for r in read_log(tmp_path / "w" / "log.csv")]
    assert lrs == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3, 1e-3])
    ckpt = load_checkpoint(tmp_path / "w" / "last.pt")  # the pose group keeps its own multiplier
    assert [g["lr"] for g in ckpt["optimizer"]["param_groups"]] == pytest.approx([1e-3, 1e-3])


def test_warmup_resumes_exactly(tmp_path):
    kw = {"train.lr": 1e-3, "train.diagnostics.warmup_steps": 3}
    full = train(_cfg(tmp_path, "a", **{"train.max_steps": 4}, **kw), progress=False)
    train(_cfg(tmp_path, "b", **{"train.max_steps": 2}, **kw), progress=False)
    resumed = train(_cfg(tmp_path, "b", **{"train.max_steps": 4}, **kw), progress=False)
    a, b = full["model"].state_dict(), resumed["model"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_non_finite_loss_stops_with_the_step_and_term(tmp_path, monkeypatch):
    import mi_lib.losses as L
    real = L.total

    def bad(*a, **k):
        t = real(*a, **k)
        t["photometric"] = t["photometric"] * float("nan")
        return t
    monkeypatch.setattr(L, "total", bad)
    with pytest.raises(RuntimeError, match=r"step 1: term 'photometric'"):
        train(_cfg(tmp_path, "n", **{"train.max_steps": 2}), progress=False)
    assert not (tmp_path / "n" / "last.pt").exists()


def test_keyboard_interrupt_saves_a_checkpoint(tmp_path, monkeypatch):
    calls = []

    def cb(step, row):
        calls.append(step)
        if step == 2:
            raise KeyboardInterrupt
    out = train(_cfg(tmp_path, "k", **{"train.max_steps": 10}), progress=False, callback=cb)
    assert out["stopped"] == "interrupted" and load_checkpoint(tmp_path / "k" / "last.pt")["step"] == 2


def test_cli_user_errors_exit_nonzero_without_traceback(capsys):
    assert main(["--preset", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown preset 'nope'" in err and "Traceback" not in err


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_gloo_ddp_keeps_identical_weights(tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(f"""
import os, torch, torch.distributed as dist
from mi_lib.config.loading import resolve
from mi_lib.train.loop import train
cfg = resolve("full", overrides={{**{TINY!r}, "train.max_steps": 2, "train.out_dir": r"{tmp_path / 'ddp'}"}})
out = train(cfg, progress=False)
flat = torch.cat([p.detach().flatten() for p in out["model"].parameters()])
gathered = [torch.zeros_like(flat) for _ in range(2)]
dist.all_gather(gathered, flat)
if dist.get_rank() == 0:
    assert torch.equal(gathered[0], gathered[1]), "ranks diverged"
    print("IDENTICAL", out["step"])
dist.destroy_process_group()
""")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2",
                        f"--master_port={_free_port()}", str(script)], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "IDENTICAL 2" in r.stdout


def _params(path, prefix, pose):
    state = load_checkpoint(path)["model"]
    return {k: v for k, v in state.items() if k.startswith(prefix) == pose and "running_" not in k
            and "num_batches" not in k}


def test_init_pose_from_copies_the_pose_network_only(tmp_path):
    """train.init_pose_from: the pose net starts from the given run's, the depth side starts fresh (an lr of 1e-30
    keeps the weights where they started, so the saved checkpoint shows the initialisation)."""
    train(_cfg(tmp_path, "a", **{"train.max_steps": 2, "train.seed": 1}), progress=False)
    src = tmp_path / "a" / "last.pt"
    zero = {"train.max_steps": 1, "train.lr": 1e-30}
    train(_cfg(tmp_path, "p", **zero, **{"train.init_pose_from": str(src)}), progress=False)
    train(_cfg(tmp_path, "f", **zero), progress=False)
    p, f = tmp_path / "p" / "last.pt", tmp_path / "f" / "last.pt"
    for pose in (True, False):
        got, fresh, trained = (_params(x, "pose_net.", pose) for x in (p, f, src))
        assert set(got) == set(fresh) == set(trained) and got
        same_as = trained if pose else fresh
        assert all(torch.allclose(got[k], same_as[k], rtol=0, atol=1e-12) for k in got), pose
    depth_a, depth_p = _params(src, "pose_net.", False), _params(p, "pose_net.", False)
    assert any(not torch.allclose(depth_a[k], depth_p[k], rtol=0, atol=1e-6) for k in depth_a)  # not copied


def test_pose_stage_steps_runs_both_stages_as_the_two_commands_do(tmp_path):
    """train.recipe.pose_stage_steps=N in one run == a run of N steps, then a run with train.init_pose_from=<its last.pt>
    (the two commands of mi_lib/checkpoints/README.md), weight for weight; re-running resumes without retraining."""
    one = train(_cfg(tmp_path, "one", **{"train.max_steps": 2, "train.recipe.pose_stage_steps": 2}), progress=False)
    train(_cfg(tmp_path, "s1", **{"train.max_steps": 2}), progress=False)
    two = train(_cfg(tmp_path, "s2", **{"train.max_steps": 2,
                                          "train.init_pose_from": str(tmp_path / "s1" / "last.pt")}), progress=False)
    assert one["step"] == 2 and (tmp_path / "one" / "stage1" / "last.pt").is_file()
    assert torch.load(tmp_path / "one" / "stage1" / "last.pt", weights_only=True)["step"] == 2
    a, b = one["model"].state_dict(), two["model"].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    s1 = _params(tmp_path / "s1" / "last.pt", "pose_net.", True)
    assert any(not torch.equal(s1[k], a[k]) for k in s1)  # stage 2 trained the pose further
    saved = yaml.safe_load((tmp_path / "one" / "config.yaml").read_text())["train"]
    assert saved["init_pose_from"] == str(tmp_path / "one" / "stage1" / "last.pt")
    stamp = (tmp_path / "one" / "stage1" / "last.pt").stat().st_mtime_ns
    again = train(_cfg(tmp_path, "one", **{"train.max_steps": 2, "train.recipe.pose_stage_steps": 2}), progress=False)
    assert (tmp_path / "one" / "stage1" / "last.pt").stat().st_mtime_ns == stamp  # finished stage 1 not re-run
    assert again["step"] == 2 and all(torch.equal(a[k], v) for k, v in again["model"].state_dict().items())
    from mi_lib.checkpoint import export_checkpoint
    export_checkpoint(one["checkpoint"], tmp_path / "exp")
    assert (tmp_path / "exp" / "log_stage1.csv").read_text() == (tmp_path / "one" / "stage1" / "log.csv").read_text()
    assert len(read_log(tmp_path / "exp" / "log.csv")) == len(read_log(tmp_path / "exp" / "log_stage1.csv")) == 2


def test_pose_stage_stopped_early_does_not_start_stage_two(tmp_path):
    cfg = _cfg(tmp_path, "one", **{"train.max_steps": 2, "train.recipe.pose_stage_steps": 3, "train.max_minutes": 1e-9})
    s = train(cfg, progress=False)
    assert s["stopped"] == "time budget" and s["checkpoint"] == str(tmp_path / "one" / "stage1" / "last.pt")
    assert s["pose_stage"] and not (tmp_path / "one" / "last.pt").exists()


def test_cli_exports_nothing_when_the_pose_stage_stopped_early(tmp_path, capsys):
    sets = [f"{k}={v}" for k, v in TINY.items()] + ["train.recipe.pose_stage_steps=3", "train.max_minutes=1e-9"]
    rc = main(["--preset", "full", "--out", str(tmp_path / "run"), "--set", *sets, "--export", str(tmp_path / "exp")])
    err = capsys.readouterr().err
    assert rc == 0 and "pose stage stopped early" in err and not (tmp_path / "exp").exists()
    assert (tmp_path / "run" / "stage1" / "last.pt").is_file()


def test_init_pose_from_rejects_a_different_pose_network(tmp_path):
    from mi_lib.checkpoint import CheckpointError, load_pose_state
    train(_cfg(tmp_path, "a", preset="monodepth2", **{"train.max_steps": 1}), progress=False)
    with pytest.raises(CheckpointError, match="does not fit"):  # monodepth2 has no residual pose head
        train(_cfg(tmp_path, "b", **{"train.max_steps": 1, "train.init_pose_from": str(tmp_path / "a" / "last.pt")}),
              progress=False)
    with pytest.raises(CheckpointError, match="no pose network"):
        load_pose_state(torch.nn.Module(), {"depth_net.w": torch.zeros(1)}, "x.pt")

"""More of "no run, log or dataset is ever silently overwritten, mixed, deleted or built wrong": a diverged run keeps
its last good checkpoint, an interrupted synthetic write is refused on read, bad input gives one line, stale temporary
files are cleaned, evaluate writes under the working directory, Ctrl-C in the demo evaluates nothing, and the shipped
logs hold every step once."""
import csv
import json
import os
import shutil
import socket
from pathlib import Path

import pytest
import torch

from mi_lib.experiments import demo
from mi_lib.evaluate import protocols as evaluate, predict
from mi_lib.checkpoint import build_model, load_checkpoint, save_checkpoint
from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data.sevenscenes import SevenScenesDataset
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.writer import write_sequences
from mi_lib.train.loop import main as train_main, train

TINY = {"data.height": 64, "data.width": 64, "data.num_scenes": 2, "data.frames_per_scene": 6, "data.val_scenes": 1,
        "train.batch_size": 2, "train.log_every": 1, "train.ckpt_every": 1000, "model.width": 8, "train.threads": 1,
        "train.val_every": -1, "train.max_steps": 2}
CHECKPOINTS = Path(__file__).resolve().parent.parent / "mi_lib" / "checkpoints"


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("error:")]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


def _cfg(tmp_path, name="run", **kw):
    return resolve("full", overrides={**TINY, "train.out_dir": str(tmp_path / name), **kw})


def _set(**kw):
    return [f"{k}={v}" for k, v in {**TINY, **kw}.items()]


def _all_finite(state: dict) -> bool:
    return all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())


@pytest.fixture
def models(monkeypatch):
    """The models ``train`` builds, in order (so a callback can reach the one being trained)."""
    import mi_lib.train.run as TR
    built, real = [], TR.build_model
    monkeypatch.setattr(TR, "build_model", lambda cfg, **kw: built.append(real(cfg, **kw)) or built[-1])
    return built


def _poison_at(models, step_wanted: int, interrupt: bool = False):
    """A ``train`` callback that writes a NaN into the trained model at step ``step_wanted`` (a diverged update)."""
    def cb(step, row):
        if step == step_wanted:
            with torch.no_grad():
                next(models[-1].parameters()).view(-1)[0] = float("nan")
            if interrupt:
                raise KeyboardInterrupt
    return cb


# --- 1. a diverged run never overwrites a good checkpoint ------------------------------------------------------------

def test_non_finite_weights_are_never_saved_and_the_run_resumes_from_the_last_good_one(tmp_path, models):
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match=r"step 4.*last good checkpoint is .*last\.pt \(step 2\)"):
        train(_cfg(tmp_path, **{"train.max_steps": 4, "train.ckpt_every": 2}), progress=False,
              callback=_poison_at(models, 4))
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt["step"] == 2 and _all_finite(ckpt["model"])
    assert not list(run.glob(".*.tmp")) and not (run / ".lock").exists()
    out = train(_cfg(tmp_path, **{"train.max_steps": 4, "train.ckpt_every": 2}), progress=False)
    assert out["step"] == 4 and _all_finite(load_checkpoint(run / "last.pt")["model"])


def test_a_kept_step_checkpoint_is_not_written_with_non_finite_weights(tmp_path, models):
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match=r"step 4.*step_000002\.pt \(step 2\)"):
        train(_cfg(tmp_path, **{"train.max_steps": 4, "train.keep_every": 2}), progress=False,
              callback=_poison_at(models, 4))
    assert (run / "step_000002.pt").is_file() and not (run / "step_000004.pt").exists()


def test_ctrl_c_after_a_divergence_saves_nothing(tmp_path, models):
    run = tmp_path / "run"
    train(_cfg(tmp_path), progress=False)
    before = load_checkpoint(run / "last.pt")
    assert before["step"] == 2
    with pytest.raises(RuntimeError, match=r"step 3.*last\.pt \(step 2\)"):
        train(_cfg(tmp_path, **{"train.max_steps": 5}), progress=False, callback=_poison_at(models, 3, interrupt=True))
    after = load_checkpoint(run / "last.pt")
    assert after["step"] == 2 and _all_finite(after["model"])


def test_a_diverging_optimiser_step_is_named_at_the_step_it_happens(tmp_path, monkeypatch):
    real, calls = torch.optim.Adam.step, []

    def diverging(self, *a, **k):
        out = real(self, *a, **k)
        calls.append(1)
        if len(calls) == 3:
            with torch.no_grad():
                self.param_groups[0]["params"][0].view(-1)[0] = float("inf")
        return out
    monkeypatch.setattr(torch.optim.Adam, "step", diverging)
    with pytest.raises(RuntimeError, match=r"non-finite weights after step 3.*learning rate.*last\.pt \(step 2\)"):
        train(_cfg(tmp_path, **{"train.max_steps": 5, "train.ckpt_every": 2}), progress=False)
    assert load_checkpoint(tmp_path / "run" / "last.pt")["step"] == 2


@pytest.mark.parametrize("key", ["train.lr", "train.lr_decay", "train.diagnostics.pose_lr_mult", "train.tau",
                                 "train.max_minutes", "model.max_depth", "model.diagnostics.pose_rot_scale"])
@pytest.mark.parametrize("value", [float("inf"), float("nan")])
def test_non_finite_numbers_are_config_errors(tmp_path, key, value):
    with pytest.raises(ValueError, match=rf"config {key} = {value!r}"):
        check_config(_cfg(tmp_path, **{key: value}))


@pytest.mark.parametrize("value", ["nan", ".nan", "inf", "1e999"])
def test_train_cli_non_finite_lr_is_a_learning_rate_error(tmp_path, capsys, value):
    assert train_main(["--preset", "full", "--out", str(tmp_path / "run"), "--set", *_set(**{"train.lr": value})]) == 2
    line = _one_error_line(capsys)
    assert "train.lr" in line and "depth" not in line
    assert not (tmp_path / "run").exists()


# --- 2. an interrupted synthetic write is never read back as a dataset ------------------------------------------------

SYN = dict(num_scenes=3, frames=3, height=32, width=32, progress=False)


def _interrupt_writer_at(monkeypatch, scene: int):
    real = SyntheticDataset.frame

    def frame(self, i, k):
        if i == scene and k == 1:
            raise KeyboardInterrupt
        return real(self, i, k)
    monkeypatch.setattr(SyntheticDataset, "frame", frame)


def test_an_interrupted_synthetic_write_is_refused_on_read(tmp_path, monkeypatch):
    out = tmp_path / "syn"
    _interrupt_writer_at(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):
        write_sequences(out, **SYN)
    assert (out / "seq-01").is_dir()  # one complete sequence folder on disk
    for kw in ({}, {"split": "train"}):
        with pytest.raises(ValueError, match=r"incomplete.*--overwrite"):
            SevenScenesDataset(out, height=32, width=32, **kw)
    with pytest.raises(ValueError, match="incomplete"):
        SevenScenesDataset([out / "seq-01"], height=32, width=32)
    monkeypatch.undo()
    write_sequences(out, overwrite=True, **SYN)
    assert len(SevenScenesDataset(out, height=32, width=32).sequences) == 3
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == []


def test_an_interrupted_overwrite_is_refused_on_read_not_mixed_with_the_old_write(tmp_path, monkeypatch):
    out = tmp_path / "syn"
    write_sequences(out, **SYN)
    _interrupt_writer_at(monkeypatch, 1)
    with pytest.raises(KeyboardInterrupt):  # seq-01 is new (64x64), seq-02 and seq-03 still the old 32x32 ones
        write_sequences(out, **{**SYN, "height": 64, "width": 64, "overwrite": True})
    with pytest.raises(ValueError, match="incomplete"):
        SevenScenesDataset(out, height=32, width=32)


def test_the_manifest_is_written_last_and_lists_the_write(tmp_path):
    out = tmp_path / "syn"
    write_sequences(out, mode="driving", **SYN)
    m = json.loads((out / "synthetic.json").read_text())
    assert (m["mode"], m["height"], m["width"], sorted(m["sequences"])) == ("driving", 32, 32,
                                                                          ["seq-01", "seq-02", "seq-03"])
    assert os.path.getmtime(out / "synthetic.json") >= os.path.getmtime(out / "TrainSplit.txt")


def test_overwrite_with_fewer_scenes_removes_only_its_own_stale_sequences(tmp_path):
    out = tmp_path / "syn"
    write_sequences(out, **SYN)
    write_sequences(out, **{**SYN, "num_scenes": 1, "height": 64, "width": 64, "overwrite": True})
    assert sorted(p.name for p in out.glob("seq-*")) == ["seq-01"]
    ds = SevenScenesDataset(out, height=64, width=64)
    assert [s.extra["size"] for s in ds.sequences] == [(64, 64)]
    assert json.loads((out / "synthetic.json").read_text())["num_scenes"] == 1
    mine = out / "seq-07"  # not the writer's: kept, and a read of every seq-* folder says it is foreign
    shutil.copytree(out / "seq-01", mine)
    write_sequences(out, **{**SYN, "num_scenes": 1, "overwrite": True})
    assert mine.is_dir()
    with pytest.raises(ValueError, match=r"seq-07.*not listed in .*synthetic\.json"):
        SevenScenesDataset(out, height=32, width=32)
    assert len(SevenScenesDataset(out, split="train", height=32, width=32).sequences) == 1


def test_make_synthetic_interrupt_message_says_the_folder_is_marked_incomplete(tmp_path, monkeypatch, capsys):
    import importlib.util
    path = Path(__file__).resolve().parent.parent / "data_scripts" / "make_synthetic.py"
    spec = importlib.util.spec_from_file_location("make_synthetic", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    _interrupt_writer_at(monkeypatch, 0)
    with pytest.raises(SystemExit) as e:
        mod.cli(["--out", str(tmp_path / "o"), "--scenes", "2", "--frames", "3", "--height", "32", "--width", "32",
                 "--quiet"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 130 and len(err.splitlines()) == 1 and "incomplete" in err and "--overwrite" in err


# --- 3. one line, non-zero exit, and a failed start keeps the run's config.yaml ---------------------------------------

def test_a_yaml_syntax_error_in_a_config_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  lr: [1e-4\n  batch_size: 2\n")
    assert train_main(["--config", str(bad), "--out", str(tmp_path / "run")]) == 2
    line = _one_error_line(capsys)
    assert "bad.yaml" in line and "line" in line and "YAML" in line
    assert not (tmp_path / "run").exists()


def test_a_yaml_syntax_error_in_a_set_value_is_one_line(tmp_path, capsys):
    assert train_main(["--preset", "full", "--out", str(tmp_path / "run"), "--set", "train.lr_decay_epochs=[1"]) == 2
    assert "train.lr_decay_epochs" in _one_error_line(capsys)


@pytest.mark.parametrize("verb", ["train", "predict", "evaluate"])
def test_an_unwritable_out_is_one_line_and_exit_2(tmp_path, capsys, verb, ckpt):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    out = str(a_file / "out")
    if verb == "train":
        code = train_main(["--preset", "full", "--out", out, "--set", *_set()])
    elif verb == "predict":
        img = tmp_path / "x.png"
        import cv2
        import numpy as np
        cv2.imwrite(str(img), np.zeros((8, 8, 3), np.uint8))
        code = predict.main([str(img), "--checkpoint", str(ckpt), "--out", out])
    else:
        code = evaluate.main(["--checkpoint", str(ckpt), "--max-samples", "1", "--out", out])
    assert code == 2
    line = _one_error_line(capsys)
    assert "a_file" in line and "write" in line
    assert a_file.read_text() == "not a folder"


def test_a_failed_start_keeps_the_runs_config_yaml_and_log(tmp_path, capsys):
    run = tmp_path / "run"
    train(_cfg(tmp_path), progress=False)
    config, log = (run / "config.yaml").read_text(), (run / "log.csv").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text("train: {lr: [\n")
    starts = [["--preset", "full", "--set", *_set(**{"train.batch_size": 0})],  # a bad value
              ["--config", str(bad)],  # a broken config file
              ["--preset", "full", "--no-resume", "--set", *_set(**{"train.batch_size": 64})],  # fails at the data
              ["--preset", "full", "--no-resume", "--set", *_set(**{"train.init_from": str(tmp_path / "none.pt")})]]
    for argv in starts:
        assert train_main([*argv, "--out", str(run)]) == 2, argv
        _one_error_line(capsys)
        assert (run / "config.yaml").read_text() == config, argv
        assert (run / "log.csv").read_text() == log, argv
    (run / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")  # a live run holds the folder
    assert train_main(["--preset", "full", "--no-resume", "--out", str(run), "--set", *_set()]) == 2
    assert (run / "config.yaml").read_text() == config and load_checkpoint(run / "last.pt")["step"] == 2


# --- 4. temporary files of a killed save are removed at the next start ------------------------------------------------

STALE = [".last.pt.k3j_9xq2.tmp", ".step_000002.pt.abcdefgh.tmp", ".config.yaml.tmp", "log.csv.tmp"]
NOT_OURS = [".notes.tmp", "mine.tmp", ".last.pt.bak", ".last.pt.toolongname.tmp", ".data.json.abcdefgh.tmp"]


def test_stale_temporary_files_of_a_killed_save_are_removed_at_the_next_start(tmp_path, capsys):
    run = tmp_path / "run"
    train(_cfg(tmp_path), progress=False)
    for name in STALE + NOT_OURS:
        (run / name).write_bytes(b"x")
    (run / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")  # a live run: its files are left alone
    with pytest.raises(ValueError, match="in use"):
        train(_cfg(tmp_path, **{"train.max_steps": 3}), progress=False)
    assert all((run / n).exists() for n in STALE)
    (run / ".lock").unlink()
    capsys.readouterr()
    train(_cfg(tmp_path, **{"train.max_steps": 3}), progress=False)
    assert not any((run / n).exists() for n in STALE)
    assert all((run / n).read_bytes() == b"x" for n in NOT_OURS)
    notes = [ln for ln in capsys.readouterr().err.splitlines() if "stale" in ln]
    assert len(notes) == 1 and str(len(STALE)) in notes[0]


# --- 5. evaluate writes under the working directory, and refuses a negative sample count -----------------------------

@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    d = tmp_path_factory.mktemp("pkg") / "mymodel"
    cfg = resolve("full", overrides={"model.width": 8, "data.height": 64, "data.width": 64, "data.num_scenes": 1,
                                     "data.frames_per_scene": 5, "data.val_scenes": 1})
    torch.manual_seed(0)
    save_checkpoint(d / "last.pt", build_model(cfg), cfg, step=3)
    return d / "last.pt"


def test_evaluate_without_out_writes_under_the_working_directory(ckpt, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert evaluate.main(["--checkpoint", str(ckpt), "--max-samples", "1", "--figures", "0"]) == 0
    assert sorted(p.name for p in ckpt.parent.iterdir()) == ["last.pt"]  # nothing beside the checkpoint
    assert (tmp_path / "runs" / "eval" / "mymodel" / "metrics.json").is_file()
    assert f"wrote {Path('runs') / 'eval' / 'mymodel' / 'metrics.json'}" in capsys.readouterr().out


@pytest.mark.parametrize("flag", ["--max-samples", "--figures"])
def test_evaluate_refuses_a_negative_count(ckpt, tmp_path, capsys, flag):
    assert evaluate.main(["--checkpoint", str(ckpt), flag, "-1", "--out", str(tmp_path / "e")]) == 2
    assert flag in _one_error_line(capsys)
    assert not (tmp_path / "e").exists()


# --- 6. Ctrl-C in the demo: exit 130, nothing evaluated --------------------------------------------------------------

@pytest.mark.parametrize("when", ["training", "data"])
def test_ctrl_c_in_the_demo_exits_130_without_evaluating(tmp_path, monkeypatch, capsys, when):
    evaluated = []

    def fake_data(cfg, split):
        if when == "data":
            raise KeyboardInterrupt
        return "test set"

    def fake_train(cfg, **kw):
        return {"step": 3, "epoch": 0, "stopped": "interrupted", "checkpoint": cfg.train.out_dir + "/last.pt",
                "seconds": 1.0, "model": torch.nn.Identity()}
    monkeypatch.setattr(demo, "make_dataset", fake_data)
    monkeypatch.setattr(demo, "train", fake_train)
    monkeypatch.setattr(demo, "evaluate_depth_model", lambda *a, **k: evaluated.append(1))
    try:
        code = demo.main(["--out", str(tmp_path / "d"), "--minutes", "0.01", "--from-scratch"])
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C escaped demo.main (a traceback)")
    assert code == 130
    err = capsys.readouterr().err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("demo: interrupted")]
    assert not evaluated and "Traceback" not in err and len(lines) == 1
    assert not (tmp_path / "d" / "metrics.json").exists()


# --- 7. the shipped logs hold every step once -------------------------------------------------------------------------

@pytest.mark.parametrize("log", sorted(str(p.relative_to(CHECKPOINTS)) for p in CHECKPOINTS.glob("*/log*.csv")))
def test_every_shipped_log_has_strictly_increasing_steps(log):
    with open(CHECKPOINTS / log, newline="") as f:
        rows = list(csv.DictReader(f))
    steps = [float(r["step"]) for r in rows]
    assert steps == sorted(steps), "steps go back (a resumed run's replayed rows)"
    for split in {r.get("split", "train") for r in rows}:  # the scale stage's log has one split, no column
        s = [float(r["step"]) for r in rows if r.get("split", "train") == split]
        assert all(b > a for a, b in zip(s, s[1:])), f"{split} steps not strictly increasing"

"""Nothing lost (issue 30, round 3): own_room, predict, evaluate, train's config and the course under bad input,
interrupts and full disks. One test per probe of the issue, in its order (B1-B12: silent wrong result, lost work or
a crash on valid input; P: poor), so the next probe starts from this table. Tiny inputs in tmp_path, one thread."""
import errno
import json
import os
import shutil

import cv2
import numpy as np
import pytest
import torch

from mi_lib.data import footage as fm
from mi_lib.experiments import own_room
from mi_lib.evaluate import predict
from mi_lib.data.synthetic.render import default_intrinsics, render_frame
from mi_lib.data.synthetic.scene import make_scene
from mi_lib.data.synthetic.trajectory import make_trajectory

H, W = 96, 128
FAST = ["--steps", "1", "--size", "64x96", "--minutes", "0"]


def _err_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("error:")]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


@pytest.fixture(scope="module")
def frames():
    """9 frames (96x128 uint8 RGB) of a camera moving sideways 3 cm per frame through a synthetic room."""
    scene = make_scene(1, 0.3)
    P0 = make_trajectory(scene, "handheld", 2, seed=1, stride=1, trans_per_frame=0.01).poses[0]
    out, K = [], default_intrinsics(H, W)
    for k in range(9):
        P = P0.copy()
        P[:3, 3] = P0[:3, 3] + 0.03 * k * P0[:3, 0]
        out.append((np.clip(render_frame(scene, P, K, H, W)["rgb"], 0, 1) * 255).astype(np.uint8))
    return out


def write_images(folder, images, ext=".png"):
    folder.mkdir(parents=True, exist_ok=True)
    for k, rgb in enumerate(images):
        cv2.imwrite(str(folder / f"img{k:03d}{ext}"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return folder


@pytest.fixture(scope="module")
def finished(frames, tmp_path_factory):
    """(input folder, a finished own_room --out) made once; tests copy the run (``run_copy``)."""
    d = tmp_path_factory.mktemp("finished")
    src = write_images(d / "clip", frames)
    assert own_room.main([str(src), "--out", str(d / "room"), *FAST]) == 0
    return src, d / "room"


def run_copy(finished, tmp_path):
    out = tmp_path / "room"
    shutil.copytree(finished[1], out)
    return out


def snapshot(folder) -> dict:
    """{relative path: bytes} of every file under ``folder``."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------------------------- own_room
@pytest.mark.parametrize("force, rc", [(False, 3), (True, 0)])
def test_b1_footage_without_motion_exits_3_with_a_report_or_trains_with_force(frames, tmp_path, capsys, force, rc):
    still = write_images(tmp_path / "still", [frames[0]] * 20)
    out = tmp_path / "out"
    assert own_room.main([str(still), "--out", str(out), *FAST, *(["--force"] if force else [])]) == rc
    assert "Traceback" not in capsys.readouterr().err
    r = json.loads((out / "report.json").read_text())
    assert r["below_floor"] and r["parallax_px"] < fm.PARALLAX_FLOOR_PX
    assert ("training" in r) == force


def test_b2_a_duplicated_frame_is_measured_as_no_motion_not_a_crash(frames):
    K = default_intrinsics(H, W)
    m = fm.pair_motion(frames[3], frames[3], K)
    assert m is not None and m["parallax_px"] == 0.0 and m["rotation_deg"] == 0.0
    clip = frames[:5] + [frames[4]] + frames[5:]  # one frame twice, as phone videos do
    rows = fm.measure_motion(lambda i: clip[i], len(clip), K, progress=False)
    assert all(r["pairs"] > 0 for r in rows)


def test_b3_ctrl_c_at_the_first_step_keeps_the_finished_run_and_says_interrupted(finished, tmp_path, capsys,
                                                                                  monkeypatch):
    out = run_copy(finished, tmp_path)
    before = snapshot(out)

    def interrupt(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr("mi_lib.train.loop.train_step", interrupt)
    assert own_room.main([str(finished[0]), "--out", str(out), "--overwrite", *FAST]) == 130
    err = capsys.readouterr().err
    assert "interrupted" in err and "Traceback" not in err and "error:" not in err
    assert snapshot(out) == before  # the earlier run whole: report, room.ply, depth/, train/log.csv
    assert not [p for p in tmp_path.iterdir() if p.name != "room"]  # no staging folder left beside it


def test_p_ctrl_c_during_training_writes_no_done_report(frames, tmp_path, capsys, monkeypatch):
    from mi_lib.train import loop as train_mod
    calls = []
    real = train_mod.train_step

    def second_step_interrupts(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)
    monkeypatch.setattr("mi_lib.train.loop.train_step", second_step_interrupts)
    out = tmp_path / "out"
    args = [str(write_images(tmp_path / "clip", frames)), "--out", str(out), "--steps", "3", "--size", "64x96"]
    assert own_room.main(args) == 130
    assert "interrupted at step 1" in capsys.readouterr().err
    assert not (out / "report.json").exists()


@pytest.mark.parametrize("spec, what", [("inf,inf,64,48", "finite"), ("nan,100,64,48", "finite"),
                                        ("1e-9,1e-9,64,48", "field of view"), ("1e12,1e12,64,48", "field of view")])
def test_b4_non_finite_or_extreme_intrinsics_are_refused_before_writing(frames, tmp_path, capsys, spec, what):
    clip = write_images(tmp_path / "clip", frames)
    assert own_room.main([str(clip), "--out", str(tmp_path / "out"), "--intrinsics", spec, *FAST]) == 2
    line = _err_line(capsys)
    assert what in line and "intrinsics" in line
    assert not (tmp_path / "out").exists()


def test_b5_no_motion_into_a_finished_run_is_refused_and_keeps_it(finished, frames, tmp_path, capsys):
    out = run_copy(finished, tmp_path)
    before = snapshot(out)
    still = write_images(tmp_path / "still", [frames[0]] * 9)
    assert own_room.main([str(still), "--out", str(out), *FAST]) == 2
    assert "--overwrite" in _err_line(capsys)
    assert snapshot(out) == before


def test_b5_overwrite_replaces_the_whole_run_so_the_folder_holds_exactly_one(finished, frames, tmp_path):
    out = run_copy(finished, tmp_path)
    still = write_images(tmp_path / "still", [frames[0]] * 9)
    assert own_room.main([str(still), "--out", str(out), "--overwrite", *FAST]) == 3
    assert sorted(p.name for p in out.iterdir()) == ["report.json", "report.md"]
    assert json.loads((out / "report.json").read_text())["input"] == str(still)


def test_a_rerun_with_overwrite_replaces_a_finished_run(finished, tmp_path):
    out = run_copy(finished, tmp_path)
    (out / "depth" / "stray_depth.png").write_bytes(b"of the earlier run")
    assert own_room.main([str(finished[0]), "--out", str(out), "--overwrite", *FAST]) == 0
    assert not (out / "depth" / "stray_depth.png").exists() and (out / "report.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name != "room"]


def test_b6_export_into_a_shipped_checkpoint_is_refused_before_training(finished, tmp_path, capsys):
    from mi_lib.checkpoint import shipped_checkpoint
    shipped = shipped_checkpoint("full").parent
    before = snapshot(shipped)
    rc = own_room.main([str(finished[0]), "--out", str(tmp_path / "out"), "--export", str(shipped), *FAST])
    assert rc == 2 and "shipped" in _err_line(capsys)
    assert snapshot(shipped) == before and not (tmp_path / "out").exists()


def test_b6_export_checkpoint_refuses_a_shipped_folder(tiny_ckpt):
    from mi_lib.checkpoint import export_checkpoint, shipped_checkpoint
    with pytest.raises(ValueError, match="shipped"):
        export_checkpoint(tiny_ckpt, shipped_checkpoint("rp").parent)


def test_p_out_equal_to_the_input_folder_is_refused(frames, tmp_path, capsys):
    clip = write_images(tmp_path / "clip", frames)
    assert own_room.main([str(clip), "--out", str(clip), *FAST]) == 2
    assert "input" in _err_line(capsys)
    assert sorted(p.name for p in clip.iterdir()) == [f"img{k:03d}.png" for k in range(9)]


def test_p_own_room_refuses_an_out_in_use_by_a_training_run(finished, tmp_path, capsys):
    import socket
    out = run_copy(finished, tmp_path)
    (out / "train" / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")  # a live run's lock
    before = snapshot(out)
    assert own_room.main([str(finished[0]), "--out", str(out), "--overwrite", *FAST]) == 2
    assert "in use" in _err_line(capsys)
    assert snapshot(out) == before


def test_p_an_8_bit_depth_png_in_a_tum_folder_is_refused_before_training(tmp_path, capsys):
    from test_real_formats import make_tum
    seq = tmp_path / "seq"
    make_tum(seq, depth_value=50, depth_dtype=np.uint8)
    assert own_room.main([str(seq), "--out", str(tmp_path / "out"), *FAST]) == 2
    assert "16-bit" in _err_line(capsys)
    assert not (tmp_path / "out").exists()


def test_p_a_full_disk_is_one_line_naming_the_file_and_keeps_nothing_half_written(frames, tmp_path, capsys,
                                                                                 monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr("mi_lib.checkpoint.torch.save", full)
    out = tmp_path / "out"
    assert own_room.main([str(write_images(tmp_path / "clip", frames)), "--out", str(out), *FAST]) == 2
    line = _err_line(capsys)
    assert "disk full writing" in line and "last.pt" in line
    assert not (out / "report.json").exists()
    assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name]


# -------------------------------------------------------------------------------------------- checkpoints, predict
def _ckpt_with(tiny_ckpt, path, **changes):
    """A copy of the tiny checkpoint with ``changes`` (``model``: a function of the state dict)."""
    ckpt = torch.load(tiny_ckpt, weights_only=True)
    if "model" in changes:
        ckpt["model"] = changes.pop("model")(ckpt["model"])
    ckpt.update(changes)
    torch.save(ckpt, path)
    return path


def _nan_weights(state):
    return {k: torch.full_like(v, float("nan")) if v.is_floating_point() else v for k, v in state.items()}


@pytest.fixture()
def pics(frames, tmp_path):
    return write_images(tmp_path / "pics", frames[:3])


def test_b7_predict_refuses_a_damaged_jpeg_before_writing_any_map(frames, tmp_path, tiny_ckpt, capsys):
    folder = write_images(tmp_path / "pics", frames[:3], ".jpg")
    bad = folder / "img002.jpg"
    bad.write_bytes(bad.read_bytes()[: bad.stat().st_size // 2])  # cut short: libjpeg decodes a grey half
    out = tmp_path / "out"
    assert predict.main([str(folder), "--checkpoint", str(tiny_ckpt), "--out", str(out)]) == 2
    assert "img002.jpg" in _err_line(capsys)
    assert not out.exists() or not list(out.iterdir())  # checked before the first map (P: as it went)


def test_b8_predict_refuses_a_checkpoint_with_nan_weights(pics, tmp_path, tiny_ckpt, capsys):
    ckpt = _ckpt_with(tiny_ckpt, tmp_path / "nan.pt", model=_nan_weights)
    assert predict.main([str(pics), "--checkpoint", str(ckpt), "--out", str(tmp_path / "out")]) == 2
    assert "NaN" in _err_line(capsys)
    assert not (tmp_path / "out").exists()


def test_b8_predict_refuses_to_write_a_non_finite_depth_map(pics, tmp_path, tiny_ckpt, monkeypatch):
    from mi_lib.checkpoint import load_model
    model, cfg = load_model(tiny_ckpt)
    monkeypatch.setattr(model, "predict_depth", lambda x: torch.full((1, 1, 64, 64), float("nan")))
    with pytest.raises(ValueError, match="NaN or inf"):
        predict.predict_path(model, pics, tmp_path / "out", 64, 64, progress=False)
    assert not list((tmp_path / "out").glob("*_depth.*"))


def test_b9_predict_refuses_an_out_that_is_the_input_folder(pics, tiny_ckpt, capsys):
    assert predict.main([str(pics), "--checkpoint", str(tiny_ckpt), "--out", str(pics)]) == 2
    assert "input" in _err_line(capsys)
    assert sorted(p.name for p in pics.iterdir()) == ["img000.png", "img001.png", "img002.png"]


def test_b10_a_checkpoint_of_a_future_format_is_refused_at_load(tmp_path, tiny_ckpt):
    from mi_lib.checkpoint import CheckpointError, load_model
    ckpt = _ckpt_with(tiny_ckpt, tmp_path / "future.pt", format="mi_lib-2")
    with pytest.raises(CheckpointError, match="mi_lib-2.*newer"):
        load_model(ckpt)
    odd = _ckpt_with(tiny_ckpt, tmp_path / "odd.pt", format="other-1")
    with pytest.raises(CheckpointError, match="other-1"):
        load_model(odd)


def test_p_evaluate_with_nan_weights_names_the_weights(tmp_path, tiny_ckpt, capsys):
    from mi_lib.evaluate import protocols as evaluate
    ckpt = _ckpt_with(tiny_ckpt, tmp_path / "nan.pt", model=_nan_weights)
    assert evaluate.main(["--checkpoint", str(ckpt), "--out", str(tmp_path / "ev")]) == 2
    line = _err_line(capsys)
    assert "NaN" in line and "median" not in line


def test_p_a_text_file_as_checkpoint_says_it_is_not_one(tmp_path):
    from mi_lib.checkpoint import CheckpointError, load_checkpoint
    path = tmp_path / "notes.pt"
    path.write_text("epoch 3: loss 0.12\n")
    with pytest.raises(CheckpointError, match=r"not a PyTorch checkpoint"):
        load_checkpoint(path)


def test_p_a_full_disk_in_predict_names_the_file_and_leaves_no_temporary_file(pics, tmp_path, tiny_ckpt, capsys,
                                                                              monkeypatch):
    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr("mi_lib.evaluate.predict.np.save", full)
    out = tmp_path / "out"
    assert predict.main([str(pics), "--checkpoint", str(tiny_ckpt), "--out", str(out)]) == 2
    line = _err_line(capsys)
    assert "disk full writing" in line and "img000_depth.npy" in line
    assert not [p for p in out.iterdir() if "tmp" in p.name]


def test_p_predict_bounds_the_size_of_a_big_image_and_writes_float32(tmp_path, tiny_ckpt):
    from mi_lib.checkpoint import load_model
    model, _ = load_model(tiny_ckpt)
    big = tmp_path / "big"
    big.mkdir()
    cv2.imwrite(str(big / "huge.png"), np.full((3000, 4000, 3), 128, np.uint8))
    assert predict.predict_path(model, big, tmp_path / "out", 64, 64, progress=False) == 1
    depth = np.load(tmp_path / "out" / "huge_depth.npy")
    assert depth.dtype == np.float32 and max(depth.shape) == predict.MAX_OUTPUT_SIDE
    assert depth.shape[1] / depth.shape[0] == pytest.approx(4 / 3, rel=0.01)
    assert cv2.imread(str(tmp_path / "out" / "huge_depth.png")).shape[:2] == depth.shape


@pytest.mark.parametrize("ext", [".m4v", ".mpg", ".mpeg"])
def test_p_predict_reads_the_videos_own_room_reads(frames, tmp_path, tiny_ckpt, ext):
    from mi_lib.data.folder import VIDEO_EXTS
    from mi_lib.checkpoint import load_model
    avi, path = tmp_path / "clip.avi", tmp_path / f"clip{ext}"
    writer = cv2.VideoWriter(str(avi), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    if not writer.isOpened():
        pytest.skip("no MJPG encoder")
    for rgb in frames[:2]:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    avi.rename(path)  # the decoder goes by the content; the name is what predict looked at
    assert ext in VIDEO_EXTS
    model, _ = load_model(tiny_ckpt)
    assert predict.predict_path(model, path, tmp_path / "out", 64, 64, progress=False) == 2


def test_p_outputs_are_readable_by_the_others_sharing_the_folder(pics, tmp_path, tiny_ckpt):
    from mi_lib.data.io import write_text
    assert predict.main([str(pics), "--checkpoint", str(tiny_ckpt), "--out", str(tmp_path / "out")]) == 0
    write_text(tmp_path / "out" / "note.txt", "x")
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "out").iterdir()}
    umask = os.umask(0)
    os.umask(umask)
    assert set(modes.values()) == {0o666 & ~umask}, modes


# --------------------------------------------------------------------------------------------- config, course, CLIs
@pytest.mark.parametrize("item", ["train.max_steps=true", "train.batch_size=false", "train.lr=true"])
def test_b11_a_boolean_for_a_number_key_is_refused(item):
    from mi_lib.config.loading import resolve
    with pytest.raises(ValueError, match="expects a"):
        resolve("full", overrides=[item])


@pytest.mark.parametrize("item, what", [("model.frame_ids=[0,0,0]", "frame_ids"), ("model.frame_ids=[1,0,-1]",
                                        "frame_ids"), ("model.scales=[]", "scales"), ("model.scales=[0,7]", "scales")])
def test_p_bad_frame_ids_or_scales_are_refused_before_writing(tmp_path, capsys, item, what):
    from mi_lib.train.loop import main as train_main
    out = tmp_path / "run"
    assert train_main(["--preset", "full", "--out", str(out), "--set", item]) == 2
    assert what in _err_line(capsys)
    assert not out.exists()


def _edition(tmp_path):
    from mi_lib.lessons.course import write_student_edition
    src = tmp_path / "course"
    src.mkdir()
    nb = {"cells": [{"cell_type": "code", "metadata": {}, "source": "x = 1\n", "outputs": [],
                     "execution_count": None}], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    (src / "01_a.ipynb").write_text(json.dumps(nb))
    return src, write_student_edition


def test_b12_the_student_edition_never_overwrites_a_students_answers(tmp_path):
    src, write = _edition(tmp_path)
    out = tmp_path / "student"
    [path] = write(src, out)
    write(src, out)  # unchanged since written: rewritten
    path.write_text(path.read_text().replace("x = 1", "x = 42  # my answer"))
    with pytest.raises(ValueError, match="answers.*01_a.ipynb"):
        write(src, out)
    assert "my answer" in path.read_text()


def test_b12_the_course_cli_says_so_in_one_line(tmp_path, capsys):
    from mi_lib.lessons import course
    src, write = _edition(tmp_path)
    out = tmp_path / "student"
    [path] = write(src, out)
    path.write_text(path.read_text().replace("x = 1", "x = 42"))
    assert course.main(["student", "--src", str(src), "--out", str(out)]) == 2
    assert "01_a.ipynb" in _err_line(capsys) and "x = 42" in path.read_text()


def test_p_ablation_with_an_unknown_preset_is_one_line(tmp_path, capsys):
    from mi_lib.experiments import ablation
    assert ablation.main(["--presets", "bogus", "--out", str(tmp_path / "ab"), "--steps", "1"]) == 2
    assert "bogus" in _err_line(capsys)
    assert not (tmp_path / "ab").exists()


@pytest.mark.parametrize("module", ["experiments.own_room", "evaluate.predict", "train.loop", "evaluate.protocols"])
def test_p_help_describes_the_command_in_whole_sentences(module, capsys):
    import importlib
    mod = importlib.import_module(f"mi_lib.{module}")
    with pytest.raises(SystemExit):
        mod.main(["--help"])
    out = capsys.readouterr().out
    desc = " ".join(out.split("\n\n")[1].split())  # the paragraph after the usage
    assert desc.endswith((".", ")", ":")), desc


def test_p_a_training_run_started_into_out_meanwhile_is_not_deleted_by_the_swap(tmp_path):
    import socket
    from mi_lib.experiments.run_folder import staged_run
    out = tmp_path / "room"
    with pytest.raises(ValueError, match="in use"):
        with staged_run(out, lock_subdirs=("train",)) as stage:
            (stage / "report.json").write_text("{}")
            (out / "train").mkdir()  # mi_lib.train --out room/train, started while own_room ran
            (out / "train" / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")
            (out / "train" / "last.pt").write_bytes(b"its checkpoint")
    assert (out / "train" / "last.pt").read_bytes() == b"its checkpoint" and not (out / "report.json").exists()


def _damage_mid_stream(path):
    """Overwrite 40 bytes half-way through a JPEG's scan data with noise: header and end marker stay, so the file
    is whole by its bytes, and OpenCV decodes it with smeared blocks and only libjpeg's warning on stderr."""
    b = bytearray(path.read_bytes())
    sos = b.rfind(b"\xff\xda")
    mid = (sos + len(b)) // 2
    b[mid:mid + 40] = np.random.default_rng(0).integers(0, 255, 40, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(b))


def test_p_own_room_refuses_a_jpeg_damaged_mid_stream_before_training(frames, tmp_path, capsys):
    folder = write_images(tmp_path / "clip", frames, ".jpg")
    _damage_mid_stream(folder / "img004.jpg")
    assert cv2.imread(str(folder / "img004.jpg")) is not None  # OpenCV alone would train on it
    assert own_room.main([str(folder), "--out", str(tmp_path / "room"), *FAST]) == 2
    line = _err_line(capsys)
    assert "img004.jpg" in line and "damaged" in line and "Corrupt JPEG" in line
    assert not (tmp_path / "room").exists()


def test_p_predict_refuses_a_jpeg_damaged_mid_stream_before_writing_any_map(frames, tmp_path, tiny_ckpt, capsys):
    folder = write_images(tmp_path / "pics", frames[:3], ".jpg")
    _damage_mid_stream(folder / "img001.jpg")
    out = tmp_path / "out"
    assert predict.main([str(folder), "--checkpoint", str(tiny_ckpt), "--out", str(out)]) == 2
    assert "img001.jpg" in _err_line(capsys)
    assert not out.exists() or not list(out.iterdir())


def test_p_clean_jpegs_pass_the_damage_check(frames, tmp_path):
    from mi_lib.data.image_files import jpeg_damage
    folder = write_images(tmp_path / "ok", frames[:2], ".jpg")
    assert all(jpeg_damage(p) is None for p in sorted(folder.iterdir()))
    assert jpeg_damage(write_images(tmp_path / "png", frames[:1]) / "img000.png") is None  # not a JPEG


def test_p_a_diverging_run_names_the_step_and_the_divergence(tmp_path, capsys):
    """A learning rate far too high: the weights stay finite after step 1 but the next forward pass overflows to
    inf depth. The message says the run diverged at that step (not only "depth must be finite")."""
    from mi_lib.train.loop import main as train_main
    args = ["--preset", "full,tiny", "--set", "data.height=64", "data.width=64", "data.num_scenes=2",
            "data.frames_per_scene=6", "train.batch_size=2", "train.max_steps=30", "train.lr=1e6", "model.width=8",
            f"train.out_dir={tmp_path / 'run'}"]
    assert train_main(args) == 2
    line = _err_line(capsys)
    assert "diverged at step 2" in line and "learning rate" in line and "non-finite" in line, line


@pytest.mark.parametrize("new_column", [False, True])
def test_p_a_full_disk_while_logging_names_the_log_and_leaves_no_half_row(tmp_path, monkeypatch, new_column):
    """log.csv is appended a row at a time (rewritten when a column appears): a full disk part-way through a row is
    'disk full writing .../log.csv', and the log keeps its earlier rows whole, with no temporary file left."""
    import csv

    from mi_lib.train.log import MetricsLog, read_log
    log = MetricsLog(tmp_path / "log.csv")
    log.write(step=1, loss=0.5)
    real = csv.DictWriter.writerow

    def full(self, row):
        self.writer.writerow([str(v)[:2] for v in row.values()][:1])  # part of a row reaches the file
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(csv.DictWriter, "writerow", full)
    monkeypatch.setattr(csv.DictWriter, "writerows", lambda self, rows: [full(self, r) for r in rows])
    with pytest.raises(OSError, match=r"disk full writing .*log\.csv"):
        log.write(step=2, loss=0.4, **({"lr": 1e-4} if new_column else {}))
    monkeypatch.setattr(csv.DictWriter, "writerow", real)
    assert read_log(tmp_path / "log.csv") == [{"step": 1, "loss": 0.5}]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def test_p_train_refuses_an_out_dir_in_a_shipped_model(tmp_path, capsys):
    """The shipped models are what predict, the demo and the notebooks load: training into one is refused before
    anything is written (a new folder beside them stays allowed, that is how a model is shipped)."""
    from mi_lib.checkpoint import SHIPPED_ROOT
    from mi_lib.train.loop import main as train_main
    before = {p: p.stat().st_mtime_ns for p in (SHIPPED_ROOT / "full").iterdir()}
    assert train_main(["--preset", "full,tiny", "--out", str(SHIPPED_ROOT / "full"), "--set",
                       "train.max_steps=1"]) == 2
    assert "shipped model" in _err_line(capsys)
    assert {p: p.stat().st_mtime_ns for p in (SHIPPED_ROOT / "full").iterdir()} == before

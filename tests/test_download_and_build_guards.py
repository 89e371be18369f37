"""The last items of "no run, log or dataset is ever silently overwritten, mixed, deleted or built wrong": the
downloader (a folder as destination, no message naming a missing ``.part``, a truncated or corrupt download never
kept as complete), Ctrl-C while the dataset is built, messages that name the right thing (``data.val_scenes``, an
empty or foreign checkpoint), corrupt frames refused at dataset construction, and an unfinished synthetic write
refused by ``--data rgbd``."""
import argparse
import hashlib
import http.server
import importlib.util
import os
import socket
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from mi_lib.checkpoint import CheckpointError, load_checkpoint
from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data.folder import FolderDataset
from mi_lib.data.rgbd import RGBDDataset
from mi_lib.data.layout import SYNTHETIC_INCOMPLETE
from mi_lib.train.loop import main as train_main

SCRIPTS = Path(__file__).resolve().parent.parent / "data_scripts"
TINY = {"data.height": 64, "data.width": 64, "data.num_scenes": 2, "data.frames_per_scene": 6, "data.val_scenes": 1,
        "train.batch_size": 2, "train.log_every": 1, "train.ckpt_every": 1000, "model.width": 8, "train.threads": 1,
        "train.val_every": -1, "train.max_steps": 2}


def _set(**kw):
    return [f"{k}={v}" for k, v in {**TINY, **kw}.items()]


def _one_error_line(err: str) -> str:
    """The one line of ``err`` (progress-bar lines aside); no traceback."""
    lines = [ln for ln in err.replace("\r", "\n").splitlines()
             if ln.strip() and "B/s]" not in ln and not ln.startswith("retry ")]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ------------------------------------------------------------------------------------------------------ downloader
def _download_script():
    spec = importlib.util.spec_from_file_location("_ds_download_extra", SCRIPTS / "download.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def dl(monkeypatch):
    mod = _download_script()
    monkeypatch.setattr(mod.time, "sleep", lambda s: None)  # the retries' back-off
    return mod


@pytest.fixture
def server():
    """Loopback server: ``/full`` the whole payload, ``/ranged`` the same with Range support, ``/short`` announces
    it all (Content-Length) but sends half (also for a Range request) and closes, ``/nolength`` sends half with no
    Content-Length."""
    payload = os.urandom(200_000)

    class H(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            data = payload
            if self.path == "/full":
                self.send_response(200)
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)
            elif self.path == "/short":
                self.send_response(200)  # a Range request is answered like a server without Range support
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data[:len(data) // 2])
            elif self.path == "/ranged":  # honours Range; 416 with the file's size past its end
                start = int((self.headers.get("Range") or "bytes=0-").split("=")[1].split("-")[0])
                if start >= len(data):
                    self.send_response(416)
                    self.send_header("Content-Range", f"bytes */{len(data)}")
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                self.send_response(206 if start else 200)
                if start:
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                self.send_header("Content-Length", str(len(data) - start))
                self.end_headers()
                self.wfile.write(data[start:])
            elif self.path == "/nolength":
                self.send_response(200)
                self.end_headers()
                self.wfile.write(data[:len(data) // 2])
            else:
                self.send_error(404)

        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), H)
    th = threading.Thread(target=httpd.serve_forever, daemon=True)
    th.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}", payload
    httpd.shutdown()
    httpd.server_close()


def _main(argv) -> int:
    try:
        return train_main(argv)
    except KeyboardInterrupt:
        pytest.fail("the KeyboardInterrupt escaped train.main (a traceback, not one line)")


def _cli(dl, argv, capsys) -> tuple[int, str]:
    with pytest.raises(SystemExit) as e:
        dl.cli(lambda: dl._main(argv))
    return e.value.code, capsys.readouterr().err


def test_download_to_a_folder_is_one_line_and_exit_2(dl, server, tmp_path, capsys):
    url, _ = server
    folder = tmp_path / "data"
    folder.mkdir()
    code, err = _cli(dl, [f"{url}/full", str(folder)], capsys)
    assert code == 2 and "folder" in _one_error_line(err) and str(folder) in err
    assert list(folder.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["data"]


def test_a_download_error_names_no_part_file_that_does_not_exist(dl, tmp_path, capsys):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there: connection refused before a byte arrives
    dest = tmp_path / "a.zip"
    code, err = _cli(dl, [f"http://127.0.0.1:{port}/a.zip", str(dest)], capsys)
    line = _one_error_line(err)
    assert code == 2 and "download failed" in line
    assert ".part" not in line and not (tmp_path / "a.zip.part").exists() and not dest.exists()


def test_a_truncated_download_is_never_kept_as_a_complete_file(dl, server, tmp_path, capsys):
    url, payload = server
    dest = tmp_path / "a.bin"
    code, err = _cli(dl, [f"{url}/short", str(dest)], capsys)  # fewer bytes than Content-Length, every try
    line = _one_error_line(err)
    assert code == 2 and not dest.exists()
    part = tmp_path / "a.bin.part"
    assert part.stat().st_size < len(payload) and str(part) in line  # kept only as the part, to resume from
    md5 = hashlib.md5(payload).hexdigest()
    for i, checksum in enumerate((["--md5", md5], ["--sha256", hashlib.sha256(payload).hexdigest()])):
        dest = tmp_path / f"b{i}.bin"  # no Content-Length: only the checksum tells it is short
        code, err = _cli(dl, [f"{url}/nolength", str(dest), *checksum], capsys)
        assert code == 2 and "mismatch" in _one_error_line(err)
        assert not dest.exists() and not (tmp_path / f"b{i}.bin.part").exists()
    dest = tmp_path / "a.bin"  # the same part, once the server is fixed, completes to the right file
    assert dl.download(f"{url}/full", dest, md5=md5, progress=False) == str(dest)
    assert dest.read_bytes() == payload and not part.exists()


def test_a_partial_download_longer_than_the_file_is_not_kept_as_complete(dl, server, tmp_path):
    """A Range past the end gets HTTP 416, which means "complete" only when the part has the file's size."""
    url, payload = server
    dest = tmp_path / "c.bin"
    (tmp_path / "c.bin.part").write_bytes(payload + b"stale bytes of another file")  # no checksum to catch it
    dl.download(f"{url}/ranged", dest, progress=False)
    assert dest.read_bytes() == payload and not (tmp_path / "c.bin.part").exists()
    (tmp_path / "d.bin.part").write_bytes(payload)  # exactly complete: kept, nothing fetched again
    dl.download(f"{url}/ranged", tmp_path / "d.bin", md5=hashlib.md5(payload).hexdigest(), progress=False)
    assert (tmp_path / "d.bin").read_bytes() == payload


# ------------------------------------------------------------------------------------------------------ train: Ctrl-C
def test_ctrl_c_while_the_dataset_is_built_is_one_line_exit_130_and_writes_nothing(tmp_path, monkeypatch, capsys):
    import mi_lib.train.run as TR

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(TR, "make_dataset", interrupted)
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yaml").write_text("an earlier run's config\n")
    (out / "notes.txt").write_text("mine\n")
    before = _tree(out)
    assert _main(["--preset", "full", "--out", str(out), "--set", *_set()]) == 130
    assert "interrupted" in _one_error_line(capsys.readouterr().err)
    assert _tree(out) == before and sorted(p.name for p in out.iterdir()) == ["config.yaml", "notes.txt"]
    fresh = tmp_path / "fresh"  # an --out that did not exist is not left behind
    assert _main(["--preset", "full", "--out", str(fresh), "--set", *_set()]) == 130
    _one_error_line(capsys.readouterr().err)
    assert not fresh.exists()


# ------------------------------------------------------------------------------------------------------ messages
def test_val_scenes_0_is_reported_under_its_own_name(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"data\.val_scenes"):
        check_config(resolve("full", overrides={**TINY, "train.val_every": 0, "data.val_scenes": 0}))
    check_config(resolve("full", overrides={**TINY, "train.val_every": -1, "data.val_scenes": 0}))  # no validation
    out = tmp_path / "run"
    assert train_main(["--preset", "full", "--out", str(out), "--set", *_set(**{"train.val_every": 0,
                                                                                 "data.val_scenes": 0})]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "data.val_scenes" in line and "num_scenes" not in line.replace("val_scenes", "")
    assert not (out / "config.yaml").exists()


def test_an_empty_checkpoint_file_names_the_file_and_a_reason(tmp_path):
    path = tmp_path / "last.pt"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    msg = str(e.value)
    assert str(path) in msg and "empty" in msg and not msg.rstrip().endswith(":")


def test_a_checkpoint_refused_by_weights_only_does_not_advise_weights_only_false(tmp_path):
    path = tmp_path / "foreign.pt"
    torch.save({"model": {}, "config": argparse.Namespace(lr=1)}, path)  # a pickled object weights_only refuses
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    msg = str(e.value)
    assert str(path) in msg and "not a mi_lib checkpoint" in msg and "unsafe" in msg and "\n" not in msg
    assert "weights_only=False" not in msg.replace(" ", "") and "weights_only` set to `False" not in msg


# ------------------------------------------------------------------------------------------------------ corrupt frames
def _frames(folder: Path, n: int = 6, ext: str = "png", prefix: str = "frame-", suffix: str = "") -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(n):
        img = np.random.default_rng(k).integers(0, 256, (48, 64, 3), dtype=np.uint8)
        p = folder / f"{prefix}{k:06d}{suffix}.{ext}"
        cv2.imwrite(str(p), img)
        paths.append(p)
    return paths


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])  # header intact, image data cut (a killed copy)


@pytest.mark.parametrize("ext", ["png", "jpg"])
def test_a_truncated_frame_in_an_image_folder_is_named_at_construction(tmp_path, ext):
    paths = _frames(tmp_path / "clip", ext=ext)
    FolderDataset(tmp_path / "clip", "50,50,32,24", height=64, width=64)  # whole frames: fine
    _truncate(paths[3])
    with pytest.raises(ValueError, match=paths[3].name):
        FolderDataset(tmp_path / "clip", "50,50,32,24", height=64, width=64)


@pytest.mark.parametrize("ext", ["png", "jpg"])
def test_a_truncated_colour_frame_of_an_rgbd_sequence_is_named_at_construction(tmp_path, ext):
    seq = tmp_path / "scan"
    paths = _frames(seq, ext=ext, suffix=".color")
    (seq / "camera-intrinsics.txt").write_text("50 50 32 24\n")
    RGBDDataset(seq, height=64, width=64)
    _truncate(paths[2])
    with pytest.raises(ValueError, match=paths[2].name):
        RGBDDataset(seq, height=64, width=64)


# ------------------------------------------------------------------------------------------------------ rgbd + marker
def test_rgbd_refuses_an_unfinished_synthetic_write(tmp_path):
    root = tmp_path / "synth"
    for s in ("seq-01", "seq-02"):
        _frames(root / s, suffix=".color")
        (root / s / "camera-intrinsics.txt").write_text("50 50 32 24\n")
    RGBDDataset(root, height=64, width=64)
    (root / SYNTHETIC_INCOMPLETE).write_text("{}\n")  # the writer's marker: the write did not finish
    for target in (root, root / "seq-01", [root / "seq-02"]):
        with pytest.raises(ValueError, match="incomplete synthetic write"):
            RGBDDataset(target, height=64, width=64)
    with pytest.raises(ValueError, match="incomplete synthetic write"):
        RGBDDataset(tmp_path, height=64, width=64)  # a tree holding it

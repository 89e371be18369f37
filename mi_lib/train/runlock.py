"""One training run per output folder: ``out_dir/.lock`` holds the pid and host of the run that writes there.

The lock is created atomically (``O_CREAT | O_EXCL``) and removed when the run ends, however it ends. A second run
into the same folder is refused with the first run's pid; a lock left by a run that died (its pid no longer alive on
this host) is reported in one line and taken over.
"""
from __future__ import annotations

import contextlib
import os
import socket
import sys
from pathlib import Path

from mi_lib.data.io import check_writable

__all__ = ["run_lock", "LOCK_NAME"]

LOCK_NAME = ".lock"


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this host (a process of another user counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _holder(path: Path) -> tuple[int | None, str]:
    """The (pid, host) written in lock file ``path``; pid None when the file cannot be read or parsed."""
    try:
        parts = path.read_text().split()
        return int(parts[0]), (parts[1] if len(parts) > 1 else "")
    except (OSError, ValueError, IndexError):
        return None, ""


def _try_create(path: Path) -> bool:
    """Create ``path`` holding this process's pid and host, atomically; False if it already exists."""
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        f.write(f"{os.getpid()} {socket.gethostname()}\n")
    return True


def acquire(out_dir) -> Path:
    """Take ``out_dir/.lock`` (creating ``out_dir``), taking over a stale one; ValueError if a live run holds it or
    ``out_dir`` cannot be written."""
    path = check_writable(out_dir, "output folder (--out / train.out_dir)") / LOCK_NAME
    for _ in range(2):
        if _try_create(path):
            return path
        pid, host = _holder(path)
        if pid is None or host != socket.gethostname() or _pid_alive(pid):
            who = f"pid {pid} on host {host or '?'}" if pid is not None else "an unreadable lock"
            raise ValueError(f"{path.parent} is in use by another training run ({who}); wait for it to finish, "
                             f"use another --out, or delete {path} if that run is gone")
        print(f"note: taking over the stale lock {path} of pid {pid} on {host} (no longer running)", file=sys.stderr)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    raise ValueError(f"{path.parent} is in use by another training run (its lock {path} keeps reappearing)")


def release(path: Path) -> None:
    """Remove lock ``path`` if it is still this process's."""
    if _holder(path)[0] == os.getpid():
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


@contextlib.contextmanager
def run_lock(out_dir, enabled: bool = True):
    """Hold the run lock of ``out_dir`` for the ``with`` block (a no-op when not ``enabled``: DDP ranks > 0)."""
    if not enabled:
        yield None
        return
    path = acquire(out_dir)
    try:
        yield path
    finally:
        release(path)

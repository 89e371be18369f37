"""An output folder that holds exactly one run (``own_room --out``): nothing of an earlier run is mixed with a new one.

:func:`check_replaceable` refuses, before anything is written, a folder holding files the command did not make,
and a folder holding an earlier run unless it is to be replaced (``--overwrite``). :func:`staged_run` locks the
folder (its ``.lock``, mi_lib/train/runlock.py, and that of each training sub-folder already there, so no ``mi_lib.train``
writes into it meanwhile), writes the new run into a hidden staging folder beside it and swaps it in only when the
run completes; an error or Ctrl-C removes the staging folder and leaves the earlier run as it was.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import sys
from pathlib import Path

from mi_lib.train.runlock import LOCK_NAME, run_lock

__all__ = ["check_replaceable", "staged_run", "staging_path"]


def check_replaceable(out: Path, names, overwrite: bool, what: str = "--out folder") -> None:
    """ValueError in one line unless ``out`` is missing, empty, or holds only entries in ``names`` (a run of this
    command) and ``overwrite`` is set."""
    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"{what} {out} is a file, not a folder")
    entries = sorted({p.name for p in out.iterdir()} - {LOCK_NAME})
    foreign = [e for e in entries if e not in set(names)]
    if foreign:
        raise ValueError(f"{what} {out} holds files this command did not write ({', '.join(foreign[:3])}"
                         f"{' ...' if len(foreign) > 3 else ''}): choose a new or empty folder")
    if entries and not overwrite:
        raise ValueError(f"{what} {out} holds an earlier run ({', '.join(entries)}): pass --overwrite to replace "
                         f"it, or choose another folder")


def staging_path(out: Path) -> Path:
    """The hidden folder beside ``out`` in which its next run is written."""
    out = Path(out).resolve()
    return out.parent / f".{out.name}.partial"


def _swap(stage: Path, out: Path) -> None:
    """Put ``stage`` in the place of ``out`` (two renames; the earlier run is deleted only once the new one is in)."""
    old = out.parent / f".{out.name}.old"
    if old.exists():
        shutil.rmtree(old)
    os.rename(out, old)
    try:
        os.rename(stage, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _lock_subdirs(locks: contextlib.ExitStack, out: Path, subdirs, held: set) -> set:
    """Take the run lock of each ``out/<sub>`` present and not in ``held`` (ValueError when a live run holds it);
    returns the subdirs locked now, ``held`` included."""
    for sub in subdirs:
        if sub not in held and (out / sub).is_dir():
            locks.enter_context(run_lock(out / sub))
            held = held | {sub}
    return held


@contextlib.contextmanager
def staged_run(out, lock_subdirs=()):
    """Yield the staging folder of ``out`` (locked, with ``out/<sub>`` for each ``lock_subdirs`` present); on
    success it replaces ``out``. On any error or Ctrl-C it is removed, ``out`` keeps what it held, and an ``out``
    this call created is removed again."""
    out = Path(out).resolve()
    existed = out.exists()
    try:
        with contextlib.ExitStack() as locks:
            locks.enter_context(run_lock(out))
            held = _lock_subdirs(locks, out, lock_subdirs, set())
            stage = staging_path(out)
            if stage.exists():  # of a run killed before it finished (the lock is ours now)
                print(f"note: removing {stage}, left by an unfinished run", file=sys.stderr)
                shutil.rmtree(stage)
            stage.mkdir()
            try:
                yield stage
            except BaseException:
                shutil.rmtree(stage, ignore_errors=True)
                raise
            try:  # one made meanwhile (a training run started into out/train): refused while it runs
                _lock_subdirs(locks, out, lock_subdirs, held)
            except BaseException:
                shutil.rmtree(stage, ignore_errors=True)
                raise
            _swap(stage, out)
    except BaseException:
        if not existed:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if empty: the lock made it
        raise

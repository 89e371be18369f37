"""A CSV metrics log the notebooks can plot: one row per logged step, columns grow as new names appear."""
from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from mi_lib.data.io import disk_full_named

__all__ = ["MetricsLog", "read_log", "train_log_series"]


class MetricsLog:
    """Append rows of named values to ``path`` (rewritten atomically when a new column appears)."""

    def __init__(self, path, upto_step: float | None = None):
        """Open ``path``; with ``upto_step``, keep only its rows with ``step <= upto_step`` (0: a new log).

        A training run passes the step it starts from, so a fresh run replaces the old log and a resume drops the
        rows its checkpoint does not cover (they are about to be run, and logged, again).
        """
        self.path = Path(path)
        self.rows = read_log(self.path) if self.path.is_file() else []
        self.columns = list(dict.fromkeys(k for r in self.rows for k in r))
        if upto_step is not None:
            kept = [r for r in self.rows if isinstance(r.get("step"), (int, float)) and r["step"] <= upto_step]
            if len(kept) != len(self.rows):
                self.rows = kept
                self._rewrite() if kept else self.path.unlink()

    def _rewrite(self) -> None:
        """Write all rows to ``path`` atomically (a temporary file, then os.replace); a full disk is "disk full
        writing PATH" and leaves ``path`` as it was, with no temporary file."""
        tmp = self.path.with_suffix(".csv.tmp")
        try:
            with disk_full_named(self.path), open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, self.columns)
                w.writeheader()
                w.writerows(self.rows)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        os.replace(tmp, self.path)

    def write(self, **row) -> None:
        """Append one row (the whole log rewritten when it brings a new column). A full disk is "disk full writing
        PATH": the row is dropped and the log keeps its earlier rows whole."""
        new = [k for k in row if k not in self.columns]
        if new or not self.path.is_file():
            self.rows.append(row)
            self.columns += new
            try:
                self._rewrite()
            except BaseException:
                self.rows.pop()
                self.columns = self.columns[:len(self.columns) - len(new)]
                raise
            return
        size = self.path.stat().st_size
        try:
            with disk_full_named(self.path), open(self.path, "a", newline="") as f:
                csv.DictWriter(f, self.columns).writerow(row)
        except BaseException:
            os.truncate(self.path, size)  # no half-written row at the end of the log
            raise
        self.rows.append(row)


def read_log(path) -> list[dict]:
    """Rows of a metrics CSV as dicts, numbers parsed to float where possible."""
    def parse(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return v
    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def train_log_series(path, columns=("automask_frac",)) -> dict:
    """The ``split == "train"`` rows of a training log CSV (:func:`mi_lib.train.log.read_log`) as arrays.

    Returns {"step": (N,) int array, column: (N,) float array for each of ``columns``}, sorted by step. A resumed
    run logs the steps between its last checkpoint and the stop twice; the later row of a step replaces the
    earlier, as the resumed run replaced those weights. Raises ValueError if a column is missing or no train row.
    """
    by_step = {}
    for r in read_log(path):
        if r.get("split") == "train" and "step" in r:
            by_step[int(r["step"])] = r  # a later row of the same step wins
    if not by_step:
        raise ValueError(f"{path}: no train rows")
    steps = sorted(by_step)
    out = {"step": np.array(steps, dtype=int)}
    for c in columns:
        missing = [st for st in steps if c not in by_step[st]]
        if missing:
            raise ValueError(f"{path}: column {c!r} missing at step(s) {missing[:5]}")
        out[c] = np.array([float(by_step[st][c]) for st in steps])
    return out

"""The files of a training run's folder (``train.out_dir``): ``config.yaml``, the checkpoints (never written with a
NaN or inf weight; a divergence names the last good one, from which the run resumes) and the check that a resume
keeps the settings it was trained with. Used by :func:`mi_lib.train.loop.train`.
"""
from __future__ import annotations

import datetime
import json
import os
import subprocess
import sys
from pathlib import Path

import yaml

from mi_lib.checkpoint import NonFiniteWeights, nonfinite_keys, remove_stale_temp_files, save_checkpoint
from mi_lib.config.schema import Config
from mi_lib.config.loading import config_from_dict, config_to_dict, migrate_saved_config

__all__ = ["RESUMABLE_KEYS", "check_resume_config", "write_config", "code_commit", "write_provenance", "clean_temp_files", "last_good_text",
           "save_good", "check_weights"]

# Settings a resume may change: budgets, logging cadence and where/how it runs, not what is trained.
RESUMABLE_KEYS = frozenset({"train.max_steps", "train.max_minutes", "train.epochs", "train.log_every",
                            "train.ckpt_every", "train.keep_every", "train.val_every", "train.num_workers",
                            "train.threads", "train.device", "data.cache", "train.out_dir"})


def _flat(d: dict, prefix: str = "") -> dict:
    """``{"train": {"lr": 1e-4}}`` -> ``{"train.lr": 1e-4}``."""
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def check_resume_config(stored: dict, cfg: Config, path) -> None:
    """ValueError naming every setting (old -> new) that differs from checkpoint ``path``'s config, except the
    budget settings in ``RESUMABLE_KEYS``: resuming would silently keep training with the old values."""
    try:
        stored = config_to_dict(config_from_dict(migrate_saved_config(stored)))  # fields added since then take their defaults
    except ValueError:
        pass
    old, new = _flat(stored), _flat(config_to_dict(cfg))
    diff = [f"{k}: {old.get(k, '<unset>')!r} -> {new.get(k, '<unset>')!r}" for k in sorted(set(old) | set(new))
            if k not in RESUMABLE_KEYS and old.get(k) != new.get(k)]
    if diff:
        raise ValueError(f"{path} was trained with other settings ({'; '.join(diff)}); a resume would keep the "
                         f"old ones: restore them, or start over with --no-resume or a new --out")


def write_config(out: Path, cfg: Config) -> None:
    """``out/config.yaml``, atomically; written only once the run has started (a failed start keeps the old one)."""
    tmp = out / ".config.yaml.tmp"
    tmp.write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))
    os.replace(tmp, out / "config.yaml")


def code_commit(path: Path | None = None) -> dict:
    """The git state of the checkout that holds the running ``mi_lib`` (or ``path``): ``{"commit": 40-hex or None,
    "dirty": bool or None, "code": the package folder}``; None fields outside a git checkout or without git."""
    code = Path(path) if path is not None else Path(__file__).resolve().parents[1]
    state = {"commit": None, "dirty": None, "code": str(code)}
    try:
        head = subprocess.run(["git", "-C", str(code), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode == 0:
            status = subprocess.run(["git", "-C", str(code), "status", "--porcelain", "--", "."], capture_output=True,
                                    text=True, timeout=10)
            state.update(commit=head.stdout.strip(), dirty=bool(status.stdout.strip()))
    except (OSError, subprocess.SubprocessError):
        pass
    return state


def write_provenance(out: Path, step: int, argv: list[str] | None = None) -> None:
    """Append this start of the run to ``out/provenance.json`` (atomically): the command line, the step it starts
    from, the commit of the code that runs it (issue 34: long runs train from a fixed worktree, and each checkpoint
    folder says which code made it) and the time."""
    path = out / "provenance.json"
    starts = json.loads(path.read_text()) if path.is_file() else []
    starts.append({"argv": list(sys.argv if argv is None else argv), "from_step": int(step),
                   "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                   **code_commit()})
    tmp = out / ".provenance.json.tmp"
    tmp.write_text(json.dumps(starts, indent=1) + "\n")
    os.replace(tmp, path)


def clean_temp_files(out_dir) -> None:
    """Remove the temporary files a save killed mid-write left in ``out_dir`` (run lock held), in one note."""
    removed = remove_stale_temp_files(out_dir)
    if removed:
        print(f"note: removed {len(removed)} stale temporary files of an interrupted save in {out_dir}: "
              f"{', '.join(removed)}", file=sys.stderr)


def last_good_text(last_good) -> str:
    """``last_good`` (path, step) or None -> the end of a divergence message: where to resume from."""
    if last_good is None:
        return "no good checkpoint was saved before it (nothing to resume from)"
    return f"the last good checkpoint is {last_good[0]} (step {last_good[1]})"


def save_good(path, last_good, model, cfg, optimizer, scheduler, epoch: int, step: int):
    """``save_checkpoint``, refused with NonFiniteWeights naming ``last_good`` when a weight is NaN or inf (``path``
    keeps its last good contents). Returns the new last good (path, step)."""
    try:
        save_checkpoint(path, model, cfg, optimizer, scheduler, epoch, step)
    except NonFiniteWeights as e:
        raise NonFiniteWeights(f"the run diverged: {e}; {last_good_text(last_good)}") from None
    return path, step


def check_weights(model, step: int, lr: float, last_good) -> None:
    """NonFiniteWeights naming ``step`` when an optimiser step left a parameter NaN or inf (before the next forward
    pass turns it into a confusing depth error)."""
    bad = nonfinite_keys(dict(model.named_parameters()))
    if bad:
        raise NonFiniteWeights(f"non-finite weights after step {step} ({len(bad)} tensors, e.g. {bad[0]}): the "
                               f"optimiser step diverged (learning rate {lr:g} too high?); nothing saved; "
                               f"{last_good_text(last_good)}")

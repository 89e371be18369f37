"""Checkpoints: atomic writes, ``weights_only=True`` loads, clear errors for incompatible files, shipped models."""
from __future__ import annotations

import os
import random
import re
import tempfile
from pathlib import Path

import numpy as np
import torch

from mi_lib.config.schema import Config
from mi_lib.config.loading import config_from_dict, config_to_dict, migrate_saved_config
from mi_lib.data.io import disk_full_named
from mi_lib.model import MonoIndoor

__all__ = ["atomic_save", "save_checkpoint", "load_checkpoint", "rng_state", "set_rng_state", "build_model",
           "load_model", "shipped_checkpoint", "load_pretrained", "export_checkpoint", "CheckpointError",
           "load_pose_state", "NonFiniteWeights", "nonfinite_keys", "remove_stale_temp_files", "check_not_shipped",
           "SHIPPED_ROOT"]

FORMAT = "mi_lib-1"  # written into every checkpoint; load_checkpoint refuses a newer one
SHIPPED_ROOT = Path(__file__).resolve().parent / "checkpoints"  # the shipped models, mi_lib/checkpoints/<name>/

# temporary files a killed save leaves in a run folder: atomic_save's ``.<name>.<8 random chars>.tmp`` of last.pt and
# step_NNNNNN.pt, train's ``.config.yaml.tmp`` and MetricsLog's ``log.csv.tmp``
_STALE_TMP = re.compile(r"^(\.(last|step_\d+)\.pt\.[a-z0-9_]{8}\.tmp|\.config\.yaml\.tmp|log\.csv\.tmp)$")


class CheckpointError(ValueError):
    """A checkpoint that is missing or does not fit the model (the message says which keys differ)."""


class NonFiniteWeights(RuntimeError):
    """Weights holding NaN or inf (a diverged run): such a checkpoint is never written."""


def nonfinite_keys(state: dict) -> list[str]:
    """Names of the floating-point tensors of ``state`` (a state dict, or named parameters) holding NaN or inf."""
    items = [(k, v.detach()) for k, v in state.items() if v.is_floating_point()]
    if not items:
        return []
    ok = torch.stack([torch.isfinite(v).all() for _, v in items]).tolist()  # one device sync
    return [k for (k, _), good in zip(items, ok) if not good]


def remove_stale_temp_files(folder) -> list[str]:
    """Delete the temporary files that a save killed mid-write left in run folder ``folder`` (names matching
    ``_STALE_TMP`` only; nothing else is touched). Call it holding the folder's run lock. Returns the names removed."""
    folder = Path(folder)
    names = sorted(p.name for p in folder.iterdir() if _STALE_TMP.match(p.name) and p.is_file()) \
        if folder.is_dir() else []
    for name in names:
        (folder / name).unlink(missing_ok=True)
    return names


def atomic_save(obj, path) -> None:
    """torch.save to a temporary file in the same folder, then rename: a crash never leaves a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with disk_full_named(path):
            torch.save(obj, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def rng_state() -> dict:
    """Python, NumPy, torch (and CUDA) RNG states as tensors and plain types (loadable with weights_only=True)."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    state = {"python": list(map(lambda x: list(x) if isinstance(x, tuple) else x, random.getstate())),
             "numpy": {"keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos), "has_gauss": int(has_gauss),
                       "cached": float(cached)},
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_checkpoint(path, model, config: Config, optimizer=None, scheduler=None, epoch: int = 0, step: int = 0,
                    extra: dict | None = None) -> None:
    """Everything needed to resume exactly: weights, optimiser, scheduler, RNG states, epoch/step, resolved config.

    Raises NonFiniteWeights (and writes nothing, so ``path`` keeps its last good contents) when a parameter or buffer
    holds NaN or inf."""
    module = model.module if hasattr(model, "module") else model
    state = module.state_dict()
    bad = nonfinite_keys(state)
    if bad:
        raise NonFiniteWeights(f"{len(bad)} weight tensors hold NaN or inf at step {step} (e.g. {bad[0]}): "
                               f"{path} not written")
    obj = {"model": state, "config": config_to_dict(config), "epoch": epoch, "step": step,
           "rng": rng_state(), "format": FORMAT}
    if optimizer is not None:
        obj["optimizer"] = optimizer.state_dict()
    if scheduler is not None:
        obj["scheduler"] = scheduler.state_dict()
    if extra:
        obj["extra"] = extra
    atomic_save(obj, path)


def load_checkpoint(path, map_location="cpu") -> dict:
    """The dict of a mi_lib checkpoint (``weights_only=True``). CheckpointError naming the file when it is empty,
    not a checkpoint, of a newer format than ``FORMAT``, or holds NaN or inf weights."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"cannot read checkpoint {path}: the file is empty (0 bytes; a failed copy or "
                              f"download?)")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # corrupt or foreign file
        text = str(e)
        if "weights only load failed" in text.lower() or "weightsunpickler" in text.lower():
            found = re.search(r"Unsupported global: GLOBAL (\S+)", text)  # torch's advice to load unsafely is dropped
            what = f" (it holds a pickled {found.group(1)})" if found else ""
            raise CheckpointError(f"cannot read checkpoint {path}: not a mi_lib checkpoint, or a file that may be "
                                  f"unsafe to load{what}; mi_lib loads only tensors and plain values "
                                  f"(weights_only=True)") from None
        reason = " ".join(text.split()) or type(e).__name__
        if not _looks_like_torch(path):  # torch names only a byte it did not expect ("101")
            reason = "not a PyTorch checkpoint (neither a torch.save zip archive nor a pickle; a text file?)"
        raise CheckpointError(f"cannot read checkpoint {path}: {reason}") from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise CheckpointError(f"{path} is not a mi_lib checkpoint (expected keys 'model' and 'config')")
    _check_format(ckpt.get("format", FORMAT), path)
    bad = nonfinite_keys(ckpt["model"]) if isinstance(ckpt["model"], dict) else []
    if bad:
        raise CheckpointError(f"{path} holds NaN or inf weights ({len(bad)} tensors, e.g. {bad[0]}): a diverged "
                              f"run; use its last good checkpoint")
    return ckpt


def _looks_like_torch(path: Path) -> bool:
    """Whether ``path`` starts as a torch.save file does: a zip archive, or a (legacy) pickle."""
    with open(path, "rb") as fh:
        head = fh.read(4)
    return head.startswith(b"PK\x03\x04") or head[:1] == b"\x80"


def _check_format(fmt, path) -> None:
    """CheckpointError unless ``fmt`` ("mi_lib-N") is a format this version reads (N <= that of ``FORMAT``)."""
    m = re.fullmatch(r"mi_lib-(\d+)", str(fmt))
    if m is None:
        raise CheckpointError(f"{path}: unknown checkpoint format {fmt!r} (this mi_lib reads {FORMAT})")
    if int(m.group(1)) > int(FORMAT.split("-")[1]):
        raise CheckpointError(f"{path}: checkpoint format {fmt} was written by a newer mi_lib (this one reads up "
                              f"to {FORMAT}): update mi_lib to load it")


def load_state_strict(model, state: dict, path="checkpoint") -> None:
    """load_state_dict that names the differing keys (missing / unexpected / wrong shape) in one message."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or shapes:
        def few(keys):
            return ", ".join(keys[:4]) + (f" (+{len(keys) - 4} more)" if len(keys) > 4 else "")
        parts = [f"{n} {len(k)} keys: {few(k)}" for n, k in (("missing", missing), ("unexpected", unexpected),
                                                            ("shape-mismatched", shapes)) if k]
        raise CheckpointError(f"{path} does not fit this model (wrong architecture or preset?): " + "; ".join(parts))
    model.load_state_dict(state)


def load_pose_state(model, state: dict, path="checkpoint") -> None:
    """Load only the pose network (the ``pose_net.*`` keys of a whole-model state dict) into ``model.pose_net``;
    the depth network and scale net keep their weights. The pose networks must match (same encoder, same number of
    residual heads); differing keys are named as in :func:`load_state_strict`."""
    prefix = "pose_net."
    sub = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    if not sub:
        raise CheckpointError(f"{path} holds no pose network (no '{prefix}*' keys)")
    load_state_strict(model.pose_net, sub, path)


def build_model(config: Config, load_imagenet: bool | None = None):
    """``MonoIndoor(config.model)``. ``load_imagenet=False``: skip the ImageNet file of ``model.pretrained`` (for a
    model whose weights a checkpoint replaces at once: evaluating, resuming, fine-tuning)."""
    return MonoIndoor(config.model, load_imagenet=load_imagenet)


def load_model(path, map_location="cpu", config: Config | None = None):
    """Checkpoint -> (model in eval mode, its Config). The architecture comes from the checkpoint's config unless
    ``config`` is given, in which case a mismatch is reported key by key."""
    ckpt = load_checkpoint(path, map_location)
    cfg = config or config_from_dict(migrate_saved_config(ckpt["config"]))
    model = build_model(cfg, load_imagenet=False)  # the checkpoint holds every weight
    load_state_strict(model, ckpt["model"], path)
    return model.eval(), cfg


def check_not_shipped(path, what: str = "output folder") -> None:
    """ValueError when ``path`` is the shipped checkpoints folder or lies in one of its models (a folder holding
    ``model.pt``): what predict, the demo and the notebooks load is never overwritten. A new folder beside them
    (``mi_lib/checkpoints/<new name>``) is allowed: that is how a model is shipped."""
    root, p = SHIPPED_ROOT.resolve(), Path(path).resolve()
    inside = [q for q in (p, *p.parents) if q == root or root in q.parents]
    if p == root or any((q / "model.pt").is_file() for q in inside if q != root):
        raise ValueError(f"{what} {path} is a shipped model in {root} (what predict, the demo and the notebooks "
                         f"load): choose another folder, or a new name beside the shipped ones")


def shipped_checkpoint(name: str = "full") -> Path:
    """Path of a checkpoint shipped with the package (mi_lib/checkpoints/<name>/model.pt), made by mi_lib.train."""
    root = SHIPPED_ROOT
    p = root / name / "model.pt"
    if not p.is_file():
        have = sorted(d.name for d in root.iterdir() if (d / "model.pt").is_file()) if root.is_dir() else []
        raise FileNotFoundError(f"no shipped checkpoint {name!r} (have: {', '.join(have) or 'none'})")
    return p


def load_pretrained(name: str = "full", map_location="cpu"):
    """The project's shipped, trained checkpoint ``name`` (full | monodepth2 | df | rp) -> (model in eval mode,
    Config). The one helper notebooks use for a trained model; the checkpoints' training command and log lie beside
    them in mi_lib/checkpoints/<name>/."""
    return load_model(shipped_checkpoint(name), map_location)


def export_checkpoint(src, dst_dir, command: str = "") -> Path:
    """Training checkpoint ``src`` -> a small shipped model ``dst_dir/model.pt`` (float16 weights, loaded back into
    float32 parameters; config; step; no optimiser state), with the run's ``log.csv`` and ``config.yaml`` (and the
    pose stage's log as ``log_stage1.csv``, and ``provenance.json``: the commit of the code that trained it) copied
    beside it and the command recorded."""
    import shutil
    check_not_shipped(dst_dir, "export folder")
    ckpt = load_checkpoint(src)
    dst = Path(dst_dir)
    dst.mkdir(parents=True, exist_ok=True)
    weights = {k: v.half() if v.is_floating_point() else v for k, v in ckpt["model"].items()}  # half the size
    atomic_save({"model": weights, "config": ckpt["config"], "epoch": ckpt["epoch"], "step": ckpt["step"],
                 "format": ckpt.get("format", FORMAT)}, dst / "model.pt")
    run = Path(src).parent
    for name, to in (("log.csv", "log.csv"), ("config.yaml", "config.yaml"), ("stage1/log.csv", "log_stage1.csv"),
                     ("provenance.json", "provenance.json")):
        if (run / name).is_file():  # stage1/: the pose stage of the two-stage recipe (train.recipe.pose_stage_steps)
            shutil.copyfile(run / name, dst / to)
    if command:
        (dst / "command.txt").write_text(command.rstrip() + "\n")
    return dst / "model.pt"

"""A ``Config`` to and from dicts and YAML experiment files, dotted-key overrides, and ``resolve``: defaults <-
experiment file (``base:`` chains files) <- preset(s) <- overrides, the order of the package docstring.

Keys are dotted (``"train.lr"``, ``"model.recipe.init_depth"``), one spelling each: a key set under the flat name it
had before the ``recipe`` / ``diagnostics`` split (``model.init_depth``) is refused with the key's name now. The
configs saved in checkpoints and run folders of before the split are migrated when they are read, by the one
function :func:`migrate_saved_config`. Values are coerced to the field's type (YAML reads 3e-4 as a string). The shipped experiment files are the
``mi_lib/configs/*.yaml`` package data (``importlib.resources``, package ``mi_lib.configs``).
"""
from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

import yaml

from mi_lib.config.schema import PRESETS, SECTIONS, SUBSECTIONS, Config


def config_to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def _coerce(value, current, key: str = ""):
    """Give ``value`` the type of the field's current value (YAML reads 3e-4 as a string, lists as lists)."""
    try:
        if isinstance(current, tuple):
            return tuple(value) if isinstance(value, (list, tuple)) else (value,)
        if isinstance(value, bool) and not isinstance(current, bool) and isinstance(current, (int, float)):
            raise ValueError  # YAML's true / false: not a number (``int(True)`` would silently be 1)
        if isinstance(current, bool):
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                return value.lower() in ("true", "1", "yes")
            return bool(value)
        if isinstance(current, float):
            return float(value)
        if isinstance(current, int):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(value)
    except (TypeError, ValueError):
        raise ValueError(f"config key {key!r} expects a {type(current).__name__}; got {value!r}") from None
    return value


def _subsection_fields() -> dict:
    """{section: {field name: its sub-section}} for the fields of the ``recipe`` / ``diagnostics`` sub-sections."""
    cfg, out = Config(), {}
    for section in SECTIONS:
        sec = getattr(cfg, section)
        out[section] = {f.name: sub for sub in SUBSECTIONS if hasattr(sec, sub)
                        for f in dataclasses.fields(getattr(sec, sub))}
    return out


def migrate_saved_config(d: dict) -> dict:
    """A config dict saved before the ``recipe`` / ``diagnostics`` split (``model: {init_depth: 2.5, ...}``, as the
    shipped checkpoints and their ``config.yaml`` hold) -> the same config in today's layout (``model: {recipe:
    {init_depth: 2.5}}``). A dict in today's layout comes back equal. Used wherever a saved config is read
    (:func:`mi_lib.checkpoint.load_checkpoint`'s callers, a resumed run's ``config.yaml``), never for keys a user sets."""
    moved = _subsection_fields()
    out = {k: v for k, v in d.items() if k not in SECTIONS}
    for section in SECTIONS:
        if section not in d:
            continue
        sec = {}
        for k, v in (d[section] or {}).items():
            sub = moved[section].get(k)
            if sub is None:
                sec[k] = dict(v) if k in SUBSECTIONS and isinstance(v, dict) else v
            else:
                sec.setdefault(sub, {})[k] = v
        for sub in SUBSECTIONS:  # a key saved in both places: the sub-section's (the newer write) wins
            if isinstance((d[section] or {}).get(sub), dict):
                sec[sub] = {**{k: v for k, v in sec.get(sub, {}).items()}, **d[section][sub]}
        out[section] = sec
    return out


def config_from_dict(d: dict) -> Config:
    """A ``Config`` from ``config_to_dict``'s layout (sections, their ``recipe`` / ``diagnostics`` sub-sections);
    unset keys keep their defaults. A config saved before the split: :func:`migrate_saved_config` first."""
    cfg = Config()
    for section in SECTIONS:
        for k, v in (d.get(section) or {}).items():
            if k in SUBSECTIONS and isinstance(v, dict):
                for kk, vv in v.items():
                    _set(cfg, f"{section}.{k}.{kk}", vv)
            else:
                _set(cfg, f"{section}.{k}", v)
    if "preset" in d:
        cfg.preset = d["preset"]
    unknown = set(d) - {*SECTIONS, "preset", "base"}
    if unknown:
        raise ValueError(f"unknown config sections {sorted(unknown)}; expected model, train, data, preset")
    return cfg


def _keys(section) -> list[str]:
    """The settable keys of a section object, sub-sections' as "recipe.init_depth"."""
    out = []
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        out += [f"{f.name}.{k}" for k in _keys(value)] if dataclasses.is_dataclass(value) else [f.name]
    return out


def _owner(cfg: Config, dotted: str) -> tuple:
    """"model.recipe.init_depth" -> (the dataclass holding the field, field name, the key). ValueError for a key that
    is not a field; for a sub-section's field under its flat name ("model.init_depth") it names the key now."""
    key = dotted
    parts = key.split(".")
    if len(parts) not in (2, 3) or parts[0] not in SECTIONS:
        raise ValueError(f"config keys look like 'model.width', 'train.lr' or 'model.recipe.init_depth'; "
                         f"got {dotted!r}")
    section = getattr(cfg, parts[0])
    owner = section
    if len(parts) == 3:
        owner = getattr(section, parts[1]) if parts[1] in SUBSECTIONS else None
    names = {f.name for f in dataclasses.fields(owner)} if dataclasses.is_dataclass(owner) else set()
    if parts[-1] not in names or dataclasses.is_dataclass(getattr(owner, parts[-1])):
        sub = _subsection_fields()[parts[0]].get(parts[-1]) if len(parts) == 2 else None
        if sub is not None:
            raise ValueError(f"config key {dotted!r} is spelled {parts[0]}.{sub}.{parts[-1]!s} (it moved into the "
                             f"{sub} sub-section)")
        raise ValueError(f"unknown config key {dotted!r}; {parts[0]} has {sorted(_keys(section))}")
    return owner, parts[-1], key


def get_key(cfg: Config, dotted: str):
    """The value of a dotted key: ``get_key(cfg, "model.recipe.init_depth")``."""
    owner, name, _ = _owner(cfg, dotted)
    return getattr(owner, name)


def _set(cfg: Config, dotted: str, value) -> None:
    owner, name, key = _owner(cfg, dotted)
    setattr(owner, name, _coerce(value, getattr(owner, name), key))


def unaugmented(cfg: Config) -> Config:
    """A copy of ``cfg`` without colour augmentation and flips: the frames as they are, for evaluating or probing
    on a training split (the val / test splits are never augmented)."""
    import copy
    return apply_overrides(copy.deepcopy(cfg), {"data.color_aug": False, "data.flip": False})


def apply_overrides(cfg: Config, overrides) -> Config:
    """Apply {"model.width": 16} dicts or ["model.width=16", ...] strings (values parsed as YAML)."""
    if isinstance(overrides, dict):
        items = overrides.items()
    else:
        items = []
        for o in overrides:
            if "=" not in o:
                raise ValueError(f"override must look like key=value (e.g. train.lr=1e-4); got {o!r}")
            k, v = o.split("=", 1)
            items.append((k.strip(), yaml.safe_load(v)))
    for k, v in items:
        _set(cfg, k, v)
    return cfg


def list_config_files() -> list[str]:
    """Names of the experiment files shipped in mi_lib/configs/."""
    return sorted(p.name[:-5] for p in resources.files("mi_lib.configs").iterdir() if p.name.endswith(".yaml"))


def load_config_file(path_or_name: str) -> dict:
    """Read an experiment YAML (a path, or the name of a file in mi_lib/configs/). ``base:`` chains files."""
    p = Path(path_or_name)
    if not p.exists():
        name = path_or_name[:-5] if path_or_name.endswith(".yaml") else path_or_name
        cand = resources.files("mi_lib.configs") / f"{name}.yaml"
        if not cand.is_file():
            raise FileNotFoundError(f"config file {path_or_name!r} not found (shipped: {', '.join(list_config_files())})")
        p = Path(str(cand))
    try:
        d = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:  # one line: where, and what the parser expected
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}:" if mark else ""
        raise ValueError(f"{p}:{where} not valid YAML ({getattr(e, 'problem', None) or 'syntax error'})") from None
    if not isinstance(d, dict):
        raise ValueError(f"{p}: expected a mapping with model/train/data sections")
    if "base" in d:
        base = load_config_file(d.pop("base"))
        for k, v in d.items():
            base[k] = _merge_section(base.get(k) or {}, v) if isinstance(v, dict) else v
        d = base
    return d


def _merge_section(base: dict, over: dict) -> dict:
    """A section of a ``base:`` file updated by the same section of the file naming it: keys replace keys, except in
    the ``recipe`` / ``diagnostics`` sub-sections, which are updated key by key too."""
    out = dict(base)
    for k, v in over.items():
        sub = k in SUBSECTIONS and isinstance(v, dict) and isinstance(out.get(k), dict)
        out[k] = {**out[k], **v} if sub else v
    return out


def resolve(preset: str | None = None, config_file: str | None = None, overrides=()) -> Config:
    """Defaults <- experiment file <- preset(s) (comma-separated, e.g. "rp,tiny") <- overrides."""
    cfg = config_from_dict(load_config_file(config_file)) if config_file else Config()
    preset = preset or (cfg.preset if config_file else None)
    if preset:
        for name in preset.split(","):
            if name not in PRESETS:
                raise ValueError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
            apply_overrides(cfg, PRESETS[name])
        cfg.preset = preset
    return apply_overrides(cfg, overrides)

"""Typed configuration with the paper's defaults (Sec. 4 "Implementation Details"), named presets, YAML files.

``Config`` holds three dataclasses: ``model`` (architecture switches of the ablation tables), ``train`` (optimiser,
loss weights, budget) and ``data`` (source, resolution, synthetic-world options). Presets and experiment files only
override fields; ``resolve(preset=..., config_file=..., overrides=[...])`` applies them in that order.

What is the paper and what is not, in the type. The top-level fields of each section are the paper's (or
Monodepth2's, where the paper follows it) and the run's plumbing; two sub-sections hold the rest, each default being
the paper's, so ``Config()`` is the paper:

* ``recipe`` (``model.recipe.*``, ``train.recipe.*``): the CPU recipe's switches, which the shipped models use
  (``configs/demo_synthetic.yaml``, ``mi_lib/checkpoints/README.md``);
* ``diagnostics`` (``model.diagnostics.*``, ``train.diagnostics.*``, ``data.diagnostics.*``): knobs of diagnostic
  runs that no shipped config sets (their results, mostly negative, are in ``mi_lib/checkpoints/README.md``).

The flat spellings of before the split (``model.init_depth``, ``train.warmup_steps``, ...) stay valid: keys are
migrated by :data:`LEGACY_KEYS` wherever they are set (``--set``, presets, YAML files, checkpoints' saved configs),
and ``cfg.model.init_depth`` reads and writes ``cfg.model.recipe.init_depth``.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import yaml

__all__ = ["ModelConfig", "ModelRecipe", "ModelDiagnostics", "TrainConfig", "TrainRecipe", "TrainDiagnostics",
           "DataConfig", "DataDiagnostics", "Config", "PRESETS", "LEGACY_KEYS", "resolve", "apply_overrides",
           "unaugmented", "load_config_file", "config_to_dict", "config_from_dict", "list_config_files", "check_config",
           "get_key"]

SECTIONS = ("model", "train", "data")
SUBSECTIONS = ("recipe", "diagnostics")


class _Section:
    """A config section whose fields moved into ``recipe`` / ``diagnostics`` keep their flat attribute names:
    ``cfg.model.init_depth`` reads and writes ``cfg.model.recipe.init_depth`` (:data:`LEGACY_KEYS`)."""

    _section = ""

    def __getattr__(self, name):  # only reached when the normal lookup fails
        sub = _MOVED.get(self._section, {}).get(name)
        if sub is None:
            raise AttributeError(f"{type(self).__name__!r} has no attribute {name!r}")
        return getattr(getattr(self, sub), name)

    def __setattr__(self, name, value):
        sub = _MOVED.get(self._section, {}).get(name)
        if sub is None:
            object.__setattr__(self, name, value)
        else:
            setattr(getattr(self, sub), name, value)


def _accepts_flat_names(cls):
    """Let ``cls(...)`` and ``dataclasses.replace`` take the flat names too: ``dataclasses.replace(cfg.model,
    rel_normalize=True)`` gives a copy whose ``recipe`` is its own, with that value (the original is unchanged)."""
    init = cls.__init__

    @functools.wraps(init)
    def __init__(self, *args, **kw):
        moved = {k: kw.pop(k) for k in list(kw) if k in _MOVED[cls._section]}
        init(self, *args, **kw)
        for sub in {_MOVED[cls._section][k] for k in moved}:  # replace() passes the original's sub-section: copy it
            object.__setattr__(self, sub, dataclasses.replace(getattr(self, sub)))
        for k, v in moved.items():
            setattr(self, k, v)
    cls.__init__ = __init__
    return cls


@dataclass
class ModelRecipe:
    """The CPU recipe's model switches; each default is the paper's (Monodepth2's) choice."""
    pose_encoder: str = "resnet"    # resnet (Monodepth2's, the paper) | correlation (cost volume, CPU recipe)
    init_depth: float = 0.0         # > 0: the disparity convs' biases start at this depth, metres (0: PyTorch init)
    v1_multiscale: bool = False     # Monodepth2's --v1_multiscale: the loss at scale s is computed at H/2^s x W/2^s
    rel_normalize: bool = False     # relative depth / its geometric mean per image, so S is the image's
                                    # geometric-mean depth and the decoder cannot absorb the scale (identifiable S)
    scale_fc_act: str = "relu"      # relu (the paper) | leaky (no FC unit can die, mi_lib.scale_report)


@dataclass
class ModelDiagnostics:
    """Knobs of diagnostic runs (no shipped config sets them; results in mi_lib/checkpoints/README.md)."""
    pose_zero_init: bool = False    # the initial PoseNet starts at the identity pose (Monodepth2: random head init)
    pose_rot_scale: float = 0.01    # pose heads' axis-angle output factor, radians (Monodepth2: 0.01)
    pose_trans_scale: float = 0.01  # pose heads' translation output factor (Monodepth2: 0.01)
    pose_width: int = 0             # ResNet base width of the pose encoder (0: same as ``width``)
    oracle_pose: bool = False       # the GT ("T_gt", f) replace the pose network: the training step and the
                                    # scale stage pass them to ``MonoIndoor.forward(poses=...)`` (model.gt_poses)


@_accepts_flat_names
@dataclass
class ModelConfig(_Section):
    _section = "model"
    num_layers: int = 18            # ResNet depth of the depth and pose encoders (18 / 34 / 50)
    width: int = 64                 # ResNet base width: 64 = faithful ResNet-18; 16 = "tiny" for CPU teaching
    pretrained: bool = False        # ImageNet init of every ResNet encoder (torchvision cache or one download;
                                    # on in the paper configs)
    scales: tuple = (0, 1, 2, 3)    # output scales of the depth decoder
    frame_ids: tuple = (0, -1, 1)   # target first, then the sources
    min_depth: float = 0.1          # Monodepth2 range (no factorization): depth in [min_depth, max_depth] metres
    max_depth: float = 10.0
    # Depth factorization (Sec. 3.2): depth = S * relative depth, relative depth in [rel_min, 1]
    depth_factorization: bool = True
    rel_min: float = 0.01           # relative depth of sigmoid = 1 (so depth >= rel_min * S)
    scale_net: str = "regressor"    # regressor (shared econv5 features) | cnn (ScaleCNN) | resnet (ScaleNet)
    scale_attention: bool = True    # self-attention block (Eq. 9-10)
    scale_head: str = "prob"        # prob (probabilistic regression, Eq. 11) | direct | log (the scale stage: exp(fc))
    scale_bins: int = 11            # bins linspace(0, d_max, scale_bins): 11 -> the integer bins 0..D_max of Eq. 11
    d_max: float = 10.0             # D_max, metres
    scale_dropout: float = 0.5
    # Residual pose (Sec. 3.3): number of residual PoseNet blocks k (0 = Monodepth2's single PoseNet)
    num_residual: int = 1
    residual_zero_init: bool = True  # residual heads start at the identity pose
    recipe: ModelRecipe = field(default_factory=ModelRecipe)
    diagnostics: ModelDiagnostics = field(default_factory=ModelDiagnostics)


@dataclass
class TrainRecipe:
    """The CPU recipe's training switches; each default is the paper's."""
    pose_stage_steps: int = 0       # > 0: the two-stage recipe in one run: first train this many steps into
                                    # out_dir/stage1 (same config), then start this run from its pose network
                                    # (``init_pose_from``; max_minutes applies to each stage)


@dataclass
class TrainDiagnostics:
    """Knobs of diagnostic runs (no shipped config sets them; results in mi_lib/checkpoints/README.md)."""
    pose_lr_mult: float = 1.0       # learning rate of the pose networks relative to ``lr`` (1 = the paper)
    warmup_steps: int = 0           # linear lr warm-up over the first N optimiser steps (0 = none, the paper)


@_accepts_flat_names
@dataclass
class TrainConfig(_Section):
    _section = "train"
    epochs: int = 40
    lr: float = 1e-4
    lr_decay_epochs: tuple = (20,)  # lr x lr_decay after each listed epoch (1e-4 -> 1e-5 after 20 epochs)
    lr_decay: float = 0.1
    batch_size: int = 12
    tau: float = 1e-3               # smoothness weight (Eq. 7)
    gamma: float = 0.05             # depth consistency weight (Eq. 7)
    consistency_frame: str = "source"  # Eq. 6 compared in the source frame (SC-SfMLearner's code) | "target" (text)
    alpha: float = 0.85             # SSIM / L1 balance (Eq. 3)
    min_reprojection: bool = True
    automask: bool = True
    max_steps: int = 0              # > 0: stop after this many optimiser steps (a budget), whatever the epochs
    max_minutes: float = 0.0        # > 0: stop after this wall-clock budget (checkpoint saved)
    seed: int = 0
    device: str = "auto"            # auto | cpu | cuda
    amp: bool = False               # autocast: float16 + loss scaler on CUDA, bfloat16 on CPU; geometry and
                                    # losses stay float32
    num_workers: int = 0
    log_every: int = 20             # steps between metric-log rows
    val_every: int = 0              # steps between validations (0: once per epoch)
    ckpt_every: int = 200           # steps between checkpoints (out_dir/last.pt)
    keep_every: int = 0             # > 0: also keep out_dir/step_NNNNNN.pt every this many steps
    out_dir: str = "runs/default"
    init_from: str = ""             # checkpoint to initialise the weights from (fine-tuning, e.g. NYUv2 -> 7-Scenes)
    init_pose_from: str = ""        # checkpoint whose pose network (pose_net.*) starts this run; the depth starts
                                    # fresh (the two-stage CPU recipe, mi_lib/checkpoints/README.md)
    threads: int = 0                # torch.set_num_threads on CPU (0: leave as is)
    recipe: TrainRecipe = field(default_factory=TrainRecipe)
    diagnostics: TrainDiagnostics = field(default_factory=TrainDiagnostics)


@dataclass
class DataDiagnostics:
    """Knobs of diagnostic runs (no shipped config sets them)."""
    val_frames_per_scene: int = 0   # frames per val/test scene (0: frames_per_scene); keeps the test split fixed
                                    # while the training rooms change (the upper-bound runs of the checkpoints README)


@_accepts_flat_names
@dataclass
class DataConfig(_Section):
    _section = "data"
    name: str = "synthetic"         # synthetic | nyu | euroc | 7scenes | tum | folder
    root: str = ""
    height: int = 256
    width: int = 320
    color_aug: bool = True
    flip: bool = True
    # synthetic world
    mode: str = "handheld"
    num_scenes: int = 24
    frames_per_scene: int = 40
    val_scenes: int = 4
    cache: bool = True
    extra: dict = field(default_factory=dict)  # loader-specific keyword arguments
    diagnostics: DataDiagnostics = field(default_factory=DataDiagnostics)


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)
    preset: str = "full"


_NO_DF = {"model.depth_factorization": False}
PRESETS: dict[str, dict] = {
    # the paper's ablation rows (Tables 2, 3): depth factorization (DF) x number of residual pose blocks
    "monodepth2": {**_NO_DF, "model.num_residual": 0},  # MonoIndoor without DF and RP: keeps L_c (Eq. 6)
    "monodepth2_plain": {**_NO_DF, "model.num_residual": 0, "train.gamma": 0.0},  # Monodepth2 itself: no L_c
    "df": {"model.num_residual": 0},
    "rp": {**_NO_DF, "model.num_residual": 1},
    "full": {},
    "rp2": {**_NO_DF, "model.num_residual": 2},
    "full_rp2": {"model.num_residual": 2},
    # scale-network designs of Table 1 (all with residual pose, as the paper)
    "scalecnn": {"model.scale_net": "cnn"},
    "scalenet": {"model.scale_net": "resnet"},
    "regressor_plain": {"model.scale_attention": False, "model.scale_head": "direct"},
    "regressor_attn": {"model.scale_head": "direct"},
    # width option for CPU teaching, combinable: "tiny" alone is tiny full
    "tiny": {"model.width": 16},
}


def config_to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


def _coerce(value, current, key: str = ""):
    """Give ``value`` the type of the field's current value (YAML reads 3e-4 as a string, lists as lists)."""
    try:
        if isinstance(current, tuple):
            return tuple(value) if isinstance(value, (list, tuple)) else (value,)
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


def _legacy_keys() -> dict:
    """{"model.init_depth": "model.recipe.init_depth", ...}: every field of a sub-section under its flat name."""
    out = {}
    for section, cls in zip(SECTIONS, (ModelConfig, TrainConfig, DataConfig)):
        for sub in dataclasses.fields(cls):
            if sub.name in SUBSECTIONS:
                out.update({f"{section}.{f.name}": f"{section}.{sub.name}.{f.name}"
                            for f in dataclasses.fields(sub.default_factory)})
    return out


#: the flat keys of before the recipe / diagnostics split -> their keys now (the one migration table)
LEGACY_KEYS: dict[str, str] = _legacy_keys()
#: section -> {flat name: its sub-section}, the same table for :class:`_Section`'s attributes
_MOVED: dict[str, dict] = {sec: {new.split(".")[2]: new.split(".")[1] for new in LEGACY_KEYS.values()
                                 if new.startswith(f"{sec}.")} for sec in SECTIONS}


def config_from_dict(d: dict) -> Config:
    """A ``Config`` from ``config_to_dict``'s layout (sections, their ``recipe`` / ``diagnostics`` sub-sections) or
    the flat one of before the split (migrated by :data:`LEGACY_KEYS`); unset keys keep their defaults."""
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
    """"model.recipe.init_depth" (or its flat spelling "model.init_depth") -> (the dataclass holding the field,
    field name, the key as now spelled). ValueError for a key that is not a field."""
    key = LEGACY_KEYS.get(dotted, dotted)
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
        raise ValueError(f"unknown config key {dotted!r}; {parts[0]} has {sorted(_keys(section))}")
    return owner, parts[-1], key


def get_key(cfg: Config, dotted: str):
    """The value of a dotted key (either spelling, :data:`LEGACY_KEYS`): ``get_key(cfg, "model.recipe.init_depth")``."""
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


def _positive(v) -> bool:
    return v > 0


def _at_least_one(v) -> bool:
    return v >= 1


def _non_negative(v) -> bool:
    return v >= 0


def _multiple_of_32(v) -> bool:
    return v > 0 and v % 32 == 0


# key -> (test, what the value must be); a NaN fails every test
CHECKS: dict[str, tuple] = {
    "train.lr": (_positive, "> 0"),
    "train.lr_decay": (_positive, "> 0"),
    "train.diagnostics.pose_lr_mult": (_non_negative, ">= 0"),
    "train.batch_size": (_at_least_one, ">= 1"),
    "train.epochs": (_at_least_one, ">= 1"),
    "train.log_every": (_at_least_one, ">= 1"),
    "train.ckpt_every": (_at_least_one, ">= 1"),
    "train.max_steps": (_non_negative, ">= 0 (0: no step limit)"),
    "train.max_minutes": (_non_negative, ">= 0 (0: no time limit)"),
    "train.diagnostics.warmup_steps": (_non_negative, ">= 0"),
    "train.keep_every": (_non_negative, ">= 0"),
    "train.recipe.pose_stage_steps": (_non_negative, ">= 0"),
    "train.threads": (_non_negative, ">= 0"),
    "train.num_workers": (_non_negative, ">= 0"),
    "train.tau": (_non_negative, ">= 0"),
    "train.gamma": (_non_negative, ">= 0"),
    "train.alpha": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "train.consistency_frame": (lambda v: v in ("source", "target"), "'source' or 'target'"),
    "data.height": (_multiple_of_32, "a positive multiple of 32"),
    "data.width": (_multiple_of_32, "a positive multiple of 32"),
    "model.width": (_at_least_one, ">= 1"),
    "model.scale_dropout": (lambda v: 0 <= v < 1, "in [0, 1)"),
    "model.min_depth": (_positive, "> 0"),
    "model.max_depth": (_positive, "> 0"),
    "model.d_max": (_positive, "> 0"),
    "model.num_residual": (_non_negative, ">= 0"),
}


def check_config(cfg: Config) -> Config:
    """Refuse values that would train nonsense or crash mid-run: raise ValueError with one line naming the first
    bad key and its value (e.g. ``train.lr = -0.001: must be > 0``; any NaN or infinite float, e.g. ``train.lr =
    inf: must be a finite number``). Returns ``cfg`` unchanged when all pass."""
    for key, (ok, must) in CHECKS.items():
        value = get_key(cfg, key)
        if not ok(value):
            raise ValueError(f"config {key} = {value!r}: must be {must}")
    d = cfg.data
    if d.name == "synthetic":  # the synthetic world's sizes under their own keys (not the generator's num_scenes)
        sizes = [("num_scenes", 1, ""), ("frames_per_scene", 1, ""),
                 ("diagnostics.val_frames_per_scene", 0, " (0: data.frames_per_scene)")]
        if cfg.train.val_every >= 0:
            sizes.append(("val_scenes", 1, " (or train.val_every=-1: no validation)"))
        for name, least, hint in sizes:
            value = get_key(cfg, f"data.{name}")
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ValueError(f"config data.{name} = {value!r}: must be an integer >= {least}{hint}")
    for section in SECTIONS:  # +-inf passes the range tests above (lr = inf diverges at step 1)
        for name in _keys(getattr(cfg, section)):
            value = get_key(cfg, f"{section}.{name}")
            if isinstance(value, float) and not abs(value) < float("inf"):
                raise ValueError(f"config {section}.{name} = {value!r}: must be a finite number")
    if cfg.model.max_depth <= cfg.model.min_depth:
        raise ValueError(f"config model.max_depth = {cfg.model.max_depth!r}: must be > model.min_depth "
                         f"({cfg.model.min_depth!r})")
    bad = [e for e in cfg.train.lr_decay_epochs if not e >= 0]
    if bad:
        raise ValueError(f"config train.lr_decay_epochs = {list(cfg.train.lr_decay_epochs)!r}: epochs must be >= 0")
    return cfg

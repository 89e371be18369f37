"""The value checks run before anything is written: ``check_config`` refuses values that would train nonsense or
crash mid-run (e.g. a learning rate <= 0, a resolution that is not a multiple of 32, an empty synthetic world, any
NaN or infinite float, ``max_depth <= min_depth``) with one line naming the first bad key and its value. ``CHECKS``
is the table of the per-key range tests.
"""
from __future__ import annotations

from mi_lib.config.loading import _keys, get_key
from mi_lib.config.schema import SECTIONS, Config


def _positive(v) -> bool:
    return v > 0


def _at_least_one(v) -> bool:
    return v >= 1


def _non_negative(v) -> bool:
    return v >= 0


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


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
    "data.room_scale": (lambda v: len(v) == 2 and all(_is_number(x) and x > 0 for x in v),
                        "two positive factors [small, large], e.g. [1, 1]"),
    "model.width": (_at_least_one, ">= 1"),
    "model.scale_dropout": (lambda v: 0 <= v < 1, "in [0, 1)"),
    "model.min_depth": (_positive, "> 0"),
    "model.max_depth": (_positive, "> 0"),
    "model.d_max": (_positive, "> 0"),
    "model.num_residual": (_non_negative, ">= 0"),
    "model.recipe.pose_init": (lambda v: v in ("posenet", "geometry"), "'posenet' or 'geometry'"),
    "model.recipe.pose_init_upscale": (_at_least_one, ">= 1"),
    "model.diagnostics.residual_input": (lambda v: v in ("view", "source"), "'view' or 'source'"),
    "train.known_speed": (_non_negative, ">= 0 (0: off)"),
    "train.known_speed_weight": (_non_negative, ">= 0"),
}


def _whole(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_frames_and_scales(cfg: Config) -> None:
    """model.frame_ids: the target 0 first, then at least one other, distinct integer (the sources); model.scales:
    one or more distinct decoder scales in 0..4. ValueError naming the key (else the first step, or a KeyError)."""
    ids, scales = list(cfg.model.frame_ids), list(cfg.model.scales)
    if not (len(ids) >= 2 and all(map(_whole, ids)) and ids[0] == 0 and len(set(ids)) == len(ids)):
        raise ValueError(f"config model.frame_ids = {ids!r}: must be 0 (the target) followed by one or more other, "
                         f"distinct integers (the source frames), e.g. [0, -1, 1]")
    if not (scales and all(_whole(v) and 0 <= v <= 4 for v in scales) and len(set(scales)) == len(scales)):
        raise ValueError(f"config model.scales = {scales!r}: must be one or more distinct decoder scales in 0..4, "
                         f"e.g. [0, 1, 2, 3]")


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
        if isinstance(d.world_seed, bool) or not isinstance(d.world_seed, int) or d.world_seed < -1:
            raise ValueError(f"config data.world_seed = {d.world_seed!r}: must be an integer >= -1 "
                             f"(-1: follows train.seed)")
    for section in SECTIONS:  # +-inf passes the range tests above (lr = inf diverges at step 1)
        for name in _keys(getattr(cfg, section)):
            value = get_key(cfg, f"{section}.{name}")
            if isinstance(value, float) and not abs(value) < float("inf"):
                raise ValueError(f"config {section}.{name} = {value!r}: must be a finite number")
    if cfg.model.max_depth <= cfg.model.min_depth:
        raise ValueError(f"config model.max_depth = {cfg.model.max_depth!r}: must be > model.min_depth "
                         f"({cfg.model.min_depth!r})")
    _check_frames_and_scales(cfg)
    if cfg.model.recipe.pose_init == "geometry" and d.name != "synthetic":
        raise ValueError(f"config model.recipe.pose_init = 'geometry': built for data.name = 'synthetic' only (the "
                         f"frames are re-rendered at a larger size); got data.name = {d.name!r}")
    bad = [e for e in cfg.train.lr_decay_epochs if not e >= 0]
    if bad:
        raise ValueError(f"config train.lr_decay_epochs = {list(cfg.train.lr_decay_epochs)!r}: epochs must be >= 0")
    return cfg

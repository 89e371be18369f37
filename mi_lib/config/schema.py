"""The config's types: the three sections' dataclasses with the paper's defaults (Sec. 4 "Implementation Details"),
and the named presets of the ablation tables.

* ``ModelConfig`` (the architecture switches: depth factorization, Sec. 3.2; residual pose, Sec. 3.3), ``TrainConfig``
  (optimiser, loss weights of Eq. 7, budget) and ``DataConfig`` (source, resolution, synthetic world), each with its
  ``recipe`` (the CPU recipe's switches) and / or ``diagnostics`` (diagnostic knobs) sub-sections, every default the
  paper's; ``Config`` holds one of each.
* ``PRESETS``: the ablation rows of Tables 2-3 (DF x residual blocks), the scale-network designs of Table 1, ``tiny``.

Reading, writing and overriding these: :mod:`mi_lib.config.loading`; the value checks: :mod:`mi_lib.config.checks`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

SECTIONS = ("model", "train", "data")
SUBSECTIONS = ("recipe", "diagnostics")


@dataclass
class ModelRecipe:
    """The CPU recipe's model switches; each default is the paper's (Monodepth2's) choice."""
    pose_encoder: str = "resnet"    # resnet (Monodepth2's, the paper) | correlation (cost volume, CPU recipe)
    init_depth: float = 0.0         # > 0: the disparity convs' biases start at this depth, metres (0: PyTorch init)
    v1_multiscale: bool = False     # Monodepth2's --v1_multiscale: the loss at scale s is computed at H/2^s x W/2^s
    rel_normalize: bool = False     # relative depth / its geometric mean per image, so S is the image's
                                    # geometric-mean depth and the decoder cannot absorb the scale (identifiable S)
    scale_fc_act: str = "relu"      # relu (the paper) | leaky (no FC unit can die, mi_lib.experiments.scale_report)
    pose_init: str = "posenet"      # posenet (the paper: the initial PoseNet gives A_0) | geometry (A_0 from OpenCV's
                                    # essential matrix on the frames at pose_init_upscale x the size, translation at
                                    # the world's known speed, mi_lib/data/geo_pose.py: it replaces the PoseNet without
                                    # residual blocks, the residual PoseNet refines it with them; synthetic world only)
    pose_init_upscale: int = 3      # the geometry's frames are rendered at this many times data.height x data.width


@dataclass
class ModelDiagnostics:
    """Knobs of diagnostic runs (no shipped config sets them; results in mi_lib/checkpoints/README.md)."""
    pose_zero_init: bool = False    # the initial PoseNet starts at the identity pose (Monodepth2: random head init)
    pose_rot_scale: float = 0.01    # pose heads' axis-angle output factor, radians (Monodepth2: 0.01)
    pose_trans_scale: float = 0.01  # pose heads' translation output factor (Monodepth2: 0.01)
    pose_width: int = 0             # ResNet base width of the pose encoder (0: same as ``width``)
    oracle_pose: bool = False       # the GT ("T_gt", f) replace the pose network: the training step and the
                                    # scale stage pass them to ``MonoIndoor.forward(poses=...)`` (model.gt_poses)
    oracle_depth: bool = False      # the GT "depth_gt" replaces the depth network (pose-only studies, e.g.
                                    # mi_lib.experiments.rp_controlled): ``MonoIndoor.forward(depth=...)``
    residual_input: str = "view"    # view (the paper: residual net i sees the i-th synthesized view V_i) | source
                                    # (a control: it sees the un-warped source, same capacity, no synthesized view)


@dataclass
class ModelConfig:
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


@dataclass
class TrainConfig:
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
    known_speed: float = 0.0        # > 0: the camera's known speed, metres per kept frame; adds PackNet-SfM's weak
                                    # velocity term |‖t‖ - v |f|| on the initial and the composed translation of
                                    # every source f (0: off, the paper)
    known_speed_weight: float = 1.0  # its weight in the loss (Eq. 7 + this x the term)
    recipe: TrainRecipe = field(default_factory=TrainRecipe)
    diagnostics: TrainDiagnostics = field(default_factory=TrainDiagnostics)


@dataclass
class DataDiagnostics:
    """Knobs of diagnostic runs (no shipped config sets them)."""
    val_frames_per_scene: int = 0   # frames per val/test scene (0: frames_per_scene); keeps the test split fixed
                                    # while the training rooms change (the upper-bound runs of the checkpoints README)


@dataclass
class DataConfig:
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
    world_seed: int = -1            # the synthetic world's seed (rooms, trajectories): -1 follows train.seed (each
                                    # training seed its own rooms); >= 0 fixes the world, so seeds differ only in
                                    # initialisation and data order (paired comparisons on the same rooms)
    room_scale: tuple = (1.0, 1.0)  # (small, large) factors on the rooms' floor extents at the size schedule's two
                                    # ends (bathroom, hall), log-interpolated between; (1, 1): the world as made
    cache: bool = True
    extra: dict = field(default_factory=dict)  # loader-specific keyword arguments
    diagnostics: DataDiagnostics = field(default_factory=DataDiagnostics)


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)
    preset: str = "full"

    @property
    def world_seed(self) -> int:
        """The synthetic world's seed (its rooms and trajectories): ``data.world_seed`` when >= 0, else
        ``train.seed``."""
        return self.data.world_seed if self.data.world_seed >= 0 else self.train.seed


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

model:
  num_layers: 18
  width: 16
  pretrained: false
  scales:
  - 0
  - 1
  - 2
  - 3
  frame_ids:
  - 0
  - -1
  - 1
  min_depth: 0.1
  max_depth: 10.0
  depth_factorization: false
  rel_min: 0.01
  scale_net: regressor
  scale_attention: true
  scale_head: prob
  scale_bins: 11
  d_max: 10.0
  scale_dropout: 0.5
  num_residual: 0
  residual_zero_init: true
  recipe:
    pose_encoder: correlation
    init_depth: 2.5
    v1_multiscale: true
    rel_normalize: false
    scale_fc_act: relu
    pose_init: geometry
    pose_init_upscale: 3
  diagnostics:
    pose_zero_init: false
    pose_rot_scale: 0.01
    pose_trans_scale: 0.01
    pose_width: 0
    oracle_pose: false
    oracle_depth: false
    residual_input: view
train:
  epochs: 14
  lr: 0.001
  lr_decay_epochs:
  - 10
  lr_decay: 0.1
  batch_size: 4
  tau: 0.001
  gamma: 0.05
  consistency_frame: source
  alpha: 0.85
  min_reprojection: true
  automask: true
  max_steps: 4000
  max_minutes: 0.0
  seed: 0
  device: auto
  amp: false
  num_workers: 0
  log_every: 25
  val_every: 500
  ckpt_every: 250
  keep_every: 1000
  out_dir: runs/geo/walkthrough/monodepth2
  init_from: ''
  init_pose_from: ''
  threads: 1
  known_speed: 0.0
  known_speed_weight: 1.0
  recipe:
    pose_stage_steps: 0
  diagnostics:
    pose_lr_mult: 1.0
    warmup_steps: 0
data:
  name: synthetic
  root: ''
  height: 64
  width: 96
  color_aug: true
  flip: true
  mode: walkthrough
  num_scenes: 32
  frames_per_scene: 40
  val_scenes: 4
  world_seed: 0
  room_scale:
  - 1.0
  - 1.0
  cache: true
  extra:
    stride: 1
  diagnostics:
    val_frames_per_scene: 0
preset: monodepth2,tiny

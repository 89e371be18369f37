# The CPU recipe for the synthetic world: the demo, the shipped checkpoints and the ablation all use it.
# Tiny width (16), 64x96, batch 4, one thread, 4000 steps (~13 epochs of 1216 samples), Adam at 1e-3 with one 10x
# decay after epoch 10. Four switches, off in the paper's configs, make random-init training learn on a CPU budget
# (measured in mi_lib/checkpoints/README.md, "Recipe notes"):
#   model.init_depth      the disparity biases start at 2.5 m (PyTorch's init starts at ~0.1 m and collapses)
#   model.v1_multiscale   Monodepth2's --v1_multiscale: coarse scales compare at their own resolution (wider basin)
#   model.pose_encoder    correlation: a cost-volume pose encoder (the ResNet pose net did not learn motion)
#   data.extra.stride     1: kept frames 9 cm / 1.5 deg apart (half the default handheld motion)
preset: full,tiny
model: {init_depth: 2.5, v1_multiscale: true, pose_encoder: correlation}
data: {name: synthetic, height: 64, width: 96, num_scenes: 32, frames_per_scene: 40, val_scenes: 4,
       mode: handheld, color_aug: true, flip: true, cache: true, extra: {stride: 1}}
train: {epochs: 14, lr: 1.0e-3, lr_decay_epochs: [10], batch_size: 4, threads: 1, num_workers: 0,
        log_every: 25, ckpt_every: 250, keep_every: 1000, val_every: 500, max_steps: 4000}

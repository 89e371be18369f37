# The CPU recipe for the synthetic world: the demo, the shipped checkpoints and the ablation all use it.
# Tiny width (16), 64x96, batch 4, one thread, 3000 + 4000 steps (~13 epochs of 1216 samples), Adam at 1e-3 with one 10x
# decay after epoch 10. Four switches, off in the paper's configs, make random-init training learn on a CPU budget
# (measured in mi_lib/checkpoints/README.md, "Recipe notes"):
#   model.recipe.init_depth     the disparity biases start at 2.5 m (PyTorch's init starts at ~0.1 m and collapses)
#   model.recipe.v1_multiscale  Monodepth2's --v1_multiscale: coarse scales compare at their own resolution (wider basin)
#   model.recipe.pose_encoder   correlation: a cost-volume pose encoder (the ResNet pose net did not learn motion)
#   data.extra.stride           1: kept frames ~9 cm / ~1 deg apart (half the default motion)
# The world is the `walkthrough` mode (a camera filming across each room from one end, so the views share a layout;
# the handheld world has none: its layout prior ties a constant depth). Two stages, in one run
# (train.recipe.pose_stage_steps, mi_lib/checkpoints/README.md "A world with a shared layout"): 3000 steps of this recipe
# into out_dir/stage1, whose pose network then learns the motion while its depth stays near a constant (the pose
# trap); then the 4000-step run proper starts from that pose network with a fresh depth network.
preset: full,tiny
model: {recipe: {init_depth: 2.5, v1_multiscale: true, pose_encoder: correlation}}
data: {name: synthetic, height: 64, width: 96, num_scenes: 32, frames_per_scene: 40, val_scenes: 4,
       mode: walkthrough, color_aug: true, flip: true, cache: true, extra: {stride: 1}}
train: {epochs: 14, lr: 1.0e-3, lr_decay_epochs: [10], batch_size: 4, threads: 1, num_workers: 0,
        log_every: 25, ckpt_every: 250, keep_every: 1000, val_every: 500, max_steps: 4000,
        recipe: {pose_stage_steps: 3000}}

# The CPU recipe for the synthetic world: the demo, the shipped checkpoints and the ablation all use it.
# Tiny width (16), 64x96, batch 4, one thread, 2000 steps (~6.6 epochs of 1216 samples), the paper's optimiser and
# learning rate (Adam, 1e-4, one 10x decay, here after epoch 4 of 7). Recipe notes, including what was tried and
# did not learn (lr 1e-3 collapses the depth to a constant within ~500 steps), in mi_lib/checkpoints/README.md.
preset: full,tiny
data: {name: synthetic, height: 64, width: 96, num_scenes: 32, frames_per_scene: 40, val_scenes: 4,
       mode: handheld, color_aug: true, flip: true, cache: true}
train: {epochs: 7, lr: 1.0e-4, lr_decay_epochs: [4], batch_size: 4, threads: 1, num_workers: 0,
        log_every: 25, ckpt_every: 250, keep_every: 500, val_every: 500, max_steps: 2000}

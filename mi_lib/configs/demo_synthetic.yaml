# The CPU recipe for the synthetic world: the demo, the shipped checkpoints and the ablation all use it.
# Tiny width (16), 64x96, batch 4, one thread, 3000 steps (~10 epochs of 1216 samples). Same losses and schedule
# shape as the paper (Adam, one 10x decay, here after epoch 6 of 10), but lr 1e-3 instead of 1e-4: with GT poses
# the tiny, randomly initialised depth net reached a photometric loss of 0.040 at 1e-3 against 0.057 at 1e-4 after
# ~370 steps (see mi_lib/checkpoints/README.md for the recipe notes).
preset: full,tiny
data: {name: synthetic, height: 64, width: 96, num_scenes: 32, frames_per_scene: 40, val_scenes: 4,
       mode: handheld, color_aug: true, flip: true, cache: true}
train: {epochs: 10, lr: 1.0e-3, lr_decay_epochs: [6], batch_size: 4, threads: 1, num_workers: 0,
        log_every: 25, ckpt_every: 250, keep_every: 500, val_every: 500, max_steps: 3000}

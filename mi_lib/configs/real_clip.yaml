# Self-supervised training on a short real clip (no GT used for training), by default the TUM fr1/xyz clip shipped in
# the package (mi_lib/samples/tum_fr1_xyz, 16 frames at 320x240): python -m mi_lib.train --config real_clip --out runs/tum_clip
# then: python -m mi_lib.evaluate --checkpoint runs/tum_clip/last.pt --split train   (the clip's GT, median scaled)
# The CPU recipe of demo_synthetic.yaml (its model switches), at 96x128 with sources 2 frames away (the sample moves
# ~1 cm per frame), a 3-minute budget on 2 threads. Works unchanged with --data 7scenes|folder and another --root.
preset: full,tiny
data: {name: tum, root: 'embedded:tum_fr1_xyz', height: 96, width: 128, color_aug: true, flip: true}
model: {frame_ids: [0, -2, 2], recipe: {init_depth: 1.5, v1_multiscale: true, pose_encoder: correlation}}
train: {epochs: 1000, lr: 1.0e-3, lr_decay_epochs: [], batch_size: 4, threads: 2, max_minutes: 3, val_every: -1,
        log_every: 10, ckpt_every: 100, out_dir: runs/real_clip}

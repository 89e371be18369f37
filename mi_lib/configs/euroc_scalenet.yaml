# EuRoC ablation row (Tables 1, 2): preset scalenet, otherwise as euroc_full.
base: euroc_full
preset: scalenet
train: {out_dir: runs/euroc_scalenet}

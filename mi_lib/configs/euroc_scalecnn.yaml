# EuRoC ablation row (Tables 1, 2): preset scalecnn, otherwise as euroc_full.
base: euroc_full
preset: scalecnn
train: {out_dir: runs/euroc_scalecnn}

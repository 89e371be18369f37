# EuRoC ablation row (Tables 1, 2): preset regressor_plain, otherwise as euroc_full.
base: euroc_full
preset: regressor_plain
train: {out_dir: runs/euroc_regressor_plain}

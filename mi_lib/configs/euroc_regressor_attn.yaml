# EuRoC ablation row (Tables 1, 2): preset regressor_attn, otherwise as euroc_full.
base: euroc_full
preset: regressor_attn
train: {out_dir: runs/euroc_regressor_attn}

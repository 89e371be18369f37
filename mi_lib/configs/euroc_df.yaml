# EuRoC ablation row (Tables 1, 2): preset df, otherwise as euroc_full.
base: euroc_full
preset: df
train: {out_dir: runs/euroc_df}

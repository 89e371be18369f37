# NYUv2 ablation row (Table 3): preset df, otherwise as nyu_full.
base: nyu_full
preset: df
train: {out_dir: runs/nyu_df}

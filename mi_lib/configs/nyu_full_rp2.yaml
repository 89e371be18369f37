# NYUv2 ablation row (Table 3): preset full_rp2, otherwise as nyu_full.
base: nyu_full
preset: full_rp2
train: {out_dir: runs/nyu_full_rp2}

# NYUv2 ablation row (Table 3): preset rp2, otherwise as nyu_full.
base: nyu_full
preset: rp2
train: {out_dir: runs/nyu_rp2}

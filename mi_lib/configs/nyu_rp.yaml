# NYUv2 ablation row (Table 3): preset rp, otherwise as nyu_full.
base: nyu_full
preset: rp
train: {out_dir: runs/nyu_rp}

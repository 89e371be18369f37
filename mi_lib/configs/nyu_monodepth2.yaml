# NYUv2 ablation row (Table 3): preset monodepth2, otherwise as nyu_full.
base: nyu_full
preset: monodepth2
train: {out_dir: runs/nyu_monodepth2}

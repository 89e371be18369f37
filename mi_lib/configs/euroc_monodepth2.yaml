# EuRoC ablation row (Tables 1, 2): preset monodepth2, otherwise as euroc_full.
base: euroc_full
preset: monodepth2
train: {out_dir: runs/euroc_monodepth2}

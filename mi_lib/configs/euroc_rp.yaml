# EuRoC ablation row (Tables 1, 2): preset rp, otherwise as euroc_full.
base: euroc_full
preset: rp
train: {out_dir: runs/euroc_rp}

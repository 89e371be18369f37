"""The classic overfit-one-batch check: the model, the loss and the optimiser step together can fit one fixed batch.

With the GT relative poses (``model.diagnostics.oracle_pose``: only the depth has to be learned, so the check is about the depth
network, Eq. 2-4 and the loss), 60 steps of :func:`mi_lib.train.step.train_step` on one batch of two synthetic
frames lower the photometric loss (Eq. 1, 3; auto-masking off) below half its first value (measured: 0.099 ->
0.031, x0.31). A broken gradient path (a detach, a wrong warp, a frozen decoder) leaves it near its start.
"""
from __future__ import annotations

import pytest
import torch

from mi_lib.checkpoint import build_model
from mi_lib.config.loading import resolve
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.train.step import train_step

STEPS, FACTOR = 60, 0.5


@pytest.mark.slow
def test_sixty_steps_on_one_batch_halve_the_photometric_loss():
    ds = SyntheticDataset("train", num_scenes=1, frames_per_scene=6, height=64, width=96, mode="handheld",
                          frame_ids=(0, -2, 2), num_scales=4, seed=3)
    samples = [ds[i] for i in (0, 1)]
    batch = {k: torch.stack([s[k] for s in samples]) for k in samples[0] if isinstance(samples[0][k], torch.Tensor)}
    cfg = resolve("full,tiny", "demo_synthetic", {"data.height": 64, "data.width": 96, "model.frame_ids": [0, -2, 2],
                                                  "model.diagnostics.oracle_pose": True, "train.automask": False})
    torch.manual_seed(0)
    model = build_model(cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    photo = [float(train_step(model, batch, opt, cfg)["photometric"].detach()) for _ in range(STEPS)]
    assert photo[-1] < FACTOR * photo[0], (photo[0], photo[-1])
    assert min(photo[-10:]) < min(photo[:10])  # still improving late, not a lucky first step

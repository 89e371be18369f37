"""``MonoIndoor.forward`` as a unit, on ground truth (issue: a sign error in the earlier/later flag or in which
pose warps which source would train silently).

With the GT depth in place of the depth network and a pose network that answers with the GT pose *of the source
its ``later`` flag names*, ``outputs[("color", f, s)]`` must be source f warped with ``T_gt[f]`` (Eq. 2, 4) for
every source and scale, reproduce the GT warp's low photometric error, and ``("T", f)`` must be ``T_gt[f]``. Also:
ScaleCNN / ScaleNet through the whole model, and ``compute_source_depth=False``.
"""
from __future__ import annotations

import pytest
import torch

from mi_lib.checkpoint import build_model
from mi_lib.config.loading import resolve
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.geometry import warp
from mi_lib.losses import photometric_error

H, W = 64, 96


@pytest.fixture(scope="module")
def batch():
    ds = SyntheticDataset("train", num_scenes=1, frames_per_scene=6, height=H, width=W, mode="handheld",
                          frame_ids=(0, -2, 2), num_scales=4, seed=3)
    samples = [ds[i] for i in (0, 1)]
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0] if isinstance(samples[0][k], torch.Tensor)}


class GTDepth(torch.nn.Module):
    """depth_forward's contract with the GT depth at every scale (full resolution, metres)."""

    def __init__(self, depth_by_image):
        super().__init__()
        self.lookup = depth_by_image  # [(image (3, H, W), depth (1, H, W))]

    def forward(self, images):
        depth = torch.stack([next(d for im, d in self.lookup if torch.equal(im, x)) for x in images])
        return {**{("disp", s): 1.0 / depth for s in range(4)}, **{("depth", 0, s): depth for s in range(4)}}


def gt_model(batch, flag_log):
    """A ``full`` model whose depth is the GT and whose pose net returns T_gt of the source its flag names."""
    model = build_model(resolve("full,tiny", None, {"data.height": H, "data.width": W,
                                                    "model.frame_ids": [0, -2, 2]})).eval()
    pairs = [(batch[("color_aug", 0, 0)][b], batch["depth_gt"][b]) for b in range(2)]
    object.__setattr__(model, "depth_forward", GTDepth(pairs))  # an instance attribute, ahead of the method
    T_by = {True: batch[("T_gt", 2)], False: batch[("T_gt", -2)]}

    class GTPose(torch.nn.Module):
        def forward(self, tgt, src, later, depth, K, inv_K):
            flag_log.append(later.tolist())
            B = tgt.shape[0] // 2
            T = torch.cat([T_by[bool(later[j * B])] for j in range(2)])  # one source per block of B
            return {"T": T, "T_init": T, "T_res": [], "views": []}
    model.pose_net = GTPose()
    return model


def test_forward_warps_each_source_with_its_own_gt_pose(batch):
    flags = []
    out = gt_model(batch, flags)(batch, compute_source_depth=False)  # the samples hold the targets' GT only
    assert flags == [[False, False, True, True]]  # sources in frame_ids order: -2 (earlier) then +2 (later)
    tgt = batch[("color", 0, 0)]
    for f in (-2, 2):
        torch.testing.assert_close(out[("T", f)], batch[("T_gt", f)])
        want, valid = warp(batch[("color", f, 0)], batch["depth_gt"], batch[("T_gt", f)], batch[("K", 0)],
                           batch[("inv_K", 0)])
        for s in range(4):  # without v1_multiscale every scale warps the full-resolution source
            torch.testing.assert_close(out[("color", f, s)], want, atol=1e-5, rtol=0)
        m = valid.bool().expand_as(tgt)
        err_warp = photometric_error(out[("color", f, 0)], tgt)[m[:, :1]].mean()
        err_none = photometric_error(batch[("color", f, 0)], tgt)[m[:, :1]].mean()
        assert err_warp < 0.5 * err_none, (f, err_warp, err_none)  # the GT warp explains the motion


def test_swapped_poses_are_caught(batch):
    """The same check with the poses of -2 and +2 exchanged fails: the test can see a sign error."""
    out = gt_model(batch, [])(batch, compute_source_depth=False)
    wrong, _ = warp(batch[("color", -2, 0)], batch["depth_gt"], batch[("T_gt", 2)], batch[("K", 0)],
                    batch[("inv_K", 0)])
    assert (out[("color", -2, 0)] - wrong).abs().max() > 0.1


@pytest.mark.parametrize("preset", ["scalecnn", "scalenet", "full", "regressor_plain"])
def test_scale_networks_inside_the_model(batch, preset):
    cfg = resolve(f"{preset},tiny", None, {"data.height": H, "data.width": W, "model.frame_ids": [0, -2, 2]})
    torch.manual_seed(0)
    model = build_model(cfg)
    out = model(batch)
    S = out["scale"]
    assert S.shape == (2, 1) and torch.isfinite(S).all() and (S > 0).all()
    # D = S * relative depth: the full-resolution depth divided by S is the decoder's relative depth
    rel = out[("depth", 0, 0)] / S.view(-1, 1, 1, 1)
    assert rel.max() <= 1.0 + 1e-5 and rel.min() >= cfg.model.rel_min - 1e-6
    out[("color", 2, 0)].mean().backward()  # gradients reach the scale network through the warp
    grads = [p.grad for p in model.scale_net.parameters() if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)


def test_without_source_depth(batch):
    torch.manual_seed(0)
    model = build_model(resolve("full,tiny", None, {"data.height": H, "data.width": W,
                                                    "model.frame_ids": [0, -2, 2]}))
    out = model.eval()(batch, compute_source_depth=False)
    assert not any(isinstance(k, tuple) and k[0] == "depth_src" for k in out)
    assert out[("color", -2, 0)].shape == (2, 3, H, W) and out[("depth", 0, 0)].shape == (2, 1, H, W)
    torch.manual_seed(0)
    full = build_model(resolve("full,tiny", None, {"data.height": H, "data.width": W,
                                                   "model.frame_ids": [0, -2, 2]})).eval()(batch)  # eval: BN statistics per image
    torch.testing.assert_close(out[("depth", 0, 0)], full[("depth", 0, 0)])  # the target's depth is unchanged


def test_given_poses_replace_the_pose_network(batch):
    """``forward(poses=gt_poses(batch))`` (what ``model.diagnostics.oracle_pose`` feeds): the pose network does not
    run, and each source is warped with its own given pose, exactly as by the GT pose network above."""
    from mi_lib.model import gt_poses
    flags = []
    model = gt_model(batch, flags)
    given = model(batch, compute_source_depth=False, poses=gt_poses(batch, (0, -2, 2)))
    assert flags == []  # the pose network was not called
    by_net = model(batch, compute_source_depth=False)
    for f in (-2, 2):
        assert torch.equal(given[("T", f)], batch[("T_gt", f)]) and torch.equal(given[("T_init", f)], given[("T", f)])
        for s in range(4):
            torch.testing.assert_close(given[("color", f, s)], by_net[("color", f, s)], atol=0, rtol=0)
    swapped = model(batch, compute_source_depth=False, poses={-2: batch[("T_gt", 2)], 2: batch[("T_gt", -2)]})
    assert (swapped[("color", -2, 0)] - given[("color", -2, 0)]).abs().max() > 0.1

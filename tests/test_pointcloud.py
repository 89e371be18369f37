"""The room's point cloud (:mod:`mi_lib.evaluate.pointcloud`): keyframes, the fusion of predicted depth with the chained
predicted poses (known answer: a stub model with a flat wall and a sideways camera), and the PLY round trip."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from mi_lib.geometry import invert_pose
from mi_lib.evaluate.pointcloud import fuse_keyframes, keyframes, read_ply, write_ply

H, W = 8, 10
K = np.array([[10.0, 0, 4.5], [0, 10.0, 3.5], [0, 0, 1]])
STEP = 0.1  # the camera moves STEP metres along its x axis per keyframe


class WallModel(torch.nn.Module):
    """Depth 2 m everywhere; pose T_src_tgt of a camera that moved +STEP in x from target to source."""

    def depth_forward(self, x):
        return {("depth", 0, 0): torch.full((x.shape[0], 1, *x.shape[2:]), 2.0)}

    def pose_net(self, tgt, src, later, depth, K4, inv_K):
        T_w_src = torch.eye(4)[None]
        T_w_src[:, 0, 3] = STEP  # the source camera, in the target camera's frame
        return {"T": invert_pose(T_w_src)}  # T_src_tgt maps target-camera points into the source camera


def test_keyframes_are_gap_apart_and_centred():
    assert keyframes(16, 2) == [3, 5, 7, 9, 11] and keyframes(5, 1) == [0, 1, 2, 3, 4]
    assert keyframes(3, 4) == [1] and keyframes(9, 2, count=3) == [2, 4, 6]


def test_fusion_places_each_keyframe_where_its_chained_pose_says():
    imgs = [np.full((H, W, 3), 40 * (k + 1), np.uint8) for k in range(3)]
    xyz, rgb = fuse_keyframes(WallModel(), imgs, K, max_depth_pct=100.0)
    assert xyz.shape == rgb.shape == (3 * H * W, 3) and xyz.dtype == np.float32 and rgb.dtype == np.uint8
    np.testing.assert_allclose(xyz[:, 2], 2.0, atol=1e-5)  # the wall, in the first keyframe's frame
    u = np.tile(np.arange(W), H)
    for k in range(3):
        part = rgb[:, 0] == 40 * (k + 1)
        assert part.sum() == H * W
        want_x = (u - K[0, 2]) / K[0, 0] * 2.0 + STEP * k  # back-projected, then moved by the chained pose
        np.testing.assert_allclose(xyz[part, 0], want_x, atol=1e-5)


def test_ply_round_trip_and_bad_input(tmp_path):
    rng = np.random.default_rng(0)
    xyz, rgb = rng.normal(size=(50, 3)).astype(np.float32), rng.integers(0, 256, (50, 3), dtype=np.uint8)
    assert write_ply(tmp_path / "room.ply", xyz, rgb) == 50
    back_xyz, back_rgb = read_ply(tmp_path / "room.ply")
    np.testing.assert_array_equal(back_xyz, xyz) and np.testing.assert_array_equal(back_rgb, rgb)
    with pytest.raises(ValueError, match="matching non-empty"):
        write_ply(tmp_path / "empty.ply", xyz[:0], rgb[:0])
    assert not (tmp_path / "empty.ply").exists()

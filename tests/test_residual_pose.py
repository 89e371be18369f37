"""Residual pose (Sec. 3.3, Eq. 12-15): frame conventions and composition on the synthetic world with GT depth."""
import math

import pytest
import torch

from mi_lib import geometry as g
from mi_lib.losses import photometric_error
from mi_lib.networks.residual_pose import ResidualPoseNet, compose_residual


@pytest.fixture(scope="module")
def pair():
    from mi_lib.data.synthetic.dataset import SyntheticDataset
    ds = SyntheticDataset(split="test", num_scenes=1, frames_per_scene=6, height=64, width=96, mode="handheld")
    s = ds[2]
    b = {k: v[None] for k, v in s.items() if isinstance(v, torch.Tensor)}
    return b


def _err(b, T):
    warped, valid = g.warp(b[("color", 1, 0)], b["depth_gt"].clamp_min(1e-3), T, b[("K", 0)], b[("inv_K", 0)])
    m = (valid > 0) & (b["depth_gt"] > 0)
    return photometric_error(warped, b[("color", 0, 0)])[m].mean().item(), warped


def _error_pose():
    return g.pose_vec_to_mat(torch.tensor([[[0.0, 0.06, 0.02]]]), torch.tensor([[[0.05, -0.02, 0.03]]]))


def test_spoiled_initial_pose_corrected_by_inverse_error_composes_to_gt(pair):
    T_gt = pair[("T_gt", 1)]
    E = _error_pose()
    A0 = T_gt @ E  # the initial PoseNet's T_src_tgt, spoiled
    T = compose_residual(A0, [g.invert_pose(E)])
    assert torch.allclose(T, T_gt, atol=1e-5)
    e_gt, w_gt = _err(pair, T_gt)
    e_spoiled, _ = _err(pair, A0)
    e_final, w_final = _err(pair, T)
    assert e_final == pytest.approx(e_gt, abs=1e-4) and torch.allclose(w_final, w_gt, atol=1e-4)
    assert e_spoiled > 1.5 * e_gt


def test_two_residual_steps_compose_in_order(pair):
    T_gt = pair[("T_gt", 1)]
    E1, E2 = _error_pose(), g.pose_vec_to_mat(torch.tensor([[[0.03, 0.0, -0.04]]]), torch.tensor([[[0.0, 0.04, 0.0]]]))
    A0 = T_gt @ E2 @ E1  # v1 is off by E2 @ E1; the first residual undoes E1's inverse order ...
    T = compose_residual(A0, [g.invert_pose(E1), g.invert_pose(E2)])
    assert torch.allclose(T, T_gt, atol=1e-5)
    wrong = compose_residual(A0, [g.invert_pose(E2), g.invert_pose(E1)])  # rotations do not commute
    assert not torch.allclose(wrong, T_gt, atol=1e-3)


def test_network_forward_uses_the_conventions(pair, monkeypatch):
    """With the initial net returning the spoiled pose and the residual net E^-1, forward() returns T_gt, the first
    virtual view is the source warped by A_0, and that view fed to the residual is what the paper's Eq. 10 warps."""
    T_gt, E = pair[("T_gt", 1)], _error_pose()
    net = ResidualPoseNet(width=8, num_residual=1)
    monkeypatch.setattr(net, "initial", lambda t, s, later: T_gt @ E)
    seen = {}

    def residual(i, target, view):
        seen["view"] = view
        return g.invert_pose(E)
    monkeypatch.setattr(net, "residual", residual)
    out = net(pair[("color", 0, 0)], pair[("color", 1, 0)], torch.tensor([True]), pair["depth_gt"].clamp_min(1e-3),
              pair[("K", 0)], pair[("inv_K", 0)])
    assert torch.allclose(out["T"], T_gt, atol=1e-5)
    v1, _ = g.warp(pair[("color", 1, 0)], pair["depth_gt"].clamp_min(1e-3), T_gt @ E, pair[("K", 0)],
                   pair[("inv_K", 0)])
    assert torch.allclose(out["views"][0], v1) and torch.allclose(seen["view"], v1)


def test_initial_pose_is_inverted_for_earlier_sources():
    torch.manual_seed(0)
    net = ResidualPoseNet(width=8, num_residual=0).eval()
    with torch.no_grad():
        for m in net.decoder.modules():  # make the untrained head produce a clearly non-zero pose
            if isinstance(m, torch.nn.Conv2d):
                torch.nn.init.normal_(m.weight, std=0.2)
    a, b = torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        T_earlier = net.initial(a, b, torch.tensor([False]))  # b precedes a: net sees (b, a), pose inverted
        T_later = net.initial(b, a, torch.tensor([True]))  # a follows b: net sees (b, a) too
    assert g.rotation_angle_deg(T_later).item() > 0.01
    assert torch.allclose(T_earlier, g.invert_pose(T_later), atol=1e-6)


def test_zero_initialised_residual_starts_at_identity_and_learns():
    net = ResidualPoseNet(width=8, num_residual=2)
    x = torch.rand(2, 3, 64, 64)
    A = net.residual(0, x, x)
    assert torch.allclose(A, torch.eye(4).expand(2, 4, 4))
    (A[:, 1, 0] + A[:, 0, 3]).sum().backward()  # one rotation entry (r_z) and one translation
    grads = [p.grad for p in net.residual_decoders[0].parameters() if p.grad is not None]
    assert grads and any(gr.abs().sum() > 0 for gr in grads)
    assert math.isclose(net.num_residual, 2)


def test_virtual_views_are_inputs_no_gradient_into_depth_or_earlier_poses():
    torch.manual_seed(0)
    net = ResidualPoseNet(width=16, num_residual=1, zero_init_residual=False)
    tgt, src = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    K = torch.tensor([[[60.0, 0, 47.5, 0], [0, 60.0, 31.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]]).repeat(2, 1, 1)
    depth = torch.full((2, 1, 64, 96), 2.0, requires_grad=True)
    out = net(tgt, src, torch.tensor([True, True]), depth, K, torch.linalg.inv(K))
    assert not out["views"][0].requires_grad  # V_1 is synthesized from detached depth and pose
    out["T_res"][0].sum().backward()
    assert depth.grad is None  # the residual net's output does not reach the depth ...
    assert all(p.grad is None for p in net.decoder.parameters())  # ... nor the initial pose head
    out = net(tgt, src, torch.tensor([True, True]), depth, K, torch.linalg.inv(K))
    out["T"].sum().backward()  # the composed pose trains both heads
    assert all(p.grad is not None for p in net.decoder.parameters())
    assert all(p.grad is not None for p in net.residual_decoders[0].parameters())

"""The geometric initial pose (issue 34, ``model.recipe.pose_init = "geometry"``, mi_lib/data/geo_pose.py) and the
known-speed term (``train.known_speed``, :func:`mi_lib.losses.known_speed_loss`): known answers on the synthetic
world, the cache, the flip, the model's use of ("T_geo", f), the config checks."""
from pathlib import Path

import numpy as np
import pytest
import torch

from mi_lib.config.checks import check_config
from mi_lib.config.loading import resolve
from mi_lib.data import geo_pose
from mi_lib.data.common import make_sample
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.geometry import rotation_angle_deg
from mi_lib.losses import known_speed_loss

#: walkthrough test room 0, frames 0-7 at 192x288 (7 pairs, 3x the recipe's 64x96), measured 2026-12-24: mean
#: rotation error 0.16 deg (largest 0.29) against 1.00 deg of GT motion, every translation direction cosine >= 0.997. On all 304
#: walkthrough test pairs: 0.23 deg (0.23x the motion), cosine 0.985 (hand-held: 0.72 deg, 0.50x; cosine 0.93).
#: The bounds leave ~2x margin and stay far below the identity's error (the GT motion).
ROT_ERR_MAX_DEG = 0.35
TRANS_COS_MIN = 0.95


@pytest.fixture(scope="module")
def room():
    return SyntheticDataset("test", num_scenes=1, frames_per_scene=8, height=192, width=288, mode="walkthrough",
                            stride=1, cache=True)


def _T_gt(ds, a, b):
    """GT T_b_a: frame a's camera points -> frame b's."""
    return np.linalg.inv(ds.pose(0, b)) @ ds.pose(0, a)


def test_pair_pose_rotation_beats_the_identity_and_the_translation_points_right(room):
    errs, motion, coss = [], [], []
    for a in range(len(room.trajectory(0)) - 1):
        T, how = geo_pose.pair_pose(room.frame(0, a)[0], room.frame(0, a + 1)[0], room.K)
        G = _T_gt(room, a, a + 1)
        assert how == "essential"
        assert np.linalg.norm(T[:3, 3]) == pytest.approx(1.0, abs=1e-6)  # a direction: the length is the speed's
        errs.append(float(rotation_angle_deg(torch.from_numpy(G[:3, :3].T @ T[:3, :3]))))
        motion.append(float(rotation_angle_deg(torch.from_numpy(G[:3, :3]))))
        coss.append(float(T[:3, 3] @ G[:3, 3] / np.linalg.norm(G[:3, 3])))
    assert np.mean(errs) < ROT_ERR_MAX_DEG < np.mean(motion)
    assert min(coss) > TRANS_COS_MIN


def test_pair_pose_of_one_frame_twice_is_the_identity_rotation(room):
    T, how = geo_pose.pair_pose(room.frame(0, 0)[0], room.frame(0, 0)[0], room.K)
    assert how in ("essential", "rotation") and np.allclose(T[:3, :3], np.eye(3), atol=1e-6)


def test_pose_table_follows_the_gt_convention_scales_to_the_speed_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv(geo_pose.CACHE_ENV, str(tmp_path))
    ds = SyntheticDataset("test", num_scenes=1, frames_per_scene=5, height=64, width=96, mode="walkthrough",
                          stride=1, cache=False)
    speed = geo_pose.world_speed(ds)
    assert speed == pytest.approx(0.09)  # the walkthrough world at stride 1: 9 cm per kept frame
    tab = geo_pose.pose_table(ds, upscale=3)
    assert tab["T"].shape == (len(ds), 2, 4, 4) and (tab["method"] == "essential").all()
    for i in range(len(ds)):
        s = ds.get_sample(i, np.random.default_rng(0))
        for j, f in enumerate((-1, 1)):
            T, G = tab["T"][i, j].astype(np.float64), s[("T_gt", f)].double().numpy()
            assert np.linalg.norm(T[:3, 3]) == pytest.approx(speed, rel=1e-5)  # |f| = 1 kept frame
            assert float(rotation_angle_deg(torch.from_numpy(G[:3, :3].T @ T[:3, :3]))) < 1.0
            assert T[:3, 3] @ G[:3, 3] / np.linalg.norm(G[:3, 3]) / speed > 0.9
    assert list(tmp_path.glob("test_walkthrough_s0_*.npz")) == [Path(tab["path"])]
    monkeypatch.setattr(geo_pose, "pair_pose", lambda *a: pytest.fail("recomputed instead of read from the cache"))
    again = geo_pose.pose_table(ds, upscale=3)
    assert np.array_equal(again["T"], tab["T"])


def test_flipped_sample_carries_the_flipped_geometric_pose():
    ds = SyntheticDataset("test", num_scenes=1, frames_per_scene=4, height=64, width=96, mode="walkthrough",
                          stride=1, cache=False)
    si, k = ds.locate(0)
    frames = {f: ds.frame(si, k + f)[0] for f in ds.frame_ids}
    poses = {f: ds.pose(si, k + f) for f in ds.frame_ids}
    plain = make_sample(frames, ds.K, 64, 96, poses_c2w=poses)
    init = {f: plain[("T_gt", f)].double().numpy() for f in (-1, 1)}  # the GT as the "estimate": it must flip alike
    flipped = make_sample(frames, ds.K, 64, 96, poses_c2w=poses, flip=True, init_poses=init)
    for f in (-1, 1):
        assert torch.allclose(flipped[("T_geo", f)], flipped[("T_gt", f)], atol=1e-6)
        assert not torch.allclose(flipped[("T_geo", f)], plain[("T_gt", f)], atol=1e-4)


def _tiny(preset: str, **over):
    cfg = resolve(preset, overrides={"model.width": 8, "data.height": 64, "data.width": 96,
                                     "model.recipe.pose_init": "geometry", **over})
    from mi_lib.checkpoint import build_model
    torch.manual_seed(0)
    return build_model(cfg, load_imagenet=False).eval(), cfg


def _batch(n=2):
    ds = SyntheticDataset("test", num_scenes=1, frames_per_scene=5, height=64, width=96, mode="walkthrough",
                          stride=1, cache=False)
    rng = np.random.default_rng(1)
    ds.init_poses = rng.normal(0, 0.01, (len(ds), 2, 4, 4)).astype(np.float32) + np.eye(4, dtype=np.float32)
    items = [ds.get_sample(i, np.random.default_rng(i)) for i in range(n)]
    return {k: torch.stack([it[k] for it in items]) for k in items[0] if torch.is_tensor(items[0][k])}


@pytest.mark.parametrize("preset", ["monodepth2", "full"])
def test_model_takes_the_geometric_pose_as_its_initial_pose(preset):
    model, _ = _tiny(preset)
    b = _batch()
    with torch.no_grad():
        out = model(b, compute_source_depth=False)
    for f in (-1, 1):
        assert torch.equal(out[("T_init", f)], b[("T_geo", f)])
        # monodepth2: no residual block, the geometry is the pose; full: the zero-initialised residual starts at
        # the identity, so the composed pose starts at the geometry's
        assert torch.allclose(out[("T", f)], b[("T_geo", f)], atol=1e-6)
    del b[("T_geo", 1)]
    with pytest.raises(ValueError, match="T_geo"):
        model(b, compute_source_depth=False)


def test_known_speed_loss_is_zero_at_the_speed_and_the_norm_error_otherwise():
    v = 0.09
    T = torch.eye(4).repeat(3, 1, 1)
    T[:, :3, 3] = torch.tensor([[0.09, 0, 0], [0, 0.09, 0], [0.0, 0.0, -0.09]])
    outputs = {("T", -1): T, ("T", 1): T.clone(), ("T_init", -1): T, ("T_init", 1): T.clone()}
    assert float(known_speed_loss(outputs, (0, -1, 1), v)) == pytest.approx(0.0, abs=1e-7)
    far = T.clone()
    far[:, :3, 3] *= 3.0  # 0.27 m: 0.18 m too long
    assert float(known_speed_loss({("T", -1): far, ("T", 1): far}, (0, -1, 1), v)) == pytest.approx(0.18, rel=1e-5)
    # a gap of 2 frames expects twice the distance; initial and composed pose both count
    two = {("T", 2): far, ("T_init", 2): T}
    assert float(known_speed_loss(two, (0, 2), v)) == pytest.approx((0.09 + 0.09) / 2, rel=1e-5)
    t = far.clone().requires_grad_(True)
    known_speed_loss({("T", 1): t}, (0, 1), v).backward()
    assert (t.grad[:, :3, 3] * far[:, :3, 3]).sum() > 0  # the gradient shortens a too-long translation


def test_config_switches_default_to_the_paper_and_are_checked():
    cfg = resolve("full")
    assert cfg.model.recipe.pose_init == "posenet" and cfg.train.known_speed == 0.0
    for key, bad in (("model.recipe.pose_init", "colmap"), ("train.known_speed", -0.1),
                     ("model.recipe.pose_init_upscale", 0)):
        with pytest.raises(ValueError, match=key.replace(".", r"\.")):
            check_config(resolve("full", overrides={key: bad}))
    with pytest.raises(ValueError, match="synthetic"):
        check_config(resolve("full", overrides={"model.recipe.pose_init": "geometry", "data.name": "nyu"}))


def test_train_step_adds_the_weighted_known_speed_term():
    from mi_lib.train.step import train_step
    model, cfg = _tiny("monodepth2", **{"train.known_speed": 0.09, "train.known_speed_weight": 2.0,
                                        "model.recipe.pose_init": "posenet"})
    b = _batch()
    opt = torch.optim.SGD(model.parameters(), lr=0.0)
    terms = train_step(model.train(), b, opt, cfg)
    assert float(terms["speed"].detach()) > 0  # an untrained PoseNet's translation is ~1e-3 m, not 0.09
    with torch.no_grad():  # the same step's loss without the term, recomputed (lr 0: the weights did not move)
        from mi_lib import losses
        from mi_lib.train.step import loss_weights
        torch.manual_seed(0)
        base = losses.total(b, model(b, compute_source_depth=True), **loss_weights(cfg))
    assert float(terms["loss"].detach()) == pytest.approx(float(base["loss"]) + 2.0 * float(terms["speed"].detach()), abs=2e-4)


def test_odometry_of_a_geometric_model_starts_from_the_geometric_pose(tmp_path, monkeypatch):
    """evaluate_poses on a model with pose_init = geometry uses each sample's ("T_geo", 1), which
    synthetic_pose_sequences attaches: monodepth2 (no residual block) scores exactly the geometry's own odometry,
    computed here from the sequences' T_geo with the protocol's trajectory functions; without T_geo it refuses."""
    from mi_lib.evaluate.metrics import compute_ate, compute_rpe, relative_poses_to_trajectory
    from mi_lib.evaluate.protocols import evaluate_poses, synthetic_pose_sequences
    monkeypatch.chdir(tmp_path)  # the pose table's cache (runs/geo_pose/) lands here
    model, cfg = _tiny("monodepth2", **{"data.mode": "walkthrough", "data.extra": {"stride": 1}})
    seqs = synthetic_pose_sequences(cfg, num_scenes=1, frames=5)
    assert all(("T_geo", 1) in s for s in seqs[0])
    got = evaluate_poses(model, seqs)
    gt = relative_poses_to_trajectory([s[("T_gt", 1)].double().numpy() for s in seqs[0]])
    pr = relative_poses_to_trajectory([s[("T_geo", 1)].double().numpy() for s in seqs[0]])
    rpe_m, rpe_deg = compute_rpe(gt, pr, align_scale=True)
    assert got["rpe_deg"] == pytest.approx(rpe_deg, abs=1e-5) and got["rpe_m"] == pytest.approx(rpe_m, abs=1e-6)
    assert got["ate"] == pytest.approx(compute_ate(gt[:, :3, 3], pr[:, :3, 3], align="sim3"), abs=1e-6)
    assert got["rpe_deg"] < 0.5 * float(np.mean([float(rotation_angle_deg(s[("T_gt", 1)])) for s in seqs[0]]))
    bare = [[{k: v for k, v in s.items() if k != ("T_geo", 1)} for s in seqs[0]]]
    with pytest.raises(ValueError, match="T_geo"):
        evaluate_poses(model, bare)

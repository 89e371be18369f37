"""The synthetic world: exact GT (warping with GT depth and pose reproduces the target), determinism, disjoint splits,
the two indoor challenges (depth-range spread, rotation per mode), sample layout, bad input. Small sizes: fast."""
import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from mi_lib.data import stats
from mi_lib.data.synthetic.trajectory import CAMERA_MARGIN, MODES, clearance, make_trajectory
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.render import bench_render, default_intrinsics, render_frame
from mi_lib.data.synthetic.scene import make_scene, scene_seed
from mi_lib.geometry import warp, warp_depth

ROOT = Path(__file__).resolve().parents[1]


def _warp_errors(ds):
    """Mean |warped - target| over valid non-occluded pixels, and mean |source - target|, over all items/sources.

    The known per-frame exposure gain is divided out, so only geometry and resampling remain. Occlusion: the
    source's GT depth sampled at the projection must agree with the projected depth within 3 %.
    """
    warped, unwarped, kept, flips = [], [], [], 0
    for idx in range(len(ds)):
        s = ds[idx]
        si, k = ds.locate(idx)
        flipped = not torch.equal(s[("color", 0, 0)], _unflipped(ds, si, k))
        flips += flipped
        expo = ds.trajectory(si).exposure
        tgt, D = s[("color", 0, 0)][None], s["depth_gt"][None]
        K, iK = s[("K", 0)][None], s[("inv_K", 0)][None]
        for f in ds.frame_ids[1:]:
            src = (s[("color", f, 0)] * float(expo[k] / expo[k + f])).clamp(0, 1)[None]
            T = s[("T_gt", f)][None]
            out, valid = warp(src, D, T, K, iK)
            d_src = torch.from_numpy(np.ascontiguousarray(ds.frame(si, k + f)[1]))[None, None]
            if flipped:
                d_src = d_src.flip(-1)
            proj, sampled, _ = warp_depth(d_src, D, T, K, iK)
            m = (valid > 0) & ((sampled - proj).abs() < 0.03 * proj)
            err = (out - tgt).abs().mean(1, keepdim=True)
            warped.append(err[m].mean().item())
            unwarped.append((src - tgt).abs().mean().item())
            kept.append(m.float().mean().item())
    return np.mean(warped), np.mean(unwarped), np.mean(kept), flips


def _unflipped(ds, si, k):
    rgb, _ = ds.frame(si, k)
    return torch.from_numpy(rgb.astype(np.float32).transpose(2, 0, 1) / 255.0)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("size", [(64, 96), (96, 128)])
def test_gt_warp_reproduces_target(mode, size):
    ds = SyntheticDataset("test", num_scenes=2, frames_per_scene=4, height=size[0], width=size[1], mode=mode, seed=1)
    w, u, kept, _ = _warp_errors(ds)
    # measured: ratio 0.07-0.14, warped 0.005-0.008 (8-bit, bilinear resampling of textured surfaces)
    assert w < 0.2 * u, (w, u)
    assert w < 0.015
    assert u > 0.02  # the frames really move
    assert kept > 0.7


def test_gt_warp_with_flip_augmentation():
    """make_sample mirrors images, depth, K (cx' = W - 1 - cx) and the pose (F T F): the warp still holds."""
    ds = SyntheticDataset("val", num_scenes=2, frames_per_scene=4, height=64, width=96, flip=True, aug_seed=0, seed=2)
    w, u, _, flips = _warp_errors(ds)
    assert 0 < flips < len(ds)
    assert w < 0.2 * u, (w, u)


def test_z_depth_is_known_answer():
    """Camera level at the room centre looking along +x at the bare wall x = Lx: z-depth = Lx - x_c everywhere on it."""
    sc = make_scene(5, t=0.3)
    sc = dataclasses.replace(sc, box_lo=np.zeros((0, 3)), box_hi=np.zeros((0, 3)), kinds=[], cache={})
    c = sc.size / 2
    T = np.eye(4)
    T[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)  # camera x -> world -y, y -> -z, z -> +x
    T[:3, 3] = c
    for h, w in [(48, 64), (96, 128)]:
        out = render_frame(sc, T, None, h, w)
        wall = out["surface"] == 1
        assert wall.mean() > 0.5 and out["valid"].all()
        np.testing.assert_allclose(out["depth"][wall], sc.size[0] - c[0], rtol=1e-5)
        assert out["rgb"].dtype == np.float32 and 0 <= out["rgb"].min() and out["rgb"].max() <= 1
        assert out["rgb"][wall].std() > 0.01  # textured
    K = default_intrinsics(96, 128)
    np.testing.assert_allclose(K, [[518.9 * 0.2, 0, 64], [0, 518.9 * 0.2, 48], [0, 0, 1]])


def _reference_depth(sc, T, K, h, w):
    """Per-pixel loop: nearest positive hit over the room's 6 planes and every box (no vectorisation, no culling)."""
    R, o = T[:3, :3], T[:3, 3]
    out = np.zeros((h, w))
    for v in range(h):
        for u in range(w):
            d = R @ (np.linalg.inv(K) @ [u, v, 1.0])  # unit camera-z direction
            best = min(((sc.size[a] if d[a] > 0 else 0.0) - o[a]) / d[a] for a in range(3) if abs(d[a]) > 1e-12)
            for lo, hi in zip(sc.box_lo, sc.box_hi):
                with np.errstate(divide="ignore", invalid="ignore"):
                    t1, t2 = (lo - o) / d, (hi - o) / d
                near, far = np.nanmax(np.minimum(t1, t2)), np.nanmin(np.maximum(t1, t2))
                if near <= far and 1e-4 < near < best:
                    best = near
            out[v, u] = best
    return out


@pytest.mark.parametrize("mode", ["handheld", "mav"])
def test_vectorised_intersection_matches_reference(mode):
    sc = make_scene(4, t=0.7)
    tr = make_trajectory(sc, mode, num_frames=8, seed=1)
    K = default_intrinsics(12, 16)
    for k in (0, 7):
        got = render_frame(sc, tr.poses[k], K, 12, 16)["depth"]
        np.testing.assert_allclose(got, _reference_depth(sc, tr.poses[k], K, 12, 16), rtol=1e-4)


def test_deterministic_and_seeded():
    a = SyntheticDataset("train", num_scenes=2, frames_per_scene=3, height=64, width=96, seed=7)
    b = SyntheticDataset("train", num_scenes=2, frames_per_scene=3, height=64, width=96, seed=7, cache=False)
    c = SyntheticDataset("train", num_scenes=2, frames_per_scene=3, height=64, width=96, seed=8)
    for i in (0, 1):
        assert a.frame(i, 1)[0].tobytes() == b.frame(i, 1)[0].tobytes()
        assert a.frame(i, 1)[1].tobytes() == b.frame(i, 1)[1].tobytes()
        assert a.frame(i, 1)[0].tobytes() != c.frame(i, 1)[0].tobytes()
    sa, sb = a[1], b[1]
    assert all(torch.equal(sa[k], sb[k]) for k in sa if isinstance(sa[k], torch.Tensor))


def test_splits_are_disjoint():
    seeds = {sp: {scene_seed(0, sp, i) for i in range(20)} for sp in ("train", "val", "test")}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"])
    assert not (seeds["val"] & seeds["test"])
    tr = SyntheticDataset("train", num_scenes=2, frames_per_scene=2, frame_ids=(0, 1), height=64, width=96)
    te = SyntheticDataset("test", num_scenes=2, frames_per_scene=2, frame_ids=(0, 1), height=64, width=96)
    for i in range(2):
        assert not np.allclose(tr.scene(i).size, te.scene(i).size)
        assert tr.frame(i, 0)[0].tobytes() != te.frame(i, 0)[0].tobytes()


def test_room_sizes_and_depth_range_spread():
    small, large = make_scene(1, t=0.0), make_scene(1, t=1.0)
    assert np.all(small.size < [2.4, 2.4, 2.6]) and np.all(large.size > [10.5, 7.0, 3.9])
    assert large.num_boxes > small.num_boxes >= 4
    kinds = set(large.kinds) | set(make_scene(2, t=0.9).kinds)
    assert {"cabinet", "shelf", "table", "poster", "pillar"} <= kinds
    ds = SyntheticDataset("test", num_scenes=3, frames_per_scene=25, height=64, width=96)
    d = stats.depth_range_stats(ds, every=6)
    assert d["scene_spread"] >= 3.0, d["scene_max"]
    assert d["max_depth"].shape == (15,) and np.all(d["min_depth"] > 0.2)


def test_trajectories_collision_free_and_paced():
    for t in (0.0, 0.5, 1.0):
        sc = make_scene(11, t=t)
        for mode in MODES:
            tr = make_trajectory(sc, mode, num_frames=30, seed=3)
            pos = tr.raw_poses[:, :3, 3]
            assert clearance(sc, pos).min() >= CAMERA_MARGIN - 1e-6, (t, mode)
            R = tr.poses[:, :3, :3]
            np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
            step = np.linalg.norm(np.diff(tr.raw_poses[:, :3, 3], axis=0), axis=1)
            assert step.max() <= tr.trans_per_frame * 1.01 + 1e-9  # arc-length resampled (chords <= arcs)
            assert tr.poses.shape == (30, 4, 4) and len(tr.raw_poses) == 59


def test_rotation_and_parallax_statistics_per_mode():
    rows = {}
    for mode in MODES:
        ds = SyntheticDataset("train", num_scenes=3, frames_per_scene=12, height=64, width=96, mode=mode)
        r = stats.rotation_stats(ds)
        rows[mode] = r["rotation_summary"]["median"], r["translation_summary"]["median"]
    hand, mav, drive = rows["handheld"], rows["mav"], rows["driving"]
    assert 2.0 <= hand[0] <= 4.0 and 1.5 <= mav[0] <= 4.0 and drive[0] <= 0.5
    assert hand[0] > 5 * drive[0] and mav[0] > 3 * drive[0]
    for mode in MODES:
        assert 0.1 <= rows[mode][1] <= 0.2  # 10-20 cm per kept frame
    ds = SyntheticDataset("train", num_scenes=2, frames_per_scene=4, height=64, width=96)
    p = stats.parallax_stats(ds, width=128)
    assert p["parallax_summary"]["median"] > 3.0  # enough baseline for self-supervision
    assert p["rotation_summary"]["median"] > 3.0  # and indoor-like rotation
    custom = make_trajectory(ds.scene(0), "handheld", 20, stride=1, trans_per_frame=0.05, rot_per_frame=1.0)
    a, t = stats.relative_motion(custom.poses)
    assert abs(np.median(a) - 1.0) < 0.05 and abs(np.median(t) - 0.05) < 0.005


def test_walkthrough_films_across_the_room():
    """walkthrough: the path stays in one end third, the camera looks along the long axis towards the far end,
    pitched down, so the views share a layout: the floor (near) at the bottom, farther in the middle."""
    ends = set()
    for i, t in enumerate((0.2, 0.5, 1.0)):
        sc = make_scene(20 + i, t=t)
        for seed in range(3):
            tr = make_trajectory(sc, "walkthrough", num_frames=20, seed=seed)
            x = tr.raw_poses[:, 0, 3]
            (x0, _), (x1, _) = sc.clearing - [[-CAMERA_MARGIN] * 2, [CAMERA_MARGIN] * 2]
            fwd = tr.poses[:, :3, 2]  # camera z axis in the world
            toward_high = fwd[:, 0].mean() > 0
            ends.add(toward_high)
            third = (x1 - x0) / 3 + 1e-6
            assert (np.all(x <= x0 + third) if toward_high else np.all(x >= x1 - third)), (t, seed)
            yaw = np.degrees(np.arctan2(fwd[:, 1], fwd[:, 0] if toward_high else -fwd[:, 0]))
            assert np.abs(yaw).max() < 70, (t, seed)
            assert np.median(np.degrees(np.arcsin(fwd[:, 2]))) < -5  # looking down a little
    assert ends == {True, False}  # both ends are drawn
    shares = {}
    for mode in ("walkthrough", "handheld"):
        ds = SyntheticDataset("train", num_scenes=4, frames_per_scene=6, height=64, width=96, mode=mode)
        v, u = np.mgrid[0:64, 0:96]
        rays = np.stack([(u - ds.K[0, 2]) / ds.K[0, 0], (v - ds.K[1, 2]) / ds.K[1, 1], np.ones((64, 96))], -1)
        floor = []
        for i in range(4):
            for k in range(6):
                T_w_c = ds.trajectory(i).poses[k]
                p_w = (rays * ds.frame(i, k)[1][..., None]) @ T_w_c[:3, :3].T + T_w_c[:3, 3]  # (H, W, 3) world
                floor.append((p_w[..., 2] < 0.02).mean())  # share of floor pixels
        shares[mode] = np.mean(np.array(floor) > 0.05)  # share of views that show the floor
    assert shares["walkthrough"] >= 0.75 and shares["handheld"] <= 0.5, shares  # measured 0.875 and 0.25


def test_sample_layout_and_indexing():
    ds = SyntheticDataset("train", num_scenes=2, frames_per_scene=5, height=64, width=96, color_aug=True, aug_seed=0)
    assert len(ds) == 2 * 3 and ds.locate(0) == (0, 1) and ds.locate(5) == (1, 3)
    with pytest.raises(IndexError):
        ds[len(ds)]
    s = ds[4]
    for f in (0, -1, 1):
        for sc in range(4):
            for key in ("color", "color_aug"):
                x = s[(key, f, sc)]
                assert x.shape == (3, 64 >> sc, 96 >> sc) and x.dtype == torch.float32
    for sc in range(4):
        assert s[("K", sc)].shape == (4, 4) and s[("K", sc)].dtype == torch.float32
        torch.testing.assert_close(s[("K", sc)] @ s[("inv_K", sc)], torch.eye(4), atol=1e-5, rtol=0)
        assert s[("K", sc)][0, 0] == pytest.approx(518.9 * 96 / 640 / 2 ** sc, rel=1e-5)
    assert s["depth_gt"].shape == (1, 64, 96) and s["depth_gt"].dtype == torch.float32 and s["depth_gt"].min() > 0
    si, k = ds.locate(4)
    for f in (-1, 1):
        want = np.linalg.inv(ds.pose(si, k + f)) @ ds.pose(si, k)
        torch.testing.assert_close(s[("T_gt", f)], torch.from_numpy(want).float(), atol=1e-5, rtol=0)
    assert s["index"] == 4 and s["scene"] == "train-001"
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    assert batch[("color", 0, 0)].shape == (2, 3, 64, 96) and batch[("T_gt", 1)].shape == (2, 4, 4)
    one, two = ds.get_sample(2, np.random.default_rng(5)), ds.get_sample(2, np.random.default_rng(5))
    assert all(torch.equal(one[k], two[k]) for k in one if isinstance(one[k], torch.Tensor))
    jittered = [i for i in range(len(ds)) if not torch.equal(ds[i][("color_aug", 0, 0)], ds[i][("color", 0, 0)])]
    assert 0 < len(jittered) < len(ds) or len(ds) < 4


def test_cache_is_bounded():
    ds = SyntheticDataset("val", num_scenes=1, frames_per_scene=6, height=64, width=96, cache=2)
    for k in range(6):
        ds.frame(0, k)
    assert len(ds._frames) == 2


@pytest.mark.parametrize("kwargs, words", [
    (dict(height=0), "height"), (dict(width=100), "multiple of 32"), (dict(height=-32), "height"),
    (dict(frames_per_scene=2), "too few"), (dict(mode="walking"), "mode"), (dict(split="dev"), "split"),
    (dict(num_scenes=0), "num_scenes"), (dict(frame_ids=(-1, 1)), "frame_ids"), (dict(stride=0), "stride"),
])
def test_bad_input_raises(kwargs, words):
    with pytest.raises(ValueError, match=words):
        SyntheticDataset(**{"height": 64, "width": 96, **kwargs})


def test_render_and_trajectory_bad_input():
    sc = make_scene(0, t=0.0)
    with pytest.raises(ValueError, match="positive"):
        render_frame(sc, np.eye(4), None, 0, 64)
    with pytest.raises(ValueError, match="mode"):
        make_trajectory(sc, "car", 5)
    with pytest.raises(ValueError, match="num_frames"):
        make_trajectory(sc, "handheld", 0)
    with pytest.raises(ValueError, match="t must be"):
        make_scene(0, t=1.5)


def test_bench_render_returns_rate():
    assert bench_render(32, 32, 2) > 0


def _cli():
    spec = importlib.util.spec_from_file_location("make_synthetic", ROOT / "data_scripts" / "make_synthetic.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.cli


@pytest.mark.parametrize("args, words", [
    (["--scenes", "1", "--frames", "2", "--mode", "car"], "mode"),
    (["--scenes", "0", "--frames", "2"], "num_scenes"),
    (["--scenes", "1", "--frames", "2", "--width", "100"], "multiple of 32"),
    (["--scenes", "x", "--frames", "2"], "invalid int"),
])
def test_cli_user_errors_are_one_line(tmp_path, capsys, args, words):
    with pytest.raises(SystemExit) as e:
        _cli()(["--out", str(tmp_path / "o"), "--quiet", *args])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and words in err and "Traceback" not in err
    assert not any((tmp_path / "o").glob("seq-*"))


def test_cli_writes_sequences(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        _cli()(["--out", str(tmp_path), "--scenes", "1", "--frames", "2", "--height", "32", "--width", "32",
                "--quiet", "--mode", "driving"])
    assert e.value.code == 0
    assert sorted(p.name for p in (tmp_path / "seq-01").iterdir())[:3] == [
        "camera-intrinsics.txt", "frame-000000.color.png", "frame-000000.depth.png"]
    with pytest.raises(SystemExit) as e:  # refuses to overwrite silently
        _cli()(["--out", str(tmp_path), "--scenes", "1", "--frames", "2", "--height", "32", "--width", "32",
                "--quiet"])
    assert e.value.code == 2 and "already exists" in capsys.readouterr().err

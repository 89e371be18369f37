"""Figures / callbacks / tables of notebook 09 (mi_lib.lessons.n09_real_data), outside a kernel.

A synthetic sequence written to disk stands in for a real TUM one; the shipped real sample (shared/data/real) is
used too when present."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from mi_lib.data.io import write_png  # noqa: E402
from mi_lib.data.sequence import Sequence  # noqa: E402
from mi_lib.data.synthetic.dataset import SyntheticDataset  # noqa: E402
from mi_lib.lessons import n09_real_data as L  # noqa: E402

from mi_lib.data.samples import embedded_clip, shared_root  # noqa: E402
from lesson_contract import check_lesson

TUM = str(embedded_clip("tum_fr1_xyz"))  # the clip shipped in the package: always present


def _drawn(fig):
    assert isinstance(fig, Figure) and fig.axes
    fig.canvas.draw()
    plt.close(fig)


@pytest.fixture(scope="module")
def synth_seq(tmp_path_factory):
    """A 6-frame synthetic sequence on disk, in the Sequence record the real readers produce."""
    d = tmp_path_factory.mktemp("seq")
    ds = SyntheticDataset("test", num_scenes=1, frames_per_scene=6, height=64, width=96, frame_ids=(0,))
    rgb, depth = [], []
    for k in range(6):
        im, dep = ds.frame(0, k)
        rgb.append(str(d / f"{k}.png"))
        depth.append(str(d / f"{k}.npy"))
        write_png(rgb[-1], im)
        dep = dep.copy()
        dep[:4, :4] = 0  # a hole, as real sensors have
        np.save(depth[-1], dep)
    poses = np.stack([ds.pose(0, k) for k in range(6)])
    return Sequence(name="synthetic-seq", rgb=rgb, K=ds.K, poses=poses, depth=depth, depth_reader=np.load)


def test_tables():
    t = L.protocol_table()
    assert "nyu" in t and "45,471,41,601" in t and "synthetic" in t
    e = L.experiment_table()
    assert "nyu_full" in e and "7scenes_finetune" in e and "runs/nyu_full/last.pt" in e
    assert L.real_sources(None) == {} and L.real_sources("/nonexistent/folder") == {}


def test_tum_pair(synth_seq):
    s = L.tum_pair(synth_seq, 1, 3, 64, 96)
    assert s[("color", 0, 0)].shape == (3, 64, 96) and s["depth_gt"].shape == (1, 64, 96)
    want = np.linalg.inv(synth_seq.poses[3]) @ synth_seq.poses[1]  # T_src_tgt = inv(T_w_src) @ T_w_tgt
    np.testing.assert_allclose(s[("T_gt", 1)].double().numpy(), want, atol=1e-5)
    with pytest.raises(ValueError):
        L.tum_pair(synth_seq, 0, 6, 64, 96)


def _fake_warp_result(h, w):
    g = torch.Generator().manual_seed(0)
    mask = torch.ones(h, w, dtype=torch.bool)
    mask[:4, :4] = False
    return {"warped": torch.rand(3, h, w, generator=g), "mask": mask, "err_identity": torch.rand(h, w, generator=g),
            "err_warp": torch.rand(h, w, generator=g) / 2, "identity": 0.2461, "warp": 0.1234}


def test_draw_gt_warp_shows_what_it_is_given(synth_seq):
    fig = L.draw_gt_warp(L.tum_pair(synth_seq, 0, 3, 64, 96), _fake_warp_result(64, 96), "synthetic-seq", 0, 3)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "target: frame 0" and titles[1].startswith("source: frame 3 (")
    assert titles[3] == "rho(target, source): 0.2461" and titles[4] == "rho(target, warped): 0.1234"
    assert titles[5] == f"evaluated pixels ({(1 - 16 / (64 * 96)) * 100:.0f} %)"
    _drawn(fig)


def test_draw_real_prediction(synth_seq):
    depth = np.load(synth_seq.depth[0])
    res = {"image": np.zeros((*depth.shape, 3), np.float32), "pred": depth * 1.1, "ratio": 0.9,
           "model": {"abs_rel": 0.123}, "constant_depth": {"abs_rel": 0.2}}
    fig = L.draw_real_prediction(res, depth, "untrained")
    assert "untrained (x0.90), AbsRel 0.123" in [ax.get_title() for ax in fig.axes]
    _drawn(fig)


@pytest.mark.skipif(shared_root() is None, reason="shared/ not present (or hidden by MI_LIB_SHARED=none)")
def test_real_sources_lists_the_shared_samples():
    found = L.real_sources(shared_root() / "data" / "real")
    assert "tum_fr1_xyz" in found and set(found) <= set(L.REAL_SOURCES)


def test_point_clouds_depth_maps_and_motion_table(tmp_path):
    import cv2
    rng = np.random.default_rng(0)
    cloud = (rng.normal(size=(500, 3)).astype(np.float32) + [0, 0, 3], rng.integers(0, 256, (500, 3), np.uint8))
    fig = L.draw_point_clouds({"a": cloud, "b": (cloud[0] * 2, cloud[1])}, azim=30, elev=-15, max_points=100)
    assert len(fig.axes) == 2 and (fig.axes[0].azim, fig.axes[0].elev) == (30, -15)
    assert len(fig.axes[1].collections[0].get_offsets()) == 100 and "500 points (100 drawn)" in fig.axes[0].get_title()
    _drawn(fig)
    for k in range(6):
        cv2.imwrite(str(tmp_path / f"frame_{k:06d}_depth.png"), np.full((8, 8, 3), 40 * k, np.uint8))
    fig = L.draw_depth_maps(tmp_path, count=3)
    assert [ax.get_title() for ax in fig.axes] == ["frame_000000", "frame_000002", "frame_000005"]
    _drawn(fig)
    rep = {"gap": 2, "motion": [{"gap": 1, "pairs": 3, "rotation_deg": 0.5, "parallax_px": 1.1, "matches": 90},
                                {"gap": 2, "pairs": 3, "rotation_deg": 1.0, "parallax_px": 2.2, "matches": 80}]}
    lines = L.motion_table(rep).splitlines()
    assert len(lines) == 3 and lines[2].endswith("<- chosen") and not lines[1].endswith("<- chosen")


# ------------------------------------------------------------------ the notebook itself (issue 29's exercise contract)
def _notebook(name):
    import json
    from pathlib import Path
    return json.loads((Path(__file__).resolve().parents[1] / "notebooks" / name).read_text())


def test_notebook_09_exercise_contract_and_length():
    nb = _notebook("09_real_data.ipynb")
    md = check_lesson(nb, 9, 1900)
    titles = [s.splitlines()[0] for s in md if s.startswith("### Exercise")]
    assert not any("point cloud" in t for t in titles)  # back-projection is asked in 01-02

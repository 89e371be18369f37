"""Figures / callbacks / tables of notebook 09 (mi_lib.lessons.n09_real_data), outside a kernel.

A synthetic sequence written to disk stands in for a real TUM one; the shipped real sample (shared/data/real) is
used too when present."""
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from mi_lib.checkpoint import build_model  # noqa: E402
from mi_lib.config import resolve  # noqa: E402
from mi_lib.data.io import write_png  # noqa: E402
from mi_lib.data.sequence import Sequence  # noqa: E402
from mi_lib.data.synthetic import SyntheticDataset  # noqa: E402
from mi_lib.lessons import n09_real_data as L  # noqa: E402

from mi_lib.data.samples import embedded_clip, shared_root  # noqa: E402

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


def test_gt_warp_lowers_error(synth_seq):
    s = L.tum_pair(synth_seq, 1, 3, 64, 96)
    r = L.gt_warp(s)
    assert r["mask"].dtype == torch.bool and not r["mask"][:2, :2].any()  # the hole is excluded
    assert r["warp"] < r["identity"] and r["warp_l1"] < r["identity_l1"]
    same = L.gt_warp(L.tum_pair(synth_seq, 2, 2, 64, 96))
    assert same["identity"] == pytest.approx(0.0, abs=1e-6) and same["warp"] < 1e-2
    with pytest.raises(ValueError):
        L.tum_pair(synth_seq, 0, 6, 64, 96)


@pytest.mark.parametrize("target,offset", [(0, 0), (0, 1), (5, 3), (2, -2), (0, -5)])
def test_draw_gt_warp(synth_seq, target, offset, capsys):
    _drawn(L.draw_gt_warp(synth_seq, target, offset, 64, 96))
    f = L.gt_warp_widget(synth_seq, 64, 96)
    assert f(target=target, offset=offset) is None and f(target=target, offset=offset) is None
    assert not plt.get_fignums() and capsys.readouterr().out.count("Figure") == 1


def test_real_depth_eval(synth_seq):
    torch.manual_seed(0)
    model = build_model(resolve("full,tiny", None, {"data.height": 64, "data.width": 96}))
    from mi_lib.data.io import read_rgb
    rgb, depth = read_rgb(synth_seq.rgb[0]), np.load(synth_seq.depth[0])
    r = L.real_depth_eval(model, rgb, depth, synth_seq.K, 64, 64, 0.1, 20.0)
    assert r["pred"].shape == depth.shape and r["ratio"] > 0
    assert np.isfinite(r["model"]["abs_rel"]) and np.isfinite(r["constant_depth"]["abs_rel"])
    _drawn(L.draw_real_prediction(r, depth, "untrained"))


@pytest.mark.skipif(shared_root() is None, reason="shared/ not present (or hidden by MI_LIB_SHARED=none)")
def test_real_sources_lists_the_shared_samples():
    found = L.real_sources(shared_root() / "data" / "real")
    assert "tum_fr1_xyz" in found and set(found) <= set(L.REAL_SOURCES)


def test_real_tum_warp():
    from mi_lib.data import tum
    seq = tum.load_sequence(TUM)
    r = L.gt_warp(L.tum_pair(seq, 0, 3, 256, 320))
    assert r["warp"] < r["identity"]
    _drawn(L.draw_gt_warp(seq, 15, 5, 256, 320))


def _clip_run(root, tmp_path, frame_ids):
    from mi_lib.train import train
    cfg = L.clip_config(root, tmp_path / "run", 2, **{"train.threads": 1, "train.batch_size": 1,
                                                       "model.frame_ids": frame_ids})
    assert cfg.data.name == "tum" and cfg.data.root == str(root) and cfg.train.max_steps == 2
    assert cfg.model.v1_multiscale and cfg.model.pose_encoder == "correlation" and cfg.model.init_depth > 0
    run = train(cfg, resume=False, progress=False)
    assert run["step"] == 2 and (tmp_path / "run" / "last.pt").is_file()
    res = L.evaluate_clip(run["model"], cfg)
    assert cfg.data.color_aug and cfg.data.flip  # the caller's config is left as it was
    assert all(np.isfinite(v) for v in res["model"].values())
    return run, res


def test_clip_training_on_a_tum_fixture(tmp_path):
    from test_real_formats import make_tum
    make_tum(tmp_path / "clip")
    _, res = _clip_run(tmp_path / "clip", tmp_path, [0, -1, 1])
    assert res["n"] == 1  # 3 associated frames, sources one away: one target
    assert res["constant_depth"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)  # the fixture's GT is flat (1 m)


def test_clip_training_on_the_real_clip(tmp_path, capsys):
    from mi_lib.data import tum
    run, res = _clip_run(TUM, tmp_path, [0, -2, 2])
    seq = tum.load_sequence(TUM)
    assert res["n"] == len(seq) - 4
    _drawn(L.draw_clip_frame(run["model"], seq, 3, 96, 128))
    f = L.clip_frame_widget(run["model"], seq, 96, 128)
    assert f(index=0) is None and f(index=1) is None
    assert capsys.readouterr().out.count("Figure") == 1

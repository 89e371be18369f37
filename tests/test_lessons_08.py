"""Figures / callbacks of notebook 08 (mi_lib.lessons.n08_evaluation) draw without error, outside a kernel.

Uses untrained tiny models at 64x96 (the shipped checkpoints are not needed)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from mi_lib.checkpoint import build_model  # noqa: E402
from mi_lib.config import resolve  # noqa: E402
from mi_lib.data.synthetic import SyntheticDataset  # noqa: E402
from mi_lib.evaluate import Protocol, evaluate_poses, protocol_for  # noqa: E402
from mi_lib.lessons import n08_evaluation as L  # noqa: E402

OVER = {"data.height": 64, "data.width": 96}


def _drawn(fig):
    assert isinstance(fig, Figure) and fig.axes
    fig.canvas.draw()
    plt.close(fig)


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    return {p: build_model(resolve(f"{p},tiny", None, OVER)).eval() for p in ("monodepth2", "full")}


@pytest.fixture(scope="module")
def test_set():
    return SyntheticDataset("test", num_scenes=1, frames_per_scene=5, height=64, width=96, frame_ids=(0,))


def test_median_scaling_example_undoes_scale():
    ex = L.median_scaling_example(scale=3.7, noise=0.0)
    assert ex["ratio"] == pytest.approx(1 / 3.7)
    assert ex["scaled"]["abs_rel"] < 1e-12 and ex["raw"]["abs_rel"] == pytest.approx(2.7)
    noisy = L.median_scaling_example(scale=0.5, noise=0.2)
    assert noisy["scaled"]["abs_rel"] < noisy["raw"]["abs_rel"]
    with pytest.raises(ValueError):
        L.median_scaling_example(scale=0.0)


@pytest.mark.parametrize("scale,noise", [(2.0, 0.1), (0.1, 0.0), (10.0, 0.5), (1.0, 0.0)])
def test_draw_median_scaling(scale, noise, capsys):
    _drawn(L.draw_median_scaling(scale, noise))
    cb = L.widget_callback(L.draw_median_scaling)
    cb(scale=scale, noise=noise), cb(scale=scale, noise=noise)
    assert not plt.get_fignums() and capsys.readouterr().out.count("Figure") == 1


def test_comparison(models, test_set, capsys):
    proto = protocol_for("synthetic")
    pred, ratio, err = L.predict_scaled(models["full"], test_set[0], proto)
    assert pred.shape == (64, 96) and ratio > 0 and np.isfinite(err["abs_rel"])
    f = L.comparison_widget(test_set, models, proto)
    for i in (0, len(test_set) - 1):  # the first call draws nothing, the second displays and closes
        assert f(index=i) is None and not plt.get_fignums()
    assert capsys.readouterr().out.count("Figure") == 1
    _drawn(L.draw_comparison(len(test_set) - 1, test_set, models, proto))
    _drawn(L.draw_comparison(1, test_set, {"full": models["full"]}, Protocol(0.1, 20.0, (10, 470, 20, 620))))
    with pytest.raises(ValueError):
        L.draw_comparison(len(test_set), test_set, models, proto)


def test_pose_sequences_and_trajectories(models):
    cfg = resolve("full,tiny", None, OVER)
    seqs = L.pose_sequences(cfg, num_scenes=1, frames=3)
    assert len(seqs) == 1 and len(seqs[0]) == 2 and ("T_gt", 1) in seqs[0][0]
    gt, pred = L.trajectories(models["full"], seqs[0])
    assert gt.shape == pred.shape == (3, 4, 4) and np.allclose(gt[0], np.eye(4))
    res = evaluate_poses(models["full"], seqs)  # the lesson chains the poses as evaluate_poses does
    g, p = gt[:, :3, 3], pred[:, :3, 3]
    from mi_lib.metrics import compute_ate
    assert compute_ate(g, p) == pytest.approx(res["ate"], rel=1e-6, abs=1e-9)
    _drawn(L.draw_trajectories({"full": models["full"]}, seqs[0]))
    _drawn(L.draw_trajectories({}, seqs[0]))


def test_depth_structure_and_verdict(models, test_set):
    pred_s, gt_s = L.depth_structure(models["full"], test_set, n=2)
    assert pred_s >= 0 and gt_s > 0

    class Flat(torch.nn.Module):
        def predict_depth(self, x):
            return torch.full_like(x[:, :1], 2.0)
    assert L.depth_structure(Flat(), test_set, n=2)[0] < 1e-6
    assert "tie" in L.versus_constant(0.3001, 0.3, "m")
    assert "10 % better" in L.versus_constant(0.27, 0.3, "m")
    assert "worse" in L.versus_constant(0.4, 0.3, "m")

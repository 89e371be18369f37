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
from mi_lib.config.loading import resolve  # noqa: E402
from mi_lib.data.synthetic.dataset import SyntheticDataset  # noqa: E402
from mi_lib.evaluate.protocols import Protocol, evaluate_poses, protocol_for  # noqa: E402
from mi_lib.lessons import n08_evaluation as L  # noqa: E402
from mi_lib.evaluate.protocols import synthetic_pose_sequences  # noqa: E402
from mi_lib.train.log import train_log_series  # noqa: E402
from mi_lib.lessons.widgets import figure_widget  # noqa: E402
from lesson_contract import check_lesson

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
def test_draw_median_scaling(scale, noise):
    _drawn(L.draw_median_scaling(scale, noise))


def test_median_scaling_widget():
    import ipywidgets as widgets
    controls = {"scale": widgets.FloatLogSlider(value=2.0, min=-1, max=1), "noise": widgets.FloatSlider(value=0.1)}
    box = figure_widget(L.draw_median_scaling, controls)
    assert repr(box.default_view) == "<Figure size 900x350 with 2 Axes>"
    first = bytes(box.image.value)
    controls["noise"].value = 0.4
    assert bytes(box.image.value) != first and not plt.get_fignums()


def test_comparison(models, test_set):
    proto = protocol_for("synthetic")
    pred, ratio, err = L.predict_scaled(models["full"], test_set[0], proto)
    assert pred.shape == (64, 96) and ratio > 0 and np.isfinite(err["abs_rel"])
    import ipywidgets as widgets
    index = widgets.IntSlider(value=0, max=len(test_set) - 1)  # the notebook's widget over the test samples
    box = figure_widget(L.draw_comparison, {"index": index}, dataset=test_set, models=models, protocol=proto)
    assert repr(box.default_view) == "<Figure size 1040x260 with 4 Axes>"  # image, 2 models, GT: 2.6 in each
    first = bytes(box.image.value)
    index.value = len(test_set) - 1
    assert bytes(box.image.value) != first and not plt.get_fignums()
    _drawn(L.draw_comparison(len(test_set) - 1, test_set, models, proto))
    _drawn(L.draw_comparison(1, test_set, {"full": models["full"]}, Protocol(0.1, 20.0, (10, 470, 20, 620))))
    with pytest.raises(ValueError):
        L.draw_comparison(len(test_set), test_set, models, proto)


def test_pose_sequences_and_trajectories(models):
    cfg = resolve("full,tiny", None, OVER)
    seqs = synthetic_pose_sequences(cfg, num_scenes=1, frames=3)
    assert len(seqs) == 1 and len(seqs[0]) == 2 and ("T_gt", 1) in seqs[0][0]
    gt, pred = L.trajectories(models["full"], seqs[0])
    assert gt.shape == pred.shape == (3, 4, 4) and np.allclose(gt[0], np.eye(4))
    res = evaluate_poses(models["full"], seqs)  # the lesson chains the poses as evaluate_poses does
    g, p = gt[:, :3, 3], pred[:, :3, 3]
    from mi_lib.evaluate.metrics import compute_ate
    assert compute_ate(g, p) == pytest.approx(res["ate"], rel=1e-6, abs=1e-9)
    fig = L.draw_trajectories(seqs[0], {"full": pred})  # one sequence: its trajectory
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["ground truth", f"full (ATE {res['ate'] * 100:.1f} cm)"]  # the table's ATE
    _drawn(fig)
    _drawn(L.draw_trajectories(seqs[0], {}))
    two = synthetic_pose_sequences(cfg, num_scenes=2, frames=3)
    preds = {n: [L.trajectories(m, q)[1] for q in two] for n, m in models.items()}
    fig = L.draw_trajectories(two, preds, figsize=(8, 4))  # one panel per sequence, as evaluate_poses averages
    assert len(fig.axes) == 2 and fig.get_size_inches().tolist() == [8, 4]
    ates = [evaluate_poses(models["full"], [q])["ate"] for q in two]
    for ax, ate in zip(fig.axes, ates):  # each panel's legend: its own sequence's ATE, colours kept
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert texts[2] == f"full (ATE {ate * 100:.1f} cm)" and texts[1].startswith("monodepth2 (ATE")
        assert [l.get_color() for l in ax.lines[2:]] == ["C1", "C2"]
    _drawn(fig)
    with pytest.raises(ValueError):
        L.draw_trajectories([], preds)
    with pytest.raises(ValueError, match="one predicted trajectory per sequence"):
        L.draw_trajectories(two, {"full": preds["full"][:1]})


def test_pose_sequences_use_the_configs_trajectory_parameters():
    """The odometry runs at the motion per frame the model trained on (cfg.data.extra, e.g. the recipe's stride 1),
    not at the trajectory mode's default stride (2, twice the motion)."""
    def step(stride):
        cfg = resolve("full,tiny", None, {**OVER, "data.mode": "walkthrough", "data.extra": {"stride": stride}})
        seq = synthetic_pose_sequences(cfg, num_scenes=1, frames=4)[0]
        return np.mean([float(s[("T_gt", 1)][:3, 3].norm()) for s in seq])
    assert step(2) == pytest.approx(2 * step(1), rel=0.1)


def _write_log(path, rows):
    from mi_lib.train.log import MetricsLog
    log = MetricsLog(path)
    for r in rows:
        log.write(**r)


def test_train_log_series(tmp_path):
    rows = [{"step": st, "epoch": 0, "split": "train", "loss": 1.0, "automask_frac": 0.5} for st in (25, 50, 75)]
    rows.append({"step": 50, "split": "val", "val_abs_rel": 0.2})
    # a resumed run (checkpoint at 50) logs 75 again: the later row wins, and the run goes on to 100
    rows += [{"step": 75, "epoch": 0, "split": "train", "loss": 1.0, "automask_frac": 0.2},
             {"step": 100, "epoch": 0, "split": "train", "loss": 1.0, "automask_frac": 0.1}]
    _write_log(tmp_path / "log.csv", rows)
    s = train_log_series(tmp_path / "log.csv", ("automask_frac", "loss"))
    assert s["step"].tolist() == [25, 50, 75, 100]
    assert s["automask_frac"].tolist() == [0.5, 0.5, 0.2, 0.1] and s["loss"].tolist() == [1.0] * 4
    with pytest.raises(ValueError, match="val_abs_rel"):
        train_log_series(tmp_path / "log.csv", ("val_abs_rel",))  # a val column: not in the train rows
    _write_log(tmp_path / "val.csv", [{"step": 50, "split": "val", "val_abs_rel": 0.2}])
    with pytest.raises(ValueError, match="no train rows"):
        train_log_series(tmp_path / "val.csv")
    fig = L.draw_log_series({"a": s, "b": s}, dashed=("b",), ylabel="share", title="t", figsize=(6, 3))
    assert fig.get_size_inches().tolist() == [6, 3]
    assert [l.get_linestyle() for l in fig.axes[0].lines] == ["-", "--"]
    assert "step 100: 0.10" in fig.axes[0].get_legend().get_texts()[0].get_text()
    _drawn(fig)


def test_train_log_series_reads_the_shipped_stage1_logs():
    from mi_lib.checkpoint import shipped_checkpoint
    for name in ("monodepth2", "full"):  # full's stage 1 was stopped at step 2250 and resumed from step 2000
        s = train_log_series(shipped_checkpoint(name).parent / "log_stage1.csv")
        assert s["step"][-1] == 3000 and (np.diff(s["step"]) == 25).all()
        assert ((s["automask_frac"] >= 0) & (s["automask_frac"] <= 1)).all()


def test_versus_constant():
    assert "tie" in L.versus_constant(0.3001, 0.3, "m")
    assert "10 % better" in L.versus_constant(0.27, 0.3, "m")
    assert "worse" in L.versus_constant(0.4, 0.3, "m")


def test_draw_intervals_marks_only_the_comparisons_wholly_below_zero():
    panels = {"a": {"better": {"diff": -0.04, "lo": -0.07, "hi": -0.02},
                    "tie": {"diff": 0.0, "lo": -0.01, "hi": 0.01}},
              "b": {"worse": {"diff": 0.02, "lo": 0.01, "hi": 0.03}}}
    fig = L.draw_intervals(panels)
    ax_a, ax_b = fig.axes
    assert [t.get_text() for t in ax_a.get_yticklabels()] == ["better", "tie"] and ax_b.get_title() == "b"
    dots = [ln for ln in ax_a.lines if ln.get_marker() == "o"]
    bars = [ln for ln in ax_a.lines if ln.get_marker() in ("None", "", None) and len(ln.get_xdata()) == 2
            and ln.get_linestyle() == "-"]
    assert [tuple(b.get_xdata()) for b in bars] == [(-0.07, -0.02), (-0.01, 0.01)]
    assert [d.get_color() for d in dots] == ["C3", "0.3"]  # red only where the whole interval is below 0
    plt.close(fig)


# ------------------------------------------------------------------ the notebook itself (issue 29's exercise contract)
def _notebook(name):
    import json
    from pathlib import Path
    return json.loads((Path(__file__).resolve().parents[1] / "notebooks" / name).read_text())


def test_notebook_08_verdict_first_two_halves_and_exercise_contract():
    nb = _notebook("08_evaluation_ablation.ipynb")
    md = check_lesson(nb, 8, 2700)
    heads = [s.splitlines()[0] for s in md]
    verdict, part_a, part_b = (heads.index(h) for h in ("## The verdict", "# Part A · Evaluation",
                                                         "# Part B · Is the ablation real?"))
    assert verdict < part_a < part_b
    assert any("paired interval across seeds" in h for h in heads[part_b:])  # the ablation's exercise
    assert "not shipped yet" in "\n".join(md)  # the shared-pose-stage control: said, no numbers quoted

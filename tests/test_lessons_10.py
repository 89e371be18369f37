"""Data and figures of notebook 10 (mi_lib.lessons.n10_failures), outside a kernel, on a tiny synthetic batch.

The diagnostics and experiments are the notebook's cells and are asserted there."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from mi_lib.data.loader import make_dataset  # noqa: E402
from mi_lib.lessons import n10_failures as L  # noqa: E402
from mi_lib.model import gt_poses  # noqa: E402
from mi_lib.lessons.widgets import figure_widget  # noqa: E402
from lesson_contract import check_lesson


def _drawn(fig):
    assert isinstance(fig, Figure) and fig.axes
    fig.canvas.draw()
    plt.close(fig)


@pytest.fixture(scope="module")
def small():
    torch.set_num_threads(1)
    cfg = L.small_config(overrides={"data.num_scenes": 1, "data.frames_per_scene": 6})
    ds = make_dataset(cfg, "train")
    batch = L.batch_of(ds, [0, 2])
    return cfg, batch, gt_poses(batch)


def test_batch_of_and_gt_poses(small):
    _, batch, T = small
    assert "scene" not in batch and batch[("color", 0, 0)].shape[0] == batch["depth_gt"].shape[0] == 2
    assert set(T) == {-1, 1} and all(T[f] is batch[("T_gt", f)] and T[f].shape == (2, 4, 4) for f in T)
    assert set(gt_poses(batch, frame_ids=(0, 1))) == {1}


def test_small_config_keeps_the_recipe():
    cfg = L.small_config()
    assert cfg.model.recipe.init_depth == 2.5 and cfg.model.recipe.v1_multiscale and cfg.model.recipe.pose_encoder == "correlation"
    assert (cfg.data.num_scenes, cfg.data.frames_per_scene, cfg.data.color_aug, cfg.data.flip) == (4, 12, False, False)
    assert L.small_config(overrides={"model.recipe.init_depth": 0.0}).model.recipe.init_depth == 0.0


def test_draw_free_depth(small):
    _, batch, _ = small
    gt = batch["depth_gt"]
    res = {"steps": [0, 5, 10], "photometric": [0.02, 0.012, 0.009], "abs_rel": [0.2, 0.25, 0.3], "depth": gt * 1.3}
    fig = L.draw_free_depth(res, batch, gt_loss=0.01, index=1)
    np.testing.assert_array_equal(fig.axes[3].images[0].get_array(), res["depth"][1, 0].numpy())
    _drawn(fig)


def _curves():
    """Loss curves of the notebook's layout: a minimum at factor 1, v1 wider."""
    k = np.array([0.5, 1.0, 2.0, 4.0])
    no_v1 = np.array([0.05, 0.01, 0.04, 0.08])
    v1 = np.array([0.03, 0.015, 0.025, 0.05])
    per_scale = {f"photometric/{s}": v1 * (1 + s) / 2.5 for s in range(4)}
    return {"factors": k, False: {"photometric": no_v1}, True: {"photometric": v1, **per_scale}}


def test_basin_ratio_reads_the_curve_in_log_factor():
    curves = _curves()
    assert L.basin_ratio(curves, 1.0, False) == pytest.approx(1.0)
    assert L.basin_ratio(curves, 2.0, False) == pytest.approx(4.0)
    assert L.basin_ratio(curves, 0.5, True) == pytest.approx(2.0)
    assert L.basin_ratio(curves, 2 ** 0.5, False) == pytest.approx(2.5)  # halfway in log factor
    assert L.basin_ratio(curves, 2 ** 1.5, True) == pytest.approx((0.025 + 0.05) / 2 / 0.015)


def test_draw_scale_curves_and_widget():
    curves = _curves()
    fig = L.draw_scale_curves(curves, factor=1.5)
    assert len(fig.axes[1].get_lines()) == 4 + 1  # the four scales and the marker line
    _drawn(fig)
    _drawn(L.draw_scale_curves(curves))
    import ipywidgets as widgets
    factor = widgets.FloatLogSlider(value=2.0, min=np.log10(0.5), max=np.log10(4.0))  # the notebook's widget
    box = figure_widget(L.draw_scale_curves, {"factor": factor}, curves)
    first = bytes(box.image.value)
    factor.value = 0.7
    assert bytes(box.image.value) != first and not plt.get_fignums()


def test_draw_runs():
    hist = [(5 * i, {"photometric": 0.05 - 0.001 * i, "smoothness": 0.01, "automask_frac": 0.3}) for i in range(1, 5)]
    _drawn(L.draw_runs({"a": hist, "b": hist[:2]}))
    _drawn(L.draw_runs({"a": hist}, terms=("photometric",)))


def test_stored_numbers_are_the_readmes():
    from pathlib import Path
    text = (Path(L.__file__).resolve().parents[1] / "checkpoints" / "README.md").read_text()
    for v in ("0.0082", "0.0073", "0.97", "0.164", "0.187", "1.57 -> 1.18"):
        assert v in text
    assert L.STORED["loss_free_depth"] < L.STORED["loss_gt_depth"]


# ------------------------------------------------------------------ the notebook itself (issue 29's exercise contract)
def _notebook(name):
    import json
    from pathlib import Path
    return json.loads((Path(__file__).resolve().parents[1] / "notebooks" / name).read_text())


def test_notebook_10_exercise_contract_and_one_place_per_figure():
    nb = _notebook("10_what_goes_wrong.ipynb")
    md = check_lesson(nb, 10, 1700)
    text = "\n".join(md)
    assert "cosine near 0" not in text and "06_residual_pose.ipynb" in text  # full's rotation error: 06's figure
    code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    assert "np.trace" not in code and ".diagonal(" not in code  # rotation from the trace: asked in 06 only

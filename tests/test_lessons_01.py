"""Notebook 01 presentation code (mi_lib.lessons.n01_indoor): every callback and figure function draws without error
for typical and edge widget values, on a tiny synthetic world."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from mi_lib import geometry  # noqa: E402
from mi_lib.data import stats  # noqa: E402
from mi_lib.data.synthetic.trajectory import MODES  # noqa: E402
from mi_lib.lessons import n01_indoor as n01  # noqa: E402
from mi_lib.lessons.widgets import figure_widget  # noqa: E402


@pytest.fixture(scope="module")
def world():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield n01.IndoorWorld(num_scenes=2, frames_per_scene=4, height=64, width=96)
    torch.set_num_threads(n)


def _is_fig(fig, n_axes):
    assert isinstance(fig, matplotlib.figure.Figure)
    assert len(fig.axes) >= n_axes
    plt.close(fig)


@pytest.mark.parametrize("mode", ["handheld", "mav", "driving"])
@pytest.mark.parametrize("scene,frame,fixed", [(0, 0, True), (1, 3, False), (5, -2, True)])  # last: clipped
def test_draw_frame(world, mode, scene, frame, fixed):
    _is_fig(world.draw_frame(scene, frame, mode, fixed), 3)


@pytest.mark.parametrize("mode", ["handheld", "driving"])
@pytest.mark.parametrize("scene,frame", [(0, 0), (1, 2), (1, 99)])
def test_draw_pixel_motion(world, mode, scene, frame):
    _is_fig(world.draw_pixel_motion(mode, scene, frame), 3)


def test_bad_mode(world):
    with pytest.raises(ValueError, match="mode"):
        world.draw_frame(0, 0, "flying")
    with pytest.raises(ValueError, match="mode"):
        world.draw_pixel_motion("flying")


def test_tables_and_stat_plots(world):
    table = world.scene_table()
    assert table.count("\n") == 2 and "train-001" in table
    _is_fig(world.draw_floor_plans(scene=0), 2)
    st = {"depth": stats.depth_range_stats(world.datasets["handheld"]),  # as the notebook's cell computes them
          "rotation": {m: stats.rotation_stats(ds) for m, ds in world.datasets.items()},
          "parallax": {m: stats.parallax_stats(ds, width=96) for m, ds in world.datasets.items()}}
    _is_fig(n01.plot_depth_ranges(st["depth"]), 2)
    _is_fig(n01.plot_depth_ranges(st["depth"], scene_t=[1.0, 0.0]), 2)
    _is_fig(n01.plot_rotation(st["rotation"]), 2)
    _is_fig(n01.plot_rotation({"handheld": st["rotation"]["handheld"]}), 2)
    _is_fig(n01.plot_motion(st["parallax"]), 2)


def test_view_synthesis_teaser(world):
    s = world.datasets["handheld"][0]
    target, source = s[("color", 0, 0)][None], s[("color", 1, 0)][None]
    warped, valid = geometry.warp(source, s["depth_gt"][None].clamp_min(1e-3), s[("T_gt", 1)][None],
                                  s[("K", 0)][None], s[("inv_K", 0)][None])
    e0, e1 = (target - source).abs().mean(1)[0], (target - warped).abs().mean(1)[0] * valid[0, 0]
    fig = n01.draw_view_synthesis(target, source, warped, e0, e1, (float(e0.mean()), 0.01))
    assert [ax.get_title() for ax in fig.axes[3:]] == [f"|target - source|  mean {float(e0.mean()):.3f}",
                                                      "|target - warped|  mean 0.010"]
    _is_fig(fig, 5)


def test_browser_widget(world):
    """The notebook's sequence browser: the default view is drawn at creation, each control redraws it."""
    import ipywidgets as widgets
    before = set(plt.get_fignums())
    controls = {"scene": widgets.IntSlider(value=0, max=1), "frame": widgets.IntSlider(value=0, max=3),
                "mode": widgets.Dropdown(options=list(MODES), value="handheld"), "fixed_scale": widgets.Checkbox()}
    box = figure_widget(world.draw_frame, controls, rows=[["scene", "frame"], ["mode", "fixed_scale"]])
    assert repr(box.default_view) == "<Figure size 960x256 with 4 Axes>"  # 12 x 3.2 in at 80 dpi, and a colour bar
    seen = {bytes(box.image.value)}
    for name, value in (("mode", "driving"), ("scene", 1), ("frame", 3), ("fixed_scale", True)):
        controls[name].value = value
        seen.add(bytes(box.image.value))
    assert len(seen) == 5 and set(plt.get_fignums()) == before

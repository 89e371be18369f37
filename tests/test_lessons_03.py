"""Notebook 03 presentation code (mi_lib.lessons.n03_losses): callbacks draw for typical and edge widget values;
the loss set-ups behind the notebook's checks give the expected orderings (min <= average, static camera fully
auto-masked, GT depth beats a constant depth in the total loss)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from mi_lib.lessons import n03_losses as n03  # noqa: E402


@pytest.fixture(scope="module")
def lab():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield n03.LossLab(num_scenes=2, frames_per_scene=8, height=64, width=96, scene=0, frame=3, gap=1)
    torch.set_num_threads(n)


def _is_fig(fig, n_axes):
    assert isinstance(fig, matplotlib.figure.Figure)
    assert len(fig.axes) >= n_axes
    plt.close(fig)


@pytest.mark.parametrize("kind", n03.PRED_KINDS)
@pytest.mark.parametrize("alpha", [0.0, 0.85, 1.0])
def test_draw_photometric(lab, alpha, kind):
    _is_fig(lab.draw_photometric(alpha, kind), 5)


@pytest.mark.parametrize("scene,frame,gap", [(1, 3, 3), (0, 0, 1), (1, 7, 0)])  # edges: clipped frame, gap 0 -> 1
def test_draw_min_reprojection(lab, scene, frame, gap):
    _is_fig(lab.draw_min_reprojection(scene, frame, gap), 6)
    r = lab.reprojection_errors(scene, frame, gap)
    assert bool((r["min"] <= r["avg"] + 1e-7).all())


@pytest.mark.parametrize("example", n03.AUTOMASK_EXAMPLES)
def test_draw_automask(lab, example):
    _is_fig(lab.draw_automask(example), 5)


def test_automask_examples(lab):
    assert lab.automask_example("static camera")["automask_frac"] > 0.9
    assert lab.automask_example("moving camera")["automask_frac"] < 0.2
    r = lab.automask_example("object moving with the camera")
    assert float((~r["keep"])[r["object"]].float().mean()) > 0.8


@pytest.mark.parametrize("noise", [0.0, 0.05, 0.3])
def test_draw_smoothness(lab, noise):
    _is_fig(lab.draw_smoothness(noise), 6)


@pytest.mark.parametrize("scale,noise", [(1.0, 0.0), (0.5, 0.3), (2.0, 0.1)])
def test_draw_consistency(lab, scale, noise):
    _is_fig(lab.draw_consistency(scale, noise), 4)


def test_consistency_values(lab):
    assert lab.consistency()["mean"] < 0.02
    assert abs(lab.consistency(scale=1.2)["mean"] - 0.2 / 2.2) < 0.02


@pytest.mark.parametrize("tau,gamma", [(1e-3, 0.05), (1e-4, 0.0), (1e-1, 1.0)])
def test_draw_total(lab, tau, gamma):
    _is_fig(lab.draw_total(tau, gamma), 1)


def test_total_losses(lab):
    r = lab.total_losses(indices=(0, 6))
    gt, const = r["GT depth + GT pose"], r["constant depth + GT pose"]
    assert gt["loss"] < const["loss"] and const["smoothness"] == 0.0
    assert r == lab.total_losses(indices=(0, 6))  # deterministic tie-break noise
    zero = lab.total_losses(gamma=0.0, indices=(0, 6))["GT depth + GT pose"]
    assert zero["consistency"] == 0.0


def test_bad_arguments(lab):
    with pytest.raises(ValueError, match="kind"):
        lab.prediction("blur")
    with pytest.raises(ValueError, match="example"):
        lab.automask_example("rain")

"""Notebook 04 lessons (mi_lib.lessons.n04_baseline): every figure callback draws, at default and edge values."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from mi_lib.checkpoint import load_pretrained  # noqa: E402
from mi_lib.config.loading import resolve  # noqa: E402
from mi_lib.evaluate.diagnose import input_dependence  # noqa: E402
from mi_lib.evaluate.protocols import protocol_for  # noqa: E402
from mi_lib.geometry import disp_to_depth  # noqa: E402
from mi_lib.lessons import common  # noqa: E402
from mi_lib.lessons import n04_baseline as L  # noqa: E402
from mi_lib.model import MonoIndoor  # noqa: E402


@pytest.fixture(scope="module")
def rooms():
    return common.load_rooms(64, 96, num_frames=2, candidates=3)


def _check(fig):
    assert isinstance(fig, matplotlib.figure.Figure) and fig.axes
    plt.close(fig)


def test_format_shapes_and_count_parameters():
    table = L.format_shapes([("input image", (1, 3, 64, 96)), ("econv1 (1/2)", (1, 16, 32, 48))])
    assert table.splitlines() == ["input image   (1, 3, 64, 96)", "econv1 (1/2)  (1, 16, 32, 48)"]
    conv = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.Conv2d(4, 2, 1, bias=False))
    assert common.count_parameters(conv) == (3 * 4 * 9 + 4) + 4 * 2  # weights and biases of every layer


def test_sigma_of_depth_inverts_eq8():
    sigma = torch.linspace(0, 1, 11)
    depth = disp_to_depth(sigma, 0.1, 10.0)[1]
    np.testing.assert_allclose(L.sigma_of_depth(depth.numpy(), 0.1, 10.0), sigma.numpy(), atol=1e-5)


def test_wasted_fraction():
    assert L.wasted_fraction(0.1, 10.0, 0.1, 10.0) == pytest.approx(0.0)
    assert L.wasted_fraction(0.1, 10.0, 0.1, 10.0, "depth") == pytest.approx(0.0)
    assert L.wasted_fraction(20, 30, 0.1, 10.0) == pytest.approx(1.0)  # entirely outside: clipped, nothing used
    assert 0 < L.wasted_fraction(1.0, 2.0, 0.1, 10.0) < 1
    with pytest.raises(ValueError):
        L.wasted_fraction(1, 2, 0.1, 10, "log")


def test_rooms_and_stats(rooms):
    assert tuple(rooms) == common.ROOM_NAMES
    st = common.room_stats(rooms)
    assert st["hall"]["max"] > 2.5 * st["bathroom"]["max"]
    for r in rooms.values():
        assert r["images"].shape == (2, 3, 64, 96) and r["depths"].shape == (2, 1, 64, 96)


@pytest.mark.parametrize("lo,hi", [(0.1, 10.0), (0.01, 2.0), (0.5, 100.0), (0.99, 1.0)])
def test_draw_disp_to_depth(rooms, lo, hi):
    _check(L.draw_disp_to_depth(lo, hi, common.room_stats(rooms)))
    _check(L.draw_disp_to_depth(lo, hi))


def test_draw_disp_to_depth_rejects_bad_range():
    with pytest.raises(ValueError):
        L.draw_disp_to_depth(2.0, 1.0)


def test_room_histograms_and_predictions(rooms):
    _check(L.draw_room_histograms(rooms))
    _check(L.draw_room_histograms(rooms, 0.5, 3.0))
    torch.manual_seed(0)
    model = MonoIndoor(resolve("monodepth2,tiny").model).eval()
    out = model.depth_forward(rooms["hall"]["images"][:1])
    _check(L.draw_multiscale(out, rooms["hall"]["images"][0]))
    with torch.no_grad():
        preds = {name: {"pred": model.predict_depth(r["images"]), "abs_rel_raw": 0.5, "abs_rel_median": 0.2}
                 for name, r in rooms.items()}  # the notebook's cells compute the errors
    for frame in (0, 1, 99, -5):
        _check(L.draw_prediction(rooms, preds, frame))


def test_shared_depth_range_keeps_an_out_of_range_prediction_visible(rooms):
    """The bug of the stored notebook: the prediction was coloured on the GT's range only, so a bathroom prediction
    entirely farther than the GT came out solid black. The shared range covers both maps."""
    gt = rooms["bathroom"]["depths"][0, 0].numpy()
    far = torch.from_numpy(3.0 * gt.max() + np.linspace(0.0, 1.0, gt.size).reshape(gt.shape)).float()
    lo, hi = L.shared_depth_range(gt, far.numpy())
    assert lo <= np.percentile(gt[gt > 0], 2) and hi >= np.percentile(far.numpy(), 98)
    assert L.shared_depth_range(np.zeros((2, 2))) == (0.0, 1.0)
    preds = {name: {"pred": far.expand_as(r["depths"]).clone(), "abs_rel_raw": 1.0, "abs_rel_median": 0.1}
             for name, r in rooms.items()}
    fig = L.draw_prediction(rooms, preds, 0)
    panel = np.asarray(fig.axes[1].images[0].get_array(), dtype=float)  # row "bathroom", column "prediction"
    plt.close(fig)
    assert panel.max() > 40 and len(np.unique(panel.reshape(-1, 3), axis=0)) > 10  # not one solid (black) colour


def test_test_images_spread_over_the_split_and_input_dependence_of_the_shipped_baseline():
    """The notebook's input-dependence cell (issue 31): n04.test_images takes evenly spaced test images with their GT,
    and the shipped baseline's map hardly varies across them while GT does."""
    model, cfg = load_pretrained("monodepth2")
    images, gts = L.test_images(cfg, 6)
    assert images.shape == (6, 3, cfg.data.height, cfg.data.width) and gts.shape == (6, 1, cfg.data.height, cfg.data.width)
    assert 0 <= float(images.min()) and float(images.max()) <= 1 and float(gts.max()) > 0
    assert not torch.equal(images[0], images[-1])  # different images, not one repeated
    proto = protocol_for(cfg.data.name)
    with torch.no_grad():
        pred = model.eval().predict_depth(images)
    assert input_dependence(gts[:, 0], gts[:, 0], proto.min_depth, proto.max_depth) == pytest.approx(1.0)
    assert input_dependence(pred[:, 0], gts[:, 0], proto.min_depth, proto.max_depth) < 0.05  # one map for every image

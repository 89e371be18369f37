"""Notebook 05 lessons (mi_lib.lessons.n05_factorization, n05_scale_probe): every figure callback draws, at default and
edge values, from data computed as the notebook computes it; the data helpers return what they document."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from mi_lib.config.loading import resolve  # noqa: E402
from mi_lib.lessons import common  # noqa: E402
from mi_lib.lessons import n05_factorization as L  # noqa: E402
from mi_lib.model import MonoIndoor  # noqa: E402


@pytest.fixture(scope="module")
def rooms():
    return common.load_rooms(64, 96, num_frames=1, candidates=2)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return MonoIndoor(resolve("full,tiny").model).eval()


def _check(fig):
    assert isinstance(fig, matplotlib.figure.Figure) and fig.axes
    plt.close(fig)


@pytest.mark.parametrize("S,rel_min", [(3.0, 0.01), (0.5, 0.001), (10.0, 0.5), (20.0, 0.99)])
def test_draw_factorization(rooms, S, rel_min):
    _check(L.draw_factorization(S, rel_min, common.room_stats(rooms)))


def test_draw_factorization_rejects_bad_values():
    with pytest.raises(ValueError):
        L.draw_factorization(3.0, 1.5)


def test_draw_relative_depth(rooms):
    _check(L.draw_relative_depth(rooms, 0))


def test_format_rows_aligns_columns_and_leaves_zero_parameters_blank():
    rows = [("econv5 (input)", (1, 128, 2, 3), 0), ("Attention", (1, 128, 2, 3), 66048), ("S", ((1, 1), (1, 11)), 0)]
    lines = L.format_rows(rows).splitlines()
    assert lines[0].split() == ["block", "output", "shape", "params"] and len(lines) == 4
    col = lines[0].index("params")
    assert lines[2][col:] == "66,048" and lines[1][col:] == "" and lines[3][col:] == ""
    assert lines[3].index("((1, 1), (1, 11))") == lines[0].index("output shape")


@pytest.mark.parametrize("center,T,tilt", [(4.0, 1.0, 0.0), (0.0, 0.05, 0.0), (10.0, 20.0, -10.0), (5.5, 1.0, 10.0)])
def test_prob_head(center, T, tilt):
    d = L.prob_head_demo(center, T, tilt)
    with torch.no_grad():  # "features" is the head's input: the notebook writes Eq. 11 out from it
        s, p = d["head"](torch.as_tensor(d["features"])[None])
        np.testing.assert_allclose(d["head"].fc(torch.as_tensor(d["features"])).numpy(), d["logits"], rtol=1e-6)
    np.testing.assert_allclose(p[0].numpy(), d["probs"], rtol=1e-6)
    assert float(s) == pytest.approx(d["scale"])
    assert d["probs"].sum() == pytest.approx(1.0, abs=1e-5)
    assert d["scale"] == pytest.approx(float((d["bins"] * d["probs"]).sum()), abs=1e-4)
    assert 0.0 <= d["scale"] <= 10.0
    _check(L.draw_prob_head(center, T, tilt))


def test_prob_head_figure_leaves_the_random_stream_alone():
    """The widget redraws it any number of times: the notebook's later random draws must not depend on that."""
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    _check(L.draw_prob_head(4.0, 1.0, 0.0))
    assert torch.equal(torch.rand(3), expected)


def test_prob_head_constant_shift_invariant():
    a = L.prob_head_demo(4.0, 1.0, 0.0)
    head = a["head"]
    with torch.no_grad():
        head.fc.bias.add_(3.0)
    feat = torch.as_tensor(a["logits"])[None]  # any input: compare with and without the shift
    with torch.no_grad():
        p1 = head(feat)[1]
        head.fc.bias.sub_(3.0)
        p0 = head(feat)[1]
    torch.testing.assert_close(p0, p1)


def test_attention(model, rooms):
    img = rooms["hall"]["images"][:1]
    with torch.no_grad():
        A = model.depth_forward(img)["attention"][0].numpy()  # as the notebook draws it
    h, w = 2, 3  # econv5 of 64 x 96
    d = {"attention": A, "grid": (h, w), "image": img[0].permute(1, 2, 0).numpy()}
    assert A.shape == (h * w, h * w)
    ent = L.attention_entropy(A)
    assert np.all((ent >= -1e-6) & (ent <= 1 + 1e-6))
    assert L.attention_entropy(np.full((4, 4), 0.25)) == pytest.approx(np.ones(4))
    assert L.attention_entropy(np.eye(4)) == pytest.approx(np.zeros(4), abs=1e-9)
    for x, y in ((0, 0), (w - 1, h - 1), (99, -3)):
        _check(L.draw_attention(d, x, y))


def test_room_frames():
    f = L.room_frames(64, 96, num_scenes=3, frames=2, frame_step=2)
    assert f["images"].shape == (6, 3, 64, 96) and 0 <= f["images"].min() and f["images"].max() <= 1
    assert len(f["depths"]) == 6 and f["depths"][0].shape == (64, 96) and all((d > 0).any() for d in f["depths"])
    assert f["scene"].tolist() == [0, 0, 1, 1, 2, 2] and f["names"] == ["test-000", "test-001", "test-002"]
    assert f["t"][0] < 0.1 and f["t"][2] > 0.9  # the size schedule: a bathroom, then a hall
    far = [float(d.max()) for d in f["depths"]]
    assert max(far[2:4]) > 2 * max(far[0:2])


def _scale_data(model, **kw):
    """The notebook's section 5 data, small: room_frames and the model's S and depth."""
    f = L.room_frames(64, 96, num_scenes=2, frames=2, frame_step=2)
    with torch.no_grad():
        out = model.depth_forward(f["images"])
    gt = [d[d > 0] for d in f["depths"]]
    return {**f, "scale": out["scale"][:, 0].numpy(), "probs": out["scale_probs"].numpy(),
            "bins": model.scale_net.head.bins.numpy(), "d_max": 10.0, "gt_max": np.array([g.max() for g in gt]),
            "gt_median": np.array([np.median(g) for g in gt]),
            "pred_median": out[("depth", 0, 0)].flatten(1).median(1).values.numpy(), **kw}


def test_scale_figures(model):
    data = _scale_data(model)
    _check(L.draw_scale_vs_depth(data))
    for i in (0, 3, 10):
        _check(L.draw_scene_scale(data, i))
    _check(L.draw_scene_scale(dict(data, probs=None), 1))  # a head without bins (direct, log)


def test_scale_vs_depth_constant_prediction_draws_without_warning(model):
    import warnings
    data = _scale_data(model, scale=np.full(4, 5.0), pred_median=np.full(4, 1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check(L.draw_scale_vs_depth(data))


def test_probe_data():
    """The probe's data (docs/recipe_history.md, "The controlled probe"): its config has the scale stage's switches,
    the plain training set is the augmented one without augmentation, and probe_set picks evenly spaced images of
    every room."""
    from mi_lib.lessons import n05_scale_probe as probe
    cfg = probe.probe_config(rooms=2, frames=8)
    m = cfg.model
    assert m.diagnostics.oracle_pose and m.recipe.rel_normalize and m.scale_head == "log" and m.recipe.scale_fc_act == "leaky"
    assert cfg.train.gamma == 0.0 and cfg.data.num_scenes == 2
    train, plain, test = probe.probe_datasets(cfg, test_rooms=3)
    assert cfg.data.color_aug  # left unchanged
    assert (train.num_scenes, plain.num_scenes, test.num_scenes) == (2, 2, 3) and test.split == "test"
    assert train.color_aug and train.flip and not (plain.color_aug or plain.flip)
    for room in (0, 1):  # the same rooms, rendered alike
        assert all(np.array_equal(a, b) for a, b in zip(train.frame(room, 3), plain.frame(room, 3)))
    assert torch.equal(plain[0][("color_aug", 0, 0)], plain[0][("color", 0, 0)])
    tps = plain.targets_per_scene
    x, gt, room = probe.probe_set(plain, per_room=3)
    assert x.shape == (6, 3, 64, 96) and room.tolist() == [0, 0, 0, 1, 1, 1] and (gt > 0.1).all()
    torch.testing.assert_close(x[3], plain[tps][("color", 0, 0)])  # room 1's first target
    torch.testing.assert_close(x[5], plain[2 * tps - 1][("color", 0, 0)])  # ... and its last
    x1, gt1, _ = probe.probe_set(plain)  # one image per room: the middle one
    torch.testing.assert_close(x1[0], plain[tps // 2][("color", 0, 0)])
    gt_mid = plain[tps // 2]["depth_gt"][0]
    assert gt1[0] == pytest.approx(float(gt_mid[(gt_mid > 0.1) & (gt_mid < 20.0)].median()))


def test_draw_scale_probe():
    from mi_lib.lessons import n05_scale_probe as probe
    rng = np.random.default_rng(0)
    res = {"steps": np.arange(10, 60, 10), "S": rng.uniform(1, 5, (5, 3)), "gt": np.array([1.5, 4.0, 2.5]),
           "train_S": rng.uniform(1, 5, 6), "train_gt": rng.uniform(1, 5, 6), "test_S": rng.uniform(1, 5, 4),
           "test_gt": rng.uniform(1, 5, 4)}
    fig = probe.draw_scale_probe(res, res["test_S"], res["test_gt"])
    fig.canvas.draw()
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 6  # per room: S over the steps and its GT median
    assert [len(c.get_offsets()) for c in fig.axes[1].collections] == [6, 4, 4]
    _check(fig)


def test_rebuilt_with_keeps_the_shared_weights_and_tiny_train_set():
    """Exercise 5.4's helpers: the rebuilt model holds the trained weights of every tensor it shares (a log head's
    output layer, of another shape, starts fresh), and the tiny set has the requested rooms."""
    from mi_lib.lessons import n05_scale_probe as probe
    cfg = resolve("full,tiny")
    torch.manual_seed(0)
    trained = MonoIndoor(cfg.model).eval()
    leaky, lcfg = probe.rebuilt_with(trained, cfg, {"model.recipe.scale_fc_act": "leaky"})
    assert lcfg.model.recipe.scale_fc_act == "leaky" and cfg.model.recipe.scale_fc_act != "leaky"
    assert isinstance(leaky.scale_net.fc[1], torch.nn.LeakyReLU) and not leaky.training
    ref = trained.state_dict()
    assert all(torch.equal(v, ref[k]) for k, v in leaky.state_dict().items())
    logm, _ = probe.rebuilt_with(trained, cfg, {"model.scale_head": "log"})
    own = logm.state_dict()
    fresh = [k for k in own if own[k].shape != ref.get(k, own[k][None]).shape or k not in ref]
    assert fresh and all(k.startswith("scale_net.head") for k in fresh)
    assert all(torch.equal(own[k], ref[k]) for k in own if k not in fresh)
    ds = probe.tiny_train_set(cfg, rooms=2, frames=4)
    assert ds.num_scenes == 2 and len(ds) == 2 * ds.targets_per_scene

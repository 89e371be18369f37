"""Figures / callbacks of notebook 07 (mi_lib.lessons.n07_training) draw without error, outside a kernel."""
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from mi_lib.config.loading import resolve  # noqa: E402
from mi_lib.lessons import n07_training as L  # noqa: E402
from mi_lib.lessons.widgets import figure_widget  # noqa: E402
from mi_lib.train.schedule import lr_at  # noqa: E402


def _drawn(fig):
    assert isinstance(fig, Figure) and fig.axes
    fig.canvas.draw()
    plt.close(fig)


def _rows(n=12):
    rows = []
    for i in range(1, n + 1):
        rows.append({"step": float(10 * i), "epoch": float(i // 4), "split": "train", "lr": 1e-4 if i < 8 else 1e-5,
                     "seconds": float(i), "loss": 0.2 - 0.01 * i, "photometric": 0.19 - 0.01 * i,
                     "smoothness": 0.02, "consistency": 0.01, "automask_frac": 0.5})
        if i % 4 == 0:
            rows.append({"step": float(10 * i), "epoch": float(i // 4), "split": "val", "val_abs_rel": 0.3 - 0.01 * i,
                         "val_rmse": 1.0, "val_a1": 0.5})
    return rows


def test_schedule():
    cfg = resolve("full")
    lr = L.lr_schedule(cfg)
    assert len(lr) == 40 and lr[19] == pytest.approx(1e-4) and lr[20] == pytest.approx(1e-5)
    spe = 3  # the figure's epochs are the trainer's per-step rates, epoch by epoch (no warm-up in the paper)
    assert lr == pytest.approx([lr_at(cfg, k, spe) for k in range(0, 40 * spe, spe)], rel=1e-12)
    for epochs in (None, 1, 21, 60):
        _drawn(L.draw_schedule(cfg, epochs))
    with pytest.raises(ValueError):
        L.lr_schedule(cfg, 0)


def test_live_curve_records_and_draws(capsys):
    live = L.LiveLossCurve(total_steps=10, display=False)
    assert not live.finite()  # nothing recorded yet
    _drawn(live.figure())  # empty history still draws
    for s in (2, 4, 6):
        live(s, {"loss": 0.1 / s, "photometric": 0.09 / s, "smoothness": 0.01})
    assert live.finite() and [s for s, _ in live.history] == [2, 4, 6]
    _drawn(live.figure())
    live(8, {"loss": float("nan"), "photometric": 0.1})
    assert not live.finite()
    _drawn(L.draw_loss_curves(live.history, ("loss", "photometric", "missing_term")))
    shown = L.LiveLossCurve(display=True)  # outside a kernel IPython prints reprs: must not fail
    shown(1, {"loss": 0.1, "photometric": 0.1})
    capsys.readouterr()
    plt.close("all")


def test_log_plots():
    rows = _rows()
    assert L.log_terms(rows) == ["lr", "loss", "photometric", "smoothness", "consistency", "automask_frac"]
    assert L.log_terms(rows, "val") == ["val_abs_rel", "val_rmse", "val_a1"]
    for term in ("photometric", "loss", "lr", "val_abs_rel", "automask_frac"):
        for smooth in (1, 3, 100):
            for log_y in (False, True):
                _drawn(L.draw_log(rows, term, smooth, log_y))
    _drawn(L.draw_log(rows[:1], "photometric", 5))  # a single row
    with pytest.raises(ValueError, match="no 'train' row"):
        L.draw_log(rows, "not_a_term")


def test_log_widget_redraws_per_term():
    """The notebook's widget over the log: one view per term, smoothing and axis; no figure left open."""
    import ipywidgets as widgets
    rows = _rows()
    terms = L.log_terms(rows) + L.log_terms(rows, "val")
    controls = {"term": widgets.Dropdown(options=terms, value="photometric"), "smooth": widgets.IntSlider(value=5),
                "log_y": widgets.Checkbox(value=False)}
    box = figure_widget(L.draw_log, controls, rows)
    assert repr(box) == "FigureWidget(draw_log: term='photometric', smooth=5, log_y=False)"
    seen = {bytes(box.image.value)}
    for term in ("val_abs_rel", "lr"):
        controls["term"].value = term
        seen.add(bytes(box.image.value))
    controls["log_y"].value = True
    seen.add(bytes(box.image.value))
    assert len(seen) == 4 and not plt.get_fignums()


def test_start_end():
    rows = _rows()
    start, end = L.start_end(rows, "photometric", n=3)
    assert start == pytest.approx(0.17) and end == pytest.approx(0.08)
    s1, e1 = L.start_end(rows[:1], "photometric", n=3)  # fewer rows than n: both ends are that row
    assert s1 == e1 and math.isfinite(s1)
    assert L.lr_changes(rows) == [(10, 1e-4), (80, 1e-5)] and L.lr_changes([]) == []
    x, y = L.log_series(rows, "val_abs_rel", "val")
    assert np.array_equal(x, [40.0, 80.0, 120.0])

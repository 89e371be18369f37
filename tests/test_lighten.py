"""The notebooks as stored in git (mi_lib.lessons.course: lighten_png, lighten_notebook, the `lighten` verb that
`make notebooks` runs): the widget state goes, widget views stay (their model id blanked), every PNG is re-encoded
smaller at the same size within what a reader sees (a gentle ramp moves <= 2 levels: no contour line), text outputs,
sources and cell ids stay, lightening twice changes nothing, and the stored course weighs <= 5 MB."""
import base64
import copy
import io
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from mi_lib.lessons.course import (BLOCK, MAX_SHIFT, SMOOTH_SHIFT, WIDGET_VIEW, lighten_notebook,  # noqa: E402
                                   lighten_png, main, notebook_weight)
from mi_lib.lessons.widgets import figure_png  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
STORED_LIMIT = 5_000_000  # bytes, the ten notebooks together (issue 28)


def _png(a) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return buf.getvalue()


def _pixels(png: bytes):
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _block_shift(a, b) -> float:
    """The largest |mean| of b - a over BLOCK x BLOCK blocks (sizes divisible by BLOCK)."""
    d = (b - a).astype(float)
    h, w = d.shape[0] // BLOCK, d.shape[1] // BLOCK
    return float(np.abs(d.reshape(h, BLOCK, w, BLOCK, 3).mean(axis=(1, 3))).max())


def lesson_figure() -> bytes:
    """A figure like the course's: curves with a legend beside a smooth field with a colour bar."""
    fig, (ax, im) = plt.subplots(1, 2, figsize=(6, 2.4), dpi=80)
    t = np.linspace(0, 6, 200)
    for k in range(4):
        ax.plot(t, np.sin(t + k) * np.exp(-t / (k + 2)), label=f"run {k}")
    ax.legend()
    y, x = np.mgrid[0:48, 0:64]
    fig.colorbar(im.imshow(np.hypot(x - 40, y - 20) + 3 * np.sin(x / 5.0), cmap="magma"), ax=im)
    return figure_png(fig)


def test_lighten_png_keeps_a_lesson_figure_as_a_reader_sees_it():
    png = lesson_figure()
    light = lighten_png(png)
    a, b = _pixels(png), _pixels(light)
    assert b.shape == a.shape and len(light) < 0.75 * len(png)
    assert np.abs(b - a).max() <= MAX_SHIFT
    white = (a == 255).all(axis=2)
    assert (b[white] == 255).all()  # the page around the axes stays the page's white
    assert lighten_png(light) == light


def test_a_gentle_ramp_moves_at_most_two_levels():
    """A smooth two-colour ramp (2,601 colours): 32 levels or a 256-colour palette would draw contour lines, so the
    ramp keeps 64 levels (no channel moves more than 2)."""
    y, x = np.mgrid[0:128, 0:256]
    a = np.stack([40 + 50 * x / 255, 100 + 50 * y / 127, np.full(x.shape, 60.0)], axis=2).round().astype(np.uint8)
    png = _png(a)
    b = _pixels(lighten_png(png))
    assert np.abs(b - a).max() <= 2 and _block_shift(a, b) <= SMOOTH_SHIFT
    levels32 = np.rint(np.rint(a * (31 / 255)) * (255 / 31))  # what 32 levels would do: a visible step
    assert _block_shift(a, levels32) > SMOOTH_SHIFT


def test_few_colours_stay_exact_and_transparency_is_kept():
    flag = np.zeros((60, 90, 3), np.uint8)
    flag[:, 30:60] = (255, 255, 255)
    flag[:, 60:] = (200, 16, 46)
    png = _png(flag)
    light = lighten_png(png)
    assert np.array_equal(_pixels(light), flag) and len(light) <= len(png)
    rgba = np.dstack([flag, np.full(flag.shape[:2], 128, np.uint8)])
    see_through = _png(rgba)
    assert lighten_png(see_through) is see_through


def _notebook(png: bytes) -> dict:
    """A stored, executed notebook: a markdown cell; a widget cell (the widget view, then its default view as a
    static PNG, base64 in lines as some writers store it) with a printed line; an output holding a widget view
    beside its own image; the widgets' state in the metadata, the Image's PNG among its buffers."""
    b64 = base64.b64encode(png).decode()
    state = {"abc": {"model_name": "ImageModel", "state": {"format": "png"},
                     "buffers": [{"data": b64, "encoding": "base64", "path": ["value"]}]}}
    view = {WIDGET_VIEW: {"model_id": "abc", "version_major": 2, "version_minor": 0},
            "text/plain": ["FigureWidget(draw_field: k=1)"]}
    outputs = [{"output_type": "display_data", "metadata": {}, "data": view},
               {"output_type": "display_data", "metadata": {},
                "data": {"image/png": [b64[i:i + 76] + "\n" for i in range(0, len(b64), 76)],
                         "text/plain": ["<Figure size 480x192 with 3 Axes>"]}},
               {"output_type": "stream", "name": "stdout", "text": ["loss 0.1234\n"]}]
    both = {"output_type": "display_data", "metadata": {},
            "data": {WIDGET_VIEW: {"model_id": "def", "version_major": 2, "version_minor": 0}, "image/png": b64,
                     "text/plain": ["Image(value=b'...')"]}}
    return {"nbformat": 4, "nbformat_minor": 5,
            "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3"},
                         "widgets": {"application/vnd.jupyter.widget-state+json": {
                             "state": state, "version_major": 2, "version_minor": 0}}},
            "cells": [{"cell_type": "markdown", "id": "intro", "metadata": {}, "source": ["# A lesson"]},
                      {"cell_type": "code", "id": "widget", "execution_count": 1, "metadata": {},
                       "source": ["show(figure_widget(draw_field, controls))"], "outputs": outputs},
                      {"cell_type": "code", "id": "image", "execution_count": 2, "metadata": {},
                       "source": ["image"], "outputs": [both]}]}


def test_lighten_notebook_drops_the_widget_state_and_keeps_every_text():
    png = lesson_figure()
    nb = _notebook(png)
    kept = copy.deepcopy(nb)
    light = lighten_notebook(nb)
    assert nb == kept  # the input is not modified
    assert light["metadata"] == {"kernelspec": nb["metadata"]["kernelspec"]}
    for a, b in zip(nb["cells"], light["cells"]):
        assert (a["id"], a["source"], a["metadata"]) == (b["id"], b["source"], b["metadata"])
    widget, static, printed = light["cells"][1]["outputs"]
    assert widget["data"] == {WIDGET_VIEW: {"model_id": "", "version_major": 2, "version_minor": 0},
                              "text/plain": ["FigureWidget(draw_field: k=1)"]}
    assert static["data"]["text/plain"] == ["<Figure size 480x192 with 3 Axes>"]
    assert printed == nb["cells"][1]["outputs"][2]
    stored = base64.b64decode(static["data"]["image/png"])
    assert stored == lighten_png(png) and _pixels(stored).shape == _pixels(png).shape
    (both,) = light["cells"][2]["outputs"]
    assert sorted(both["data"]) == ["image/png", "text/plain"]  # the image renders without a kernel: no view
    assert lighten_notebook(light) == light
    before, after = notebook_weight(nb), notebook_weight(light)
    assert before["widget_state"] > len(png) and after["widget_state"] == 0
    assert after["png"] < before["png"] and after["stored"] < before["stored"] - len(png)


def test_lighten_verb_stores_notebooks_light_once(tmp_path, capsys):
    path = tmp_path / "01_lesson.ipynb"
    path.write_text(json.dumps(_notebook(lesson_figure()), sort_keys=True, indent=1) + "\n")
    assert main(["lighten", str(tmp_path)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[1].startswith("01_lesson.ipynb") and table[-1].startswith("all")
    text, stamp = path.read_text(), path.stat().st_mtime_ns
    assert "widget-state" not in text and json.loads(text) == lighten_notebook(json.loads(text))
    assert main(["lighten", str(path)]) == 0 and path.stat().st_mtime_ns == stamp  # already light: not rewritten
    (tmp_path / "empty").mkdir()
    assert main(["lighten", str(tmp_path / "empty")]) == 2


def test_the_stored_notebooks_are_light():
    """Fails until the notebooks are re-executed with `make notebooks` (or `python -m mi_lib.lessons.course lighten
    notebooks` is run on them)."""
    heavy = [p.name for p in NOTEBOOKS if "widgets" in json.loads(p.read_text())["metadata"]]
    total = sum(p.stat().st_size for p in NOTEBOOKS)
    assert not heavy, f"notebooks storing widget state: {heavy}"
    assert total <= STORED_LIMIT, f"the stored notebooks weigh {total / 1e6:.2f} MB (limit {STORED_LIMIT / 1e6:.0f})"

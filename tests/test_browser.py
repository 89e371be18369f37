"""The course in a real browser (issues 14, 33): JupyterLab in headless Chromium opens every notebook, runs one
widget and its set-up, and moves the widget's control.

What only a browser can show, for each stored notebook (`make test`): JupyterLab starts and opens a copy of it (a
temporary folder: JupyterLab autosaves, so the stored notebooks are never touched); its stored outputs, as a reader
sees them without a kernel, show no error; then its outputs are cleared and only its cheapest widget cell runs, with
the cells it needs (:func:`mi_lib.lessons.course.cell_slice`: the earlier cells binding the names it reads, transitively;
cheapest by the stored cells' run times); the widget renders, its first control moves (a slider: ArrowRight on its
handle, ArrowLeft at the maximum; a dropdown: the next option; toggle buttons: another button; a checkbox: a click)
and the cell's output area, screenshotted with its controls masked, changes; no output shows an error and the page
logs no error. The whole course runs once per `make test`, in the nbval run, not here.

`make test-all` (what `.ci/run` runs) adds the full run, marked `course_rerun`: Run All Cells of every notebook and
every widget moved (27), the cells found in the browser equal to the cells whose stored widget state holds a control.
Only the standard ipywidgets DOM is used (controls, an Image or an Output area), never how a lesson builds its widget.

Needs Debian's `chromium` and the `playwright` package (`make browser` installs both); the module skips otherwise.
MI_BROWSER_SHOTS=<folder> keeps a screenshot of each widget's output area after its move; a failing test keeps a
screenshot of its page in MI_BROWSER_FAILED (default runs/browser_failed/, outside git) and names it.
Time on the 2-core CPU: about 4 minutes of one core for the ten notebooks here (`make test`); the full run about 11.
"""
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from mi_lib.lessons.course import cell_seconds, cell_slice

CHROMIUM = shutil.which("chromium")
try:
    from playwright.sync_api import sync_playwright
except ImportError:
    sync_playwright = None
_MISSING = [n for n, ok in (("Debian's chromium", CHROMIUM), ("playwright", sync_playwright)) if not ok]
if _MISSING:
    pytest.skip(f"browser test skipped: {' and '.join(_MISSING)} not installed (`make browser` installs Debian's "
                "chromium and playwright)", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
SERVER_TIMEOUT_S = 120  # JupyterLab answering / a kernel starting
RUN_TIMEOUT_S = 360  # Run All Cells of one notebook, or one widget's slice
REDRAW_TIMEOUT_S = 120  # one widget redrawing after its control moved
SETTLE_TIMEOUT_S = 30  # an output area holding still (images loaded, views rendered)

WIDGET_STATE = "application/vnd.jupyter.widget-state+json"
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
# the ipywidgets controls the test can move: CSS class of the view <-> suffix of the model name in the stored state
CONTROLS = {"widget-slider": "SliderModel", "widget-dropdown": "DropdownModel",
            "widget-toggle-buttons": "ToggleButtonsModel", "widget-checkbox": "CheckboxModel"}
CONTROL_CSS = ", ".join(f".{c}" for c in CONTROLS)
VIEW_CSS = ".widget-image, .widget-output"  # where a widget draws: an ipywidgets Image or Output

# JavaScript run in the page; window.__miPanel(path) is the NotebookPanel of `path` (defined by _open_notebook)
PANEL_JS = """() => { window.__miPanel = path => {
    for (const w of window.jupyterapp.shell.widgets('main')) if (w.context && w.context.path === path) return w;
    return null; }; }"""
READY_JS = """path => { const p = window.jupyterapp && window.__miPanel && window.__miPanel(path);
    const k = p && p.sessionContext.session && p.sessionContext.session.kernel;
    return !!(k && p.sessionContext.isReady && k.status === 'idle' && p.content.widgets.length); }"""
# kernel status, and the code cells' prompts: '*' = queued/running, a number = executed, blank = not run
STATE_JS = """path => { const p = window.__miPanel(path); const k = p.sessionContext.session.kernel;
    const prompts = p.content.widgets.filter(c => c.model.type === 'code')
        .map(c => c.node.querySelector('.jp-InputPrompt').textContent.trim());
    return {status: k.status, pending: prompts.filter(t => t.includes('*')).length,
            unrun: prompts.filter(t => !/[0-9]/.test(t)).length, code: prompts.length}; }"""
# tag every cell node with its index in the notebook (data-mi-cell), return the indices whose output has a control
TAG_JS = """([path, css]) => { const found = [];
    window.__miPanel(path).content.widgets.forEach((c, i) => { c.node.dataset.miCell = i;
        const area = c.node.querySelector('.jp-Cell-outputArea'); if (area && area.querySelector(css)) found.push(i);
    }); return found; }"""
# every output that shows an error (a traceback or an exception name) or a widget view that did not render
PROBLEMS_JS = """path => { const errors = [], unrendered = [];
    const err = /Traceback|^\\s*[A-Za-z_.]*(Error|Exception|Interrupt)\\b/m;
    window.__miPanel(path).content.widgets.forEach((c, i) => {
        for (const el of c.node.querySelectorAll('.jp-Cell-outputArea [data-mime-type]')) {
            const mime = el.dataset.mimeType, text = el.textContent || '';
            const stderr = mime === 'application/vnd.jupyter.stderr' || mime === 'application/vnd.jupyter.error';
            if ((stderr && err.test(text)) || (el.classList.contains('jp-RenderedText') && /Traceback \\(most recent/
                    .test(text))) errors.push(`cell ${i}: ${text.trim().slice(0, 600)}`);
            if (mime === 'application/vnd.jupyter.widget-view+json' &&
                    /Error displaying widget|Loading widget\\.\\.\\./.test(text)) unrendered.push(`cell ${i}: ${text}`);
        } }); return {errors, unrendered}; }"""


def _free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _lab_settings(folder: Path):
    """JupyterLab user settings for the test: every cell kept in the DOM (no windowing), no news or update checks."""
    for name, value in (("notebook-extension/tracker", {"windowingMode": "none"}),
                        ("apputils-extension/notification", {"fetchNews": "false", "checkForUpdates": False})):
        f = folder / "@jupyterlab" / f"{name}.jupyterlab-settings"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(json.dumps(value))


def _api(lab: dict, method: str, path: str):
    """One JupyterLab REST call with the token; the decoded JSON answer (None when empty)."""
    req = urllib.request.Request(lab["url"] + path, method=method, headers={"Authorization": f"token {lab['token']}"})
    with urllib.request.urlopen(req, timeout=10) as r:
        body = r.read()
    return json.loads(body) if body else None


def _wait_until_answers(lab: dict, proc: subprocess.Popen, log: Path):
    """Poll /api/status until the server answers; fail with its log when it exits or takes SERVER_TIMEOUT_S."""
    t0 = time.time()
    while time.time() - t0 < SERVER_TIMEOUT_S:
        if proc.poll() is not None:
            pytest.fail(f"jupyter lab exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            _api(lab, "GET", "/api/status")
            return
        except OSError:
            time.sleep(0.5)
    pytest.fail(f"jupyter lab did not answer in {SERVER_TIMEOUT_S} s:\n{log.read_text()[-3000:]}")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on a copy of notebooks/ (root <tmp>, the notebooks in <tmp>/notebooks as in the repository).

    The venv's `python3` kernel (installed by `make setup` with --sys-prefix), a random token, a free port, isolated
    config/settings/workspace folders, and window.jupyterapp exposed to the page. Stopped at the end of the module.
    """
    root = tmp_path_factory.mktemp("browser_lab")
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    _lab_settings(root / "settings")
    lab = {"root": root, "token": secrets.token_hex(16), "url": f"http://127.0.0.1:{_free_port()}"}
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
           f"--ServerApp.port={lab['url'].rsplit(':', 1)[1]}", "--ServerApp.port_retries=0",
           f"--IdentityProvider.token={lab['token']}", f"--ServerApp.root_dir={root}", "--ServerApp.allow_root=True",
           f"--LabApp.user_settings_dir={root / 'settings'}", f"--LabApp.workspaces_dir={root / 'workspaces'}",
           "--LabApp.expose_app_in_browser=True"]
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(root / "config"), JUPYTER_RUNTIME_DIR=str(root / "runtime"))
    log = root / "jupyter.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        _wait_until_answers(lab, proc, log)
        yield lab
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def browser():
    """Debian's headless Chromium driven by Playwright (no sandbox: the tests may run as root in a container)."""
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                               args=["--no-sandbox", "--disable-dev-shm-usage"])
        yield b
        b.close()


#: console errors a JupyterLab page logs by itself in this closed sandbox (no internet): not the course's
BENIGN_CONSOLE = ("Failed to load resource", "net::ERR_", "favicon")


@pytest.fixture
def page(lab, browser, request):
    """A fresh browser page that records page and console errors; a failing test leaves a screenshot of it in
    MI_BROWSER_FAILED; afterwards every kernel the test started is shut down (REST, not the page)."""
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    pg = context.new_page()
    pg.set_default_timeout(SERVER_TIMEOUT_S * 1000)
    pg.page_errors, pg.console_errors = [], []
    pg.on("pageerror", lambda e: pg.page_errors.append(str(e)))
    pg.on("console", lambda m: pg.console_errors.append(m.text) if m.type == "error" and not any(
        b in m.text for b in BENIGN_CONSOLE) else None)
    yield pg
    call = getattr(request.node, "rep_call", None)
    if call is not None and call.failed:
        folder = Path(os.environ.get("MI_BROWSER_FAILED", ROOT / "runs" / "browser_failed"))
        folder.mkdir(parents=True, exist_ok=True)
        shot = folder / f"{request.node.name.replace('/', '_')}.png"
        try:
            pg.screenshot(path=str(shot), full_page=True)
            print(f"browser test failed: screenshot of the page in {shot}")
        except Exception as e:  # the page itself may be gone
            print(f"browser test failed: no screenshot ({e})")
    context.close()
    for s in _api(lab, "GET", "/api/sessions"):
        _api(lab, "DELETE", f"/api/sessions/{s['id']}")


def stored_widget_cells(path: Path):
    """Indices of the cells whose stored widget views hold a control (from the notebook's saved widget state).

    Walks each cell's widget-view outputs through the models' `children` and Output `outputs`. None when the
    notebook stores no widget state.
    """
    nb = json.loads(path.read_text())
    state = nb.get("metadata", {}).get("widgets", {}).get(WIDGET_STATE, {}).get("state")
    if not state:
        return None

    def has_control(model_id: str, seen: set) -> bool:
        if model_id in seen or model_id not in state:
            return False
        seen.add(model_id)
        model = state[model_id]
        if model["model_name"].endswith(tuple(CONTROLS.values())):
            return True
        kids = [k.removeprefix("IPY_MODEL_") for k in model["state"].get("children", [])]
        kids += [o["data"][WIDGET_VIEW]["model_id"] for o in model["state"].get("outputs", [])
                 if WIDGET_VIEW in o.get("data", {})]
        return any(has_control(k, seen) for k in kids)

    return {i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code" and any(
        has_control(o["data"][WIDGET_VIEW]["model_id"], set()) for o in c.get("outputs", [])
        if WIDGET_VIEW in o.get("data", {}))}


def _open_notebook(page, lab: dict, path: str):
    """Open notebooks/<name> in a reset JupyterLab workspace and wait until its kernel is idle."""
    page.goto(f"{lab['url']}/lab/tree/{path}?reset&token={lab['token']}")
    page.wait_for_function("() => window.jupyterapp && window.jupyterapp.shell")
    page.evaluate(PANEL_JS)
    page.wait_for_function(READY_JS, arg=path, timeout=SERVER_TIMEOUT_S * 1000)


def _wait_idle(page, path: str, timeout_s: float) -> dict:
    """Wait until the kernel is idle with no cell queued, twice in a row 1 s apart; the last STATE_JS answer."""
    t0, calm = time.time(), 0
    while time.time() - t0 < timeout_s:
        st = page.evaluate(STATE_JS, path)
        calm = calm + 1 if st["status"] == "idle" and st["pending"] == 0 else 0
        if calm >= 2:
            return st
        time.sleep(1.0)
    pytest.fail(f"{path}: kernel still busy after {timeout_s:.0f} s ({st})")


def _run_all(page, path: str):
    """Clear every output, Run All Cells (JupyterLab's command), wait until every code cell has run."""
    page.evaluate("""async path => { const app = window.jupyterapp; app.shell.activateById(window.__miPanel(path).id);
        await app.commands.execute('notebook:clear-all-cell-outputs');
        app.commands.execute('notebook:run-all-cells'); }""", path)
    st = _wait_idle(page, path, RUN_TIMEOUT_S)
    problems = _problems(page, path)
    assert st["unrun"] == 0, f"{path}: {st['unrun']} of {st['code']} code cells did not run; errors: {problems}"


def _problems(page, path: str, settle_s: float = SETTLE_TIMEOUT_S) -> dict:
    """Error outputs and unrendered widget views; a view still 'Loading widget...' gets settle_s to render."""
    t0 = time.time()
    found = page.evaluate(PROBLEMS_JS, path)
    while found["unrendered"] and time.time() - t0 < settle_s:
        time.sleep(1.0)
        found = page.evaluate(PROBLEMS_JS, path)
    return found


def _assert_no_problems(page, path: str, when: str):
    found = _problems(page, path)
    assert not found["errors"], f"{path} {when}: outputs show errors:\n" + "\n".join(found["errors"])
    assert not found["unrendered"], f"{path} {when}: widget views did not render: {found['unrendered']}"


def _shot(area, controls) -> bytes:
    """PNG of a cell's output area with its controls masked (a moved control must not count as a redraw)."""
    return area.screenshot(mask=[controls], animations="disabled", caret="hide")


def _settled_shot(area, controls) -> bytes:
    """_shot once two consecutive shots 0.5 s apart agree (images loaded), or after SETTLE_TIMEOUT_S."""
    t0, last = time.time(), _shot(area, controls)
    while time.time() - t0 < SETTLE_TIMEOUT_S:
        time.sleep(0.5)
        now = _shot(area, controls)
        if now == last:
            return now
        last = now
    return last


def _move(control) -> tuple:
    """Move one ipywidgets control to another value; (description, value before, value after)."""
    cls = control.get_attribute("class").split()
    label = control.locator(".widget-label, .widget-label-basic").first
    name = (label.text_content() if label.count() else "").strip() or "?"
    if "widget-slider" in cls:
        handle = control.locator(".noUi-handle").first
        # the readout and the handle's position (aria-valuenow is rounded: 0.05 and 0.06 both read 0.1)
        value = lambda: control.evaluate("c => [(c.querySelector('.widget-readout') || {}).textContent, "  # noqa: E731
                                         "c.querySelector('.noUi-origin').style.transform]")
        before = value()
        at_max = float(handle.get_attribute("aria-valuenow")) >= float(handle.get_attribute("aria-valuemax"))
        handle.press("ArrowLeft" if at_max else "ArrowRight")
        return f"slider '{name}'", before, value()
    if "widget-dropdown" in cls:
        select = control.locator("select")
        before = select.evaluate("s => s.selectedIndex")
        n = select.evaluate("s => s.options.length")
        select.select_option(index=(before + 1) % n)
        return f"dropdown '{name}'", before, select.evaluate("s => s.selectedIndex")
    if "widget-toggle-buttons" in cls:
        buttons = control.locator("button")
        active = lambda: buttons.evaluate_all(  # noqa: E731
            "bs => bs.findIndex(b => b.classList.contains('mod-active'))")
        before = active()
        buttons.nth((before + 1) % buttons.count()).click()
        return f"toggle buttons '{name}'", before, active()
    box = control.locator("input[type=checkbox]")
    before = box.is_checked()
    box.click()
    return f"checkbox '{name}'", before, box.is_checked()


def _check_redraw(page, path: str, index: int, shots: Path = None):
    """Move the first control of cell `index` and wait until its output area (controls masked) changed."""
    area = page.locator(f'[data-mi-cell="{index}"] .jp-Cell-outputArea').first
    controls = area.locator(CONTROL_CSS)
    page.evaluate("([p, i]) => { const nb = window.__miPanel(p).content; nb.activeCellIndex = i; "
                  "nb.mode = 'command'; }", [path, index])
    area.scroll_into_view_if_needed()
    views = area.locator(VIEW_CSS).count()
    before = _settled_shot(area, controls)
    what, v0, v1 = _move(controls.first)
    where = f"{path} cell {index} ({what}, {views} Image/Output views)"
    assert v0 != v1, f"{where}: the control did not move ({v0} -> {v1})"
    t0 = time.time()
    while _shot(area, controls) == before:
        if time.time() - t0 > REDRAW_TIMEOUT_S:
            errors = _problems(page, path, settle_s=0)["errors"]
            pytest.fail(f"{where}: moved {v0} -> {v1}, no redraw in {REDRAW_TIMEOUT_S} s; errors: {errors}; "
                        f"page errors: {page.page_errors[-3:]}")
        time.sleep(0.5)
    _wait_idle(page, path, REDRAW_TIMEOUT_S)
    _settled_shot(area, controls)
    if shots:
        shots.mkdir(parents=True, exist_ok=True)
        area.screenshot(path=str(shots / f"{Path(path).stem}_cell{index:02d}.png"), animations="disabled")
    _assert_no_problems(page, path, f"after moving the {what} of cell {index}")


#: an ipywidgets control the test can move, built in a cell's source
CONTROL_SOURCE = re.compile(r"widgets\.(\w*Slider|Dropdown|ToggleButtons|Checkbox)\(")


def widget_cells(nb: dict) -> list[int]:
    """The code cells that build a control and display a widget (a widget-view output), in notebook order."""
    return [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
            and CONTROL_SOURCE.search("".join(c["source"]))
            and any(WIDGET_VIEW in o.get("data", {}) for o in c.get("outputs", []))]


def cheapest_widget(nb: dict) -> tuple[int, list[int]]:
    """(widget cell, the cells to run for it): the widget cell whose slice took the least stored run time."""
    costs = {w: sum(cell_seconds(nb["cells"][i]) for i in cell_slice(nb, w)) for w in widget_cells(nb)}
    assert costs, "the notebook displays no widget"
    best = min(costs, key=costs.get)
    return best, cell_slice(nb, best)


def _run_cells(page, path: str, indices: list[int]):
    """Clear every output, run the given code cells in order (JupyterLab's run-cell on each), wait until idle and
    check that each of them ran."""
    page.evaluate("""async ([path, indices]) => { const app = window.jupyterapp, p = window.__miPanel(path);
        app.shell.activateById(p.id);
        await app.commands.execute('notebook:clear-all-cell-outputs');
        for (const i of indices) { p.content.deselectAll(); p.content.activeCellIndex = i;
            app.commands.execute('notebook:run-cell'); } }""", [path, indices])
    _wait_idle(page, path, RUN_TIMEOUT_S)
    prompts = page.evaluate("""([path, indices]) => { const cells = window.__miPanel(path).content.widgets;
        return indices.map(i => cells[i].node.querySelector('.jp-InputPrompt').textContent.trim()); }""",
                            [path, indices])
    unrun = [i for i, t in zip(indices, prompts) if not any(ch.isdigit() for ch in t)]
    assert not unrun, f"{path}: cells {unrun} of {indices} did not run; errors: {_problems(page, path)['errors']}"


def _assert_no_page_errors(page, path: str):
    assert not page.page_errors, f"{path}: the page raised: {page.page_errors[-3:]}"
    assert not page.console_errors, f"{path}: the page logged errors: {page.console_errors[-3:]}"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_opens_and_one_widget_redraws_in_chromium(lab, page, nb):
    path = f"notebooks/{nb.name}"
    _open_notebook(page, lab, path)
    stored = _problems(page, path, settle_s=0)
    assert not stored["errors"], f"{path}: the stored outputs show errors:\n" + "\n".join(stored["errors"])
    index, cells = cheapest_widget(json.loads(nb.read_text()))
    _run_cells(page, path, cells)
    _assert_no_problems(page, path, f"after running cells {cells}")
    found = page.evaluate(TAG_JS, [path, CONTROL_CSS])
    assert index in found, f"{path}: cell {index} shows no widget control in the browser (controls in {found})"
    shots = Path(os.environ["MI_BROWSER_SHOTS"]) if os.environ.get("MI_BROWSER_SHOTS") else None
    _check_redraw(page, path, index, shots)
    _assert_no_page_errors(page, path)


@pytest.mark.course_rerun
@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs_and_every_widget_redraws_in_chromium(lab, page, nb):
    """make test-all: Run All Cells, every widget of the notebook moved."""
    path = f"notebooks/{nb.name}"
    _open_notebook(page, lab, path)
    _run_all(page, path)
    _assert_no_problems(page, path, "after Run All Cells")
    cells = page.evaluate(TAG_JS, [path, CONTROL_CSS])
    stored = stored_widget_cells(nb)
    assert cells, f"{path}: no widget control rendered in the browser"
    if stored is not None:
        assert set(cells) == stored, (f"{path}: cells with widget controls in the browser {sorted(cells)} != in the "
                                      f"stored widget state {sorted(stored)}")
    shots = Path(os.environ["MI_BROWSER_SHOTS"]) if os.environ.get("MI_BROWSER_SHOTS") else None
    for index in cells:
        _check_redraw(page, path, index, shots)
    _assert_no_page_errors(page, path)

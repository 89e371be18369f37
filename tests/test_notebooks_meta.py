"""The course notebooks: each is listed in the README, imports only mi_lib and declared dependencies, is stored
executed (counts 1..N from a clean run) and edits no sys.path."""
import ast
import json
import re
import sys
import tomllib
from pathlib import Path

import pytest

from mi_lib.lessons.badges import BADGE_ID

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
# import names of the declared dependencies (pyproject) and the standard library
IMPORT_NAMES = {"torch": "torch", "torchvision": "torchvision", "numpy": "numpy", "matplotlib": "matplotlib",
                "ipywidgets": "ipywidgets", "opencv-python-headless": "cv2", "tqdm": "tqdm", "pyyaml": "yaml",
                "h5py": "h5py", "plyfile": "plyfile", "scipy": "scipy", "pillow": "PIL", "jupyterlab": "jupyterlab",
                "ipykernel": "ipykernel", "nbformat": "nbformat", "evo": "evo", "pytest": "pytest", "nbval": "nbval",
                "nbconvert": "nbconvert", "playwright": "playwright", "pytest-xdist": "xdist", "onnx": "onnx",
                "onnxruntime": "onnxruntime", "sphinx": "sphinx", "myst-nb": "myst_nb"}


def _declared():
    pp = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {re.split(r"[<>=!~\[ ]", r, maxsplit=1)[0].lower() for r in
             pp["dependencies"] + pp["optional-dependencies"]["dev"]}
    return {IMPORT_NAMES[n] for n in names} | {"mi_lib", "IPython"}  # IPython comes with ipykernel


def _code(nb):
    return [c for c in nb["cells"] if c["cell_type"] == "code"]


def _imports(src: str):
    src = "\n".join(l for l in src.splitlines() if not l.lstrip().startswith(("%", "!")))
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            yield from (a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield node.module.split(".")[0]


@pytest.mark.skipif(not NOTEBOOKS, reason="no notebooks yet")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_imports_and_execution_state(path):
    nb = json.loads(path.read_text())
    allowed = _declared() | set(sys.stdlib_module_names)
    code = [c for c in _code(nb) if "".join(c["source"]).strip()]
    for c in code:
        src = "".join(c["source"])
        assert "sys.path" not in src, f"{path.name} edits sys.path"
        bad = set(_imports(src)) - allowed
        assert not bad, f"{path.name} imports undeclared modules {sorted(bad)}"
        assert "interact_manual" not in src, f"{path.name} uses interact_manual (never runs headless)"
    counts = [c["execution_count"] for c in code]
    assert counts == list(range(1, len(code) + 1)), f"{path.name}: not stored from a clean run-all ({counts})"
    assert "image/svg+xml" not in path.read_text(), f"{path.name} stores SVG output"
    srcs = "\n".join("".join(c["source"]) for c in code)
    views = [o for c in code for o in c.get("outputs", []) if "application/vnd.jupyter.widget-view+json" in
             o.get("data", {})]
    assert views, f"{path.name} displays no interactive widget"
    assert "assert " in srcs, f"{path.name} has no check cells"


def test_every_notebook_is_listed_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    for p in NOTEBOOKS:
        line = next((l for l in readme.splitlines() if p.name in l), None)
        assert line is not None, f"{p.name} is not listed in README.md"
        assert len(line.replace(p.name, "").strip(" |`-")) > 15, f"{p.name} has no one-line summary in README.md"


def test_course_prose_budget_goals_and_takeaways():
    """Issue 29: the course's prose <= 18k words (markdown, the badges cells not counted), no markdown cell over 200
    words; each notebook opens with what you will learn and closes with its takeaways."""
    total = 0
    for path in NOTEBOOKS:
        cells = json.loads(path.read_text())["cells"]
        md = ["".join(c["source"]) for c in cells if c["cell_type"] == "markdown" and c.get("id") != BADGE_ID]
        words = [len(re.findall(r"\S+", s)) for s in md]
        assert max(words) <= 200, (path.name, max(words), md[words.index(max(words))][:80])
        assert "You will learn" in md[0] and "Takeaways" in md[-1], path.name
        total += sum(words)
    assert total <= 18000, total

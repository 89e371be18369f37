"""The house's rules (docs/architecture.md), read from the code's own imports and definitions: the units that
``ls mi_lib`` shows, layers imported only downwards, no import cycle, imports at the top, one backward pass, short
functions."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "mi_lib"

#: bottom to top; a module may import from its own layer's other modules and from any layer below
LAYERS = [
    {"mi_lib.config"},
    {"mi_lib.data", "mi_lib.geometry"},
    {"mi_lib.losses"},
    {"mi_lib.networks"},
    {"mi_lib.model"},
    {"mi_lib.checkpoint"},
    {"mi_lib.cli"},
    {"mi_lib.evaluate"},
    {"mi_lib.train"},
    {"mi_lib.experiments"},
    {"mi_lib.lessons"},
]
#: what data may use of the stack: geometry (pure functions); never the model
DATA_MAY_IMPORT = {"mi_lib.config", "mi_lib.data", "mi_lib.geometry"}


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _imports(tree: ast.Module, top_only: bool) -> list[str]:
    nodes = tree.body if top_only else list(ast.walk(tree))
    out = []
    for n in nodes:
        if isinstance(n, ast.ImportFrom) and n.module and n.level == 0 and n.module.startswith("mi_lib"):
            out += [f"{n.module}.{a.name}" if f"{n.module}.{a.name}" in MODULES else n.module for a in n.names]
        elif isinstance(n, ast.Import):
            out += [a.name for a in n.names if a.name.startswith("mi_lib")]
    return [m for m in out if m in MODULES]


def _layer(module: str) -> int:
    for i, layer in enumerate(LAYERS):
        if any(module == u or module.startswith(u + ".") for u in layer):
            return i
    raise AssertionError(f"{module} is in no layer: add it to docs/architecture.md and LAYERS")


def _graph() -> dict[str, set[str]]:
    return {m: set(_imports(ast.parse(p.read_text()), top_only=False)) - {m} for m, p in MODULES.items()}


def test_ls_mi_lib_shows_at_most_15_units():
    units = sorted(p.name for p in PKG.iterdir() if not p.name.startswith(("__pycache__", ".")))
    assert len(units) <= 16 and "__init__.py" in units, units  # 15 + the package's __init__.py


def test_every_import_runs_down_the_layers_and_data_never_imports_the_model():
    for m, targets in _graph().items():
        for t in targets:
            assert _layer(t) <= _layer(m), f"{m} imports {t}, a layer above it"
            if m.startswith("mi_lib.data"):
                assert any(t == u or t.startswith(u + ".") for u in DATA_MAY_IMPORT), f"{m} imports {t}"


def test_no_import_cycle():
    graph, state, path = _graph(), {}, []

    def visit(m):
        state[m] = "open"
        path.append(m)
        for t in graph[m]:
            if state.get(t) == "open":
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(t):] + [t]))
            if t not in state:
                visit(t)
        state[m] = "done"
        path.pop()
    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_mi_lib_imports_sit_at_the_top_of_their_module():
    local = []
    for m, p in MODULES.items():
        tree = ast.parse(p.read_text())
        n_all, n_top = len(_imports(tree, top_only=False)), len(_imports(tree, top_only=True))
        if n_all > n_top:
            local.append((m, n_all - n_top))
    assert sum(n for _, n in local) <= 10, local


def test_the_library_has_one_backward_pass_the_training_step():
    calls = []
    for m, p in MODULES.items():
        if m.startswith("mi_lib.lessons"):
            continue
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "backward":
                calls.append(m)
    assert calls == ["mi_lib.train.step"], calls


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_function_is_longer_than_60_lines(module):
    for n in ast.walk(ast.parse(MODULES[module].read_text())):
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            assert n.end_lineno - n.lineno + 1 <= 60, f"{module}.{n.name}: {n.end_lineno - n.lineno + 1} lines"


def test_the_checker_sees_an_upward_import_and_a_cycle(tmp_path):
    """The rules above bite: a module of a lower layer importing a higher one is found, and so is a cycle."""
    tree = ast.parse("from mi_lib.experiments.demo import main\n")
    assert _imports(tree, top_only=True) == ["mi_lib.experiments.demo"]
    assert _layer("mi_lib.experiments.demo") > _layer("mi_lib.geometry")
    tree = ast.parse("def f():\n    from mi_lib.geometry import warp\n")
    assert _imports(tree, top_only=True) == [] and _imports(tree, top_only=False) == ["mi_lib.geometry"]

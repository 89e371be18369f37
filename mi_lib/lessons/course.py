"""The course's two editions: the stored notebooks are the instructor's (solutions in), ``make student`` writes the
student's (solutions out, outputs cleared).

Exercises use nbgrader's format, so an instructor can also feed the stored notebooks to ``nbgrader
generate_assignment``:

* a **solution cell** has cell metadata ``{"nbgrader": {"solution": true, "grade": false, "grade_id": ID, ...}}``
  and marks the answer between ``### BEGIN SOLUTION`` and ``### END SOLUTION`` lines (code) or ``=== BEGIN
  SOLUTION ===`` / ``=== END SOLUTION ===`` (markdown);
* a **graded check cell** has ``{"nbgrader": {"grade": true, "solution": false, "points": P, "grade_id": ID + "-check",
  "locked": true}}`` and asserts on the answer.

nbgrader itself is not a dependency: it pins its own Jupyter server and keeps a database, neither of which the
course needs. :func:`student_notebook` is the few lines of its ``ClearSolutions`` + ``ClearOutput`` steps the course
uses: each marked region becomes ``# YOUR CODE HERE`` / ``raise NotImplementedError()`` (``YOUR ANSWER HERE`` in
markdown), indented as the region was, and every output is cleared.

* :func:`student_source`, :func:`student_notebook` - the transformation.
* :func:`exercises` - the exercise table of a notebook (the README's table; ``python -m mi_lib.lessons.course list``).
* :func:`write_student_edition` - ``make student``: every notebook into a folder outside git, written atomically.
* :func:`graded_results` - run a notebook with errors allowed and say which graded cells failed (``make test-all``
  runs the student edition through it: every check fails there).
* :func:`check_failure_reasons` - the same promise without running anything (``make test``): why each graded check
  must fail in the student edition, read off the cells' syntax (a name only the solution binds, read unconditionally).
* :func:`cell_slice` - the earlier cells a cell needs (the ones binding the names it reads, transitively), so a test
  can run one widget cell and its set-up instead of the whole notebook (the browser test).
* :func:`lighten_notebook`, :func:`lighten_png` - the notebooks as stored in git (``make notebooks`` runs
  ``python -m mi_lib.lessons.course lighten notebooks`` after executing them): no widget state, PNGs re-encoded
  within a bound a reader cannot see; text outputs, sources and cell ids untouched.
"""
from __future__ import annotations

import argparse
import ast
import base64
import builtins
import copy
import hashlib
import io
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image  # Pillow: matplotlib's own dependency

from mi_lib.cli import user_errors
from mi_lib.data.io import write_text

__all__ = ["BEGIN", "END", "student_source", "student_notebook", "exercises", "write_student_edition",
           "graded_results", "check_failure_reasons", "cell_slice", "cell_seconds", "lighten_png", "lighten_notebook",
           "notebook_weight", "lighten_folder", "weight_table", "main"]

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
MD_BEGIN, MD_END = "=== BEGIN SOLUTION ===", "=== END SOLUTION ==="
CODE_STUB = ("# YOUR CODE HERE", "raise NotImplementedError()")
MD_STUB = ("YOUR ANSWER HERE",)


def _src(cell) -> str:
    s = cell.get("source", "")
    return "".join(s) if isinstance(s, list) else s


def _meta(cell) -> dict:
    return cell.get("metadata", {}).get("nbgrader", {})


def student_source(source: str, markdown: bool = False) -> str:
    """``source`` with every marked solution region replaced by the stub, indented like its ``BEGIN`` line.

    Raises ValueError for an unclosed or nested region, or an ``END`` without ``BEGIN``."""
    begin, end, stub = (MD_BEGIN, MD_END, MD_STUB) if markdown else (BEGIN, END, CODE_STUB)
    out, inside = [], False
    for line in source.splitlines():
        key = line.strip()
        if key == begin:
            if inside:
                raise ValueError(f"nested {begin!r}")
            inside, indent = True, line[: len(line) - len(line.lstrip())]
            out.extend(indent + s for s in stub)
        elif key == end:
            if not inside:
                raise ValueError(f"{end!r} without {begin!r}")
            inside = False
        elif not inside:
            out.append(line)
    if inside:
        raise ValueError(f"unclosed {begin!r}")
    return "\n".join(out)


def student_notebook(nb: dict) -> dict:
    """A copy of notebook ``nb`` (nbformat 4 dict) with solutions stubbed (solution cells only), outputs and
    execution records cleared, and the stored widget state dropped (it holds the instructor's rendered outputs)."""
    nb = copy.deepcopy(nb)
    nb.get("metadata", {}).pop("widgets", None)
    for cell in nb["cells"]:
        if _meta(cell).get("solution"):
            cell["source"] = student_source(_src(cell), markdown=cell["cell_type"] == "markdown")
        if cell["cell_type"] == "code":
            cell["outputs"], cell["execution_count"] = [], None
            cell.get("metadata", {}).pop("execution", None)
    return nb


def exercises(nb: dict) -> list[dict]:
    """The exercises of ``nb``: [{"id", "solution" (cell index), "check" (cell index or None), "points",
    "title" (first line of the markdown cell before the solution)}], in notebook order."""
    cells, found = nb["cells"], {}
    for i, c in enumerate(cells):
        m = _meta(c)
        if m.get("solution"):
            title = next((_src(cells[j]).strip().splitlines()[0].lstrip("# ") for j in range(i - 1, -1, -1)
                          if cells[j]["cell_type"] == "markdown" and _src(cells[j]).strip()), "")
            found[m["grade_id"]] = {"id": m["grade_id"], "solution": i, "check": None, "points": 0, "title": title}
        elif m.get("grade"):
            ex = found.get(m["grade_id"].removesuffix("-check"))
            if ex is not None:
                ex["check"], ex["points"] = i, m.get("points", 0)
    return list(found.values())


EDITION_MANIFEST = ".edition.json"  # in a student edition: {notebook name: sha256 of the text written}


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _worked_in(out: Path, texts: dict[str, str]) -> list[str]:
    """Names of the notebooks in ``out`` that differ both from what is to be written (``texts``) and from what
    the last edition wrote there (``EDITION_MANIFEST``): a student has worked in them."""
    manifest = out / EDITION_MANIFEST
    written = json.loads(manifest.read_text()) if manifest.is_file() else {}
    return [name for name, text in texts.items() if (out / name).is_file()
            and (old := (out / name).read_text()) != text and written.get(name) != _sha(old)]


def write_student_edition(src: Path, out: Path) -> list[Path]:
    """Write the student edition of every ``NN_*.ipynb`` in ``src`` (and its ``sanitize.cfg``) into ``out``.

    A notebook of ``out`` a student has worked in (changed since the edition wrote it) is never overwritten:
    ValueError naming them, before anything is written."""
    src, out = Path(src), Path(out)
    if out.resolve() == src.resolve():
        raise ValueError(f"the student edition must not overwrite the course: --out {out} is the source folder")
    notebooks = sorted(src.glob("[0-9][0-9]_*.ipynb"))
    if not notebooks:
        raise ValueError(f"no course notebooks (NN_*.ipynb) in {src}")
    texts = {p.name: json.dumps(student_notebook(json.loads(p.read_text())), indent=1, ensure_ascii=False) + "\n"
             for p in notebooks}
    worked = _worked_in(out, texts) if out.is_dir() else []
    if worked:
        raise ValueError(f"{out} holds a student's answers ({', '.join(worked)} changed since the edition wrote "
                         f"them): they would be overwritten; write the new edition with another --out, or move "
                         f"{out} away first")
    out.mkdir(parents=True, exist_ok=True)
    for name, text in texts.items():
        write_text(out / name, text)
    write_text(out / EDITION_MANIFEST, json.dumps({name: _sha(text) for name, text in texts.items()}, indent=1))
    return [out / name for name in texts]


def graded_results(path: Path, timeout: int = 600, cwd: Path | None = None) -> dict[str, bool]:
    """Execute notebook ``path`` from a clean kernel with errors allowed; {grade_id of each graded cell: passed}.

    Only the cells up to the last graded one run: nothing after it can change a grade (the heavy figures and live
    runs at the end of some notebooks are skipped, which makes the student-edition test of `make test` faster).
    """
    import nbformat
    from nbclient import NotebookClient
    nb = nbformat.read(str(path), as_version=4)
    graded = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and _meta(c).get("grade")]
    nb.cells = nb.cells[:graded[-1] + 1] if graded else []
    NotebookClient(nb, timeout=timeout, allow_errors=True, kernel_name="python3",
                   resources={"metadata": {"path": str(cwd or Path(path).parent)}}).execute()
    return {_meta(c)["grade_id"]: not any(o.get("output_type") == "error" for o in c.get("outputs", []))
            for c in nb.cells if c.cell_type == "code" and _meta(c).get("grade")}


# --- reading cells without running them: names bound and read (the graded-check proof, the browser test's slice) ---

def _python(source: str) -> ast.Module:
    """A code cell's source parsed as the kernel runs it (IPython magics and ``!`` lines turned into calls)."""
    from IPython.core.inputtransformer2 import TransformerManager  # IPython: the kernel's own transformer
    return ast.parse(TransformerManager().transform_cell(source))


def _bound(tree: ast.Module) -> set[str]:
    """Names a cell binds in the notebook's namespace: module-level assignments, defs, imports, loop and with
    targets (function bodies bind locals, not notebook names)."""
    out, todo = set(), list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.update((a.asname or a.name).split(".")[0] for a in node.names)
            continue
        if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            out.add(node.id)
        if isinstance(node, ast.Lambda):
            continue
        todo.extend(ast.iter_child_nodes(node))
    return out


def _read(tree: ast.AST) -> set[str]:
    """Every name a cell reads anywhere (function bodies included: they read the notebook's names when called)."""
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


def _unconditional_reads(stmt: ast.stmt) -> tuple[set[str], set[str]]:
    """(names read, names called) by ``stmt`` on every path through it: not inside a function, lambda or class
    body, an ``if``/``while`` branch, a ``try`` that catches, a conditional expression's branches, a boolean
    operator's later operands or an assert's message. ``for`` bodies and comprehension elements count (the checks
    loop over cases that exist); so does a ``try`` with only a ``finally`` (it re-raises)."""
    reads, calls = set(), set()

    def visit(node):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            return
        if isinstance(node, ast.Try):
            return None if node.handlers else [visit(n) for n in node.body]
        if isinstance(node, (ast.If, ast.While, ast.IfExp)):
            return visit(node.test)
        if isinstance(node, ast.BoolOp):
            return visit(node.values[0])
        if isinstance(node, ast.Assert):
            return visit(node.test)
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
            reads.add(node.id)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            calls.add(node.func.id)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(stmt)
    return reads, calls


def _stubbed_functions(tree: ast.Module) -> set[str]:
    """Top-level functions whose body reaches ``raise NotImplementedError()`` before any ``return``: calling one
    raises (the student edition's stub inside a ``def``)."""
    out = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for stmt in node.body:
                if isinstance(stmt, ast.Return):
                    break
                if isinstance(stmt, ast.Raise) and "NotImplementedError" in ast.unparse(stmt):
                    out.add(node.name)
                    break
    return out


def check_failure_reasons(nb: dict) -> dict[str, str | None]:
    """{grade_id: why the check must fail in the student edition, or None when its syntax does not prove it}.

    A check fails there when one of its statements reads, on every path (see :func:`_unconditional_reads`), a
    name that only the solution binds (unbound in the student edition: NameError) or calls a function whose body
    the edition stubs (NotImplementedError) - unless an earlier cell outside the solution, or the check itself
    before that statement, binds the name. ``make test-all`` confirms the proof by running the student edition."""
    student, out = student_notebook(nb), {}
    code = {i: c for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"}
    trees = {i: _python(_src(c)) for i, c in code.items()}
    student_trees = {i: _python(_src(student["cells"][i])) for i in code}
    for ex in exercises(nb):
        s, c = ex["solution"], ex["check"]
        if c is None or s not in code:
            continue
        elsewhere = set().union(*(_bound(trees[i]) for i in code if i < c and i != s))
        after = set().union(*(_bound(trees[i]) for i in code if s < i < c))  # rebinds the stub before the check
        removed = _bound(trees[s]) - _bound(student_trees[s]) - elsewhere
        stubbed = _stubbed_functions(student_trees[s]) - after
        reason, bound_here = None, set()
        for stmt in trees[c].body:
            reads, calls = _unconditional_reads(stmt)
            hit = sorted((reads & removed) - bound_here)
            called = sorted((calls & stubbed) - bound_here)
            if hit or called:
                reason = (f"reads {hit[0]} (bound only by the solution)" if hit else
                          f"calls {called[0]} (stubbed in the student edition)")
                break
            bound_here |= _bound(ast.Module(body=[stmt], type_ignores=[]))
        out[ex["id"]] = reason
    return out


def cell_slice(nb: dict, index: int) -> list[int]:
    """The code cells to run, in order, so that cell ``index`` finds every notebook name it reads: walking back,
    each cell that binds a name still needed (or changes it in place: ``x[k] = ...``, ``x.update(...)`` read ``x``
    too) joins, and the names it reads become needed. The first code cell (imports, settings) always joins."""
    cells = nb["cells"]
    code = [i for i, c in enumerate(cells[:index]) if c["cell_type"] == "code"]
    needed = _read(_python(_src(cells[index]))) - set(dir(builtins))
    picked = []
    for i in reversed(code):
        tree = _python(_src(cells[i]))
        bound, read = _bound(tree), _read(tree)
        changed = {n for n in read & needed if _changes_in_place(tree, n)}
        if (bound | changed) & needed or i == code[0]:
            picked.append(i)
            needed = (needed - bound) | (read - set(dir(builtins)))
    return sorted(picked) + [index]


def _changes_in_place(tree: ast.Module, name: str) -> bool:
    """Whether a module-level statement of ``tree`` changes ``name``'s object: an item or attribute assigned, or
    a method called as a statement (``x.append(...)``)."""
    for stmt in tree.body:
        targets = stmt.targets if isinstance(stmt, ast.Assign) else [getattr(stmt, "target", None)]
        for t in targets:
            while isinstance(t, (ast.Subscript, ast.Attribute)):
                t = t.value
                if isinstance(t, ast.Name) and t.id == name:
                    return True
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call):
            f = stmt.value.func
            while isinstance(f, ast.Attribute):
                f = f.value
            if isinstance(f, ast.Name) and f.id == name and isinstance(stmt.value.func, ast.Attribute):
                return True
    return False


def cell_seconds(cell: dict) -> float:
    """How long a stored, executed code cell took (its ``metadata.execution`` record; 0 when absent)."""
    from datetime import datetime
    rec = cell.get("metadata", {}).get("execution", {})
    try:
        t0, t1 = (datetime.fromisoformat(rec[k].replace("Z", "+00:00"))
                  for k in ("iopub.execute_input", "shell.execute_reply"))
    except (KeyError, ValueError):
        return 0.0
    return max(0.0, (t1 - t0).total_seconds())


# --- the notebooks as stored in git: light (no widget state, PNGs re-encoded within a bound a reader cannot see) ---

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
# What a re-encoded PNG may change (measured on the course's 65 figures; see lighten_png): in a smooth 8x8 block
# (a flat area or a gentle ramp: its colours span <= SMOOTH_RANGE levels per channel), where the eye sees a shift as
# a tint or a contour line, the block's mean colour moves <= SMOOTH_SHIFT levels of 255; elsewhere (edges, text,
# texture, which mask it) no channel of a pixel moves more than MAX_SHIFT.
BLOCK, SMOOTH_RANGE, SMOOTH_SHIFT, MAX_SHIFT = 8, 12, 2.5, 24
LEVELS = (32, 64)  # per-channel level sets tried (0..255, black and white exact); 64 levels move a channel <= 2


def _levels(a, n: int):
    """Pixels ``a`` (uint8) rounded to ``n`` levels per channel spanning 0..255 (the levels are fixed points)."""
    k = n - 1
    return np.rint(np.rint(a * (k / 255.0)) * (255.0 / k)).astype(np.uint8)


def _blocks(x, reduce):
    """``reduce`` (np.max, np.min, np.mean) of ``x`` (H, W, 3) over BLOCK x BLOCK blocks (edge-padded): (h, w, 3)."""
    h, w = -(-x.shape[0] // BLOCK), -(-x.shape[1] // BLOCK)
    x = np.pad(x, ((0, h * BLOCK - x.shape[0]), (0, w * BLOCK - x.shape[1]), (0, 0)), mode="edge")
    return reduce(x.reshape(h, BLOCK, w, BLOCK, 3), axis=(1, 3))


def _looks_the_same(a, y) -> bool:
    """Whether pixels ``y`` keep what a reader sees of pixels ``a`` (the bound above the constants)."""
    d = y.astype(np.float64) - a
    smooth = (_blocks(a, np.max).astype(int) - _blocks(a, np.min)).max(axis=2) <= SMOOTH_RANGE
    shift = np.abs(_blocks(d, np.mean)).max(axis=2)
    return bool(np.abs(d).max() <= MAX_SHIFT and np.all(shift[smooth] <= SMOOTH_SHIFT))


def _png_bytes(a, dpi) -> bytes:
    """RGB pixels ``a`` as PNG (zlib level 9): an exact palette image when they hold <= 256 colours, else RGB."""
    flat = a.reshape(-1, 3).astype(np.uint32)
    colours, index = np.unique(flat[:, 0] << 16 | flat[:, 1] << 8 | flat[:, 2], return_inverse=True)
    if len(colours) <= 256:
        im = Image.frombytes("P", (a.shape[1], a.shape[0]), index.astype(np.uint8).tobytes())
        im.putpalette(np.stack([colours >> 16, colours >> 8 & 255, colours & 255], 1).astype(np.uint8).tobytes())
    else:
        im = Image.fromarray(a)
    buf = io.BytesIO()
    im.save(buf, format="PNG", optimize=True, **({"dpi": dpi} if dpi else {}))
    return buf.getvalue()


def _palette(a):
    """Pixels ``a`` in 256 colours (Pillow's MAXCOVERAGE method with k-means refinement)."""
    return np.asarray(Image.fromarray(a).quantize(256, method=Image.Quantize.MAXCOVERAGE, kmeans=4).convert("RGB"))


def lighten_png(png: bytes) -> bytes:
    """PNG bytes ``png`` re-encoded smaller, keeping what a reader sees: of three re-quantisations of its pixels,
    a 256-colour palette (:func:`_palette`), 32 and 64 levels per channel, the one that keeps the bound above the
    constants and encodes smallest (64 levels always keeps it: no channel moves more than 2 of 255); pixels left
    with <= 256 colours are stored as an exact palette; zlib level 9; the size and dpi are kept. Pixels already
    light (<= 256 colours, or on the levels) are only re-encoded, so ``lighten_png(lighten_png(x)) ==
    lighten_png(x)``. Returns ``png`` itself when nothing smaller comes out, when it has a transparent pixel (what
    shows through depends on the page) or more than 8 bits per channel."""
    im = Image.open(io.BytesIO(png))
    if im.mode not in ("RGB", "RGBA", "P", "L", "LA") or png[24] > 8:  # png[24]: the IHDR bit depth
        return png
    dpi, rgba = im.info.get("dpi"), np.asarray(im.convert("RGBA"))
    if rgba[..., 3].min() < 255:
        return png
    a = np.ascontiguousarray(rgba[..., :3])
    if Image.fromarray(a).getcolors(256) is not None or any(np.array_equal(_levels(a, n), a) for n in LEVELS):
        out = _png_bytes(a, dpi)
    else:
        tries = [_palette(a)] + [_levels(a, n) for n in LEVELS]
        out = min((_png_bytes(y, dpi) for y in tries if _looks_the_same(a, y)), key=len)
    return out if len(out) < len(png) else png


def _text(value) -> str:
    """A notebook's multi-line string field (a string, or a list of lines) as one string."""
    return "".join(value) if isinstance(value, list) else value


def lighten_notebook(nb: dict) -> dict:
    """A copy of notebook ``nb`` (nbformat 4 dict) as it is stored in git:

    * the widget state (``metadata.widgets``) dropped: every widget's models, the Image's PNG among them - the same
      bytes as the default view's static PNG output under it (mi_lib.lessons.widgets), which stays;
    * a widget-view output's model id blanked ("": ipywidgets' mark for a view whose model is gone): a trusted
      notebook in JupyterLab hides the view instead of showing "Error displaying widget: model not found" and
      logging the error; an untrusted one, nbconvert and GitHub show its text/plain, as before. A widget-view entry
      beside an image in the same output is dropped (the image is what renders without a kernel);
    * every image/png re-encoded by :func:`lighten_png`.

    Sources, cell ids, every text output and every other field stay as they are; idempotent."""
    nb = copy.deepcopy(nb)
    nb.get("metadata", {}).pop("widgets", None)
    for cell in nb["cells"]:
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if WIDGET_VIEW in data and any(k.startswith("image/") for k in data):
                del data[WIDGET_VIEW]
            elif WIDGET_VIEW in data:
                data[WIDGET_VIEW] = {**data[WIDGET_VIEW], "model_id": ""}
            if "image/png" in data:
                png = base64.b64decode(_text(data["image/png"]))
                light = lighten_png(png)
                if light is not png:
                    data["image/png"] = base64.b64encode(light).decode()
    return nb


def _stored(nb: dict) -> str:
    """``nb`` as nbformat writes it (sorted keys, one-space indent, a final newline)."""
    return json.dumps(nb, sort_keys=True, indent=1, ensure_ascii=False) + "\n"


def notebook_weight(nb: dict) -> dict[str, int]:
    """Bytes of notebook ``nb`` as stored: {"stored": the whole file, "widget_state": its metadata.widgets,
    "png": its base64 image/png outputs}."""
    state = nb.get("metadata", {}).get("widgets")
    return {"stored": len(_stored(nb).encode()),
            "widget_state": 0 if state is None else len(json.dumps(state, sort_keys=True, indent=1).encode()),
            "png": sum(len(_text(o["data"]["image/png"])) for c in nb["cells"] for o in c.get("outputs", [])
                       if "image/png" in o.get("data", {}))}


def lighten_folder(paths) -> list[dict]:
    """Store every course notebook among ``paths`` (``NN_*.ipynb`` files, or folders holding them) light, in place
    and atomically (a notebook already light is not rewritten). Rows {"notebook", "before", "after"}, the last two
    :func:`notebook_weight` dicts. ValueError when ``paths`` name no course notebook."""
    found = []
    for p in map(Path, paths):
        found += sorted(p.glob("[0-9][0-9]_*.ipynb")) if p.is_dir() else [p]
    if not found:
        raise ValueError(f"no course notebooks (NN_*.ipynb) in {' '.join(map(str, paths))}")
    rows = []
    for p in found:
        text = p.read_text()
        nb = json.loads(text)
        light = lighten_notebook(nb)
        if _stored(light) != text:
            write_text(p, _stored(light))
        rows.append({"notebook": p.name, "before": notebook_weight(nb), "after": notebook_weight(light)})
    return rows


def weight_table(rows: list[dict]) -> str:
    """The size table of :func:`lighten_folder`'s rows, in MB, with a total line."""
    mb = lambda n: f"{n / 1e6:8.2f}"  # noqa: E731
    lines = [f"{'notebook':36s} {'MB before':>9s} {'after':>8s} {'widgets':>8s} {'PNG':>8s} {'PNG after':>9s}"]
    total = {k: {w: sum(r[k][w] for r in rows) for w in ("stored", "widget_state", "png")} for k in ("before", "after")}
    for r in rows + [{"notebook": "all", **total}]:
        b, a = r["before"], r["after"]
        lines.append(f"{r['notebook']:36s} {mb(b['stored']):>9s} {mb(a['stored'])} {mb(b['widget_state'])} "
                     f"{mb(b['png'])} {mb(a['png']):>9s}")
    return "\n".join(lines)


@user_errors
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mi_lib.lessons.course", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("student", help="write the student edition (solutions removed, outputs cleared)")
    st.add_argument("--src", default="notebooks")
    st.add_argument("--out", default="runs/student")
    ls = sub.add_parser("list", help="print the exercise table of the course")
    ls.add_argument("--src", default="notebooks")
    lt = sub.add_parser("lighten", help="store notebooks light, in place (no widget state, PNGs re-encoded smaller; "
                                         "text outputs, sources and cell ids unchanged); prints the size table")
    lt.add_argument("paths", nargs="+", help="NN_*.ipynb notebooks, or folders holding them")
    a = ap.parse_args(argv)
    if a.cmd == "student":
        paths = write_student_edition(Path(a.src), Path(a.out))
        print(f"student edition: {len(paths)} notebooks in {a.out} (solutions removed, outputs cleared)")
    elif a.cmd == "lighten":
        print(weight_table(lighten_folder(a.paths)))
    else:
        for p in sorted(Path(a.src).glob("[0-9][0-9]_*.ipynb")):
            for ex in exercises(json.loads(p.read_text())):
                print(f"{p.name}\t{ex['id']}\t{ex['points']}\t{ex['title']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

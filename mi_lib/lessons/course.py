"""The course's editions: the stored notebooks are the instructor's (solutions, hidden tests and rubrics in),
``make student`` writes the student's, ``course grade`` grades what a student hands back.

Exercises follow the contract of docs/teaching.md in nbgrader's format (an instructor can also feed the stored
notebooks to ``nbgrader generate_assignment``):

* a **solution cell** (code) ``{"nbgrader": {"solution": true, "grade": false, "grade_id": "exN-k"}}`` binds the
  answer to ``None`` above a ``### BEGIN SOLUTION`` / ``### END SOLUTION`` region, and carries a plausible wrong
  answer in ``{"mi_lib": {"wrong": SOURCE}}`` (the wrong edition: every check must reject it);
* a **graded check cell** ``{"nbgrader": {"grade": true, "solution": false, "points": P, "grade_id": "exN-k-check"}}``
  checks type and shape visibly (and says "not answered yet" on ``None``) and asserts the answer between
  ``### BEGIN HIDDEN TESTS`` / ``### END HIDDEN TESTS``;
* a **free-response cell** (markdown) ``{"nbgrader": {"solution": true, "grade": true, "points": P}}`` holds the
  model answer and its rubric between ``=== BEGIN SOLUTION ===`` / ``=== END SOLUTION ===``.

nbgrader itself is not a dependency (it pins its own Jupyter stack and keeps a database; docs/teaching.md says how
to use it instead). This module is the few lines of its steps the course needs:

* :func:`student_notebook` - the student edition (``ClearSolutions`` + ``ClearHiddenTests`` + ``ClearOutput``, and
  every solution-bearing metadata dropped); :func:`write_student_edition` - ``make student``, atomically;
  ``keep_outputs=True`` - the course site's edition (mi_lib.lessons.site).
* :func:`wrong_notebook` - the wrong edition (solutions replaced by ``mi_lib.wrong``, hidden tests kept).
* :func:`exercises` - the exercise table (``python -m mi_lib.lessons.course list``).
* :func:`contract_problems` - the contract, checked without running anything (``course check``);
  :func:`leaks` - where the student edition would show a literal of a solution or hidden test.
* :func:`grade` - ``course grade STUDENT.ipynb --source notebooks``: the instructor's check cells restored by
  grade_id (as ``nbgrader autograde`` restores locked cells), executed, points per exercise.
* :func:`execute`, :func:`graded_results` - a notebook run from a clean kernel (the course_rerun tests).
* :func:`cell_slice` - the earlier cells a cell needs (the ones binding the names it reads, transitively), so a test
  can run one widget cell and its set-up instead of the whole notebook (the browser test).
* :func:`lighten_notebook`, :func:`lighten_png` - the notebooks as stored in git (``make notebooks`` runs
  ``python -m mi_lib.lessons.course lighten notebooks`` after executing them): no widget state, PNGs re-encoded
  within a bound a reader cannot see; text outputs, sources and cell ids untouched.
* ``course badges notebooks`` - the Binder/Colab badges and install cell (mi_lib.lessons.badges).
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
import re
import sys
import textwrap
import tokenize
from pathlib import Path

import numpy as np
from PIL import Image  # Pillow: matplotlib's own dependency

from mi_lib.cli import user_errors
from mi_lib.data.io import write_text
from mi_lib.lessons.badges import INSTALL_ID, badge_folder

__all__ = ["BEGIN", "END", "student_source", "student_notebook", "wrong_notebook", "exercises",
           "write_student_edition", "contract_problems", "leaks", "execute", "graded_results", "restore_checks",
           "grade", "grade_table", "schedule_row", "cell_slice", "cell_seconds", "lighten_png", "lighten_notebook",
           "notebook_weight", "lighten_folder", "weight_table", "main"]

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
MD_BEGIN, MD_END = "=== BEGIN SOLUTION ===", "=== END SOLUTION ==="
HIDDEN_BEGIN, HIDDEN_END = "### BEGIN HIDDEN TESTS", "### END HIDDEN TESTS"
CODE_STUB = ("# YOUR CODE HERE", "raise NotImplementedError()")
MD_STUB = ("YOUR ANSWER HERE",)
#: cell / notebook metadata the student edition keeps (everything else may carry a solution: mi_lib.wrong, the
#: execution record, the widget state, an editor's own keys)
CELL_META_KEPT = ("nbgrader", "tags", "editable", "deletable", "slideshow", "jupyter", "collapsed", "scrolled")
NB_META_KEPT = ("kernelspec", "language_info")


def _src(cell) -> str:
    s = cell.get("source", "")
    return "".join(s) if isinstance(s, list) else s


def _meta(cell) -> dict:
    return cell.get("metadata", {}).get("nbgrader", {})


def _regions(source: str, begin: str, end: str) -> list[tuple[int, int, str]]:
    """The marked regions of ``source``: (line of ``begin``, line of ``end``, indent of the ``begin`` line).

    Raises ValueError for an unclosed or nested region, or an ``end`` without ``begin``."""
    out, start = [], None
    for i, line in enumerate(source.splitlines()):
        key = line.strip()
        if key == begin:
            if start is not None:
                raise ValueError(f"nested {begin!r}")
            start = (i, line[: len(line) - len(line.lstrip())])
        elif key == end:
            if start is None:
                raise ValueError(f"{end!r} without {begin!r}")
            out.append((start[0], i, start[1]))
            start = None
    if start is not None:
        raise ValueError(f"unclosed {begin!r}")
    return out


def _replace_regions(source: str, begin: str, end: str, fill) -> str:
    """``source`` with region k (markers included) replaced by the lines ``fill(k, indent, body_lines)``."""
    lines, out, last = source.splitlines(), [], 0
    for k, (i, j, indent) in enumerate(_regions(source, begin, end)):
        out += lines[last:i] + list(fill(k, indent, lines[i + 1:j]))
        last = j + 1
    return "\n".join(out + lines[last:])


def region_text(source: str, markdown: bool = False) -> list[str]:
    """The text inside each marked solution region of ``source`` (markers excluded)."""
    begin, end = (MD_BEGIN, MD_END) if markdown else (BEGIN, END)
    lines = source.splitlines()
    return ["\n".join(lines[i + 1:j]) for i, j, _ in _regions(source, begin, end)]


def hidden_text(source: str) -> list[str]:
    """The text inside each hidden-test block of ``source`` (markers excluded)."""
    lines = source.splitlines()
    return ["\n".join(lines[i + 1:j]) for i, j, _ in _regions(source, HIDDEN_BEGIN, HIDDEN_END)]


def student_source(source: str, markdown: bool = False) -> str:
    """``source`` with every marked solution region replaced by the stub (nbgrader's ClearSolutions): a top-level
    code region by ``# YOUR CODE HERE`` (the answer is bound to ``None`` above it), an indented one (inside a
    ``def``) by ``# YOUR CODE HERE`` + ``raise NotImplementedError()`` at its indent, a markdown region by ``YOUR
    ANSWER HERE`` (nothing when the cell already shows that line). ValueError for broken markers."""
    if markdown:
        shown = any(line.strip() == MD_STUB[0] for line in student_lines(source))
        return _replace_regions(source, MD_BEGIN, MD_END, lambda k, ind, body: [] if shown else MD_STUB)
    return _replace_regions(source, BEGIN, END, lambda k, ind, body: [ind + s for s in CODE_STUB[:2 if ind else 1]])


def student_lines(source: str) -> list[str]:
    """The lines of markdown ``source`` outside its solution regions."""
    return _replace_regions(source, MD_BEGIN, MD_END, lambda k, ind, body: []).splitlines()


def strip_hidden(source: str) -> str:
    """``source`` without its hidden-test blocks, markers included (nbgrader's ClearHiddenTests)."""
    return _replace_regions(source, HIDDEN_BEGIN, HIDDEN_END, lambda k, ind, body: [])


def wrong_source(source: str, wrong) -> str:
    """``source`` with its solution regions replaced by the wrong answer ``wrong`` (metadata ``mi_lib.wrong``):
    a string replaces the first region (the others keep their solution), a list gives one source per region;
    each is indented like its region."""
    wrongs = [wrong] if isinstance(wrong, str) else list(wrong)

    def fill(k, indent, body):
        return [indent + line if line else line for line in wrongs[k].splitlines()] if k < len(wrongs) else body
    return _replace_regions(source, BEGIN, END, fill)


def _clean_metadata(nb: dict, cell_keep=CELL_META_KEPT) -> None:
    nb["metadata"] = {k: v for k, v in nb.get("metadata", {}).items() if k in NB_META_KEPT}
    for cell in nb["cells"]:
        cell["metadata"] = {k: v for k, v in cell.get("metadata", {}).items() if k in cell_keep}


def student_notebook(nb: dict, keep_outputs: bool = False) -> dict:
    """The student edition of notebook ``nb`` (nbformat 4 dict; a copy): solution regions stubbed, hidden-test
    blocks removed, every output and execution record cleared, metadata kept only where it carries no solution
    (``CELL_META_KEPT``, ``NB_META_KEPT``: no ``mi_lib.wrong``, no widget state).

    ``keep_outputs=True`` (the course site) keeps the stored outputs of the lesson's own cells, the ones outside
    every exercise (no nbgrader metadata); solution and check cells still lose theirs."""
    nb = copy.deepcopy(nb)
    _clean_metadata(nb)
    for cell in nb["cells"]:
        m, markdown = _meta(cell), cell["cell_type"] == "markdown"
        if m.get("solution"):
            cell["source"] = student_source(_src(cell), markdown=markdown)
        if not markdown and HIDDEN_BEGIN in _src(cell):
            cell["source"] = strip_hidden(_src(cell))
        if cell["cell_type"] == "code" and not (keep_outputs and not m):
            cell["outputs"], cell["execution_count"] = [], None
    return nb


def wrong_notebook(nb: dict) -> dict:
    """The "wrong edition" of ``nb`` (a copy): every solution region replaced by its cell's ``mi_lib.wrong``
    answer (:func:`wrong_source`), hidden tests kept, outputs cleared. Every graded check must fail in it."""
    nb = copy.deepcopy(nb)
    for cell in nb["cells"]:
        wrong = cell.get("metadata", {}).get("mi_lib", {}).get("wrong")
        if cell["cell_type"] == "code" and _meta(cell).get("solution") and wrong:
            cell["source"] = wrong_source(_src(cell), wrong)
        if cell["cell_type"] == "code":
            cell["outputs"], cell["execution_count"] = [], None
    return nb


def _title(cells, i: int) -> str:
    """The first line of the last non-empty markdown cell before cell ``i`` (the exercise's instructions)."""
    return next((_src(cells[j]).strip().splitlines()[0].lstrip("# ") for j in range(i - 1, -1, -1)
                 if cells[j]["cell_type"] == "markdown" and _src(cells[j]).strip()), "")


def exercises(nb: dict) -> list[dict]:
    """The exercises of ``nb`` in notebook order: [{"id", "kind" ("auto": a code solution cell graded by a check
    cell; "free-response": a markdown answer cell graded by hand, its own check), "solution" (cell index), "check"
    (cell index or None), "points", "title" (first line of the markdown cell before the solution)}]."""
    cells, found = nb["cells"], {}
    for i, c in enumerate(cells):
        m = _meta(c)
        if m.get("solution") and m.get("grade") and c["cell_type"] == "markdown":
            found[m["grade_id"]] = {"id": m["grade_id"], "kind": "free-response", "solution": i, "check": i,
                                    "points": m.get("points", 0), "title": _title(cells, i)}
        elif m.get("solution"):
            found[m["grade_id"]] = {"id": m["grade_id"], "kind": "auto", "solution": i, "check": None, "points": 0,
                                    "title": _title(cells, i)}
        elif m.get("grade"):
            ex = found.get(m["grade_id"].removesuffix("-check"))
            if ex is not None and ex["kind"] == "auto":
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


def execute(nb: dict, cwd: Path, timeout: int = 600, allow_errors: bool = True, graded_prefix: bool = True) -> dict:
    """Notebook ``nb`` (a dict) executed from a clean kernel in folder ``cwd`` (a copy, returned with its outputs).

    ``graded_prefix``: only the cells up to the last graded one run (nothing after it can change a grade: the heavy
    figures and live runs at the end of some notebooks are skipped). ``allow_errors=False``: the first error raises
    nbclient's CellExecutionError."""
    import nbformat  # the Jupyter stack: a test / CLI dependency, not the library's
    from nbclient import NotebookClient
    node = nbformat.reads(json.dumps(nb), as_version=4)  # as read from a file: sources as strings
    graded = [i for i, c in enumerate(node.cells) if _meta(c).get("grade") and c.cell_type == "code"]
    if graded_prefix:
        node.cells = node.cells[:graded[-1] + 1] if graded else []
    NotebookClient(node, timeout=timeout, allow_errors=allow_errors, kernel_name="python3",
                   resources={"metadata": {"path": str(cwd)}}).execute()
    return json.loads(nbformat.writes(node))


def _failed(cell: dict) -> bool:
    return any(o.get("output_type") == "error" for o in cell.get("outputs", []))


def graded_results(path: Path, timeout: int = 600, cwd: Path | None = None) -> dict[str, bool]:
    """Execute notebook ``path`` (its graded prefix, errors allowed); {grade_id of each graded code cell: passed}."""
    ran = execute(json.loads(Path(path).read_text()), Path(cwd or Path(path).parent), timeout)
    return {_meta(c)["grade_id"]: not _failed(c) for c in ran["cells"] if c["cell_type"] == "code" and
            _meta(c).get("grade")}


def restore_checks(student: dict, instructor: dict) -> tuple[dict, list[str]]:
    """(a copy of ``student`` whose graded check cells are the instructor's, by grade_id - source with the hidden
    tests and metadata, as ``nbgrader autograde`` restores locked cells -, the ids of checks the student deleted:
    those are put back after the solution cell of the same exercise when it is there)."""
    out = copy.deepcopy(student)
    checks = {_meta(c)["grade_id"]: c for c in instructor["cells"] if c["cell_type"] == "code" and
              _meta(c).get("grade") and not _meta(c).get("solution")}
    seen = set()
    for i, c in enumerate(out["cells"]):
        gid = _meta(c).get("grade_id")
        if gid in checks:
            out["cells"][i] = {**copy.deepcopy(checks[gid]), "outputs": [], "execution_count": None}
            seen.add(gid)
    missing = [g for g in checks if g not in seen]
    for gid in missing:
        at = next((i for i, c in enumerate(out["cells"]) if _meta(c).get("grade_id") == gid.removesuffix("-check")),
                  None)
        if at is not None:
            out["cells"].insert(at + 1, {**copy.deepcopy(checks[gid]), "outputs": [], "execution_count": None})
    return out, missing


def grade(student: dict, instructor: dict, cwd: Path, timeout: int = 600) -> list[dict]:
    """Grade ``student`` (a notebook a student answered) against ``instructor`` (the course's notebook): restore the
    instructor's check cells (:func:`restore_checks`), execute the graded prefix with errors allowed, and return one
    row per exercise of the instructor's: {"id", "kind", "points" (earned; None for a free-response answer, graded by
    hand), "max", "status" ("passed", "failed", "missing" or "to grade by hand")}."""
    restored, _ = restore_checks(student, instructor)
    ran = execute(restored, cwd, timeout)
    by_id = {_meta(c).get("grade_id"): c for c in ran["cells"] if _meta(c).get("grade_id")}
    rows = []
    for ex in exercises(instructor):
        row = {"id": ex["id"], "kind": ex["kind"], "max": ex["points"]}
        if ex["kind"] == "free-response":
            answer = next((_src(c) for c in restored["cells"] if _meta(c).get("grade_id") == ex["id"]), "")
            answered = answer.strip() not in ("", MD_STUB[0])
            row.update(points=None, status="to grade by hand" if answered else "missing")
        else:
            cell = by_id.get(ex["id"] + "-check")
            ok = cell is not None and ex["id"] in by_id and not _failed(cell)
            row.update(points=ex["points"] if ok else 0, status="passed" if ok else
                       ("missing" if cell is None or ex["id"] not in by_id else "failed"))
        rows.append(row)
    return rows


def grade_table(name: str, rows: list[dict]) -> str:
    """:func:`grade`'s rows as text: one line per exercise, then the auto-graded total."""
    lines = [f"{name}\t{r['id']}\t{r['kind']}\t{'-' if r['points'] is None else r['points']}/{r['max']}\t"
             f"{r['status']}" for r in rows]
    auto = [r for r in rows if r["kind"] == "auto"]
    manual = sum(r["max"] for r in rows if r["kind"] == "free-response")
    lines.append(f"{name}\ttotal\tauto\t{sum(r['points'] for r in auto)}/{sum(r['max'] for r in auto)}\t"
                 f"(+ {manual} points graded by hand)")
    return "\n".join(lines)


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


# --- what the student edition must not reveal: the literals of the solutions and hidden tests ---------------------
#
# The rule (tests/test_course.py's leakage test, contract_problems' visible-check test): every literal of a solution
# region or hidden-test block of exercise E - its numbers (compared by absolute value), its strings - is a secret,
# except
#   * a number with one significant digit (0, 1, 2, 0.5, 0.05, 1e-6, 30, 100: tolerances, round thresholds, counts
#     a question states) and, in markdown only, an integer below 20 (equation, section and figure numbers);
#   * a "given": a literal the edition shows anyway before the secret could help - in the code of a lesson cell or of
#     the solution cell outside its region, or in the markdown up to E's solution cell (the question states it);
#   * a string listed among alternatives: an element of a tuple/list/set of >= 2 strings in code, or a quoted string
#     a quoted choice letter in a markdown cell that quotes another one (a choice offered with the others tells nothing).
# A choice letter (one of a-h) is never a given, and is sought only in its own exercise's check and in markdown (another
# exercise's check naming "a" tells nothing of this one). A secret is sought in every visible check cell (its code
# literals, and the numbers and quoted strings of its comments) and in every markdown cell of the edition (numbers
# as written, strings only when quoted "x" 'x' or `x`: a bare word of prose is no code literal).

NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.]*\w)")
CHOICE = re.compile(r"[a-h]")  # a choice letter: never a given (a colour "b" in a plot call tells nothing of it)
QUOTED = re.compile(r"""["'`]([^"'`\n]{1,60})["'`]""")


def _num(v) -> float:
    return float(f"{abs(float(v)):.12g}")


def _one_digit(v: float) -> bool:
    return v == 0 or _num(f"{v:.0e}") == v


def _code_literals(source: str) -> tuple[set[float], set[str], set[str]]:
    """(numbers, strings, strings listed among string alternatives) of Python ``source`` (a fragment is
    dedented; IPython syntax transformed); a fragment that does not parse falls back to its quoted strings and
    numbers read as text."""
    try:
        tree = _python(textwrap.dedent(source))
    except SyntaxError:
        return {_num(x) for x in NUMBER.findall(source)}, set(QUOTED.findall(source)), set()
    nums, strs, listed = set(), set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            nums.add(_num(node.value))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            strs.add(node.value)
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            els = [e.value for e in node.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
            listed |= set(els) if len(els) >= 2 else set()
    comments = "\n".join(t.string for t in _tokens(source) if t.type == tokenize.COMMENT)
    return nums | {_num(x) for x in NUMBER.findall(comments)}, strs | set(QUOTED.findall(comments)), listed


def _tokens(source: str) -> list:
    try:
        return list(tokenize.generate_tokens(io.StringIO(textwrap.dedent(source)).readline))
    except (tokenize.TokenError, IndentationError, SyntaxError):
        return []


def _md_literals(text: str) -> tuple[set[float], set[str], set[str]]:
    """(numbers, quoted strings, quoted choice letters listed with another one) of markdown ``text``."""
    quoted = set(QUOTED.findall(text))
    letters = {q for q in quoted if CHOICE.fullmatch(q)}
    return {_num(x) for x in NUMBER.findall(text)}, quoted, letters if len(letters) >= 2 else set()


def _secrets(nb: dict, ex: dict) -> tuple[set[float], set[str]]:
    """The literals of exercise ``ex``'s solution regions and hidden blocks, less its givens (the rule above)."""
    cells = nb["cells"]
    sol = _src(cells[ex["solution"]])
    parts = region_text(sol, markdown=ex["kind"] == "free-response")
    if ex["kind"] == "auto" and ex["check"] is not None:
        parts += hidden_text(_src(cells[ex["check"]]))
    nums, strs = set(), set()
    for part in parts:
        n, s_, _ = _md_literals(part) if ex["kind"] == "free-response" else _code_literals(part)
        nums, strs = nums | n, strs | s_
    given_n, given_s = set(), set()
    for i, c in enumerate(cells):
        graded = _meta(c).get("grade") or _meta(c).get("solution")
        if c["cell_type"] == "code" and (not graded or i == ex["solution"]):
            n, s_, _ = _code_literals(student_source(_src(c)) if i == ex["solution"] else _src(c))
        elif c["cell_type"] == "markdown" and i < ex["solution"]:
            n, s_, _ = _md_literals(student_source(_src(c), markdown=True))
        else:
            continue
        given_n, given_s = given_n | n, given_s | s_
    nums = {v for v in nums - given_n if not _one_digit(v)}
    return nums, {v for v in strs if v.strip() and (CHOICE.fullmatch(v) or v not in given_s)}


def leaks(nb: dict, markdown: bool = True) -> list[str]:
    """Where the student edition of instructor notebook ``nb`` shows a secret of an exercise (the rule above): one
    line per (exercise, cell, value). ``markdown=False``: the visible check cells only (the contract check)."""
    student, out = student_notebook(nb), []
    targets = []
    for i, c in enumerate(student["cells"]):
        m = _meta(nb["cells"][i])
        if c["cell_type"] == "code" and m.get("grade"):
            targets.append((i, "check", m["grade_id"], _code_literals(_src(c))))
        elif c["cell_type"] == "markdown" and markdown:
            targets.append((i, "markdown", None, _md_literals(_src(c))))
    for ex in exercises(nb):
        nums, strs = _secrets(nb, ex)
        for i, where, gid, (n, s_, listed) in targets:
            small = {v for v in n if where == "markdown" and v == int(v) and v < 20}
            other = where == "check" and gid != ex["id"] + "-check"  # choice letters: sought in E's own check only
            shown = {v for v in (strs & s_) - listed if not (other and CHOICE.fullmatch(v))}
            hit = sorted(map(str, (nums & n) - small)) + sorted(map(repr, shown))
            out += [f"{ex['id']}: cell {i} ({where}) shows {h}" for h in hit]
    return out


def _answer_names(nb: dict, ex: dict) -> set[str]:
    """The names exercise ``ex``'s top-level solution regions bind that its check cell reads (its answers)."""
    cells, sol = nb["cells"], _src(nb["cells"][ex["solution"]])
    top = [r for r, (_, _, indent) in zip(region_text(sol), _regions(sol, BEGIN, END)) if not indent]
    bound = set().union(*(_bound(_python(r)) for r in top)) if top else set()
    check = _python(_src(cells[ex["check"]]))
    own = {n.id for n in ast.walk(check) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}  # loop vars
    return bound & (_read(check) - own)


def _none_bound_above(source: str, name: str) -> bool:
    """Whether a top-level statement ``name = None`` (or ``a, name = None, None``, or ``a = name = None``) stands
    above the first top-level solution region of ``source``."""
    first = next((i for i, _, indent in _regions(source, BEGIN, END) if not indent), 0)
    try:
        above = _python("\n".join(source.splitlines()[:first]))
    except SyntaxError:
        return False

    def nones(v):
        return (isinstance(v, ast.Constant) and v.value is None) or (
            isinstance(v, ast.Tuple) and all(nones(e) for e in v.elts))

    def names(t):
        return {t.id} if isinstance(t, ast.Name) else set().union(*map(names, t.elts)) if isinstance(
            t, ast.Tuple) else set()
    return any(isinstance(st, ast.Assign) and nones(st.value) and name in set().union(*map(names, st.targets))
               for st in above.body)


def _parses(source: str) -> bool:
    try:
        _python(source)
        return True
    except SyntaxError:
        return False


def _auto_problems(nb: dict, ex: dict) -> list[str]:
    """Contract problems of auto exercise ``ex`` (see :func:`contract_problems`)."""
    cells, eid, out = nb["cells"], ex["id"], []
    sol = cells[ex["solution"]]
    if ex["check"] is None or ex["check"] < ex["solution"]:
        return [f"{eid}: no graded check cell ({eid}-check) after the solution"]
    if not [h for h in hidden_text(_src(cells[ex["check"]])) if h.strip()]:
        out.append(f"{eid}: the check cell has no (non-empty) {HIDDEN_BEGIN!r} block")
    wrong = sol.get("metadata", {}).get("mi_lib", {}).get("wrong")
    wrongs = [wrong] if isinstance(wrong, str) else wrong or []
    if not wrongs or not all(isinstance(w, str) and w.strip() for w in wrongs):
        out.append(f"{eid}: no wrong answer in the solution cell's metadata (mi_lib.wrong)")
    elif not _parses(wrong_source(_src(sol), wrong)):
        out.append(f"{eid}: the solution cell with its wrong answer (mi_lib.wrong) is not valid Python")
    if f"{eid}: not answered yet" not in strip_hidden(_src(cells[ex["check"]])):
        out.append(f"{eid}: the visible check never prints '{eid}: not answered yet'")
    if not region_text(_src(sol)):
        out.append(f"{eid}: the solution cell has no {BEGIN!r} region")
        return out
    out += [f"{eid}: the answer {n} is not bound to None above the solution region"
            for n in sorted(_answer_names(nb, ex)) if not n.startswith("_") and not _none_bound_above(_src(sol), n)]
    return out


def contract_problems(nb: dict, number: int | None = None) -> list[str]:
    """What notebook ``nb`` (number ``number``, e.g. 6 for 06_*.ipynb; read off its first exercise id when None)
    breaks of the exercise contract (docs/teaching.md), read without running it; [] when nothing:

    * ids ``exN-1``, ``exN-2``, ... in notebook order, 3-5 exercises from notebook 02 on, each with a title line
      ``### Exercise N.k (P points): ...`` (a free-response one may say ``(P points, free response):``) above it and
      points > 0;
    * an auto exercise: a graded check cell ``exN-k-check`` after the solution, with a non-empty hidden-test block
      and a visible part that prints ``exN-k: not answered yet`` and shows none of the solution's literals
      (:func:`leaks`); a ``mi_lib.wrong`` answer in the solution cell's metadata (the cell stays valid Python with
      it); every answer the check reads bound to ``None`` above the (top-level) region (``_name``s are the
      solution's temporaries, read by hidden tests only);
    * a free-response exercise (a markdown solution + grade cell): a solution region holding a rubric; from
      notebook 04 on at least one."""
    exs, out = exercises(nb), []
    if number is None:
        number = int(re.match(r"ex(\d+)-", exs[0]["id"]).group(1)) if exs else 0
    if number >= 2 and not 3 <= len(exs) <= 5:
        out.append(f"{len(exs)} exercises (the contract asks for 3-5)")
    for k, ex in enumerate(exs, 1):
        eid = ex["id"]
        if eid != f"ex{number}-{k}":
            out.append(f"{eid}: exercise {k} of notebook {number} must be ex{number}-{k}")
        title = f"Exercise {number}.{k} ({ex['points']} point{'s' if ex['points'] != 1 else ''}):"
        titled = ex["title"].startswith(title) or (ex["kind"] == "free-response" and ex["title"].startswith(
            title.replace("):", ", free response):")))
        if not titled or ex["points"] <= 0:
            out.append(f"{eid}: the markdown above must open with '### {title} <title>' (points > 0)")
        if ex["kind"] == "auto":
            out += _auto_problems(nb, ex)
        elif not any("rubric" in r.lower() for r in region_text(_src(nb["cells"][ex["solution"]]), markdown=True)):
            out.append(f"{eid}: the free-response cell has no {MD_BEGIN!r} region holding a rubric")
    if number >= 4 and not any(ex["kind"] == "free-response" for ex in exs):
        out.append(f"no free-response exercise (the contract asks for one from notebook 04 on)")
    return out + leaks(nb, markdown=False)


def cell_slice(nb: dict, index: int) -> list[int]:
    """The code cells to run, in order, so that cell ``index`` finds every notebook name it reads: walking back,
    each cell that binds a name still needed (or changes it in place: ``x[k] = ...``, ``x.update(...)`` read ``x``
    too) joins, and the names it reads become needed. The first code cell (imports, settings) always joins;
    the install cell (mi_lib.lessons.badges) never does."""
    cells = nb["cells"]
    code = [i for i, c in enumerate(cells[:index]) if c["cell_type"] == "code" and c.get("id") != INSTALL_ID]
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


#: the schedule's assumptions (docs/teaching.md): reading speed of technical prose, minutes per exercise by kind
READ_WPM, AUTO_MIN, FREE_MIN = 120, 8, 10


def schedule_row(nb: dict) -> dict:
    """What notebook ``nb`` asks of a class: {"run_s" (its stored cells' run time, :func:`cell_seconds`), "words"
    (of its markdown, as the student edition shows it), "auto", "free" (exercises by kind), "points", "minutes"
    (reading at READ_WPM + the run time + AUTO_MIN / FREE_MIN per exercise, rounded up to 5)}."""
    words = sum(len(_src(c).split()) for c in student_notebook(nb)["cells"] if c["cell_type"] == "markdown")
    run_s = sum(cell_seconds(c) for c in nb["cells"] if c["cell_type"] == "code")
    exs = exercises(nb)
    auto = sum(e["kind"] == "auto" for e in exs)
    minutes = words / READ_WPM + run_s / 60 + AUTO_MIN * auto + FREE_MIN * (len(exs) - auto)
    return {"run_s": round(run_s), "words": words, "auto": auto, "free": len(exs) - auto,
            "points": sum(e["points"] for e in exs), "minutes": int(5 * -(-minutes // 5))}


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


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m mi_lib.lessons.course", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("student", help="write the student edition (solutions and hidden tests removed, outputs "
                                         "cleared)")
    st.add_argument("--src", default="notebooks")
    st.add_argument("--out", default="runs/student")
    ls = sub.add_parser("list", help="print the exercise table of the course")
    ls.add_argument("--src", default="notebooks")
    ck = sub.add_parser("check", help="print what each notebook breaks of the exercise contract (exit 1 if any)")
    ck.add_argument("--src", default="notebooks")
    gr = sub.add_parser("grade", help="grade answered student notebooks against the course's check cells")
    gr.add_argument("notebooks", nargs="+", help="answered STUDENT.ipynb files (named as the course's)")
    gr.add_argument("--source", default="notebooks", help="the instructor's notebooks (the course's folder)")
    gr.add_argument("--timeout", type=int, default=600, help="seconds per cell")
    bd = sub.add_parser("badges", help="put the Binder/Colab badges and the install cell atop every notebook")
    bd.add_argument("folder", nargs="?", default="notebooks")
    bd.add_argument("--pyproject", default="pyproject.toml", help="where [project.urls] Repository is set")
    sc = sub.add_parser("schedule", help="print minutes per notebook (docs/teaching.md's schedule)")
    sc.add_argument("--src", default="notebooks")
    lt = sub.add_parser("lighten", help="store notebooks light, in place (no widget state, PNGs re-encoded smaller; "
                                         "text outputs, sources and cell ids unchanged); prints the size table")
    lt.add_argument("paths", nargs="+", help="NN_*.ipynb notebooks, or folders holding them")
    return ap


def _grade_cli(paths: list[str], source: Path, timeout: int) -> None:
    for p in map(Path, paths):
        inst = source / p.name
        if not p.is_file() or not inst.is_file():
            raise ValueError(f"cannot grade {p}: {'it is missing' if not p.is_file() else f'no {inst} to grade it by'}")
        rows = grade(json.loads(p.read_text()), json.loads(inst.read_text()), p.resolve().parent, timeout)
        print(grade_table(p.name, rows))


@user_errors
def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    if a.cmd == "student":
        paths = write_student_edition(Path(a.src), Path(a.out))
        print(f"student edition: {len(paths)} notebooks in {a.out} (solutions and hidden tests removed, outputs "
              f"cleared)")
    elif a.cmd == "lighten":
        print(weight_table(lighten_folder(a.paths)))
    elif a.cmd == "grade":
        _grade_cli(a.notebooks, Path(a.source), a.timeout)
    elif a.cmd == "badges":
        changed = badge_folder(Path(a.folder), Path(a.pyproject))
        print(f"badges and install cell: {len(changed)} notebooks updated in {a.folder}")
    elif a.cmd == "schedule":
        print("notebook\trun_s\twords\tauto\tfree\tpoints\tminutes")
        for p in sorted(Path(a.src).glob("[0-9][0-9]_*.ipynb")):
            print("\t".join([p.name, *map(str, schedule_row(json.loads(p.read_text())).values())]))
    elif a.cmd == "check":
        bad = 0
        for p in sorted(Path(a.src).glob("[0-9][0-9]_*.ipynb")):
            problems = contract_problems(json.loads(p.read_text()), int(p.name[:2]))
            bad += len(problems)
            print("\n".join(f"{p.name}\t{x}" for x in problems) or f"{p.name}\tok")
        return 1 if bad else 0
    else:
        for p in sorted(Path(a.src).glob("[0-9][0-9]_*.ipynb")):
            for ex in exercises(json.loads(p.read_text())):
                print(f"{p.name}\t{ex['id']}\t{ex['kind']}\t{ex['points']}\t{ex['title']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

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
* :func:`exercises` - the exercise table of a notebook (the README's table; ``python -m mi_lib.course list``).
* :func:`write_student_edition` - ``make student``: every notebook into a folder outside git, written atomically.
* :func:`graded_results` - run a notebook with errors allowed and say which graded cells failed (the test that each
  check really checks something: all fail in the student edition, all pass in the stored one).
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile
from pathlib import Path

from .cli import user_errors

__all__ = ["BEGIN", "END", "student_source", "student_notebook", "exercises", "write_student_edition",
           "graded_results", "main"]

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
    """A copy of notebook ``nb`` (nbformat 4 dict) with solutions stubbed (solution cells only) and outputs
    cleared."""
    nb = copy.deepcopy(nb)
    for cell in nb["cells"]:
        if _meta(cell).get("solution"):
            cell["source"] = student_source(_src(cell), markdown=cell["cell_type"] == "markdown")
        if cell["cell_type"] == "code":
            cell["outputs"], cell["execution_count"] = [], None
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


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def write_student_edition(src: Path, out: Path) -> list[Path]:
    """Write the student edition of every ``NN_*.ipynb`` in ``src`` (and its ``sanitize.cfg``) into ``out``."""
    src, out = Path(src), Path(out)
    if out.resolve() == src.resolve():
        raise ValueError(f"the student edition must not overwrite the course: --out {out} is the source folder")
    notebooks = sorted(src.glob("[0-9][0-9]_*.ipynb"))
    if not notebooks:
        raise ValueError(f"no course notebooks (NN_*.ipynb) in {src}")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for p in notebooks:
        nb = student_notebook(json.loads(p.read_text()))
        _write_atomic(out / p.name, json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
        written.append(out / p.name)
    return written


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


@user_errors
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mi_lib.course", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    st = sub.add_parser("student", help="write the student edition (solutions removed, outputs cleared)")
    st.add_argument("--src", default="notebooks")
    st.add_argument("--out", default="runs/student")
    ls = sub.add_parser("list", help="print the exercise table of the course")
    ls.add_argument("--src", default="notebooks")
    a = ap.parse_args(argv)
    if a.cmd == "student":
        paths = write_student_edition(Path(a.src), Path(a.out))
        print(f"student edition: {len(paths)} notebooks in {a.out} (solutions removed, outputs cleared)")
    else:
        for p in sorted(Path(a.src).glob("[0-9][0-9]_*.ipynb")):
            for ex in exercises(json.loads(p.read_text())):
                print(f"{p.name}\t{ex['id']}\t{ex['points']}\t{ex['title']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

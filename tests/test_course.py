"""The course's exercises and its student edition (mi_lib.lessons.course): every notebook has 3-5 graded exercises in
nbgrader's format, the student edition removes every solution, output and widget state and keeps every graded cell,
and every graded check fails in the student edition (so it checks something) while it passes in the stored, solved
course (its stored output; `make test`'s nbval run re-executes it).

Nothing here executes the course (issue 33): that a check fails without its solution is proved from the cells'
syntax (:func:`mi_lib.lessons.course.check_failure_reasons`); `make test-all` also runs the student edition (marked
`course_rerun`) and confirms it."""
import json
from pathlib import Path

import pytest

from mi_lib.lessons.course import (cell_slice, check_failure_reasons, exercises, graded_results, student_notebook,
                                   student_source, write_student_edition)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def _nb(path):
    return json.loads(path.read_text())


def test_student_source_replaces_each_region_with_an_indented_stub():
    src = "a = 1\ndef f(x):\n    ### BEGIN SOLUTION\n    y = x + 1\n    return y\n    ### END SOLUTION\nb = 2"
    assert student_source(src) == "a = 1\ndef f(x):\n    # YOUR CODE HERE\n    raise NotImplementedError()\nb = 2"
    two = "### BEGIN SOLUTION\nx = 1\n### END SOLUTION\nz = 0\n### BEGIN SOLUTION\ny = 2\n### END SOLUTION"
    assert student_source(two).count("raise NotImplementedError()") == 2 and "x = 1" not in student_source(two)
    assert student_source("no markers\nhere") == "no markers\nhere"
    md = "Your answer:\n=== BEGIN SOLUTION ===\nthe rotation\n=== END SOLUTION ==="
    assert student_source(md, markdown=True) == "Your answer:\nYOUR ANSWER HERE"


@pytest.mark.parametrize("bad", ["### BEGIN SOLUTION\nx = 1", "x = 1\n### END SOLUTION",
                                 "### BEGIN SOLUTION\n### BEGIN SOLUTION\n### END SOLUTION"])
def test_student_source_refuses_broken_markers(bad):
    with pytest.raises(ValueError):
        student_source(bad)


def test_student_notebook_touches_only_solution_cells_and_clears_outputs():
    sol = {"cell_type": "code", "source": "### BEGIN SOLUTION\nans = 42\n### END SOLUTION", "execution_count": 3,
           "outputs": [{"output_type": "stream", "name": "stdout", "text": "42"}],
           "metadata": {"nbgrader": {"solution": True, "grade": False, "grade_id": "ex"}}}
    plain = {"cell_type": "code", "source": "### BEGIN SOLUTION (not an exercise)", "execution_count": 4,
             "outputs": [], "metadata": {}}
    nb = {"cells": [sol, plain], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    out = student_notebook(nb)
    assert "42" not in out["cells"][0]["source"] and out["cells"][0]["outputs"] == []
    assert out["cells"][0]["execution_count"] is None and out["cells"][1]["source"] == plain["source"]
    assert nb["cells"][0]["source"].count("42") == 1  # the input is not modified


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_has_three_to_five_graded_exercises(path):
    nb = _nb(path)
    exs = exercises(nb)
    assert 3 <= len(exs) <= 5, f"{path.name}: {len(exs)} exercises (the course asks for 3-5)"
    for ex in exs:
        sol, check = nb["cells"][ex["solution"]], ex["check"]
        assert check is not None and check > ex["solution"], f"{path.name} {ex['id']}: no graded check cell after it"
        src = "".join(sol["source"])
        assert "BEGIN SOLUTION" in src and "END SOLUTION" in src, f"{path.name} {ex['id']}: no marked solution"
        check_cell = nb["cells"][check]
        assert "assert" in "".join(check_cell["source"]), f"{path.name} {ex['id']}: check cell asserts nothing"
        assert check_cell["metadata"]["nbgrader"].get("points", 0) > 0
        errors = [o for o in check_cell.get("outputs", []) if o.get("output_type") == "error"]
        assert not errors, f"{path.name} {ex['id']}: the stored solution fails its own check"
        assert ex["title"], f"{path.name} {ex['id']}: no markdown question before the solution"
    ids = [c["metadata"]["nbgrader"]["grade_id"] for c in nb["cells"] if "nbgrader" in c.get("metadata", {})]
    assert len(ids) == len(set(ids)), f"{path.name}: duplicate grade_id"


def _solution_lines(nb: dict) -> set[str]:
    """The substantial lines (25+ characters, comments dropped) inside the solution regions that appear nowhere else
    in ``nb`` (a line the lesson shows elsewhere is not the edition's to remove)."""
    inside, outside = set(), set()
    for c in nb["cells"]:
        region = False
        for line in "".join(c["source"]).splitlines():
            key = line.split("  # ")[0].strip()
            if key in ("### BEGIN SOLUTION", "=== BEGIN SOLUTION ==="):
                region = True
            elif key in ("### END SOLUTION", "=== END SOLUTION ==="):
                region = False
            elif len(key) >= 25:
                (inside if region else outside).add(key)
    return inside - outside


def test_make_student_writes_every_notebook_without_solutions(tmp_path):
    written = write_student_edition(ROOT / "notebooks", tmp_path / "student")
    assert [p.name for p in written] == [p.name for p in NOTEBOOKS]
    for src, p in zip(NOTEBOOKS, written):
        text, course = p.read_text(), _nb(src)
        nb = json.loads(text)
        assert "BEGIN SOLUTION" not in text and '"outputs": []' in text
        assert all(c.get("outputs", []) == [] and c.get("execution_count") is None and
                   "execution" not in c.get("metadata", {}) for c in nb["cells"] if c["cell_type"] == "code")
        assert "widgets" not in nb["metadata"], f"{p.name}: the stored widget state (rendered solutions) is kept"
        leaked = [line for line in _solution_lines(course) if line in text]
        assert not leaked, f"{p.name}: solution lines in the student edition: {leaked[:3]}"
        # every graded check cell is there, unchanged, with its points; nothing else changed but solutions
        assert len(nb["cells"]) == len(course["cells"])
        for a, b in zip(course["cells"], nb["cells"]):
            if a.get("metadata", {}).get("nbgrader", {}).get("grade"):
                assert a["source"] == b["source"] and a["metadata"]["nbgrader"] == b["metadata"]["nbgrader"]
            elif not a.get("metadata", {}).get("nbgrader", {}).get("solution"):
                assert a["source"] == b["source"]
        assert "image/png" not in text, f"{p.name}: the student edition stores a figure"  # small, light course or not
    with pytest.raises(ValueError):
        write_student_edition(ROOT / "notebooks", ROOT / "notebooks")


def _notebook(*cells) -> dict:
    """A notebook of (kind, source, nbgrader metadata or None) cells."""
    return {"cells": [{"cell_type": k, "source": src, "metadata": {"nbgrader": m} if m else {}, "outputs": [],
                       "execution_count": None} for k, src, m in cells], "metadata": {}, "nbformat": 4,
            "nbformat_minor": 5}


SOL = {"solution": True, "grade": False, "grade_id": "ex"}
CHECK = {"solution": False, "grade": True, "grade_id": "ex-check", "points": 1}


@pytest.mark.parametrize("check, proved", [
    ("assert ans == 3", "reads ans"),
    ("x = 2\nassert abs(ans - x) < 1e-9", "reads ans"),
    ("for k in (1, 2):\n    assert f(k) == k + 1", "calls f"),
    ("try:\n    r = f(1)\nfinally:\n    pass", "calls f"),
    ("if ans_flag:\n    assert ans == 3", "reads ans_flag"),
    ("assert True, ans", None),  # the message is read only when the assert fails
    ("if False:\n    assert ans == 3", None),  # a branch may not run
    ("try:\n    ok = ans == 3\nexcept NameError:\n    ok = True\nassert ok", None),  # a caught error
    ("ans = 3\nassert ans == 3", None),  # the check binds the name itself
    ("def g():\n    return ans\nassert True", None),  # a function body that nothing calls
    ("assert early == 1", None),  # bound before the solution too: the student edition has it
])
def test_check_failure_reasons_proves_only_what_the_syntax_guarantees(check, proved):
    nb = _notebook(("code", "import math\nearly = 1", None),
                   ("code", "def f(x):\n    ### BEGIN SOLUTION\n    return x + 1\n    ### END SOLUTION\n"
                            "### BEGIN SOLUTION\nans, ans_flag, early = 3, True, 1\n### END SOLUTION", SOL),
                   ("code", check, CHECK))
    reason = check_failure_reasons(nb)["ex"]
    assert (reason is None) if proved is None else reason.startswith(proved), reason


def test_check_failure_reasons_follows_where_a_stubbed_function_is_bound():
    sol = ("code", "def f(x):\n    ### BEGIN SOLUTION\n    return x + 1\n    ### END SOLUTION", SOL)
    before = _notebook(("code", "def f(x):\n    return 2", None), sol, ("code", "assert f(1) == 2", CHECK))
    assert check_failure_reasons(before)["ex"].startswith("calls f")  # the stub replaces the earlier f
    between = _notebook(sol, ("code", "def f(x):\n    return 2", None), ("code", "assert f(1) == 2", CHECK))
    assert check_failure_reasons(between)["ex"] is None  # rebound after the stub: the check may pass


def test_check_failure_reasons_sees_a_function_stub_that_returns_first():
    nb = _notebook(("code", "def f(x):\n    return 0\n    ### BEGIN SOLUTION\n    return x\n    ### END SOLUTION",
                    SOL), ("code", "assert f(1) == 0", CHECK))
    assert check_failure_reasons(nb)["ex"] is None  # the stub is never reached: the check passes without a solution


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_graded_check_must_fail_without_its_solution(path):
    reasons = check_failure_reasons(_nb(path))
    assert set(reasons) == {ex["id"] for ex in exercises(_nb(path))}
    unproved = [k for k, r in reasons.items() if r is None]
    assert not unproved, f"{path.name}: checks that might pass without their solution: {unproved}"


def test_cell_slice_follows_the_names_back():
    nb = _notebook(("code", "%matplotlib inline\nimport numpy as np", None), ("markdown", "# text", None),
                   ("code", "a = np.ones(3)", None), ("code", "b = 7  # unused", None),
                   ("code", "a[0] = 5", None), ("code", "c = a.sum()\nd = 1", None), ("code", "a = 0", None),
                   ("code", "print(c + d)", None))
    assert cell_slice(nb, 7) == [0, 2, 4, 5, 7]  # not b, not the later a = 0
    assert cell_slice(nb, 4) == [0, 2, 4]
    assert cell_slice(nb, 2) == [0, 2]


@pytest.mark.course_rerun
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_graded_check_fails_in_the_student_edition(path, tmp_path):
    student = tmp_path / path.name
    student.write_text(json.dumps(student_notebook(_nb(path))))
    results = graded_results(student, cwd=tmp_path)
    assert results, f"{path.name}: no graded cells"
    passed = [k for k, ok in results.items() if ok]
    assert not passed, f"{path.name}: graded checks that pass without the solution: {passed}"

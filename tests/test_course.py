"""The course's exercises and its student edition (mi_lib.course): every notebook has 3-5 graded exercises in
nbgrader's format, the student edition removes every solution and clears every output, and every graded check
fails in the student edition (so it checks something) while it passes in the stored, solved course."""
import json
from pathlib import Path

import pytest

from mi_lib.course import exercises, graded_results, student_notebook, student_source, write_student_edition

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


def test_make_student_writes_every_notebook_without_solutions(tmp_path):
    written = write_student_edition(ROOT / "notebooks", tmp_path / "student")
    assert [p.name for p in written] == [p.name for p in NOTEBOOKS]
    for p in written:
        text = p.read_text()
        assert "BEGIN SOLUTION" not in text and '"outputs": []' in text
        assert all(c.get("outputs", []) == [] for c in json.loads(text)["cells"])
    with pytest.raises(ValueError):
        write_student_edition(ROOT / "notebooks", ROOT / "notebooks")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_graded_check_fails_in_the_student_edition(path, tmp_path):
    student = tmp_path / path.name
    student.write_text(json.dumps(student_notebook(_nb(path))))
    results = graded_results(student, cwd=tmp_path)
    assert results, f"{path.name}: no graded cells"
    passed = [k for k, ok in results.items() if ok]
    assert not passed, f"{path.name}: graded checks that pass without the solution: {passed}"

"""The course's exercises and its editions (mi_lib.lessons.course, the contract of docs/teaching.md):

* the contract, read without running anything (:func:`contract_problems`), on small synthetic notebooks (a good one
  and its broken variants) and on every course notebook;
* the leakage test: the student edition of every stored notebook, built in memory, holds no solution or hidden-test
  text, no output, no widget state, no ``mi_lib.wrong`` metadata, and none of the literals of any solution region
  or hidden block where a student reads (:func:`leaks`; the rule is documented above it in course.py);
* the editions executed on the synthetic notebook (the student's runs unanswered, the wrong one fails every check,
  the instructor's passes, ``course grade`` scores an answered one);
* `make test-all` (marked ``course_rerun``): the course's student edition runs top to bottom unanswered with no error,
  and its wrong edition fails every auto-graded check. That the instructor's checks pass is nbval's: `make test`
  re-executes the stored notebooks and compares their outputs (a failing check raises)."""
import json
from pathlib import Path

import pytest

from mi_lib.lessons.course import (_none_bound_above, cell_slice, contract_problems, execute, exercises, leaks,
                                   main, restore_checks, strip_hidden, student_notebook, student_source, wrong_notebook,
                                   wrong_source, write_student_edition)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def _nb(path):
    return json.loads(path.read_text())


def _src(cell):
    return "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]


def test_student_source_replaces_each_region_with_a_stub_raising_only_inside_a_def():
    src = "a = 1\ndef f(x):\n    ### BEGIN SOLUTION\n    y = x + 1\n    return y\n    ### END SOLUTION\nb = 2"
    assert student_source(src) == "a = 1\ndef f(x):\n    # YOUR CODE HERE\n    raise NotImplementedError()\nb = 2"
    two = "ans = None\n### BEGIN SOLUTION\nans = 1\n### END SOLUTION\nz = 0\n### BEGIN SOLUTION\ny = 2\n### END SOLUTION"
    assert student_source(two) == "ans = None\n# YOUR CODE HERE\nz = 0\n# YOUR CODE HERE"  # top level: no raise
    assert student_source("no markers\nhere") == "no markers\nhere"
    md = "Your answer:\n=== BEGIN SOLUTION ===\nthe rotation\n=== END SOLUTION ==="
    assert student_source(md, markdown=True) == "Your answer:\nYOUR ANSWER HERE"
    shown = "YOUR ANSWER HERE\n=== BEGIN SOLUTION ===\nthe rotation\n=== END SOLUTION ==="
    assert student_source(shown, markdown=True) == "YOUR ANSWER HERE"  # the stub line is there already


@pytest.mark.parametrize("bad", ["### BEGIN SOLUTION\nx = 1", "x = 1\n### END SOLUTION",
                                 "### BEGIN SOLUTION\n### BEGIN SOLUTION\n### END SOLUTION"])
def test_student_source_refuses_broken_markers(bad):
    with pytest.raises(ValueError):
        student_source(bad)


def test_hidden_tests_go_and_wrong_answers_replace_regions():
    check = "assert x is None or x > 0\n### BEGIN HIDDEN TESTS\nassert x == 42\n### END HIDDEN TESTS\nprint('ok')"
    assert strip_hidden(check) == "assert x is None or x > 0\nprint('ok')"
    sol = "def f(x):\n    ### BEGIN SOLUTION\n    return x\n    ### END SOLUTION\n### BEGIN SOLUTION\ny = 1\n### END SOLUTION"
    assert wrong_source(sol, "return -x") == "def f(x):\n    return -x\ny = 1"  # a string: the first region only
    assert wrong_source(sol, ["return 0", "y = 2"]) == "def f(x):\n    return 0\ny = 2"


def test_student_notebook_drops_every_solution_bearing_part():
    sol = {"cell_type": "code", "source": "ans = None\n### BEGIN SOLUTION\nans = 42\n### END SOLUTION",
           "execution_count": 3, "outputs": [{"output_type": "stream", "name": "stdout", "text": "42"}],
           "metadata": {"nbgrader": {"solution": True, "grade": False, "grade_id": "ex"}, "mi_lib": {"wrong": "ans = 41"},
                        "execution": {"iopub.execute_input": "2026-01-01T00:00:00Z"}, "tags": ["keep"]}}
    check = {"cell_type": "code", "source": "### BEGIN HIDDEN TESTS\nassert ans == 42\n### END HIDDEN TESTS",
             "execution_count": 4, "outputs": [], "metadata": {"nbgrader": {"grade": True, "grade_id": "ex-check"}}}
    plain = {"cell_type": "code", "source": "### BEGIN SOLUTION (not an exercise)", "execution_count": 5,
             "outputs": [{"output_type": "stream", "name": "stdout", "text": "lesson"}], "metadata": {}}
    nb = {"cells": [sol, check, plain], "metadata": {"widgets": {"state": "42"}, "kernelspec": {"name": "python3"}},
          "nbformat": 4, "nbformat_minor": 5}
    out = student_notebook(nb)
    assert "42" not in json.dumps(out) and out["metadata"] == {"kernelspec": {"name": "python3"}}
    assert out["cells"][0]["metadata"] == {"nbgrader": sol["metadata"]["nbgrader"], "tags": ["keep"]}
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in out["cells"])
    assert out["cells"][2]["source"] == plain["source"]
    site = student_notebook(nb, keep_outputs=True)  # the course site: the lesson's own outputs stay
    assert site["cells"][2]["outputs"] == plain["outputs"] and site["cells"][0]["outputs"] == []
    assert nb["cells"][0]["source"].count("42") == 1  # the input is not modified


# --- a small notebook that keeps the contract, and its broken variants ------------------------------------------

SOL = {"solution": True, "grade": False, "locked": False, "schema_version": 3}
CHECK = {"solution": False, "grade": True, "locked": True, "schema_version": 3}


def _cell(kind, src, nbgrader=None, wrong=None):
    meta = {"nbgrader": nbgrader} if nbgrader else {}
    if wrong is not None:
        meta["mi_lib"] = {"wrong": wrong}
    cell = {"cell_type": kind, "source": src, "metadata": meta}
    return {**cell, "outputs": [], "execution_count": None} if kind == "code" else cell


def _good() -> dict:
    """Notebook 04 of a course: two auto exercises at top level, one inside a def, one free-response."""
    cells = [
        _cell("markdown", "# 04 · A small lesson"),
        _cell("code", "import math\nvalues = [3.0, 4.0]"),
        _cell("markdown", "### Exercise 4.1 (2 points): the hypotenuse\nSet `ans_hyp` (a float) from `values`."),
        _cell("code", "ans_hyp = None  # your answer: a float\n### BEGIN SOLUTION\nans_hyp = math.hypot(*values)\n"
                      "### END SOLUTION", {**SOL, "grade_id": "ex4-1"}, "ans_hyp = float(sum(values))"),
        _cell("code", "if ans_hyp is None:\n    print('ex4-1: not answered yet')\nelse:\n    assert isinstance(ans_hyp,"
                      " float), 'ans_hyp must be a float'\n### BEGIN HIDDEN TESTS\nassert ans_hyp is not None, 'not "
                      "answered'\nassert abs(ans_hyp - math.sqrt(sum(v * v for v in values))) < 1e-9, 'not the "
                      "hypotenuse'\n### END HIDDEN TESTS", {**CHECK, "grade_id": "ex4-1-check", "points": 2}),
        _cell("markdown", "### Exercise 4.2 (1 point): a choice\nWhich is longer? Set `ans_choice` to \"a\" (the first"
                          " side), \"b\" (the hypotenuse) or \"c\" (neither)."),
        _cell("code", "ans_choice = None\n### BEGIN SOLUTION\nans_choice = 'b'\n### END SOLUTION",
              {**SOL, "grade_id": "ex4-2"}, "ans_choice = 'a'"),
        _cell("code", "if ans_choice is None:\n    print('ex4-2: not answered yet')\nelse:\n    assert ans_choice in "
                      "('a', 'b', 'c'), 'one of a, b, c'\n### BEGIN HIDDEN TESTS\nassert ans_choice == 'b', 'not "
                      "that one'\n### END HIDDEN TESTS", {**CHECK, "grade_id": "ex4-2-check", "points": 1}),
        _cell("markdown", "### Exercise 4.3 (2 points): a function\nWrite `my_double(x)`: twice `x`."),
        _cell("code", "def my_double(x):\n    ### BEGIN SOLUTION\n    return 2 * x\n    ### END SOLUTION",
              {**SOL, "grade_id": "ex4-3"}, "return 3 * x"),
        _cell("code", "try:\n    my_double(1)\nexcept NotImplementedError:\n    print('ex4-3: not answered yet')\n"
                      "### BEGIN HIDDEN TESTS\nassert my_double(21) == 42, 'not twice x'\n### END HIDDEN TESTS",
              {**CHECK, "grade_id": "ex4-3-check", "points": 2}),
        _cell("markdown", "### Exercise 4.4 (3 points): why\nWhy is the hypotenuse the longest side?"),
        _cell("markdown", "=== BEGIN SOLUTION ===\nIt faces the largest angle.\n\n**Rubric (3 points):**\n- 2: the "
                          "angle\n- 1: a clear sentence\n=== END SOLUTION ===",
              {"solution": True, "grade": True, "grade_id": "ex4-4", "points": 3, "locked": False}),
        _cell("markdown", "## Takeaways\nThe hypotenuse is the longest side of a right triangle."),
        _cell("code", "print('the lesson goes on without the answers')"),
    ]
    return {"cells": cells, "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                        "language": "python"}}, "nbformat": 4, "nbformat_minor": 5}


def test_exercises_reads_auto_and_free_response_exercises():
    got = [(e["id"], e["kind"], e["solution"], e["check"], e["points"]) for e in exercises(_good())]
    assert got == [("ex4-1", "auto", 3, 4, 2), ("ex4-2", "auto", 6, 7, 1), ("ex4-3", "auto", 9, 10, 2),
                   ("ex4-4", "free-response", 12, 12, 3)]
    assert exercises(_good())[3]["title"] == "Exercise 4.4 (3 points): why"


def test_the_good_notebook_keeps_the_contract_and_leaks_nothing():
    assert contract_problems(_good(), 4) == [] and contract_problems(_good()) == []
    assert leaks(_good()) == []


def _edit(index, **changes):
    def apply(nb):
        nb["cells"][index].update(changes)
    return apply


def _drop_wrong(nb):
    del nb["cells"][3]["metadata"]["mi_lib"]


def _renumber(nb):
    nb["cells"][6]["metadata"]["nbgrader"]["grade_id"] = "ex4-5"
    nb["cells"][7]["metadata"]["nbgrader"]["grade_id"] = "ex4-5-check"


def _no_free_response(nb):
    del nb["cells"][12]["metadata"]["nbgrader"]


BROKEN = {  # variant: the problem contract_problems must name
    "no hidden block": (_edit(4, source="assert ans_hyp is None or isinstance(ans_hyp, float)"), "HIDDEN TESTS"),
    "no wrong answer": (_drop_wrong, "mi_lib.wrong"),
    "a wrong answer that does not parse": (_edit(6, metadata={"nbgrader": {**SOL, "grade_id": "ex4-2"},
                                                              "mi_lib": {"wrong": "ans_choice = "}}), "not valid Python"),
    "no 'not answered yet'": (_edit(4, source="assert ans_hyp is None or isinstance(ans_hyp, float)\n### BEGIN HIDDEN "
                                              "TESTS\nassert ans_hyp > 4.5\n### END HIDDEN TESTS"), "not answered yet"),
    "visible answer": (_edit(7, source="assert ans_choice is None or ans_choice == 'b'\n### BEGIN HIDDEN TESTS\n"
                                       "assert ans_choice == 'b'\n### END HIDDEN TESTS"), "shows 'b'"),
    "visible number in a comment": (_edit(10, source="try:\n    my_double(1)  # my_double(21) is 42\nexcept "
                                                     "NotImplementedError:\n    pass\n### BEGIN HIDDEN TESTS\n"
                                                     "assert my_double(21) == 42\n### END HIDDEN TESTS"), "shows 42"),
    "answer not bound to None": (_edit(3, source="### BEGIN SOLUTION\nans_hyp = math.hypot(*values)\n### END "
                                                 "SOLUTION"), "ans_hyp is not bound to None"),
    "ids out of order": (_renumber, "must be ex4-2"),
    "title without points": (_edit(2, source="### Exercise 4.1: the hypotenuse"), "must open with"),
    "no free-response": (_no_free_response, "no free-response"),
    "no rubric": (_edit(12, source="=== BEGIN SOLUTION ===\nIt faces the largest angle.\n=== END SOLUTION ==="),
                  "rubric"),
}


@pytest.mark.parametrize("name", BROKEN)
def test_contract_problems_names_each_broken_rule(name):
    nb = _good()
    BROKEN[name][0](nb)
    problems = contract_problems(nb, 4)
    assert any(BROKEN[name][1] in p for p in problems), problems


def test_leaks_finds_a_secret_in_later_prose_but_not_the_questions_givens():
    nb = _good()
    nb["cells"][13]["source"] = "## Takeaways\nDoubling 21 gives 42, and the answer to 4.2 was `b`."
    assert sorted(x.split("shows ")[1] for x in leaks(nb)) == ["'b'", "21.0", "42.0"]
    nb = _good()  # a number the question states is a given; one significant digit is never a secret
    nb["cells"][8]["source"] += " Check it on 21 (it gives 42)."
    nb["cells"][13]["source"] = "## Takeaways\nDoubling 21 gives 42 in 1e-9 of a second."
    assert leaks(nb) == []


def test_the_editions_run_as_the_contract_says_and_grade_scores_an_answer(tmp_path, capsys):
    """One kernel per edition: the student's runs to the end unanswered with no error; the wrong one fails every
    auto check; the instructor's passes them; an answered student notebook is graded by the restored checks."""
    inst = _good()
    student = execute(student_notebook(inst), tmp_path, allow_errors=False, graded_prefix=False)
    assert "ex4-1: not answered yet" in json.dumps(student["cells"][4]["outputs"])

    def failed(ran):
        return {c["metadata"]["nbgrader"]["grade_id"] for c in ran["cells"] if c.get("metadata", {}).get("nbgrader",
                {}).get("grade") and c["cell_type"] == "code" and any(o["output_type"] == "error" for o in c["outputs"])}
    assert failed(execute(wrong_notebook(inst), tmp_path)) == {"ex4-1-check", "ex4-2-check", "ex4-3-check"}
    assert failed(execute(inst, tmp_path)) == set()
    answered = student_notebook(inst)
    answered["cells"][3]["source"] = "ans_hyp = None\nans_hyp = 5.0"  # right
    answered["cells"][6]["source"] = "ans_choice = 'c'"  # wrong
    answered["cells"][7]["source"] = "pass  # a student emptied the check: grading restores it"
    answered["cells"][9]["source"] = "def my_double(x):\n    return x + x"  # right
    answered["cells"][12]["source"] = "The largest angle is opposite it."
    (tmp_path / "04_small.ipynb").write_text(json.dumps(answered))
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "04_small.ipynb").write_text(json.dumps(inst))
    assert main(["grade", str(tmp_path / "04_small.ipynb"), "--source", str(tmp_path / "src")]) == 0
    rows = [line.split("\t")[1:5] for line in capsys.readouterr().out.splitlines()]
    assert rows == [["ex4-1", "auto", "2/2", "passed"], ["ex4-2", "auto", "0/1", "failed"],
                    ["ex4-3", "auto", "2/2", "passed"], ["ex4-4", "free-response", "-/3", "to grade by hand"],
                    ["total", "auto", "4/5", "(+ 3 points graded by hand)"]]


def test_restore_checks_puts_back_a_deleted_check_after_its_solution():
    inst = _good()
    student = student_notebook(inst)
    del student["cells"][7]
    restored, missing = restore_checks(student, inst)
    assert missing == ["ex4-2-check"] and _src(restored["cells"][7]) == _src(inst["cells"][7])
    assert "HIDDEN TESTS" in _src(restored["cells"][4])


# --- the course's notebooks ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_keeps_the_exercise_contract(path):
    problems = contract_problems(_nb(path), int(path.name[:2]))
    assert not problems, f"{path.name}: {len(problems)} contract problems: " + "; ".join(problems[:6])


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_the_stored_solutions_pass_their_checks(path):
    nb = _nb(path)
    for ex in exercises(nb):
        if ex["kind"] == "auto" and ex["check"] is not None:
            errors = [o for o in nb["cells"][ex["check"]].get("outputs", []) if o.get("output_type") == "error"]
            assert not errors, f"{path.name} {ex['id']}: the stored solution fails its own check"
    ids = [c["metadata"]["nbgrader"]["grade_id"] for c in nb["cells"] if "nbgrader" in c.get("metadata", {})]
    assert len(ids) == len(set(ids)), f"{path.name}: duplicate grade_id"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_student_edition_reveals_no_solution(path):
    """The leakage test: no value of any solution is recoverable from the student edition (see the rule above
    mi_lib.lessons.course.leaks), and nothing else that carries one is left."""
    nb = _nb(path)
    edition = student_notebook(nb)
    text = json.dumps(edition, ensure_ascii=False)
    for marker in ("BEGIN SOLUTION", "END SOLUTION", "HIDDEN TESTS"):
        assert marker not in text, f"{path.name}: {marker!r} left in the student edition"
    assert "widgets" not in edition["metadata"], f"{path.name}: the widget state is kept"
    assert not any("mi_lib" in c["metadata"] or "execution" in c["metadata"] for c in edition["cells"])
    assert all(c.get("outputs", []) == [] for c in edition["cells"]), f"{path.name}: outputs left"
    leaked = [line for line in _solution_lines(nb) if line in text]
    assert not leaked, f"{path.name}: solution lines in the student edition: {leaked[:3]}"
    found = leaks(nb)
    assert not found, f"{path.name}: {len(found)} solution values readable in the student edition: {found[:6]}"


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
            if a.get("metadata", {}).get("nbgrader", {}).get("grade") and a["cell_type"] == "code":
                assert strip_hidden(_src(a)) == _src(b) and a["metadata"]["nbgrader"] == b["metadata"]["nbgrader"]
            elif not a.get("metadata", {}).get("nbgrader", {}).get("solution"):
                assert _src(a) == _src(b)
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


def test_cell_slice_follows_the_names_back():
    nb = _notebook(("code", "%matplotlib inline\nimport numpy as np", None), ("markdown", "# text", None),
                   ("code", "a = np.ones(3)", None), ("code", "b = 7  # unused", None),
                   ("code", "a[0] = 5", None), ("code", "c = a.sum()\nd = 1", None), ("code", "a = 0", None),
                   ("code", "print(c + d)", None))
    assert cell_slice(nb, 7) == [0, 2, 4, 5, 7]  # not b, not the later a = 0
    assert cell_slice(nb, 4) == [0, 2, 4]
    assert cell_slice(nb, 2) == [0, 2]


def _graded_prefix_ids(nb):
    return {ex["id"] + "-check" for ex in exercises(nb) if ex["kind"] == "auto"}


@pytest.mark.course_rerun
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_student_edition_runs_top_to_bottom_unanswered(path, tmp_path):
    """Contract rule 4: with every exercise unanswered, every cell runs (the checks say "not answered yet", the
    cells after an exercise never read its answer). The whole notebook: no error allowed anywhere."""
    execute(student_notebook(_nb(path)), tmp_path, timeout=900, allow_errors=False, graded_prefix=False)


@pytest.mark.course_rerun
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_auto_check_rejects_the_wrong_answer(path, tmp_path):
    """The wrong edition (each solution replaced by its mi_lib.wrong answer, hidden tests kept), run up to the last
    graded cell: each wrong answer runs (a wrong answer that raises would fail its check vacuously) and every
    auto-graded check fails."""
    nb = _nb(path)
    ran = execute(wrong_notebook(nb), tmp_path, timeout=900)
    broken = [ex["id"] for ex in exercises(nb) if ex["kind"] == "auto" and
              any(o.get("output_type") == "error" for o in ran["cells"][ex["solution"]]["outputs"])]
    assert not broken, f"{path.name}: wrong answers that raise instead of answering (mi_lib.wrong): {broken}"
    results = {c["metadata"]["nbgrader"]["grade_id"]: not any(o.get("output_type") == "error" for o in c["outputs"])
               for c in ran["cells"] if c["cell_type"] == "code" and c["metadata"].get("nbgrader", {}).get("grade")}
    want = _graded_prefix_ids(nb)
    assert want and want <= set(results), f"{path.name}: checks that did not run: {sorted(want - set(results))}"
    passed = sorted(k for k in want if results[k])
    assert not passed, f"{path.name}: checks that accept the wrong answer: {passed}"


def test_none_binding_above_a_region_is_read_from_the_syntax():
    """The answers pre-bound to None (issue 29's contract): one per line, a tuple, or a chain all count; a value
    other than None, or a binding inside or below the region, does not."""
    body = "\n### BEGIN SOLUTION\nx = 1\n### END SOLUTION\ny = None\n"
    for above, names in [("a = None", {"a"}), ("a, b = None, None", {"a", "b"}), ("a = b = c = None  # answers",
                         {"a", "b", "c"}), ("a = 0", set()), ("", set())]:
        src = above + body
        assert {n for n in "abcxy" if _none_bound_above(src, n)} == names, above

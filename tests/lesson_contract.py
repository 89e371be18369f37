"""The shape every rebuilt lesson keeps (issue 29), shared by tests/test_lessons_08..10.py: learning goals first,
takeaways last, the prose within its budget (markdown words, the badges cell of mi_lib.lessons.badges not counted),
no markdown cell over 200 words, no stored error or ``nan``, and every exercise to the contract
(:func:`mi_lib.lessons.course.contract_problems`)."""
import re

from mi_lib.lessons.badges import BADGE_ID
from mi_lib.lessons.course import contract_problems


def check_lesson(nb: dict, number: int, max_words: int) -> list[str]:
    """Assert the shape above on notebook ``nb`` (number ``number``); its markdown sources, badges cell left out."""
    cells = nb["cells"]
    md = ["".join(c["source"]) for c in cells if c["cell_type"] == "markdown" and c.get("id") != BADGE_ID]
    words = [len(re.findall(r"\S+", s)) for s in md]
    assert sum(words) <= max_words and max(words) <= 200, (sum(words), max(words))
    assert "**You will learn**" in md[0] and md[-1].startswith("## Takeaways")
    for c in cells:
        for o in c.get("outputs", []):
            assert o["output_type"] != "error", "".join(c["source"])[:80]
            text = "".join(o.get("text", "")) + "".join(o.get("data", {}).get("text/plain", ""))
            assert not re.search(r"\bnan\b", text), text[:200]
    assert contract_problems(nb, number) == []
    return md

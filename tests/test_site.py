"""The course site (mi_lib.lessons.site, `make site`): it builds from the stored notebooks offline, has a page per
notebook with the exercises' instructions and the lesson's stored figures, and shows no solution: no solution or
hidden-test marker in any notebook page, its sources or the search index, no line of a solution region or hidden
block on a notebook's page."""
import html
import json
import re
from pathlib import Path

import pytest

from mi_lib.lessons.course import exercises, hidden_text, region_text
from mi_lib.lessons.site import absolute_links, build_site

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
URL = "https://github.com/o/r"


def test_relative_links_point_at_the_repository():
    md = "[a](docs/x.md) [b](../constraints.txt) [c](https://e.org) [d](#top) [e](./teaching.md#s)"
    assert absolute_links(md, URL, "docs") == (f"[a]({URL}/blob/main/docs/docs/x.md) [b]({URL}/blob/main/"
                                              f"constraints.txt) [c](https://e.org) [d](#top) "
                                              f"[e]({URL}/blob/main/docs/teaching.md#s)")


def _key(line: str) -> str:
    return line.split("  # ")[0].strip()


def _secret_lines(nb: dict) -> set[str]:
    """Lines of 30+ characters (a trailing comment dropped) of the solution regions and hidden blocks that appear
    nowhere else in ``nb`` (a line a lesson cell shows too is no secret of the edition's; contract rule 5 is the
    notebooks' own test)."""
    inside, outside = set(), set()
    for c in nb["cells"]:
        src = "".join(c["source"]) if isinstance(c["source"], list) else c["source"]
        md = c["cell_type"] == "markdown"
        secret = set(region_text(src, markdown=md)) | (set() if md else set(hidden_text(src)))
        lines = {_key(line) for part in secret for line in part.splitlines() if len(_key(line)) >= 30}
        inside |= lines
        outside |= {_key(line) for line in src.splitlines()} - lines
    return inside - outside


def _text(path: Path) -> str:
    """An HTML page as a reader sees its text: tags dropped, entities decoded, whitespace runs as one space."""
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", "", path.read_text(errors="replace"))))


def _words(text: str) -> str:
    """``text``'s letters and digits, runs of anything else as one space (markdown and typographic quotes aside)."""
    return " " + re.sub(r"[^0-9A-Za-z]+", " ", re.sub(r"[`*'’_]", "", text)).strip() + " "


def test_the_site_has_a_page_per_notebook_and_no_solution(tmp_path):
    pytest.importorskip("myst_nb", reason="the site needs the docs extra (make setup installs it with dev)")
    pages = build_site(ROOT, tmp_path / "site")
    assert [p.name for p in pages] == [f"{p.stem}.html" for p in NOTEBOOKS] and all(p.is_file() for p in pages)
    assert (tmp_path / "site" / "index.html").is_file() and (tmp_path / "site" / "teaching.html").is_file()
    files = [p for p in (tmp_path / "site").rglob("*") if p.is_file() and p.suffix in (".html", ".ipynb", ".txt",
                                                                                        ".js", ".md")
             and "notebooks" in p.parts or p.name == "searchindex.js"]  # (teaching.md names the markers)
    for f in files:
        raw = f.read_text(errors="replace")
        for marker in ("BEGIN SOLUTION", "END SOLUTION", "HIDDEN TESTS"):
            assert marker not in raw, f"{f.name}: {marker!r} on the site"
    for nb_path, page in zip(NOTEBOOKS, pages):
        nb, text = json.loads(nb_path.read_text()), _text(page)
        leaked = [line for line in _secret_lines(nb)  # whole lines: probe_gen = ... does not leak _gen = ...
                  if re.search(r"(?<!\w)" + re.escape(re.sub(r"\s+", " ", line)), text)]
        assert not leaked, f"{page.name}: solution lines on the site: {leaked[:3]}"
        words = _words(text)
        for ex in exercises(nb):
            assert _words(ex["title"]) in words, f"{page.name}: the instructions of {ex['id']} are not on its page"
        assert "<img" in page.read_text(), f"{page.name}: no stored figure shown"

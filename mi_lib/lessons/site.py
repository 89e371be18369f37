"""The course site (issue 29): ``make site`` renders the course into ``runs/site/`` (Sphinx + myst-nb, offline from
the package registry alone; nothing is executed): the README as the front page, docs/teaching.md, and a page per
notebook.

What a page shows: the student edition of the notebook (mi_lib.lessons.course.student_notebook with
``keep_outputs=True``): every lesson cell with its stored outputs (figures, tables, printed results), every
exercise's instructions and its visible check, and no solution: solution regions stubbed, hidden tests removed, the
solution and check cells' outputs cleared, no solution-bearing metadata. Relative links of the README and
docs/teaching.md point at the repository ([project.urls] Repository), where the files they name live.

``python -m mi_lib.lessons.site --out runs/site`` (``make site``); tests/test_site.py builds it into a temporary folder.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

from mi_lib.cli import user_errors
from mi_lib.data.io import write_text
from mi_lib.lessons.badges import BRANCH, repository_url
from mi_lib.lessons.course import student_notebook

CONF = '''# written by mi_lib.lessons.site: the course site's Sphinx configuration
project = "MonoIndoor Lab"
extensions = ["myst_nb"]
nb_execution_mode = "off"  # the stored outputs are shown; nothing runs
myst_enable_extensions = ["dollarmath", "amsmath"]
html_theme = "alabaster"
html_title = "MonoIndoor Lab"
exclude_patterns = ["_build"]
suppress_warnings = ["myst.header", "myst.xref_missing", "mystnb.unknown_mime_type", "misc.highlighting_failure"]
'''


def absolute_links(markdown: str, url: str, folder: str) -> str:
    """``markdown`` with each relative link ``](path)`` (relative to repository folder ``folder``, "" for the root)
    pointing at the file in the repository at ``url`` instead."""
    def fix(m):
        link = m.group(1)
        if re.match(r"[a-z]+:|#|/", link):
            return m.group(0)
        parts = []
        for part in (folder + "/" + link if folder else link).split("/"):
            if part == "..":
                parts = parts[:-1]
            elif part not in ("", "."):
                parts.append(part)
        return f"]({url}/blob/{BRANCH}/{'/'.join(parts)})"
    return re.sub(r"\]\(([^)\s]+)\)", fix, markdown)


def write_sources(root: Path, src: Path) -> list[str]:
    """The site's Sphinx sources in ``src``, from repository ``root``: conf.py, index.md (the README and the table
    of contents), teaching.md, notebooks/NN_*.ipynb (the site edition). The notebook pages' names."""
    url = repository_url(root / "pyproject.toml")
    notebooks = sorted((root / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    if not notebooks:
        raise ValueError(f"no course notebooks (NN_*.ipynb) in {root / 'notebooks'}")
    pages = [f"notebooks/{p.stem}" for p in notebooks]
    for p in notebooks:
        edition = student_notebook(json.loads(p.read_text()), keep_outputs=True)
        write_text(src / "notebooks" / p.name, json.dumps(edition, indent=1, ensure_ascii=False) + "\n")
    write_text(src / "teaching.md", absolute_links((root / "docs" / "teaching.md").read_text(), url, "docs"))
    toc = "\n".join(["", "```{toctree}", ":maxdepth: 1", ":caption: The course", "", "teaching", *pages, "```", ""])
    write_text(src / "index.md", absolute_links((root / "README.md").read_text(), url, "") + toc)
    write_text(src / "conf.py", CONF)
    return pages


def build_site(root: Path, out: Path) -> list[Path]:
    """Render the course of repository ``root`` into ``out`` (HTML); the notebook pages written. RuntimeError when
    Sphinx fails."""
    from sphinx.cmd.build import build_main  # the docs extra: a build tool, not the library's dependency
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        pages = write_sources(Path(root), src)
        code = build_main(["-b", "html", "-q", "-d", str(Path(tmp) / "doctrees"), str(src), str(out)])
    if code:
        raise RuntimeError(f"sphinx-build failed (exit {code}); its messages are above")
    return [Path(out) / f"{page}.html" for page in pages]


@user_errors
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mi_lib.lessons.site", description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=".", help="the repository (README.md, docs/, notebooks/, pyproject.toml)")
    ap.add_argument("--out", default="runs/site")
    a = ap.parse_args(argv)
    pages = build_site(Path(a.root), Path(a.out))
    print(f"course site: {len(pages)} notebook pages, open {Path(a.out) / 'index.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

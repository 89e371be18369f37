"""Run the course without installing it: every notebook opens with a markdown cell of Binder and Colab badges and a
code cell that installs the library (``mi_lib``) when the kernel lacks it (Colab, a fresh kernel elsewhere); where
it is installed (``make lab``, Binder, whose ``binder/postBuild`` installs it) that cell does nothing.

The repository's address is set in one place, ``[project.urls] Repository`` of ``pyproject.toml`` (a fork sets its
own there and re-runs ``python -m mi_lib.lessons.course badges notebooks``). The install cell is plain Python (no
IPython magic), so tests/test_badges.py runs it with ``mi_lib`` hidden and ``subprocess`` mocked.

* :func:`repository_url` - the address, read from ``pyproject.toml``.
* :func:`badge_markdown`, :func:`install_source` - the two cells' text for one notebook.
* :func:`add_badges` - a notebook with the two cells at its top (idempotent: the cells are found again by id).
* :func:`badge_folder` - every ``NN_*.ipynb`` of a folder, in place.
"""
from __future__ import annotations

import copy
import json
import re
import tomllib
from pathlib import Path
from urllib.parse import quote

from mi_lib.data.io import write_text

BADGE_ID, INSTALL_ID = "course-badges", "course-install"  # the two cells' ids (nbformat 4.5 cell ids)
BRANCH = "main"  # the branch Colab opens (Binder opens the default branch: HEAD)
BINDER_BADGE = "https://mybinder.org/badge_logo.svg"
COLAB_BADGE = "https://colab.research.google.com/assets/colab-badge.svg"


def repository_url(pyproject: Path) -> str:
    """``[project.urls] Repository`` of ``pyproject`` (https://github.com/OWNER/NAME); ValueError when missing or
    not a GitHub repository (Binder and Colab open GitHub repositories)."""
    urls = tomllib.loads(Path(pyproject).read_text()).get("project", {}).get("urls", {})
    url = urls.get("Repository", "").rstrip("/")
    if not re.fullmatch(r"https://github\.com/[\w.-]+/[\w.-]+", url):
        raise ValueError(f"{pyproject}: [project.urls] Repository must be a https://github.com/OWNER/NAME address "
                         f"(found {url!r})")
    return url


def badge_markdown(url: str, notebook: str) -> str:
    """The badges cell of notebook file name ``notebook`` (in the repository's ``notebooks/``)."""
    slug = url.removeprefix("https://github.com/")
    binder = f"https://mybinder.org/v2/gh/{slug}/HEAD?labpath={quote('notebooks/' + notebook, safe='')}"
    colab = f"https://colab.research.google.com/github/{slug}/blob/{BRANCH}/notebooks/{notebook}"
    return (f"[![Open in Binder]({BINDER_BADGE})]({binder}) [![Open in Colab]({COLAB_BADGE})]({colab})  \n"
            "Run it without installing anything: Binder or Colab (the next cell installs the course library there).")


def install_source(url: str) -> str:
    """The install cell: ``pip install`` of the repository when ``import mi_lib`` fails, nothing otherwise."""
    return ("# Colab, or a kernel without the course library: install it from the repository (nothing to do elsewhere)\n"
            "import importlib\nimport subprocess\nimport sys\n\n"
            "try:\n    import mi_lib  # noqa: F401\nexcept ImportError:\n"
            f"    subprocess.run([sys.executable, \"-m\", \"pip\", \"install\", \"-q\", \"mi_lib @ git+{url}\"], "
            "check=True)\n"
            "    importlib.invalidate_caches()\n    import mi_lib  # noqa: F401")


def _shift_counts(nb: dict, by: int) -> None:
    for cell in nb["cells"]:
        if cell["cell_type"] == "code" and isinstance(cell.get("execution_count"), int):
            cell["execution_count"] += by
            for out in cell.get("outputs", []):
                if isinstance(out.get("execution_count"), int):
                    out["execution_count"] += by


def add_badges(nb: dict, url: str, notebook: str) -> dict:
    """A copy of ``nb`` opening with the badges cell and the install cell (their sources refreshed when they are
    there already). A newly inserted install cell counts as the first execution of a stored, executed notebook:
    every execution count after it moves up by one (the cell prints nothing where the library is installed)."""
    nb = copy.deepcopy(nb)
    ids = [c.get("id") for c in nb["cells"]]
    badges = {"cell_type": "markdown", "id": BADGE_ID, "metadata": {},
              "source": badge_markdown(url, notebook).splitlines(True)}  # a list of lines, as nbformat stores it
    install = {"cell_type": "code", "id": INSTALL_ID, "metadata": {}, "source": install_source(url).splitlines(True),
               "outputs": [], "execution_count": None}
    if INSTALL_ID in ids:
        nb["cells"][ids.index(INSTALL_ID)]["source"] = install["source"]
    else:
        executed = any(isinstance(c.get("execution_count"), int) for c in nb["cells"] if c["cell_type"] == "code")
        _shift_counts(nb, 1)
        install["execution_count"] = 1 if executed else None
        nb["cells"].insert(0, install)
    ids = [c.get("id") for c in nb["cells"]]
    if BADGE_ID in ids:
        nb["cells"][ids.index(BADGE_ID)]["source"] = badges["source"]
    else:
        nb["cells"].insert(0, badges)
    return nb


def setup_cells(nb: dict) -> set[int]:
    """Indices of the badges and install cells in ``nb`` (empty before the script ran)."""
    return {i for i, c in enumerate(nb["cells"]) if c.get("id") in (BADGE_ID, INSTALL_ID)}


def badge_folder(folder: Path, pyproject: Path) -> list[Path]:
    """Put the two cells at the top of every ``NN_*.ipynb`` in ``folder``, in place and atomically (a notebook
    that already has them, up to date, is not rewritten); the notebooks rewritten."""
    url, changed = repository_url(pyproject), []
    paths = sorted(Path(folder).glob("[0-9][0-9]_*.ipynb"))
    if not paths:
        raise ValueError(f"no course notebooks (NN_*.ipynb) in {folder}")
    for p in paths:
        text = p.read_text()
        new = json.dumps(add_badges(json.loads(text), url, p.name), sort_keys=True, indent=1,
                         ensure_ascii=False) + "\n"
        if new != text:
            write_text(p, new)
            changed.append(p)
    return changed

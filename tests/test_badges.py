"""Run it without installing (issue 29): every notebook opens with Binder/Colab badges and an install cell
(mi_lib.lessons.badges). The install cell's own code runs here with mi_lib hidden (a meta-path blocker) and
subprocess mocked: it asks pip for the repository set in pyproject.toml, and does nothing where mi_lib imports."""
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from mi_lib.lessons.badges import (BADGE_ID, INSTALL_ID, add_badges, badge_folder, install_source, repository_url,
                                   setup_cells)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
URL = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["urls"]["Repository"]


class _HideMiLib:
    """A meta-path finder that makes ``import mi_lib`` fail as on a machine without it."""

    def find_spec(self, name, path=None, target=None):
        if name == "mi_lib" or name.startswith("mi_lib."):
            raise ImportError(f"No module named {name!r} (hidden by the test)")
        return None


def _run_install_cell(source: str, monkeypatch, hide: bool) -> list:
    """Run ``source`` with subprocess.run recorded (and mi_lib hidden when ``hide``); the calls made."""
    calls = []
    with monkeypatch.context() as m:
        m.setattr(subprocess, "run", lambda cmd, **kw: calls.append((cmd, kw)))
        if hide:
            for k in [k for k in sys.modules if k == "mi_lib" or k.startswith("mi_lib.")]:
                m.delitem(sys.modules, k)
            m.setattr(sys, "meta_path", [_HideMiLib(), *sys.meta_path])
        try:
            exec(compile(source, "<install cell>", "exec"), {})
        except ImportError:
            assert hide and calls  # the re-import after the (mocked) install fails: nothing was installed
    return calls


def test_repository_url_is_read_from_pyproject_and_checked(tmp_path):
    assert repository_url(ROOT / "pyproject.toml") == URL and URL.startswith("https://github.com/")
    bad = tmp_path / "pyproject.toml"
    bad.write_text('[project]\nname = "x"\n[project.urls]\nRepository = "https://example.org/x"\n')
    with pytest.raises(ValueError, match="Repository"):
        repository_url(bad)


def test_install_cell_installs_the_repository_only_when_mi_lib_is_missing(monkeypatch):
    source = install_source(URL)
    assert "%" not in source and "!" not in source  # plain Python: no IPython magic
    calls = _run_install_cell(source, monkeypatch, hide=True)
    assert len(calls) == 1
    cmd, kw = calls[0]
    assert cmd == [sys.executable, "-m", "pip", "install", "-q", f"mi_lib @ git+{URL}"] and kw == {"check": True}
    assert _run_install_cell(source, monkeypatch, hide=False) == []  # mi_lib imports: nothing installed


def test_add_badges_is_idempotent_and_shifts_execution_counts():
    nb = {"cells": [{"cell_type": "markdown", "id": "t", "metadata": {}, "source": "# 01 · Title"},
                    {"cell_type": "code", "id": "c", "metadata": {}, "source": "x = 1", "execution_count": 1,
                     "outputs": [{"output_type": "execute_result", "execution_count": 1, "data": {}, "metadata": {}}]}],
          "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    once = add_badges(nb, URL, "01_x.ipynb")
    assert [c["id"] for c in once["cells"]] == [BADGE_ID, INSTALL_ID, "t", "c"] and setup_cells(once) == {0, 1}
    assert [c.get("execution_count") for c in once["cells"][1:] if c["cell_type"] == "code"] == [1, 2]
    assert once["cells"][3]["outputs"][0]["execution_count"] == 2
    slug = URL.removeprefix("https://github.com/")
    badges = "".join(once["cells"][0]["source"])
    assert f"mybinder.org/v2/gh/{slug}/HEAD?labpath=notebooks%2F01_x.ipynb" in badges
    assert f"colab.research.google.com/github/{slug}/blob/main/notebooks/01_x.ipynb" in badges
    assert add_badges(once, URL, "01_x.ipynb") == once


def test_badge_folder_rewrites_only_what_changes(tmp_path):
    nb = {"cells": [{"cell_type": "markdown", "id": "t", "metadata": {}, "source": "# 01"}], "metadata": {},
          "nbformat": 4, "nbformat_minor": 5}
    (tmp_path / "01_x.ipynb").write_text(json.dumps(nb))
    assert badge_folder(tmp_path, ROOT / "pyproject.toml") == [tmp_path / "01_x.ipynb"]
    assert badge_folder(tmp_path, ROOT / "pyproject.toml") == []
    with pytest.raises(ValueError):
        badge_folder(tmp_path / "none", ROOT / "pyproject.toml")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_notebook_opens_with_the_badges_and_the_install_cell(path, monkeypatch):
    """The cells `python -m mi_lib.lessons.course badges notebooks` puts there, up to date with pyproject's URL,
    and each notebook's own install cell behaves as above."""
    nb = json.loads(path.read_text())
    assert [c.get("id") for c in nb["cells"][:2]] == [BADGE_ID, INSTALL_ID], f"{path.name}: run course badges"
    assert add_badges(nb, URL, path.name) == nb, f"{path.name}: badges out of date (run course badges notebooks)"
    source = "".join(nb["cells"][1]["source"])
    calls = _run_install_cell(source, monkeypatch, hide=True)
    assert [c[0][-1] for c in calls] == [f"mi_lib @ git+{URL}"]


def test_binder_installs_the_library_at_the_locked_versions():
    """binder/ (it takes precedence over the root environment.yml on Binder): Python as environment.yml's, and
    postBuild installs the repository with constraints.txt (repo2docker runs it once the repository is copied)."""
    import os
    import yaml
    env = yaml.safe_load((ROOT / "binder" / "environment.yml").read_text())
    root_env = yaml.safe_load((ROOT / "environment.yml").read_text())
    python = [d for d in env["dependencies"] if isinstance(d, str) and d.startswith("python=")]
    assert python and python == [d for d in root_env["dependencies"] if isinstance(d, str) and d.startswith("python=")]
    post = ROOT / "binder" / "postBuild"
    assert os.access(post, os.X_OK) and "-c constraints.txt -e ." in post.read_text()

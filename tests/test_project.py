"""The project frame: dependencies agree between pyproject.toml, environment.yml and the lock file constraints.txt;
README names the commands."""
import re
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _names(reqs):
    return {re.split(r"[<>=!~\[ ]", r, maxsplit=1)[0].lower() for r in reqs}


def test_environment_yml_matches_pyproject():
    pp = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    want = {r.replace(" ", "") for r in pp["dependencies"] + pp["optional-dependencies"]["dev"]}
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    assert any(str(d).startswith("python=3.11") for d in env["dependencies"] if isinstance(d, str))
    pip = next(d["pip"] for d in env["dependencies"] if isinstance(d, dict))
    have = {p.replace(" ", "") for p in pip if not p.startswith("-")}
    assert have == want, f"only in pyproject: {sorted(want - have)}; only in environment.yml: {sorted(have - want)}"
    assert "-e .[dev]" in pip and "-c constraints.txt" in pip  # conda installs the locked versions too


def _pins():
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, version = line.split("==")
            pins[name.strip().lower().replace("_", "-")] = version.strip()
    return pins


def test_constraints_pin_every_dependency_within_pyprojects_ranges():
    """The lock file (make lock) pins each dependency, and every pin satisfies pyproject's range; make setup and
    environment.yml install from it, so a course adopted in September installs the same versions in October."""
    from packaging.requirements import Requirement
    pp = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pins = _pins()
    assert len(pins) > 50 and all(re.fullmatch(r"[0-9][0-9A-Za-z.+!-]*", v) for v in pins.values())
    for r in map(Requirement, pp["dependencies"] + pp["optional-dependencies"]["dev"]):
        name = r.name.lower().replace("_", "-")
        assert name in pins, f"constraints.txt pins no version of {r.name} (run make lock)"
        assert r.specifier.contains(pins[name], prereleases=True), f"{r.name}=={pins[name]} is outside {r}"
    make = (ROOT / "Makefile").read_text()
    assert "CONSTRAINTS ?= constraints.txt" in make and "$(PIN) -e" in make


def test_top_level_layout():
    allowed = {"notebooks", "mi_lib", "data_scripts", "tests", "docs", "environment.yml", "README.md", "pyproject.toml",
               "constraints.txt", "LICENSE", "THIRD_PARTY.md", "Makefile", "binder", ".ci", ".git", ".gitignore", ".venv", "runs"}
    extra = {p.name for p in ROOT.iterdir()} - allowed
    extra = {e for e in extra if not e.startswith(".") and not e.endswith(".egg-info")}
    assert not extra, f"unexpected top-level entries: {sorted(extra)}"


def test_readme_names_the_commands_and_ci_runs_make_test():
    readme = (ROOT / "README.md").read_text()
    for cmd in ("make demo", "make test", "make lab", "make bench"):
        assert cmd in readme
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_readme_is_a_front_door_and_every_doc_link_resolves():
    """README.md stays short (issue 28: at most 300 lines; the rest lives in docs/), names docs/architecture.md, and
    every relative link of the README, docs/*.md and the checkpoints README points at a file of the repository."""
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 300 and "docs/architecture.md" in readme
    pages = [ROOT / "README.md", ROOT / "mi_lib" / "checkpoints" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for page in pages:
        for link in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if not re.match(r"https?:|mailto:|#", link):
                assert (page.parent / link.split("#")[0]).exists(), f"{page.relative_to(ROOT)}: broken link {link}"


def test_package_inits_hold_only_their_docstring():
    """No re-exports and no lazy alias tables: every name is imported from the module that defines it, so a moved
    name breaks its callers at once instead of living on under an old path."""
    import ast
    for init in sorted((ROOT / "mi_lib").rglob("__init__.py")):
        body = ast.parse(init.read_text()).body
        assert isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant), init
        rest = [n for n in body[1:] if not (isinstance(n, ast.Assign) and [t.id for t in n.targets] == ["__version__"])]
        assert rest == [], f"{init.relative_to(ROOT)}: holds more than a docstring"


def test_licence_and_attributions_are_present():
    """MIT, as pyproject says, and the shipped data's own licence named beside it."""
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == {"text": "MIT"}
    third = (ROOT / "THIRD_PARTY.md").read_text()
    for shipped in sorted((ROOT / "mi_lib" / "samples").iterdir()):
        if shipped.is_dir():
            assert (shipped / "LICENSE").is_file() and f"mi_lib/samples/{shipped.name}/" in third, shipped.name

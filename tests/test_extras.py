"""Every package an extra of pyproject.toml declares is used: imported by the package, its
tests or benchmarks, run as a tool by CI (.ci/run), or named as the documentation site's theme
or plugin in mkdocs.yml where CI builds the site; torch stays pinned exactly."""

from __future__ import annotations

import re
import tomllib
from importlib.metadata import PackageNotFoundError, packages_distributions
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _imported_modules() -> set[str]:
    pattern = re.compile(r"^\s*(?:from|import)\s+([A-Za-z_][A-Za-z0-9_]*)", re.MULTILINE)
    found: set[str] = set()
    for folder in ("src", "tests", "benchmarks", "examples"):
        for f in (ROOT / folder).rglob("*.py"):
            found.update(pattern.findall(f.read_text(encoding="utf-8")))
    return found


def test_every_declared_extra_is_used():
    extras = _project()["optional-dependencies"]
    modules_of: dict[str, set[str]] = {}
    for module, dists in packages_distributions().items():
        for d in dists:
            modules_of.setdefault(d.lower().replace("_", "-"), set()).add(module)
    imported = _imported_modules()
    ci = (ROOT / ".ci" / "run").read_text()
    # the site's theme and plugins are modules that mkdocs imports by the names mkdocs.yml gives
    site = set(re.findall(r"[A-Za-z_]+", (ROOT / "mkdocs.yml").read_text())) if re.search(
        r"(^|\s)mkdocs build", ci, re.MULTILINE) else set()
    unused = []
    for name, reqs in extras.items():
        for r in map(Requirement, reqs):
            if r.name == "sideslip":
                assert set(r.extras) <= set(extras), f"[{name}] names an unknown extra"
                continue
            key = r.name.lower().replace("_", "-")
            mods = modules_of.get(key)
            if mods is None:
                raise PackageNotFoundError(f"{r.name} (extra {name}) is not installed: "
                                           "pip install -e '.[all]'")
            tool = re.search(rf"(^|\s){re.escape(key)}(\s|$)", ci) is not None or (
                key == "import-linter" and "lint-imports" in ci)
            if not (mods & imported or tool or mods & site):
                unused.append(f"{r.name} (extra {name}; modules {', '.join(sorted(mods))})")
    assert not unused, "declared but never imported nor run by CI: " + "; ".join(unused)


def test_all_installs_every_extra_and_torch_is_pinned():
    project = _project()
    extras = project["optional-dependencies"]
    (everything,) = [Requirement(r) for r in extras["all"]]
    assert set(everything.extras) == set(extras) - {"all"}
    torch = [Requirement(r) for r in project["dependencies"] if r.startswith("torch")]
    assert [str(t.specifier) for t in torch] == ["==2.13.0"]

"""The README and the documentation site stay true: the README is short and links only to
what exists, every page is in the site's navigation, the README's set-up commands are the ones
CI runs, and every ``sideslip`` command line of the README and the site names a command and
options the command line has (click introspection). The pages whose blocks run as written:
tests/test_docs_own_car.py, tests/test_docs_bus_logs.py, tests/test_live.py,
tests/test_io_mapping.py; every other command line: tests/test_docs_commands.py (which fails
on a line no test runs)."""

from __future__ import annotations

import re

import pytest
import yaml
from tests.docs_blocks import ROOT, bash_commands, page_text, snippet_files

from sideslip.cli import main

PAGES = sorted(p.name for p in (ROOT / "docs").glob("*.md"))


def _nav_pages(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [p for item in node for p in _nav_pages(item)]
    return [p for v in node.values() for p in _nav_pages(v)]


def test_readme_is_short_and_its_links_exist():
    text = page_text("README.md")
    assert len(text.splitlines()) <= 200
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert links, "the README links into the site"
    missing = [link for link in links if not link.startswith("http") and not (ROOT / link).exists()]
    assert not missing, missing
    assert {f"docs/{p}" for p in ("install.md", "benchmark.md", "own-car.md", "deployment.md",
                                  "results.md")} <= set(links)


def test_every_page_is_in_the_navigation_and_every_snippet_exists():
    nav = _nav_pages(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"])
    assert sorted(nav) == PAGES
    for page in PAGES:
        for f in snippet_files(page):
            assert f.is_file(), f"{page} includes {f}, which does not exist"


def test_the_readme_set_up_commands_are_the_ones_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text()
    install, tests = bash_commands("README.md", "Set up on a fresh machine")
    assert install == ["python", "-m", "pip", "install", "-e", ".[all]"]
    assert '-e ".[all]"' in ci
    assert tests == ["python", "-m", "pytest", "-q"] and "python -m pytest -q\n" in ci
    assert "mkdocs build --strict" in ci


@pytest.mark.parametrize("page", ["README.md", *PAGES])
def test_every_command_line_names_existing_options(page):
    for argv in bash_commands(page):
        if argv[0] != "sideslip":
            continue
        cmd = main.get_command(None, argv[1])  # type: ignore[arg-type]
        assert cmd is not None, f"{page}: no command {argv[1]!r} in {' '.join(argv)}"
        known = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
        used = {a.split("=")[0] for a in argv[2:] if a.startswith("--")}
        assert used <= known, f"{page}: {' '.join(argv)}: unknown {sorted(used - known)}"

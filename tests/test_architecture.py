"""docs/architecture.md names only what exists: every backticked name in it that is dotted or
a path (``sideslip.io.read``, ``observers/filters/layout.py``, ``evaluation/split.first_labelled``,
``Observer.fit``) resolves, relative to ``sideslip.`` (or the repository for ``tests/``,
``benchmarks/``, ``docs/``, ``examples/``, ``.ci/``), to an importable module or one of its
attributes; and so does every bare name listed in parentheses right after a module
(``commands/distributed.py`` (``Engine``, ``check_cluster``))."""

from __future__ import annotations

import dataclasses
import importlib
import re
from typing import Any

from tests.docs_blocks import ROOT

DOC = ROOT / "docs" / "architecture.md"
#: Folders of the repository (not the package) that the page names files in.
REPO_DIRS = ("tests", "benchmarks", "docs", "examples", ".ci")
_IDENT = r"[A-Za-z_]\w*"
_NAME = re.compile(rf"^\.?{_IDENT}(?:[./]{_IDENT})*(?:\.py|\.md|\.toml)?/?$")
_SPAN = re.compile(r"`([^`\n]+)`")
#: A module span followed by a parenthesised list of names in it.
_LISTED = re.compile(r"`([^`\n]+)`\s*\(([^()]*)\)")


def _prose() -> str:
    """The page without its fenced code blocks (layouts and diagrams, not names)."""
    return re.sub(r"```.*?```", "", DOC.read_text(encoding="utf-8"), flags=re.S)


def _has(obj: Any, name: str) -> Any:
    """``obj.name``, also a field of a dataclass or named tuple without a default; a
    sentinel where there is none."""
    if hasattr(obj, name):
        return getattr(obj, name)
    if isinstance(obj, type):
        fields = ({f.name for f in dataclasses.fields(obj)} if dataclasses.is_dataclass(obj)
                  else set())
        fields |= set(getattr(obj, "_fields", ()))
        for klass in obj.__mro__:
            fields |= set(getattr(klass, "__annotations__", {}))
        if name in fields:
            return object()
    return _MISSING


_MISSING = object()


def resolve(span: str) -> bool:
    """Whether ``span`` (a dotted name or a path, module docstring) names something that
    exists (a bare name: an attribute of ``sideslip``)."""
    span = span.rstrip("/")
    if span.split("/")[0] in REPO_DIRS or span in ("pyproject.toml", "mkdocs.yml"):
        return (ROOT / span).exists()
    dotted = span.replace("/", ".")
    if dotted.endswith(".py"):
        dotted = dotted[:-3]
    parts = dotted.split(".")
    if parts[0] != "sideslip":
        parts = ["sideslip", *parts]
    for cut in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            obj = _has(obj, attr)
            if obj is _MISSING:
                return False
        return True
    return False


#: Endings of data files the page names by example (``summary.json``), not names.
_DATA_FILE = re.compile(r"\.(json|csv|parquet|onnx|sideslip|mf4|mat|yaml|yml|html|png)$")


def _is_name(span: str) -> bool:
    return bool(_NAME.match(span)) and not span.startswith("..") and not _DATA_FILE.search(span)


def names() -> list[tuple[str, ...]]:
    """Per name of the page its readings, any of which must resolve: a dotted name or a
    path alone; a name listed in parentheses after a module path relative to the module or
    alone (bare names only there)."""
    text = _prose()
    out: list[tuple[str, ...]] = []
    for module, listed in _LISTED.findall(text):
        if not (_is_name(module) and ("/" in module or module.endswith(".py"))):
            continue
        base = module.removesuffix(".py")
        out += [(f"{base}.{n}", n) for n in _SPAN.findall(listed) if _is_name(n)]
    alone = _LISTED.sub(lambda m: f"`{m.group(1)}`", text)
    out += [(s,) for s in _SPAN.findall(alone) if _is_name(s) and ("." in s or "/" in s)]
    return out


def test_the_architecture_page_names_only_what_exists() -> None:
    found = names()
    assert len(found) > 100, "the page names the package's modules"
    missing = sorted({r[-1] for r in found if not any(resolve(x) for x in r)})
    assert not missing, f"docs/architecture.md names what does not exist: {missing}"


def test_the_checker_fails_on_a_name_that_is_gone() -> None:
    assert resolve("commands/distributed.Engine") and resolve("observers.filters.layout")
    assert resolve("sideslip.io.read") and resolve("observers/filters/kernels.py")
    assert not resolve("commands/distributed.run_units")
    assert not resolve("observers.filters.no_such_module")
    assert not resolve("benchmarks/no_such_bench.py")


def test_the_page_says_where_a_model_a_network_and_a_backend_plug_in() -> None:
    text = DOC.read_text(encoding="utf-8")
    for heading in ("## Where a new observer plugs in", "## Where a new physics model plugs in",
                    "## Where a new network plugs in", "## Where a new backend plugs in"):
        assert heading in text, heading

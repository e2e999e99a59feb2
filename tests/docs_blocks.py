"""The fenced code blocks of README.md and the documentation site's pages (docs/*.md), as the
tests that run them read them: one home for finding a page's section and its blocks.

A block line ``--8<-- "PATH"`` (a pymdownx.snippets include, as the site renders it) is
replaced by the file it names, relative to the repository root, so a page that shows an
example file shows (and the test runs) exactly that file."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SNIPPET = re.compile(r'^--8<-- "([^"]+)"$')


def page_text(page: str) -> str:
    """The text of ``page``: ``README.md`` or a site page such as ``own-car.md``."""
    return (ROOT / page if page == "README.md" else ROOT / "docs" / page).read_text()


def section(page: str, title: str | None = None) -> str:
    """The section of ``page`` under the heading ``title`` (any level; up to the next heading
    of that level or above), or the whole page."""
    text = page_text(page)
    if title is None:
        return text
    m = re.search(rf"^(#+) {re.escape(title)}\n", text, re.MULTILINE)
    if m is None:
        raise KeyError(f"{page} has no heading {title!r}")
    level = len(m.group(1))
    rest = text[m.end():]
    nxt = re.search(rf"^#{{1,{level}}} ", _outside_fences(rest), re.MULTILINE)
    return text[m.start():m.end() + (nxt.start() if nxt else len(rest))]


def _outside_fences(text: str) -> str:
    """``text`` with the lines inside fenced blocks blanked (same length), so that a comment
    line of a TOML block is not taken for a heading."""
    out, fence = [], False
    for line in text.split("\n"):
        if line.startswith("```"):
            fence = not fence
            out.append(line)
        else:
            out.append(" " * len(line) if fence else line)
    return "\n".join(out)


def blocks(page: str, title: str | None = None) -> list[tuple[str, str]]:
    """(language, text) of every fenced code block of the section, in order, snippets
    resolved."""
    found, lang, lines = [], None, []
    for line in section(page, title).splitlines():
        if line.startswith("```"):
            if lang is None:
                lang, lines = line[3:].strip(), []
            else:
                found.append((lang, "\n".join(lines) + "\n"))
                lang = None
        elif lang is not None:
            m = SNIPPET.match(line.strip())
            lines.extend((ROOT / m.group(1)).read_text().splitlines() if m else [line])
    return found


def snippet_files(page: str) -> list[Path]:
    """The files ``page`` includes as snippets."""
    return [ROOT / m.group(1) for m in
            (SNIPPET.match(ln.strip()) for ln in page_text(page).splitlines()) if m]


def bash_commands(page: str, title: str | None = None) -> list[list[str]]:
    """The command lines of the section's ``bash`` blocks, split as a shell would."""
    import shlex

    return [argv for lang, b in blocks(page, title) if lang == "bash"
            for argv in (shlex.split(ln, comments=True) for ln in b.splitlines()) if argv]

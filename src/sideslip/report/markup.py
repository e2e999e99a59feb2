"""Markdown building blocks of the report and its rendering to one self-contained HTML page.

The report is written once, as CommonMark with GitHub tables (``report.md``); ``report.html``
is that same text rendered by markdown-it-py, with every referenced PNG embedded as a data URI.
Text that comes from data (names of recordings, observers, channels, units, captions) goes
through :func:`escape`, so that no character of it can be read as Markdown or as HTML.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from markdown_it import MarkdownIt
from markdown_it.renderer import RendererHTML
from markdown_it.token import Token
from markdown_it.utils import EnvType, OptionsDict

#: Characters escaped with a backslash in Markdown text: inline syntax (emphasis, code, links,
#: images, autolinks, raw HTML, entities, strikethrough), the table cell separator and the
#: heading marker. CommonMark allows a backslash before any ASCII punctuation.
_SPECIAL = frozenset("\\`*_[]<>|&!#~")

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>
body{{font-family:sans-serif;max-width:90em;margin:2em auto;padding:0 1em;line-height:1.4}}
table{{border-collapse:collapse;margin:1em 0;display:block;overflow-x:auto;max-width:100%}}
td,th{{border:1px solid #bbb;padding:3px 8px}}
td:not(:first-child){{white-space:nowrap}}
p,ul{{max-width:64em}}
th{{background:#f2f2f2}}
img{{max-width:100%;height:auto;display:block;margin:1.5em 0 0.3em}}
p > em:only-child{{color:#444}}
</style>
</head><body>
{body}</body></html>
"""


def escape(text: Any) -> str:
    """``text`` as Markdown inline text that renders to exactly ``str(text)``.

    White space (newlines included) collapses to single spaces: a cell or caption is one line.
    """
    s = " ".join(str(text).split())
    return "".join("\\" + c if c in _SPECIAL else c for c in s)


def table(header: Sequence[str], rows: Sequence[Sequence[str]], *, numeric: bool = True
          ) -> list[str]:
    """A GitHub table from cells that are already Markdown (see :func:`escape`); the first
    column is left-aligned, the others right-aligned if ``numeric`` (else left-aligned).
    Every row must have the header's width."""
    for r in rows:
        if len(r) != len(header):
            raise ValueError(f"table row {list(r)} has {len(r)} cells, its header {len(header)}: "
                             f"{list(header)}")
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join([":---"] + [("---:" if numeric else ":---")] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return [*lines, ""]


def figure(file_name: str, caption: str) -> list[str]:
    """An image (alt text: the caption) followed by its caption in italics."""
    return [f"![{escape(caption)}](<{file_name}>)", "", f"*{escape(caption)}*", ""]


def _image_rule(self: RendererHTML, tokens: Sequence[Token], idx: int, options: OptionsDict,
                env: EnvType) -> str:
    """Images referenced by file name are embedded from ``env["images"]`` as data URIs."""
    tok = tokens[idx]
    src = unquote(str(tok.attrGet("src") or ""))
    alt = html.escape(self.renderInlineAsText(tok.children or [], options, env))
    path = env.get("images", {}).get(src)
    if path is None:
        return f'<img src="{html.escape(src)}" alt="{alt}">'
    b64 = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{b64}" alt="{alt}">'


def to_html(md_text: str, images: Mapping[str, Path], title: str) -> str:
    """``md_text`` rendered to a self-contained HTML page (``images``: file name -> PNG path).

    Raw HTML in the Markdown is not passed through (it is shown as text).
    """
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    md.add_render_rule("image", _image_rule)
    body = md.render(md_text, {"images": dict(images)})
    return PAGE.format(title=html.escape(title), body=body)

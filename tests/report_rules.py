"""The rules a benchmark report keeps (issue 27 item 7), checked on any report folder: one home
for the checks that tests/test_report_html.py (synthetic reports), tests/test_report_real.py
(reports of the real logs) and benchmarks/check_reports.py (the full paper, race-log and ME227
reports) apply.

:func:`check_report` reads ``report.html`` and ``results.json`` of a folder and returns every
rule it breaks (empty: none):

* every PNG of the folder embedded once, its caption its alt text, naming its figure;
* every table rectangular; no value written with a hyphen as its minus sign, no seed range
  written with a dash (ranges are ``[min, max]``, minus U+2212);
* every observer of ``results.json`` under "Observer settings" with a table; the kinematic
  observer with its formula, channel and l_f/l_r; the hybrid TCN with its architecture;
* no table row of a road surface or |ay| bin with n = 0, and a sentence naming those left out;
* each of the paper's Figs. 3-9 either drawn (a caption "Fig. k") or named in a note;
* in headless Chromium (where one is given): every image decodes to its PNG's size, every
  rendered table rectangular, and no value cell wraps onto a second line.

The legends' rule (no legend box overlaps any axes: lines are clipped to their axes, so a
legend outside every axes covers no plotted point) needs the figures as matplotlib objects:
:func:`legend_overlaps` checks one, :func:`checking_save` wraps ``report.figures._save`` with it.
"""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import struct
import subprocess
from collections.abc import Callable
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

#: The paper's result figures (Figs. 1, 2 and 5 are drawings).
PAPER_FIGURES = (3, 4, 5, 6, 7, 8, 9)
#: Start of the caption of each figure file.
CAPTION_START = {"fig3_": "Fig. 3", "fig4_": "Fig. 4", "fig6_": "Fig. 6", "fig7_": "Fig. 7",
                 "fig8_": "Fig. 8", "fig9_": "Fig. 9", "mae_per_ay_bin": "MAE per",
                 "reliability": "Reliability"}
#: Rows the settings table of each observer must hold (first cell starts with one of these).
SETTINGS_ROWS = {
    "hybrid-tcn": ("conv kernel size", "conv dilations", "conv channels", "training window",
                   "receptive field", "mirror-symmetric"),
}
LEFT_OUT = "Left out, no scored test sample (n = 0)"


class Page(HTMLParser):
    """report.html as images (with the caption that follows each), tables and text."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str]] = []
        self.tables: list[list[list[str]]] = []
        self.headings: list[str] = []
        #: Text outside <script>/<style>/<title>.
        self.text: list[str] = []
        #: (kind, content) in document order: ("h2", title), ("table", index), ("p", text).
        self.order: list[tuple[str, str]] = []
        self._stack: list[str] = []
        self._cell: list[str] | None = None
        self._buf: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self._stack.append(tag)
        if tag == "img":
            self.images.append({"alt": a.get("alt") or "", "src": a.get("src") or "",
                                "caption": ""})
            self._stack.pop()
        elif tag == "table":
            self.tables.append([])
            self.order.append(("table", str(len(self.tables) - 1)))
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag in ("p", "h1", "h2", "h3", "li", "em"):
            self._buf = []

    def handle_endtag(self, tag: str) -> None:
        if self._stack and self._stack[-1] == tag:
            self._stack.pop()
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "em" and self.images and not self.images[-1]["caption"]:
            self.images[-1]["caption"] = "".join(self._buf).strip()
        elif tag in ("h2", "h3"):
            self.headings.append("".join(self._buf).strip())
            self.order.append((tag, self.headings[-1]))
        elif tag == "p":
            self.order.append(("p", "".join(self._buf).strip()))

    def handle_data(self, data: str) -> None:
        if any(t in ("script", "style", "title") for t in self._stack):
            return
        self.text.append(data)
        self._buf.append(data)
        if self._cell is not None:
            self._cell.append(data)


def read_page(out: Path) -> Page:
    p = Page()
    p.feed((out / "report.html").read_text(encoding="utf-8"))
    return p


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def _settings_table(page: Page, heading: str) -> list[list[str]] | None:
    """The table under the settings heading ``heading`` (before the next heading)."""
    try:
        i = page.order.index(("h3", heading))
    except ValueError:
        return None
    for kind, content in page.order[i + 1:]:
        if kind in ("h2", "h3"):
            return None
        if kind == "table":
            return page.tables[int(content)]
    return None


def _label(js: dict[str, Any], name: str) -> str:
    return str(js.get("labels", {}).get(name, name))


def check_report(out: Path, browser: str | None = None) -> list[str]:
    """Every rule of the module docstring that the report in folder ``out`` breaks."""
    out = Path(out).resolve()
    page = read_page(out)
    js = json.loads((out / "results.json").read_text())
    text = "".join(page.text)
    broken: list[str] = []
    # figures: embedded once, captioned, named
    pngs = sorted(out.glob("*.png"))
    embedded = [base64.b64decode(i["src"].split(",", 1)[1]) for i in page.images
                if i["src"].startswith("data:image/png;base64,")]
    if len(embedded) != len(page.images):
        broken.append("an image is not embedded")
    for png in pngs:
        if png.name.startswith("report-"):
            continue  # a screenshot written next to the report
        data = png.read_bytes()
        hits = [i for i, e in zip(page.images, embedded, strict=False) if e == data]
        if len(hits) != 1:
            broken.append(f"{png.name} embedded {len(hits)} times")
            continue
        start = next((v for k, v in CAPTION_START.items() if png.name.startswith(k)), None)
        if start is None or not hits[0]["alt"].startswith(start):
            broken.append(f"{png.name}: alt text {hits[0]['alt'][:40]!r} names no figure")
        if hits[0]["caption"] != hits[0]["alt"]:
            broken.append(f"{png.name}: caption is not its alt text")
    # tables: rectangular, minus signs and ranges
    for t in page.tables:
        if not t or not t[0]:
            broken.append("an empty table")
            continue
        broken += [f"row {row[:2]} has {len(row)} cells, header {len(t[0])}"
                   for row in t[1:] if len(row) != len(t[0])]
    cells = [c for t in page.tables for r in t[1:] for c in r[1:]]
    broken += [f"a hyphen as minus: {c!r}" for c in cells if re.search(r"(^|[\s\[(])-\d", c)]
    broken += [f"a range with a dash: {c!r}" for c in cells
               if re.search(r"\d–[−\d]", c) and "[" in c]
    # settings of every observer
    for name in js.get("observer_info", {}):
        heading = _label(js, name) if ("h3", _label(js, name)) in page.order else name
        t = _settings_table(page, heading)
        if t is None:
            broken.append(f"observer {name}: no settings table under its heading")
            continue
        firsts = [r[0] for r in t[1:]]
        for row in SETTINGS_ROWS.get(name, ()):
            if not any(f.startswith(row) for f in firsts):
                broken.append(f"observer {name}: settings lack {row!r}")
        if name == "kinematic":
            for need in ("atan(", "steer_angle_rad"):
                if need not in text:
                    broken.append(f"kinematic settings: {need!r} not in the report")
            if not any("l_f" in f for f in firsts) or not any("l_r" in f for f in firsts):
                broken.append("kinematic settings: no l_f / l_r rows")
    # rows with n = 0 left out, with a sentence
    empty = [(n, s) for n, surf in js.get("per_mu", {}).items() for s, v in surf.items()
             if not v.get("n")]
    empty += [(n, "bin") for n, bins in js.get("bins", {}).items() for b in bins
              if not b.get("n")]
    for t in page.tables:
        if t and t[0] and t[0][-1] == "n":
            broken += [f"a row with n = 0: {r[:2]}" for r in t[1:] if r[-1] == "0"]
    if empty and LEFT_OUT not in text:
        broken.append(f"results with n = 0 ({empty[:3]}) but no sentence '{LEFT_OUT}'")
    # the paper's figures: drawn or named in a note
    captions = " ".join(i["caption"] for i in page.images)
    for k in PAPER_FIGURES:
        drawn = f"Fig. {k}" in captions
        noted = re.search(rf"Figs?\. (?:[\d, ]+and )?[\d, ]*\b{k}\b[^.]*", text) is not None
        if not drawn and not noted:
            broken.append(f"the paper's Fig. {k}: neither drawn nor named in a note")
    if browser is not None:
        broken += _in_chromium(out, browser, pngs)
    return broken


# ------------------------------------------------------------------------ browser
PROBE = """<script>
window.addEventListener("load", () => {
  const imgs = Array.from(document.images, i => [i.alt, i.naturalWidth, i.naturalHeight]);
  const tables = Array.from(document.querySelectorAll("table"),
                            t => Array.from(t.rows, r => r.cells.length));
  // the lines each value cell (every column but the first) takes: 1 unless it wraps
  const wrapped = [];
  for (const td of document.querySelectorAll("td:not(:first-child)")) {
    const range = document.createRange();
    range.selectNodeContents(td);
    const tops = new Set(Array.from(range.getClientRects(), r => Math.round(r.top)));
    if (tops.size > 1) wrapped.push(td.textContent);
  }
  const pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify({imgs, tables, wrapped});
  document.body.appendChild(pre);
});
</script>"""


def chromium() -> str | None:
    """The path of a Chromium on this machine, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if (path := shutil.which(name)) is not None:
            return path
    return None


def headless(browser: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([browser, "--headless", "--disable-gpu", "--no-sandbox",
                           "--hide-scrollbars", *args], capture_output=True, text=True,
                          timeout=120, check=False)


def _in_chromium(out: Path, browser: str, pngs: list[Path]) -> list[str]:
    probe = out.parent / f".{out.name}-probe.html"
    probe.write_text((out / "report.html").read_text(encoding="utf-8")
                     .replace("</body>", PROBE + "</body>"), encoding="utf-8")
    try:
        run = headless(browser, "--virtual-time-budget=20000", "--window-size=1280,4000",
                       "--dump-dom", probe.as_uri())
    finally:
        probe.unlink()
    m = re.search(r'<pre id="probe">(.*?)</pre>', run.stdout, re.S)
    if not m:
        return [f"no probe output from Chromium: {run.stderr[-2000:]}"]
    seen = json.loads(html.unescape(m.group(1)))
    broken = []
    sizes = sorted((w, h) for _, w, h in seen["imgs"])
    if not all(w > 0 and h > 0 for w, h in sizes):
        broken.append(f"an image does not decode: {seen['imgs']}")
    want = sorted(png_size(p.read_bytes()) for p in pngs if not p.name.startswith("report-"))
    if sizes != want:
        broken.append(f"rendered image sizes {sizes} are not the PNGs' {want}")
    if not seen["tables"] or not all(len(set(t)) == 1 for t in seen["tables"]):
        broken.append(f"a rendered table is not rectangular: {seen['tables']}")
    broken += [f"a value wraps inside its cell: {c!r}" for c in seen["wrapped"]]
    return broken


# ------------------------------------------------------------------------ legends
def legend_overlaps(fig: Any) -> list[tuple[Any, Any]]:
    """(legend box, axes box) of every legend of ``fig`` that overlaps one of its axes."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    legends = [*fig.legends, *(a.get_legend() for a in fig.axes if a.get_legend())]
    return [(leg.get_window_extent(r), ax.get_window_extent(r)) for leg in legends
            for ax in fig.axes if leg.get_window_extent(r).overlaps(ax.get_window_extent(r))]


def n_legends(fig: Any) -> int:
    return len(fig.legends) + sum(1 for a in fig.axes if a.get_legend())


def checking_save(save: Callable[[Any, Any], Any], seen: list[str],
                  overlaps: list[tuple[str, Any, Any]]) -> Callable[[Any, Any], Any]:
    """``figures._save`` that first records each figure's legends in ``seen`` and every legend
    overlapping an axes in ``overlaps``."""
    def checked(fig: Any, path: Any) -> Any:
        seen.extend([Path(path).name] * n_legends(fig))
        overlaps.extend((Path(path).name, a, b) for a, b in legend_overlaps(fig))
        return save(fig, path)
    return checked

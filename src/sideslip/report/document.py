"""The benchmark report: ``report.md``, a self-contained ``report.html``, ``results.json``."""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

from ..evaluation.benchmark import BenchmarkResult
from ..observers import observer_label
from .figures import all_figures

#: The paper's Tables II-IV, MAE in mrad.
PAPER = {
    "overall": {"ekf-dbm": 4.27, "hybrid-gru": 3.25, "hybrid-mlp": 2.37},
    "normal": {"ekf-dbm": 3.98, "hybrid-gru": 2.35, "hybrid-mlp": 1.76},
    "dynamic": {"ekf-dbm": 9.79, "hybrid-gru": 7.48, "hybrid-mlp": 4.42},
}
TABLES = {
    "overall": "Table II — whole test set",
    "normal": "Table III — normal maneuver",
    "dynamic": "Table IV — dynamic maneuver",
}
FIG_CAPTIONS = {
    "fig3": "Fig. 3 — samples on the friction circle (log colour scale).",
    "fig4": "Fig. 4 — distribution of the reference side-slip angle.",
    "fig6": "Fig. 6 — the largest β rise of the normal maneuver, every observer and the "
            "reference.",
    "fig7": "Fig. 7 — each observer's absolute error along the dynamic maneuver, with |ay|.",
    "fig8": "Fig. 8 — the highest-|ay| moment of the dynamic maneuver.",
    "fig9": "Fig. 9 — kinematic side-slip, hybrid MLP and reference.",
    "bins": "MAE per 0.1 g |ay| bin (not in the paper).",
}


def _f(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.{nd}f}"


def markdown(res: BenchmarkResult, js: dict[str, Any], figs: dict[str, Path]) -> str:
    names = list(js["observers"])
    lines: list[str] = []
    d = js["data"]
    lines += [
        "# sideslip benchmark report", "",
        f"Data: {d.get('source', '?')} — {d['n_recordings']} recordings, {d['n_samples']} "
        f"samples ({d['duration_h']:.2f} h) at {', '.join(f'{r:g}' for r in d['rate_hz'])} Hz; "
        f"vehicle `{d['vehicle']}`; preset `{res.config.preset}`.  ",
        f"Run {d['date']} on {d['machine']}.", "",
        "Split: contiguous blocks of "
        f"{d['split']['block_s']:g} s, {d['split']['test_fraction'] * 100:.0f} % test, "
        f"stratified by |ay| > 0.5 g, guard {d['split']['guard_s']:g} s; "
        f"{d['split']['counts']['train']} train / {d['split']['counts']['validation']} "
        f"validation / {d['split']['counts']['test']} test samples. Samples below "
        f"{d['min_speed_mps']:g} m/s are not scored ({js['counts'].get('n_low_speed_excluded', 0)}"
        " test samples).", "",
    ]
    nf = js["noise_floor"]
    for scen, title in TABLES.items():
        m = js["maneuvers"].get(scen) if scen != "overall" else None
        lines.append(f"## {title}")
        if scen != "overall":
            if m is None:
                lines.append(f"\nNo {scen} test segment in this data set.\n")
            else:
                lines.append(f"\nSegment `{m['recording']}` t = {m['t0_s']:.1f}–{m['t1_s']:.1f} "
                             f"s, max |ay| = {m['max_ay_g']:.2f} g (the scored test block "
                             f"closest to the paper's {0.35 if scen == 'normal' else 0.85} g).\n")
        lines.append("| MAE (mrad) | " + " | ".join(observer_label(n) for n in names)
                     + " | reference noise floor |")
        lines.append("|---|" + "---|" * (len(names) + 1))
        lines.append("| this run | " + " | ".join(
            _f(js["observers"][n][scen]["mae_mrad"]) for n in names)
            + f" | {_f(nf.get('mae_floor_mrad'))} |")
        lines.append("| paper | " + " | ".join(_f(PAPER[scen].get(n)) for n in names) + " | — |")
        if scen != "overall":
            lines.append(f"| all {scen} test blocks | " + " | ".join(
                _f(js["observers"][n][f"{scen}_all"]["mae_mrad"]) for n in names) + " | — |")
        lines.append("")
    lines += ["## RMSE and max error, whole test set", "",
              "| observer | MAE (mrad) | RMSE (mrad) | max (mrad) | n |", "|---|---|---|---|---|"]
    for n in names:
        o = js["observers"][n]["overall"]
        lines.append(f"| {observer_label(n)} | {_f(o['mae_mrad'])} | {_f(o['rmse_mrad'])} | "
                     f"{_f(o['max_mrad'], 1)} | {o['n']} |")
    lines += ["", "## MAE per |ay| bin (mrad)", ""]
    bins = js["bins"][names[0]]
    lines.append("| |ay| (g) | " + " | ".join(observer_label(n) for n in names) + " | n |")
    lines.append("|---|" + "---|" * (len(names) + 1))
    for i, b in enumerate(bins):
        row = [f"{b['ay_lo_g']:.1f}–{b['ay_hi_g']:.1f}"]
        for n in names:
            bb = js["bins"][n][i] if i < len(js["bins"][n]) else {}
            row.append(_f(bb.get("mae_mrad")))
        lines.append("| " + " | ".join(row) + f" | {b['n']} |")
    lines += ["", "## MAE per road surface (mrad)", ""]
    surfaces = sorted({k for v in js["per_mu"].values() for k in v})
    lines.append("| surface | " + " | ".join(observer_label(n) for n in names) + " | n |")
    lines.append("|---|" + "---|" * (len(names) + 1))
    for s in surfaces:
        nrow = js["per_mu"][names[0]].get(s, {}).get("n", 0)
        lines.append(f"| {s} | " + " | ".join(_f(js["per_mu"][n].get(s, {}).get("mae_mrad"))
                                             for n in names) + f" | {nrow} |")
    lines += ["", "## Timings", "", "| observer | fit (s) | estimate (s) | samples/s |",
              "|---|---|---|---|"]
    for n in names:
        t = js["timings"][n]
        lines.append(f"| {observer_label(n)} | {t['fit_s']:.1f} | {t['estimate_s']:.2f} | "
                     f"{t['estimate_samples_per_s']:.3g} |")
    lines += ["", f"Reference noise floor: σ ≈ {_f(nf.get('sigma_mrad'))} mrad, MAE floor ≈ "
              f"{_f(nf.get('mae_floor_mrad'))} mrad ({nf.get('method')}).", ""]
    lines += ["## Figures", ""]
    for k, p in figs.items():
        lines += [f"![{FIG_CAPTIONS.get(k, k)}]({p.name})", "", f"*{FIG_CAPTIONS.get(k, k)}*", ""]
    info = {k: v for k, v in js["observer_info"].items() if v}
    if info:
        lines += ["## Observer settings", "", "```json", json.dumps(info, indent=1, default=float),
                  "```", ""]
    return "\n".join(lines)


def _html(md_text: str, figs: dict[str, Path]) -> str:
    """A minimal Markdown-to-HTML rendering with the PNGs embedded (self-contained)."""
    out = ["<!doctype html><html><head><meta charset='utf-8'><title>sideslip benchmark</title>"
           "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em}"
           "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
           "padding:3px 8px;text-align:right}td:first-child{text-align:left}"
           "img{max-width:100%}pre{background:#f4f4f4;padding:1em;overflow:auto}</style>"
           "</head><body>"]
    by_name = {p.name: p for p in figs.values()}
    in_table = in_code = False
    for line in md_text.splitlines():
        if line.startswith("```"):
            out.append("</pre>" if in_code else "<pre>")
            in_code = not in_code
            continue
        if in_code:
            out.append(html.escape(line))
            continue
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= {"-"} for c in cells):
                continue
            if not in_table:
                out.append("<table>")
                in_table = True
                out.append("<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells) + "</tr>")
            else:
                out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if in_table:
            out.append("</table>")
            in_table = False
        if line.startswith("!["):
            name = line[line.index("(") + 1:line.rindex(")")]
            p = by_name.get(name)
            if p is not None:
                b64 = base64.b64encode(p.read_bytes()).decode()
                out.append(f"<img alt='{html.escape(name)}' src='data:image/png;base64,{b64}'>")
        elif line.startswith("## "):
            out.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            out.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("*") and line.endswith("*"):
            out.append(f"<p><em>{html.escape(line.strip('*'))}</em></p>")
        elif line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    if in_table:
        out.append("</table>")
    out.append("</body></html>")
    return "\n".join(out)


def write_report(res: BenchmarkResult, out_dir: str | Path) -> dict[str, Path]:
    """Write results.json, the figures, report.md and report.html into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js = res.to_json()
    (out / "results.json").write_text(json.dumps(js, indent=2, default=float))
    figs = all_figures(res, out)
    md = markdown(res, js, figs)
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(_html(md, figs))
    return {"results": out / "results.json", "markdown": out / "report.md",
            "html": out / "report.html", **figs}

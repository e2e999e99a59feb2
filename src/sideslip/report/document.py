"""The benchmark report: ``report.md``, a self-contained ``report.html``, ``results.json``.

``report.md`` is CommonMark with GitHub tables, built from ``results.json`` and the figures;
``report.html`` is the same text rendered by markdown-it-py (:mod:`.markup`), so both show
the same tables and figures. Results in, files out: nothing is estimated or scored here.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..evaluation.benchmark import BenchmarkResult
from ..signals.recording import Recording
from ..units import G_MPS2
from ..vehicle.presets import PRESETS
from .figures import all_figures
from .markup import escape, figure, table, to_html
from .settings import observer_settings

TITLE = "sideslip benchmark report"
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
#: The paper's target max |ay| of its normal and dynamic maneuvers, g.
TARGET_G = {"normal": 0.35, "dynamic": 0.85}
FIG_CAPTIONS = {
    "fig3": "Fig. 3 — samples on the friction circle (log colour scale).",
    "fig4": "Fig. 4 — distribution of the reference side-slip angle.",
    "fig6": "Fig. 6 — the largest β rise of the normal maneuver, every observer and the "
            "reference.",
    "fig7": "Fig. 7 — each observer's absolute error along the dynamic maneuver, with |ay|.",
    "fig8": "Fig. 8 — the highest-|ay| moment of the dynamic maneuver.",
    "fig9": "Fig. 9 — kinematic side-slip, hybrid MLP and reference.",
    "bins": "MAE per 0.1 g |ay| bin (not in the paper; learned observers: median over "
            "seeds).",
    "reliability": "Reliability of the stated σ: for each nominal probability p, the share of "
                   "test errors inside the central Gaussian interval ±z_p·σ (median over "
                   "seeds, band: their range); a calibrated σ lies on the dotted diagonal.",
}
#: Target coverage bands of a calibrated σ at ±1σ and ±2σ.
COVERAGE_BANDS = {"coverage_1sigma": (0.63, 0.73), "coverage_2sigma": (0.90, 0.98)}
#: Marks a coverage outside its band.
MISS = "†"
#: The paper's figures this report does not reproduce, and why.
NOT_REPRODUCED = (
    "Not reproduced: the paper's Figs. 1 and 2 (a photograph of its test vehicle and a top view "
    "of the vehicle's sensors) and Fig. 5 (diagrams of the kinematic bicycle model and of the "
    "proposed network): they are drawings, not results of data. The kinematic model is eq. 1; "
    "each observer's architecture is listed under Observer settings.")
#: Why a figure is absent: the maneuver it draws.
FIG_NEEDS = {"fig6": "normal", "fig7": "dynamic", "fig8": "dynamic", "fig9": "dynamic or normal"}


#: The minus sign of negative numbers (U+2212, not the hyphen: "−4.24", "[−4.24, −3.87]").
MINUS = "\u2212"


def _f(x: Any, nd: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.{nd}f}".replace("-", MINUS)


def _c(s: Mapping[str, Any], key: str, nd: int = 2) -> str:
    """A score as a Markdown cell: the value (the median over seeds) and, where ``s`` has a
    range over seeds, ``[min, max]``."""
    lo_hi = (s.get("range") or {}).get(key)
    v = _f(s.get(key), nd)
    return escape(v if not lo_hi else f"{v} [{_f(lo_hi[0], nd)}, {_f(lo_hi[1], nd)}]")


def _c_se(s: Mapping[str, Any], key: str) -> str:
    """A coverage cell: :func:`_c` and, where the score has it, ``± SE`` from the
    block-to-block spread (``<key>_se``)."""
    se = s.get(f"{key}_se")
    cell = _c(s, key)
    return cell if se is None else f"{cell} ± {_f(se)}"


def _coverage(s: Mapping[str, Any]) -> str:
    """``cov1σ / cov2σ`` of a score, each marked :data:`MISS` outside its band."""
    if s.get("coverage_1sigma") is None:
        return "—"
    parts = []
    for key, (lo, hi) in COVERAGE_BANDS.items():
        v = s[key]
        parts.append(f"{v:.2f}" + ("" if lo <= v <= hi else MISS))
    return escape(" / ".join(parts))


def _counted(counts: Mapping[str, int], limit: int = 8) -> str:
    items = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    s = ", ".join(f"{k} ({v})" for k, v in items[:limit])
    return s + (f" and {len(items) - limit} more" if len(items) > limit else "")


def dataset_summary(recordings: Sequence[Recording]) -> dict[str, Any]:
    """What the report says about the recordings: names, scenarios, speed sources, reader
    notes (each counted over recordings)."""
    def count(values: Sequence[str]) -> dict[str, int]:
        return dict(Counter(v for v in values if v))

    return {
        "recordings": [r.meta.name for r in recordings],
        "scenarios": count([r.meta.scenario for r in recordings]),
        "speed_source": count([r.meta.speed_source for r in recordings]),
        "notes": count([n for r in recordings for n in r.meta.notes]),
    }


def _data_section(js: dict[str, Any], preset: str, ds: Mapping[str, Any] | None) -> list[str]:
    d = js["data"]
    sp = d["split"]
    veh = str(d.get("vehicle", "?"))
    vsrc = d.get("vehicle_source") or (PRESETS[veh].source if veh in PRESETS else None)
    names = list((ds or {}).get("recordings", ()))
    rec = f"{d['n_recordings']} recording" + ("" if d["n_recordings"] == 1 else "s")
    if names:
        rec += ": " + ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6
                                              else "")
    items = [
        f"Source: {d.get('source', '?')}",
        f"{rec}; {d['n_samples']} samples ({d['duration_h'] * 60:.1f} min) at "
        f"{', '.join(f'{r:g}' for r in d['rate_hz'])} Hz",
    ]
    if ds and ds.get("scenarios"):
        items.append("Scenarios (number of recordings): " + _counted(ds["scenarios"]))
    if "max_ay_g" in d:
        items.append(f"Lateral acceleration: max |ay| {d['max_ay_g']:.2f} g; "
                     f"{d.get('share_ay_below_0.3g', float('nan')) * 100:.0f} % of the samples "
                     "below 0.3 g")
    if ds and ds.get("speed_source"):
        items.append("Speed input taken from: " + _counted(ds["speed_source"]))
    items.append(f"Vehicle: {veh} — " + (str(vsrc) if vsrc else "source of its parameters not "
                                         "recorded"))
    lines = ["## Data", ""] + [f"- {escape(s)}" for s in items] + [""]
    if ds and ds.get("notes"):
        lines += ["What the readers did (number of recordings):", ""]
        lines += [f"- {escape(n)} ({c})" for n, c in sorted(ds["notes"].items())[:10]] + [""]
    blocks = sp.get("blocks", {}).get("test", {})
    limit_g = sp.get("stratify_ay_mps2", 0.5 * G_MPS2) / G_MPS2
    split_text = (
        f"Trained on {d['trained_on']}; scored: all {sp['counts']['test']} samples of the data "
        f"above, in blocks of {sp['block_s']:g} s" if d.get("trained_on") else
        f"Split: contiguous blocks of {sp['block_s']:g} s, {sp['test_fraction'] * 100:.0f} % "
        f"test, stratified by max |ay| above {limit_g:.1f} g, guard {sp['guard_s']:g} s; "
        f"{sp['counts']['train']} train / {sp['counts']['validation']} validation / "
        f"{sp['counts']['test']} test samples")
    lines += [escape(
        split_text
        + (f" (test blocks: {blocks.get('low', 0)} normal, {blocks.get('high', 0)} dynamic)"
           if blocks else "")
        + f". Samples below {d['min_speed_mps']:g} m/s are not scored "
        f"({js['counts'].get('n_low_speed_excluded', 0)} test samples). Preset {preset}."), ""]
    return lines


def _no_maneuver(scen: str, js: dict[str, Any]) -> str:
    d = js["data"]
    sp = d["split"]
    limit = sp.get("stratify_ay_mps2", 0.5 * G_MPS2) / G_MPS2
    blocks = sp.get("blocks", {}).get("test", {})
    n_blocks = blocks.get("low", 0) + blocks.get("high", 0)
    side = "below" if scen == "normal" else "above"
    if blocks and blocks.get("low" if scen == "normal" else "high", 0) == 0:
        why = (f"none of the {n_blocks} test blocks of {sp['block_s']:g} s has its max |ay| "
               f"{side} {limit:.1f} g (this data set's max |ay| is {d.get('max_ay_g', 0):.2f} g)")
    else:
        why = f"no test block with max |ay| {side} {limit:.1f} g has scored samples"
    return f"No {scen} maneuver in this data set: {why}."


def _scenario_tables(js: dict[str, Any], names: Sequence[str], labels: Mapping[str, str]
                     ) -> list[str]:
    nf = js["noise_floor"]
    obs = js["observers"]
    header = ["MAE (mrad)", *(escape(labels[n]) for n in names), "reference noise floor"]
    lines: list[str] = []
    for scen, title in TABLES.items():
        lines += [f"## {escape(title)}", ""]
        m = js["maneuvers"].get(scen) if scen != "overall" else None
        rows = []
        if scen == "overall" or m is not None:
            rows.append(["this run", *(_c(obs[n][scen], "mae_mrad") for n in names),
                         _f(nf.get("mae_floor_mrad"))])
            rows.append(["paper", *(_f(PAPER[scen].get(n)) for n in names), "—"])
        if m is not None:
            lines += [escape(f"Segment {m['recording']}, t = {m['t0_s']:.1f}–{m['t1_s']:.1f} s, "
                             f"max |ay| = {m['max_ay_g']:.2f} g: the scored test block closest "
                             f"to the paper's {TARGET_G[scen]} g."), ""]
        elif scen != "overall":
            lines += [escape(_no_maneuver(scen, js)), ""]
        if scen != "overall" and any(obs[n][f"{scen}_all"]["n"] for n in names):
            rows.append([f"all {scen} test blocks",
                         *(_c(obs[n][f"{scen}_all"], "mae_mrad") for n in names), "—"])
        if rows:
            lines += table(header, rows)
    return lines


def _seeds_text(js: dict[str, Any], names: Sequence[str], labels: Mapping[str, str]
                ) -> list[str]:
    n = js.get("seeds", {}).get("n_seeds", 1)
    learned = [labels[k] for k in names if not js["observers"][k].get("deterministic", True)]
    if n < 2 or not learned:
        return []
    return [escape(f"Learned observers ({', '.join(learned)}) were each trained with the seeds "
                   f"0–{n - 1}, fixed before training, and scored on the same test samples; "
                   "each of their numbers is the median over the seeds, with the range "
                   "[min, max]. Nothing was selected per seed on the test split. Physics "
                   "observers are deterministic and ran once."), ""]


def _error_tables(js: dict[str, Any], names: Sequence[str], labels: Mapping[str, str]
                  ) -> list[str]:
    obs, lab = js["observers"], [escape(labels[n]) for n in names]
    nf = js["noise_floor"]
    lines = ["## Tail errors and stated σ, whole test set", ""]
    lines += [escape("P95: 95th percentile of |e|. Coverage: share of the errors inside ±1σ "
                     "and ±2σ of the observer's stated σ (a calibrated Gaussian σ: 0.683 and "
                     "0.954), ± its standard error from the block-to-block spread of the test "
                     "blocks (errors within a block are correlated; with few blocks a coverage "
                     "is known to a few points only). NLL: mean Gaussian negative "
                     "log-likelihood of e given σ, in "
                     "nats, e and σ in rad (lower is better). — : the observer states no σ."),
              ""]

    def floor(n: str) -> str:
        w = obs[n].get("within_noise_floor")
        return "—" if w is None else ("yes" if w else "no")

    lines += table(["observer", "MAE (mrad)", "RMSE (mrad)", "P95 (mrad)", "max (mrad)", "n",
                    "cov 1σ", "cov 2σ", "NLL", escape("MAE ≤ noise floor")],
                   [[escape(labels[n]), *(_c(obs[n]["overall"], k) for k in
                                          ("mae_mrad", "rmse_mrad", "p95_mrad")),
                     _c(obs[n]["overall"], "max_mrad", 1), str(obs[n]["overall"]["n"]),
                     *(_c_se(obs[n]["overall"], k) for k in
                       ("coverage_1sigma", "coverage_2sigma")),
                     _c(obs[n]["overall"], "nll"), floor(n)]
                    for n in names])
    lines += [escape(f"Reference noise floor: σ ≈ {_f(nf.get('sigma_mrad'))} mrad, MAE floor ≈ "
                     f"{_f(nf.get('mae_floor_mrad'))} mrad ({nf.get('method')}); from "
                     "sample-to-sample differences σ ≈ "
                     f"{_f(nf.get('sigma_difference_mrad'))} mrad (an upper bound)."), ""]
    within = [labels[n] for n in names if obs[n].get("within_noise_floor")]
    if within:
        lines += [escape(f"Within the noise floor (overall MAE ≤ the MAE a perfect observer "
                         f"would be charged against this reference): {', '.join(within)}; "
                         "their differences are not resolved by this reference."), ""]
    lines += [f"## {escape('MAE per |ay| bin (mrad)')}", ""]
    lines += _median_note(js)
    bins = js["bins"]
    ref = bins.get(names[0], [])
    rows = []
    for i, b in enumerate(ref):
        if b["n"] == 0:
            continue
        rows.append([_bin_label(b),
                     *(_f(bins[n][i]["mae_mrad"] if i < len(bins.get(n, [])) else None)
                       for n in names), str(b["n"])])
    lines += table([escape("|ay| (g)"), *lab, "n"], rows)
    lines += _left_out("|ay| bins", [_bin_label(b) + " g" for b in ref if b["n"] == 0])
    lines += _bin_coverage(js, names, labels)
    lines += ["## MAE per road surface (mrad)", ""]
    lines += _median_note(js)
    per_mu = js["per_mu"]
    surfaces = sorted({k for v in per_mu.values() for k in v})
    if set(surfaces) <= {"unknown"}:
        lines += ["The road surface of these recordings is not known (no friction coefficient "
                  "recorded), so the errors cannot be split by surface.", ""]
    else:
        def n_of(s: str) -> int:
            return int(per_mu[names[0]].get(s, {}).get("n", 0))

        lines += table(["surface", *lab, "n"],
                       [[escape(s), *(_f(per_mu[n].get(s, {}).get("mae_mrad")) for n in names),
                         str(n_of(s))] for s in surfaces if n_of(s) > 0])
        lines += _left_out("road surfaces", [s for s in surfaces if n_of(s) == 0])
    lines += ["## Timings", ""]
    tm = js["timings"]
    lines += table(["observer", "fit (s, all seeds)", "estimate (s, all seeds)", "samples/s"],
                   [[escape(labels[n]), f"{tm[n]['fit_s']:.1f}", f"{tm[n]['estimate_s']:.2f}",
                     f"{tm[n]['estimate_samples_per_s']:.3g}"] for n in names])
    return lines


def _bin_label(b: Mapping[str, Any]) -> str:
    return f"{b['ay_lo_g']:.1f}–{b['ay_hi_g']:.1f}"


def _left_out(what: str, empty: Sequence[str]) -> list[str]:
    """The sentence that names the rows left out of a table because no test sample falls in
    them (n = 0); nothing where none is."""
    if not empty:
        return []
    return [escape(f"Left out, no scored test sample (n = 0): the {what} {', '.join(empty)}."),
            ""]


def _median_note(js: dict[str, Any]) -> list[str]:
    n = js.get("seeds", {}).get("n_seeds", 1)
    return ([escape(f"Learned observers: the median over their {n} seeds (each seed's value is "
                    "in results.json)."), ""] if n > 1 else [])


def _bin_coverage(js: dict[str, Any], names: Sequence[str], labels: Mapping[str, str]
                  ) -> list[str]:
    """The coverage of the stated σ per |ay| bin, misses marked."""
    lines = [f"## {escape('Coverage of the stated σ per |ay| bin (±1σ / ±2σ)')}", ""]
    bins = js["bins"]
    with_sigma = [n for n in names if js["observers"][n]["overall"].get("coverage_1sigma")
                  is not None]
    if not with_sigma:
        return lines + ["No observer states σ, so there is no coverage to show.", ""]
    lines += _median_note(js)
    rows = []
    for i, b in enumerate(bins[with_sigma[0]]):
        if b["n"] == 0:
            continue
        rows.append([_bin_label(b),
                     *(_coverage(bins[n][i]) if i < len(bins.get(n, [])) else "—"
                       for n in with_sigma), str(b["n"])])
    lines += [escape(f"{MISS}: outside {COVERAGE_BANDS['coverage_1sigma'][0]:.2f}–"
                     f"{COVERAGE_BANDS['coverage_1sigma'][1]:.2f} at ±1σ or "
                     f"{COVERAGE_BANDS['coverage_2sigma'][0]:.2f}–"
                     f"{COVERAGE_BANDS['coverage_2sigma'][1]:.2f} at ±2σ. Observers without σ "
                     "are left out."), ""]
    return lines + table([escape("|ay| (g)"), *(escape(labels[n]) for n in with_sigma), "n"],
                         rows)


def _figures(figs: Mapping[str, Path], js: dict[str, Any]) -> list[str]:
    lines = ["## Figures", ""]
    if js.get("seeds", {}).get("n_seeds", 1) > 1:
        lines += [escape("The time series of Figs. 6–9 show, for each learned observer, the "
                         "estimates of the seed whose overall test MAE is the median over its "
                         "seeds (a choice of what to draw, not a model selection); the tables "
                         "give every seed's range."), ""]
    for k, p in figs.items():
        lines += figure(p.name, FIG_CAPTIONS.get(k, k))
    if "fig3" not in figs:
        lines += [escape(f"{FIG_CAPTIONS['fig3'].split(' — ')[0]} is not drawn: it needs the "
                         "longitudinal acceleration ax_mps2, which this data set lacks."), ""]
    for k, scen in FIG_NEEDS.items():
        if k not in figs:
            lines += [escape(f"{FIG_CAPTIONS[k].split(' — ')[0]} is not drawn: it needs a "
                             f"{scen} maneuver, and this data set has none."), ""]
    if "reliability" not in figs:
        lines += ["The reliability figure is not drawn: no observer states σ.", ""]
    lines += [escape(NOT_REPRODUCED), ""]
    return lines


def markdown(js: dict[str, Any], figs: Mapping[str, Path], *, preset: str,
             dataset: Mapping[str, Any] | None = None) -> str:
    """``report.md`` from the ``results.json`` document ``js``, the figures (key -> PNG path)
    and the :func:`dataset_summary` of the recordings (optional)."""
    names = list(js["observers"])
    labels = {n: str(js.get("labels", {}).get(n, n)) for n in names}
    d = js["data"]
    lines = [f"# {TITLE}", "", escape(f"Run {d.get('date', '?')} on {d.get('machine', '?')}."),
             ""]
    lines += _data_section(js, preset, dataset)
    lines += _seeds_text(js, names, labels)
    lines += _scenario_tables(js, names, labels)
    lines += _error_tables(js, names, labels)
    lines += _figures(figs, js)
    lines += observer_settings(js.get("observer_info", {}), labels, names)
    return "\n".join(lines)


def render(js: dict[str, Any], figs: Mapping[str, Path], out_dir: str | Path, *, preset: str,
           dataset: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """Write report.md and report.html of ``js`` and ``figs`` into ``out_dir``."""
    out = Path(out_dir)
    md = markdown(js, figs, preset=preset, dataset=dataset)
    (out / "report.md").write_text(md, encoding="utf-8")
    (out / "report.html").write_text(to_html(md, {p.name: p for p in figs.values()}, TITLE),
                                     encoding="utf-8")
    return {"markdown": out / "report.md", "html": out / "report.html"}


def write_report(res: BenchmarkResult, out_dir: str | Path) -> dict[str, Path]:
    """Write results.json, the figures, report.md and report.html into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js = res.to_json()
    (out / "results.json").write_text(json.dumps(js, indent=2, default=float))
    figs = all_figures(res, out)
    paths = render(js, figs, out, preset=res.config.preset,
                   dataset=dataset_summary(res.recordings))
    return {"results": out / "results.json", **paths, **figs}

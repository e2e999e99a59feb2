"""Plain-text tables of results, as the command line prints them (lines, not printing)."""

from __future__ import annotations

import math
from typing import Any


def fmt(x: float | None, nd: int = 2) -> str:
    """``x`` with ``nd`` decimals; an em dash for a missing value (None, NaN)."""
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def cell(s: dict[str, Any], key: str, nd: int = 2) -> str:
    """A score of ``s``: its value, and ``[min–max]`` over the seeds where ``s`` has a range."""
    v = fmt(s.get(key), nd)
    lo_hi = (s.get("range") or {}).get(key)
    return v if not lo_hi else f"{v} [{fmt(lo_hi[0], nd)}–{fmt(lo_hi[1], nd)}]"


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Lines of a plain-text table: the first column left-aligned, the others right-aligned."""
    width = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return ["  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                      for i, (c, w) in enumerate(zip(r, width, strict=True)))
            for r in [header, *rows]]


def noise_floor_line(nf: dict[str, Any]) -> str:
    if nf.get("sigma_mrad") is None:
        return "reference noise floor: not estimated (too few usable reference samples)"
    return (f"reference noise floor: sigma {fmt(nf['sigma_mrad'])} mrad, MAE floor "
            f"{fmt(nf['mae_floor_mrad'])} mrad (residual of the reference against a "
            f"{nf['window_s']:g} s local polynomial fit; sample-to-sample differences give "
            f"sigma {fmt(nf.get('sigma_difference_mrad'))} mrad, an upper bound)")


def seeds_line(d: dict[str, Any]) -> str | None:
    """What the scores rest on: one deterministic run, one training seed, or several."""
    if d.get("deterministic"):
        return f"{d['observer']} is deterministic: one run"
    seeds = d.get("seed_values") or []
    if not seeds:
        return None
    if len(seeds) == 1:
        return (f"one training seed ({seeds[0]}): no range over seeds (--n-seeds N trains with "
                "the seeds 0..N-1)")
    return (f"training seeds {', '.join(map(str, seeds))} (fixed before training): each score "
            f"is the median over the seeds [min–max]")


def result_lines(d: dict[str, Any]) -> list[str]:
    """The lines ``sideslip evaluate`` prints of a result (``EvaluationResult.to_dict()`` or
    a seeded one's): header, the scenario table, σ legend, noise floor and counts."""
    out: list[str] = []
    part = "every sample" if d["part"] == "all" else f"its {d['part']} split"
    out.append(f"observer {d['observer']} on {d['data']} ({part})")
    if d.get("trained_on"):
        scored = "all of" if d["part"] == "all" else f"the {d['part']} part of"
        out.append(f"trained on {d['trained_on']}; scored {scored} {d['data']}")
    if d.get("observer_info", {}).get("channels"):
        out.append("inputs: " + ", ".join(d["observer_info"]["channels"]))
    if (line := seeds_line(d)) is not None:
        out.append(line)
    if d.get("scenario_basis", "|ay|") != "|ay|":
        out.append(f"scenarios and |ay| bins classified by {d['scenario_basis']}: yaw rate × "
                   "speed stands for ay where a log has no ay_mps2")
    header = ["scenario", "MAE mrad", "RMSE mrad", "P95 mrad", "max mrad", "MAE deg", "n",
              "cov 1σ", "cov 2σ", "NLL"]
    rows = [[name, cell(s, "mae_mrad"), cell(s, "rmse_mrad"), cell(s, "p95_mrad"),
             cell(s, "max_mrad", 1), cell(s, "mae_deg", 3), str(s["n"]),
             cell(s, "coverage_1sigma"), cell(s, "coverage_2sigma"), cell(s, "nll")]
            for name, s in d["scenarios"].items()]
    out += table(header, rows)
    if d["scenarios"]["overall"].get("n_sigma") is None:
        out.append(f"{d['observer']} states no sigma: no coverage or NLL")
    else:
        out.append("cov kσ: share of errors with |e| ≤ kσ (calibrated Gaussian σ: 0.683, 0.954); "
                   "NLL: mean Gaussian negative log-likelihood of e given σ, nats (lower is "
                   "better)")
    out.append(noise_floor_line(d["noise_floor"]))
    within = d.get("within_noise_floor")
    if within is not None:
        out.append(f"overall MAE {'within' if within else 'above'} the reference's noise floor")
    c = d["counts"]
    out.append(f"scored {c['n_scored']} samples; excluded {c['n_low_speed_excluded']} below the "
               f"minimum speed and {c['n_guard']} in guard bands; "
               f"{c['n_flagged_invalid']} scored samples flagged invalid by the observer")
    if d.get("observer_info"):
        parts = ", ".join(k for k in d["observer_info"] if k != "observer")
        out.append(f"observer settings ({parts}): in the JSON of --json FILE")
    return out


def benchmark_lines(js: dict[str, Any]) -> list[str]:
    """The benchmark's summary table: MAE per scenario, tail errors and σ scores."""
    out: list[str] = []
    n = js["seeds"]["n_seeds"]
    header = ["observer", "MAE overall", "MAE normal", "MAE dynamic", "P95", "max", "cov 1σ",
              "cov 2σ", "MAE ≤ floor"]
    rows = []
    for name, d in js["observers"].items():
        o = d["overall"]
        within = d.get("within_noise_floor")
        rows.append([name, cell(o, "mae_mrad"), cell(d["normal"], "mae_mrad"),
                     cell(d["dynamic"], "mae_mrad"), cell(o, "p95_mrad"),
                     cell(o, "max_mrad", 1), cell(o, "coverage_1sigma"),
                     cell(o, "coverage_2sigma"),
                     "—" if within is None else ("yes" if within else "no")])
    out += table(header, rows)
    out.append("mrad; normal/dynamic: the single maneuvers; cov kσ: share of errors with "
               "|e| ≤ kσ (— : no σ)" + (f"; learned observers: median [min–max] over training "
                                        f"seeds 0..{n - 1}" if n > 1 else ""))
    out.append(noise_floor_line(js["noise_floor"]))
    return out

"""Fit the benchmark's run-time cost model (sideslip.evaluation.runtime) to measured runs.

    python benchmarks/runtime_constants.py report-paper=737 report-quick=61 \\
        report-stanford-250lm=120 report-me227-2021=200

Each argument is a report folder of ``sideslip benchmark`` (its results.json holds each fit's
seconds, the split's sizes and the run's calibration) and the run's wall time in seconds (the
``took`` line). Every fit's seconds are brought to the reference machine by the run's
calibration (× REFERENCE_CALIBRATION_S / calibration), then per observer

* ``c``: the median seconds of its estimate per sample read;
* ``a``, ``b``: least squares of its fit's seconds on :func:`fit_work` over the runs and seeds,
  in relative error (a fit of 10 s counts as much as one of 200 s; ``a`` held ≥ 0);

and the fixed cost (reading, splitting, the report, the workers' start) from each run's wall
time less the makespan of its measured fits, least squares on the samples read. Prints the
constants to paste into sideslip/observers/registry.py (``fit_cost``) and
sideslip/evaluation/runtime.py (``FIXED_COST``), and each run's estimate with them against
its wall time. Run on an idle machine: the constants are its seconds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sideslip.evaluation.runtime import (
    REFERENCE_CALIBRATION_S,
    DataSize,
    fit_work,
    makespan_s,
    waits_for,
)


def _runs(args: list[str]) -> list[tuple[str, dict, float]]:
    out = []
    for a in args:
        folder, _, wall = a.partition("=")
        res = json.loads((Path(folder) / "results.json").read_text())
        out.append((folder, res, float(wall)))
    return out


def _size(res: dict) -> DataSize:
    c = res["data"]["split"]["counts"]
    return DataSize(c["train"], c["validation"], res["data"]["n_samples"])


def _fits(res: dict) -> list[tuple[str, float, float]]:
    """(observer, fit seconds, estimate seconds) of each fit of a run."""
    out = []
    for name, t in res["timings"].items():
        for s in t.get("per_seed", [t]):
            out.append((name, s["fit_s"], s["estimate_s"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="FOLDER=WALL_SECONDS")
    ap.add_argument("--as-measured", action="store_true",
                    help="take every run's seconds as they are (runs on the reference machine "
                         "whose own calibrations are not to be trusted), not scaled by them")
    args = ap.parse_args()
    runs = _runs(args.runs)
    per_obs: dict[str, list[tuple[float, float, float, float]]] = {}
    costs: dict[str, tuple[float, float, float]] = {}
    for folder, res, _ in runs:
        rt = res["data"].get("run_time")
        if rt is None:
            raise SystemExit(f"{folder}: results.json has no run_time (an older run)")
        scale = 1.0 if args.as_measured else REFERENCE_CALIBRATION_S / rt["calibration_s"]
        preset = rt["preset"]
        size = _size(res)
        for name, fit, est in _fits(res):
            per_obs.setdefault(name, []).append(
                (fit_work(name, preset, size), fit * scale, est * scale, size.n_all))
    for name, rows in per_obs.items():
        w, f, e, n = (np.array(x) for x in zip(*rows, strict=True))
        c = float(np.median(e / n))
        # least squares of the relative error: a short fit counts as much as a long one
        x = np.c_[np.ones_like(w), w] / f[:, None]
        a, b = np.linalg.lstsq(x, np.ones_like(f), rcond=None)[0]
        if a < 0:
            a, b = 0.0, float(np.sum(w / f) / np.sum((w / f) ** 2))
        costs[name] = (float(a), float(b), c)
        print(f"{name:20s} fit_cost=({a:.3g}, {b:.3g}, {c:.3g})")
    # the fixed cost: wall less the makespan of the measured fits (on the reference machine)
    rest, ns = [], []
    for _, res, wall in runs:
        rt = res["data"]["run_time"]
        scale = 1.0 if args.as_measured else REFERENCE_CALIBRATION_S / rt["calibration_s"]
        fits = _fits(res)
        names = [n for n, _, _ in fits]
        span = makespan_s([(f + e) * scale for _, f, e in fits], rt["jobs"], waits_for(names))
        rest.append(wall * scale - span)
        ns.append(res["data"]["n_samples"])
    f0, f1 = np.linalg.lstsq(np.c_[np.ones(len(ns)), ns], np.array(rest), rcond=None)[0]
    if f1 < 0:
        f0, f1 = float(np.mean(rest)), 0.0
    print(f"FIXED_COST = ({f0:.3g}, {f1:.3g})   (wall less the fits' makespan: "
          + ", ".join(f"{r:.1f} s" for r in rest) + ")")
    for folder, res, wall in runs:
        rt = res["data"]["run_time"]
        scale = 1.0 if args.as_measured else rt["calibration_s"] / REFERENCE_CALIBRATION_S
        size, names = _size(res), [n for n, _, _ in _fits(res)]
        model = scale * (f0 + f1 * size.n_all + makespan_s(
            [costs[n][0] + costs[n][1] * fit_work(n, rt["preset"], size)
             + costs[n][2] * size.n_all for n in names], rt["jobs"], waits_for(names)))
        print(f"{folder}: wall {wall:.0f} s; these constants give {model:.0f} s "
              f"({model / wall - 1:+.0%}); estimated by the run {rt['estimated_s']:.0f} s "
              f"({rt['estimated_s'] / wall - 1:+.0%}), calibration "
              f"{rt['calibration_s'] * 1e3:.1f} ms")


if __name__ == "__main__":
    main()

"""Ablation of the hybrid TCN: its test-split error with each ingredient removed in turn.

Variants (constructor keywords of ``hybrid-tcn`` on top of its benchmark configuration):

* ``full``           — the default configuration;
* ``no-temporal``    — ``kernel=1``: every output sees one instant only;
* ``no-ekf``         — ``ekf_features=False``: β_kin and β̇_kin are the only physics inputs and
  the target is β itself, not the correction to the EKF's β̂;
* ``no-symmetry``    — ``symmetric=False``: no mirror symmetry by construction;
* ``even-offset``    — ``even_offset=True``: symmetric, plus one learned constant even under
  the mirror (an offset that does not change sign with the turn direction).

The protocol is that of ``sideslip benchmark`` exactly: the same data (a log read and
calibrated like ``--data``, or the cached simulated twin of ``--preset``), the same split
(blocks of 30 s, split seed 0), the observer built from :func:`seeded_config` with the
training seed and wrapped in the input monitor, fitted on the training split (its validation
part included) and scored on the test part with :func:`score`. So the ``full`` row equals the
benchmark's ``hybrid-tcn`` row seed by seed. Nothing is selected on the test split.

Prints, per variant, the overall test MAE, P95 and max of |e| (mrad) of each seed and the
median over the seeds, the MAE over all dynamic test blocks (> 0.5 g) and the fit time.

    python benchmarks/ablation_tcn.py --data ../shared/data/stanford-250lm --seeds 0,1,2
    python benchmarks/ablation_tcn.py --preset paper --seeds 0 --json paper.json

With ``--json FILE`` each fit's scores (the bias as well) and times are written to FILE as
soon as it ends, and fits already in FILE (same data, variant and seed) are read back instead
of repeated.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

from sideslip.commands.benchmarking import benchmark_recordings
from sideslip.evaluation.protocol import ProtocolConfig, score
from sideslip.evaluation.seeds import seeded_config
from sideslip.evaluation.split import DatasetSplit, SplitConfig, split_recordings
from sideslip.observers import Monitored, make_observer
from sideslip.signals.recording import Recording
from sideslip.vehicle.presets import VehicleParams

OBSERVER = "hybrid-tcn"
#: Variant name -> (label, constructor keywords it changes).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "full": ("full", {}),
    "no-temporal": ("no temporal context (kernel=1)", {"kernel": 1}),
    "no-ekf": ("no EKF features (ekf_features=False)", {"ekf_features": False}),
    "no-symmetry": ("no mirror symmetry (symmetric=False)", {"symmetric": False}),
    "even-offset": ("symmetric, with an even offset (even_offset=True)", {"even_offset": True}),
}
#: Scores kept per fit: key in the output -> (scenario, score key).
SCORES = {"mae_mrad": ("overall", "mae_mrad"), "p95_mrad": ("overall", "p95_mrad"),
          "max_mrad": ("overall", "max_mrad"), "bias_mrad": ("overall", "bias_mrad"),
          "dynamic_mae_mrad": ("dynamic", "mae_mrad")}


def load_data(data: str | None, preset: str, split_seed: int,
              cache: str | None) -> tuple[list[Recording], VehicleParams, str]:
    """The recordings, vehicle and a name of the data, as ``sideslip benchmark`` builds them
    (:func:`sideslip.commands.benchmarking.benchmark_recordings`)."""
    recs, veh, _, _ = benchmark_recordings(preset, data, None, None, split_seed, cache)
    return recs, veh, (f"sim-{preset}-seed{split_seed}" if data is None else Path(data).name)


def fit_and_score(variant: str, seed: int, split: DatasetSplit, veh: VehicleParams,
                  preset: str, protocol: ProtocolConfig) -> dict[str, Any]:
    """One fit of ``variant`` with training seed ``seed``: its test scores and times."""
    kw = {**seeded_config(OBSERVER, preset, None, seed), **VARIANTS[variant][1]}
    obs = Monitored(make_observer(OBSERVER, veh, **kw))
    t0 = time.perf_counter()
    obs.fit(split.train, split.validation)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ests = [obs.estimate(rs.recording) for rs in split.recordings]
    est_s = time.perf_counter() - t0
    res = score(OBSERVER, split, ests, config=protocol, part="test")
    out: dict[str, Any] = {k: getattr(res.scenarios[s], key) for k, (s, key) in SCORES.items()}
    return {**out, "fit_s": fit_s, "estimate_s": est_s, "config": kw}


def _fmt(v: float | None, nd: int) -> str:
    return "—" if v is None else f"{v:.{nd}f}"


def table(results: dict[str, dict[str, Any]], variants: list[str], seeds: list[int]) -> str:
    """Markdown tables of the results: per variant each seed's score and their median."""
    lines: list[str] = []
    for key, title, nd in (("mae_mrad", "MAE, whole test set", 2),
                           ("p95_mrad", "P95 of |e|, whole test set", 2),
                           ("max_mrad", "max |e|, whole test set", 1),
                           ("dynamic_mae_mrad", "MAE, all dynamic test blocks (> 0.5 g)", 2),
                           ("fit_s", "fit wall time (s)", 0)):
        lines += [f"{title} (mrad)" if key != "fit_s" else title, "",
                  "| variant | " + " | ".join(f"seed {s}" for s in seeds) + " | median |",
                  "|---|" + "---|" * (len(seeds) + 1)]
        for v in variants:
            vals = [results.get(f"{v}/{s}", {}).get(key) for s in seeds]
            have = [x for x in vals if x is not None]
            med = statistics.median(have) if have else None
            lines.append(f"| {VARIANTS[v][0]} | " + " | ".join(_fmt(x, nd) for x in vals)
                         + f" | {_fmt(med, nd)} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", help="log or folder of logs (default: the simulated twin)")
    ap.add_argument("--preset", default="paper", help="training preset and simulated data set")
    ap.add_argument("--seeds", default="0,1,2", help="training seeds, comma-separated")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--split-seed", type=int, default=0, help="data set and split seed")
    ap.add_argument("--cache", help="cache folder of the simulated data set")
    ap.add_argument("--json", help="write (and resume from) each fit's scores in this file")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    variants = [v for v in a.variants.split(",") if v]
    unknown = set(variants) - set(VARIANTS)
    if unknown:
        ap.error(f"unknown variants {sorted(unknown)}; choose from {', '.join(VARIANTS)}")
    recs, veh, name = load_data(a.data, a.preset, a.split_seed, a.cache)
    protocol = ProtocolConfig(split=SplitConfig(seed=a.split_seed))
    split = split_recordings(recs, protocol.split)
    path = Path(a.json) if a.json else None
    doc: dict[str, Any] = (json.loads(path.read_text()) if path and path.is_file()
                           else {"data": name, "vehicle": veh.name, "results": {}})
    if doc["data"] != name:
        ap.error(f"{path} holds results of {doc['data']}, not {name}")
    results = doc["results"]
    print(f"{name}: {len(recs)} recordings, {sum(len(r) for r in recs)} samples, "
          f"vehicle {veh.name}", flush=True)
    for seed in seeds:  # every variant of a seed before the next seed
        for v in variants:
            if f"{v}/{seed}" in results:
                continue
            r = fit_and_score(v, seed, split, veh, a.preset, protocol)
            results[f"{v}/{seed}"] = r
            print(f"[{v}] seed {seed}: fit {r['fit_s']:.1f} s; test MAE {r['mae_mrad']:.2f}, "
                  f"P95 {r['p95_mrad']:.2f}, max {r['max_mrad']:.1f} mrad", flush=True)
            if path:
                path.write_text(json.dumps(doc, indent=2, default=str))
    print()
    print(table(results, variants, seeds))


if __name__ == "__main__":
    main()

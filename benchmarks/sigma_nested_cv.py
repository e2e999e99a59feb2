"""Nested cross-validation of the σ calibration on a log's **training split** only.

The project split's training and validation parts are split again (the same block protocol,
inner split seeds 1…K); each inner split fits the observer on its inner train/validation parts
with the calibration as coded (:meth:`sideslip.observers.Observer.fit`) and scores the coverage
of ±1σ/±2σ on its inner test part. The project's test split is never read. This is how the
calibration rules were chosen; it also shows how much a coverage measured on a few blocks
spreads.

    python benchmarks/sigma_nested_cv.py --data ../shared/data/stanford-250lm \\
        --observer ekf-dbm --inner-seeds 1,2,3,4,5,6
"""

from __future__ import annotations

import argparse

import numpy as np

from sideslip.commands.common import protocol_config, read_logs, vehicle_for
from sideslip.evaluation.seeds import seeded_config
from sideslip.evaluation.split import SplitConfig, split_recordings
from sideslip.observers import Monitored, make_observer, observer_traits
from sideslip.observers.uncertainty import coverage
from sideslip.signals.derived import usable_reference


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="log or folder of logs with a reference")
    ap.add_argument("--observer", default="ekf-dbm")
    ap.add_argument("--inner-seeds", default="1,2,3,4,5,6")
    ap.add_argument("--preset", default="paper", help="training preset of learned observers")
    args = ap.parse_args()
    recs = read_logs(args.data, None, None)
    vehicle = vehicle_for(recs, None)
    outer = split_recordings(recs, protocol_config().split)
    pool = outer.train + outer.validation  # the training split only
    learned = observer_traits(args.observer).learned
    rows = []
    for seed in (int(s) for s in args.inner_seeds.split(",")):
        inner = split_recordings(pool, SplitConfig(seed=seed))
        cfg = ({**seeded_config(args.observer, args.preset, None, 0), "progress": False}
               if learned else {})
        obs = Monitored(make_observer(args.observer, vehicle, **cfg))
        obs.fit(inner.train, inner.validation)
        errs, sigmas = [], []
        for r in inner.test:
            est = obs.estimate(r)
            assert est.valid is not None and est.sigma_rad is not None
            ok = est.valid & usable_reference(r)
            errs.append((est.beta_rad - r["beta_ref_rad"])[ok])
            sigmas.append(est.sigma_rad[ok])
        e, s = np.concatenate(errs), np.concatenate(sigmas)
        rows.append((coverage(e, s, 1.0), coverage(e, s, 2.0)))
        print(f"inner split {seed}: {len(inner.test)} test pieces, MAE "
              f"{1e3 * np.mean(np.abs(e)):.2f} mrad, within ±1σ {rows[-1][0]:.3f}, ±2σ "
              f"{rows[-1][1]:.3f}  ({obs.describe()['sigma']['calibrated_on']})", flush=True)
    a = np.array(rows)
    print(f"{args.observer}: median {np.median(a[:, 0]):.3f} / {np.median(a[:, 1]):.3f}, "
          f"range {a[:, 0].min():.2f}–{a[:, 0].max():.2f} / {a[:, 1].min():.2f}–"
          f"{a[:, 1].max():.2f} over {len(rows)} inner splits")


if __name__ == "__main__":
    main()

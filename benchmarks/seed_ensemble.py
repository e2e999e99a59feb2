"""Few labels: does an ensemble of training seeds beat its members?

The hybrid MLP and GRU with their EKF core (``physics_core="ekf-dbm"``) are trained on the
labels of ``--case`` (the cases of ``benchmarks/few_labels.py``) with seeds 0, 1, 2 each.
Every sample of ME227 groups 10–13 is scored, drives no member trained, tuned or selected on.
Printed: each member's MAE and gain, then each observer's ensemble and the ensemble of all
members. The ensemble's β̂ is the members' mean; its σ² is the mean of their σ² plus the
variance of their β̂. The members are fitted without a validation part (``fit(train, None)``).

    python benchmarks/seed_ensemble.py --case group1
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from few_labels import _runs  # noqa: E402  (the ME227 groups, read as the commands read them)

from sideslip.commands.common import vehicle_for  # noqa: E402
from sideslip.evaluation.seeds import seeded_config  # noqa: E402
from sideslip.evaluation.split import first_labelled  # noqa: E402
from sideslip.observers import make_observer  # noqa: E402
from sideslip.signals.derived import usable_reference  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="../shared/data/me227-2021")
    ap.add_argument("--case", default="group1", choices=("group1", "2min", "unseen"))
    ap.add_argument("--observers", default="hybrid-mlp,hybrid-gru")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    data = Path(args.data)
    train_all, scored = _runs(data, range(1, 10)), _runs(data, range(10, 14))
    train = {"group1": _runs(data, range(1, 2)), "2min": first_labelled(train_all, 120.0),
             "unseen": train_all}[args.case]
    vehicle = vehicle_for([*train, *scored], None)
    masks = [usable_reference(r, vehicle=vehicle) for r in scored]
    ref = np.concatenate([np.asarray(r["beta_ref_rad"])[m] for r, m in zip(scored, masks,
                                                                          strict=True)])
    members: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for name in args.observers.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            obs = make_observer(name, vehicle, **{**seeded_config(name, "paper", None, seed),
                                                  "progress": False,
                                                  "physics_core": "ekf-dbm"})
            t0 = time.perf_counter()
            obs.fit(train, None)
            ests = [obs.estimate(r) for r in scored]
            beta = np.concatenate([e.beta_rad[m] for e, m in zip(ests, masks, strict=True)])
            sigma = np.concatenate([e.sigma_rad[m] for e, m in zip(ests, masks, strict=True)])
            members.setdefault(name, []).append((beta, sigma))
            print(f"{args.case} {name} seed {seed}: MAE {1e3 * np.abs(beta - ref).mean():.2f} "
                  f"gain {obs.describe().get('correction_gain')} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    groups = {**members, "all": [m for ms in members.values() for m in ms]}
    for name, ms in groups.items():
        b, s = np.stack([m[0] for m in ms]), np.stack([m[1] for m in ms])
        beta, sigma = b.mean(0), np.sqrt((s**2).mean(0) + b.var(0))
        e = np.abs(beta - ref)
        print(f"{args.case} ensemble of {name} ({len(ms)} members): MAE {1e3 * e.mean():.2f}  "
              f"±1σ {(e <= sigma).mean():.2f} ±2σ {(e <= 2 * sigma).mean():.2f}", flush=True)


if __name__ == "__main__":
    main()

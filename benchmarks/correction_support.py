"""Where does a hybrid's correction of its physics core help, and where does it hurt?

The question behind a per-sample support gate (issue 24, item 1): shrink the learned
correction Δ̂ = β̂_net − β̂_EKF toward the EKF where the training data did not support it.
A gate is worth building only if some per-sample measure available at run time singles out
the samples where the correction adds error. This script measures that **on training drives
only**: the hybrid (``physics_core="ekf-dbm"``, its gain chosen as usual) is trained on the
ME227 groups of ``--fit`` and looked at on the groups of ``--look`` (both inside groups 1–9,
the training groups of ``benchmarks/few_labels.py``; groups 10–13, its scored drives, are not
read). Printed per seed: the share of samples outside the training input envelope (the
``valid`` flag's envelope rule), and the MAE of the hybrid and of its EKF in bins of

* the size of the correction |Δ̂| (quantiles of the looked-at samples),
* |ay| (0–2, 2–4, 4–6, > 6 m/s²),

so that a gate on either would show as bins where the hybrid is worse than the EKF.

    python benchmarks/correction_support.py --observer hybrid-mlp --seeds 0,1
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from few_labels import _runs  # noqa: E402  (the ME227 groups, read as the commands read them)

from sideslip.commands.common import vehicle_for  # noqa: E402
from sideslip.evaluation.seeds import seeded_config  # noqa: E402
from sideslip.observers import make_observer  # noqa: E402
from sideslip.signals.derived import usable_reference  # noqa: E402


def _groups(spec: str) -> range:
    lo, _, hi = spec.partition("-")
    return range(int(lo), int(hi or lo) + 1)


def _line(label: str, hybrid: np.ndarray, core: np.ndarray) -> str:
    return (f"  {label:14s} hybrid {1e3 * hybrid.mean():5.2f}  EKF {1e3 * core.mean():5.2f}"
            f"  n {hybrid.size}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="../shared/data/me227-2021")
    ap.add_argument("--observer", default="hybrid-mlp")
    ap.add_argument("--fit", default="1-3", help="ME227 groups trained on (within 1-9)")
    ap.add_argument("--look", default="7-9", help="ME227 groups looked at (within 1-9)")
    ap.add_argument("--seeds", default="0,1")
    args = ap.parse_args()
    fit, look = _groups(args.fit), _groups(args.look)
    if max(fit) > 9 or max(look) > 9 or set(fit) & set(look):
        raise SystemExit("--fit and --look are disjoint groups within 1-9 (10-13 are scored "
                         "drives of benchmarks/few_labels.py)")
    data = Path(args.data)
    train, looked = _runs(data, fit), _runs(data, look)
    vehicle = vehicle_for([*train, *looked], None)
    for seed in (int(s) for s in args.seeds.split(",")):
        obs = make_observer(args.observer, vehicle, **{
            **seeded_config(args.observer, "paper", None, seed), "progress": False,
            **({} if args.observer == "hybrid-tcn" else {"physics_core": "ekf-dbm"})})
        obs.fit(train, None)
        parts = []
        for rec in looked:
            est = obs.estimate(rec)
            m = usable_reference(rec, vehicle=vehicle)
            ref = np.asarray(rec["beta_ref_rad"])[m]
            core = np.asarray(est.diagnostics["ekf_beta_rad"])[m]
            beta = est.beta_rad[m]
            assert est.valid is not None
            parts.append((np.abs(beta - ref), np.abs(core - ref), est.valid[m],
                          np.abs(beta - core), np.abs(np.asarray(rec["ay_mps2"])[m])))
        e_h, e_c, valid, delta, ay = (np.concatenate(x) for x in zip(*parts, strict=True))
        print(f"{args.observer} seed {seed}: gain {obs.describe().get('correction_gain')}, "
              f"{e_h.size} samples of groups {args.look}, outside the envelope "
              f"{1 - valid.mean():.4f}", flush=True)
        print(_line("all", e_h, e_c))
        if (~valid).any():
            print(_line("not valid", e_h[~valid], e_c[~valid]))
        q = np.quantile(delta, [0.5, 0.9, 0.99])
        edges = [(0.0, q[0], "|Δ| < p50"), (q[0], q[1], "|Δ| p50–p90"),
                 (q[1], q[2], "|Δ| p90–p99"), (q[2], np.inf, "|Δ| > p99")]
        for lo, hi, label in edges:
            k = (delta >= lo) & (delta < hi)
            print(_line(label, e_h[k], e_c[k]))
        for lo, hi in ((0, 2), (2, 4), (4, 6), (6, np.inf)):
            k = (ay >= lo) & (ay < hi)
            if k.any():
                print(_line(f"|ay| {lo}–{hi}", e_h[k], e_c[k]))


if __name__ == "__main__":
    main()

"""Few labels: observers fitted on some drives, scored on every sample of drives they never saw.

The rows of issue 24 that need a reference only on the training drives, each one command of
``sideslip evaluate --observer NAME --train TRAIN SCORED [--labels N]``, run here through the
same library call (:func:`~sideslip.evaluation.protocol.run_transfer`: fitted on all of TRAIN,
its validation part carved from TRAIN, every sample of SCORED scored; nothing is fitted,
tuned or selected on SCORED). For the ME227 runs (``--data``, default ``../shared/data/me227-2021``):

* ``unseen``  — TRAIN = the 21 runs of groups 1–9, SCORED = the 10 runs of groups 10–13;
* ``2min``    — TRAIN = the first 120 s of labelled driving (moving, with a reference) of
  groups 1–9 (``--labels 120``: the two runs of group 1 and part of group 2's),
  SCORED = groups 10–13;
* ``group1``  — TRAIN = the two runs of group 1 (123 s of recording, 70 s of them moving with a
  reference), SCORED = groups 10–13 (``--train`` a folder of those two runs).

Variants of the hybrid TCN (constructor keywords): ``gain=auto`` (the default: its correction's
gain chosen on whole held-out training drives, :mod:`sideslip.observers.learned.support`)
and ``gain=1`` (the correction as trained: the previous behaviour). The hybrid MLP and GRU as
the paper defines them (``mlp``, ``gru``) and with an EKF-DBM as their physics core
(``core=ekf``: β̂ = β̂_EKF + g·(β̂_net − β̂_EKF), g chosen as the TCN's). The EKF-DBM runs once (it
is deterministic), each learned variant with the training seeds of ``--seeds``. Regularisation
for little data: ``tcn small`` (8 channels, head 8: a tenth of the weights, the same 2.5 s
receptive field) and ``wd=1e-3`` (an L2 weight decay 100 times the preset's); ``tcn
capacity=auto``: the size (small or the default) chosen by cross-fit on whole held-out training
drives, as the gain is.

Prints one line per fit (MAE, P95, max in mrad, share within ±1σ/±2σ with their block
standard errors, the gain and how it was chosen) and the median over the seeds.

    python benchmarks/few_labels.py --cases 2min,unseen --seeds 0,1,2 --json few.json
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time
from pathlib import Path
from typing import Any

from sideslip.commands.common import read_logs, vehicle_for
from sideslip.evaluation.protocol import run_transfer
from sideslip.evaluation.seeds import seeded_config
from sideslip.evaluation.split import first_labelled
from sideslip.observers import make_observer
from sideslip.signals.recording import Recording

#: Variant -> (observer, constructor keywords on top of its paper preset).
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "ekf-dbm": ("ekf-dbm", {}),
    "tcn gain=auto": ("hybrid-tcn", {}),
    "tcn gain=1": ("hybrid-tcn", {"correction_gain": 1.0}),
    "mlp": ("hybrid-mlp", {}),
    "mlp core=ekf": ("hybrid-mlp", {"physics_core": "ekf-dbm"}),
    "gru": ("hybrid-gru", {}),
    "gru core=ekf": ("hybrid-gru", {"physics_core": "ekf-dbm"}),
    # regularisation for little data (issue 24 item 2): a smaller network (the receptive
    # field kept), a 100x stronger L2 on the weights
    "tcn small": ("hybrid-tcn", {"channels": 8, "head": (8,)}),
    "tcn wd=1e-3": ("hybrid-tcn", {"weight_decay": 1e-3}),
    "tcn capacity=auto": ("hybrid-tcn", {"capacity": "auto"}),
    "gru core=ekf wd=1e-3": ("hybrid-gru", {"physics_core": "ekf-dbm", "weight_decay": 1e-3}),
}


def _group(path: Path) -> int:
    m = re.match(r"group(\d+?)(?:2020)?(?:controller|lookahead)", path.name)
    if m is None:
        raise SystemExit(f"{path}: not an ME227 run name")
    return int(m.group(1))


def _runs(data: Path, groups: range) -> list[Recording]:
    recs: list[Recording] = []
    for p in sorted(data.glob("group*.mat")):
        if _group(p) in groups:
            recs += read_logs(p, None, None)
    return recs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="../shared/data/me227-2021")
    ap.add_argument("--cases", default="2min,unseen")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--json", default=None, help="write every fit's scores here")
    args = ap.parse_args()
    data = Path(args.data)
    train_all, scored = _runs(data, range(1, 10)), _runs(data, range(10, 14))
    cases = {"unseen": train_all, "2min": first_labelled(train_all, 120.0),
             "group1": _runs(data, range(1, 2))}
    seeds = [int(s) for s in args.seeds.split(",")]
    out: list[dict[str, Any]] = []
    for case in args.cases.split(","):
        train = cases[case]
        vehicle = vehicle_for([*train, *scored], None)
        print(f"== {case}: {len(train)} training recordings "
              f"({sum(len(r) for r in train)} samples: "
              f"{', '.join(r.meta.name for r in train[:4])}{' …' if len(train) > 4 else ''}), "
              f"{len(scored)} scored", flush=True)
        for variant in args.variants.split(","):
            name, extra = VARIANTS[variant]
            maes = []
            for seed in (seeds if name != "ekf-dbm" else [None]):
                quiet = {"progress": False} if name != "ekf-dbm" else {}
                obs = make_observer(name, vehicle, **{**seeded_config(name, "paper", None, seed),
                                                      **quiet, **extra})
                t0 = time.perf_counter()
                res = run_transfer(obs, train, scored, data="groups 10-13")
                fit_s = time.perf_counter() - t0
                st = res.scenarios["overall"]
                info = obs.describe()
                row = {"case": case, "variant": variant, "seed": seed, "mae_mrad": st.mae_mrad,
                       "p95_mrad": st.p95_mrad, "max_mrad": st.max_mrad,
                       "coverage_1sigma": st.coverage_1sigma,
                       "coverage_1sigma_se": st.coverage_1sigma_se,
                       "coverage_2sigma": st.coverage_2sigma,
                       "coverage_2sigma_se": st.coverage_2sigma_se,
                       "gain": info.get("correction_gain"),
                       "gain_chosen": info.get("correction_gain_chosen"),
                       "sigma_note": info["sigma"]["note"], "s": fit_s}
                out.append(row)
                maes.append(st.mae_mrad)
                print(f"{case:7s} {variant:14s} seed {seed}: MAE {st.mae_mrad:5.2f} P95 "
                      f"{st.p95_mrad:5.2f} max {st.max_mrad:5.1f}  ±1σ "
                      f"{st.coverage_1sigma:.2f}±{2 * st.coverage_1sigma_se:.2f} ±2σ "
                      f"{st.coverage_2sigma:.2f}±{2 * st.coverage_2sigma_se:.2f}  gain "
                      f"{row['gain']}  ({fit_s:.0f} s)", flush=True)
                if args.json:
                    Path(args.json).write_text(json.dumps(out, indent=1))
            print(f"{case:7s} {variant:14s} median MAE {statistics.median(maes):.2f} over "
                  f"{len(maes)} fit(s)", flush=True)


if __name__ == "__main__":
    main()

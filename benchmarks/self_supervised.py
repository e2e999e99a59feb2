"""No labels: what self-supervised fine-tuning on the car's own drives adds to a twin model.

Issue 24 (item 3): a hybrid TCN pre-trained on the simulated twin of the car alone
(``sideslip train LOG --observer hybrid-tcn --pretrain sim --no-finetune …``: ``--model``) is
fine-tuned on the car's drives **with their reference removed**
(``finetune_objective="self-supervised"``, :mod:`sideslip.training.self_supervised`: the
rigid-body identity over short windows, β → β_kin at low |a_y|, a prior on the pre-trained
correction), then scored on drives of the same car:

* ``unseen`` (ME227): fine-tuned on groups 1–9, scored on every sample of groups 10–13;
* ``halves`` (one-drive logs, e.g. the race log): fine-tuned on the first half of each drive,
  scored on the second half;
* ``all``: fine-tuned on every drive and scored on every sample (no reference is read to
  fine-tune: test-time adaptation, as a user with only unlabelled logs would run it).

Rows: the twin model as it is, and the fine-tune of each ``--variants`` entry (``full``: the
default loss; ``identity``: the rigid-body term and the prior only; ``kinematic``: the
low-excitation term and the prior only; ``weak-prior``: the prior's weight 0.1;
``identity-weak-prior`` / ``identity-free``: the identity with the prior's weight 0.1 / 0.01 and
no low-excitation term; ``identity-only``: the identity alone) for each
``--seeds`` seed (the fine-tune's). The fine-tune's validation part (early stopping) is carved
from the fine-tuning drives. Each row prints MAE, P95, max (mrad) and the share within
±1σ / ±2σ (σ: the twin model's, kept), and the loss terms before → after on the fine-tuning
drives.

    python benchmarks/self_supervised.py --data ../shared/data/me227-2021 --model M --cases unseen,all
"""

from __future__ import annotations

import argparse
import re
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sideslip.commands.common import read_logs
from sideslip.evaluation.protocol import run_protocol
from sideslip.evaluation.split import SplitConfig, training_split
from sideslip.observers import load_observer, make_observer
from sideslip.observers.kinematic import kinematic_sideslip
from sideslip.signals.derived import usable_reference
from sideslip.signals.recording import Recording
from sideslip.signals.schema import REFERENCE
from sideslip.training.self_supervised import SelfSupervision, _parts, ssl_columns

VARIANTS: dict[str, dict[str, float]] = {
    "full": {}, "identity": {"w_kinematic": 0.0}, "kinematic": {"w_identity": 0.0},
    "weak-prior": {"w_prior": 0.1}, "identity-weak-prior": {"w_kinematic": 0.0, "w_prior": 0.1},
    "identity-free": {"w_kinematic": 0.0, "w_prior": 0.01},
    "identity-only": {"w_kinematic": 0.0, "w_prior": 0.0}}


def _group(rec: Recording) -> int:
    m = re.match(r"group(\d+?)(?:2020)?(?:controller|lookahead)", rec.meta.name)
    return int(m.group(1)) if m else 0


def _cases(recs: list[Recording], names: list[str]
           ) -> dict[str, tuple[list[Recording], list[Recording]]]:
    out: dict[str, tuple[list[Recording], list[Recording]]] = {}
    for c in names:
        if c == "unseen":
            out[c] = ([r for r in recs if 1 <= _group(r) <= 9],
                      [r for r in recs if _group(r) >= 10])
            if not out[c][0] or not out[c][1]:
                raise SystemExit("case unseen needs ME227's groups 1-9 and 10-13")
        elif c == "halves":
            out[c] = ([r.slice(0, len(r) // 2) for r in recs],
                      [r.slice(len(r) // 2, len(r)) for r in recs])
        elif c == "all":
            out[c] = (recs, recs)
        else:
            raise SystemExit(f"unknown case {c!r}: unseen, halves, all")
    return out


def _identity_floor(pre: Any, recs: list[Recording], horizon_s: float = 0.5
                    ) -> tuple[float, float]:
    """RMS of the identity's residual and of β − β_kin at low |a_y| (mrad) with the reference
    β itself as the estimate: the floor no β̂ can go below, set by the sensors (read here for
    scale only; the fine-tune never reads it). Speed as the model ``pre`` reads it."""
    settings = SelfSupervision(horizon_s=horizon_s)
    veh = pre.vehicle
    sums = np.zeros(6)
    for r in recs:
        b = np.asarray(r["beta_ref_rad"], dtype=np.float64)
        cols = ssl_columns(b, r["ay_mps2"], r["ax_mps2"] if "ax_mps2" in r else None,
                           r["yaw_rate_radps"], pre._speed(r), r.dt_s,
                           kinematic_sideslip(r["steer_angle_rad"], veh.lf_m, veh.lr_m),
                           np.zeros(len(r)), settings)
        pred = torch.from_numpy(np.concatenate([np.zeros((len(r), 2)), cols], axis=1)[None])
        mask = torch.from_numpy(usable_reference(r).astype(np.float64))[None]
        h = max(1, int(round(horizon_s / r.dt_s)))
        sums += np.array([float(x) for x in _parts(pred, mask, 1.0, h)])
    e2, ne, k2, nk, _, _ = sums
    return 1e3 * float(np.sqrt(e2 / max(ne, 1))), 1e3 * float(np.sqrt(k2 / max(nk, 1)))


def _row(obs: Any, scored: list[Recording]) -> dict[str, float]:
    st = run_protocol(obs, scored, part="all", fit=False).scenarios["overall"]
    return {"mae": st.mae_mrad, "p95": st.p95_mrad, "max": st.max_mrad,
            "c1": st.coverage_1sigma, "c2": st.coverage_2sigma}


def _print(label: str, r: dict[str, float], extra: str = "") -> None:
    print(f"  {label:26s} MAE {r['mae']:6.2f}  P95 {r['p95']:6.2f}  max {r['max']:6.1f}  "
          f"±1σ {r['c1']:.2f}  ±2σ {r['c2']:.2f}  {extra}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--model", required=True, help="the twin-only hybrid-tcn model")
    ap.add_argument("--cases", default="all")
    ap.add_argument("--variants", default="full")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    recs = read_logs(Path(args.data), None, None)
    pre = load_observer(args.model)
    seeds = [int(s) for s in args.seeds.split(",")]
    for case, (adapt, scored) in _cases(recs, args.cases.split(",")).items():
        print(f"== {case}: fine-tune on {len(adapt)} drive(s) ({sum(len(r) for r in adapt)} "
              f"samples, reference removed), score {len(scored)} "
              f"({sum(len(r) for r in scored)} samples)", flush=True)
        floor = _identity_floor(pre, adapt)
        print(f"  with the reference β as the estimate (the sensors' floor) on the fine-tuning "
              f"drives: identity rms {floor[0]:.2f}, kin rms {floor[1]:.2f} mrad", flush=True)
        _print("twin model", _row(pre, scored))
        sp = training_split([r.without(*REFERENCE) for r in adapt], SplitConfig(seed=0))
        for variant in args.variants.split(","):
            maes = []
            for seed in seeds:
                obs = make_observer("hybrid-tcn", pre.vehicle, **{
                    **pre.get_config(), "init": str(Path(args.model).resolve()),
                    "finetune_objective": "self-supervised",
                    "self_supervision": VARIANTS[variant], "seed": seed, "progress": False})
                t0 = time.perf_counter()
                obs.fit(sp.train, sp.validation, calibrate=False)
                obs.adopt_sigma(pre, "kept")
                fit_s = time.perf_counter() - t0
                info = obs.describe()["self_supervision"]
                b, a = info["terms_before"], info["terms_after"]
                r = _row(obs, scored)
                maes.append(r["mae"])
                _print(f"{variant} seed {seed}", r,
                       f"identity rms {1e3 * b['identity_rms_rad']:.2f}→{1e3 * a['identity_rms_rad']:.2f}"
                       f" kin rms {1e3 * b['kinematic_rms_rad']:.2f}→{1e3 * a['kinematic_rms_rad']:.2f}"
                       f" prior {a['prior_rms']:.2f} ({fit_s:.0f} s, "
                       f"{len(info['history']['train_loss'])} epochs)")
            print(f"  {variant}: median MAE {statistics.median(maes):.2f} over {len(maes)} "
                  "seed(s)", flush=True)


if __name__ == "__main__":
    main()

"""No labels: which EKF-DBM can a user get without a single reference sample of the car?

Issue 24 asks for the physics core's zero-label defaults "chosen to hold across the randomised
twins, not hand-set for one car". This script measures the candidates on a real log with a
reference (``--data``: ME227 or the race log), each fitted **without the log's reference**:

* ``preset``     — the generic noise defaults and the vehicle file's stiffnesses, nothing fitted
  (``sideslip estimate --observer ekf-dbm``);
* ``nll``        — noise and initial stiffnesses fitted on the log itself, its reference removed,
  by the innovation likelihood (``fit_objective="nll"``);
* ``nll-noise``  — the same, the stiffnesses kept (``fit_stiffness=False``);
* ``twin``       — fitted by MAE on a twin of ``--twin-cars`` randomised cars of the log's
  vehicle (:mod:`sideslip.sim.variation`; ``sideslip train --observer ekf-dbm --pretrain sim
  --no-finetune --twin-cars N``);
* ``twin-noise`` — the same, the stiffnesses kept;
* ``twin-grid``  — σ_ay, σ_r, q_β, q_r on a coarse grid (stiffnesses kept), scored on each twin
  car; the cell with the lowest mean over the cars is taken. Also printed: the range of the real
  log's MAE over every cell within 2 % of that twin optimum — how well the twin can choose.

And, for scale, with labels (ME227 only, row ``labelled-swap``): the EKF fitted by MAE on the
labels of groups 1–5, scored on groups 6–9 as fitted, with the fitted noise and the preset's
stiffnesses, and with the preset noise and the fitted stiffnesses: which half of a labelled
fit carries its gain.

Each row prints the MAE over every usable sample of the log (mrad) and the share within
±1σ/±2σ; the reference is read only to score. The twin is cached under ``--cache``.

    python benchmarks/zero_label_ekf.py --data ../shared/data/me227-2021 --twin-cars 6

``--vehicle FILE`` runs the rows with another vehicle file; ``--identify`` with the one
``sideslip identify`` finds on the log with its reference removed (the identify-fed twin of
issue 24): the log is read with that file's steering offset and the twin is driven by that
vehicle.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from sideslip.commands.common import read_logs, vehicle_for
from sideslip.commands.pretrain import simulated_twin, twin_spec
from sideslip.observers import make_observer
from sideslip.observers.learned.support import held_out_unit
from sideslip.signals.derived import usable_reference
from sideslip.signals.recording import Recording

ROWS = ("preset", "nll", "nll-noise", "twin", "twin-noise", "twin-grid")
STIFFNESS = ("stiffness_front_npr", "stiffness_rear_npr", "mu")
GRID = {"sigma_ay_mps2": (0.5, 1.5, 3.0, 10.0, 30.0),
        "sigma_yaw_rate_radps": (0.01, 0.03, 0.1, 0.3, 1.0),
        "q_beta_rad2ps": (1e-4, 4e-4, 2e-3, 1e-2),
        "q_yaw_rate_rad2ps3": (1e-3, 1e-2, 0.1)}


def _score(obs: Any, recs: list[Recording]) -> tuple[float, float, float]:
    """MAE (mrad) and the shares within ±1σ / ±2σ over the usable samples of ``recs``."""
    err, sig = [], []
    for rec in recs:
        m = usable_reference(rec, vehicle=obs.vehicle)
        est = obs.estimate(rec)
        err.append(np.abs(est.beta_rad[m] - np.asarray(rec["beta_ref_rad"])[m]))
        sig.append(est.sigma_rad[m])
    e, s = np.concatenate(err), np.concatenate(sig)
    return 1e3 * float(e.mean()), float((e <= s).mean()), float((e <= 2 * s).mean())


def _identified(data: Path, vehicle: str | None) -> str:
    """The vehicle ``sideslip identify`` finds on the log without its reference channels,
    written to a temporary TOML (its path)."""
    import tempfile

    from sideslip.identify import identify_vehicle
    from sideslip.signals.schema import REFERENCE

    recs = read_logs(data, None, vehicle, calibrate=False)
    found = identify_vehicle([r.without(*REFERENCE) for r in recs], vehicle_for(recs, vehicle))
    print("\n".join(found.lines()))
    out = Path(tempfile.mkdtemp()) / "identified.toml"
    found.vehicle.to_toml(out)
    return str(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="../shared/data/me227-2021")
    ap.add_argument("--rows", default=",".join(ROWS))
    ap.add_argument("--vehicle", default=None,
                    help="vehicle TOML (e.g. from sideslip identify on the log, its reference "
                         "removed); default: the log's")
    ap.add_argument("--identify", action="store_true",
                    help="first identify the vehicle on the log with its reference removed (as "
                         "sideslip identify would on an unlabelled log) and use it as --vehicle")
    ap.add_argument("--twin-cars", type=int, default=6)
    ap.add_argument("--twin-preset", default="quick")
    ap.add_argument("--cache", default=None, help="twin cache folder (default: sideslip's)")
    args = ap.parse_args()
    if args.identify:
        args.vehicle = _identified(Path(args.data), args.vehicle)
    real = read_logs(Path(args.data), None, args.vehicle)
    vehicle = vehicle_for(real, args.vehicle)
    unlabelled = [r.with_channels(r.meta, beta_ref_rad=None) for r in real]
    rows = args.rows.split(",")
    twin: list[Recording] = []
    if any(r.startswith("twin") for r in rows):
        t0 = time.perf_counter()
        twin = simulated_twin(twin_spec(real, vehicle, None, preset=args.twin_preset,
                                        cars=args.twin_cars), cache_dir=args.cache)
        print(f"twin: {args.twin_cars} cars ({args.twin_preset}), {len(twin)} recordings, "
              f"{sum(len(r) for r in twin)} samples ({time.perf_counter() - t0:.0f} s)")
    fits: dict[str, tuple[dict[str, Any], list[Recording]]] = {
        "preset": ({}, []),
        "nll": ({"fit_objective": "nll"}, unlabelled),
        "nll-noise": ({"fit_objective": "nll", "fit_stiffness": False}, unlabelled),
        "twin": ({}, twin), "twin-noise": ({"fit_stiffness": False}, twin)}
    print(f"{Path(args.data).name}: {len(real)} recordings, {sum(len(r) for r in real)} samples")
    for row in rows:
        t0 = time.perf_counter()
        if row == "labelled-swap":
            _labelled_swap(Path(args.data))
            continue
        if row == "twin-grid":
            obs, spread = _grid(vehicle, twin, real)
        else:
            config, data = fits[row]
            obs = make_observer("ekf-dbm", vehicle, **config)
            if data:
                obs.fit(data, None)
            spread = ""
        mae, c1, c2 = _score(obs, real)
        p = obs.params
        print(f"{row:10s} MAE {mae:6.2f}  ±1σ {c1:.2f} ±2σ {c2:.2f}  σ_ay {p.sigma_ay_mps2:.3g} "
              f"σ_r {p.sigma_yaw_rate_radps:.3g} q_β {p.q_beta_rad2ps:.3g} "
              f"q_r {p.q_yaw_rate_rad2ps3:.3g} q_C {p.q_stiffness_rel_ps:.3g} "
              f"Cf {p.stiffness_front_npr:.0f} Cr {p.stiffness_rear_npr:.0f}{spread}  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)


def _grid(vehicle: Any, twin: list[Recording], real: list[Recording]) -> tuple[Any, str]:
    """The ``twin-grid`` row: the grid cell best on the twin's cars (mean of their MAEs)."""
    by_car: dict[str, list[Recording]] = {}
    for rec in twin:
        by_car.setdefault(held_out_unit(rec), []).append(rec)
    obs = make_observer("ekf-dbm", vehicle)
    cells = []
    for values in itertools.product(*GRID.values()):
        p = replace(obs.params, **dict(zip(GRID, values, strict=True)))
        cells.append((float(np.mean([obs.score_mae_rad(rs, p) for rs in by_car.values()])), p))
    cells.sort(key=lambda c: c[0])
    near = [p for f, p in cells if f <= 1.02 * cells[0][0]]
    on_real = [1e3 * obs.score_mae_rad(real, p) for p in near]
    obs.set_params(cells[0][1])
    return obs, (f"  [twin {1e3 * cells[0][0]:.2f}; {len(near)} cells within 2 %: real "
                 f"{min(on_real):.2f}–{max(on_real):.2f}]")


def _labelled_swap(data: Path) -> None:
    """The ``labelled-swap`` row (module docstring)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from few_labels import _runs

    fit, look = _runs(data, range(1, 6)), _runs(data, range(6, 10))
    obs = make_observer("ekf-dbm", vehicle_for([*fit, *look], None))
    preset = obs.params
    obs.fit(fit, None)
    tuned = obs.params
    keep = {k: getattr(preset, k) for k in STIFFNESS}
    for label, p in (("as fitted", tuned), ("fitted noise, preset stiffness",
                                            replace(tuned, **keep)),
                     ("preset noise, fitted stiffness",
                      replace(preset, **{k: getattr(tuned, k) for k in STIFFNESS}))):
        print(f"labelled (groups 1-5 -> 6-9) {label:32s} MAE "
              f"{1e3 * obs.score_mae_rad(look, p):5.2f}", flush=True)


if __name__ == "__main__":
    main()

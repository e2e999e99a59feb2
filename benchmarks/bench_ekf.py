"""Throughput of ekf-dbm against filterpy's ExtendedKalmanFilter on the same model.

    python benchmarks/bench_ekf.py                 # samples/s and the ratio against filterpy
    python benchmarks/bench_ekf.py --protocol      # also: the evaluation protocol on the
                                                   # shared real logs (MAE next to kinematic)

Both filters run the same equations: filterpy's ``ExtendedKalmanFilter`` is given the
process/measurement models and Jacobians of :mod:`sideslip.observers.filters.models` (the
compiled scalar functions, called from Python), with the plain Euler step at the sample rate
(``substeps=1, input_hold="zoh"``), so the comparison measures the filter machinery, not the
model. The data are synthetic (a multi-sine steering manoeuvre at 10-30 m/s, so that the low-speed
switch never triggers) and the two estimates are checked to agree. filterpy is a
dev/benchmark dependency only; the package never imports it.

Figures are the median of several runs on one core (numba's kernel is single-threaded).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sideslip import Recording, RecordingMeta, get_vehicle, make_observer  # noqa: E402
from sideslip.observers import Monitored  # noqa: E402
from sideslip.observers.filters.layout import N_X, N_Z  # noqa: E402
from sideslip.observers.filters.models import (  # noqa: E402
    DYNAMIC_ROWS,
    N_DYN,
    dbm_measurement,
    dbm_rates,
)

VEHICLE = "me227-2021"


def synthetic_recording(n: int, seed: int = 0) -> Recording:
    """n samples at 50 Hz: multi-sine steering, 10-30 m/s, ay ≈ v·r + noise."""
    veh = get_vehicle(VEHICLE)
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 50.0
    d = (0.02 * np.sin(2 * np.pi * 0.2 * t) + 0.01 * np.sin(2 * np.pi * 0.7 * t + 1.0)
         + 0.005 * np.sin(2 * np.pi * 1.9 * t + 2.0))
    v = 20.0 + 10.0 * np.sin(2 * np.pi * t / 120.0)
    r = v * np.tan(d) / (veh.wheelbase_m + veh.understeer_gradient_rad_per_mps2 * v * v)
    ch = {"steer_angle_rad": d, "speed_mps": v,
          "ay_mps2": v * r + 0.2 * rng.standard_normal(n),
          "yaw_rate_radps": r + 0.005 * rng.standard_normal(n)}
    return Recording(t, ch, RecordingMeta(name="bench", vehicle=VEHICLE, rate_hz=50.0))


def median_rate(fn, n_samples: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return n_samples / statistics.median(times)


def filterpy_run(obs, rec: Recording) -> np.ndarray:
    """The same EKF (Euler, zero-order hold, scaled stiffness state) with filterpy."""
    from filterpy.kalman import ExtendedKalmanFilter

    model, prior, _ = obs.setup()
    lf, lr = model.lf_m, model.lr_m
    dt = 1.0 / rec.meta.rate_hz
    d, v = rec["steer_angle_rad"], rec["speed_mps"]
    z = np.column_stack([rec["ay_mps2"], rec["yaw_rate_radps"]])
    beta_kin = np.arctan(lr * np.tan(d) / (lf + lr))

    class DBM(ExtendedKalmanFilter):
        def predict_x(self, u=0):  # nonlinear state propagation (explicit Euler)
            g = dbm_rates(self.x[:, 0].copy(), u, model)
            for a, i in enumerate(DYNAMIC_ROWS):
                self.x[i, 0] += dt * g[a]

    def hx(x, dk, vk):
        return np.array(dbm_measurement(x[:, 0].copy(), (dk, vk), model)[:N_Z]).reshape(N_Z, 1)

    def hjac(x, dk, vk):
        return np.array(dbm_measurement(x[:, 0].copy(), (dk, vk), model)[N_Z:]).reshape(N_Z, N_X)

    f = DBM(dim_x=4, dim_z=2)
    f.x = np.array([[beta_kin[0]], [z[0, 1]], [prior.stiffness_front_rel],
                    [prior.stiffness_rear_rel]])
    f.P = np.diag([prior.var_beta_rad2, prior.var_yaw_rate_rad2ps2, prior.var_stiffness_rel,
                   prior.var_stiffness_rel])
    f.Q = dt * np.diag([model.q_beta_rad2ps, model.q_yaw_rate_rad2ps3, model.q_stiffness_rel_ps,
                        model.q_stiffness_rel_ps])
    f.R = np.diag([model.var_ay_m2ps4, model.var_yaw_rate_rad2ps2])
    out = np.empty(len(rec))
    out[0] = f.x[0, 0]
    for k in range(1, len(rec)):
        x = f.x[:, 0]
        g = dbm_rates(x.copy(), (d[k - 1], v[k - 1]), model)
        F = np.eye(N_X)
        F[list(DYNAMIC_ROWS)] += dt * np.array(g[N_DYN:]).reshape(N_DYN, N_X)
        f.F = F
        f.predict(u=(d[k - 1], v[k - 1]))
        f.update(z[k].reshape(2, 1), hjac, hx, args=(d[k], v[k]), hx_args=(d[k], v[k]))
        out[k] = f.x[0, 0]
    return out


def bench(n: int, n_filterpy: int, repeats: int) -> None:
    rec = synthetic_recording(n)
    small = rec.slice(0, n_filterpy)
    print(f"ekf-dbm batch estimate() on {n:,} samples, median of {repeats} runs, one core")
    rates = {}
    for label, cfg in (("default (4 Euler sub-steps, mean-hold)", {}),
                       ("Euler at 50 Hz, zero-order hold", {"substeps": 1, "input_hold": "zoh"}),
                       ("Pacejka tire, default steps", {"tire": "pacejka"})):
        obs = make_observer("ekf-dbm", VEHICLE, **cfg)
        obs.estimate(small)  # compile / warm up
        rates[label] = median_rate(lambda o=obs: o.estimate(rec), n, repeats)
        print(f"  {label:42s} {rates[label] / 1e6:7.2f} M samples/s")

    obs = make_observer("ekf-dbm", VEHICLE, substeps=1, input_hold="zoh")
    ours = obs.estimate(small).beta_rad
    ref = filterpy_run(obs, small)
    diff = float(np.max(np.abs(ours - ref)))
    fp_rate = median_rate(lambda: filterpy_run(obs, small), n_filterpy, max(3, repeats // 2))
    print(f"filterpy ExtendedKalmanFilter, same model and step, {n_filterpy:,} samples: "
          f"{fp_rate / 1e3:.1f} k samples/s (max |Δβ̂| against ekf-dbm {diff:.2e} rad)")
    same = rates["Euler at 50 Hz, zero-order hold"]
    print(f"ratio ekf-dbm / filterpy (same model and step): {same / fp_rate:.0f}x; "
          f"ekf-dbm default / filterpy: {rates['default (4 Euler sub-steps, mean-hold)'] / fp_rate:.0f}x")
    if not diff < 1e-8:
        raise SystemExit(f"the two filters disagree by {diff:.3g} rad: not the same model")

    monitored = Monitored(make_observer("ekf-dbm", VEHICLE))
    step_rec = rec.slice(0, 20_000)
    samples = list(step_rec.samples())

    def stream() -> None:
        monitored.reset()
        for s in samples:
            monitored.step(s)

    stream()
    print(f"streaming step() with the input monitor: "
          f"{median_rate(stream, len(samples), 3) / 1e3:.1f} k samples/s "
          "(Python call overhead per sample)")


def protocol() -> None:
    """The evaluation protocol (fit on the train split) on the shared real logs."""
    import sideslip.io as sio
    from sideslip import run_protocol

    data = Path(__file__).resolve().parents[2] / "shared" / "data"
    sets = (("stanford-250lm", "revs-250lm"), ("me227-2021", "me227-2021"))
    variants = (("kinematic", "kinematic", {}, False),
                ("ekf-dbm (preset, untuned)", "ekf-dbm", {"fit_max_evals": 0}, True),
                ("ekf-dbm (fit: MAE)", "ekf-dbm", {}, True),
                ("ekf-dbm (fit: innovation NLL)", "ekf-dbm", {"fit_objective": "nll"}, True),
                ("ekf-dbm pacejka (fit: MAE)", "ekf-dbm", {"tire": "pacejka"}, True),
                ("ekf-dbm scale (fit: MAE)", "ekf-dbm", {"stiffness": "scale"}, True))
    for folder, vehicle in sets:
        if not (data / folder).exists():
            print(f"{data / folder} is absent: skipped")
            continue
        recs = sio.load(data / folder)
        print(f"\n{folder} ({len(recs)} recordings, vehicle {vehicle}): MAE on the test split, "
              "mrad")
        print(f"  {'observer':32s} {'overall':>8s} {'normal':>8s} {'dynamic':>8s} {'fit s':>6s}")
        for label, name, cfg, fit in variants:
            res = run_protocol(make_observer(name, vehicle, **cfg), recs, fit=fit)
            sc = {k: v.mae_mrad for k, v in res.scenarios.items()}
            cells = " ".join("     n/a" if sc[k] is None or (isinstance(sc[k], float)
                                                            and math.isnan(sc[k]))
                             else f"{sc[k]:8.2f}" for k in ("overall", "normal", "dynamic"))
            print(f"  {label:32s} {cells} {res.timings.get('fit_s', 0.0):6.1f}")
            if name == "ekf-dbm" and cfg == {}:
                tuned = {k: float(f"{v:.4g}") for k, v in res.observer_info["params"].items()}
                print(f"    tuned: {tuned}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--filterpy-samples", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--protocol", action="store_true",
                    help="also run the evaluation protocol on ../shared/data")
    args = ap.parse_args()
    bench(args.samples, args.filterpy_samples, args.repeats)
    if args.protocol:
        protocol()


if __name__ == "__main__":
    main()

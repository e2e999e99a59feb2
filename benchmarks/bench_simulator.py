"""Simulator speed: the data-set build, and one maneuver against commonroad's multi-body model.

Prints the build time and samples/s of ``build_dataset(preset)`` (target: the paper preset,
1.03 M samples, in ≤ 60 s on a 2-core machine) and the real-time factor (simulated s per wall
s) of our two-track plant against ``vehiclemodels.vehicle_dynamics_mb`` (commonroad-vehicle-
models' multi-body model, 29 states) on the same moderate maneuver — 10 s at 15 m/s with a
steering ramp — both stepped with classical RK4 at 500 Hz. The multi-body model is pure Python
and runs at about 2× real time (it can stall in hard maneuvers, hence a moderate one).

    python benchmarks/bench_simulator.py [--preset paper|quick] [--seed 0] [--mb-seconds 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def _maneuver_steer(t: np.ndarray) -> np.ndarray:
    """Road-wheel angle of the reference maneuver: ramp 0 → 0.025 rad over 0.5-1.0 s, held."""
    return np.clip((t - 0.5) / 0.5, 0.0, 1.0) * 0.025


def bench_multibody(seconds: float) -> float:
    """Real-time factor of commonroad's multi-body model on the maneuver (RK4, 500 Hz)."""
    from conftest import commonroad_mb_rk4  # the tests' reference integration

    h = 1.0 / 500.0
    n = int(seconds / h)
    t = np.arange(n) * h
    rate = np.gradient(_maneuver_steer(t), h)
    t0 = time.perf_counter()
    x = commonroad_mb_rk4(15.0, rate, h)[-1]
    dt = time.perf_counter() - t0
    if not np.all(np.isfinite(x)):
        raise RuntimeError("the multi-body model diverged on the reference maneuver")
    return seconds / dt


def bench_ours_single(seconds: float) -> float:
    """Real-time factor of our plant on the same maneuver, one scenario (one core)."""
    from sideslip.sim import Scenario, simulate
    from sideslip.vehicle.dynamics import PlantParams, initial_state

    plant = PlantParams()
    n = int(seconds * 100)
    t = np.arange(n) / 100.0
    sc = Scenario("bench", "bench", 1.0, seconds, initial_state(15.0),
                  steer_table=_maneuver_steer(t) * plant.vehicle.steering_ratio,
                  speed_table=np.full(n, 15.0))
    simulate([sc], plant)  # compile / load the cache
    reps = 5
    t0 = time.perf_counter()
    for _ in range(reps):
        simulate([sc], plant)
    return reps * seconds / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", choices=["paper", "quick"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mb-seconds", type=float, default=10.0)
    args = ap.parse_args()

    import numba

    from sideslip.sim import build_dataset, dataset_summary

    rtf_single = bench_ours_single(args.mb_seconds)  # also warms the compiled kernels
    t0 = time.perf_counter()
    recs = build_dataset(args.preset, args.seed)
    dt = time.perf_counter() - t0
    n = sum(len(r) for r in recs)
    sim_s = n / 50.0
    summary = dataset_summary(recs)
    print(f"build_dataset({args.preset!r}, seed={args.seed}): {len(recs)} recordings, {n:,} "
          f"samples ({sim_s / 3600:.2f} h at 50 Hz) in {dt:.1f} s on {numba.get_num_threads()} "
          f"threads -> {n / dt:,.0f} samples/s, {sim_s / dt:.0f}x real time")
    print(f"  share of samples below 0.3 g: {summary['share_below_0p3g']:.3f}; max |a| "
          f"{summary['max_abs_a_g']:.2f} g; max |beta| {summary['max_abs_beta_deg']:.1f} deg")
    if args.preset == "paper":
        verdict = "meets" if dt <= 60.0 else "MISSES"
        print(f"  target: paper preset in <= 60 s on 2 cores: {verdict} ({dt:.1f} s)")
    rtf_mb = bench_multibody(args.mb_seconds)
    print(f"reference maneuver ({args.mb_seconds:g} s, 15 m/s, steer ramp), RK4 500 Hz:")
    print(f"  commonroad vehicle_dynamics_mb : {rtf_mb:8.1f}x real time")
    print(f"  sideslip two-track, 1 scenario : {rtf_single:8.1f}x real time "
          f"(ratio {rtf_single / rtf_mb:,.0f}x)")
    print(f"  sideslip two-track, data set   : {sim_s / dt:8.1f}x real time "
          f"(ratio {sim_s / dt / rtf_mb:,.0f}x; incl. drivers, sensors, resampling)")


if __name__ == "__main__":
    main()

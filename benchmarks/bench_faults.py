"""Sensor faults injected into real drives: MAE during the fault, whether and how fast it was
flagged, and the monitor's false alarms on the clean drives.

Trains every observer on the training split of a log (default: the ME227 passenger-car runs,
which have wheel speeds; fitting also fits the input monitor's limits,
:mod:`sideslip.signals.monitor_fit`), then injects one fault at a time into the middle 10 s of
every test block and reports, per fault and observer, over the scored samples (usable
reference, moving) of the fault windows:

* MAE without and with the fault, and the share the observer flagged invalid;
* the input monitor's share (any fault bit), the share after the first 2 s of each window,
  and the detection delay (from the window's first scored sample to its first flagged one;
  median and largest over the windows flagged at all, and how many never were);
* the MAE over the flagged samples, beside the EKF's over the same samples (with the fault),
  their ratio, and the share of the observer's errors there within its ±1σ (σ coverage).

Above the table: the monitor's false alarms on the clean drives, episodes (flags less than
1 s apart count as one) per hour of moving (> 3 m/s) driving, on the test blocks (held out
from the limits' fit) and on all blocks; the wheel-speed redundancy checks (yaw_rate,
wheel_scale) apart from the others. ``--observers ekf-dbm`` gives the monitor's figures alone
in a minute.

    python benchmarks/bench_faults.py [--data ../shared/data/me227-2021] [--preset paper]
    python benchmarks/bench_faults.py --sim paper      # the simulated paper set instead
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import sideslip.io as sio
from sideslip.evaluation import TEST, split_recordings
from sideslip.observers import Monitored, make_observer
from sideslip.observers.monitoring import FLAGGED_SIGMA_FACTOR, WIDENING_BITS
from sideslip.signals import Recording, runs, usable_reference
from sideslip.signals.derived import MIN_SPEED_MPS, vehicle_speed
from sideslip.signals.monitor import FILLED, FLAG_NAMES, WHEEL_SCALE, YAW_RATE
from sideslip.vehicle import get_vehicle

Inject = Callable[[Recording, np.ndarray], Recording]

FAULTS: dict[str, Inject] = {
    "wheel RL frozen": lambda r, m: _set(r, "wheel_speed_rl_mps", m,
                                         lambda v: np.full_like(v, v[0])),
    "wheel FL drops to 0": lambda r, m: _set(r, "wheel_speed_fl_mps", m, lambda v: 0 * v),
    "wheel RL scale +3 %": lambda r, m: _set(r, "wheel_speed_rl_mps", m, lambda v: 1.03 * v),
    "ay spike +40 m/s² (5 samples)": lambda r, m: _set(r, "ay_mps2", m, _spike),
    "ay bias step +2 m/s²": lambda r, m: _set(r, "ay_mps2", m, lambda v: v + 2.0),
    "yaw-rate bias +0.05 rad/s": lambda r, m: _set(r, "yaw_rate_radps", m, lambda v: v + 0.05),
    "yaw-rate bias +0.02 rad/s": lambda r, m: _set(r, "yaw_rate_radps", m, lambda v: v + 0.02),
    "steering offset +2°": lambda r, m: _set(r, "steer_angle_rad", m,
                                             lambda v: v + np.radians(2.0)),
}
#: The monitor's bits that are sensor faults (not the reader's interpolation).
FAULT_BITS = sum(FLAG_NAMES)
NEW_BITS = YAW_RATE | WHEEL_SCALE
#: Seconds after a window's start from which its "after" share counts.
AFTER_S = 2.0
#: Flags of the clean drive closer than this are one false-alarm episode, s.
EPISODE_GAP_S = 1.0


def _spike(v: np.ndarray) -> np.ndarray:
    out = v.copy()
    out[len(v) // 2:len(v) // 2 + 5] += 40.0
    return out


def _set(rec: Recording, name: str, mask: np.ndarray, fn: Callable[[np.ndarray], np.ndarray]
         ) -> Recording:
    if name not in rec:
        return rec
    v = np.array(rec[name])
    for a, b in runs(mask):
        v[a:b] = fn(v[a:b])
    return rec.with_channels(**{name: v})


def fault_windows(rs) -> np.ndarray:  # noqa: ANN001
    """Middle 10 s of every test block."""
    m = np.zeros(len(rs.recording), dtype=bool)
    rate = rs.recording.meta.rate_hz
    for bid in np.flatnonzero(rs.block_part == TEST):
        idx = np.flatnonzero(rs.block == bid)
        mid = idx[len(idx) // 2]
        m[max(idx[0], mid - int(5 * rate)):min(idx[-1], mid + int(5 * rate))] = True
    return m


def test_blocks(rs) -> np.ndarray:  # noqa: ANN001
    """Samples of the test blocks."""
    return (rs.block >= 0) & (rs.block_part[np.maximum(rs.block, 0)] == TEST)


def episodes(flagged: np.ndarray, rate_hz: float) -> int:
    """Runs of ``flagged`` samples, those less than :data:`EPISODE_GAP_S` apart as one."""
    n, last = 0, -np.inf
    for a, b in runs(flagged):
        if a - last > EPISODE_GAP_S * rate_hz:
            n += 1
        last = b
    return n


def window_detection(flagged: list[np.ndarray], windows: list[np.ndarray],
                     scored: list[np.ndarray], rate_hz: float
                     ) -> tuple[float, float, list[float], int]:
    """(share flagged, share flagged after AFTER_S, delays of the windows flagged, windows
    never flagged) over the scored samples of the fault windows."""
    hit = tot = hit_a = tot_a = never = 0
    delays: list[float] = []
    for f, w, s in zip(flagged, windows, scored, strict=True):
        for a, b in runs(w):
            sel = s[a:b]
            if not sel.any():
                continue
            seg = f[a:b]
            hit += int(seg[sel].sum())
            tot += int(sel.sum())
            late = sel.copy()
            late[:int(AFTER_S * rate_hz)] = False
            hit_a += int(seg[late].sum())
            tot_a += int(late.sum())
            first = int(np.argmax(sel))
            idx = np.flatnonzero(seg & sel)
            if idx.size:
                delays.append((idx[0] - first) / rate_hz)
            else:
                never += 1
    return hit / max(tot, 1), hit_a / max(tot_a, 1), delays, never


def main() -> None:  # noqa: PLR0915
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"
                                          / "me227-2021"))
    ap.add_argument("--sim", default=None, help="a simulated data-set preset (quick, paper) "
                                                "instead of --data")
    ap.add_argument("--vehicle", default=None)
    ap.add_argument("--preset", default="paper", help="training preset of the learned observers")
    ap.add_argument("--observers", default="kinematic,ekf-dbm,hybrid-mlp,hybrid-gru,hybrid-tcn")
    a = ap.parse_args()
    t0 = time.perf_counter()
    if a.sim:
        from sideslip.sim import load_or_build

        recs, source = load_or_build(a.sim, 0), f"simulated {a.sim} set (seed 0)"
    else:
        recs, source = sio.load(a.data), a.data
    vehicle = get_vehicle(a.vehicle or recs[0].meta.vehicle)
    sp = split_recordings(recs)
    rate = sp.recordings[0].recording.meta.rate_hz
    windows = [fault_windows(rs) for rs in sp.recordings]
    scored = [usable_reference(rs.recording) for rs in sp.recordings]
    moving = [vehicle_speed(rs.recording, vehicle) > MIN_SPEED_MPS for rs in sp.recordings]
    tests = [test_blocks(rs) for rs in sp.recordings]
    sel = [w & s for w, s in zip(windows, scored, strict=True)]
    faulty = {f: [inject(rs.recording, w) for rs, w in zip(sp.recordings, windows, strict=True)]
              for f, inject in FAULTS.items()}
    names = a.observers.split(",")
    if "ekf-dbm" not in names:
        names.append("ekf-dbm")
    results = {}
    monitor_note = ""
    for name in names:
        kw = {"preset": a.preset, "progress": False} if name.startswith("hybrid") else {}
        obs = Monitored(make_observer(name, vehicle, **kw).fit(sp.train, sp.validation))
        monitor_note = obs.monitor_thresholds.note
        clean = [obs.estimate(rs.recording) for rs in sp.recordings]
        results[name] = {"clean": clean,
                         **{f: [obs.estimate(r) for r in faulty[f]] for f in FAULTS}}
    bits = [e.diagnostics["input_faults"].astype(np.int64) & ~FILLED
            for e in results[names[0]]["clean"]]
    hours_test = sum(int((t & m).sum()) for t, m in zip(tests, moving, strict=True)) / rate / 3600
    hours_all = sum(int(m.sum()) for m in moving) / rate / 3600

    def alarms(mask: int, where: list[np.ndarray]) -> int:
        return sum(episodes(((b & mask) != 0) & w, rate) for b, w in zip(bits, where,
                                                                         strict=True))

    old = FAULT_BITS & ~NEW_BITS
    print(f"data {source}: {sum(int(w.sum()) for w in windows)} fault-window samples (middle "
          f"10 s of every test block), {sum(int(s.sum()) for s in sel)} of them scored; "
          f"vehicle {vehicle.name}")
    print(f"input monitor: {monitor_note}")
    print(f"false alarms of the monitor on the clean drives, episodes per hour of moving "
          f"driving: wheel-speed redundancy checks (yaw_rate, wheel_scale) "
          f"{alarms(NEW_BITS, tests)} in {hours_test:.2f} h of test blocks "
          f"({alarms(NEW_BITS, tests) / max(hours_test, 1e-9):.1f}/h), "
          f"{alarms(NEW_BITS, moving)} in {hours_all:.2f} h of all blocks "
          f"({alarms(NEW_BITS, moving) / max(hours_all, 1e-9):.1f}/h), of them yaw_rate alone "
          f"{alarms(YAW_RATE, tests)} ({alarms(YAW_RATE, tests) / max(hours_test, 1e-9):.1f}/h) "
          f"and {alarms(YAW_RATE, moving)} ({alarms(YAW_RATE, moving) / max(hours_all, 1e-9):.1f}"
          f"/h); the other checks "
          f"{alarms(old, tests)} ({alarms(old, tests) / max(hours_test, 1e-9):.1f}/h) and "
          f"{alarms(old, moving)} ({alarms(old, moving) / max(hours_all, 1e-9):.1f}/h)")
    print("| fault | observer | MAE clean (mrad) | MAE with fault (mrad) | flagged invalid | "
          "monitor flagged | after 2 s | delay median / max (s; never) | MAE flagged (mrad) | "
          "EKF MAE flagged (mrad) | ratio | within ±1σ (flagged) | σ not widened |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    recs_ = [rs.recording for rs in sp.recordings]

    def mae(ests: list, masks: list[np.ndarray]) -> float:  # noqa: ANN001
        e = np.concatenate([(est.beta_rad - r["beta_ref_rad"])[m]
                            for est, r, m in zip(ests, recs_, masks, strict=True)])
        return float(np.mean(np.abs(e)) * 1e3) if e.size else float("nan")

    def coverage(ests: list, masks: list[np.ndarray], widened: bool = True) -> float:  # noqa: ANN001
        """Share of the errors within ±1σ; ``widened=False``: σ as calibrated (without the
        factor a substituting observer applies on flagged samples)."""
        hit = []
        for est, r, m in zip(ests, recs_, masks, strict=True):
            if est.sigma_rad is None:
                continue
            sig = est.sigma_rad
            if not widened and "substituted_inputs" in est.diagnostics:
                bits = est.diagnostics["input_faults"].astype(np.int64)
                sig = np.where(bits & WIDENING_BITS, sig / FLAGGED_SIGMA_FACTOR, sig)
            hit.append(np.abs(est.beta_rad - r["beta_ref_rad"])[m] <= sig[m])
        c = np.concatenate(hit) if hit else np.empty(0)
        return float(np.mean(c)) if c.size else float("nan")

    for fault in FAULTS:
        for name in a.observers.split(","):
            ests = results[name][fault]
            invalid = [~e.valid for e in ests]
            mon = [(e.diagnostics["input_faults"].astype(np.int64) & FAULT_BITS) != 0
                   for e in ests]
            share_inv = float(np.mean(np.concatenate([i[s] for i, s in zip(invalid, sel,
                                                                             strict=True)])))
            share, after, delays, never = window_detection(mon, windows, scored, rate)
            flagged = [i & s for i, s in zip(invalid, sel, strict=True)]
            d = (f"{np.median(delays):.2f} / {max(delays):.2f}; {never}" if delays
                 else f"– ; {never}")
            print(f"| {fault} | {name} | {mae(results[name]['clean'], sel):.2f} | "
                  f"{mae(ests, sel):.2f} | {share_inv * 100:.0f} % | {share * 100:.0f} % | "
                  f"{after * 100:.0f} % | {d} | {mae(ests, flagged):.2f} | "
                  f"{mae(results['ekf-dbm'][fault], flagged):.2f} | "
                  f"{mae(ests, flagged) / mae(results['ekf-dbm'][fault], flagged):.2f} | "
                  f"{coverage(ests, flagged):.2f} | {coverage(ests, flagged, False):.2f} |")
    print(f"took {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

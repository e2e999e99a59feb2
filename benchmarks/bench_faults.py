"""Sensor faults injected into real drives: MAE during the fault and whether it was flagged.

Trains every observer on the training split of a log (default: the ME227 passenger-car runs,
which have wheel speeds), then injects one fault at a time into the middle 10 s of every test
block and reports, per fault and observer: MAE over the fault windows without and with the
fault, the share of fault-window samples flagged invalid, and the share of samples flagged
outside any fault window (false alarms of the clean drive).

    python benchmarks/bench_faults.py [--data ../shared/data/me227-2021] [--preset paper]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import sideslip.io as sio
from sideslip.evaluation import TEST, split_recordings
from sideslip.observers import Monitored, make_observer
from sideslip.signals import Recording, usable_reference

FAULTS = {
    "wheel RL frozen": lambda r, m: _set(r, "wheel_speed_rl_mps", m,
                                         lambda v: np.full_like(v, v[0])),
    "wheel FL drops to 0": lambda r, m: _set(r, "wheel_speed_fl_mps", m, lambda v: 0 * v),
    "ay spike +40 m/s² (5 samples)": lambda r, m: _set(r, "ay_mps2", m, _spike),
    "ay bias step +2 m/s²": lambda r, m: _set(r, "ay_mps2", m, lambda v: v + 2.0),
    "yaw-rate bias +0.05 rad/s": lambda r, m: _set(r, "yaw_rate_radps", m, lambda v: v + 0.05),
    "steering offset +2°": lambda r, m: _set(r, "steer_angle_rad", m,
                                             lambda v: v + np.radians(2.0)),
}


def _spike(v: np.ndarray) -> np.ndarray:
    out = v.copy()
    out[len(v) // 2:len(v) // 2 + 5] += 40.0
    return out


def _set(rec: Recording, name: str, mask: np.ndarray, fn) -> Recording:  # noqa: ANN001
    if name not in rec:
        return rec
    v = np.array(rec[name])
    for a, b in _runs(mask):
        v[a:b] = fn(v[a:b])
    return rec.with_channels(**{name: v})


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    from sideslip.signals import runs

    return runs(mask)


def fault_windows(rs) -> np.ndarray:  # noqa: ANN001
    """Middle 10 s of every test block."""
    m = np.zeros(len(rs.recording), dtype=bool)
    rate = rs.recording.meta.rate_hz
    for bid in np.flatnonzero(rs.block_part == TEST):
        idx = np.flatnonzero(rs.block == bid)
        mid = idx[len(idx) // 2]
        m[max(idx[0], mid - int(5 * rate)):min(idx[-1], mid + int(5 * rate))] = True
    return m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"
                                          / "me227-2021"))
    ap.add_argument("--vehicle", default=None)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--observers", default="kinematic,ekf-dbm,hybrid-mlp,hybrid-gru,hybrid-tcn")
    a = ap.parse_args()
    recs = sio.load(a.data)
    vehicle = a.vehicle or recs[0].meta.vehicle
    sp = split_recordings(recs)
    windows = [fault_windows(rs) for rs in sp.recordings]
    scored = [usable_reference(rs.recording) for rs in sp.recordings]
    rows = []
    for name in a.observers.split(","):
        kw = {"preset": a.preset, "progress": False} if name.startswith("hybrid") else {}
        obs = Monitored(make_observer(name, vehicle, **kw).fit(sp.train, sp.validation))
        clean = [obs.estimate(rs.recording) for rs in sp.recordings]

        def mae(ests, recs_, sel_list):  # noqa: ANN001, ANN202
            e = np.concatenate([(est.beta_rad - r["beta_ref_rad"])[s]
                                for est, r, s in zip(ests, recs_, sel_list, strict=True)])
            return float(np.mean(np.abs(e)) * 1e3)

        sel = [w & s for w, s in zip(windows, scored, strict=True)]
        outside = [~w & s for w, s in zip(windows, scored, strict=True)]
        base = mae(clean, [rs.recording for rs in sp.recordings], sel)
        false_alarm = float(np.mean(np.concatenate([~e.valid[o] for e, o in
                                                    zip(clean, outside, strict=True)])))
        for fault, inject in FAULTS.items():
            faulty = [inject(rs.recording, w) for rs, w in zip(sp.recordings, windows,
                                                               strict=True)]
            ests = [obs.estimate(r) for r in faulty]
            flagged = float(np.mean(np.concatenate([~e.valid[s] for e, s in
                                                    zip(ests, sel, strict=True)])))
            flagged_clean = float(np.mean(np.concatenate([~e.valid[s] for e, s in
                                                          zip(clean, sel, strict=True)])))
            rows.append((fault, name, base, mae(ests, faulty, sel), flagged, flagged_clean,
                         false_alarm))
    print(f"data {a.data}: {sum(int(w.sum()) for w in windows)} fault-window samples "
          f"(middle 10 s of every test block)")
    print("| fault | observer | MAE clean (mrad) | MAE with fault (mrad) | flagged in fault | "
          "flagged same windows clean | flagged outside (clean) |")
    print("|---|---|---|---|---|---|---|")
    for fault, name, base, m, fl, flc, fa in rows:
        print(f"| {fault} | {name} | {base:.2f} | {m:.2f} | {fl * 100:.0f} % | {flc * 100:.0f} % "
              f"| {fa * 100:.1f} % |")


if __name__ == "__main__":
    main()

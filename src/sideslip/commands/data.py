"""The data commands: ``info``, ``simulate``, ``plot-dataset`` and ``identify``."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SideslipError
from ..observers import observer_names
from ..signals.recording import Recording
from .common import Log, cannot_run, collecting_warnings, quiet, read_logs, vehicle_for


# ---------------------------------------------------------------------------------- info
def data_summary(path: str | Path, mapping: str | None) -> list[str]:
    """Lines summarising a log or folder: duration, rates, channels, speed, |ay|, β ranges,
    and which observers can run on it (for each that cannot, what it lacks)."""
    from ..signals.derived import vehicle_speed
    from ..signals.schema import CHANNELS
    from ..units import mps2_to_g, rad_to_deg

    recs = read_logs(path, mapping, None, rate_hz=None, calibrate=False)
    total = sum(r.duration_s for r in recs)
    n = sum(len(r) for r in recs)
    rates = sorted({r.meta.rate_hz for r in recs})
    lines = [f"{path}: {len(recs)} recording(s), {total:.1f} s, {n} samples at "
             f"{', '.join(f'{x:g}' for x in rates)} Hz"]
    chans = sorted({c for r in recs for c in r.names})
    lines.append("channels: " + ", ".join(c for c in CHANNELS if c in chans))
    wheel = all(r.has_wheel_speeds for r in recs)
    lines.append("wheel speeds: " + ("yes (fl, fr, rl, rr)" if wheel else "no"))
    srcs = sorted({r.meta.speed_source for r in recs if r.meta.speed_source})
    if srcs:
        lines.append("speed_mps source: " + "; ".join(srcs))
    veh = sorted({r.meta.vehicle for r in recs if r.meta.vehicle})
    if veh:
        lines.append("vehicle preset: " + ", ".join(veh))

    def rng(vals: list[np.ndarray]) -> tuple[float, float]:
        v = np.concatenate(vals)
        return float(np.nanmin(v)), float(np.nanmax(v))

    try:
        lo, hi = rng([vehicle_speed(r) for r in recs])
        lines.append(f"speed: {lo:.1f} to {hi:.1f} m/s ({lo * 3.6:.0f} to {hi * 3.6:.0f} km/h)")
    except SideslipError:
        pass
    if all("ay_mps2" in r for r in recs):
        ay = np.concatenate([np.abs(r["ay_mps2"]) for r in recs])
        lines.append(f"|ay|: max {mps2_to_g(ay.max()):.2f} g, 99th percentile "
                     f"{mps2_to_g(np.percentile(ay, 99)):.2f} g, median "
                     f"{mps2_to_g(np.median(ay)):.2f} g")
    if all("beta_ref_rad" in r for r in recs):
        lo, hi = rng([r["beta_ref_rad"] for r in recs])
        lines.append(f"beta_ref: {rad_to_deg(lo):.1f} to {rad_to_deg(hi):.1f} deg")
    # readers of logs whose signals each have their own time base (MDF, CAN, ROS 2) record
    # each signal's rate before they aligned them
    for rates_hz in sorted({dict(r.meta.extra).get("signal_rates_hz", "") for r in recs} - {""})[:3]:
        lines.append("signal rates as logged: " + ", ".join(
            f"{ch} {hz} Hz" for ch, _, hz in (x.partition("=") for x in rates_hz.split(";"))))
    lines += observer_lines(recs)
    notes = sorted({note for r in recs for note in r.meta.notes})
    lines += [f"note: {note}" for note in notes[:10]]
    if len(recs) > 1:
        for r in recs[:40]:
            lines.append(f"  {r.meta.name}: {r.duration_s:.1f} s at {r.meta.rate_hz:g} Hz"
                         + (f", scenario {r.meta.scenario}" if r.meta.scenario else ""))
        if len(recs) > 40:
            lines.append(f"  … and {len(recs) - 40} more")
    return lines


def observer_lines(recordings: list[Recording]) -> list[str]:
    """Which registered observers can run on every recording (learned ones: be trained on
    them), and for each that cannot, the channels it lacks."""
    can, cannot = [], []
    for name in observer_names():
        why = cannot_run(name, recordings)
        if why is not None:
            cannot.append(why)
        else:
            can.append(name)
    return ["observers that can run on this log: " + (", ".join(can) or "none")] + cannot


# ---------------------------------------------------------------------------------- simulate
@dataclass(frozen=True)
class Simulated:
    """What ``sideslip simulate`` wrote."""

    path: Path
    n_recordings: int
    n_samples: int
    duration_h: float
    elapsed_s: float


def simulate(preset: str = "paper", seed: int = 0, out_dir: str | Path = "data/simulated", *,
             repeat: int = 1, log: Log = quiet) -> Simulated:
    """Build the simulated twin of the paper's data set and write it as canonical Parquet
    into ``out_dir/<preset>-seed<seed>``; with ``repeat`` K > 1, K data sets of the seeds
    ``seed`` … ``seed + K − 1`` into one folder ``out_dir/<preset>-seed<seed>-x<K>`` (files
    and manifest of each prefixed ``s<seed>_``): a K× larger simulated fleet, built and
    written one seed at a time, so memory holds one data set, not K."""
    from .. import sim

    if repeat < 1:
        raise ConfigError(f"--repeat must be at least 1, got {repeat}")
    t0 = time.perf_counter()
    folder = Path(out_dir) / (f"{preset}-seed{seed}" if repeat == 1
                              else f"{preset}-seed{seed}-x{repeat}")
    n_rec = n_samples = 0
    duration_s = 0.0
    def build(s: int) -> list[Recording]:
        return collecting_warnings(lambda: sim.build_dataset(preset, seed=s, progress=True),
                                   log, "")

    for s in range(seed, seed + repeat):
        recs = build(s)
        sim.write_dataset(recs, folder, prefix="" if repeat == 1 else f"s{s:03d}_")
        n_rec += len(recs)
        n_samples += sum(len(r) for r in recs)
        duration_s += sum(r.duration_s for r in recs)
        if repeat > 1:
            log(f"seed {s}: {len(recs)} recordings written ({s - seed + 1}/{repeat})")
    return Simulated(folder, n_rec, n_samples, duration_s / 3600, time.perf_counter() - t0)


def plot_dataset(path: str | Path, mapping: str | None, out_dir: str | Path) -> list[Path]:
    """Friction circle (paper Fig. 3) and β histogram (Fig. 4) of a data set into
    ``out_dir``."""
    from ..report.dataset_plots import plot_dataset as plot

    return plot(read_logs(path, mapping, None), Path(out_dir))


# ---------------------------------------------------------------------------------- identify
@dataclass(frozen=True)
class Identified:
    """What ``sideslip identify`` found and wrote."""

    path: Path
    lines: list[str]


def identify(path: str | Path, *, out_path: str | Path, mapping: str | None = None,
             vehicle: str | None = None) -> Identified:
    """Identify the vehicle's parameters from a log (no reference sensor needed), starting
    from ``vehicle`` (preset or TOML; default: the one the log names), and write the
    identified vehicle as TOML to ``out_path``."""
    from ..identify import identify_vehicle

    recs = read_logs(path, mapping, vehicle, calibrate=False)  # the angle as logged
    found = identify_vehicle(recs, vehicle_for(recs, vehicle))
    out = Path(out_path)
    found.vehicle.to_toml(out)
    return Identified(out, list(found.lines()))

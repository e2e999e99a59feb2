"""What the ``sideslip`` commands do, as library calls (the command line only parses).

One function per command: it reads the logs, resolves the vehicle, runs the observers through
the library and returns what the command prints (or writes files). Progress goes to a ``log``
callable. Heavy modules (torch, the simulator, matplotlib, onnx) are imported by the
function that needs them.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .errors import ConfigError, SideslipError, VehicleError
from .evaluation.benchmark import BenchmarkResult
from .evaluation.protocol import EvaluationResult, ProtocolConfig
from .evaluation.selection import TuneResult
from .evaluation.split import SplitConfig
from .observers import (
    Monitored,
    Observer,
    check_compatible,
    load_observer,
    make_observer,
    observer_config,
    observer_names,
    observer_traits,
)
from .signals.derived import MIN_SPEED_MPS
from .signals.recording import Recording
from .signals.schema import OBSERVER_RATE_HZ
from .vehicle.presets import VehicleParams, get_vehicle

Log = Callable[[str], None]


def _quiet(message: str) -> None:
    """A ``log`` that drops the message."""


# ---------------------------------------------------------------------------------- shared
def read_logs(path: str | Path, mapping: str | None, vehicle: str | None,
              rate_hz: float | None = OBSERVER_RATE_HZ,
              interpolate_nan_s: float = 0.0) -> list[Recording]:
    """The recordings of a log or folder, resampled to ``rate_hz`` (None: the native rate)."""
    from . import io as sio

    kw: dict[str, Any] = {"mapping": mapping, "vehicle": vehicle,
                          "interpolate_nan_s": interpolate_nan_s}
    if rate_hz is None:
        return sio.read(path, **kw)
    return sio.load(path, rate_hz=rate_hz, **kw)


def vehicle_for(recordings: Sequence[Recording], vehicle: str | None) -> VehicleParams:
    """The vehicle named by ``vehicle`` (preset or TOML), else the one the logs name."""
    if vehicle:
        return get_vehicle(vehicle)
    names = sorted({r.meta.vehicle for r in recordings if r.meta.vehicle})
    if len(names) == 1:
        return get_vehicle(names[0])
    if not names:
        raise VehicleError("the log does not say which vehicle it is: pass --vehicle PRESET or "
                           "--vehicle FILE.toml")
    raise VehicleError(f"the logs are from several vehicles ({', '.join(names)}); evaluate them "
                       "separately or pass --vehicle")


def protocol_config(split_by: str = "blocks", block_s: float = 30.0, seed: int = 0,
                    min_speed_mps: float = MIN_SPEED_MPS) -> ProtocolConfig:
    """The evaluation protocol with a split by ``"blocks"`` of ``block_s`` or by ``"files"``."""
    method: Literal["blocks", "files"] = "files" if split_by == "files" else "blocks"
    return ProtocolConfig(split=SplitConfig(method=method, block_s=block_s, seed=seed),
                          min_speed_mps=min_speed_mps)


def _trained(model: str | Path, recordings: Sequence[Recording],
             vehicle: str | None) -> Observer:
    """A trained artifact, checked against every recording (the vehicle strictly unless one
    was named)."""
    obs = load_observer(model)
    for r in recordings:
        check_compatible(obs, r, vehicle_strict=vehicle is None)
    return obs


def _write_json(path: str | Path, document: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(document, indent=2, default=float))


def _collecting_warnings(build: Callable[[], list[Recording]],
                         log: Log, prefix: str) -> list[Recording]:
    """``build()``, logging each warning it raised as ``{prefix}note: message``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        recs = build()
    for w in caught:
        log(f"{prefix}note: {w.message}")
    return recs


# ---------------------------------------------------------------------------------- info
def data_summary(path: str | Path, mapping: str | None) -> list[str]:
    """Lines summarising a log or folder: duration, rates, channels, speed, |ay|, β ranges."""
    from .signals.derived import vehicle_speed
    from .signals.schema import CHANNELS
    from .units import mps2_to_g, rad_to_deg

    recs = read_logs(path, mapping, None, rate_hz=None)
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
    notes = sorted({note for r in recs for note in r.meta.notes})
    lines += [f"note: {note}" for note in notes[:10]]
    if len(recs) > 1:
        for r in recs[:40]:
            lines.append(f"  {r.meta.name}: {r.duration_s:.1f} s at {r.meta.rate_hz:g} Hz"
                         + (f", scenario {r.meta.scenario}" if r.meta.scenario else ""))
        if len(recs) > 40:
            lines.append(f"  … and {len(recs) - 40} more")
    return lines


# ---------------------------------------------------------------------------------- evaluate
def evaluate(path: str | Path, *, observer_name: str | None = None, model: str | None = None,
             vehicle: str | None = None, mapping: str | None = None, part: str = "test",
             split_by: str = "blocks", block_s: float = 30.0, seed: int = 0,
             min_speed_mps: float = MIN_SPEED_MPS, preset: str = "paper",
             json_path: str | None = None, log: Log = _quiet) -> EvaluationResult:
    """Score an observer (fitted on the train split here, or a trained ``model`` on the test
    split it was trained with) on a log with the evaluation protocol; write the result as
    JSON to ``json_path`` if given."""
    from .evaluation.protocol import run_protocol

    if (observer_name is None) == (model is None):
        raise ConfigError("give exactly one of --observer NAME or --model FILE")
    recs = read_logs(path, mapping, vehicle)
    cfg = protocol_config(split_by, block_s, seed, min_speed_mps)
    if model is not None:
        obs = _trained(model, recs, vehicle)
        fit = False
        stored = obs.training_info.get("split")
        if stored:  # the test split of the same protocol the model was trained with
            cfg = ProtocolConfig(split=SplitConfig.from_dict(stored), min_speed_mps=min_speed_mps)
    else:
        assert observer_name is not None
        obs = make_observer(observer_name, vehicle_for(recs, vehicle),
                            **observer_config(observer_name, preset))
        fit = True
        if part == "all" and obs.needs_fit:
            raise ConfigError(f"--split all scores training samples too: not allowed for "
                              f"{observer_name}, which learns from data")
    res = run_protocol(obs, recs, config=cfg, part=part, fit=fit, data=str(path), log=log)
    if json_path:
        _write_json(json_path, res.to_dict())
    return res


# ---------------------------------------------------------------------------------- train
@dataclass(frozen=True)
class Trained:
    """What ``sideslip train`` did."""

    path: Path
    fit_s: float
    description: dict[str, Any]


def train(path: str | Path, *, observer_name: str, out_path: str | Path,
          vehicle: str | None = None, mapping: str | None = None, preset: str = "paper",
          split_by: str = "blocks", block_s: float = 30.0, seed: int = 0,
          log: Log = _quiet) -> Trained:
    """Fit an observer on the train split of ``path`` and write a model artifact (with the
    data, split and counts it was trained with)."""
    from .evaluation.split import split_recordings

    recs = read_logs(path, mapping, vehicle)
    cfg = protocol_config(split_by, block_s, seed)
    sp = split_recordings(recs, cfg.split)
    obs = make_observer(observer_name, vehicle_for(recs, vehicle),
                        **observer_config(observer_name, preset))
    counts = sp.counts()
    log(f"training {observer_name} on {counts['train']} samples "
        f"({counts['validation']} validation, {counts['test']} test held out)")
    t0 = time.perf_counter()
    obs.fit(sp.train, sp.validation)
    fit_s = time.perf_counter() - t0
    training = {"data": str(path), "split": cfg.split.to_dict(), "counts": counts,
                "fit_s": fit_s, "preset": preset}
    return Trained(obs.save(out_path, training=training), fit_s, obs.describe())


# ---------------------------------------------------------------------------------- estimate
@dataclass(frozen=True)
class Estimated:
    """What ``sideslip estimate`` wrote."""

    path: Path
    n_samples: int
    n_recordings: int
    n_flagged_invalid: int


def estimate(path: str | Path, *, out_path: str | Path, model: str | None = None,
             observer_name: str | None = None, vehicle: str | None = None,
             mapping: str | None = None) -> Estimated:
    """Run a trained ``model`` or a physics observer over a log (no reference needed) and
    write β̂, σ and validity (monitored, as the evaluation scores them)."""
    from .io.estimates import write_estimates

    if (observer_name is None) == (model is None):
        raise ConfigError("give exactly one of --model FILE or --observer NAME")
    recs = read_logs(path, mapping, vehicle)
    if model is not None:
        obs = _trained(model, recs, vehicle)
    else:
        assert observer_name is not None
        obs = make_observer(observer_name, vehicle_for(recs, vehicle))
        if obs.needs_fit:
            raise ConfigError(f"{observer_name} must be trained first: sideslip train "
                              f"--observer {observer_name} DATA --out MODEL, then --model MODEL")
    monitored = Monitored(obs)
    ests = [monitored.estimate(r) for r in recs]
    p = write_estimates(recs, ests, out_path)
    flagged = 0
    for e in ests:
        assert e.valid is not None
        flagged += int(np.count_nonzero(~e.valid))
    return Estimated(p, sum(len(e) for e in ests), len(recs), flagged)


# ---------------------------------------------------------------------------------- tune
def tune(path: str | Path, *, observer_name: str = "hybrid-mlp", grid_spec: str | None = None,
         vehicle: str | None = None, mapping: str | None = None, preset: str = "paper",
         backend: str = "sequential", storage: str | None = None,
         study_name: str | None = None, n_trials: int | None = None, seed: int = 0,
         json_path: str | None = None, log: Log = _quiet) -> TuneResult:
    """Grid search over layer sizes on the validation part of the training split of ``path``
    (the test split is not used); write every trial as JSON to ``json_path`` if given."""
    from .evaluation.selection import grid_search, parse_grid
    from .evaluation.split import split_recordings

    recs = read_logs(path, mapping, vehicle)
    sp = split_recordings(recs, protocol_config(seed=seed).split)
    res = grid_search(sp.train, sp.validation, parse_grid(grid_spec) if grid_spec else None,
                      vehicle=vehicle_for(recs, vehicle), observer=observer_name,
                      base_config={"preset": preset}, backend=backend, storage=storage,
                      study_name=study_name, n_trials=n_trials, log=log)
    if json_path:
        _write_json(json_path, res.to_dict())
    return res


# ---------------------------------------------------------------------------------- export
def export(model: str | Path, out_path: str | Path, *, dtype: str = "float32",
           validity: bool = True, sequence: bool = False, opset: int = 17) -> Path:
    """Export a trained learned observer as an ONNX graph (raw SI measurements in)."""
    from .export import export_onnx

    return export_onnx(load_observer(model), Path(out_path), dtype=dtype, validity=validity,
                       sequence=sequence, opset=opset)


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
             log: Log = _quiet) -> Simulated:
    """Build the simulated twin of the paper's data set and write it as canonical Parquet
    into ``out_dir/<preset>-seed<seed>``."""
    from . import sim

    t0 = time.perf_counter()
    recs = _collecting_warnings(lambda: sim.build_dataset(preset, seed=seed, progress=True),
                                log, "")
    p = sim.write_dataset(recs, Path(out_dir) / f"{preset}-seed{seed}")
    return Simulated(p, len(recs), sum(len(r) for r in recs),
                     sum(r.duration_s for r in recs) / 3600, time.perf_counter() - t0)


def plot_dataset(path: str | Path, mapping: str | None, out_dir: str | Path) -> list[Path]:
    """Friction circle (paper Fig. 3) and β histogram (Fig. 4) of a data set into
    ``out_dir``."""
    from .report.dataset_plots import plot_dataset as plot

    return plot(read_logs(path, mapping, None), Path(out_dir))


# ---------------------------------------------------------------------------------- benchmark
@dataclass(frozen=True)
class BenchmarkRun:
    """What ``sideslip benchmark`` computed and wrote."""

    result: BenchmarkResult
    paths: dict[str, Path]
    elapsed_s: float


def benchmark(preset: str = "paper", *, data_path: str | None = None, vehicle: str | None = None,
              mapping: str | None = None, seed: int = 0,
              observers: Sequence[str] | None = None,
              out_dir: str | None = None, cache_dir: str | None = None,
              log: Log = _quiet) -> BenchmarkRun:
    """Re-run the paper's experiment end to end (on the simulated twin, or on the logs at
    ``data_path``) and write its report (tables, figures, results.json). ``observers``:
    names of registered observers (default: all)."""
    from .evaluation.benchmark import BenchmarkConfig, run_benchmark
    from .report.document import write_report

    t_start = time.perf_counter()
    names = observer_names() if observers is None else tuple(observers)
    if data_path is None:
        from . import sim

        cache = Path(cache_dir or os.environ.get("SIDESLIP_CACHE",
                                                 str(Path.home() / ".cache" / "sideslip")))
        log(f"[data] simulated twin, preset {preset}, seed {seed} (cache {cache})")
        recs = _collecting_warnings(lambda: sim.load_or_build(preset, seed, cache), log,
                                    "[data] ")
        veh = get_vehicle(vehicle or recs[0].meta.vehicle or "stadtpilot-a6")
        info = {"source": f"simulated twin of the paper's data set (preset {preset}, seed {seed})"}
        default_out = f"report-{preset}"
    else:
        recs = read_logs(data_path, mapping, vehicle)
        veh = vehicle_for(recs, vehicle)
        info = {"source": str(data_path)}
        default_out = f"report-{Path(data_path).name}"
    n = sum(len(r) for r in recs)
    scale = 1.0 if preset == "paper" else 0.1
    est = sum(observer_traits(o).cost_s_per_sample for o in names) * n * 0.8 * scale
    log(f"[data] {len(recs)} recordings, {n} samples; estimated run time "
        f"{(est + 30) / 60:.0f} min on one core")
    cfg = BenchmarkConfig(preset=preset, observers=names,
                          protocol=ProtocolConfig(split=SplitConfig(seed=seed)))
    res = run_benchmark(recs, veh, cfg, log=log, data_info=info)
    paths = write_report(res, Path(out_dir or default_out))
    return BenchmarkRun(res, paths, time.perf_counter() - t_start)

"""The ``benchmark`` command: the paper's experiment end to end, report included."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..evaluation.benchmark import BenchmarkResult
from ..evaluation.protocol import ProtocolConfig
from ..evaluation.seeds import default_seeds, observer_seeds
from ..evaluation.split import SplitConfig
from ..observers import observer_names
from ..signals.recording import Recording
from ..vehicle.presets import VehicleParams, get_vehicle
from .common import (
    Log,
    cache_root,
    calibrated,
    collecting_warnings,
    quiet,
    read_logs,
    vehicle_for,
)


@dataclass(frozen=True)
class BenchmarkRun:
    """What ``sideslip benchmark`` computed and wrote."""

    result: BenchmarkResult
    paths: dict[str, Path]
    elapsed_s: float
    #: The run time estimated before the fits (:func:`~..evaluation.runtime.estimate_s`).
    estimated_s: float = float("nan")
    #: Processes the fits ran in, and how many fits there were.
    jobs: int = 1
    n_fits: int = 0
    #: Peak resident memory, MB: of the largest process, and a bound on all together
    #: (this process + ``jobs`` × the largest worker).
    peak_rss_mb: float = float("nan")
    total_rss_mb: float = float("nan")


def benchmark_recordings(preset: str, data_path: str | None, mapping: str | None,
                         vehicle: str | None, seed: int, cache_dir: str | None,
                         log: Log = quiet
                         ) -> tuple[list[Recording], VehicleParams, dict[str, str], str]:
    """The data of a benchmark run: (recordings calibrated for the vehicle, the vehicle, a
    description of the source, the default report folder) — the simulated twin of preset
    ``preset`` and seed ``seed`` (cached in :func:`~.common.cache_root`) or the logs at
    ``data_path``."""
    if data_path is None:
        from .. import sim

        cache = cache_root(cache_dir)
        log(f"[data] simulated twin, preset {preset}, seed {seed} (cache {cache})")
        recs = collecting_warnings(lambda: sim.load_or_build(preset, seed, cache), log,
                                   "[data] ")
        veh = get_vehicle(vehicle or recs[0].meta.vehicle or "stadtpilot-a6")
        return (calibrated(recs, veh), veh,
                {"source": f"simulated twin of the paper's data set (preset {preset}, seed "
                           f"{seed})"}, f"report-{preset}")
    recs = read_logs(data_path, mapping, vehicle)
    return (recs, vehicle_for(recs, vehicle), {"source": str(data_path)},
            f"report-{Path(data_path).name}")


def benchmark(preset: str = "paper", *, data_path: str | None = None, vehicle: str | None = None,
              mapping: str | None = None, seed: int = 0, split_seed: int | None = None,
              observers: Sequence[str] | None = None,
              out_dir: str | None = None, cache_dir: str | None = None,
              train_path: str | None = None, train_mapping: str | None = None,
              inputs: Sequence[str] | None = None, n_seeds: int | None = None,
              split_by: str = "blocks", jobs: int | None = None,
              log: Log = quiet) -> BenchmarkRun:
    """Re-run the paper's experiment end to end (on the simulated twin, or on the logs at
    ``data_path``) and write its report (tables, figures, results.json). ``observers``:
    names of registered observers (default: all). ``train_path``: fit every observer on all
    of these logs (read with ``train_mapping``, default ``mapping``) and score all of the
    data instead of its test split. ``inputs``: the input channels of the learned
    observers. ``n_seeds``: each learned observer is trained with the seeds 0…N−1 and
    reported as the median over them with the range (physics observers run once; None:
    :func:`~..evaluation.seeds.default_seeds`). ``seed`` seeds the simulated data set,
    ``split_seed`` the split (None: ``seed``). ``jobs``: the fits run in that many processes
    (None: the cores), with the results of one.
    ``split_by="files"``: **unseen drives** — whole recordings held out
    (:func:`~..evaluation.split.held_out_drives`: the test fraction of the drives,
    stratified by max |ay|, seeded by ``seed``), every observer fitted on the others and
    scored on every sample of the held-out ones, in blocks for the scenarios."""
    from ..evaluation.benchmark import BenchmarkConfig, run_benchmark
    from ..evaluation.runtime import DataSize, calibrate_s, estimate_s, peak_rss_mb
    from ..report.document import write_report

    t_start = time.perf_counter()
    calib = calibrate_s()  # this machine's speed, before this run's own work starts
    names = observer_names() if observers is None else tuple(observers)
    split_seed = seed if split_seed is None else split_seed
    n_seeds = default_seeds(preset, data_path) if n_seeds is None else n_seeds
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    recs, veh, info, default_out = benchmark_recordings(preset, data_path, mapping, vehicle,
                                                        seed, cache_dir, log)
    train = None
    if split_by not in ("blocks", "files"):
        raise ConfigError(f"--split-by must be blocks or files, got {split_by!r}")
    if split_by == "files":
        from ..evaluation.split import held_out_drives

        if train_path is not None:
            raise ConfigError("--split-by files holds out whole drives of the data; --train "
                              "names the training drives itself: give one of them")
        train, recs = held_out_drives(recs, SplitConfig(seed=split_seed))
        what = (f"the other {len(train)} drives of {info['source']} (whole drives held out: "
                f"split by files, seed {split_seed}, stratified by max |ay|)")
        info = {"source": f"{len(recs)} held-out drives of {info['source']} "
                          f"({', '.join(r.meta.name for r in recs)})", "train_source": what}
        log(f"[data] unseen drives: {len(recs)} of {len(recs) + len(train)} recordings held "
            f"out whole ({', '.join(r.meta.name for r in recs)}); every observer is fitted "
            "on the others")
    elif train_path is not None:
        train = calibrated(read_logs(train_path, train_mapping or mapping, vehicle), veh)
        info = {"source": f"{info['source']} (all of it scored; trained on {train_path})",
                "train_source": str(train_path)}
        log(f"[data] training data {train_path}: {len(train)} recordings, "
            f"{sum(len(r) for r in train)} samples (all for training and validation); "
            f"scored data {data_path or 'the simulated twin'}: all of it")
    n = sum(len(r) for r in recs)
    n_train = sum(len(r) for r in train or ())
    split_cfg = SplitConfig(seed=split_seed)
    size = DataSize.planned(n if train is None else n_train, 0 if train is None else n,
                            test_fraction=split_cfg.test_fraction,
                            validation_fraction=split_cfg.validation_fraction)
    fits = [(o, s) for o in names for s in observer_seeds(o, n_seeds) or (None,)]
    est = estimate_s([o for o, _ in fits], size, preset, jobs, calib)
    data_info: dict[str, Any] = {**info, "run_time": {
        "calibration_s": calib, "estimated_s": est, "jobs": jobs, "preset": preset}}
    log(f"[data] {len(recs)} recordings, {n} samples; {len(fits)} fits (learned observers: "
        f"{n_seeds} training seed{'s' if n_seeds > 1 else ''} each) in {min(jobs, len(fits))} "
        f"process(es): estimated run time {est / 60:.1f} min (this machine's calibration "
        f"{calib * 1e3:.1f} ms)")
    cfg = BenchmarkConfig(preset=preset, observers=names,
                          protocol=ProtocolConfig(split=split_cfg),
                          inputs=None if inputs is None else tuple(inputs), n_seeds=n_seeds)
    res = run_benchmark(recs, veh, cfg, log=log, data_info=data_info, train=train, jobs=jobs)
    paths = write_report(res, Path(out_dir or default_out))
    own, child = peak_rss_mb()
    used = min(jobs, len(fits))
    return BenchmarkRun(res, paths, time.perf_counter() - t_start, est, used, len(fits),
                        max(own, child), own + (used * child if used > 1 else 0.0))

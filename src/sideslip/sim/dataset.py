"""The data-set builder: the paper's data set, simulated (paper Section III).

Preset ``paper``: 20 600 s at 50 Hz ≈ 1.03 M samples (5.7 h), about four fifths city driving
(mostly dry, some wet) and one fifth test-track maneuvers on dry, wet and snow; ``quick``: 900 s
(45 000 samples, < 5 % of it) for tests and demos. Every recording is labelled with its scenario
and µ and is a pure function of (preset, seed, package version).
"""

from __future__ import annotations

import json
import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SimulationError
from ..files import atomic_folder
from ..signals.derived import MIN_SPEED_MPS, usable_reference
from ..signals.recording import Recording, RecordingMeta
from ..units import G_MPS2
from ..vehicle.dynamics import PlantParams
from .integrate import TRUTH_COLUMNS, SimResult, simulate
from .scenarios import MU_DRY, MU_SNOW, MU_WET, TRACK_MANEUVERS, Scenario, city
from .sensors import IN_CAR_RATE_HZ, SensorConfig, measure

log = logging.getLogger(__name__)

VEHICLE = "stadtpilot-a6"


@dataclass(frozen=True)
class DatasetPreset:
    """Size and composition of a simulated data set."""

    name: str
    total_s: float
    city_share: float
    city_run_s: tuple[float, float]
    track_run_s: tuple[float, float]
    #: Probabilities of dry, wet and snow for city and test-track runs.
    city_weather: tuple[float, float, float] = (0.85, 0.15, 0.0)
    track_weather: tuple[float, float, float] = (0.5, 0.3, 0.2)


DATASET_PRESETS: dict[str, DatasetPreset] = {
    "paper": DatasetPreset("paper", 20600.0, 0.80, (150.0, 300.0), (60.0, 150.0)),
    "quick": DatasetPreset("quick", 900.0, 0.40, (180.0, 180.0), (60.0, 60.0),
                           track_weather=(0.6, 0.25, 0.15)),
}

_MUS = (MU_DRY, MU_WET, MU_SNOW)


def _package_version() -> str:
    from .. import __version__

    return __version__


Job = tuple[Callable[..., Scenario], str, float, float]  # generator, label, duration, µ


def plan_scenarios(preset: str = "paper", seed: int = 0) -> list[Scenario]:
    """The scenarios of a preset, deterministic by ``seed``."""
    return [_make_scenario(job, seed, i, 0) for i, job in enumerate(_plan_jobs(preset, seed))]


def _plan_jobs(preset: str, seed: int) -> list[Job]:
    """What to simulate: (generator, label, duration, µ) per run."""
    if preset not in DATASET_PRESETS:
        raise ConfigError(f"unknown data-set preset {preset!r}; use one of "
                          f"{', '.join(DATASET_PRESETS)}")
    cfg = DATASET_PRESETS[preset]
    plan_rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x51DE]))
    jobs: list[Job] = []
    city_total = cfg.total_s * cfg.city_share
    t = 0.0
    lo, hi = cfg.city_run_s
    while t < city_total - 1.0:
        dur = float(plan_rng.uniform(lo, hi))
        remaining = city_total - t
        if remaining < dur + lo:  # no room for another full run: end with one or two
            dur = remaining if remaining <= hi else remaining / 2.0
        mu = _MUS[int(plan_rng.choice(3, p=cfg.city_weather))]
        jobs.append((city, "city", dur, mu))
        t += dur
    track_total = cfg.total_s - city_total
    for label, (gen, share) in TRACK_MANEUVERS.items():
        budget = track_total * share / sum(s for _, s in TRACK_MANEUVERS.values())
        used = 0.0
        while used < budget - 1.0:
            dur = float(plan_rng.uniform(*cfg.track_run_s))
            dur = budget - used if budget - used < dur + 30.0 else dur
            mu = _MUS[int(plan_rng.choice(3, p=cfg.track_weather))]
            jobs.append((gen, label, dur, mu))
            used += dur
    return jobs


def _make_scenario(job: Job, seed: int, index: int, attempt: int) -> Scenario:
    """Scenario ``index`` of a plan; ``attempt`` > 0 re-draws it (a repeated test run)."""
    gen, label, dur, mu = job
    dur = round(dur * IN_CAR_RATE_HZ) / IN_CAR_RATE_HZ  # whole in-car samples
    name = f"sim-{index:03d}-{label}-mu{mu:.1f}" + (f"-r{attempt}" if attempt else "")
    ss = np.random.SeedSequence([int(seed), 0x51DE, index, attempt])
    return gen(np.random.default_rng(ss), dur, mu, name)


#: A run whose |β| passes this (a spin the driver could not catch) ends 1 s before, like an
#: aborted test run; the paper's data stay within about ±18°.
SPIN_ABORT_BETA_RAD = math.radians(25.0)
MIN_RUN_S = 30.0
#: How often a run that spun within ``MIN_RUN_S`` is tried (re-drawn) before it is dropped.
MAX_ATTEMPTS = 4


def _spun_early(r: SimResult) -> bool:
    assert r.truth is not None
    cut = spin_abort_index(r.truth)
    return cut is not None and cut < MIN_RUN_S * 100.0


def spin_abort_index(truth: np.ndarray) -> int | None:
    """Row (100 Hz) where a run is cut because the car spun, or None.

    A spin is |β| > :data:`SPIN_ABORT_BETA_RAD` while moving faster than
    :data:`~sideslip.signals.derived.MIN_SPEED_MPS` (at standstill β is undefined)."""
    vx = truth[:, TRUTH_COLUMNS.index("vx_mps")]
    vy = truth[:, TRUTH_COLUMNS.index("vy_mps")]
    spun = np.flatnonzero((np.abs(np.arctan2(vy, np.abs(vx))) > SPIN_ABORT_BETA_RAD)
                          & (np.hypot(vx, vy) > MIN_SPEED_MPS))
    return max(int(spun[0]) - 100, 0) if spun.size else None


def _recording(res: SimResult, plant: PlantParams, sensors: SensorConfig, seed: int,
               index: int, preset: str, truth: np.ndarray) -> Recording:
    s = res.scenario
    meta = RecordingMeta(
        name=s.name, source=f"simulator (sideslip.sim, preset {preset}, seed {seed})",
        vehicle=VEHICLE, rate_hz=IN_CAR_RATE_HZ, scenario=s.label, mu=float(s.mu),
        extra=tuple(sorted({"group": s.group, "preset": preset, "seed": str(seed),
                            "sensors": "ideal" if sensors.is_ideal else "realistic",
                            "package_version": _package_version()}.items())))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E45, index]))
    if len(truth) < len(res.truth):  # type: ignore[arg-type]
        meta = meta.with_note(f"run aborted at t={len(truth) / 100.0:.1f} s: the car spun "
                              f"(|β| > {math.degrees(SPIN_ABORT_BETA_RAD):.0f}° 1 s later)")
    return measure(truth, plant, sensors, rng, meta)


def build_dataset(preset: str = "paper", seed: int = 0, progress: bool = False, *,
                  sensors: SensorConfig | None = None, plant: PlantParams | None = None
                  ) -> list[Recording]:
    """Simulate a data set: one :class:`Recording` (50 Hz, in-car + reference) per scenario.

    Scenarios that fail the integrator's watchdog are dropped with a warning naming them
    (:class:`sideslip.errors.SimulationError` text); if all fail, that error is raised.
    """
    import numba

    plant = plant or PlantParams()
    sensors = sensors or SensorConfig()
    jobs = _plan_jobs(preset, seed)
    scenarios = [_make_scenario(job, seed, i, 0) for i, job in enumerate(jobs)]
    # longest first and dynamic scheduling: the cores finish together
    order = sorted(range(len(scenarios)), key=lambda i: -scenarios[i].duration_s)
    n_chunks = 8 if progress and len(scenarios) >= 16 else 1
    chunks = [order[k::n_chunks] for k in range(n_chunks)]
    results: dict[int, SimResult] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        from ..progress import bar_disable

        bar = tqdm(total=round(sum(s.duration_s for s in scenarios)), unit="s sim",
                   desc=f"simulating {preset}", disable=bar_disable())
    numba.set_parallel_chunksize(1)
    try:
        for chunk in chunks:
            for i, r in zip(chunk, simulate([scenarios[i] for i in chunk], plant), strict=True):
                results[i] = r
            if bar is not None:
                bar.update(round(sum(scenarios[i].duration_s for i in chunk)))
    finally:
        numba.set_parallel_chunksize(0)
        if bar is not None:
            bar.close()
    # a run in which the car spins within its first 30 s is repeated (re-drawn), as a test
    # driver would; later spins end the run there (spin_abort_index)
    for attempt in range(1, MAX_ATTEMPTS):
        redo = [i for i, r in results.items() if r.ok and _spun_early(r)]
        if not redo:
            break
        again = [_make_scenario(jobs[i], seed, i, attempt) for i in redo]
        numba.set_parallel_chunksize(1)
        try:
            for i, r in zip(redo, simulate(again, plant), strict=True):
                results[i] = r
        finally:
            numba.set_parallel_chunksize(0)
    recs: list[Recording] = []
    errors: list[SimulationError] = []
    for i in range(len(scenarios)):
        r = results[i]
        if not r.ok:
            assert r.error is not None
            errors.append(r.error)
            warnings.warn(str(r.error), RuntimeWarning, stacklevel=2)
            continue
        assert r.truth is not None
        truth = r.truth
        cut = spin_abort_index(truth)
        if cut is not None:
            if cut < MIN_RUN_S * 100.0:
                warnings.warn(f"scenario {r.scenario.name!r} dropped: the car spun after "
                              f"{cut / 100.0:.1f} s in {MAX_ATTEMPTS} attempts", RuntimeWarning,
                              stacklevel=2)
                continue
            truth = truth[:cut]
        recs.append(_recording(r, plant, sensors, seed, i, preset, truth))
    if not recs:
        raise SimulationError(f"every scenario of preset {preset!r} failed; first: {errors[0]}")
    return recs


def _manifest(recordings: list[Recording], files: list[str]) -> dict[str, object]:
    extra = dict(recordings[0].meta.extra) if recordings else {}
    by: dict[str, dict[str, float]] = {}
    for r in recordings:
        d = by.setdefault(r.meta.scenario, {"recordings": 0, "samples": 0})
        d["recordings"] += 1
        d["samples"] += len(r)
    return {
        "format": "sideslip-simulated-dataset-1",
        "preset": extra.get("preset", ""), "seed": extra.get("seed", ""),
        "package_version": extra.get("package_version", _package_version()),
        "vehicle": VEHICLE, "rate_hz": IN_CAR_RATE_HZ,
        "n_recordings": len(recordings), "n_samples": int(sum(len(r) for r in recordings)),
        "duration_s": float(sum(len(r) for r in recordings) / IN_CAR_RATE_HZ),
        "scenarios": by,
        "files": files,
    }


def write_dataset(recordings: list[Recording], out_dir: str | Path, *,
                  prefix: str = "") -> Path:
    """Write canonical Parquet per recording (``<prefix><index>_<name>.parquet``) plus
    ``<prefix>manifest.json``; returns the folder. Several data sets (seeds) can share a
    folder under different prefixes: :func:`sideslip.io.read` reads it as one fleet."""
    from ..io import write_canonical

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [f"{prefix}{i:03d}_{r.meta.name}.parquet" for i, r in enumerate(recordings)]
    man = _manifest(list(recordings), files)
    for name, r in zip(files, recordings, strict=True):
        write_canonical(r, out / name)
    (out / f"{prefix}manifest.json").write_text(json.dumps(man, indent=2, sort_keys=True))
    return out


def read_dataset(folder: str | Path) -> list[Recording]:
    """Read a folder written by :func:`write_dataset` (in manifest order)."""
    from ..io import read_canonical

    d = Path(folder)
    man = json.loads((d / "manifest.json").read_text())
    return [read_canonical(d / f) for f in man["files"]]


def load_or_build(preset: str = "paper", seed: int = 0, cache_dir: str | Path | None = None,
                  progress: bool = False) -> list[Recording]:
    """The data set of (preset, seed) from ``cache_dir`` if cached there, else built and cached.

    The cache key includes the package version, so a new simulator never serves stale data.
    ``cache_dir`` None means ``~/.cache/sideslip/sim``.
    """
    base = Path(cache_dir) if cache_dir is not None else Path.home() / ".cache" / "sideslip" / "sim"
    folder = base / f"{preset}-seed{int(seed)}-v{_package_version()}"
    if (folder / "manifest.json").is_file():
        try:
            return read_dataset(folder)
        except (OSError, ValueError, KeyError) as e:  # a broken cache is rebuilt
            log.warning("cached data set %s unreadable (%s); rebuilding", folder, e)
    recs = build_dataset(preset, seed, progress=progress)
    with atomic_folder(folder) as tmp:
        write_dataset(recs, tmp)
    return recs


def dataset_summary(recordings: list[Recording]) -> dict[str, float]:
    """Counts and shares: samples, hours, share of |a| < 0.3 g, max |β| (moving:
    :func:`sideslip.signals.derived.usable_reference`)."""
    a = np.concatenate([np.hypot(r["ax_mps2"], r["ay_mps2"]) for r in recordings]) / G_MPS2
    b = np.concatenate([r["beta_ref_rad"][usable_reference(r)] for r in recordings])
    return {"n_samples": float(a.size), "hours": a.size / IN_CAR_RATE_HZ / 3600.0,
            "share_below_0p3g": float(np.mean(a < 0.3)), "max_abs_a_g": float(a.max()),
            "max_abs_beta_deg": float(math.degrees(np.max(np.abs(b))))}

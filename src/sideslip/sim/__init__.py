"""The simulated twin of the paper's test vehicle (Stadtpilot Audi A6): plant, drivers,
scenarios, sensors and the data-set builder.

Public API::

    build_dataset(preset="paper", seed=0, progress=False) -> list[Recording]
    write_dataset(recordings, out_dir) -> Path
    load_or_build(preset, seed, cache_dir) -> list[Recording]

Data flow: :mod:`.scenarios` (what the driver does) → :mod:`.integrate` (two-track plant of
:mod:`sideslip.vehicle.dynamics`, RK4 at 500 Hz, drivers of :mod:`.drivers` at 100 Hz) →
:mod:`.sensors` (in-car 50 Hz, reference 100 → 50 Hz) → :class:`sideslip.Recording`.
"""

from .dataset import (
    DATASET_PRESETS,
    DatasetPreset,
    build_dataset,
    dataset_summary,
    load_or_build,
    plan_scenarios,
    read_dataset,
    write_dataset,
)
from .drivers import DriverParams
from .integrate import TRUTH_COLUMNS, SimResult, simulate
from .scenarios import TRACK_MANEUVERS, Scenario
from .sensors import InertialErrors, SensorConfig, measure

__all__ = [
    "DATASET_PRESETS", "TRACK_MANEUVERS", "TRUTH_COLUMNS", "DatasetPreset", "DriverParams",
    "InertialErrors", "Scenario", "SensorConfig", "SimResult", "build_dataset",
    "dataset_summary", "load_or_build", "measure", "plan_scenarios", "read_dataset",
    "simulate", "write_dataset",
]

"""sideslip: vehicle side-slip angle estimation.

Implements Bou Ghosn, Nolte, Polack, de La Fortelle, "A Robust Hybrid Observer for Side-slip
Angle Estimation": the hybrid MLP observer, its baselines (kinematic bicycle, EKF on the dynamic
bicycle model, hybrid GRU) and the evaluation protocol, on simulated and real logs.

Data flow: sources (simulator, readers) -> :class:`Recording` -> observers -> training ->
evaluation -> report / CLI / export.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import (
    ArtifactError,
    ChannelMissingError,
    ConfigError,
    MappingError,
    NonFiniteError,
    NotFittedError,
    ReaderError,
    SideslipError,
    SignalError,
    SimulationError,
    TimeBaseError,
    UnitError,
    VehicleError,
)
from .evaluation import (
    EvaluationResult,
    ProtocolConfig,
    SplitConfig,
    error_stats,
    run_protocol,
    split_recordings,
)
from .frames import sideslip_from_velocity
from .observers import (
    Estimate,
    KinematicObserver,
    Observer,
    StepResult,
    kinematic_sideslip,
    load_observer,
    make_observer,
    observer_names,
)
from .signals import CHANNELS, Recording, RecordingMeta, validate
from .vehicle import PRESETS, VehicleParams, get_vehicle

__all__ = [
    "CHANNELS", "PRESETS", "ArtifactError", "ChannelMissingError", "ConfigError", "Estimate",
    "EvaluationResult", "KinematicObserver", "MappingError", "NonFiniteError", "NotFittedError",
    "Observer", "ProtocolConfig", "ReaderError", "Recording", "RecordingMeta", "SideslipError",
    "SignalError", "SimulationError", "SplitConfig", "StepResult", "TimeBaseError", "UnitError",
    "VehicleError", "VehicleParams", "__version__", "error_stats", "get_vehicle",
    "kinematic_sideslip", "load_observer", "make_observer", "observer_names", "read",
    "run_protocol", "sideslip_from_velocity", "split_recordings", "validate",
]


def read(path, **kwargs):  # noqa: ANN001, ANN201 - thin re-export, documented in io.read
    """Read any supported log into a list of recordings (see :func:`sideslip.io.read`)."""
    from .io import read as _read

    return _read(path, **kwargs)

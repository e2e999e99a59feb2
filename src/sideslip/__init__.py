"""sideslip: vehicle side-slip angle estimation.

Implements Bou Ghosn, Nolte, Polack, de La Fortelle, "A Robust Hybrid Observer for Side-slip
Angle Estimation": the hybrid MLP observer, its baselines (kinematic bicycle, EKF on the dynamic
bicycle model, hybrid GRU), a hybrid TCN correcting the EKF, and the evaluation protocol, on
simulated and real logs.

Data flow: sources (simulator, readers) -> :class:`Recording` -> observers (trained by the
``training`` leaf) -> evaluation -> report / CLI / export; see ``docs/architecture.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import lazy_exports

__version__ = "0.1.0"

# The public API, imported on first use (PEP 562): importing one light module of the package
# (``sideslip.errors``, the ONNX runtime ``sideslip.export.runtime``) must not pull in numba,
# scipy or torch.
_EXPORTS: dict[str, str] = {
    **{name: "sideslip.errors" for name in (
        "ArtifactError", "ChannelMissingError", "ConfigError", "MappingError", "NonFiniteError",
        "NotFittedError", "ReaderError", "SideslipError", "SignalError", "SimulationError",
        "TimeBaseError", "UnitError", "VehicleError")},
    **{name: "sideslip.evaluation" for name in (
        "EvaluationResult", "ProtocolConfig", "SplitConfig", "error_stats", "run_protocol",
        "split_recordings")},
    "sideslip_from_velocity": "sideslip.frames",
    **{name: "sideslip.observers" for name in (
        "Estimate", "KinematicObserver", "Monitored", "Observer", "StepResult",
        "kinematic_sideslip", "load_observer", "make_observer", "observer_names")},
    **{name: "sideslip.signals" for name in ("CHANNELS", "Recording", "RecordingMeta", "validate")},
    **{name: "sideslip.vehicle" for name in ("PRESETS", "VehicleParams", "get_vehicle")},
    **{name: "sideslip.io" for name in ("read", "load")},
}

__all__ = ["ArtifactError", "CHANNELS", "ChannelMissingError", "ConfigError", "Estimate",
    "EvaluationResult", "KinematicObserver", "MappingError", "Monitored", "NonFiniteError",
    "NotFittedError", "Observer", "PRESETS", "ProtocolConfig", "ReaderError", "Recording",
    "RecordingMeta", "SideslipError", "SignalError", "SimulationError", "SplitConfig",
    "StepResult", "TimeBaseError", "UnitError", "VehicleError", "VehicleParams", "__version__",
    "error_stats", "get_vehicle", "kinematic_sideslip", "load", "load_observer", "make_observer",
    "observer_names", "read", "run_protocol", "sideslip_from_velocity", "split_recordings",
    "validate"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


if TYPE_CHECKING:  # what the names are, for type checkers and IDEs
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
    from .io import load, read
    from .observers import (
        Estimate,
        KinematicObserver,
        Monitored,
        Observer,
        StepResult,
        kinematic_sideslip,
        load_observer,
        make_observer,
        observer_names,
    )
    from .signals import CHANNELS, Recording, RecordingMeta, validate
    from .vehicle import PRESETS, VehicleParams, get_vehicle

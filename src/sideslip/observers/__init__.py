"""Observers: the common interface, the monitoring wrapper, the registry, the kinematic model,
filters and learned observers."""

from .base import Estimate, Observer, StepResult, check_compatible
from .kinematic import KinematicObserver, kinematic_sideslip, kinematic_sideslip_for
from .monitoring import Monitored, input_faults, stream
from .registry import (
    ObserverTraits,
    load_observer,
    make_observer,
    missing_channels,
    observer_class,
    observer_config,
    observer_help,
    observer_label,
    observer_names,
    observer_traits,
    training_presets,
)

__all__ = [
    "Estimate", "KinematicObserver", "Monitored", "Observer", "ObserverTraits", "StepResult",
    "check_compatible", "input_faults", "kinematic_sideslip", "kinematic_sideslip_for",
    "load_observer", "make_observer", "missing_channels", "observer_class", "observer_config",
    "observer_help", "observer_label", "observer_names", "observer_traits", "stream", "training_presets",
]

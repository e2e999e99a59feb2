"""Observers: the common interface, the kinematic model, filters and learned observers."""

from .base import (
    Estimate,
    Observer,
    StepResult,
    load_observer,
    make_observer,
    observer_class,
    observer_names,
)
from .kinematic import KinematicObserver, kinematic_sideslip, kinematic_sideslip_for

__all__ = [
    "Estimate", "KinematicObserver", "Observer", "StepResult", "kinematic_sideslip",
    "kinematic_sideslip_for", "load_observer", "make_observer", "observer_class",
    "observer_names",
]

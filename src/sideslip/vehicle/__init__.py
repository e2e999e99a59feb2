"""Vehicle parameters, tire and dynamics models, and the steady-state steer angle
(:mod:`.steady_state`)."""

from .presets import PRESETS, VehicleParams, get_vehicle

__all__ = ["PRESETS", "VehicleParams", "get_vehicle"]

"""Vehicle parameters, tire and dynamics models."""

from .presets import PRESETS, VehicleParams, get_vehicle

__all__ = ["PRESETS", "VehicleParams", "get_vehicle"]

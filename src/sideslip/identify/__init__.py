"""Vehicle identification from logs without a reference sensor: steering zero offset,
understeer gradient and axle cornering stiffnesses, wheel-speed scale (see
:mod:`.identification`)."""

from .identification import Estimate, Identification, identify_vehicle

__all__ = ["Estimate", "Identification", "identify_vehicle"]

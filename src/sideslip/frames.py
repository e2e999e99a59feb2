"""ISO 8855 conventions and the definition of the side-slip angle.

Vehicle frame: x forward, y left, z up. Yaw rate positive counter-clockwise seen from above.
Steering angle positive to the left (a left turn gives positive yaw rate and positive ay).
The side-slip angle at the centre of gravity is

    β = atan2(vy, vx),

positive when the velocity vector points to the left of the x-axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def sideslip_from_velocity(vx_mps: ArrayLike, vy_mps: ArrayLike) -> NDArray[np.float64]:
    """β = atan2(vy, vx) at the CoG, rad (ISO 8855)."""
    return np.arctan2(np.asarray(vy_mps, dtype=np.float64), np.asarray(vx_mps, dtype=np.float64))


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to (-π, π]."""
    a = np.asarray(a, dtype=np.float64)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)

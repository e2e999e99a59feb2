"""Unit conversions: the only place where degrees, km/h and g exist.

Inside the package everything is SI (m, s, rad, N, kg). Readers convert at the boundary with
:func:`to_si`; the CLI and plots convert back for display with the named helpers.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import UnitError

#: Standard gravity, m/s² (ISO 80000-3).
G_MPS2 = 9.80665

DEG_PER_RAD = 180.0 / math.pi

# unit name -> (SI unit, factor): si = value * factor
_UNITS: dict[str, tuple[str, float]] = {
    # angles
    "rad": ("rad", 1.0),
    "deg": ("rad", math.pi / 180.0),
    "mrad": ("rad", 1e-3),
    # angular rates
    "rad/s": ("rad/s", 1.0),
    "deg/s": ("rad/s", math.pi / 180.0),
    # speeds
    "m/s": ("m/s", 1.0),
    "km/h": ("m/s", 1.0 / 3.6),
    "mph": ("m/s", 0.44704),
    # accelerations
    "m/s^2": ("m/s^2", 1.0),
    "g": ("m/s^2", G_MPS2),
    # time
    "s": ("s", 1.0),
    "ms": ("s", 1e-3),
    "us": ("s", 1e-6),
    # dimensionless
    "1": ("1", 1.0),
}

_ALIASES = {
    "radian": "rad", "radians": "rad", "degree": "deg", "degrees": "deg", "°": "deg",
    "rad/sec": "rad/s", "rps": "rad/s", "radps": "rad/s", "deg/sec": "deg/s", "°/s": "deg/s",
    "dps": "deg/s", "degps": "deg/s",
    "mps": "m/s", "m/sec": "m/s", "kph": "km/h", "kmh": "km/h", "km/hr": "km/h",
    "m/s2": "m/s^2", "m/s²": "m/s^2", "mps2": "m/s^2", "m/sec^2": "m/s^2",
    "sec": "s", "seconds": "s", "msec": "ms", "µs": "us",
    "": "1", "-": "1", "none": "1", "unitless": "1",
}


def canonical_unit(unit: str) -> str:
    """Return the package's spelling of ``unit`` or raise :class:`UnitError`."""
    u = unit.strip()
    u = _ALIASES.get(u.lower(), _ALIASES.get(u, u))
    if u not in _UNITS:
        known = ", ".join(sorted(_UNITS))
        raise UnitError(f"unknown unit {unit!r}; known units: {known}")
    return u


def si_unit(unit: str) -> str:
    """The SI unit that ``unit`` converts to (``"deg/s"`` -> ``"rad/s"``)."""
    return _UNITS[canonical_unit(unit)][0]


def units_for(si: str) -> list[str]:
    """The units (package spelling) that convert to the SI unit ``si``, in table order."""
    return [u for u, (s, _) in _UNITS.items() if s == si]


def factor_to_si(unit: str) -> float:
    """Multiplicative factor that converts a value in ``unit`` to its SI unit."""
    return _UNITS[canonical_unit(unit)][1]


def to_si(values: ArrayLike, unit: str, expected_si: str | None = None) -> NDArray[np.float64]:
    """Convert ``values`` given in ``unit`` to SI.

    ``expected_si`` guards against a mapping that declares, say, ``km/h`` for an angle.
    """
    u = canonical_unit(unit)
    si, factor = _UNITS[u]
    if expected_si is not None and si != expected_si:
        raise UnitError(f"unit {unit!r} converts to {si!r}, but this channel needs {expected_si!r}")
    return np.asarray(values, dtype=np.float64) * factor


def rad_to_deg(x: ArrayLike) -> NDArray[np.float64] | float:
    return np.asarray(x, dtype=np.float64) * DEG_PER_RAD


def deg_to_rad(x: ArrayLike) -> NDArray[np.float64] | float:
    return np.asarray(x, dtype=np.float64) / DEG_PER_RAD


def mps2_to_g(x: ArrayLike) -> NDArray[np.float64] | float:
    return np.asarray(x, dtype=np.float64) / G_MPS2


def g_to_mps2(x: ArrayLike) -> NDArray[np.float64] | float:
    return np.asarray(x, dtype=np.float64) * G_MPS2


def mps_to_kph(x: ArrayLike) -> NDArray[np.float64] | float:
    return np.asarray(x, dtype=np.float64) * 3.6


def rad_to_mrad(x: ArrayLike) -> NDArray[np.float64] | float:
    return np.asarray(x, dtype=np.float64) * 1e3

"""tanh, the one activation function of the compiled kernels.

:func:`tanh` is one name with two implementations, chosen by numba from the type of the
argument when the calling kernel is compiled:

* **float32** (training): the rational approximation that Eigen and XLA use for float32 — an
  odd 13th-order polynomial over an even 6th-order one on [−7.905, 7.905], the input clamped
  to that interval. Its absolute error against float64 tanh stays below 3e-7, the rounding
  level of float32 itself, so a float32 network loses nothing by it; it is plain arithmetic
  without a libm call, which the compiler vectorises.
* **float64** (inference): ``(1 − e)/(1 + e)`` with ``e = exp(−2|x|)``, the sign restored.
  Within 3e-16 of ``np.tanh`` in absolute terms (what the next layer of a network sees):
  inference in float64 keeps the float64 precision that the rational form would give away.

The two precisions differ on purpose: training works in float32 (its results only need
float32 accuracy, and must be reproducible bit for bit), inference in float64.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.extending import overload

#: Clamp bound of the float32 rational form (tanh(±7.905) is 1 in float32).
_CLAMP_F32 = np.float32(7.90531110763549805)


def tanh(x: float) -> float:
    """tanh(x) for a float32 or float64 scalar (see the module docstring for the two forms).

    Callable from compiled kernels (where numba picks the form by type) and from Python.
    """
    return float(_tanh_compiled(x))


def _tanh_f32(x):  # noqa: ANN001, ANN202 - compiled by numba through the overload
    x = min(max(x, -_CLAMP_F32), _CLAMP_F32)
    x2 = x * x
    p = x2 * np.float32(-2.76076847742355e-16) + np.float32(2.00018790482477e-13)
    p = x2 * p + np.float32(-8.60467152213735e-11)
    p = x2 * p + np.float32(5.12229709037114e-08)
    p = x2 * p + np.float32(1.48572235717979e-05)
    p = x2 * p + np.float32(6.37261928875436e-04)
    p = x2 * p + np.float32(4.89352455891786e-03)
    p = x * p
    q = x2 * np.float32(1.19825839466702e-06) + np.float32(1.18534705686654e-04)
    q = x2 * q + np.float32(2.26843463243900e-03)
    q = x2 * q + np.float32(4.89352518554385e-03)
    return p / q


def _tanh_f64(x):  # noqa: ANN001, ANN202 - compiled by numba through the overload
    e = math.exp(-2.0 * abs(x))
    t = (1.0 - e) / (1.0 + e)
    return t if x >= 0.0 else -t


@overload(tanh, jit_options={"error_model": "numpy"})
def _tanh_overload(x):  # noqa: ANN001, ANN202 - numba typing hook
    if isinstance(x, types.Float):
        return _tanh_f32 if x.bitwidth == 32 else _tanh_f64
    return None


@numba.njit(cache=True)
def _tanh_compiled(x):  # noqa: ANN001, ANN202 - numba kernel
    return tanh(x)

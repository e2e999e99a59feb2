"""The steady-state steer angle of the linear single-track model: the formula's one home.

In a steady turn of path curvature κ = r/v (ISO 8855 signs: δ, r, a_y positive to the left;
T. D. Gillespie, *Fundamentals of Vehicle Dynamics*, 1992, eq. 6-15)::

    δ_ss = δ_kin + K·a_y,      δ_kin = atan(L·r/v)   (or L·r/v, the small-angle form)

with the wheelbase L and the understeer gradient K = m/L·(l_r/C_f − l_f/C_r)
(:attr:`~sideslip.vehicle.presets.VehicleParams.understeer_gradient_rad_per_mps2`). The form
is an explicit argument: the small-angle L·r/v is what the linear model writes and what the
input monitor and the steering-scale check use; the exact kinematic angle atan(L·r/v) is what
identification uses, since L·r/v is 1 % too large already at L/R = 0.17 (a 16 m junction
turn), an error as large as the understeer term K·a_y there.

The functions are compiled (numba), callable from compiled code on scalars and from Python on
scalars or arrays alike; division follows IEEE 754 (v = 0 gives ±inf or NaN, no exception).
They are written in the order of operations their callers had (L·r first, then /v; δ − δ_kin
first, then − K·a_y), so that moving them here changed no result to the bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def kinematic_steer_rad(r_radps, v_mps, wheelbase_m, small_angle):  # noqa: ANN001, ANN201
    """Kinematic (Ackermann) steer angle of the path curvature r/v, rad: ``atan(L·r/v)``, or
    ``L·r/v`` where ``small_angle``. Scalars or arrays (r, v in rad/s and m/s; L in m)."""
    x = wheelbase_m * r_radps / v_mps
    return x if small_angle else np.arctan(x)


@njit(cache=True, error_model="numpy")
def steady_state_steer_rad(r_radps, v_mps, ay_mps2, wheelbase_m, understeer_rad_per_mps2,  # noqa: ANN001, ANN201
                           small_angle):
    """Steady-state road-wheel angle ``δ_ss = δ_kin(r/v) + K·a_y``, rad (module docstring);
    K in rad/(m/s²), a_y in m/s²."""
    return (kinematic_steer_rad(r_radps, v_mps, wheelbase_m, small_angle)
            + understeer_rad_per_mps2 * ay_mps2)


@njit(cache=True, error_model="numpy")
def steer_residual_rad(delta_rad, r_radps, v_mps, ay_mps2, wheelbase_m,  # noqa: ANN001, ANN201
                       understeer_rad_per_mps2, small_angle):
    """The road-wheel angle's departure from the steady state, ``δ − δ_kin(r/v) − K·a_y``,
    rad: a steering offset where the car drives steadily."""
    return (delta_rad - kinematic_steer_rad(r_radps, v_mps, wheelbase_m, small_angle)
            - understeer_rad_per_mps2 * ay_mps2)

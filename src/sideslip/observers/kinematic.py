"""The kinematic bicycle side-slip angle (paper, Section V-A, eq. 1): the one implementation.

    β_kin = atan( lr · tan δ / (lf + lr) )

with δ the front road-wheel angle and lf, lr the CoG-to-axle distances. It is exact for
rolling without lateral tire slip (low speed) and wrong at higher lateral acceleration, where
the tires' slip angles make β smaller (and eventually negative in a left turn).

What it neglects, for linear tires in a steady turn (small angles, L = lf + lr, axle
cornering stiffnesses Cf, Cr): the slip angles α_f = m·lr·ay/(L·Cf), α_r = m·lf·ay/(L·Cr)
turn δ = L/R + α_f − α_r and β = lr/R − α_r, so

    β_kin − β = (lr·α_f + lf·α_r) / L = m·ay/L² · (lr²/Cf + lf²/Cr)

(:func:`kinematic_sideslip_error`): the observer's own σ is this error with a floor for straight
driving (:attr:`KinematicObserver.SIGMA_STRAIGHT_RAD`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ..signals.monitor import FILLED, NONFINITE, STEERING
from ..signals.recording import Recording
from ..vehicle.presets import VehicleParams
from .base import Estimate, Observer, StepResult


@njit(cache=True)
def kinematic_sideslip_scalar(steer_angle_rad: float, lf_m: float, lr_m: float) -> float:
    """β_kin = atan(lr·tan δ / (lf + lr)) of one angle, rad (paper eq. 1): the formula's one
    home. Compiled, so that the EKF kernel calls the very same machine code as
    :func:`kinematic_sideslip` (batch and streaming then agree to the bit)."""
    return math.atan(lr_m * math.tan(steer_angle_rad) / (lf_m + lr_m))


@njit(cache=True)
def _kinematic_sideslip_into(d: np.ndarray, lf_m: float, lr_m: float, out: np.ndarray) -> None:
    for i in range(d.shape[0]):
        out[i] = kinematic_sideslip_scalar(d[i], lf_m, lr_m)


def kinematic_sideslip(steer_angle_rad: ArrayLike, lf_m: float, lr_m: float) -> NDArray[np.float64]:
    """β_kin = atan(lr·tan δ / (lf + lr)), rad (paper eq. 1). Works on scalars and arrays
    (any shape; a scalar gives a NumPy float64)."""
    d = np.asarray(steer_angle_rad, dtype=np.float64)
    flat = np.ascontiguousarray(d).reshape(-1)
    out = np.empty(flat.shape[0], dtype=np.float64)
    _kinematic_sideslip_into(flat, float(lf_m), float(lr_m), out)
    return out.reshape(d.shape)[()]


def kinematic_sideslip_for(vehicle: VehicleParams, steer_angle_rad: ArrayLike) -> NDArray[np.float64]:
    """:func:`kinematic_sideslip` with the geometry of ``vehicle``."""
    return kinematic_sideslip(steer_angle_rad, vehicle.lf_m, vehicle.lr_m)


def kinematic_error_gain(vehicle: VehicleParams) -> float:
    """(β_kin − β) / ay of a steady turn for linear tires, rad/(m/s²) (module docstring):
    m/L²·(lr²/Cf + lf²/Cr)."""
    v = vehicle
    return (v.mass_kg / v.wheelbase_m**2
            * (v.lr_m**2 / v.cornering_stiffness_front_npr
               + v.lf_m**2 / v.cornering_stiffness_rear_npr))


def kinematic_sideslip_error(vehicle: VehicleParams, ay_mps2: ArrayLike) -> NDArray[np.float64]:
    """β_kin − β of a steady turn at lateral acceleration ``ay_mps2`` for linear tires, rad:
    :func:`kinematic_error_gain` · ay."""
    return kinematic_error_gain(vehicle) * np.asarray(ay_mps2, dtype=np.float64)


class KinematicObserver(Observer):
    """β̂ = β_kin(δ). Needs only the steering angle; nothing to fit; stateless. Its own σ:
    √(σ_straight² + (β_kin − β)²) with the steady-state error of linear tires
    (:func:`kinematic_sideslip_error`, from ``ay_mps2`` where the log has it)."""

    #: σ of β_kin in straight driving (a steering zero error of ~0.2° and the reference
    #: sensor's alignment), rad.
    SIGMA_STRAIGHT_RAD: ClassVar[float] = 3e-3

    name = "kinematic"
    learns_from_data = False
    #: β_kin reads only δ: only a steering fault makes it invalid.
    monitor_bits = STEERING | NONFINITE | FILLED
    required_channels = ((("steer_angle_rad",),),)

    def __init__(self, vehicle: VehicleParams) -> None:
        super().__init__(vehicle)

    def input_channels(self) -> tuple[str, ...]:
        return ("steer_angle_rad",)

    def _describe(self) -> dict[str, Any]:
        """What β_kin uses: the formula, the channel, the vehicle's geometry and what its σ
        reads (nothing is fitted but the σ model)."""
        v = self.vehicle
        return {"formula": "β_kin = atan(l_r·tan δ / (l_f + l_r)) (paper eq. 1)",
                "uses": "the road-wheel angle steer_angle_rad and the vehicle's geometry; "
                        "ay_mps2 (where logged) and the speed enter its σ only",
                "params": {"lf_m": float(v.lf_m), "lr_m": float(v.lr_m)},
                "fit": {"tuned": False}}

    def _estimate(self, recording: Recording, faults: NDArray[np.int32]) -> Estimate:
        d = recording["steer_angle_rad"]
        beta = kinematic_sideslip_for(self.vehicle, d)
        ay = recording["ay_mps2"] if "ay_mps2" in recording else np.zeros(len(recording))
        return Estimate(recording.t_s, beta, self._own_sigma(ay), np.isfinite(beta),
                        observer=self.name)

    def _own_sigma(self, ay_mps2: ArrayLike) -> NDArray[np.float64]:
        return np.hypot(self.SIGMA_STRAIGHT_RAD, kinematic_sideslip_error(self.vehicle, ay_mps2))

    def _reset(self) -> None:
        self._gain = kinematic_error_gain(self.vehicle)

    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        v = self.vehicle
        b = kinematic_sideslip_scalar(float(sample["steer_angle_rad"]), v.lf_m, v.lr_m)
        # the batch path's own σ for one sample (math.hypot: the same correctly rounded value)
        own = math.hypot(self.SIGMA_STRAIGHT_RAD, self._gain * float(sample.get("ay_mps2", 0.0)))
        return StepResult(b, own, math.isfinite(b))

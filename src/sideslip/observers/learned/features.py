"""Features, targets and standardisation statistics of the learned observers (inference and
training alike: they live with the observers, training reads them through the observers).

Everything a network sees is computed here, in one place, for training and inference alike:

* :func:`kinematic_input` — β_kin(k) from :func:`sideslip.observers.kinematic.kinematic_sideslip`
  (paper eq. 1, the one implementation).
* :func:`kinematic_sideslip_rate` — β̇_kin, the side-slip rate of the kinematic single-track
  model fed to the hybrid GRU (Graber et al. 2019).
* :class:`Standardizer` — per-column mean / standard deviation, computed on the *training*
  split only (never on validation or test data), stored in model artifacts.
* :func:`training_mask` — which samples are trained on: a usable reference (finite, reference
  speed ≥ 3 m/s, :func:`sideslip.signals.derived.usable_reference`) and finite inputs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...signals.derived import MIN_SPEED_MPS, sample_speed, usable_reference, vehicle_speed
from ...signals.recording import Recording
from ...vehicle.presets import VehicleParams
from ..kinematic import kinematic_sideslip_for

FloatArray = NDArray[np.float64]

#: Speed below which β̇_kin uses this speed instead of the measured one, m/s (see
#: :func:`kinematic_sideslip_rate`).
RATE_MIN_SPEED_MPS = MIN_SPEED_MPS


def kinematic_input(rec: Recording, vehicle: VehicleParams) -> FloatArray:
    """β_kin(k) = atan(lr·tan δ_k / (lf + lr)), rad (paper eq. 1), per sample."""
    return kinematic_sideslip_for(vehicle, rec["steer_angle_rad"])


def kinematic_sideslip_rate(ax_mps2: FloatArray | float, ay_mps2: FloatArray | float,
                            yaw_rate_radps: FloatArray | float, speed_mps: FloatArray | float,
                            beta_rad: FloatArray | float, *,
                            min_speed_mps: float = RATE_MIN_SPEED_MPS,
                            small_angle: bool = False) -> FloatArray:
    """Side-slip rate of the single-track model, rad/s (Graber et al. 2019)::

        β̇ = (a_y cos β − a_x sin β) / v − ψ̇                (exact planar kinematics)
        β̇ ≈ (a_y − a_x β) / v − ψ̇                          (``small_angle``)

    with a_x, a_y the body-frame accelerations at the CoG, ψ̇ the yaw rate and v the speed.
    The formula divides by v: below ``min_speed_mps`` the speed is replaced by
    ``min_speed_mps`` (bounded input at standstill; such samples are neither trained on nor
    scored).
    """
    v = np.maximum(np.abs(np.asarray(speed_mps, dtype=np.float64)), min_speed_mps)
    b = np.asarray(beta_rad, dtype=np.float64)
    ax = np.asarray(ax_mps2, dtype=np.float64)
    ay = np.asarray(ay_mps2, dtype=np.float64)
    if small_angle:
        lateral = ay - ax * b
    else:
        lateral = ay * np.cos(b) - ax * np.sin(b)
    return lateral / v - np.asarray(yaw_rate_radps, dtype=np.float64)


def rate_input(rec: Recording, vehicle: VehicleParams, *, small_angle: bool = False,
               min_speed_mps: float = RATE_MIN_SPEED_MPS) -> FloatArray:
    """β̇_kin per sample of ``rec`` with β = β_kin(δ) and v = in-car vehicle speed."""
    return kinematic_sideslip_rate(rec["ax_mps2"], rec["ay_mps2"], rec["yaw_rate_radps"],
                                   vehicle_speed(rec, vehicle), kinematic_input(rec, vehicle),
                                   min_speed_mps=min_speed_mps, small_angle=small_angle)


def sample_rate_input(sample: Mapping[str, float], vehicle: VehicleParams, *,
                      small_angle: bool = False,
                      min_speed_mps: float = RATE_MIN_SPEED_MPS) -> float:
    """:func:`rate_input` for one streaming sample."""
    b = kinematic_sideslip_for(vehicle, sample["steer_angle_rad"])
    return float(kinematic_sideslip_rate(sample["ax_mps2"], sample["ay_mps2"],
                                         sample["yaw_rate_radps"],
                                         sample_speed(sample, vehicle), b,
                                         min_speed_mps=min_speed_mps, small_angle=small_angle))


def training_mask(rec: Recording, features: FloatArray,
                  min_speed_mps: float = MIN_SPEED_MPS) -> NDArray[np.bool_]:
    """Samples to train on: usable reference (speed ≥ ``min_speed_mps``) and finite features."""
    return usable_reference(rec, min_speed_mps) & np.all(np.isfinite(features), axis=1)


@dataclass(frozen=True)
class Standardizer:
    """x_s = (x − mean) / std per column; ``lo``/``hi``: range of x_s over the training data.

    Fitted on training samples only. ``std`` is floored at 1e-12·(1 + |mean|) so that a
    constant column (e.g. a wheel speed stuck in a short test log) standardises to 0 instead
    of dividing by zero.
    """

    mean: FloatArray
    std: FloatArray
    lo: FloatArray
    hi: FloatArray

    @classmethod
    def fit(cls, x: FloatArray) -> Standardizer:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            x = x[:, None]
        if x.shape[0] < 2:
            raise ConfigError(f"cannot compute standardisation statistics from {x.shape[0]} "
                              "training samples; need at least 2 (more training data, or a "
                              "lower min speed)")
        mean = x.mean(axis=0)
        std = x.std(axis=0)
        std = np.maximum(std, 1e-12 * (1.0 + np.abs(mean)))
        xs = (x - mean) / std
        return cls(mean, std, xs.min(axis=0), xs.max(axis=0))

    def transform(self, x: FloatArray) -> FloatArray:
        return (np.asarray(x, dtype=np.float64) - self.mean) / self.std

    def inverse(self, xs: FloatArray) -> FloatArray:
        return np.asarray(xs, dtype=np.float64) * self.std + self.mean

    def inside(self, xs: FloatArray, margin_sigma: float) -> NDArray[np.bool_]:
        """Rows of standardised ``xs`` within [lo − margin, hi + margin] in every column."""
        xs = np.atleast_2d(xs)
        return np.all((xs >= self.lo - margin_sigma) & (xs <= self.hi + margin_sigma)
                      & np.isfinite(xs), axis=1)

    def to_arrays(self, prefix: str) -> dict[str, FloatArray]:
        return {f"{prefix}.mean": self.mean, f"{prefix}.std": self.std,
                f"{prefix}.lo": self.lo, f"{prefix}.hi": self.hi}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, NDArray[np.floating]], prefix: str) -> Standardizer:
        return cls(*(np.asarray(arrays[f"{prefix}.{k}"], dtype=np.float64)
                     for k in ("mean", "std", "lo", "hi")))


def stack(parts: Sequence[FloatArray]) -> FloatArray:
    """Concatenate per-recording arrays along the first axis (empty-safe)."""
    return np.concatenate(parts, axis=0) if parts else np.empty((0,))

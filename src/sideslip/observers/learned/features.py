"""Features, targets and standardisation statistics of the learned observers (inference and
training alike: they live with the observers, training reads them through the observers).

Everything a network sees is computed here, in one place, for training and inference alike:

* :func:`kinematic_input` — β_kin(k) from :func:`sideslip.observers.kinematic.kinematic_sideslip`
  (paper eq. 1, the one implementation).
* :func:`input_speed`, :func:`input_speed_getter` — the in-car speed a learned observer
  reads: from its own input channels (the four wheel speeds where they are inputs, else
  ``speed_mps``), whatever else a log holds.
* :func:`kinematic_sideslip_rate` — β̇_kin, the side-slip rate of the kinematic single-track
  model fed to the hybrid GRU (Graber et al. 2019); without ``ax_mps2`` among the inputs its
  a_x term is dropped.
* :class:`Standardizer` — per-column mean / standard deviation, computed on the *training*
  split only (never on validation or test data), stored in model artifacts.
* :func:`training_mask` — which samples are trained on: a usable reference (finite, reference
  speed ≥ 3 m/s, :func:`sideslip.signals.derived.usable_reference`) and finite inputs.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...signals.derived import (
    MIN_SPEED_MPS,
    sample_speed,
    sample_speed_getter,
    usable_reference,
    vehicle_speed,
)
from ...signals.recording import Recording
from ...signals.schema import WHEEL_SPEEDS, speed_inputs
from ...vehicle.presets import VehicleParams
from ..kinematic import kinematic_sideslip_for

if TYPE_CHECKING:
    from ...training.stream import RunningMoments

FloatArray = NDArray[np.float64]

#: Speed below which β̇_kin uses this speed instead of the measured one, m/s (see
#: :func:`kinematic_sideslip_rate`).
RATE_MIN_SPEED_MPS = MIN_SPEED_MPS


def kinematic_input(rec: Recording, vehicle: VehicleParams) -> FloatArray:
    """β_kin(k) = atan(lr·tan δ_k / (lf + lr)), rad (paper eq. 1), per sample."""
    return kinematic_sideslip_for(vehicle, rec["steer_angle_rad"])


def input_speed(rec: Recording, channels: Sequence[str],
                vehicle: VehicleParams) -> FloatArray:
    """In-car speed, m/s, read from the input ``channels`` only: the vehicle's speed wheels
    (:func:`~sideslip.signals.derived.vehicle_speed`) where the four wheel speeds are inputs,
    else ``speed_mps`` (:func:`~sideslip.signals.schema.speed_inputs`; the
    ``speed_weights`` of the export description weight the same channels)."""
    if speed_inputs(channels) == WHEEL_SPEEDS:
        return vehicle_speed(rec, vehicle)
    return np.asarray(rec["speed_mps"])


def input_speed_getter(channels: Sequence[str],
                       vehicle: VehicleParams) -> Callable[[Mapping[str, float]], float]:
    """:func:`input_speed` for one streaming sample: a fast ``f(sample) -> speed`` (the same
    arithmetic, so the same bits)."""
    return sample_speed_getter(dict.fromkeys(channels, 0.0), vehicle)


def kinematic_sideslip_rate(ax_mps2: FloatArray | float | None, ay_mps2: FloatArray | float,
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

    ``ax_mps2=None`` (an observer without a_x among its inputs) drops the a_x term:
    β̇ ≈ a_y cos β / v − ψ̇ (``small_angle``: a_y / v − ψ̇). The term left out is
    a_x sin β / v, i.e. |a_x / a_y|·|tan β| of the a_y term: zero at constant speed, and with
    β = β_kin (a few hundredths of a radian in road driving) a few per cent of it where braking
    or accelerating as hard as cornering (|a_x| ≈ |a_y|). It is a function of the
    measurements the network does not see, so the network cannot learn it back; it adds input
    noise of that size.
    """
    v = np.maximum(np.abs(np.asarray(speed_mps, dtype=np.float64)), min_speed_mps)
    b = np.asarray(beta_rad, dtype=np.float64)
    ay = np.asarray(ay_mps2, dtype=np.float64)
    if ax_mps2 is None:
        lateral = ay if small_angle else ay * np.cos(b)
    else:
        ax = np.asarray(ax_mps2, dtype=np.float64)
        lateral = ay - ax * b if small_angle else ay * np.cos(b) - ax * np.sin(b)
    return lateral / v - np.asarray(yaw_rate_radps, dtype=np.float64)


def rate_input(rec: Recording, vehicle: VehicleParams, *, small_angle: bool = False,
               min_speed_mps: float = RATE_MIN_SPEED_MPS,
               channels: Sequence[str] | None = None) -> FloatArray:
    """β̇_kin per sample of ``rec`` with β = β_kin(δ) and v = in-car vehicle speed.

    ``channels``: the observer's inputs; a_x and the speed are read from them only
    (:func:`input_speed`; without ``ax_mps2`` the a_x term is dropped, see
    :func:`kinematic_sideslip_rate`). None: every channel of ``rec``."""
    ax: FloatArray | None
    if channels is None:
        ax, v = rec["ax_mps2"], vehicle_speed(rec, vehicle)
    else:
        ax = rec["ax_mps2"] if "ax_mps2" in channels else None
        v = input_speed(rec, channels, vehicle)
    return kinematic_sideslip_rate(ax, rec["ay_mps2"], rec["yaw_rate_radps"], v,
                                   kinematic_input(rec, vehicle),
                                   min_speed_mps=min_speed_mps, small_angle=small_angle)


def sample_rate_input(sample: Mapping[str, float], vehicle: VehicleParams, *,
                      small_angle: bool = False,
                      min_speed_mps: float = RATE_MIN_SPEED_MPS,
                      speed_mps: float | None = None, with_ax: bool = True) -> float:
    """:func:`rate_input` for one streaming sample; ``speed_mps``: its in-car speed where the
    caller has it (:func:`input_speed_getter`), ``with_ax=False``: without the a_x term."""
    b = kinematic_sideslip_for(vehicle, sample["steer_angle_rad"])
    v = sample_speed(sample, vehicle) if speed_mps is None else speed_mps
    return float(kinematic_sideslip_rate(sample["ax_mps2"] if with_ax else None,
                                         sample["ay_mps2"], sample["yaw_rate_radps"], v, b,
                                         min_speed_mps=min_speed_mps, small_angle=small_angle))


def training_mask(rec: Recording, features: FloatArray,
                  min_speed_mps: float = MIN_SPEED_MPS) -> NDArray[np.bool_]:
    """Samples to train on: usable reference (speed ≥ ``min_speed_mps``) and finite features."""
    return usable_reference(rec, min_speed_mps) & np.all(np.isfinite(features), axis=1)


#: A column's std is floored at this share of (1 + |mean|): a constant column (a wheel speed
#: stuck in a short test log) standardises to 0 instead of dividing by zero.
STD_FLOOR_REL = 1e-12


def floored_std(std: FloatArray, mean: FloatArray) -> FloatArray:
    """``std`` floored at :data:`STD_FLOOR_REL`·(1 + |``mean``|), column by column."""
    return np.maximum(std, STD_FLOOR_REL * (1.0 + np.abs(mean)))


def finite_inputs(xs: FloatArray) -> FloatArray:
    """The finite-input rule: standardised inputs with every NaN and ±inf set to 0 (the
    training mean) — what every network of the package is fed, in training, batch
    inference, streaming and the ONNX graphs (``nan_to_num``-equivalent nodes there)."""
    return np.nan_to_num(xs, nan=0.0, posinf=0.0, neginf=0.0)


@dataclass(frozen=True)
class Standardizer:
    """x_s = (x − mean) / std per column; ``lo``/``hi``: range of x_s over the training data.

    Fitted on training samples only; ``std`` floored by :func:`floored_std`.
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
        std = floored_std(x.std(axis=0), mean)
        xs = (x - mean) / std
        return cls(mean, std, xs.min(axis=0), xs.max(axis=0))

    @classmethod
    def from_moments(cls, moments: RunningMoments) -> Standardizer:
        """The statistics of :meth:`fit` from a first pass over rows that are not held
        (:class:`~sideslip.training.stream.RunningMoments`): the same mean, std and range up
        to rounding (the range maps the raw min/max, as x ↦ (x − mean)/std is monotone)."""
        if moments.n < 2:
            raise ConfigError(f"cannot compute standardisation statistics from {moments.n} "
                              "training samples; need at least 2")
        mean = moments.mean
        std = floored_std(moments.std, mean)
        return cls(mean, std, (moments.lo - mean) / std, (moments.hi - mean) / std)

    @classmethod
    def scale_only(cls, std: float = 1.0) -> Standardizer:
        """One column, mean 0 and ``std`` (1: the identity), no range limit: a target that is
        not centred (odd under the mirror, or not standardised at all)."""
        return cls(np.zeros(1), np.array([float(std)]), np.full(1, -np.inf),
                   np.full(1, np.inf))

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

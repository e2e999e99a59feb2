"""Quantities derived from channels, each computed in one place.

* :func:`vehicle_speed` — the speed input of the physics observers.
* :func:`reference_speed` and :func:`usable_reference` — which samples can be scored.
* :func:`with_reference_sideslip` — β_ref from the reference velocities where a log gives
  only those.
* :func:`lateral_acceleration` and :func:`smoothed_abs_ay` — the |ay| used for scenario
  selection and binning (|v·r| where a log has no ay).
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from ..errors import ChannelMissingError
from ..frames import sideslip_from_velocity
from ..vehicle.presets import VehicleParams
from .recording import Recording
from .schema import WHEEL_SPEEDS

#: Minimum speed, m/s, below which β = atan2(vy, vx) is not trusted: samples slower than it are
#: neither trained on nor scored, and the signal checks treat the car as standing.
MIN_SPEED_MPS = 3.0


def speed_wheels(vehicle: VehicleParams | None) -> tuple[str, ...]:
    """Wheel-speed channels that best measure vx at the CoG.

    The non-driven axle's wheels carry no drive slip, and for the rear (non-steered) axle the
    mean of left and right equals vx exactly for a rigid body (the ±r·b/2 terms cancel). For the
    front axle the mean measures vx·cosδ + (vy + lf·r)·sinδ, off by < 1 % below δ = 8°. For an
    all-wheel-drive car the mean of all four is used.
    """
    axle = vehicle.driven_axle if vehicle is not None else "all"
    if axle == "front":
        return WHEEL_SPEEDS[2:]
    if axle == "rear":
        return WHEEL_SPEEDS[:2]
    return WHEEL_SPEEDS


def vehicle_speed(rec: Recording, vehicle: VehicleParams | None = None) -> NDArray[np.float64]:
    """Vehicle speed from in-car sensors, m/s: non-driven wheels, else the ``speed_mps`` channel."""
    if rec.has_wheel_speeds:
        wheels = speed_wheels(vehicle)
        return np.mean([rec[w] for w in wheels], axis=0)
    if "speed_mps" in rec:
        return np.asarray(rec["speed_mps"])
    raise ChannelMissingError(
        f"{rec.meta.name}: no speed input: needs the four wheel speeds "
        f"({', '.join(WHEEL_SPEEDS)}) or speed_mps; present: {', '.join(rec.names)}"
    )


def speed_weights(channels: tuple[str, ...] | list[str],
                  vehicle: VehicleParams | None = None) -> NDArray[np.float64]:
    """:func:`vehicle_speed` as weights over ``channels``: speed = row @ weights (the mean of
    the :func:`speed_wheels`, else ``speed_mps``), for graphs and kernels that take a row."""
    w = np.zeros(len(channels))
    names = list(channels)
    if all(c in names for c in WHEEL_SPEEDS):
        wheels = speed_wheels(vehicle)
        for c in wheels:
            w[names.index(c)] = 1.0 / len(wheels)
    elif "speed_mps" in names:
        w[names.index("speed_mps")] = 1.0
    else:
        raise ChannelMissingError(f"no speed input among {', '.join(names)}: needs the four "
                                  f"wheel speeds ({', '.join(WHEEL_SPEEDS)}) or speed_mps")
    return w


def sample_speed_getter(sample: Mapping[str, float],
                        vehicle: VehicleParams | None = None) -> Callable[[Mapping[str, float]], float]:
    """A fast ``f(sample) -> speed`` for streams whose samples have the keys of ``sample``:
    :func:`vehicle_speed` for one sample (the same sum and division, so the same bits)."""
    if all(w in sample for w in WHEEL_SPEEDS):
        get = operator.itemgetter(*speed_wheels(vehicle))
        n = len(speed_wheels(vehicle))
        return lambda s: float(sum(get(s)) / n)
    if "speed_mps" in sample:
        return lambda s: float(s["speed_mps"])
    raise ChannelMissingError(
        f"sample at t={sample.get('t_s', float('nan')):.3f} s has no speed input (four wheel "
        f"speeds or speed_mps); keys: {', '.join(sample)}"
    )


def sample_speed(sample: Mapping[str, float], vehicle: VehicleParams | None = None) -> float:
    """:func:`vehicle_speed` for one streaming sample."""
    return sample_speed_getter(sample, vehicle)(sample)


def reference_speed(rec: Recording, vehicle: VehicleParams | None = None) -> NDArray[np.float64]:
    """Speed for scoring decisions: the reference |v| where present, else the in-car speed of
    ``vehicle`` (default: the recording's own vehicle, so that the speed wheels are those the
    observers use)."""
    if rec.has("vx_ref_mps", "vy_ref_mps"):
        return np.hypot(rec["vx_ref_mps"], rec["vy_ref_mps"])
    if "vx_ref_mps" in rec:
        return np.abs(rec["vx_ref_mps"])
    return np.abs(vehicle_speed(rec, vehicle if vehicle is not None
                                else rec.meta.vehicle_parameters()))


def with_reference_sideslip(rec: Recording) -> Recording:
    """``rec`` with ``beta_ref_rad`` = atan2(vy_ref, vx_ref) (:mod:`sideslip.frames`) where it
    has the reference velocities but no β_ref (an INS or odometry log); else ``rec`` itself.

    The derivation is noted in the metadata. Where all three are given they are checked
    against each other instead (:func:`sideslip.signals.validation.check_reference`).
    """
    if "beta_ref_rad" in rec or not rec.has("vx_ref_mps", "vy_ref_mps"):
        return rec
    beta = sideslip_from_velocity(rec["vx_ref_mps"], rec["vy_ref_mps"])
    note = ("beta_ref_rad = atan2(vy_ref_mps, vx_ref_mps), derived: the log gives the "
            "reference velocities only")
    return rec.with_channels(rec.meta.with_note(note), beta_ref_rad=beta)


def usable_reference(rec: Recording, min_speed_mps: float = MIN_SPEED_MPS,
                     vehicle: VehicleParams | None = None) -> NDArray[np.bool_]:
    """Samples whose reference β can be trusted: finite, and moving at ≥ ``min_speed_mps``.

    At standstill β = atan2(vy, vx) is the angle of sensor noise; such samples are neither
    trained on nor scored.
    """
    rec.require("beta_ref_rad")
    return np.isfinite(rec["beta_ref_rad"]) & (reference_speed(rec, vehicle) >= min_speed_mps)


#: What :func:`lateral_acceleration` returns, by what the recording holds.
AY_BASIS, VR_BASIS = "|ay|", "|v·r|"


def lateral_basis(rec: Recording) -> str | None:
    """:data:`AY_BASIS` where ``rec`` holds ay, :data:`VR_BASIS` where it holds the yaw rate
    and an in-car speed instead, else None."""
    if "ay_mps2" in rec:
        return AY_BASIS
    if "yaw_rate_radps" in rec and (rec.has_wheel_speeds or "speed_mps" in rec):
        return VR_BASIS
    return None


def lateral_acceleration(rec: Recording) -> NDArray[np.float64]:
    """The lateral acceleration that classifies scenarios, m/s²: ``ay_mps2`` where logged,
    else v·r (in-car speed :func:`vehicle_speed` × yaw rate: ay = v·(r + β̇), and β̇ is small
    beside r except in fast transients, where v·r lags ay), as :func:`lateral_basis` says."""
    basis = lateral_basis(rec)
    if basis == AY_BASIS:
        return np.asarray(rec["ay_mps2"], dtype=np.float64)
    if basis == VR_BASIS:
        return vehicle_speed(rec) * np.asarray(rec["yaw_rate_radps"], dtype=np.float64)
    raise ChannelMissingError(
        f"{rec.meta.name}: the scenarios need ay_mps2, or yaw_rate_radps and a speed ("
        f"{', '.join(WHEEL_SPEEDS)} or speed_mps) for v·r; present: {', '.join(rec.names)}")


def smoothed_abs_ay(rec: Recording, window_s: float = 0.5) -> NDArray[np.float64]:
    """|ay| after a centred moving average of ``window_s``, m/s² (|v·r| where the recording
    has no ay: :func:`lateral_acceleration`).

    Scenario selection ("|ay| below 0.5 g") should not be decided by single noisy samples.
    """
    ay = lateral_acceleration(rec)
    n = max(1, int(round(window_s * rec.meta.rate_hz)))
    if n == 1 or ay.size < n:
        return np.abs(ay)
    kernel = np.ones(n) / n
    pad = n // 2
    padded = np.pad(ay, (pad, n - 1 - pad), mode="edge")
    return np.abs(np.convolve(padded, kernel, mode="valid"))

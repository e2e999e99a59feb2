"""Substitutes for flagged inputs: what the other channels imply while the monitor flags one.

A learned observer fed a flagged channel as if it were healthy leaves everything it was
trained on (a wheel that reads 0 while the car drives at 15 m/s). While the input monitor
(:mod:`sideslip.signals.monitor`) raises a bit that names the faulty channel, the value the
network reads is replaced, causally and sample by sample (batch and streaming alike), by what
the healthy channels imply:

==================  ============================================================  ===========
monitor bit         substitute                                                    needs
==================  ============================================================  ===========
``WHEEL_SPEED``     the flagged wheel (:func:`~.redundancy.wheel_outliers`) from   4 wheels
                    its axle partner and the gyro, Δw = b·(1 + κ)·r (·cos δ at the
                    front), with the wheels' prior relative scale ρ; both wheels of
                    an axle from the other axle's mean ± b·(1 + κ)·r/2
``YAW_RATE``        (no wheel fault, and the axles agree with each other: |D̄| <     4 wheels
                    :data:`AXLES_AGREE`·min(|Ā|, |B̄|)) the gyro less its bias as
                    the wheel-speed check sees it: r − M̄ (M̄ the 1 s mean of the
                    gyro against both axles)
``STEERING``        δ less the offset the steering check sees (its 2 s mean of       δ, r, a_y
                    δ − L·r/v − K·a_y)
==================  ============================================================  ===========

The residual means are the monitor's own (:data:`~.redundancy.R_M`, ``R_A``, ``R_B``,
``R_D``, ``R_STEER``), each held at its last defined value (:func:`~.monitor.hold_finite`; a
streaming monitor holds them itself, :attr:`~.monitor.InputMonitor.held_residuals`, so a clean
sample costs the substitution nothing). Not substituted (the observer reads the
channel as logged, flagged): a stuck, spiking or inconsistent IMU channel (``STUCK``,
``SPIKE``, ``IMU_CONSISTENCY``: which channel or what value is not known), a wheel whose
scale is a few % off (``WHEEL_SCALE`` names the axles' disagreement, not the wheel), a
yaw-rate bias while a wheel is flagged too (``WHEEL_SPEED`` or ``WHEEL_SCALE``) or one
axle alone disagrees with the gyro (on ME227 a 3 % scale fault of a rear wheel raised
``YAW_RATE`` before ``WHEEL_SCALE``; taken for a gyro bias, the learned observers erred
more than with the gyro as logged: MLP 3.66 vs 2.08 mrad), faulty
wheels on both axles, and without wheel speeds any wheel or gyro fault
(:func:`unavailable`). A substitute is exactly the logged value where nothing
is flagged: a clean drive is untouched.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numba
import numpy as np
from numpy.typing import NDArray

from ..vehicle.presets import VehicleParams
from .monitor import NONFINITE, STEERING, WHEEL_SPEED, hold_finite
from .recording import Recording
from .redundancy import (
    R_A,
    R_B,
    R_D,
    R_M,
    R_STEER,
    WHEEL_SCALE,
    YAW_RATE,
    MonitorThresholds,
    wheel_outliers,
)
from .schema import WHEEL_SPEEDS

#: Bits of the substituted channels (per sample, ``diagnostics["substituted_inputs"]``).
SUB_FL, SUB_FR, SUB_RL, SUB_RR, SUB_YAW, SUB_STEER = 1, 2, 4, 8, 16, 32
#: The channel each substitution bit replaces.
SUB_CHANNELS = {SUB_FL: "wheel_speed_fl_mps", SUB_FR: "wheel_speed_fr_mps",
                SUB_RL: "wheel_speed_rl_mps", SUB_RR: "wheel_speed_rr_mps",
                SUB_YAW: "yaw_rate_radps", SUB_STEER: "steer_angle_rad"}
SUB_WHEELS = SUB_FL | SUB_FR | SUB_RL | SUB_RR

#: The gyro is substituted only while the axles agree with each other better than this share
#: of the smaller of their disagreements with it (|D̄| < 0.5·min(|Ā|, |B̄|)): a gyro bias
#: moves A and B alike and leaves D, a wheel's fault moves one axle's residual and D.
AXLES_AGREE = 0.5
# parameters: effective rear / front track b·(1 + κ), prior relative scales ρ_r, ρ_f
(_P_CR, _P_CF, _P_RHO_R, _P_RHO_F) = range(4)
# the substituted values: r, δ, w_fl, w_fr, w_rl, w_rr
N_OUT = 6


def params(vehicle: VehicleParams, thresholds: MonitorThresholds) -> NDArray[np.float64]:
    """The parameter vector of :func:`substitute_sample`."""
    return np.array([vehicle.track_rear_m * (1.0 + thresholds.kappa_rear),
                     vehicle.track_front_m * (1.0 + thresholds.kappa_front),
                     thresholds.rho_rear, thresholds.rho_front], dtype=np.float64)


@numba.njit(cache=True)
def _left_from_right(w_right: float, c: float, r: float, rho: float) -> float:
    """The left wheel of an axle from its right one: w_r − w_l − ρ·(w_l + w_r)/2 = c·r."""
    return (w_right * (1.0 - 0.5 * rho) - c * r) / (1.0 + 0.5 * rho)


@numba.njit(cache=True)
def _right_from_left(w_left: float, c: float, r: float, rho: float) -> float:
    return (w_left * (1.0 + 0.5 * rho) + c * r) / (1.0 - 0.5 * rho)


@numba.njit(cache=True)
def _axle(left: float, right: float, bad_l: bool, bad_r: bool, other_mean: float,
          c: float, r: float, rho: float, out: NDArray[np.float64],
          i_l: int, sub_l: int, sub_r: int) -> int:
    """Substitute the flagged wheels of one axle into ``out[i_l]``, ``out[i_l + 1]`` (both:
    from the other axle's mean ``other_mean``)."""
    if bad_l and bad_r:
        out[i_l] = other_mean - 0.5 * c * r
        out[i_l + 1] = other_mean + 0.5 * c * r
        return sub_l | sub_r
    if bad_l:
        out[i_l] = _left_from_right(right, c, r, rho)
        return sub_l
    if bad_r:
        out[i_l + 1] = _right_from_left(left, c, r, rho)
        return sub_r
    return 0


@numba.njit(cache=True)
def substitute_sample(bits: int, r: float, d: float, w_fl: float, w_fr: float,  # noqa: PLR0913
                      w_rl: float, w_rr: float, has_wheels: bool, held: NDArray[np.float64],
                      p: NDArray[np.float64],
                      out: NDArray[np.float64]) -> int:
    """The substitutes of one sample (module docstring) into ``out`` = [r, δ, w_fl, w_fr,
    w_rl, w_rr] (the logged values where nothing is substituted); returns the ``SUB_*`` bits.
    ``held``: the monitor's residuals held up to this sample (``R_*``,
    :func:`~.monitor.hold_finite`), ``p``: :func:`params`."""
    out[0], out[1], out[2], out[3], out[4], out[5] = r, d, w_fl, w_fr, w_rl, w_rr
    if bits == 0 or bits & NONFINITE:
        return 0
    sub = 0
    wheel_fault = has_wheels and (bits & (WHEEL_SPEED | WHEEL_SCALE)) != 0
    if bits & YAW_RATE and not wheel_fault:
        a, b, dd = held[R_A], held[R_B], held[R_D]
        # NaN comparisons are False: no substitute before both axles have been seen
        if abs(dd) < AXLES_AGREE * min(abs(a), abs(b)):
            out[0] = r - held[R_M]
            sub |= SUB_YAW
    if bits & STEERING and math.isfinite(held[R_STEER]):
        out[1] = d - held[R_STEER]
        sub |= SUB_STEER
    if not wheel_fault:
        return sub
    bad = wheel_outliers(w_fl, w_fr, w_rl, w_rr) if bits & WHEEL_SPEED else 0
    c_r, c_f = p[_P_CR], p[_P_CF] * math.cos(d)
    m_f, m_r = 0.5 * (w_fl + w_fr), 0.5 * (w_rl + w_rr)
    # WHEEL_SCALE alone (no wheel off by the gross check's margin) names no wheel: a wheel
    # chosen by what the other axle predicts was the wrong one often enough (the axles'
    # speeds differ by drive slip and geometry by as much as a 3 % fault) that the learned
    # observers erred more than with the wheel as logged (bench_faults, ME227: MLP 3.70 vs
    # 2.08 mrad); it only keeps the gyro from being substituted
    front_bad, rear_bad = (bad & 3) != 0, (bad & 12) != 0
    if front_bad and rear_bad:
        return sub
    if front_bad:
        sub |= _axle(w_fl, w_fr, (bad & 1) != 0, (bad & 2) != 0, m_r, c_f, r,
                     p[_P_RHO_F], out, 2, SUB_FL, SUB_FR)
    elif rear_bad:
        sub |= _axle(w_rl, w_rr, (bad & 4) != 0, (bad & 8) != 0, m_f, c_r, r,
                     p[_P_RHO_R], out, 4, SUB_RL, SUB_RR)
    return sub


@numba.njit(cache=True)
def _kernel(bits: NDArray[np.int32], x: NDArray[np.float64], has_wheels: bool,
            res: NDArray[np.float64], p: NDArray[np.float64],
            out: NDArray[np.float64]) -> NDArray[np.int32]:
    n = x.shape[0]
    sub = np.zeros(n, dtype=np.int32)
    held = np.full(res.shape[1], np.nan)
    for i in range(n):
        hold_finite(res[i], held)
        sub[i] = substitute_sample(bits[i], x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4],
                                   x[i, 5], has_wheels, held, p, out[i])
    return sub


_COLUMNS = ("yaw_rate_radps", "steer_angle_rad", *WHEEL_SPEEDS)


def substitute(recording: Recording, bits: NDArray[np.int32], residuals: NDArray[np.float64],
               vehicle: VehicleParams, thresholds: MonitorThresholds
               ) -> tuple[Recording, NDArray[np.int32]]:
    """``recording`` with its flagged channels substituted (module docstring), and the
    ``SUB_*`` bits per sample; ``bits``, ``residuals``: the input monitor's over it
    (:meth:`~.monitor.InputMonitor.run`). The recording itself where nothing is substituted."""
    n = len(recording)
    if "yaw_rate_radps" not in recording or "steer_angle_rad" not in recording:
        return recording, np.zeros(n, dtype=np.int32)
    has_wheels = recording.has_wheel_speeds
    x = np.full((n, N_OUT), np.nan)
    for j, name in enumerate(_COLUMNS):
        if name in recording:
            x[:, j] = recording[name]
    out = np.empty_like(x)
    sub = _kernel(np.ascontiguousarray(bits, dtype=np.int32), x, has_wheels,
                  np.ascontiguousarray(residuals, dtype=np.float64),
                  params(vehicle, thresholds), out)
    if not sub.any():
        return recording, sub
    changed: dict[str, NDArray[np.float64]] = {name: out[:, j] for j, name in enumerate(_COLUMNS)
               if name in recording and (sub & _bit_of(name)).any()}
    return recording.with_channels(None, **changed), sub


def _bit_of(name: str) -> int:
    return next(b for b, c in SUB_CHANNELS.items() if c == name)


class Substitutor:
    """:func:`substitute` one streaming sample at a time (the same numbers), beside the
    stream's :class:`~.monitor.InputMonitor`, which holds the residual means."""

    def __init__(self, vehicle: VehicleParams, thresholds: MonitorThresholds) -> None:
        self._p = params(vehicle, thresholds)
        self._out = np.empty(N_OUT)

    def step(self, sample: Mapping[str, float], bits: int, held: NDArray[np.float64]
             ) -> tuple[Mapping[str, float], int]:
        """(the sample with its substitutes, ``SUB_*`` bits); ``bits``: the monitor's of this
        sample, ``held``: its :attr:`~.monitor.InputMonitor.held_residuals` after it. The sample
        itself where nothing is substituted (always where ``bits`` is 0: a caller may skip
        the call there)."""
        if bits == 0:
            return sample, 0
        g = sample.get
        nan = math.nan
        has_wheels = all(k in sample for k in WHEEL_SPEEDS)
        out = self._out
        sub = int(substitute_sample(
            bits, g("yaw_rate_radps", nan), g("steer_angle_rad", nan),
            g(WHEEL_SPEEDS[0], nan), g(WHEEL_SPEEDS[1], nan), g(WHEEL_SPEEDS[2], nan),
            g(WHEEL_SPEEDS[3], nan), has_wheels, held, self._p, out))
        if sub == 0:
            return sample, 0
        new = dict(sample)
        for j, name in enumerate(_COLUMNS):
            if sub & _bit_of(name):
                new[name] = float(out[j])
        return new, sub


def unavailable(names: Iterable[str]) -> dict[str, str]:
    """The substitutes a log with channels ``names`` cannot have, each with the reason (empty
    where it has all: four wheel speeds, the gyro, δ and a_y)."""
    have = set(names)
    out: dict[str, str] = {}
    if not set(WHEEL_SPEEDS) <= have:
        why = "no wheel speeds: nothing measures the yaw rate or a wheel a second way"
        out["yaw_rate_radps"] = why
        out.update(dict.fromkeys(WHEEL_SPEEDS, why))
    if not {"yaw_rate_radps", "ay_mps2", "steer_angle_rad"} <= have:
        out["steer_angle_rad"] = "the steering check needs the yaw rate and a_y"
    return out

"""Causal input monitor: per-sample flags for sensor faults, shared by every observer.

A side-slip observer that prints a confident wrong β feeds stability control and planning;
better to say "don't trust me now". The monitor checks the in-car inputs sample by sample,
using only the past (so the streaming ``step`` and the batch ``flags`` agree exactly), and
raises one bit per fault:

=====================  ===========================================================  =======
bit                    condition                                                    source
=====================  ===========================================================  =======
``NONFINITE``          an input is NaN/inf                                          any
``WHEEL_SPEED``        a wheel differs from the median of the four by more than     wheels
                       max(1 m/s, 15 %) while moving (frozen or dropped wheel)
``STUCK``              ax, ay or yaw rate exactly constant for ≥ 1 s while moving   IMU
``SPIKE``              |ay| or |ax| above 2 µ_max·g (no tire can give that)         IMU
``IMU_CONSISTENCY``    2 s average of ay − v·r beyond its limit (1.2 m/s² unfitted;  IMU
                       bias step in ay or yaw rate: in a real turn ay = v·r + v·β̇,
                       and β̇ averages out)
``STEERING``           2 s average of δ − L·r/v − K·ay beyond 0.02 rad while        steering
                       cornering gently (|ay| < 2 m/s², v > 5 m/s): an offset
``YAW_RATE``           the gyro disagrees with the wheel speeds' yaw rate (the rear  gyro,
                       axle's, or the mean of both; the front's confirms the         wheels
                       wheels agree), 1 s mean; or it stepped away from the
                       drive's own baseline of that residual (the step check)
``WHEEL_SCALE``        the axles' yaw rates disagree (one wheel's scale off by a     wheels
                       few %), or a wheel scale calibrated on the drive left the
                       training drives' range
=====================  ===========================================================  =======

"While moving" is v > :data:`sideslip.signals.derived.MIN_SPEED_MPS`. A log without ax
(many CAN exports) is monitored on the other channels: ax takes no part in NONFINITE, STUCK
and SPIKE there. The first six checks' thresholds are fixed and
deliberately loose (a flag is a strong statement). They were set on clean data: with them the
shared real logs (race car at the limit, 27 501 samples; ME227 passenger car, 96 125 samples at
50 Hz) raise no consistency or steering flag, and the simulated paper set 0.02 %. The last two,
the wheel-speed redundancy checks of :mod:`sideslip.signals.redundancy`, and the a_y/v limit of
``IMU_CONSISTENCY`` are fitted on an observer's clean training drives
(:class:`~sideslip.signals.redundancy.MonitorThresholds`, stored with the observer); an
unfitted monitor (:data:`~sideslip.signals.redundancy.UNFITTED`) runs no wheel-speed
redundancy check and keeps the fixed 1.2 m/s². What they cannot see: a yaw-rate step below
the step check's fitted limit (never below 0.01 rad/s), a bias present from the drive's start
below the calibrated yaw limits (never below 0.02 rad/s; docs/observers.md gives the measured
ones); without wheel speeds, one below the a_y/v limit over the speed (0.15 rad/s at 8 m/s
unfitted), and then not told apart from an a_y bias.
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from ..units import G_MPS2
from ..vehicle.presets import VehicleParams
from ..vehicle.steady_state import steer_residual_rad
from .derived import MIN_SPEED_MPS, speed_wheels, vehicle_speed
from .memo import RecordingMemo, is_memoising
from .recording import Recording
from .redundancy import (
    N_RESIDUALS,
    P_ON,
    P_T_CONS,
    R_CONS,
    R_STEER,
    UNFITTED,
    WHEEL_SCALE,
    YAW_RATE,
    MonitorThresholds,
    clear_residuals,
    initial_state,
    put_residual,
    redundancy_bits,
    wheel_outliers,
)
from .schema import IN_CAR, OBSERVER_RATE_HZ, WHEEL_SPEEDS

NONFINITE, WHEEL_SPEED, STUCK, SPIKE, IMU_CONSISTENCY, STEERING = (1, 2, 4, 8, 16, 32)
#: Not a sensor fault: the sample was interpolated by a reader on request (see
#: :attr:`sideslip.signals.RecordingMeta.filled_spans`); set by batch estimation only, since a
#: live stream has no repaired samples.
FILLED = 64
ALL_FAULTS = (NONFINITE | WHEEL_SPEED | STUCK | SPIKE | IMU_CONSISTENCY | STEERING | FILLED
              | YAW_RATE | WHEEL_SCALE)
FLAG_NAMES = {NONFINITE: "nonfinite", WHEEL_SPEED: "wheel_speed", STUCK: "stuck",
              SPIKE: "spike", IMU_CONSISTENCY: "imu_consistency", STEERING: "steering",
              YAW_RATE: "yaw_rate", WHEEL_SCALE: "wheel_scale"}

# column layout of the kernel input
_AX, _AY, _R, _D, _V, _W0 = 0, 1, 2, 3, 4, 5  # wheels at 5..8 (NaN where absent)
#: The monitor's own state: previous ax, ay, r (0..2), their run lengths (3..5), the a_y/v
#: and steering residuals (6, 7); the redundancy checks' state follows from _NSTATE on.
_NSTATE = 8


@numba.njit(cache=True)
def _sample_flags(ax, ay, r, d, v, w0, w1, w2, w3, state, dt, wheelbase, understeer,  # noqa: ANN001, ANN201
                  spike_mps2, min_speed_mps, has_wheels, has_ax, prm, res, row):
    """Fault bits of one sample; ``state`` carries the causal memory between samples
    (:func:`initial_state`), ``prm`` the fitted part (:meth:`MonitorThresholds.params`),
    row ``row`` of ``res`` receives the residuals
    (:data:`~sideslip.signals.redundancy.N_RESIDUALS`).
    "Moving" is v > ``min_speed_mps``; without ``has_ax`` the value of ``ax`` is ignored."""
    if not has_ax:
        ax = 0.0
    finite = np.isfinite(ax) and np.isfinite(ay) and np.isfinite(r) and np.isfinite(d) \
        and np.isfinite(v)
    if has_wheels:
        finite = finite and np.isfinite(w0) and np.isfinite(w1) and np.isfinite(w2) \
            and np.isfinite(w3)
    if not finite:
        clear_residuals(res, row)
        return 1
    f = 0
    moving = v > min_speed_mps
    if has_wheels and moving and wheel_outliers(w0, w1, w2, w3) != 0:
        f |= 2
    # stuck: state[0..2] previous ax, ay, r; state[3..5] run lengths
    stuck_n = int(round(1.0 / dt))
    vals = (ax, ay, r)
    for k in range(0 if has_ax else 1, 3):
        if moving and vals[k] == state[k]:
            state[3 + k] += 1.0
        else:
            state[3 + k] = 0.0
        state[k] = vals[k]
        if state[3 + k] >= stuck_n:
            f |= 4
    if abs(ay) > spike_mps2 or abs(ax) > spike_mps2:
        f |= 8
    # consistency and steering residuals, each a 2 s causal average: state[6], state[7]
    cons = np.nan
    if moving:
        state[6] += dt / (2.0 + dt) * ((ay - v * r) - state[6])
        cons = state[6]
        if abs(state[6]) > prm[P_T_CONS]:
            f |= 16
        if abs(ay) < 2.0 and v > 5.0:
            state[7] += dt / (2.0 + dt) * (steer_residual_rad(d, r, v, ay, wheelbase, understeer,
                                                              True) - state[7])
        if abs(state[7]) > 0.02:
            f |= 32
    if has_wheels and prm[P_ON] != 0.0:
        f |= redundancy_bits(ax, ay, r, d, v, w0, w1, w2, w3, moving, (f & 16) != 0,
                             state[_NSTATE:], prm, res, row)
    else:  # no wheels, or the checks off (unfitted): what redundancy_bits gives then
        clear_residuals(res, row)
    put_residual(res, row, R_CONS, cons)
    put_residual(res, row, R_STEER, state[7] if moving else np.nan)
    return f


@numba.njit(cache=True)
def _kernel(x, state, dt, wheelbase, understeer, spike_mps2, min_speed_mps,  # noqa: ANN001, ANN201
            has_wheels, has_ax, prm, res):
    """The bits of every row of ``x``; the residuals into ``res`` (n, N_RESIDUALS), or none
    where it is None (the bits alone: that compiled kernel writes none)."""
    n = x.shape[0]
    out = np.zeros(n, dtype=np.int32)
    for i in range(n):
        out[i] = _sample_flags(x[i, _AX], x[i, _AY], x[i, _R], x[i, _D], x[i, _V],
                               x[i, _W0], x[i, _W0 + 1], x[i, _W0 + 2], x[i, _W0 + 3],
                               state, dt, wheelbase, understeer, spike_mps2, min_speed_mps,
                               has_wheels, has_ax, prm, res, i)
    return out


@numba.njit(cache=True)
def hold_finite(res: NDArray[np.float64], held: NDArray[np.float64]) -> None:
    """``held``: each residual of ``res`` where it is finite (else its last finite value,
    NaN before the first), one sample's update."""
    for j in range(res.shape[0]):
        if math.isfinite(res[j]):
            held[j] = res[j]


@numba.njit(cache=True)
def _step_kernel(x, state, prm, red, res, held):  # noqa: ANN001, ANN201
    """:func:`_sample_flags` of one streaming sample ``x`` = [ax, ay, r, δ, w_fl, w_fr, w_rl,
    w_rr] (or [ax, ay, r, δ, v]; without ax the same less its first entry); ``prm`` = [dt, L,
    K, spike, v_min, has_ax, n_speed_wheels, wheel indices]: the speed is the mean of the speed
    wheels, summed in the order :func:`vehicle_speed` sums; ``red`` the fitted part; the
    residuals into ``res`` (1, N_RESIDUALS) and ``held`` (:func:`hold_finite`)."""
    has_ax = prm[5] != 0.0
    o = 1 if has_ax else 0
    ax = x[0] if has_ax else 0.0
    n_w = int(prm[6])
    if n_w == 0:
        f = _sample_flags(ax, x[o], x[o + 1], x[o + 2], x[o + 3], np.nan, np.nan, np.nan,
                          np.nan, state, prm[0], prm[1], prm[2], prm[3], prm[4], False,
                          has_ax, red, res, 0)
    else:
        s = 0.0
        for j in range(n_w):
            s += x[o + 3 + int(prm[7 + j])]
        f = _sample_flags(ax, x[o], x[o + 1], x[o + 2], s / n_w, x[o + 3], x[o + 4], x[o + 5],
                          x[o + 6], state, prm[0], prm[1], prm[2], prm[3], prm[4], True, has_ax,
                          red, res, 0)
    hold_finite(res[0], held)
    return f


@dataclass
class InputMonitor:
    """Streaming and batch fault flags for a vehicle's inputs (see the module docstring)."""

    vehicle: VehicleParams
    rate_hz: float = OBSERVER_RATE_HZ
    #: The fitted part (wheel-scale priors, residual limits); :data:`UNFITTED` runs no
    #: wheel-speed redundancy checks (:mod:`sideslip.signals.redundancy`).
    thresholds: MonitorThresholds = UNFITTED

    def __post_init__(self) -> None:
        self._wheels = speed_wheels(self.vehicle)
        self._wheel_idx = [WHEEL_SPEEDS.index(k) for k in self._wheels]
        self._consts = self._params
        self._red = self.thresholds.params(self.vehicle, self.rate_hz)
        self._res = np.zeros((1, N_RESIDUALS))
        self.reset()

    @property
    def _params(self) -> tuple[float, float, float, float, float]:
        """(dt, L, K, spike threshold, minimum moving speed) for the kernels."""
        spike = 2.0 * max(self.vehicle.mu_nominal, 1.0) * G_MPS2
        return (1.0 / self.rate_hz, self.vehicle.wheelbase_m,
                self.vehicle.understeer_gradient_rad_per_mps2, spike, MIN_SPEED_MPS)

    def reset(self) -> None:
        self._state = np.concatenate([np.zeros(_NSTATE), initial_state(self.thresholds)])
        self._state[:3] = np.nan
        self._held = np.full(N_RESIDUALS, np.nan)
        self._pack: Callable[..., None] | None = None

    def _matrix(self, rec: Recording, has_wheels: bool, has_ax: bool) -> NDArray[np.float64]:
        x = np.full((len(rec), 5 + 4), np.nan)
        for col, name in ((_AX, "ax_mps2"), (_AY, "ay_mps2"), (_R, "yaw_rate_radps"),
                          (_D, "steer_angle_rad")):
            if col != _AX or has_ax:
                x[:, col] = rec[name]
        if has_wheels:
            x[:, _W0:_W0 + 4] = np.column_stack([rec[k] for k in WHEEL_SPEEDS])
        x[:, _V] = vehicle_speed(rec, self.vehicle)
        return x

    def flags(self, rec: Recording) -> NDArray[np.int32]:
        """Fault bits per sample over a whole recording (from a fresh state; the same as
        :meth:`run`'s, without writing its residuals)."""
        return self._run(rec, None)

    def run(self, rec: Recording) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """Fault bits per sample and the residuals behind them ((n, N_RESIDUALS), columns
        ``R_*`` of :mod:`sideslip.signals.redundancy`, NaN where undefined), from a fresh
        state."""
        res = np.empty((len(rec), N_RESIDUALS))
        return self._run(rec, res), res

    def _run(self, rec: Recording, res: NDArray[np.float64] | None) -> NDArray[np.int32]:
        self.reset()
        has_wheels, has_ax = rec.has_wheel_speeds, "ax_mps2" in rec
        x = self._matrix(rec, has_wheels, has_ax)
        dt, L, K, spike, v_min = self._params
        out: NDArray[np.int32] = _kernel(x, self._state, dt, L, K, spike, v_min, has_wheels,
                                         has_ax, self._red, res)
        return out

    @property
    def residuals(self) -> NDArray[np.float64]:
        """The residuals of the last :meth:`step` (a row of :meth:`run`'s; the buffer is
        reused by the next step)."""
        return self._res[0]

    @property
    def held_residuals(self) -> NDArray[np.float64]:
        """Each residual's last finite value up to the last :meth:`step` (NaN before the
        first; :func:`hold_finite` over :meth:`run`'s rows; the buffer is updated in place)."""
        return self._held

    def step(self, sample: Mapping[str, float]) -> int:
        """Fault bits of one streaming sample (same numbers as :meth:`flags`).

        The channels are looked up as in the first sample after :meth:`reset` (wheel speeds
        where it has all four, else ``speed_mps``), and written straight into a float64
        buffer for one compiled call."""
        if self._pack is None:
            self.prepare(sample)
        try:
            vals = self._get(sample)
        except KeyError:  # the stream changed its channel set: look them up again
            self.prepare(sample)
            vals = self._get(sample)
        self._pack(self._buf_mv, 0, *vals)  # type: ignore[misc]  # set by prepare() above
        return int(_step_kernel(self._buf, self._state, self._step_prm, self._red, self._res,
                                self._held))

    def prepare(self, sample: Mapping[str, float]) -> tuple[str, ...]:
        """Set up :meth:`step` for a stream whose samples have the keys of ``sample`` (done by
        the first step after :meth:`reset`); returns the channels it reads."""
        has_ax = "ax_mps2" in sample
        base = ("ax_mps2",) * has_ax + ("ay_mps2", "yaw_rate_radps", "steer_angle_rad")
        if all(k in sample for k in WHEEL_SPEEDS):
            names, n_w = base + WHEEL_SPEEDS, len(self._wheel_idx)
        else:
            names, n_w = base + ("speed_mps",), 0
        self._get: Callable[[Mapping[str, float]], Any] = operator.itemgetter(*names)
        self._pack = struct.Struct(f"={len(names)}d").pack_into
        self._buf = np.zeros(len(names))
        self._buf_mv = self._buf.data
        self._step_prm = np.array([*self._consts, float(has_ax), n_w, *self._wheel_idx[:n_w]],
                                  dtype=np.float64)
        return names


def describe_flags(bits: int) -> list[str]:
    return [name for b, name in FLAG_NAMES.items() if bits & b]


def monitored_channels(names: Iterable[str]) -> bool:
    """Whether channels ``names`` carry what the input monitor reads (ay, yaw rate, δ and
    the four wheel speeds or ``speed_mps``; ax where logged); without them no sample is
    monitored."""
    have = set(names)
    speed = set(WHEEL_SPEEDS) <= have or "speed_mps" in have
    return speed and {"ay_mps2", "yaw_rate_radps", "steer_angle_rad"} <= have


def input_faults(vehicle: VehicleParams, recording: Recording,
                 thresholds: MonitorThresholds = UNFITTED) -> NDArray[np.int32]:
    """The input monitor's fault bits per sample of ``recording`` (zeros where it lacks the
    monitored channels), with :data:`~sideslip.signals.monitor.FILLED` on samples a reader
    interpolated; ``thresholds``: the monitor's fitted part (an observer's
    ``monitor_thresholds``). Inside a :func:`~.memo.memoising` scope this is the entry of
    :func:`input_faults_and_residuals` (computed once for every observer that asks); outside
    one only the bits are computed."""
    if is_memoising():
        return input_faults_and_residuals(vehicle, recording, thresholds)[0]
    return _input_faults_and_residuals(vehicle, recording, thresholds, residuals=False)[0]


def input_faults_and_residuals(vehicle: VehicleParams, recording: Recording,
                               thresholds: MonitorThresholds = UNFITTED
                               ) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
    """:func:`input_faults` and the residuals behind them (:meth:`InputMonitor.run`; NaN
    where the recording lacks the monitored channels). Read-only arrays, computed once per
    recording, vehicle and limits in a process (:data:`FAULTS_MEMO`)."""
    return FAULTS_MEMO.get((recording,), (repr(vehicle), repr(thresholds)),
                           lambda: _input_faults_and_residuals(vehicle, recording, thresholds))


#: The monitor's bits and residuals per recording (:mod:`.memo`): every observer fitted or
#: scored on a recording asks for them, with the same limits where they were fitted on the
#: same drives. 16 float64 residuals per sample, besides the recordings the memo holds: the
#: paper's 1.03 M samples take 0.3 GB of the 0.75 GB.
FAULTS_MEMO: RecordingMemo[tuple[NDArray[np.int32], NDArray[np.float64]]] = RecordingMemo(
    "input faults", 3 << 28)


def _input_faults_and_residuals(vehicle: VehicleParams, recording: Recording,
                                thresholds: MonitorThresholds, *, residuals: bool = True
                                ) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
    """The bits and residuals of ``recording``; without ``residuals`` the bits alone (the
    residuals then one row of NaN)."""
    if not monitored_channels(recording.names):
        flags = np.zeros(len(recording), dtype=np.int32)
        res = np.full((len(recording) if residuals else 1, N_RESIDUALS), np.nan)
    elif residuals:
        flags, res = InputMonitor(vehicle, recording.meta.rate_hz, thresholds).run(recording)
    else:
        res = np.full((1, N_RESIDUALS), np.nan)
        flags = InputMonitor(vehicle, recording.meta.rate_hz, thresholds).flags(recording)
    if recording.meta.filled_spans:
        flags = flags | np.where(recording.meta.filled_mask(recording.t_s), FILLED, 0)
    return flags.astype(np.int32), res


def finite_rows(recording: Recording, channels: Iterable[str]) -> NDArray[np.bool_]:
    """Samples at which every one of ``channels`` that ``recording`` holds is finite."""
    ok = np.ones(len(recording), dtype=bool)
    for c in channels:
        if c in recording:
            ok &= np.isfinite(recording[c])
    return ok


def read_channels(declared: Iterable[str], names: Iterable[str]) -> list[str]:
    """The channels an observer reads: those it ``declared``, or every in-car channel among
    ``names`` where it declares none."""
    chans = list(declared)
    return chans if chans else [n for n in names if n in IN_CAR]


def estimable_rows(flags: NDArray[np.int32], recording: Recording,
                   channels: Iterable[str]) -> NDArray[np.bool_]:
    """The samples an observer is given (the others are skipped, their estimate held): no
    :data:`NONFINITE` bit in ``flags`` and every channel it reads finite."""
    return ((flags & NONFINITE) == 0) & finite_rows(recording, channels)

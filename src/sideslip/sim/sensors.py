"""Sensor models: the in-car sensors (Audi SARA-like, 50 Hz) and the reference (iTraceRT-like).

In-car (paper Section III: ax, ay, yaw rate, four wheel speeds, steering angle at 50 Hz):

* accelerometers and gyro: the body's roll φ and pitch θ tilt the sensor, so it measures the
  specific force ``ay cos φ + g sin φ`` and ``ax cos θ − g sin θ`` (gravity leakage); the
  sensor's internal low-pass (2nd-order, ``imu_bandwidth_hz``) runs at 100 Hz before it
  outputs every second sample (50 Hz); then scale error, constant bias, bias drift (random
  walk), white noise and quantisation;
* wheel speeds: ω·R_nominal, i.e. the true circumferential speed scaled by a per-wheel tire
  radius error, plus noise and quantisation (never negative: passive wheel sensors do not see
  the direction);
* steering: measured at the steering wheel (offset, noise, resolution), converted to the
  road-wheel angle with the vehicle preset's ratio — so steering compliance and Ackermann are
  invisible to the observers, as in a real car.

Reference (paper: iTraceRT F400 at 100 Hz, downsampled to 50 Hz): the true vx, vy seen through
a heading error (Gauss-Markov plus white, β error ≈ 0.1° 1σ) and white velocity noise,
β_ref = atan2(vy_ref, vx_ref) (0 below 0.5 m/s, where it is undefined), then anti-aliased resampling to 50 Hz
(:func:`sideslip.signals.resample_recording`).

Noise levels: every default below is an *assumption* of the order of magnitude of series-car
ESC sensors and of a dual-antenna INS/GNSS; where a number is taken from a public spec it is
stated. ``SensorConfig.ideal()`` switches every error off (tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from ..frames import sideslip_from_velocity
from ..signals.recording import Recording, RecordingMeta
from ..signals.resample import resample_recording
from ..signals.schema import OBSERVER_RATE_HZ
from ..units import G_MPS2
from ..vehicle.dynamics import PlantParams
from .integrate import OUTPUT_RATE_HZ, TRUTH_COLUMNS

FloatArray = NDArray[np.float64]

#: The simulated car's in-car sensors sample at the observers' rate, as the paper's do, Hz.
IN_CAR_RATE_HZ = OBSERVER_RATE_HZ
#: Below this speed the reference reports β = 0 (assumption; never scored: the evaluation
#: ignores samples below :data:`sideslip.signals.derived.MIN_SPEED_MPS`).
REF_BETA_MIN_SPEED_MPS = 0.5


@dataclass(frozen=True)
class InertialErrors:
    """Error model of one inertial channel (units of the channel: m/s² or rad/s)."""

    #: White noise standard deviation per 50 Hz sample.
    noise_sd: float
    #: Standard deviation of the constant bias drawn per recording.
    bias_sd: float
    #: Bias random walk, unit/√s.
    bias_drift_per_sqrt_s: float
    #: Standard deviation of the relative scale-factor error drawn per recording.
    scale_sd: float
    #: Quantisation step (0: none).
    quantum: float


@dataclass(frozen=True)
class SensorConfig:
    """Error levels of the simulated sensors (all assumptions unless stated)."""

    #: Longitudinal / lateral accelerometer, m/s² (ESC-grade MEMS: noise ≈ 0.02-0.05, bias
    #: up to ≈ 0.1 m/s², CAN resolution 0.01 m/s² — assumptions).
    accel: InertialErrors = InertialErrors(0.04, 0.05, 0.002, 0.01, 0.01)
    #: Yaw-rate gyro, rad/s (noise 0.1 °/s, bias 0.3 °/s, resolution 0.01 °/s — assumptions).
    gyro: InertialErrors = InertialErrors(math.radians(0.1), math.radians(0.3),
                                          math.radians(0.005), 0.01, math.radians(0.01))
    #: Gravity leakage from body roll and pitch into ay and ax.
    gravity_leakage: bool = True
    #: Internal low-pass of the in-car sensors, Hz (2nd-order Butterworth, causal).
    imu_bandwidth_hz: float = 15.0
    #: Relative tire-radius error per wheel, 1σ (tire wear and pressure: ±0.5 %).
    wheel_radius_error_sd: float = 0.004
    wheel_speed_noise_sd_mps: float = 0.02
    #: Wheel-speed resolution, m/s (0.01 km/h).
    wheel_speed_quantum_mps: float = 0.01 / 3.6
    #: Steering-wheel angle sensor: offset (per recording), noise and resolution, rad at the
    #: steering wheel (steering-angle sensors of this class resolve 0.1°; offset ±1°).
    steer_offset_sd_rad: float = math.radians(0.7)
    steer_noise_sd_rad: float = math.radians(0.05)
    steer_resolution_rad: float = math.radians(0.1)
    #: Reference (iTraceRT F400-like): white velocity noise, m/s; heading error: Gauss-Markov
    #: part (σ, correlation time) plus white part, rad. Together β error ≈ 0.1° 1σ at speed.
    ref_velocity_noise_sd_mps: float = 0.01
    ref_heading_gm_sd_rad: float = math.radians(0.08)
    ref_heading_gm_time_s: float = 2.0
    ref_heading_white_sd_rad: float = math.radians(0.06)
    is_ideal: bool = field(default=False)

    @classmethod
    def ideal(cls) -> SensorConfig:
        """Perfect sensors: true values at 50 Hz, no filter, leakage, noise or quantisation."""
        zero = InertialErrors(0.0, 0.0, 0.0, 0.0, 0.0)
        return cls(accel=zero, gyro=zero, gravity_leakage=False, imu_bandwidth_hz=0.0,
                   wheel_radius_error_sd=0.0, wheel_speed_noise_sd_mps=0.0,
                   wheel_speed_quantum_mps=0.0, steer_offset_sd_rad=0.0, steer_noise_sd_rad=0.0,
                   steer_resolution_rad=0.0, ref_velocity_noise_sd_mps=0.0,
                   ref_heading_gm_sd_rad=0.0, ref_heading_white_sd_rad=0.0, is_ideal=True)

    def replace(self, **changes: object) -> SensorConfig:
        return replace(self, **changes)  # type: ignore[arg-type]


def quantise(x: FloatArray, step: float) -> FloatArray:
    """Round to the nearest multiple of ``step`` (no-op for step 0)."""
    return np.round(x / step) * step if step > 0 else x


def inertial_errors(x: FloatArray, rate_hz: float, err: InertialErrors,
                    rng: np.random.Generator) -> FloatArray:
    """y = (1 + s) x + b + w_drift(t) + n, quantised; s, b drawn once, w a random walk."""
    n = x.size
    scale = 1.0 + err.scale_sd * rng.standard_normal()
    bias = err.bias_sd * rng.standard_normal()
    drift = np.cumsum(err.bias_drift_per_sqrt_s / math.sqrt(rate_hz) * rng.standard_normal(n))
    noise = err.noise_sd * rng.standard_normal(n)
    return quantise(scale * x + bias + drift + noise, err.quantum)


def _sensor_filter(x: FloatArray, fs_hz: float, bandwidth_hz: float) -> FloatArray:
    if bandwidth_hz <= 0:
        return x
    sos = signal.butter(2, bandwidth_hz, fs=fs_hz, output="sos")
    zi = signal.sosfilt_zi(sos) * x[0]
    return signal.sosfilt(sos, x, zi=zi)[0]


def gauss_markov(n: int, rate_hz: float, sd: float, tau_s: float,
                 rng: np.random.Generator) -> FloatArray:
    """First-order Gauss-Markov process with stationary σ ``sd`` and correlation time ``tau_s``."""
    if sd <= 0 or n == 0:
        return np.zeros(n)
    a = math.exp(-1.0 / (rate_hz * tau_s))
    w = rng.standard_normal(n) * sd * math.sqrt(1.0 - a * a)
    w[0] = sd * rng.standard_normal()
    return signal.lfilter([1.0], [1.0, -a], w)


def measure(truth: FloatArray, plant: PlantParams, config: SensorConfig,
            rng: np.random.Generator, meta: RecordingMeta) -> Recording:
    """Turn a 100 Hz truth (columns :data:`TRUTH_COLUMNS`) into a 50 Hz :class:`Recording`."""
    n100 = truth.shape[0] - truth.shape[0] % 2
    T = truth[:n100]

    def col(name: str) -> FloatArray:
        return T[:, TRUTH_COLUMNS.index(name)]

    fs = OUTPUT_RATE_HZ
    ax, ay = col("ax_mps2"), col("ay_mps2")
    if config.gravity_leakage:
        roll = plant.roll_gradient_rad_per_mps2 * col("ayf_mps2")
        pitch = -plant.pitch_gradient_rad_per_mps2 * col("axf_mps2")
        ay = ay * np.cos(roll) + G_MPS2 * np.sin(roll)
        ax = ax * np.cos(pitch) - G_MPS2 * np.sin(pitch)
    bw = config.imu_bandwidth_hz
    dec = slice(0, n100, 2)  # the sensor outputs every second sample of its filtered signal
    ax50 = _sensor_filter(ax, fs, bw)[dec]
    ay50 = _sensor_filter(ay, fs, bw)[dec]
    r50 = _sensor_filter(col("yaw_rate_radps"), fs, bw)[dec]
    ch: dict[str, FloatArray] = {
        "ax_mps2": inertial_errors(ax50, IN_CAR_RATE_HZ, config.accel, rng),
        "ay_mps2": inertial_errors(ay50, IN_CAR_RATE_HZ, config.accel, rng),
        "yaw_rate_radps": inertial_errors(r50, IN_CAR_RATE_HZ, config.gyro, rng),
    }
    for w in ("fl", "fr", "rl", "rr"):
        name = f"wheel_speed_{w}_mps"
        v = _sensor_filter(col(name), fs, bw)[dec]
        radius_err = 1.0 + config.wheel_radius_error_sd * rng.standard_normal()
        v = v * radius_err + config.wheel_speed_noise_sd_mps * rng.standard_normal(v.size)
        ch[name] = quantise(np.abs(v), config.wheel_speed_quantum_mps)
    sw = col("steering_wheel_angle_rad")[dec]
    sw = (sw + config.steer_offset_sd_rad * rng.standard_normal()
          + config.steer_noise_sd_rad * rng.standard_normal(sw.size))
    ch["steer_angle_rad"] = quantise(sw, config.steer_resolution_rad) / plant.vehicle.steering_ratio
    # ---------------- reference at 100 Hz, then anti-aliased to 50 Hz
    vx, vy = col("vx_mps"), col("vy_mps")
    e = (gauss_markov(n100, fs, config.ref_heading_gm_sd_rad, config.ref_heading_gm_time_s, rng)
         + config.ref_heading_white_sd_rad * rng.standard_normal(n100))
    sv = config.ref_velocity_noise_sd_mps
    vx_ref = vx * np.cos(e) + vy * np.sin(e) + sv * rng.standard_normal(n100)
    vy_ref = -vx * np.sin(e) + vy * np.cos(e) + sv * rng.standard_normal(n100)
    t100 = col("t_s")
    # β is the angle of the velocity vector: undefined at standstill, where it would be the
    # angle of the noise; like INS units that report slip only above a speed, it is 0 there
    beta_ref = np.where(np.hypot(vx_ref, vy_ref) >= REF_BETA_MIN_SPEED_MPS,
                        sideslip_from_velocity(vx_ref, vy_ref), 0.0)
    ref = Recording(t100, {"vx_ref_mps": vx_ref, "vy_ref_mps": vy_ref,
                           "beta_ref_rad": beta_ref},
                    RecordingMeta(name=meta.name, rate_hz=fs))
    ref50 = resample_recording(ref, IN_CAR_RATE_HZ)
    ch.update(ref50.channels)
    return Recording(t100[dec], ch, meta.with_note(
        "reference: 100 Hz with heading and velocity noise, resampled to 50 Hz "
        "(polyphase FIR, anti-aliased)"))

"""Scenarios: city driving and test-track maneuvers, as paths, speed profiles and steer tables.

A :class:`Scenario` tells the integrator what the driver does: follow a path (points every
``PATH_DS_M`` with their curvature and a speed profile, optional stop lines with waiting
times), or apply an open-loop steering-wheel table at 100 Hz (step steer, random steer, sine
with dwell) with a speed table (NaN = pedals released). Generators take a
``numpy.random.Generator`` so that a data set is a pure function of its seed.

City (Braunschweig-like, paper Section III): straights with 30-60 km/h limits, junction turns
(R 7-15 m), roundabouts, lane changes, gentle curves, traffic lights and stop-and-go queues;
drivers keep |ay| below 0.18-0.33 g.

Test track (Peine-like): ISO 4138 steady-state circle with slowly rising speed up to and past
the limit, ISO 7401 step steer and random steer, ISO 3888-2 double lane change, sine with dwell
(FMVSS 126 / UN R140), slalom, a handling circuit at 0.5-1.1 of the friction limit, and
ISO 7975 braking in a turn, straight-line braking — on dry (µ 1.0), wet (0.7) and snow (0.3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..kernels.cache import refresh_kernel_cache
from ..units import G_MPS2
from ..vehicle.dynamics import initial_state
from ..vehicle.presets import STADTPILOT_A6
from .drivers import PATH_DS_M, SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2, DriverParams

FloatArray = NDArray[np.float64]

MU_DRY, MU_WET, MU_SNOW = 1.0, 0.7, 0.3
#: Sample rate of the steer and speed tables, Hz (the driver rate).
TABLE_RATE_HZ = 100.0

_L = STADTPILOT_A6.wheelbase_m
_RATIO = STADTPILOT_A6.steering_ratio


@dataclass(frozen=True, eq=False)
class Scenario:
    """One run of the simulator: what the driver does, on which road, for how long."""

    name: str
    #: Scenario label written into the recording's metadata.
    label: str
    #: Road friction coefficient.
    mu: float
    duration_s: float
    #: Initial plant state (:func:`sideslip.vehicle.dynamics.initial_state`).
    x0: FloatArray
    #: Path, shape (n, 4): X (m), Y (m), curvature (1/m), speed profile (m/s), every 0.5 m.
    path: FloatArray | None = None
    stops_s: tuple[float, ...] = ()
    stops_dwell_s: tuple[float, ...] = ()
    #: Open-loop steering-wheel angle at 100 Hz, rad (None: follow the path).
    steer_table: FloatArray | None = None
    #: Speed reference at 100 Hz, m/s, NaN = coasting (None: the path's speed profile).
    speed_table: FloatArray | None = None
    driver: DriverParams = field(default_factory=DriverParams)
    #: "city" or "track".
    group: str = "city"


# --------------------------------------------------------------------------- paths
@dataclass
class PathBuilder:
    """Accumulates curvature pieces (clothoids: curvature linear in s) and speed caps."""

    kappa: list[FloatArray] = field(default_factory=list)
    vcap: list[FloatArray] = field(default_factory=list)
    #: Lateral-acceleration-limited (True) or fixed test speed (False) per point.
    lat_limited: list[NDArray[np.bool_]] = field(default_factory=list)
    stops: list[tuple[float, float]] = field(default_factory=list)

    @property
    def length_m(self) -> float:
        return sum(k.size for k in self.kappa) * PATH_DS_M

    def piece(self, length_m: float, k0: float, k1: float | None = None, vcap_mps: float = 30.0,
              lat_limited: bool = True) -> PathBuilder:
        n = max(1, int(round(length_m / PATH_DS_M)))
        k1 = k0 if k1 is None else k1
        self.kappa.append(np.linspace(k0, k1, n))
        self.vcap.append(np.full(n, vcap_mps))
        self.lat_limited.append(np.full(n, lat_limited))
        return self

    def arc(self, radius_m: float, angle_rad: float, vcap_mps: float = 30.0,
            transition_m: float = 8.0, lat_limited: bool = True) -> PathBuilder:
        """A circular arc (signed angle: + left) with clothoid entry and exit."""
        k = math.copysign(1.0 / radius_m, angle_rad)
        arc_len = abs(angle_rad) * radius_m
        tr = min(transition_m, 0.4 * arc_len)
        core = arc_len - tr  # two half-transitions of length tr each replace tr of the arc
        self.piece(tr, 0.0, k, vcap_mps, lat_limited)
        self.piece(max(core, PATH_DS_M), k, k, vcap_mps, lat_limited)
        self.piece(tr, k, 0.0, vcap_mps, lat_limited)
        return self

    def lane_change(self, offset_m: float, length_m: float, vcap_mps: float = 30.0,
                    lat_limited: bool = True) -> PathBuilder:
        """Sideways offset (+ left) over ``length_m`` with a sinusoidal curvature profile."""
        n = max(4, int(round(length_m / PATH_DS_M)))
        s = np.arange(n) * PATH_DS_M
        amp = 2.0 * math.pi * offset_m / length_m**2
        self.kappa.append(amp * np.sin(2.0 * math.pi * s / length_m))
        self.vcap.append(np.full(n, vcap_mps))
        self.lat_limited.append(np.full(n, lat_limited))
        return self

    def stop_here(self, dwell_s: float) -> PathBuilder:
        self.stops.append((self.length_m, dwell_s))
        return self

    def build(self, a_lat_mps2: float, a_acc_mps2: float, a_dec_mps2: float,
              v_start_mps: float = 0.0, psi0_rad: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """(path (n, 4), x0 at the path start)."""
        refresh_kernel_cache()  # before the first compiled call (_accel_limits)
        kappa = np.concatenate(self.kappa)
        vcap = np.concatenate(self.vcap)
        lat = np.concatenate(self.lat_limited)
        psi = psi0_rad + np.concatenate([[0.0], np.cumsum(kappa[:-1] * PATH_DS_M)])
        x = np.concatenate([[0.0], np.cumsum(np.cos(psi[:-1]) * PATH_DS_M)])
        y = np.concatenate([[0.0], np.cumsum(np.sin(psi[:-1]) * PATH_DS_M)])
        # speed limit from the curvature previewed over ±15 m (drivers slow before a bend)
        w = int(15.0 / PATH_DS_M)
        kabs = np.abs(kappa)
        kmax = _running_max(kabs, w)
        v = np.where(lat, np.minimum(vcap, np.sqrt(a_lat_mps2 / np.maximum(kmax, 1e-6))), vcap)
        v = _accel_limits(v, a_acc_mps2, a_dec_mps2, v_start_mps)
        path = np.column_stack([x, y, kappa, v])
        return path, initial_state(v_start_mps, psi0_rad)


def _running_max(a: FloatArray, w: int) -> FloatArray:
    from scipy.ndimage import maximum_filter1d

    return maximum_filter1d(a, size=2 * w + 1, mode="nearest")


@njit(cache=True)
def _accel_limits(v: FloatArray, a_acc: float, a_dec: float, v0: float) -> FloatArray:
    """Forward/backward pass: v[i+1]² ≤ v[i]² + 2 a ds (speed profile with accel limits)."""
    out = v.copy()
    out[0] = min(out[0], max(v0, 0.0))
    for i in range(1, out.shape[0]):
        out[i] = min(out[i], math.sqrt(out[i - 1] ** 2 + 2.0 * a_acc * PATH_DS_M))
    for i in range(out.shape[0] - 2, -1, -1):
        out[i] = min(out[i], math.sqrt(out[i + 1] ** 2 + 2.0 * a_dec * PATH_DS_M))
    return out


def _steer_for_ay(ay_mps2: float, v_mps: float) -> float:
    """Steering-wheel angle (rad) that gives ``ay`` in the linear range at speed ``v``: the
    ratio times the steady-state steer angle δ_ss = L·κ + K·a_y of
    :func:`~sideslip.vehicle.steady_state.steady_state_steer_rad` (small-angle form) at the
    curvature κ = a_y/v² (v² floored at 1 m²/s²), written as (L + K·v²)·a_y/v²: in this order
    of operations the simulated data sets were made (a reordering moves the steer tables'
    last bits)."""
    k = SIM_UNDERSTEER_GRADIENT_RAD_PER_MPS2
    return _RATIO * (_L + k * v_mps**2) * ay_mps2 / max(v_mps**2, 1.0)


def _n_tab(duration_s: float) -> int:
    return int(round(duration_s * TABLE_RATE_HZ))


# --------------------------------------------------------------------------- city
def city(rng: np.random.Generator, duration_s: float, mu: float, name: str) -> Scenario:
    """Urban driving: straights, junction turns, roundabouts, lane changes, lights, queues."""
    a_lat = rng.uniform(1.8, 3.2)
    a_acc = rng.uniform(1.0, 2.2)
    a_dec = rng.uniform(1.5, 2.8)
    b = PathBuilder()
    need_m = duration_s * 14.0 + 200.0
    b.piece(30.0, 0.0, vcap_mps=50 / 3.6)
    while b.length_m < need_m:
        kind = rng.choice(["straight", "turn", "roundabout", "lane", "curve", "queue"],
                          p=[0.30, 0.22, 0.10, 0.13, 0.15, 0.10])
        vlim = float(rng.choice([30.0, 50.0, 50.0, 50.0, 60.0])) / 3.6
        if kind == "straight":
            b.piece(rng.uniform(60.0, 350.0), 0.0, vcap_mps=vlim)
        elif kind == "turn":
            left = rng.random() < 0.5
            radius = rng.uniform(7.0, 15.0)
            if rng.random() < 0.5:
                b.piece(10.0, 0.0, vcap_mps=vlim).stop_here(rng.uniform(2.0, 35.0))
            b.arc(radius, (1 if left else -1) * rng.uniform(0.45, 0.55) * math.pi, vlim,
                  transition_m=6.0)
        elif kind == "roundabout":
            r_rb = rng.uniform(12.0, 25.0)
            through = rng.uniform(0.5, 1.6) * math.pi
            b.arc(15.0, -0.6, vlim, transition_m=5.0)
            b.arc(r_rb, through + 1.2, vlim, transition_m=5.0)
            b.arc(15.0, -0.6, vlim, transition_m=5.0)
        elif kind == "lane":
            b.piece(rng.uniform(20.0, 60.0), 0.0, vcap_mps=vlim)
            b.lane_change(rng.choice([-1, 1]) * 3.5, rng.uniform(30.0, 60.0), vlim)
        elif kind == "curve":
            b.arc(rng.uniform(60.0, 400.0), rng.choice([-1, 1]) * rng.uniform(0.2, 1.0), vlim)
        else:  # stop-and-go queue: several short stops on a straight
            for _ in range(int(rng.integers(2, 6))):
                b.piece(rng.uniform(8.0, 40.0), 0.0, vcap_mps=vlim).stop_here(
                    rng.uniform(1.5, 12.0))
    path, x0 = b.build(a_lat, a_acc, a_dec, 0.0, rng.uniform(-math.pi, math.pi))
    stops = tuple(s for s, _ in b.stops)
    dwell = tuple(d for _, d in b.stops)
    driver = DriverParams(accel_max_mps2=a_acc, accel_min_mps2=-a_dec - 0.5,
                          lookahead_time_s=rng.uniform(0.55, 0.8))
    return Scenario(name, "city", mu, duration_s, x0, path, stops, dwell, driver=driver,
                    group="city")


# --------------------------------------------------------------------------- test track
def _track_driver(rng: np.random.Generator) -> DriverParams:
    return DriverParams(accel_max_mps2=3.0, accel_min_mps2=-7.0, speed_gain_per_s=1.0,
                        lookahead_time_s=rng.uniform(0.5, 0.65), lookahead_min_m=5.0)


def iso4138_circle(rng: np.random.Generator, duration_s: float, mu: float,
                   name: str) -> Scenario:
    """ISO 4138 constant radius: speed rises slowly until past the friction limit, repeated."""
    radius = float(rng.choice([40.0, 60.0, 100.0]))
    sign = rng.choice([-1.0, 1.0])
    v_lim = math.sqrt(1.15 * mu * G_MPS2 * radius)
    v0 = min(5.0, 0.5 * v_lim)
    # reach the limit within ~60 % of the run (at least one slow ramp per run)
    ramp = max(rng.uniform(0.15, 0.35), (v_lim - v0) / (0.6 * duration_s))
    n = _n_tab(duration_s)
    t = np.arange(n) / TABLE_RATE_HZ
    # saw-tooth: ramp up to v_lim, brake down to v0 in 5 s, again
    period = (v_lim - v0) / ramp + 5.0
    tau = np.mod(t, period)
    up = v0 + ramp * tau
    down = v_lim - (v_lim - v0) * (tau - (v_lim - v0) / ramp) / 5.0
    speed = np.where(tau < (v_lim - v0) / ramp, up, down)
    laps = int(duration_s * v_lim / (2 * math.pi * radius)) + 2
    b = PathBuilder().piece(20.0, 0.0, vcap_mps=v_lim)
    for _ in range(laps):
        b.piece(2 * math.pi * radius, sign / radius, vcap_mps=v_lim, lat_limited=False)
    path, x0 = b.build(1e3, 1e3, 1e3, v0)
    x0 = initial_state(v0)
    return Scenario(name, "iso4138-circle", mu, duration_s, x0, path, speed_table=speed,
                    driver=_track_driver(rng), group="track")


def iso7401_step(rng: np.random.Generator, duration_s: float, mu: float, name: str) -> Scenario:
    """ISO 7401 step steer at constant speed: steps to 0.2-1.0 µg, held 3-4 s, released."""
    v = (80.0 if mu > 0.5 else 50.0) / 3.6 * rng.uniform(0.85, 1.1)
    n = _n_tab(duration_s)
    steer = np.zeros(n)
    k = int(3.0 * TABLE_RATE_HZ)
    while k < n:
        amp = _steer_for_ay(rng.uniform(0.2, 1.0) * mu * G_MPS2, v) * rng.choice([-1, 1])
        rise = int(0.15 * TABLE_RATE_HZ)
        hold = int(rng.uniform(3.0, 4.0) * TABLE_RATE_HZ)
        fall = int(0.4 * TABLE_RATE_HZ)
        seg = np.concatenate([np.linspace(0, amp, rise), np.full(hold, amp),
                              np.linspace(amp, 0, fall), np.zeros(int(4.0 * TABLE_RATE_HZ))])
        m = min(seg.size, n - k)
        steer[k:k + m] = seg[:m]
        k += seg.size
    return Scenario(name, "iso7401-step", mu, duration_s, initial_state(v), steer_table=steer,
                    speed_table=np.full(n, v), driver=_track_driver(rng), group="track")


def iso7401_random(rng: np.random.Generator, duration_s: float, mu: float,
                   name: str) -> Scenario:
    """ISO 7401 random steer: band-limited (≈ 0.1-1.5 Hz) steering at constant speed."""
    from scipy.signal import butter, sosfiltfilt

    v = (70.0 if mu > 0.5 else 45.0) / 3.6 * rng.uniform(0.85, 1.15)
    n = _n_tab(duration_s)
    sos = butter(2, [0.1, rng.uniform(0.8, 1.5)], btype="band", fs=TABLE_RATE_HZ, output="sos")
    w = sosfiltfilt(sos, rng.standard_normal(n + 400))[200:200 + n]
    w /= np.max(np.abs(w)) + 1e-12
    steer = _steer_for_ay(rng.uniform(0.5, 1.0) * mu * G_MPS2, v) * w
    ramp = np.clip(np.arange(n) / (2.0 * TABLE_RATE_HZ), 0, 1)
    return Scenario(name, "iso7401-random", mu, duration_s, initial_state(v),
                    steer_table=steer * ramp, speed_table=np.full(n, v),
                    driver=_track_driver(rng), group="track")


def sine_with_dwell(rng: np.random.Generator, duration_s: float, mu: float,
                    name: str) -> Scenario:
    """Sine with dwell (FMVSS 126): 0.7 Hz, 0.5 s dwell, amplitudes 1.5-6.5 × A(0.3 g)."""
    v = (80.0 if mu > 0.5 else 50.0) / 3.6
    n = _n_tab(duration_s)
    steer = np.zeros(n)
    speed = np.full(n, v)
    a03 = _steer_for_ay(0.3 * G_MPS2 * min(1.0, mu / 0.6), v)
    k = int(4.0 * TABLE_RATE_HZ)
    f = 0.7
    while k < n:
        factor = rng.uniform(1.5, 6.5) * (1.0 if mu > 0.5 else 0.6)
        amp = factor * a03 * rng.choice([-1, 1])
        t34 = np.arange(int(0.75 / f * TABLE_RATE_HZ)) / TABLE_RATE_HZ
        t4 = np.arange(int(0.25 / f * TABLE_RATE_HZ)) / TABLE_RATE_HZ
        seg = np.concatenate([amp * np.sin(2 * np.pi * f * t34), np.full(50, -amp),
                              -amp * np.cos(2 * np.pi * f * t4),
                              np.zeros(int(9.0 * TABLE_RATE_HZ))])
        m = min(seg.size, n - k)
        steer[k:k + m] = seg[:m]
        # pedals released from the start of the sine until 3 s after it, then back to speed
        coast = min(int((1.0 / f + 0.5 + 3.0) * TABLE_RATE_HZ), n - k)
        speed[k:k + coast] = np.nan
        k += seg.size
    return Scenario(name, "sine-with-dwell", mu, duration_s, initial_state(v),
                    steer_table=steer, speed_table=speed, driver=_track_driver(rng),
                    group="track")


def _loop_back(b: PathBuilder, v_mps: float, mu: float, sign: float) -> None:
    """A turn-around (two 90° bends and a straight) to return to the start of a test lane."""
    r = max(30.0, v_mps**2 / (0.5 * mu * G_MPS2))
    b.piece(40.0, 0.0, vcap_mps=v_mps)
    b.arc(r, sign * math.pi, vcap_mps=v_mps, transition_m=15.0)
    b.piece(150.0, 0.0, vcap_mps=v_mps)
    b.arc(r, sign * math.pi, vcap_mps=v_mps, transition_m=15.0)
    b.piece(40.0, 0.0, vcap_mps=v_mps)


def iso3888_dlc(rng: np.random.Generator, duration_s: float, mu: float, name: str) -> Scenario:
    """ISO 3888-2 double lane change (obstacle avoidance) at 50-80 km/h × √µ, repeated."""
    b = PathBuilder().piece(60.0, 0.0, vcap_mps=15.0)
    while b.length_m < duration_s * 25.0:
        v = rng.uniform(50.0, 80.0) / 3.6 * math.sqrt(mu)
        side = rng.choice([-1.0, 1.0])
        b.piece(60.0, 0.0, vcap_mps=v, lat_limited=False)
        b.lane_change(side * 3.5, 25.0, vcap_mps=v, lat_limited=False)
        b.piece(11.0, 0.0, vcap_mps=v, lat_limited=False)
        b.lane_change(-side * 3.5, 25.0, vcap_mps=v, lat_limited=False)
        b.piece(30.0, 0.0, vcap_mps=v, lat_limited=False)
        _loop_back(b, 15.0, mu, rng.choice([-1.0, 1.0]))
    path, x0 = b.build(0.45 * mu * G_MPS2, 3.0, 5.0 * mu, 10.0)
    return Scenario(name, "iso3888-dlc", mu, duration_s, x0, path, driver=_track_driver(rng),
                    group="track")


def slalom(rng: np.random.Generator, duration_s: float, mu: float, name: str) -> Scenario:
    """Slalom through cones 18 m apart (±1.2 m), speed set for 0.4-0.95 µg peaks."""
    b = PathBuilder().piece(60.0, 0.0, vcap_mps=12.0)
    half = 18.0
    amp_k = 1.2 * (math.pi / half) ** 2
    while b.length_m < duration_s * 22.0:
        v = math.sqrt(rng.uniform(0.4, 0.95) * mu * G_MPS2 / amp_k)
        sign = rng.choice([-1.0, 1.0])
        n = int(rng.integers(6, 10)) * int(2 * half / PATH_DS_M)
        s = np.arange(n) * PATH_DS_M
        b.piece(50.0, 0.0, vcap_mps=v, lat_limited=False)
        b.kappa.append(sign * amp_k * np.sin(math.pi * s / half))
        b.vcap.append(np.full(n, v))
        b.lat_limited.append(np.zeros(n, dtype=bool))
        b.piece(30.0, 0.0, vcap_mps=v, lat_limited=False)
        _loop_back(b, 14.0, mu, rng.choice([-1.0, 1.0]))
    path, x0 = b.build(0.45 * mu * G_MPS2, 3.0, 5.0 * mu, 10.0)
    return Scenario(name, "slalom", mu, duration_s, x0, path, driver=_track_driver(rng),
                    group="track")


def handling_circuit(rng: np.random.Generator, duration_s: float, mu: float,
                     name: str) -> Scenario:
    """A handling circuit driven at 0.5-1.1 of the friction limit (laps of random corners)."""
    level = rng.uniform(0.5, 1.1)
    corners = []
    total = 0.0
    while total < 2 * math.pi - 0.5:
        ang = rng.uniform(0.4, 1.8)
        corners.append((rng.uniform(25.0, 150.0), ang))
        total += ang
    lap = PathBuilder()
    for r, ang in corners:
        lap.piece(rng.uniform(40.0, 200.0), 0.0, vcap_mps=45.0)
        if rng.random() < 0.25:  # an S-bend against the lap direction
            lap.arc(r, -0.5 * ang, 45.0, transition_m=12.0)
            lap.arc(r, 0.5 * ang, 45.0, transition_m=12.0)
        lap.arc(r, ang, 45.0, transition_m=12.0)
    sign = rng.choice([-1.0, 1.0])
    b = PathBuilder().piece(30.0, 0.0, vcap_mps=20.0)
    while b.length_m < duration_s * 30.0:
        for k, v, ll in zip(lap.kappa, lap.vcap, lap.lat_limited, strict=True):
            b.kappa.append(sign * k)
            b.vcap.append(v)
            b.lat_limited.append(ll)
    a_lat = level * mu * G_MPS2
    path, x0 = b.build(a_lat, 3.0, min(9.0, 0.9 * mu * G_MPS2), 10.0)
    driver = _track_driver(rng)
    return Scenario(name, "handling-circuit", mu, duration_s, x0, path, driver=driver,
                    group="track")


def iso7975_brake_in_turn(rng: np.random.Generator, duration_s: float, mu: float,
                          name: str) -> Scenario:
    """ISO 7975 braking in a turn: steady circle at 0.4-0.7 µg, then braking 0.3-0.6 µg."""
    radius = float(rng.choice([40.0, 100.0]))
    sign = rng.choice([-1.0, 1.0])
    n = _n_tab(duration_s)
    speed = np.empty(n)
    k = 0
    while k < n:
        v = math.sqrt(rng.uniform(0.4, 0.7) * mu * G_MPS2 * radius)
        dec = rng.uniform(0.3, 0.6) * mu * G_MPS2
        v_low = 0.4 * v
        seg = np.concatenate([np.full(int(8 * TABLE_RATE_HZ), v),
                              v - dec * np.arange(int((v - v_low) / dec * TABLE_RATE_HZ))
                              / TABLE_RATE_HZ,
                              np.full(int(2 * TABLE_RATE_HZ), v_low),
                              np.linspace(v_low, v, int(6 * TABLE_RATE_HZ))])
        m = min(seg.size, n - k)
        speed[k:k + m] = seg[:m]
        k += seg.size
    laps = int(duration_s * float(np.max(speed)) / (2 * math.pi * radius)) + 2
    b = PathBuilder().piece(20.0, 0.0, vcap_mps=30.0)
    for _ in range(laps):
        b.piece(2 * math.pi * radius, sign / radius, vcap_mps=40.0, lat_limited=False)
    path, _ = b.build(1e3, 1e3, 1e3, speed[0])
    return Scenario(name, "iso7975-brake-in-turn", mu, duration_s, initial_state(speed[0]),
                    path, speed_table=speed, driver=_track_driver(rng), group="track")


def straight_braking(rng: np.random.Generator, duration_s: float, mu: float,
                     name: str) -> Scenario:
    """Straight-line braking from 60-100 km/h × √µ at 0.5-1.0 µg (ABS-like limit), repeated."""
    n = _n_tab(duration_s)
    speed = np.empty(n)
    k = 0
    while k < n:
        v = rng.uniform(60.0, 100.0) / 3.6 * math.sqrt(mu)
        dec = rng.uniform(0.5, 1.0) * mu * G_MPS2
        v_low = rng.uniform(0.0, 0.3) * v
        seg = np.concatenate([np.linspace(v_low, v, int((v - v_low) / 2.5 * TABLE_RATE_HZ)),
                              np.full(int(3 * TABLE_RATE_HZ), v),
                              v - dec * np.arange(int((v - v_low) / dec * TABLE_RATE_HZ))
                              / TABLE_RATE_HZ, np.full(int(2 * TABLE_RATE_HZ), v_low)])
        m = min(seg.size, n - k)
        speed[k:k + m] = seg[:m]
        k += seg.size
    b = PathBuilder().piece(20.0, 0.0, vcap_mps=40.0)
    while b.length_m < duration_s * 30.0:
        b.piece(600.0, 0.0, vcap_mps=40.0, lat_limited=False)
        b.arc(60.0, rng.choice([-1.0, 1.0]) * math.pi, vcap_mps=40.0, lat_limited=False)
    path, _ = b.build(1e3, 1e3, 1e3, speed[0])
    return Scenario(name, "straight-braking", mu, duration_s, initial_state(speed[0]), path,
                    speed_table=speed, driver=DriverParams(accel_max_mps2=3.0,
                                                           accel_min_mps2=-12.0,
                                                           speed_gain_per_s=2.0),
                    group="track")


#: Test-track maneuvers and their share of the test-track time.
TRACK_MANEUVERS: dict[str, tuple[Callable[..., Scenario], float]] = {
    "iso4138-circle": (iso4138_circle, 0.14),
    "iso7401-step": (iso7401_step, 0.12),
    "iso7401-random": (iso7401_random, 0.12),
    "iso3888-dlc": (iso3888_dlc, 0.12),
    "sine-with-dwell": (sine_with_dwell, 0.12),
    "slalom": (slalom, 0.10),
    "handling-circuit": (handling_circuit, 0.20),
    "iso7975-brake-in-turn": (iso7975_brake_in_turn, 0.08),
    "straight-braking": (straight_braking, 0.06),
}

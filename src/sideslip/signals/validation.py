"""Validation that names the problem: channel, time span, values, and the fix to try.

Nothing here repairs silently. :func:`validate` raises on the first problem;
:func:`split_at_gaps` is the one documented repair (its notes travel in the metadata).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ChannelMissingError, NonFiniteError, SignalError, TimeBaseError, UnitError
from ..frames import sideslip_from_velocity, wrap_angle
from ..units import G_MPS2
from ..vehicle.presets import VehicleParams
from ..vehicle.steady_state import kinematic_steer_rad
from .derived import MIN_SPEED_MPS, reference_speed, vehicle_speed
from .recording import Recording
from .schema import CHANNELS, OBSERVER_RATE_HZ, WHEEL_SPEEDS


@dataclass(frozen=True)
class Gap:
    """A gap in a time base: samples ``index`` and ``index + 1`` are ``t1 - t0`` apart."""

    index: int
    t0_s: float
    t1_s: float

    @property
    def length_s(self) -> float:
        return self.t1_s - self.t0_s


def runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Half-open index ranges ``[start, stop)`` where ``mask`` is True."""
    m = np.asarray(mask, dtype=np.int8)
    if m.size == 0:
        return []
    edges = np.diff(np.concatenate(([0], m, [0])))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def _span(t: NDArray[np.float64], start: int, stop: int) -> str:
    return f"t={t[start]:.3f}-{t[stop - 1]:.3f} s"


def check_finite(rec: Recording, names: Iterable[str] | None = None) -> None:
    """Raise :class:`NonFiniteError` naming the first channel with NaN/inf and its runs."""
    for name in names if names is not None else rec.names:
        v = rec[name]
        bad = ~np.isfinite(v)
        if bad.any():
            r = runs(bad)
            spans = "; ".join(_span(rec.t_s, a, b) for a, b in r[:3])
            more = f" and {len(r) - 3} more runs" if len(r) > 3 else ""
            raise NonFiniteError(
                f"{rec.meta.name}: channel {name} has {int(bad.sum())} NaN/inf samples in "
                f"{len(r)} run(s): {spans}{more}. Fix the log, cut these spans, or (readers) "
                "pass interpolate_nan_s to fill short runs (the filled samples are reported)."
            )


def find_gaps(t_s: NDArray[np.float64], rate_hz: float, tolerance: float = 1.5) -> list[Gap]:
    """Steps of the time base longer than ``tolerance`` nominal sample periods."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.size < 2:
        return []
    dt = np.diff(t)
    idx = np.flatnonzero(dt > tolerance / rate_hz)
    return [Gap(int(i), float(t[i]), float(t[i + 1])) for i in idx]


def check_time_base(rec: Recording, tolerance: float = 1.5) -> None:
    """Raise :class:`TimeBaseError` if the time base has gaps or is off its nominal rate."""
    gaps = find_gaps(rec.t_s, rec.meta.rate_hz, tolerance)
    if gaps:
        g = gaps[0]
        raise TimeBaseError(
            f"{rec.meta.name}: {len(gaps)} time gap(s) in a {rec.meta.rate_hz:g} Hz log, the first "
            f"{g.length_s * 1e3:.0f} ms long at t={g.t0_s:.3f}-{g.t1_s:.3f} s. Split the log at "
            "its gaps (sideslip.signals.split_at_gaps) or resample it onto a uniform grid."
        )
    if len(rec) >= 3:
        dt = np.median(np.diff(rec.t_s))
        if abs(dt * rec.meta.rate_hz - 1.0) > 0.01:
            raise TimeBaseError(
                f"{rec.meta.name}: median sample period {dt * 1e3:.3f} ms does not match the "
                f"declared rate {rec.meta.rate_hz:g} Hz; is t_s in seconds?"
            )


def check_rate(rec: Recording, rate_hz: float = OBSERVER_RATE_HZ) -> None:
    """Raise :class:`TimeBaseError` unless ``rec`` is sampled at ``rate_hz`` (``meta.rate_hz``).

    The observers run at :data:`~sideslip.signals.schema.OBSERVER_RATE_HZ`: the input
    monitor's time constants assume it, and fitted observers (a tuned EKF, a trained network)
    were fitted on data at that rate.
    A log read at its native rate (:func:`sideslip.io.read`) must be resampled first; the
    error names the recording, its rate and both ways to do so.
    """
    if abs(rec.meta.rate_hz - rate_hz) <= 1e-6 * rate_hz:
        return
    raise TimeBaseError(
        f"{rec.meta.name}: sampled at {rec.meta.rate_hz:g} Hz, but the observers run at "
        f"{rate_hz:g} Hz. Read the log with sideslip.io.load(path, rate_hz={rate_hz:g}) "
        "(sideslip.io.read keeps the log's native rate), or resample the recording with "
        f"sideslip.signals.resample_recording(rec, {rate_hz:g}).")


def split_at_gaps(rec: Recording, tolerance: float = 1.5,
                  min_length_s: float = 1.0) -> list[Recording]:
    """Split a recording at its time gaps into segments (a documented repair).

    Each segment's metadata gets ``segment`` = its index and a note naming the gap; segments
    shorter than ``min_length_s`` are dropped and that is noted too.
    """
    gaps = find_gaps(rec.t_s, rec.meta.rate_hz, tolerance)
    if not gaps:
        return [rec]
    bounds = [0, *[g.index + 1 for g in gaps], len(rec)]
    out: list[Recording] = []
    dropped: list[str] = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if b - a < 2 or (rec.t_s[b - 1] - rec.t_s[a]) < min_length_s:
            dropped.append(_span(rec.t_s, a, b))
            continue
        out.append(rec.slice(a, b))
    notes = [f"split at {len(gaps)} time gap(s) (first at t={gaps[0].t0_s:.3f} s, "
             f"{gaps[0].length_s * 1e3:.0f} ms) into {len(out)} segment(s)"]
    if dropped:
        notes.append(f"dropped {len(dropped)} segment(s) shorter than {min_length_s} s: "
                     + ", ".join(dropped[:3]))
    return [
        seg.with_meta(segment=i, name=f"{rec.meta.name}#{i}", notes=(*rec.meta.notes, *notes))
        for i, seg in enumerate(out)
    ]


def check_ranges(rec: Recording) -> None:
    """Raise :class:`UnitError` where a channel exceeds what is plausible in its SI unit."""
    hints = {
        "rad": "degrees (multiply by π/180) or a steering-wheel angle (divide by the ratio)",
        "rad/s": "deg/s (multiply by π/180)",
        "m/s": "km/h (divide by 3.6)",
        "m/s^2": "a wrong scale",
    }
    for name in rec.names:
        ch = CHANNELS[name]
        v = rec[name]
        finite = np.isfinite(v)
        if name == "beta_ref_rad":  # β = atan2(vy, vx) is undefined at standstill
            finite &= _reference_moving(rec)
        if not finite.any():
            continue
        i = int(np.nanargmax(np.where(finite, np.abs(v), -np.inf)))
        if abs(v[i]) > ch.plausible_max:
            raise UnitError(
                f"{rec.meta.name}: channel {name} reaches {v[i]:.4g} {ch.unit} at "
                f"t={rec.t_s[i]:.3f} s, above the plausible {ch.plausible_max:g} {ch.unit}; "
                f"the source is probably in {hints.get(ch.unit, 'another unit')}. Declare its "
                "unit in the mapping file."
            )


#: Accepted slope of ay on v·r (see :func:`check_consistency`).
LATERAL_SLOPE_RANGE = (0.45, 1.8)
#: A regression judges a log only where it explains the data: |correlation| at least this…
MIN_CORRELATION = 0.5
#: …and the regressor varying by at least this (standard deviation over the moving samples):
#: v·r, m/s² (about 0.03 g: gentle city curves give 1-2 m/s²), and the yaw rate, rad/s.
MIN_STD_VR_MPS2 = 0.3
MIN_STD_YAW_RATE_RADPS = 0.02


def _regression(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[float, float]:
    """Least-squares slope of ``y = k·x + c`` and the correlation of x and y (with an
    intercept: a sensor offset or a banked road moves c, not k)."""
    dx, dy = x - x.mean(), y - y.mean()
    sxx, syy = float(dx @ dx), float(dy @ dy)
    if sxx <= 0 or syy <= 0:
        return 0.0, 0.0
    sxy = float(dx @ dy)
    return sxy / sxx, sxy / np.sqrt(sxx * syy)


def _moving_span(rec: Recording, sel: NDArray[np.bool_]) -> str:
    idx = np.flatnonzero(sel)
    return f"t={rec.t_s[idx[0]]:.1f}-{rec.t_s[idx[-1]]:.1f} s"


def check_consistency(rec: Recording, min_moving_s: float = 2.0) -> None:
    """Physics cross-checks that catch wrong units and flipped signs, at any excitation.

    * Lateral: ay = v·r + v̇y, and v̇y averages out, so the regression of ay on v·r over all
      moving samples (v > :data:`~sideslip.signals.derived.MIN_SPEED_MPS`) has slope ≈ +1
      (accepted: :data:`LATERAL_SLOPE_RANGE`). Slope ≈ 0.1 means ay in g, ≈ 0.28 the speed in
      km/h, ≈ 2.2 in mph, ≈ −1 a flipped sign of ay or of the yaw rate (ISO 8855: y left, yaw
      rate counter-clockwise; the steering angle tells which). The log is judged where it
      moved for ``min_moving_s`` with v·r varying (std ≥ :data:`MIN_STD_VR_MPS2`) and
      |corr(ay, v·r)| ≥ :data:`MIN_CORRELATION`: a gentle 20 s city drive suffices. Measured:
      slope 0.85-1.04 at correlation 0.72-0.80 on the ME227 runs (their ay is noisy), 0.99 at
      0.98 on the race car (stanford-250lm), 0.71-1.11 at ≥ 0.87 on the simulated data sets.
    * Steering: δ and r rise and fall together when driving forward (left steer = left turn):
      corr(δ, r) ≤ −:data:`MIN_CORRELATION` over the moving samples (yaw rate std ≥
      :data:`MIN_STD_YAW_RATE_RADPS`) means a flipped steering sign (the real logs: ≥ 0.97).
    """
    if not rec.has("ay_mps2", "yaw_rate_radps") or not (
        rec.has_wheel_speeds or "speed_mps" in rec
    ):
        return
    v = vehicle_speed(rec)
    r = rec["yaw_rate_radps"]
    ay = rec["ay_mps2"]
    vr = v * r
    steer = rec["steer_angle_rad"] if "steer_angle_rad" in rec else None
    moving = np.isfinite(vr) & np.isfinite(ay) & (v > MIN_SPEED_MPS)
    if steer is not None:
        moving &= np.isfinite(steer)
    n = int(moving.sum())
    if n < max(50, int(min_moving_s * rec.meta.rate_hz)):
        return
    k, rho = _regression(vr[moving], ay[moving])
    judged = float(np.std(vr[moving])) >= MIN_STD_VR_MPS2 and abs(rho) >= MIN_CORRELATION
    if judged and not LATERAL_SLOPE_RANGE[0] < k < LATERAL_SLOPE_RANGE[1]:
        flip = _which_flipped(r[moving], ay[moving], None if steer is None else steer[moving])
        candidates = {
            "ay_mps2 is in g (multiply by 9.80665)": 1.0 / G_MPS2,
            "the speed channels are in km/h (divide by 3.6)": 1.0 / 3.6,
            flip: -1.0,
            "the speed channels are in mph": 1 / 0.44704,
        }
        best = min(candidates, key=lambda c: abs(np.log(abs(k) / abs(candidates[c])))
                   + (0 if np.sign(k) == np.sign(candidates[c]) else 10))
        raise UnitError(
            f"{rec.meta.name}: ay_mps2 against speed · yaw_rate_radps has slope {k:.3g} "
            f"(correlation {rho:.2f}) over {n} moving samples ({_moving_span(rec, moving)}, "
            f"|ay| up to {float(np.max(np.abs(ay[moving]))):.2g} m/s²); a consistent log gives "
            f"≈ 1. Most likely {best}.")
    if steer is not None and float(np.std(r[moving])) >= MIN_STD_YAW_RATE_RADPS:
        _, rho_d = _regression(r[moving], steer[moving])
        if rho_d <= -MIN_CORRELATION:
            raise UnitError(
                f"{rec.meta.name}: steer_angle_rad and yaw_rate_radps are anti-correlated "
                f"(correlation {rho_d:.2f} over {n} moving samples, {_moving_span(rec, moving)})"
                "; the steering sign is probably flipped (ISO 8855: left steer positive). Set "
                "sign = -1 for the steering column in the mapping file.")


def _which_flipped(r: NDArray[np.float64], ay: NDArray[np.float64],
                   steer: NDArray[np.float64] | None) -> str:
    """Which sign is flipped when ay opposes v·r: the steering angle sides with the right one."""
    generic = "ay_mps2 or yaw_rate_radps has the wrong sign (ISO 8855: y left, yaw CCW)"
    if steer is None or float(np.std(steer)) == 0.0:
        return generic
    _, with_r = _regression(r, steer)
    _, with_ay = _regression(ay, steer)
    if with_r >= MIN_CORRELATION and with_ay <= -MIN_CORRELATION:
        return ("the sign of ay_mps2 is flipped (steering and yaw rate agree, ay opposes both; "
                "ISO 8855: y left): set sign = -1 for its column")
    if with_ay >= MIN_CORRELATION and with_r <= -MIN_CORRELATION:
        return ("the sign of yaw_rate_radps is flipped (steering and ay agree, the yaw rate "
                "opposes both; ISO 8855: counter-clockwise positive): set sign = -1 for its "
                "column")
    return generic


def _reference_moving(rec: Recording) -> NDArray[np.bool_]:
    """Samples moving at ≥ :data:`~sideslip.signals.derived.MIN_SPEED_MPS` by the reference
    speed (else the in-car speed; all samples where a log has neither)."""
    try:
        return np.asarray(reference_speed(rec) >= MIN_SPEED_MPS)
    except ChannelMissingError:
        return np.ones(len(rec), dtype=bool)


#: Largest accepted disagreement between beta_ref_rad and atan2(vy_ref_mps, vx_ref_mps), rad,
#: and the time it must last to count (see :func:`check_reference`).
REFERENCE_TOLERANCE_RAD = float(np.radians(1.0))
REFERENCE_MIN_DISAGREEMENT_S = 0.2


def check_reference(rec: Recording) -> None:
    """Raise :class:`UnitError` where ``beta_ref_rad`` and the reference velocities disagree.

    They are one quantity: β = atan2(vy, vx) at the CoG (:mod:`sideslip.frames`). Over the
    moving samples (reference speed ≥ :data:`~sideslip.signals.derived.MIN_SPEED_MPS`; at
    standstill β is undefined) they must agree within :data:`REFERENCE_TOLERANCE_RAD` (1°)
    except for at most :data:`REFERENCE_MIN_DISAGREEMENT_S` of samples. Why 1°: an INS
    derives both from one solution (the real logs agree within 0.005°), and anti-aliased
    resampling moves them apart by far less; a reference that disagrees with itself by more
    than the observers' typical error (about 1°) cannot score them. A β at another point than
    the velocities (a lever arm Δx gives Δβ ≈ Δx·r/v, 3° at 1 m, 0.5 rad/s, 10 m/s), a flipped
    vy or β, or β in degrees is caught; the message names the span, the disagreement and the
    likely cause.
    """
    if not rec.has("vx_ref_mps", "vy_ref_mps", "beta_ref_rad"):
        return
    from_v = sideslip_from_velocity(rec["vx_ref_mps"], rec["vy_ref_mps"])
    beta = rec["beta_ref_rad"]
    sel = _reference_moving(rec) & np.isfinite(from_v) & np.isfinite(beta)
    diff = np.where(sel, np.abs(wrap_angle(beta - from_v)), 0.0)
    bad = diff > REFERENCE_TOLERANCE_RAD
    if bad.sum() <= REFERENCE_MIN_DISAGREEMENT_S * rec.meta.rate_hz:
        return
    first = runs(bad)[0]
    worst = int(np.argmax(diff))
    k, rho = _regression(from_v[sel], beta[sel])
    if rho <= -MIN_CORRELATION and k < 0:
        cause = ("beta_ref_rad ≈ −atan2(vy, vx): the sign of vy_ref_mps or of beta_ref_rad is "
                 "flipped (ISO 8855: y left, β positive to the left)")
    elif rho >= MIN_CORRELATION and 30.0 < k < 100.0:
        cause = "beta_ref_rad is in degrees (declare unit = \"deg\")"
    elif rho >= MIN_CORRELATION and (0.2 < k < 0.35 or 2.8 < k < 5.0):
        cause = "vx_ref_mps and vy_ref_mps are in different units (one in km/h?)"
    else:
        cause = ("they come from different sensors or points (β at the sensor, velocities at "
                 "the CoG) or are shifted in time; map only the one measured at the CoG")
    raise UnitError(
        f"{rec.meta.name}: beta_ref_rad and atan2(vy_ref_mps, vx_ref_mps) disagree by more "
        f"than {np.degrees(REFERENCE_TOLERANCE_RAD):g}° in {int(bad.sum())} of "
        f"{int(sel.sum())} moving samples, first at {_span(rec.t_s, *first)}; largest "
        f"{np.degrees(diff[worst]):.2f}° at t={rec.t_s[worst]:.2f} s (β_ref "
        f"{np.degrees(beta[worst]):.2f}°, from the velocities {np.degrees(from_v[worst]):.2f}°)"
        f"; regression slope {k:.3g}. They are one quantity (β = atan2(vy, vx) at the CoG). "
        f"Most likely {cause}.")


def check_wheel_speeds(rec: Recording) -> None:
    """Wheel speeds must agree with each other within a factor (one in rad/s, one in km/h…)."""
    if not rec.has_wheel_speeds:
        return
    w = np.column_stack([rec[n] for n in WHEEL_SPEEDS])
    moving = np.all(np.isfinite(w), axis=1) & (np.median(w, axis=1) > MIN_SPEED_MPS)
    if moving.sum() < 50:
        return
    med = np.median(w[moving], axis=0)
    ref = np.median(med)
    for name, m in zip(WHEEL_SPEEDS, med, strict=True):
        if not 0.7 < m / ref < 1.4:
            raise UnitError(
                f"{rec.meta.name}: {name} has median {m:.3g} m/s while moving, the four wheels' "
                f"median is {ref:.3g} m/s (ratio {m / ref:.3g}); check its unit and scale."
            )


#: Channels checked for a dead (constant) or saturating sensor: the inertial ones, whose noise
#: never repeats one value over a whole drive. (A steering angle or a speed may legitimately
#: be constant for a whole straight drive at constant speed.)
_LIVE_CHANNELS = ("ax_mps2", "ay_mps2", "yaw_rate_radps")


def check_live(rec: Recording, min_moving_s: float = 10.0, clip_fraction: float = 0.02) -> None:
    """Raise :class:`SignalError` for an inertial channel that is dead or clipped while moving.

    * *stuck*: exactly one value over the whole log although the car moved for at least
      ``min_moving_s`` and the other channels show the value should have changed (a dead
      sensor, or a mapping pointing at a constant column);
    * *clipped* (ay and yaw rate): more than ``clip_fraction`` of the moving samples (and at
      least 0.5 s) sit exactly at the channel's extreme value *and* physics says the true value
      was beyond it there: the median of |v·r| (for ay) or |ay/v| (for the yaw rate) over those
      samples exceeds the plateau by more than 15 %. (A steady circle also repeats its extreme
      value, but there v·r = ay.) β estimated from a clipped ay or yaw rate is silently wrong.
    """
    try:
        v = np.abs(vehicle_speed(rec))
    except KeyError:
        return
    moving = np.isfinite(v) & (v > MIN_SPEED_MPS)
    if moving.sum() < min_moving_s * rec.meta.rate_hz:
        return
    idx = np.flatnonzero(moving)
    span = f"t={rec.t_s[idx[0]]:.1f}-{rec.t_s[idx[-1]]:.1f} s"
    # A constant channel is only "dead" when physics says it should have moved: ax while the
    # speed changed by more than 2 m/s, ay while |v·r| exceeded 1 m/s² for 2 s, the yaw rate
    # while |ay| did. (An ideal simulated sensor at constant speed may well be constant.)
    vm = v[moving]
    evidence = {"ax_mps2": float(np.ptp(vm)) > 2.0}
    if rec.has("ay_mps2", "yaw_rate_radps"):
        two_s = 2.0 * rec.meta.rate_hz
        evidence["ay_mps2"] = bool(np.sum(np.abs(vm * rec["yaw_rate_radps"][moving]) > 1.0)
                                   > two_s)
        evidence["yaw_rate_radps"] = bool(np.sum(np.abs(rec["ay_mps2"][moving]) > 1.0) > two_s)
    for name in _LIVE_CHANNELS:
        if name not in rec:
            continue
        x = rec[name][moving]
        if np.all(x == x[0]) and evidence.get(name, False):
            raise SignalError(
                f"{rec.meta.name}: channel {name} is constant at {x[0]:.6g} over all "
                f"{x.size} moving samples ({span}) although the other channels show it "
                "should change: a dead sensor or a constant column. Check the mapping, or "
                "leave the channel out."
            )
    if not rec.has("ay_mps2", "yaw_rate_radps"):
        return
    ay, r = rec["ay_mps2"][moving], rec["yaw_rate_radps"][moving]
    implied = {"ay_mps2": (ay, np.abs(vm * r), "|v·r|"),
               "yaw_rate_radps": (r, np.abs(ay / vm), "|ay/v|")}
    for name, (x, truth, label) in implied.items():
        for extreme in (x.max(), x.min()):
            at = np.flatnonzero(x == extreme)
            if extreme == 0 or at.size < max(clip_fraction * x.size, 0.5 * rec.meta.rate_hz):
                continue
            ratio = float(np.median(truth[at]) / abs(extreme))
            if ratio > 1.15:
                t_at = rec.t_s[idx[at]]
                raise SignalError(
                    f"{rec.meta.name}: channel {name} sits at its extreme value {extreme:.6g} "
                    f"for {at.size} samples ({at.size / x.size * 100:.1f} % of the moving "
                    f"samples, first at t={t_at[0]:.2f} s) while {label} there is "
                    f"{ratio:.2f}× larger: the sensor saturates. Use a sensor with a larger "
                    "range or cut the clipped spans."
                )


#: Accepted range of δ / δ_kin (see :func:`check_steering_scale`).
STEER_SCALE_RANGE = (0.4, 5.0)


def check_steering_scale(rec: Recording, vehicle: VehicleParams, steering_ratio: float | None,
                         min_cornering_s: float = 2.0) -> None:
    """Raise :class:`UnitError` where the road-wheel angle is off the kinematic one by a factor.

    In a turn the road-wheel angle is near the kinematic (Ackermann) angle
    δ_kin = L·r/v, larger by the understeer term K·ay (Gillespie, eq. 6-15;
    :mod:`sideslip.vehicle.steady_state`). The median of
    δ/δ_kin over at least ``min_cornering_s`` of cornering (|r| > 0.1 rad/s,
    v > :data:`~sideslip.signals.derived.MIN_SPEED_MPS`, |δ_kin| > 0.01 rad) must lie in
    :data:`STEER_SCALE_RANGE`. Measured on the real logs: 1.10 on each of the 31 ME227 runs,
    1.71 on the race car at the limit (stanford-250lm). A steering-wheel angle mapped as a
    road-wheel angle gives ≈ the steering ratio (12-20); a road-wheel angle declared
    ``steering_wheel = true`` gives ≈ 1/ratio; degrees declared as rad ≈ 57.
    ``steering_ratio`` is the one the mapping divided by (None: the vehicle's).
    """
    if not (rec.has("steer_angle_rad", "yaw_rate_radps")
            and (rec.has_wheel_speeds or "speed_mps" in rec)):
        return
    v = vehicle_speed(rec, vehicle)
    r = rec["yaw_rate_radps"]
    d = rec["steer_angle_rad"]
    kin = kinematic_steer_rad(r, np.maximum(v, 0.1), vehicle.wheelbase_m, True)
    sel = (v > MIN_SPEED_MPS) & (np.abs(r) > 0.1) & (np.abs(kin) > 0.01) & np.isfinite(d)
    if sel.sum() < max(50, int(min_cornering_s * rec.meta.rate_hz)):
        return
    k = float(np.median(d[sel] / kin[sel]))
    lo, hi = STEER_SCALE_RANGE
    if lo < k < hi or k <= 0:  # k <= 0: a flipped sign, reported by check_consistency
        return
    idx = np.flatnonzero(sel)
    ratio = steering_ratio or vehicle.steering_ratio
    candidates = {
        "a steering-wheel angle mapped as the road-wheel angle: set steering_wheel = true "
        f"(ratio {vehicle.steering_ratio:g} of {vehicle.name})": vehicle.steering_ratio,
        "a road-wheel angle declared steering_wheel = true (remove it)": 1.0 / ratio,
        "degrees declared as rad (unit = \"deg\")": 180.0 / np.pi,
        "rad declared as degrees (unit = \"rad\")": np.pi / 180.0,
    }
    best = min(candidates, key=lambda c: abs(np.log(k / candidates[c])))
    raise UnitError(
        f"{rec.meta.name}: steer_angle_rad is {k:.3g} × the kinematic angle L·r/v (L = "
        f"{vehicle.wheelbase_m:g} m) over {int(sel.sum())} cornering samples "
        f"(t={rec.t_s[idx[0]]:.1f}-{rec.t_s[idx[-1]]:.1f} s); a consistent log gives 1-2. "
        f"Most likely {best}.")


def validate(rec: Recording, *, require: Iterable[str] = (), gaps: bool = True) -> Recording:
    """Run every check; return ``rec`` unchanged or raise the first problem found."""
    rec.require(*require)
    check_finite(rec)
    if gaps:
        check_time_base(rec)
    check_ranges(rec)
    check_wheel_speeds(rec)
    check_consistency(rec)
    check_reference(rec)
    check_live(rec)
    return rec

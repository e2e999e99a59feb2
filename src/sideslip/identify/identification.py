"""Identify a car's parameters from its logs, without a reference side-slip sensor.

:func:`identify_vehicle` estimates, in this order (each step uses the ones before it):

1. **Wheel-speed scale** s = v_wheels / v_true: against a GNSS/INS speed (``vx_ref_mps``)
   where the log has one, least squares over straight free rolling (|v̇| small) on the
   non-driven wheels. The effective rolling radius follows as R_eff = R_base / s, if the
   logged wheel speeds are ω·R_base. Without another speed source the absolute scale is not
   identifiable from in-car sensors (every speed-dependent term scales with it); only the
   wheels' scales relative to their mean are (straight free rolling), which are reported.
2. **Yaw-rate bias**: the mean yaw rate at standstill, per recording (where a recording never
   stands, its bias is fitted in step 4).
3. **Steering zero offset** δ_0 (road-wheel angle): the mean of δ − atan(L·r/v) − K_base·v·r
   over straight driving at speed (the two terms are the small kinematic and understeer steer
   of a nearly straight path). A crowned road that is always driven in one direction biases it.
4. **Understeer gradient** K: least squares over quasi-steady samples with |a_y| up to
   :data:`LINEAR_LIMIT_MPS2` and kinematic steer up to :data:`MAX_KINEMATIC_STEER_RAD`,
   a_y = v·r, of::

       δ − atan(L·r/v) = c_i + (g_i − 1)·atan(L·r/v) + K·a_y + k_3·a_y³ [− b_i·(L/v + K_base·v)]

   with per recording i an intercept c_i (steering offset), a scale g_i of the kinematic term
   (the kinematic term dominates δ at city speeds, L/(K·v²) ≈ 8 at 10 m/s, so a 1 % error of
   the yaw-rate, speed or steering scale would move K by 8 %; g_i takes it up where the log
   turns at several speeds and radii), the cubic term of the tires' and the load transfer's
   degressive response (K is the slope at a_y = 0, the linear gradient), and, for a recording
   that never stands, its gyro bias b_i. Identified only where quasi-steady cornering above
   :data:`EXCITATION_MPS2` lasts at least :data:`MIN_EXCITED_S`.
5. **Axle cornering stiffnesses** from K = m/L·(l_r/C_f − l_f/C_r) with the given mass and
   geometry. One gradient fixes only the combination l_r/C_f − l_f/C_r; the second relation
   is the base vehicle's ratio ρ = C_f/C_r, kept (a static-load-proportional split,
   C_f/C_r = l_r/l_f, would make K ≡ 0 and cannot explain any understeer)::

       C_r = m·(l_r/ρ − l_f) / (L·K),     C_f = ρ·C_r,     σ_C/C = σ_K/|K|

6. The mean g of the g_i, a diagnostic: g ≠ 1 where the steering ratio, or the scale of the
   steering, yaw-rate or speed channel, is off.

Uncertainties are 1σ standard errors, inflated for the serial correlation of the samples
(:func:`sideslip.identify.steady.correlation_factor`); they do not include model error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import SignalError
from ..signals.calibration import steer_offset_applied_rad
from ..signals.recording import Recording
from ..signals.schema import WHEEL_SPEEDS
from ..units import G_MPS2, rad_to_deg
from ..vehicle.presets import VehicleParams
from ..vehicle.steady_state import kinematic_steer_rad
from . import steady
from .steady import FloatArray, Signals

#: Cornering above this |a_y| excites the understeer gradient, m/s² (0.15 g).
EXCITATION_MPS2 = 0.15 * G_MPS2
#: Upper |a_y| of the samples in the understeer fit, m/s² (0.4 g: the tires' linear range).
LINEAR_LIMIT_MPS2 = 0.4 * G_MPS2
#: Largest kinematic steer angle atan(L·r/v) in the understeer fit, rad (≈ 6°, R ≳ 4·L): the
#: linear single-track model is a small-angle model, and in tighter turns the errors of the
#: steering linkage, Ackermann geometry and steering ratio (a few % of δ) exceed K·a_y.
MAX_KINEMATIC_STEER_RAD = 0.2
#: Quasi-steady cornering above :data:`EXCITATION_MPS2` needed to identify K, s.
MIN_EXCITED_S = 5.0
#: Straight driving needed to identify the steering offset, s.
MIN_STRAIGHT_S = 5.0
#: Straight free rolling needed to identify the wheel-speed scale, s.
MIN_ROLLING_S = 5.0
#: Identified stiffnesses outside [1/4, 4] × the base are refused as implausible.
STIFFNESS_RANGE = (0.25, 4.0)


@dataclass(frozen=True)
class Estimate:
    """One identified parameter (not an observer's output): value and 1σ in SI ``unit``."""

    value: float
    sigma: float
    unit: str
    #: Whether the log excites the parameter (else ``value`` is the base vehicle's).
    excited: bool
    note: str = ""


@dataclass(frozen=True)
class Identification:
    """The result of :func:`identify_vehicle`."""

    #: The base vehicle with the identified values; ``assumptions`` names what was not.
    vehicle: VehicleParams
    estimates: dict[str, Estimate]
    warnings: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """A human-readable summary: one line per estimate (degrees and kN/rad for people)."""
        out = [f"identified vehicle {self.vehicle.name!r} from the log (1σ in brackets):"]
        fields = self.vehicle.to_dict()
        for name, e in self.estimates.items():
            scale, unit = _display(e.unit)
            if not e.excited:
                state = "NOT identified: base value kept"
            elif name in fields:
                state = "identified, in the vehicle TOML"
            else:
                state = f"identified, not in the vehicle TOML: {_NOT_WRITTEN.get(name, 'a check')}"
            sig = f" (± {e.sigma * scale:.3g})" if math.isfinite(e.sigma) else ""
            out.append(f"  {name}: {e.value * scale:.4g}{sig} {unit}  [{state}]"
                       + (f"  {e.note}" if e.note else ""))
        out += [f"warning: {w}" for w in self.warnings]
        if self.vehicle.assumptions:
            out.append("not identified (assumptions): " + ", ".join(self.vehicle.assumptions))
        return out


#: Why an estimate that is no vehicle parameter is shown.
_NOT_WRITTEN = {
    "yaw_rate_bias_radps": "a bias of this log's gyro (per recording), not of the car",
    "understeer_gradient_rad_per_mps2": "it sets the cornering stiffnesses",
    "steer_scale": "a check (a problem only where it is more than 5 % from 1: see the warning)",
}


def _display(unit: str) -> tuple[float, str]:
    if unit == "rad":
        return float(rad_to_deg(1.0)), "deg"
    if unit == "rad/s":
        return float(rad_to_deg(1.0)), "deg/s"
    if unit == "rad/(m/s^2)":
        return float(rad_to_deg(1.0)), "deg/(m/s^2)"
    if unit == "N/rad":
        return 1e-3, "kN/rad"
    if unit == "1":
        return 1.0, ""
    return 1.0, unit


def _duration_s(masks: Sequence[np.ndarray], sigs: Sequence[Signals]) -> float:
    return float(sum(np.count_nonzero(m) / _rate(s) for m, s in zip(masks, sigs, strict=True)))


def _rate(s: Signals) -> float:
    return 1.0 / float(np.median(np.diff(s.t_s))) if len(s.t_s) > 1 else 1.0


def _wheel_scale(recs: Sequence[Recording], sigs: list[Signals], base: VehicleParams,
                 est: dict[str, Estimate], warnings: list[str]) -> float:
    """Step 1; returns the scale s (1.0 where not identified)."""
    wheeled = [(r, s) for r, s in zip(recs, sigs, strict=True) if r.has(*WHEEL_SPEEDS)]
    if not wheeled:
        est["wheel_speed_scale"] = Estimate(1.0, math.nan, "1", False,
                                            "the log has no wheel speeds")
        return 1.0
    x_runs: list[FloatArray] = []
    y_runs: list[FloatArray] = []
    rel: dict[str, tuple[list[FloatArray], list[FloatArray]]] = {w: ([], []) for w in WHEEL_SPEEDS}
    for r, s in wheeled:
        rolling = steady.straight(s, 0.0) & (np.abs(s.vdot_mps2) < 0.5)
        four = np.mean([r[w] for w in WHEEL_SPEEDS], axis=0)
        for w in WHEEL_SPEEDS:
            for sl in steady.contiguous(rolling):
                rel[w][0].append(four[sl, None])
                rel[w][1].append(np.asarray(r[w])[sl])
        if "vx_ref_mps" in r:
            ok = rolling & np.isfinite(r["vx_ref_mps"])
            for sl in steady.contiguous(ok):
                x_runs.append(np.abs(np.asarray(r["vx_ref_mps"])[sl, None]))
                y_runs.append(s.v_mps[sl])
    for w in WHEEL_SPEEDS:
        if sum(len(y) for y in rel[w][1]) > 10:
            f = steady.least_squares(rel[w][0], rel[w][1])
            est[f"{w.removesuffix('_mps')}_relative_scale"] = Estimate(
                float(f.theta[0]), float(f.sigma[0]), "1", True,
                "this wheel / the mean of the four, straight free rolling")
    n_ref = sum(len(y) for y in y_runs)
    if n_ref / _rate(sigs[0]) < MIN_ROLLING_S:
        why = ("no GNSS/INS speed (vx_ref_mps) in the log: the absolute wheel-speed scale is not "
               "identifiable from in-car sensors" if not x_runs else
               "too little straight free rolling beside a GNSS/INS speed")
        est["wheel_speed_scale"] = Estimate(1.0, math.nan, "1", False, why)
        warnings.append(f"wheel-speed scale not identified: {why}; wheel_radius_m kept")
        return 1.0
    f = steady.least_squares(x_runs, y_runs)
    s_hat, s_sig = float(f.theta[0]), float(f.sigma[0])
    wheels = ", ".join(steady.wheel_speed_channels(wheeled[0][0], base))
    est["wheel_speed_scale"] = Estimate(s_hat, s_sig, "1", True,
                                        f"mean of {wheels} / vx_ref_mps, straight free rolling")
    est["wheel_radius_m"] = Estimate(base.wheel_radius_m / s_hat,
                                     base.wheel_radius_m * s_sig / s_hat**2, "m", True,
                                     f"R_base/s (if the log's wheel speeds are ω·"
                                     f"{base.wheel_radius_m:g} m); to correct a log, give its "
                                     f"wheel-speed columns scale = {1 / s_hat:.4f}")
    return s_hat


def _yaw_bias(sigs: list[Signals], recs: Sequence[Recording],
              est: dict[str, Estimate]) -> list[float | None]:
    """Step 2: the gyro bias per recording (None where the car never stands for 1 s)."""
    biases: list[float | None] = []
    found: list[float] = []
    for s, r in zip(sigs, recs, strict=True):
        m = steady.standstill(s)
        if np.count_nonzero(m) / _rate(s) >= 1.0:
            b = float(np.mean(np.asarray(r["yaw_rate_radps"])[m]))
            found.append(b)
            biases.append(b)
        else:
            biases.append(None)
    if found:
        spread = float(np.std(found))
        est["yaw_rate_bias_radps"] = Estimate(
            float(np.mean(found)), spread / math.sqrt(len(found)) if len(found) > 1 else math.nan,
            "rad/s", True, f"mean yaw rate at standstill, removed per recording ({len(found)} of "
                           f"{len(sigs)} recordings stand; spread between them "
                           f"{float(rad_to_deg(spread)):.3f}°/s)")
    else:
        est["yaw_rate_bias_radps"] = Estimate(0.0, math.nan, "rad/s", False,
                                              "the car never stands: gyro bias taken as 0")
    return biases


def identify_vehicle(recordings: Sequence[Recording], base: VehicleParams, *,
                     name: str | None = None) -> Identification:
    """Identify ``base``'s steering offset, understeer gradient, axle cornering stiffnesses and
    wheel-speed scale from ``recordings`` (in-car channels; no β reference is used).

    ``base`` supplies what a log cannot tell: mass, geometry, yaw inertia and the front/rear
    stiffness ratio. The returned vehicle is ``base`` with the identified values, named
    ``name`` (default ``<base>-identified``), its ``assumptions`` naming what was not identified.
    """
    recs = [r for r in recordings if len(r) >= 3]
    if not recs:
        raise SignalError("identify: no recording with at least 3 samples; give a log of a drive")
    applied = {round(steer_offset_applied_rad(r), 12) for r in recs}
    if len(applied) > 1:
        raise SignalError("identify: the recordings were corrected by different steering offsets "
                          f"({sorted(applied)} rad); read them again without a steering offset")
    applied_rad = applied.pop()
    est: dict[str, Estimate] = {}
    warnings: list[str] = []
    sigs = [steady.signals(r, base) for r in recs]
    scale = _wheel_scale(recs, sigs, base, est, warnings)
    if scale != 1.0:  # the wheel scale corrects wheel-derived speeds (and v̇ derived from them)
        sigs = [Signals(s.t_s, s.v_mps / scale, s.r_radps, s.delta_rad,
                        s.vdot_mps2 if "ax_mps2" in r else s.vdot_mps2 / scale, s.rdot_radps2)
                if r.has_wheel_speeds else s for s, r in zip(sigs, recs, strict=True)]
    known_bias = _yaw_bias(sigs, recs, est)
    stands = [b is not None for b in known_bias]
    biases = [b or 0.0 for b in known_bias]
    L = base.wheelbase_m
    ident: set[str] = set()

    # 3. steering offset from straight driving
    k0 = base.understeer_gradient_rad_per_mps2
    y_str: list[FloatArray] = []
    masks = []
    for s, b in zip(sigs, biases, strict=True):
        m = steady.straight(s, b)
        masks.append(m)
        r = s.r_radps - b
        y = s.delta_rad - kinematic_steer_rad(r, s.v_mps, L, False) - k0 * s.v_mps * r
        y_str += [y[sl] for sl in steady.contiguous(m)]
    t_straight = _duration_s(masks, sigs)
    offset = base.steer_offset_rad - applied_rad
    if t_straight >= MIN_STRAIGHT_S:
        ones = [np.ones((len(y), 1)) for y in y_str]
        f = steady.least_squares(ones, y_str)
        offset = float(f.theta[0])
        est["steer_offset_rad"] = Estimate(offset + applied_rad, float(f.sigma[0]), "rad", True,
                                           f"mean δ − atan(L·r/v) over {t_straight:.0f} s of straight "
                                           "driving")
        ident.add("steer_offset_rad")
    else:
        est["steer_offset_rad"] = Estimate(base.steer_offset_rad, math.nan, "rad", False,
                                           f"only {t_straight:.1f} s of straight driving at "
                                           f"≥ {steady.MIN_SPEED_MPS:g} m/s")
        warnings.append(f"steering offset not identified: {t_straight:.1f} s of straight driving "
                        f"(needs {MIN_STRAIGHT_S:g} s); kept {base.steer_offset_rad:+.4f} rad")

    # 4. understeer gradient from quasi-steady cornering (the regressors: see step 4 above)
    xs, ys, exc_masks, tight_masks = [], [], [], []
    n_rec = len(sigs)
    for i, (s, b) in enumerate(zip(sigs, biases, strict=True)):
        r = s.r_radps - b
        a = s.v_mps * r
        kin = kinematic_steer_rad(r, s.v_mps, L, False)
        m = steady.quasi_steady(s, b) & (np.abs(a) <= LINEAR_LIMIT_MPS2)
        tight_masks.append(m & (np.abs(a) >= EXCITATION_MPS2)
                           & (np.abs(kin) > MAX_KINEMATIC_STEER_RAD))
        m &= np.abs(kin) <= MAX_KINEMATIC_STEER_RAD
        exc_masks.append(m & (np.abs(a) >= EXCITATION_MPS2))
        for sl in steady.contiguous(m):
            one = np.zeros((sl.stop - sl.start, n_rec))
            one[:, i] = 1.0
            bias_col = np.zeros_like(one)
            if not stands[i]:
                bias_col[:, i] = -(L / s.v_mps[sl] + k0 * s.v_mps[sl])
            xs.append(np.column_stack([one, a[sl], a[sl] ** 3, one * kin[sl, None], bias_col]))
            ys.append(s.delta_rad[sl] - kin[sl])
    t_exc = _duration_s(exc_masks, sigs)
    cf, cr = base.cornering_stiffness_front_npr, base.cornering_stiffness_rear_npr
    if t_exc >= MIN_EXCITED_S:
        f = steady.least_squares(xs, ys)
        k, k_sig = float(f.theta[n_rec]), float(f.sigma[n_rec])
        est["understeer_gradient_rad_per_mps2"] = Estimate(
            k, k_sig, "rad/(m/s^2)", True,
            f"δ − atan(L·r/v) against v·r over {f.n / _rate(sigs[0]):.0f} s quasi-steady, "
            f"{t_exc:.0f} s of it above 0.15 g; base {k0:.3g}")
        cf, cr = _stiffnesses(k, k_sig, base, est, warnings, ident)
        used = sorted({int(np.argmax(x[0, :n_rec])) for x in xs})
        g = 1.0 + f.theta[n_rec + 2:2 * n_rec + 2][used]
        g_sig = f.sigma[n_rec + 2:2 * n_rec + 2][used]
        est["steer_scale"] = Estimate(
            float(np.mean(g)), float(np.sqrt(np.mean(g_sig**2))), "1", bool(np.all(g_sig < 0.05)),
            f"δ_logged / atan(L·r/v) in turns, per recording {np.min(g):.3f}-{np.max(g):.3f} "
            "(1 = steering, yaw-rate and speed scales agree)")
        if np.all(g_sig < 0.05) and abs(float(np.mean(g)) - 1) > 0.05:
            warnings.append(f"the logged steering angle is {np.mean(g):.3f} × the kinematic angle "
                            "L/R in turns: check steering_ratio, or the scale of the steering, "
                            "yaw-rate or speed channel")
        lone = [recs[i].meta.name for i in used if not stands[i]]
        if lone:
            named = ", ".join(lone) if len(lone) <= 6 else \
                f"{', '.join(lone[:5])} and {len(lone) - 5} more"
            warnings.append(f"{len(lone)} recording(s) never stand ({named}): their "
                            "gyro bias is fitted with the cornering, which makes K less certain")
    else:
        t_tight = _duration_s(tight_masks, sigs)
        tight = (f" ({t_tight:.0f} s more in turns tighter than a kinematic steer of "
                 f"{float(rad_to_deg(MAX_KINEMATIC_STEER_RAD)):.0f}°, where the small-angle model "
                 "does not hold)" if t_tight >= 1.0 else "")
        why = (f"only {t_exc:.1f} s of quasi-steady cornering above 0.15 g (up to 0.4 g){tight} "
               f"(needs {MIN_EXCITED_S:g} s): understeer gradient and cornering stiffnesses not "
               "identified, base values kept")
        warnings.append(why)
        est["understeer_gradient_rad_per_mps2"] = Estimate(k0, math.nan, "rad/(m/s^2)", False, why)
        for n, v in (("cornering_stiffness_front_npr", cf), ("cornering_stiffness_rear_npr", cr)):
            est[n] = Estimate(v, math.nan, "N/rad", False, "base value")

    changes: dict[str, object] = {"steer_offset_rad": est["steer_offset_rad"].value,
                                  "cornering_stiffness_front_npr": cf,
                                  "cornering_stiffness_rear_npr": cr}
    if "wheel_radius_m" in est:
        changes["wheel_radius_m"] = est["wheel_radius_m"].value
        ident.add("wheel_radius_m")
    tried = {"steer_offset_rad", "cornering_stiffness_front_npr", "cornering_stiffness_rear_npr",
             "wheel_radius_m"}
    assumptions = (set(base.assumptions) - ident) | (tried - ident)
    fields = [f for f in base.to_dict() if f in assumptions]
    what = ", ".join(sorted(ident)) or "nothing"
    vehicle = base.replace(
        name=name or f"{base.name}-identified",
        source=(f"identified from {len(recs)} recording(s) ({recs[0].meta.name}…) by sideslip "
                f"identify: {what}"
                + (f"; C_f/C_r ratio kept from base {base.name!r} (one understeer gradient fixes "
                   "only l_r/C_f − l_f/C_r)" if "cornering_stiffness_rear_npr" in ident else "")
                + f"; everything else from: {base.source}"),
        assumptions=tuple(fields), **changes)
    return Identification(vehicle, est, warnings)


def _stiffnesses(k: float, k_sig: float, base: VehicleParams, est: dict[str, Estimate],
                 warnings: list[str], ident: set[str]) -> tuple[float, float]:
    """Step 5: C_f, C_r from K with the base's ratio ρ = C_f/C_r (see the module docstring)."""
    m, lf, lr, L = base.mass_kg, base.lf_m, base.lr_m, base.wheelbase_m
    cf0, cr0 = base.cornering_stiffness_front_npr, base.cornering_stiffness_rear_npr
    rho = cf0 / cr0
    lever = lr / rho - lf
    note = (f"from K with C_f/C_r = {rho:.3f} kept from the base (one gradient identifies only "
            "l_r/C_f − l_f/C_r)")
    cr = m * lever / (L * k) if k != 0 else math.inf
    lo, hi = STIFFNESS_RANGE
    if not (math.isfinite(cr) and lo * cr0 <= cr <= hi * cr0) or abs(k) < 2 * k_sig:
        why = (f"the understeer gradient {k:.3g} ± {k_sig:.2g} rad/(m/s²) and the base ratio "
               f"C_f/C_r = {rho:.3f} give C_r = {cr:.3g} N/rad, outside {lo:g}-{hi:g} × the base "
               "or not significant: cornering stiffnesses not identified, base values kept")
        warnings.append(why)
        for n, v in (("cornering_stiffness_front_npr", cf0), ("cornering_stiffness_rear_npr", cr0)):
            est[n] = Estimate(v, math.nan, "N/rad", False, why)
        return cf0, cr0
    rel = k_sig / abs(k)
    est["cornering_stiffness_front_npr"] = Estimate(rho * cr, rho * cr * rel, "N/rad", True, note)
    est["cornering_stiffness_rear_npr"] = Estimate(cr, cr * rel, "N/rad", True, note)
    warnings.append("one understeer gradient identifies only the combination l_r/C_f − l_f/C_r: "
                    f"the split C_f/C_r = {rho:.3f} is the base vehicle's, not measured")
    ident.update(("cornering_stiffness_front_npr", "cornering_stiffness_rear_npr"))
    return rho * cr, cr

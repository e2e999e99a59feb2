"""σ of every observer: the calibration's statistics on known truths, the physics of the
own σ of the kinematic model and the EKF, batch == streaming, honesty (no test sample used)
and persistence."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import turning_recording
from sideslip.evaluation.split import TEST, split_recordings
from sideslip.observers import Monitored, load_observer, make_observer, stream
from sideslip.observers.kinematic import kinematic_sideslip_error, kinematic_sideslip_for
from sideslip.observers.uncertainty import (
    NOMINAL_1SIGMA,
    NOMINAL_2SIGMA,
    SigmaModel,
    calibrate_sigma,
    coverage,
    gaussian_nll,
)
from sideslip.signals.recording import Recording
from sideslip.units import G_MPS2
from sideslip.vehicle.dynamics import linear_single_track_steady_state
from sideslip.vehicle.presets import get_vehicle

VEH = get_vehicle("stadtpilot-a6")  # the vehicle of turning_recording


# ------------------------------------------------------------------ the calibration
def _heteroscedastic(n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Gaussian errors with a known σ(ay, v) of the model's form."""
    rng = np.random.default_rng(seed)
    ay = rng.uniform(-8.0, 8.0, n)
    v = rng.uniform(3.0, 30.0, n)
    a = np.abs(ay) / G_MPS2
    sigma = np.exp(math.log(2e-3) + 1.2 * a + 0.5 * a * a - 0.3 * np.log(v / 10.0))
    return rng.normal(0.0, sigma), ay, v, sigma


def test_calibration_recovers_a_known_gaussian_sigma() -> None:
    e, ay, v, truth = _heteroscedastic(40_000, seed=1)
    model = calibrate_sigma(e, ay, v, None, "synthetic")
    assert model is not None and not model.uses_own_sigma
    est = model.sigma(ay, v, None)
    # within a few % everywhere (40 000 samples, 4 coefficients)
    assert np.max(np.abs(est / truth - 1.0)) < 0.08
    assert abs(model.scale - 1.0) < 0.05
    # and the coverage of fresh data from the same law is the Gaussian one
    e2, ay2, v2, _ = _heteroscedastic(40_000, seed=2)
    s2 = model.sigma(ay2, v2, None)
    assert abs(coverage(e2, s2, 1.0) - NOMINAL_1SIGMA) < 0.01
    assert abs(coverage(e2, s2, 2.0) - NOMINAL_2SIGMA) < 0.006


def test_the_scale_comes_from_the_held_out_residuals_only() -> None:
    """In-sample residuals half as large as the held-out ones: the shape is fitted on all of
    them, the scale on the held-out ones, so σ covers the held-out errors."""
    e, ay, v, truth = _heteroscedastic(20_000, seed=3)
    held = np.zeros(e.size, dtype=bool)
    held[::4] = True
    e = np.where(held, e, 0.5 * e)
    model = calibrate_sigma(e, ay, v, None, "synthetic", held_out=held)
    assert model is not None
    s = model.sigma(ay, v, None)
    assert abs(coverage(e[held], s[held], 1.0) - NOMINAL_1SIGMA) < 0.02
    assert abs(model.coverage_1sigma - coverage(e[held], s[held], 1.0)) < 1e-12


def test_heavy_tails_get_the_scale_that_balances_both_intervals() -> None:
    """Laplace errors: a Gaussian σ cannot cover 68.3 % and 95.4 % at once; the scale takes
    the one that misses both by the same least amount (closed form for the Laplace law:
    P(|e| ≤ kcb) = 1 − exp(−kc), c solving 1 − e^{−c} − p1 = p2 − 1 + e^{−2c})."""
    rng = np.random.default_rng(4)
    b = 3e-3
    e = rng.laplace(0.0, b, 200_000)
    zeros = np.zeros_like(e)
    model = calibrate_sigma(e, zeros, np.full_like(e, 10.0), None, "synthetic")
    assert model is not None
    # solve the balance for c (σ = c·b) by bisection
    lo, hi = 0.1, 5.0
    for _ in range(100):
        c = 0.5 * (lo + hi)
        m1 = (1 - math.exp(-c)) - NOMINAL_1SIGMA
        m2 = NOMINAL_2SIGMA - (1 - math.exp(-2 * c))
        lo, hi = (c, hi) if m1 < m2 else (lo, c)
    sigma = float(model.sigma(zeros[:1], np.array([10.0]), None)[0])
    assert sigma / b == pytest.approx(c, rel=0.01)


def test_gaussian_nll_and_coverage_closed_forms() -> None:
    e = np.array([0.0, 1e-3, -2e-3])
    s = np.array([1e-3, 1e-3, 1e-3])
    expected = np.mean(0.5 * np.log(2 * np.pi * 1e-6) + np.array([0.0, 0.5, 2.0]))
    assert float(np.mean(gaussian_nll(e, s))) == pytest.approx(expected, rel=1e-12)
    assert coverage(e, s, 1.0) == pytest.approx(2 / 3)
    assert coverage(e, s, 2.0) == 1.0


def test_uncalibrated_sigma_is_the_own_sigma() -> None:
    m = SigmaModel.uncalibrated()
    own = np.array([1e-3, 5e-2, np.nan])
    out = m.sigma(np.array([1.0, 2.0, 3.0]), np.array([5.0, 10.0, 20.0]), own)
    np.testing.assert_allclose(out[:2], own[:2], rtol=1e-14)
    assert math.isnan(out[2]) and math.isnan(m.sigma_one(1.0, 5.0, math.nan))
    assert m.sigma_one(1.0, 5.0, 1e-3) == pytest.approx(1e-3, rel=1e-14)


def test_sigma_is_held_at_the_edge_of_the_calibrated_range() -> None:
    """Outside the |ay| and speed range of the calibration data σ does not extrapolate the
    fitted polynomial: it is the value at the nearest edge."""
    e, ay, v, _ = _heteroscedastic(20_000, seed=5)
    model = calibrate_sigma(e, ay, v, None, "synthetic")
    assert model is not None
    assert model.ay_max_mps2 == pytest.approx(np.abs(ay).max())
    assert model.speed_min_mps == pytest.approx(v.min())
    assert model.speed_max_mps == pytest.approx(v.max())
    lo, hi = model.speed_min_mps, model.speed_max_mps
    edge = model.sigma(np.array([model.ay_max_mps2, 0.0, 0.0]), np.array([10.0, lo, hi]), None)
    out = model.sigma(np.array([3 * model.ay_max_mps2, 0.0, 0.0]),
                      np.array([10.0, 0.2 * lo, 5 * hi]), None)
    np.testing.assert_array_equal(out, edge)
    assert model.sigma_one(-3 * model.ay_max_mps2, 10.0, math.nan) == edge[0]


def test_too_few_residuals_leave_the_model_uncalibrated() -> None:
    e = np.full(50, 1e-3)
    assert calibrate_sigma(e, e, e, None, "x") is None


# ------------------------------------------------------------------ physics of the own σ
@pytest.mark.parametrize("speed_mps", [8.0, 15.0, 25.0])
def test_kinematic_error_is_the_linear_steady_state_error(speed_mps: float) -> None:
    """β_kin − β of a steady turn of the linear single-track model (independent closed form:
    Gillespie eq. 6-15) equals m·ay/L²·(lr²/Cf + lf²/Cr) to the small-angle error."""
    for delta in (0.005, 0.01, 0.02):
        _, beta, ay = linear_single_track_steady_state(speed_mps, delta, VEH)
        err = float(kinematic_sideslip_for(VEH, delta)) - beta
        assert float(kinematic_sideslip_error(VEH, ay)) == pytest.approx(err, rel=2e-3)


def test_kinematic_own_sigma_grows_with_ay_and_has_a_floor() -> None:
    obs = make_observer("kinematic", VEH)
    rec = turning_recording(n=500)
    est = obs.estimate(rec)
    own = est.diagnostics["sigma_own_rad"]
    expected = np.hypot(obs.SIGMA_STRAIGHT_RAD, kinematic_sideslip_error(VEH, rec["ay_mps2"]))
    np.testing.assert_allclose(own, expected, rtol=1e-15)
    np.testing.assert_allclose(est.sigma_rad, expected, rtol=1e-12)  # uncalibrated: σ = own


def test_ekf_sigma_holds_the_model_variance_on_top_of_the_filter() -> None:
    """σ² = P_ββ + (β̂ − β_ss)² + σ_C²·α_r² in the dynamic mode, with β_ss = lr·r/v − α_r
    and α_r = m·lf·ay/(L·C_r0) computed here from the logged channels."""
    obs = make_observer("ekf-dbm", VEH)
    rec = turning_recording(n=1500, v_mps=15.0)
    est = obs.estimate(rec)
    d = est.diagnostics
    dyn = d["mode"] == 1.0
    assert dyn.mean() > 0.9
    v = np.mean([rec[w] for w in ("wheel_speed_rl_mps", "wheel_speed_rr_mps")], axis=0)
    alpha_r = (VEH.mass_kg * VEH.lf_m * rec["ay_mps2"]
               / (VEH.wheelbase_m * VEH.cornering_stiffness_rear_npr))
    beta_ss = VEH.lr_m * rec["yaw_rate_radps"] / v - alpha_r
    var = (d["sigma_filter_rad"] ** 2 + (est.beta_rad - beta_ss) ** 2
           + obs.sigma_stiffness0_rel**2 * alpha_r**2)
    np.testing.assert_allclose(d["sigma_own_rad"][dyn], np.sqrt(var[dyn]), rtol=1e-9)
    np.testing.assert_allclose(d["sigma_own_rad"][~dyn], d["sigma_filter_rad"][~dyn],
                               rtol=1e-12)


# ------------------------------------------------------------------ every observer
def _drives(n: int = 6) -> list[Recording]:
    return [turning_recording(n=3000, seed=s, v_mps=10.0 + 2 * s) for s in range(n)]


@pytest.fixture(scope="module")
def fitted() -> dict[str, Monitored]:
    recs = _drives()
    sp = split_recordings(recs)
    out = {}
    for name, kw in (("kinematic", {}), ("ekf-dbm", {"fit_max_evals": 30}),
                     ("hybrid-mlp", {"preset": "quick", "progress": False}),
                     ("hybrid-gru", {"preset": "quick", "progress": False})):
        out[name] = Monitored(make_observer(name, VEH, **kw)).fit(sp.train, sp.validation)
    return out


@pytest.mark.parametrize("name", ["kinematic", "ekf-dbm", "hybrid-mlp", "hybrid-gru"])
def test_sigma_is_finite_positive_and_streams_like_batch(fitted: dict[str, Monitored],
                                                          name: str) -> None:
    obs = fitted[name]
    on = obs.describe()["sigma"]["calibrated_on"]
    assert on.startswith("validation")
    # a short validation part: an observer that fits anything adds out-of-fold residuals,
    # the kinematic one (nothing fitted) its training residuals as they are
    assert ("out-of-fold" in on) == (name != "kinematic")
    assert ("nothing is fitted" in on) == (name == "kinematic")
    rec = turning_recording(n=1200, seed=11, v_mps=13.0)
    batch = obs.estimate(rec)
    assert batch.sigma_rad is not None and batch.valid is not None
    s = batch.sigma_rad[batch.valid]
    assert s.size > 0 and np.all(np.isfinite(s)) and np.all(s > 0)
    streamed = stream(obs, rec)
    assert streamed.sigma_rad is not None
    np.testing.assert_allclose(streamed.sigma_rad, batch.sigma_rad, rtol=1e-12)


@pytest.mark.parametrize("name", ["kinematic", "ekf-dbm", "hybrid-mlp"])
def test_changing_the_test_references_changes_no_sigma(name: str) -> None:
    """The calibration sees the train/validation parts only: scrambling the reference β of
    every test sample leaves the fitted σ model (and so every σ) unchanged."""
    recs = _drives()
    sp = split_recordings(recs)
    rng = np.random.default_rng(0)
    scrambled = []
    for rs in sp.recordings:
        beta = np.array(rs.recording["beta_ref_rad"])
        t = rs.part == TEST
        beta[t] = rng.normal(0.0, 0.2, int(t.sum()))
        scrambled.append(rs.recording.with_channels(beta_ref_rad=beta))
    sp2 = split_recordings(scrambled)
    kw = {"preset": "quick", "progress": False} if name.startswith("hybrid") else (
        {"fit_max_evals": 30} if name == "ekf-dbm" else {})
    a = make_observer(name, VEH, **kw).fit(sp.train, sp.validation)
    b = make_observer(name, VEH, **kw).fit(sp2.train, sp2.validation)
    assert a.sigma_model == b.sigma_model and a.sigma_model.is_calibrated
    rec = recs[0]
    np.testing.assert_array_equal(a.estimate(rec).sigma_rad, b.estimate(rec).sigma_rad)


@pytest.mark.parametrize("name", ["ekf-dbm", "hybrid-mlp"])
def test_the_sigma_model_survives_the_artifact(fitted: dict[str, Monitored], name: str,
                                                tmp_path: Path) -> None:
    obs = fitted[name]
    p = obs.save(tmp_path / f"{name}.npz")
    back = load_observer(p)
    assert back.sigma_model == obs.observer.sigma_model
    rec = turning_recording(n=600, seed=12)
    np.testing.assert_array_equal(Monitored(back).estimate(rec).sigma_rad,
                                  obs.estimate(rec).sigma_rad)

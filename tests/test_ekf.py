"""ekf-dbm against known truths: a simulated linear bicycle plant with known stiffness, an
independent linear Kalman filter, χ² consistency of the innovations, low-speed and reverse
driving, streaming against batch, tuning and the artifact round trip."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sideslip import (
    ConfigError,
    Monitored,
    Recording,
    RecordingMeta,
    get_vehicle,
    load_observer,
    make_observer,
    run_protocol,
)
from sideslip.observers import stream
from sideslip.observers.filters.ekf import EKFDBMObserver
from sideslip.observers.kinematic import kinematic_sideslip_for

VEH = get_vehicle("me227-2021")
CF0, CR0 = VEH.cornering_stiffness_front_npr, VEH.cornering_stiffness_rear_npr
RATE_HZ = 50.0
#: The true plant's stiffness differs from the preset the filter starts from.
CF_TRUE, CR_TRUE = 0.8 * CF0, 1.15 * CR0
SIGMA_AY, SIGMA_R = 0.1, 0.003
#: Noise settings of the filter on the simulated plant (R = the simulated sensor noise).
PLANT_NOISE = {"sigma_ay_mps2": SIGMA_AY, "sigma_yaw_rate_radps": SIGMA_R,
               "q_beta_rad2ps": 1e-7, "q_yaw_rate_rad2ps3": 1e-5, "q_stiffness_rel_ps": 1e-6}


def speed_profile(t: float) -> float:
    """12-20 m/s, slowly varying, m/s."""
    return 15.0 + 5.0 * math.sin(2 * math.pi * t / 40.0)


def steer_profile(t: float, amp: float = 1.0) -> float:
    """Multi-sine road-wheel angle (0.3, 0.9, 1.7 Hz), rad: rich enough to identify Cf and Cr."""
    return amp * (0.012 * math.sin(2 * math.pi * 0.3 * t)
                  + 0.008 * math.sin(2 * math.pi * 0.9 * t + 1.0)
                  + 0.004 * math.sin(2 * math.pi * 1.7 * t + 2.0))


def _bicycle_rates(beta: float, r: float, d: float, v: float, cf: float,
                   cr: float) -> tuple[float, float]:
    """Linear single-track model (Rajamani Sec. 2.3), written independently of the package."""
    fyf = cf * (d - beta - VEH.lf_m * r / v) * math.cos(d)
    fyr = cr * (-beta + VEH.lr_m * r / v)
    return ((fyf + fyr) / (VEH.mass_kg * v) - r,
            (VEH.lf_m * fyf - VEH.lr_m * fyr) / VEH.yaw_inertia_kgm2)


def simulate_linear_plant(duration_s: float = 60.0, cf: float = CF_TRUE, cr: float = CR_TRUE,
                          seed: int = 0, amp: float = 1.0, sub: int = 10,
                          speed=speed_profile) -> Recording:
    """Continuous linear plant (RK4 at 500 Hz, continuous inputs), sampled at 50 Hz with noise."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * RATE_HZ))
    h = 1.0 / (RATE_HZ * sub)
    t_s = np.arange(n) / RATE_HZ
    beta = np.empty(n)
    r = np.empty(n)
    b, w = 0.0, 0.0
    for k in range(n):
        beta[k], r[k] = b, w
        for j in range(sub):
            t = t_s[k] + j * h
            def f(tt: float, bb: float, ww: float) -> tuple[float, float]:
                return _bicycle_rates(bb, ww, steer_profile(tt, amp), speed(tt), cf, cr)
            k1 = f(t, b, w)
            k2 = f(t + h / 2, b + h / 2 * k1[0], w + h / 2 * k1[1])
            k3 = f(t + h / 2, b + h / 2 * k2[0], w + h / 2 * k2[1])
            k4 = f(t + h, b + h * k3[0], w + h * k3[1])
            b += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            w += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    d = np.array([steer_profile(t, amp) for t in t_s])
    v = np.array([speed(t) for t in t_s])
    ay = (cf * (d - beta - VEH.lf_m * r / v) * np.cos(d) + cr * (-beta + VEH.lr_m * r / v)) \
        / VEH.mass_kg
    ch = {"steer_angle_rad": d, "speed_mps": v,
          "ay_mps2": ay + SIGMA_AY * rng.standard_normal(n),
          "yaw_rate_radps": r + SIGMA_R * rng.standard_normal(n),
          "beta_ref_rad": beta, "vx_ref_mps": v * np.cos(beta), "vy_ref_mps": v * np.sin(beta)}
    return Recording(t_s, ch, RecordingMeta(name="linear-plant", vehicle=VEH.name,
                                            rate_hz=RATE_HZ))


@pytest.fixture(scope="module")
def plant() -> Recording:
    return simulate_linear_plant()


# ------------------------------------------------------------------ an independent linear KF
def _linear_model(d: float, v: float, cf: float, cr: float):
    """x = [β, r]: ẋ = A·x + b, z = C·x + e (linear tire, cos δ on the front force)."""
    m, iz, lf, lr = VEH.mass_kg, VEH.yaw_inertia_kgm2, VEH.lf_m, VEH.lr_m
    c = math.cos(d)
    A = np.array([[-(cf * c + cr) / (m * v), (-lf * cf * c + lr * cr) / (m * v * v) - 1.0],
                  [(-lf * cf * c + lr * cr) / iz, -(lf * lf * cf * c + lr * lr * cr) / (iz * v)]])
    b = np.array([cf * c * d / (m * v), lf * cf * c * d / iz])
    C = np.array([[-(cf * c + cr) / m, (-lf * cf * c + lr * cr) / (m * v)], [0.0, 1.0]])
    e = np.array([cf * c * d / m, 0.0])
    return A, b, C, e


def _discrete(x: np.ndarray, A: np.ndarray, b: np.ndarray, dt: float, n_sub: int):
    """n explicit-Euler sub-steps: returns the propagated x and Φ = (I + h·A)ⁿ."""
    h = dt / n_sub
    phi = np.linalg.matrix_power(np.eye(2) + h * A, n_sub)
    for _ in range(n_sub):
        x = x + h * (A @ x + b)
    return x, phi


def linear_kf(rec: Recording, cf: float, cr: float, q: tuple[float, float],
              R: tuple[float, float], sigma0: tuple[float, float], n_sub: int, hold: str):
    """Textbook KF (predict Φ·P·Φᵀ + Q, update P = (I − K·C)·P) on the LTV bicycle model."""
    d, v = rec["steer_angle_rad"], rec["speed_mps"]
    z = np.column_stack([rec["ay_mps2"], rec["yaw_rate_radps"]])
    n = len(rec)
    x = np.array([float(kinematic_sideslip_for(VEH, d[0])), z[0, 1]])
    P = np.diag(np.square(sigma0))
    Rm = np.diag(np.square(R))
    beta, sigma, nis = np.empty(n), np.empty(n), np.full(n, np.nan)
    beta[0], sigma[0] = x[0], math.sqrt(P[0, 0])
    for k in range(1, n):
        dt = rec.t_s[k] - rec.t_s[k - 1]
        du, vu = ((d[k - 1] + d[k]) / 2, (v[k - 1] + v[k]) / 2) if hold == "mean" \
            else (d[k - 1], v[k - 1])
        A, b, _, _ = _linear_model(du, vu, cf, cr)
        x, phi = _discrete(x, A, b, dt, n_sub)
        P = phi @ P @ phi.T + dt * np.diag(q)
        _, _, C, e = _linear_model(d[k], v[k], cf, cr)
        S = C @ P @ C.T + Rm
        K = P @ C.T @ np.linalg.inv(S)
        innov = z[k] - (C @ x + e)
        x = x + K @ innov
        P = (np.eye(2) - K @ C) @ P
        beta[k], sigma[k], nis[k] = x[0], math.sqrt(P[0, 0]), innov @ np.linalg.solve(S, innov)
    return beta, sigma, nis


# ------------------------------------------------------------------ convergence on the plant
def test_converges_to_true_beta_and_true_stiffness(plant: Recording) -> None:
    """Starting from the preset (Cf 25 % high, Cr 13 % low), the stiffness states converge to
    the plant's (over the last 30 s: mean within 3 %, every sample within 5 %; the rest is
    Euler discretisation error and noise) and β̂ to β within 0.15 mrad MAE."""
    obs = make_observer("ekf-dbm", VEH, noise=PLANT_NOISE)
    est = obs.estimate(plant)
    d = est.diagnostics
    tail = slice(len(plant) // 2, None)  # the last 30 s
    for name, true in (("stiffness_front_npr", CF_TRUE), ("stiffness_rear_npr", CR_TRUE)):
        rel = d[name][tail] / true - 1.0
        assert abs(rel.mean()) < 0.03 and np.abs(rel).max() < 0.05, (name, rel.mean())
    # the start was far off: 25 % and 13 %
    assert abs(d["stiffness_front_npr"][0] / CF_TRUE - 1) > 0.2
    err = np.abs(est.beta_rad - plant["beta_ref_rad"])
    assert err[tail].mean() < 1.5e-4
    kin = np.abs(kinematic_sideslip_for(VEH, plant["steer_angle_rad"]) - plant["beta_ref_rad"])
    assert kin[tail].mean() > 3 * err[tail].mean()
    # σ from P is in the right range: the error is mostly within 3σ
    assert np.mean(err[tail] < 3 * est.sigma_rad[tail]) > 0.95
    assert np.all(est.valid[1:]) and d["mode"][0] == 2.0


def test_scale_mode_keeps_the_preset_ratio_and_finds_the_scale() -> None:
    rec = simulate_linear_plant(40.0, cf=0.75 * CF0, cr=0.75 * CR0, seed=3)
    obs = make_observer("ekf-dbm", VEH, stiffness="scale", noise=PLANT_NOISE)
    d = obs.estimate(rec).diagnostics
    ratio = d["stiffness_front_npr"] / d["stiffness_rear_npr"]
    np.testing.assert_allclose(ratio, CF0 / CR0, rtol=1e-9)
    assert abs(d["stiffness_front_npr"][-1] / (0.75 * CF0) - 1) < 0.03


# ------------------------------------------------------------------ equals a linear KF
@pytest.mark.parametrize(("n_sub", "hold"), [(1, "zoh"), (4, "mean")])
def test_frozen_stiffness_equals_an_independent_linear_kf(plant: Recording, n_sub: int,
                                                          hold: str) -> None:
    noise = {**PLANT_NOISE, "q_stiffness_rel_ps": 0.0, "stiffness_front_npr": CF_TRUE,
             "stiffness_rear_npr": CR_TRUE}
    obs = make_observer("ekf-dbm", VEH, noise=noise, sigma_stiffness0_rel=0.0,
                        substeps=n_sub, input_hold=hold)
    est = obs.estimate(plant)
    beta, sigma, nis = linear_kf(plant, CF_TRUE, CR_TRUE,
                                 (PLANT_NOISE["q_beta_rad2ps"], PLANT_NOISE["q_yaw_rate_rad2ps3"]),
                                 (SIGMA_AY, SIGMA_R), (obs.sigma_kinematic_rad,
                                                       EKFDBMObserver.P0_YAW_RATE_RADPS),
                                 n_sub, hold)
    np.testing.assert_allclose(est.beta_rad, beta, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(est.diagnostics["sigma_filter_rad"], sigma, rtol=1e-7)
    np.testing.assert_allclose(est.diagnostics["nis"][1:], nis[1:], rtol=1e-6, atol=1e-10)
    # the stiffness never moved
    assert np.all(est.diagnostics["stiffness_front_npr"] == CF_TRUE)


# ------------------------------------------------------------------ χ² consistency
def _discrete_plant(n: int, q: tuple[float, float], cf: float, cr: float, seed: int,
                    n_sub: int = 4) -> Recording:
    """The filter's own discrete model (mean-hold, Euler sub-steps) driven by white noise
    w ~ N(0, Δt·diag(q)), measured with R = diag(σ_ay², σ_r²): the filter is exact for it."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / RATE_HZ
    t_s = np.arange(n) * dt
    d = np.array([steer_profile(t, 2.0) for t in t_s])
    v = np.array([speed_profile(t) for t in t_s])
    x = np.array([float(kinematic_sideslip_for(VEH, d[0])), 0.0])
    xs = np.empty((n, 2))
    xs[0] = x
    for k in range(1, n):
        A, b, _, _ = _linear_model((d[k - 1] + d[k]) / 2, (v[k - 1] + v[k]) / 2, cf, cr)
        x, _ = _discrete(x, A, b, dt, n_sub)
        x = x + np.sqrt(dt * np.asarray(q)) * rng.standard_normal(2)
        xs[k] = x
    ay = np.empty(n)
    for k in range(n):
        _, _, C, e = _linear_model(d[k], v[k], cf, cr)
        ay[k] = (C @ xs[k] + e)[0]
    ch = {"steer_angle_rad": d, "speed_mps": v,
          "ay_mps2": ay + SIGMA_AY * rng.standard_normal(n),
          "yaw_rate_radps": xs[:, 1] + SIGMA_R * rng.standard_normal(n),
          "beta_ref_rad": xs[:, 0]}
    return Recording(t_s, ch, RecordingMeta(name="discrete-plant", vehicle=VEH.name))


@pytest.mark.parametrize("augmented", [False, True], ids=["frozen", "augmented"])
def test_nis_is_chi2_consistent_on_the_linear_plant(augmented: bool) -> None:
    """Mean NIS of 2-dof innovations within the 99.7 % interval 2 ± 3·√(4/N); the normalised β
    error (NEES of β, 1 dof) likewise near 1. Augmented: Cf, Cr estimated from a prior of
    ±10 % around the truth (q_c = 0: constant parameters)."""
    q = (1e-5, 1e-3)
    n, burn = 6000, 250
    rec = _discrete_plant(n, q, CF0, CR0, seed=11)
    noise = {"sigma_ay_mps2": SIGMA_AY, "sigma_yaw_rate_radps": SIGMA_R, "q_beta_rad2ps": q[0],
             "q_yaw_rate_rad2ps3": q[1], "q_stiffness_rel_ps": 0.0}
    obs = make_observer("ekf-dbm", VEH, noise=noise,
                        sigma_stiffness0_rel=0.1 if augmented else 0.0)
    est = obs.estimate(rec)
    nis = est.diagnostics["nis"][burn:]
    assert np.all(np.isfinite(nis))
    half_width = 3.0 * math.sqrt(4.0 / nis.size)
    assert abs(nis.mean() - 2.0) < half_width, nis.mean()
    nees = ((est.beta_rad - rec["beta_ref_rad"]) / est.diagnostics["sigma_filter_rad"])[burn:] ** 2
    # β errors are autocorrelated, so the interval is wider than for independent samples
    assert 0.8 < nees.mean() < 1.2, nees.mean()


# ------------------------------------------------------------------ low speed and reverse
def _stop_and_reverse(wheel_speeds: bool) -> Recording:
    """10 m/s → standstill (4 s) → reverse at −4 m/s → standstill → 12 m/s, steering all along."""
    t = np.arange(0.0, 40.0, 1.0 / RATE_HZ)
    v = np.interp(t, [0, 5, 8, 12, 16, 20, 24, 28, 34, 40], [10, 10, 0, 0, -4, -4, 0, 0, 12, 12])
    rng = np.random.default_rng(5)
    d = 0.2 * np.sin(2 * np.pi * 0.1 * t)
    r = v * np.tan(d) / VEH.wheelbase_m + 0.002 * rng.standard_normal(t.size)
    ch = {"steer_angle_rad": d, "ay_mps2": v * r + 0.1 * rng.standard_normal(t.size),
          "yaw_rate_radps": r}
    if wheel_speeds:  # wheel-speed sensors measure |ω|·R: reverse looks like forward
        for w in ("fl", "fr", "rl", "rr"):
            ch[f"wheel_speed_{w}_mps"] = np.abs(v)
    else:
        ch["speed_mps"] = v
    return Recording(t, ch, RecordingMeta(name="stop-and-reverse", vehicle=VEH.name))


@pytest.mark.parametrize("wheel_speeds", [False, True], ids=["signed-speed", "wheel-speeds"])
@pytest.mark.parametrize("tire", ["linear", "pacejka"])
def test_standstill_and_reverse_stay_finite(wheel_speeds: bool, tire: str) -> None:
    rec = _stop_and_reverse(wheel_speeds)
    obs = make_observer("ekf-dbm", VEH, tire=tire)
    est = obs.estimate(rec)
    assert np.all(np.isfinite(est.beta_rad)) and np.all(np.isfinite(est.sigma_rad))
    # unsigned wheel speeds make reverse look like forward driving against the model (the
    # stiffness states collapse there), but β̂ stays a forward-driving angle
    assert np.all(np.abs(est.beta_rad) < math.pi / 2)
    mode = est.diagnostics["mode"]
    speed = rec["wheel_speed_rl_mps"] if wheel_speeds else rec["speed_mps"]
    slow = speed < obs.v_kinematic_enter_mps
    # kinematic wherever the speed is below the entry threshold: β̂ is exactly eq. 1
    assert np.all(mode[slow] == 0.0) and not np.any(est.valid[slow])
    np.testing.assert_array_equal(est.beta_rad[slow],
                                  kinematic_sideslip_for(VEH, rec["steer_angle_rad"][slow]))
    # back to the EKF when driving again
    assert np.all(mode[rec.t_s > 36.0] == 1.0) and np.all(est.valid[rec.t_s > 36.0])


def test_mode_switch_has_hysteresis() -> None:
    t = np.arange(0.0, 10.0, 1.0 / RATE_HZ)
    v = 2.75 + 0.3 * np.sin(2 * np.pi * 2.0 * t)  # noise-like wobble between 2.45 and 3.05 m/s
    rec = Recording(t, {"steer_angle_rad": np.full(t.size, 0.05), "speed_mps": v,
                        "ay_mps2": np.zeros(t.size), "yaw_rate_radps": np.zeros(t.size)},
                    RecordingMeta(name="wobble", vehicle=VEH.name))
    mode = make_observer("ekf-dbm", VEH).estimate(rec).diagnostics["mode"]
    # the wobble crosses 3.0 and 2.5 m/s twice a cycle: each crossing pair is one switch
    switches = int(np.sum(np.diff(mode[1:]) != 0))
    assert 0 < switches <= 2 * 2 * 10
    rec2 = rec.with_channels(speed_mps=2.75 + 0.2 * np.sin(2 * np.pi * 2.0 * t))  # 2.55..2.95
    mode2 = make_observer("ekf-dbm", VEH).estimate(rec2).diagnostics["mode"]
    assert np.all(mode2[1:] == 0.0)  # never above the exit threshold: stays kinematic


# ------------------------------------------------------------------ streaming = batch
@pytest.mark.parametrize("config", [{}, {"tire": "pacejka"}, {"stiffness": "scale"},
                                    {"substeps": 1, "input_hold": "zoh"}],
                         ids=["default", "pacejka", "scale", "euler-zoh"])
def test_streaming_equals_batch(config: dict) -> None:
    rec = _stop_and_reverse(wheel_speeds=True).slice(0, 1500)
    obs = make_observer("ekf-dbm", VEH, **config)
    for runner in (obs, Monitored(obs)):  # the observer's own, and with the input monitor
        batch = runner.estimate(rec)
        streamed = stream(runner, rec)
        np.testing.assert_array_equal(streamed.beta_rad, batch.beta_rad)
        np.testing.assert_array_equal(streamed.sigma_rad, batch.sigma_rad)
        np.testing.assert_array_equal(streamed.valid, batch.valid)


def test_time_gap_restarts_but_keeps_the_stiffness(plant: Recording) -> None:
    a, b = plant.slice(0, 1500), plant.slice(1500, 3000)
    t = np.concatenate([a.t_s, b.t_s + 5.0])  # a 5 s hole
    joined = Recording(t, {k: np.concatenate([a[k], b[k]]) for k in a.names},
                       plant.meta)
    obs = make_observer("ekf-dbm", VEH, noise=PLANT_NOISE)
    d = obs.estimate(joined).diagnostics
    assert d["mode"][1500] == 2.0
    assert d["stiffness_front_npr"][1500] == d["stiffness_front_npr"][1499]


# ------------------------------------------------------------------ Pacejka configuration
def test_pacejka_filter_equals_linear_at_small_slip() -> None:
    """|α| ≲ 2 mrad: sin(C·atan(Bα)) = Cα·α·(1 − O((Bα)²)), (Bα)² < 1e-3."""
    rec = simulate_linear_plant(20.0, seed=4, amp=0.3)
    lin = make_observer("ekf-dbm", VEH, noise=PLANT_NOISE).estimate(rec)
    pac = make_observer("ekf-dbm", VEH, tire="pacejka", noise=PLANT_NOISE).estimate(rec)
    scale = np.abs(lin.beta_rad).max()
    assert scale > 5e-4
    assert np.abs(pac.beta_rad - lin.beta_rad).max() < 0.01 * scale
    assert not np.array_equal(pac.beta_rad, lin.beta_rad)  # a different model was run


# ------------------------------------------------------------------ tuning and persistence
def test_fit_tunes_on_training_data_and_the_artifact_round_trips(tmp_path: Path) -> None:
    train = simulate_linear_plant(30.0, seed=7)
    val = simulate_linear_plant(20.0, seed=8)
    obs = make_observer("ekf-dbm", VEH, fit_max_evals=80)
    start_val = obs.score_mae_rad([val])
    obs.fit([train], [val])
    info = obs.describe()
    json.dumps(info)  # JSON-able
    assert info["fit"]["objective_tuned"] < info["fit"]["objective_start"]
    assert info["fit"]["validation_mae_mrad_tuned"] < 1e3 * start_val
    assert info["params"] == obs.params.to_dict() != obs.default_params().to_dict()
    path = obs.save(tmp_path / "ekf.safetensors")
    loaded = load_observer(path)
    assert loaded.describe() == info
    np.testing.assert_array_equal(loaded.estimate(val).beta_rad, obs.estimate(val).beta_rad)


def test_nll_objective_needs_no_reference() -> None:
    train = simulate_linear_plant(20.0, seed=9).without("beta_ref_rad", "vx_ref_mps",
                                                         "vy_ref_mps")
    obs = make_observer("ekf-dbm", VEH, fit_objective="nll", fit_max_evals=40).fit([train])
    assert obs.fit_info["objective_tuned"] <= obs.fit_info["objective_start"]


def test_fit_stiffness_false_tunes_the_noise_and_keeps_the_vehicles_stiffness() -> None:
    """A plant 30 % stiffer than the preset: the full fit moves the initial stiffnesses, the
    noise-only fit keeps them at the vehicle's and still lowers its objective."""
    train = simulate_linear_plant(20.0, cf=1.3 * VEH.cornering_stiffness_front_npr,
                                  cr=1.3 * VEH.cornering_stiffness_rear_npr, seed=11)
    full = make_observer("ekf-dbm", VEH, fit_max_evals=60, fit_starts=1).fit([train])
    noise = make_observer("ekf-dbm", VEH, fit_max_evals=60, fit_starts=1,
                          fit_stiffness=False).fit([train])
    assert "stiffness_front_npr" in full.fit_info["tuned_parameters"]
    assert full.params.stiffness_front_npr != VEH.cornering_stiffness_front_npr
    assert not any(n.startswith("stiffness") for n in noise.fit_info["tuned_parameters"])
    assert (noise.params.stiffness_front_npr, noise.params.stiffness_rear_npr) == (
        VEH.cornering_stiffness_front_npr, VEH.cornering_stiffness_rear_npr)
    assert noise.fit_info["objective_tuned"] < noise.fit_info["objective_start"]
    assert noise.params.sigma_ay_mps2 != noise.default_params().sigma_ay_mps2


def test_fit_respects_its_sample_budget() -> None:
    pieces = [simulate_linear_plant(10.0, seed=s) for s in range(6)]  # 6 × 500 samples
    obs = make_observer("ekf-dbm", VEH, fit_max_evals=10, fit_max_samples=1200).fit(pieces)
    assert 500 <= obs.fit_info["n_train_samples"] <= 1200
    # per start; Nelder-Mead may overshoot maxfev by a step
    assert obs.fit_info["n_evaluations"] <= obs.fit_starts * (10 + 2)


def test_fit_keeps_the_best_of_its_starts() -> None:
    """Several seeded starts: the kept parameters are those of the lowest training objective,
    never worse than the single start from the defaults; refitting gives the same result."""
    pieces = [simulate_linear_plant(10.0, seed=s) for s in range(3)]
    one = make_observer("ekf-dbm", VEH, fit_max_evals=40, fit_starts=1).fit(pieces)
    three = make_observer("ekf-dbm", VEH, fit_max_evals=40, fit_starts=3).fit(pieces)
    per_start = three.fit_info["objective_per_start"]
    assert len(per_start) == 3
    assert three.fit_info["objective_tuned"] == min(per_start)
    assert per_start[0] == one.fit_info["objective_tuned"]
    assert three.fit_info["objective_tuned"] <= one.fit_info["objective_tuned"]
    again = make_observer("ekf-dbm", VEH, fit_max_evals=40, fit_starts=3).fit(pieces)
    assert again.params == three.params


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"tire": "magic"}, "tire must be one of"),
    ({"stiffness": "both"}, "stiffness must be"),
    ({"v_kinematic_enter_mps": 4.0, "v_kinematic_exit_mps": 3.0}, "v_kinematic_enter_mps"),
    ({"noise": {"sigma_ay": 0.1}}, "unknown noise parameter"),
    ({"noise": {"sigma_ay_mps2": -1.0}}, "positive and finite"),
    ({"substeps": 0}, "substeps"),
    ({"fit_objective": "mse"}, "fit_objective"),
    ({"fit_starts": 0}, "fit_starts"),
    ({"fit_stiffness": "no"}, "fit_stiffness"),
])
def test_bad_configuration_is_rejected(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_observer("ekf-dbm", VEH, **kwargs)


# ------------------------------------------------------------------ real log
DATA = Path(__file__).parents[2] / "shared" / "data"


@pytest.mark.shared_data
def test_fitted_ekf_beats_the_kinematic_model_on_the_race_log() -> None:
    if not (DATA / "stanford-250lm").exists():
        pytest.skip("../shared/data/stanford-250lm is absent (real-log check)")
    import sideslip.io as sio

    recs = sio.load(DATA / "stanford-250lm")
    ekf = run_protocol(make_observer("ekf-dbm", "revs-250lm", fit_max_evals=150), recs)
    kin = run_protocol(make_observer("kinematic", "revs-250lm"), recs)
    assert ekf.scenarios["overall"].mae_mrad < 0.5 * kin.scenarios["overall"].mae_mrad
    assert ekf.observer_info["fit"]["tuned"] is True

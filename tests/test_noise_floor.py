"""The reference's noise floor on synthetic references with a known white noise."""

import math

import numpy as np
import pytest
from tests.conftest import turning_recording

from sideslip.evaluation import noise_sigma, reference_noise_floor, within_noise_floor
from sideslip.evaluation.noise import smoothing_residual_kernel
from sideslip.signals import Recording

MIN_SPEED_MPS = 3.0


def _noisy_reference(sigma_rad: float, rate_hz: float, freq_hz: float = 0.5, seed: int = 0,
                     duration_s: float = 120.0, speed_mps: float = 20.0) -> Recording:
    """A drive whose reference is a smooth β (two sines, ±70 mrad) plus N(0, σ²)."""
    r = turning_recording(n=int(duration_s * rate_hz), rate_hz=rate_hz, v_mps=speed_mps)
    t = r.t_s
    beta = 0.05 * np.sin(2 * np.pi * freq_hz * t) + 0.02 * np.sin(2 * np.pi * 0.37 * freq_hz * t
                                                                   + 1.0)
    noisy = beta + sigma_rad * np.random.default_rng(seed).standard_normal(t.size)
    ch = {c: r[c] for c in r.names}
    ch.update(beta_ref_rad=noisy, vx_ref_mps=speed_mps * np.cos(noisy),
              vy_ref_mps=speed_mps * np.sin(noisy))
    return Recording(t, ch, r.meta)


@pytest.mark.parametrize("rate_hz", [50.0, 100.0])
@pytest.mark.parametrize("sigma_rad", [0.5e-3, 2e-3])
def test_known_white_noise_is_recovered_within_ten_percent(rate_hz, sigma_rad):
    recs = [_noisy_reference(sigma_rad, rate_hz, seed=i) for i in range(2)]
    nf = reference_noise_floor(recs, MIN_SPEED_MPS)
    assert nf["sigma_mrad"] == pytest.approx(sigma_rad * 1e3, rel=0.10)
    assert nf["mae_floor_mrad"] == pytest.approx(nf["sigma_mrad"] * math.sqrt(2 / math.pi))
    assert nf["n_residuals"] > 10_000


def test_the_difference_cross_check_is_an_upper_bound_on_a_fast_reference():
    # β changing by several mrad per sample: differences see the signal, the smooth fit does not
    rec = _noisy_reference(1e-3, 50.0, freq_hz=1.0)
    sig, _ = noise_sigma([rec], MIN_SPEED_MPS)
    diff, _ = noise_sigma([rec], MIN_SPEED_MPS, method="difference")
    assert sig == pytest.approx(1e-3, rel=0.10)
    assert diff > 2 * sig
    nf = reference_noise_floor([rec], MIN_SPEED_MPS)
    assert nf["sigma_difference_mrad"] == pytest.approx(diff * 1e3)


def test_the_residual_kernel_annihilates_quadratics_and_has_the_stated_gain():
    for rate_hz in (50.0, 100.0, 200.0):
        k = smoothing_residual_kernel(rate_hz)
        assert k.size % 2 == 1 and abs(k.size / rate_hz - 0.2) <= 1.0 / rate_hz
        x = np.arange(k.size, dtype=float) - k.size // 2
        for poly in (np.ones_like(x), x, x * x):
            assert abs(float(k @ poly)) < 1e-9 * max(1.0, float(np.abs(poly).max()))
        # white noise through the kernel: variance Σk² (checked by simulation)
        w = np.random.default_rng(0).standard_normal(400_000)
        r = np.convolve(w, k[::-1], mode="valid")
        assert r.var() == pytest.approx(float(k @ k), rel=0.02)


def test_samples_below_the_minimum_speed_are_not_used():
    rec = _noisy_reference(1e-3, 50.0)
    n = len(rec)
    slow = np.arange(n) < n // 2
    ch = {c: rec[c] for c in rec.names}
    beta = ch["beta_ref_rad"] + np.where(slow, 0.05 * np.random.default_rng(5).standard_normal(n),
                                         0.0)
    speed = np.where(slow, 1.0, 20.0)
    ch.update(beta_ref_rad=beta, vx_ref_mps=speed * np.cos(beta), vy_ref_mps=speed * np.sin(beta))
    for w in ("fl", "fr", "rl", "rr"):
        ch[f"wheel_speed_{w}_mps"] = speed
    nf = reference_noise_floor([Recording(rec.t_s, ch, rec.meta)], MIN_SPEED_MPS)
    assert nf["sigma_mrad"] == pytest.approx(1.0, rel=0.10)


def test_no_reference_gives_no_floor_and_within_is_unknown():
    bare = turning_recording().without("beta_ref_rad", "vx_ref_mps", "vy_ref_mps")
    nf = reference_noise_floor([bare], MIN_SPEED_MPS)
    assert nf["sigma_mrad"] is None and nf["mae_floor_mrad"] is None
    assert within_noise_floor(1.0, nf) is None
    assert within_noise_floor(1.0, {"mae_floor_mrad": 1.5}) is True
    assert within_noise_floor(2.0, {"mae_floor_mrad": 1.5}) is False
    assert within_noise_floor(float("nan"), {"mae_floor_mrad": 1.5}) is None

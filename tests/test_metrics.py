"""Error metrics and σ scores against closed forms and samples with a known distribution."""

import json
import math
from statistics import NormalDist

import numpy as np
import pytest

from sideslip.evaluation import RELIABILITY_LEVELS, error_stats, gaussian_nll, reliability

N = 200_000


def _gaussian(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Errors e ~ N(0, σ²) with σ varying per sample (1–5 mrad)."""
    rng = np.random.default_rng(seed)
    sigma = 1e-3 * (1 + np.arange(N) % 5)
    return sigma * rng.standard_normal(N), sigma


def _tolerance(p: float) -> float:
    """Four binomial standard errors of a share p over N samples."""
    return 4 * math.sqrt(p * (1 - p) / N)


def test_coverage_of_a_calibrated_gaussian_sigma():
    e, s = _gaussian()
    st = error_stats(e, s)
    p1 = math.erf(1 / math.sqrt(2))  # 0.6827
    p2 = math.erf(2 / math.sqrt(2))  # 0.9545
    assert st.coverage_1sigma == pytest.approx(p1, abs=_tolerance(p1))
    assert st.coverage_2sigma == pytest.approx(p2, abs=_tolerance(p2))
    assert st.n_sigma == st.n == N


def test_a_too_narrow_sigma_covers_less():
    e, s = _gaussian(1)
    st = error_stats(e, s / 2)  # |e| ≤ σ/2·k  ⇔  |z| ≤ k/2
    p = math.erf(0.5 / math.sqrt(2))  # 0.383
    assert st.coverage_1sigma == pytest.approx(p, abs=_tolerance(p))


def test_nll_is_the_gaussian_closed_form():
    e = np.array([1e-3, -2e-3, 0.0])
    s = np.array([1e-3, 1e-3, 4e-3])
    by_hand = [0.5 * math.log(2 * math.pi * 1e-6) + 0.5,
               0.5 * math.log(2 * math.pi * 1e-6) + 2.0,
               0.5 * math.log(2 * math.pi * 16e-6)]
    np.testing.assert_allclose(gaussian_nll(e, s), by_hand, rtol=1e-12)
    assert error_stats(e, s).nll == pytest.approx(sum(by_hand) / 3, rel=1e-12)
    # the density of scipy-free NormalDist agrees
    assert -math.log(NormalDist(0, 1e-3).pdf(-2e-3)) == pytest.approx(by_hand[1], rel=1e-12)


def test_mean_nll_of_a_calibrated_sigma_is_its_entropy():
    # E[½ln(2πσ²) + e²/2σ²] = ½ln(2πσ²) + ½ for e ~ N(0, σ²)
    e, s = _gaussian(2)
    expected = float(np.mean(0.5 * np.log(2 * np.pi * s * s))) + 0.5
    assert error_stats(e, s).nll == pytest.approx(expected, abs=4 * math.sqrt(0.5 / N))


def test_p95_of_a_known_array():
    # |e| = 1…100 mrad: the 95th percentile between order statistics 95 and 96 is 95.05
    e = np.arange(1, 101) * 1e-3 * np.where(np.arange(100) % 2, 1, -1)
    st = error_stats(e)
    assert st.p95_mrad == pytest.approx(95.05)
    assert st.max_mrad == pytest.approx(100.0)
    assert st.mae_mrad == pytest.approx(50.5)


def test_samples_without_a_finite_positive_sigma_are_not_scored_for_sigma():
    e = np.array([1e-3, 1e-3, 5e-3, 0.0, 9.0])
    s = np.array([2e-3, np.nan, 1e-3, 0.0, np.inf])
    st = error_stats(e, s)
    assert st.n == 5 and st.n_sigma == 2  # σ = NaN, 0 and ∞ are left out
    assert st.coverage_1sigma == pytest.approx(0.5)  # 1 ≤ 2 yes, 5 ≤ 1 no
    assert st.coverage_2sigma == pytest.approx(0.5)  # 5 ≤ 2 no
    assert st.max_mrad == pytest.approx(9000.0)  # errors are scored on every sample


def test_without_sigma_the_sigma_scores_are_null_in_json():
    d = error_stats(np.array([1e-3, -2e-3])).to_dict()
    for k in ("coverage_1sigma", "coverage_2sigma", "nll"):
        assert d[k] is None
    assert d["n_sigma"] == 0 and d["p95_mrad"] is not None
    d = error_stats(np.array([1e-3]), np.array([np.nan])).to_dict()
    assert d["coverage_1sigma"] is None and d["n_sigma"] == 0
    empty = error_stats(np.empty(0), np.empty(0)).to_dict()
    assert empty["p95_mrad"] is None and empty["n"] == 0
    json.dumps(empty, allow_nan=False)


def test_sigma_of_another_shape_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        error_stats(np.zeros(3), np.ones(2))


def test_reliability_of_a_calibrated_sigma_is_the_diagonal():
    e, s = _gaussian(3)
    curve = reliability(e, s)
    assert curve is not None and curve["nominal"] == list(RELIABILITY_LEVELS)
    for p, obs in zip(curve["nominal"], curve["observed"], strict=True):
        assert obs == pytest.approx(p, abs=_tolerance(p)), p
    # a σ twice too wide: |e| ≤ z_p·2σ has probability erf(√2·z_p)
    wide = reliability(e, 2 * s)
    assert wide is not None
    for p, obs in zip(wide["nominal"], wide["observed"], strict=True):
        z = NormalDist().inv_cdf(0.5 + 0.5 * p)
        assert obs == pytest.approx(math.erf(math.sqrt(2) * z), abs=_tolerance(p)), p
    assert reliability(e, None) is None
    assert reliability(e, np.full(N, np.nan)) is None


def test_block_standard_error_of_coverage_when_whole_blocks_hit_or_miss():
    """Blocks that are all inside or all outside ±1σ: the coverage is a mean of J block
    outcomes, and its standard error is theirs, std(ddof=1)/√J — not the binomial one of the
    samples."""
    rng = np.random.default_rng(3)
    n_per, j = 200, 12
    inside = rng.random(j) < 0.6
    e = np.repeat(np.where(inside, 0.5, 3.0), n_per) * 1e-3
    s = np.full(e.size, 1e-3)
    g = np.repeat(np.arange(j), n_per)
    st = error_stats(e, s, groups=g)
    assert st.n_blocks == j
    assert st.coverage_1sigma == pytest.approx(inside.mean())
    assert st.coverage_1sigma_se == pytest.approx(np.std(inside, ddof=1) / math.sqrt(j))
    assert st.coverage_1sigma_se > 5 * math.sqrt(0.25 / e.size)
    assert st.coverage_2sigma == pytest.approx(inside.mean())  # 3σ errors miss ±2σ too


def test_block_standard_error_of_independent_samples_is_the_binomial_one():
    rng = np.random.default_rng(4)
    e = rng.normal(size=40_000)
    st = error_stats(e, np.ones(e.size), groups=np.arange(e.size) % 400)
    p = st.coverage_1sigma
    assert st.coverage_1sigma_se == pytest.approx(math.sqrt(p * (1 - p) / e.size), rel=0.15)
    assert math.isnan(error_stats(e, np.ones(e.size), groups=np.zeros(e.size)).coverage_1sigma_se)
    assert error_stats(e, np.ones(e.size)).n_blocks == 0

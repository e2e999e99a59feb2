"""Exact quantiles and pooled scores from chunks read again and again, never held together."""

import numpy as np
import pytest

from sideslip.evaluation import quantiles
from sideslip.evaluation.metrics import error_stats, pooled_error_stats, pooled_reliability
from sideslip.evaluation.metrics import reliability as one_reliability
from sideslip.evaluation.noise import robust_std, robust_stds


def _data(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.standard_t(2, n) * 0.003  # heavy tails: the wanted values sit in a dense bin
    x[: n // 5] = np.round(x[: n // 5], 3)  # many ties
    return x


def _chunks(x: np.ndarray, cuts: list[int]):
    parts = np.split(x, cuts)
    reads = []

    def chunks():
        reads.append(1)
        for p in parts:
            yield {"g": p, "h": p[p > 0]}

    return chunks, reads


@pytest.mark.parametrize("n", [1, 2, 3, 50, 20_001])
def test_percentile_and_median_equal_numpys_when_the_bins_must_be_refined(monkeypatch, n):
    monkeypatch.setattr(quantiles, "BINS", 4)  # force several narrowing passes …
    monkeypatch.setattr(quantiles, "COLLECT", 8)  # … before a bin is small enough to sort
    x = _data(n, n)
    chunks, reads = _chunks(x, [n // 3, n // 2] if n > 2 else [])
    pos = x[x > 0]
    counts = {"g": x.size, "h": pos.size}
    ranges = {"g": (x.min(), x.max())} | ({"h": (pos.min(), pos.max())} if pos.size else {})
    for q in (0.0, 5.0, 50.0, 95.0, 100.0):
        got = quantiles.percentile(chunks, q, counts, ranges)
        assert got["g"] == np.percentile(x, q)  # exact, not approximately
        if pos.size:
            assert got["h"] == np.percentile(pos, q)
        else:
            assert np.isnan(got["h"])
    med = quantiles.median(chunks, counts, ranges)
    assert med["g"] == np.median(x)
    if n > 100:
        assert len(reads) > 3  # the refinement did take passes


def test_pooled_error_stats_over_chunks_equal_the_stats_of_the_whole():
    rng = np.random.default_rng(4)
    e = _data(30_000, 7)
    s = np.abs(rng.normal(0.004, 0.001, e.size))
    s[::11] = np.nan
    g = rng.integers(0, 25, e.size)
    whole = error_stats(e, s, g)
    parts = np.split(np.arange(e.size), [999, 10_000, 25_000])
    pooled = pooled_error_stats(lambda: ({"all": (e[i], s[i], g[i])} for i in parts))["all"]
    for k, v in whole.to_dict().items():
        w = pooled.to_dict()[k]
        if k in ("p95_mrad", "max_mrad", "n", "n_sigma", "n_blocks", "coverage_1sigma",
                 "coverage_2sigma"):
            assert w == v, k  # order statistics and counts: exact
        else:
            assert w == pytest.approx(v, rel=1e-12), k  # sums: up to rounding
    assert whole.p95_mrad == np.percentile(np.abs(e), 95) * 1e3
    assert whole.coverage_1sigma == np.mean(np.abs(e[~np.isnan(s)]) <= s[~np.isnan(s)])
    rel = pooled_reliability((e[i], s[i]) for i in parts)
    assert rel == one_reliability(e, s)


def test_robust_std_of_chunks_equals_the_median_absolute_deviation():
    x = _data(10_001, 3)
    want = 1.4826 * np.median(np.abs(x - np.median(x)))
    assert robust_std(x) == want
    got = robust_stds(lambda: ({"a": p} for p in np.array_split(x, 7)))
    assert got["a"] == (want, x.size)
    # a Gaussian's robust std is its σ (a known truth, to sampling error)
    z = np.random.default_rng(0).normal(0.0, 0.002, 200_000)
    assert robust_std(z) == pytest.approx(0.002, rel=0.01)


def test_values_a_few_ulps_apart_and_many_times_each_are_resolved(monkeypatch):
    monkeypatch.setattr(quantiles, "BINS", 4)
    monkeypatch.setattr(quantiles, "COLLECT", 8)  # fewer than any value's repeats
    a = 1.0
    b = np.nextafter(a, 2.0)
    c = np.nextafter(b, 2.0)
    x = np.array([a] * 20 + [b] * 20 + [c] * 15)
    np.random.default_rng(0).shuffle(x)

    def chunks():
        return ({"g": p} for p in np.array_split(x, 3))

    for q in (0.0, 10.0, 40.0, 50.0, 60.0, 90.0, 100.0):
        got = quantiles.percentile(chunks, q, {"g": x.size}, {"g": (x.min(), x.max())})["g"]
        assert got == np.percentile(x, q), q

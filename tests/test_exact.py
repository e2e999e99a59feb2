"""Pooled scores and inference products that do not depend on who computed them: the same
samples chunked, ordered or aligned differently give the same bits."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sideslip.evaluation.metrics import error_stats, pooled_error_stats, pooled_reliability
from sideslip.kernels import ExactSum, accumulate_product, exact_sum, product
from sideslip.kernels.dense import PackedChain, dense_chain_rows


def misaligned(a: np.ndarray, offset_bytes: int) -> np.ndarray:
    """A copy of ``a`` whose data start ``offset_bytes`` past a 64-byte boundary."""
    raw = np.empty(a.nbytes + 128, dtype=np.uint8)
    start = (-raw.ctypes.data) % 64 + offset_bytes
    out = raw[start:start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    assert out.ctypes.data % 64 == offset_bytes % 64
    return out


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=200, deadline=None)
@given(st.lists(finite, max_size=60), st.integers(0, 2**32 - 1))
def test_exact_sum_is_fsum_in_any_chunking_and_order(values, seed):
    x = np.array(values, dtype=np.float64)
    try:
        want = math.fsum(values)
    except OverflowError:  # fsum gives up where a partial sum leaves float range
        return
    assert exact_sum(x) == want
    rng = np.random.default_rng(seed)
    acc = ExactSum()
    cuts = np.sort(rng.integers(0, x.size + 1, size=3))
    for part in np.split(rng.permutation(x), cuts):
        acc.merge(ExactSum().add(part))
    assert acc.value == want


def test_exact_sum_of_extremes_and_non_finite_values():
    tiny = np.nextafter(0.0, 1.0)  # the smallest subnormal, 2^-1074
    assert exact_sum([1e308, tiny, -1e308]) == tiny
    assert exact_sum([1.0, 1e-30, -1.0]) == 1e-30
    assert exact_sum([0.1] * 10) == 1.0  # a naive left-to-right sum gives 0.9999999999999999
    assert exact_sum(np.full(3 * 2**20, 0.1)) == math.fsum([0.1] * (3 * 2**20))
    assert exact_sum([]) == 0.0
    assert exact_sum([np.inf, 1.0]) == np.inf and exact_sum([-np.inf, -np.inf]) == -np.inf
    assert math.isnan(exact_sum([np.inf, -np.inf])) and math.isnan(exact_sum([np.nan, 1.0]))
    # a sum beyond float range rounds to ±inf, as a float sum would end
    assert exact_sum([1.7e308, 1.7e308]) == np.inf


def _scored_samples(n: int = 30_000, seed: int = 0):
    """Errors of very different sizes (a plain float sum of them depends on its order), σ,
    and block labels of 12 blocks over 3 drives."""
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 2e-3, n) * np.exp(rng.normal(0.0, 3.0, n))
    s = np.abs(rng.normal(3e-3, 1e-3, n)) + 1e-4
    s[rng.random(n) < 0.01] = np.nan  # some samples state no σ
    drive = np.repeat(np.arange(3), [n // 3, n // 3, n - 2 * (n // 3)])
    block = (drive.astype(np.int64) << 32) + (np.arange(n) * 4 // (n // 3 + 1)) % 4
    return e, s, block, drive


def _pooled(chunks):
    """The JSON figures of every group of the chunks (groups: all samples, and two halves by
    the sign of the error as a scenario split would)."""
    def grouped():
        for e, s, g in chunks:
            neg = e < 0
            yield {"overall": (e, s, g), "neg": (e[neg], s[neg], g[neg]),
                   "pos": (e[~neg], s[~neg], None)}
    stats = pooled_error_stats(lambda: list(grouped()))
    rel = pooled_reliability([(e, s) for e, s, _ in chunks])
    return {k: v.to_dict() for k, v in sorted(stats.items())}, rel


def test_pooled_figures_are_identical_bits_however_the_samples_are_chunked():
    e, s, g, drive = _scored_samples()
    rng = np.random.default_rng(7)
    one = [(e, s, g)]
    per_drive = [(e[drive == d], s[drive == d], g[drive == d]) for d in range(3)]
    cuts = np.sort(rng.choice(np.arange(1, e.size), size=40, replace=False))
    random_sizes = list(zip(*(np.split(a, cuts) for a in (e, s, g)), strict=True))
    perm = rng.permutation(e.size)
    shuffled = [(e[perm][i:i + 997], s[perm][i:i + 997], g[perm][i:i + 997])
                for i in range(0, e.size, 997)]
    shuffled.reverse()
    views = [tuple(misaligned(a, off) for a in chunk)
             for chunk, off in zip(per_drive, (8, 24, 40), strict=True)]
    want = _pooled(one)
    assert want[0]["overall"]["n_blocks"] == 12 and want[0]["overall"]["n_sigma"] < e.size
    for ways in (per_drive, random_sizes, shuffled, views):
        assert _pooled(ways) == want  # every figure, to the bit (NaN figures are None)
    # and a plain float sum of the same errors does depend on the chunking here
    plain = [float(np.sum([float(np.sum(c[0])) for c in w])) for w in (one, random_sizes,
                                                                        shuffled)]
    assert len(set(plain)) > 1
    assert want[0]["overall"]["bias_mrad"] == math.fsum(e.tolist()) / e.size * 1e3


def test_the_mae_of_one_chunk_is_the_exactly_rounded_mean():
    e, s, g, _ = _scored_samples(5000, seed=3)
    got = error_stats(e, s, g)
    assert got.mae_mrad == math.fsum(np.abs(e).tolist()) / e.size * 1e3
    assert got.rmse_mrad == math.sqrt(math.fsum((e * e).tolist()) / e.size) * 1e3


@pytest.mark.parametrize("n_out", [19, 3])  # the loop over outputs, and over rows (narrow)
def test_inference_products_do_not_depend_on_blocks_rows_or_alignment(n_out):
    rng = np.random.default_rng(1)
    a = rng.normal(size=(257, 37)) * np.exp(rng.normal(size=(257, 37)))
    w = rng.normal(size=(37, n_out))
    whole = product(a, w)
    # the fixed order: for every output, the terms added for k = 0, 1, ... (a known truth)
    r, j = 100, 2
    acc = 0.0
    for k in range(a.shape[1]):
        acc = acc + float(a[r, k]) * float(w[k, j])
    assert whole[r, j] == acc
    rows = np.vstack([product(a[i], w) for i in range(a.shape[0])])
    assert np.array_equal(rows, whole)
    assert np.array_equal(product(misaligned(a, 8), misaligned(w, 24)), whole)
    blocks = np.zeros_like(whole)
    for i in range(0, a.shape[0], 50):
        accumulate_product(a[i:i + 50], w, blocks[i:i + 50])
    assert np.array_equal(blocks, whole)


def test_a_dense_chain_gives_the_same_bits_in_any_block_size():
    rng = np.random.default_rng(2)
    layers = [(rng.normal(size=(8, 16)), rng.normal(size=16), True),
              (rng.normal(size=(17, 32)), rng.normal(size=32), True),
              (rng.normal(size=(32, 1)), rng.normal(size=1), False)]
    chain = PackedChain.of(layers, inject=1)
    x, extra = rng.normal(size=(3000, 8)), rng.normal(size=3000)
    out = np.empty((3000, 1))
    dense_chain_rows(chain.theta, chain.layout, chain.inject, x, extra, out)
    one_by_one = np.vstack([chain.forward(x[i:i + 1], extra[i:i + 1]) for i in range(0, 3000, 7)])
    assert np.array_equal(one_by_one, out[::7])
    assert np.array_equal(chain.forward(misaligned(x, 8), misaligned(extra, 16)), out)

"""NumPy float64 inference of the learned networks, shared by batch and streaming estimation.

Batch :meth:`estimate` and streaming :meth:`step` call the same functions, so they give the
same numbers; tests check these functions against the ``nn.Module`` forward passes in
:mod:`.networks` (two formulations of one network). Weights are plain arrays taken from the
module's ``state_dict``; nothing here imports torch. tanh is :func:`tanh_scalar` (compiled,
single-threaded, 8.9 ns per element here against NumPy's 29 ns, which had made ``np.tanh``
most of the MLP's batch time; torch's kernel was as fast alone but fought OpenBLAS for the
two cores when both used their thread pools).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Dense = tuple[FloatArray, FloatArray]  # (W (n_in, n_out), b (n_out,)): y = x W + b


def dense_layers(state: Mapping[str, NDArray[np.floating]], prefixes: Sequence[str],
                 dtype: type = np.float64) -> list[Dense]:
    """``[(weight.T, bias), ...]`` for the Linear layers named ``prefix.weight/.bias``."""
    return [(np.ascontiguousarray(np.asarray(state[f"{p}.weight"], dtype=dtype).T),
             np.asarray(state[f"{p}.bias"], dtype=dtype).copy()) for p in prefixes]


@numba.njit(cache=True)
def tanh_scalar(x: float) -> float:
    """tanh(x) = (1 − e)/(1 + e), e = exp(−2|x|), sign restored: within 3e-16 of ``np.tanh``
    in absolute terms (what a network's next layer sees), and 3× faster than libm's tanh
    here. Every inference kernel of this module uses it."""
    e = math.exp(-2.0 * abs(x))
    t = (1.0 - e) / (1.0 + e)
    return t if x >= 0.0 else -t


@numba.njit(cache=True)
def _tanh_flat(f: np.ndarray) -> None:
    for i in range(f.shape[0]):
        f[i] = tanh_scalar(f[i])


def tanh_inplace(a: FloatArray) -> FloatArray:
    """:func:`tanh_scalar` over a C-contiguous float64 array, in place (returns ``a``);
    8.9 ns per element against 29 ns for ``np.tanh`` on this machine, single-threaded."""
    _tanh_flat(a.reshape(-1))
    return a


#: Rows per block of :func:`mlp_forward`: the activations then stay in the L2 cache
#: (measured over 200 000 samples: 218 k samples/s in blocks of 1024 rows, 141 k/s in one pass).
FORWARD_BLOCK_ROWS = 1024


def mlp_forward(layers: Sequence[Dense], inject_at: int, x: FloatArray,
                extra: FloatArray) -> FloatArray:
    """Hybrid MLP forward: tanh after every layer but the last; ``extra`` (n, 1) is appended to
    the input of layer ``inject_at``. ``x`` is (n, n_in); returns (n,). Rows are independent:
    they are computed in blocks of :data:`FORWARD_BLOCK_ROWS`, with the same arithmetic per
    row as one pass over all of them."""
    n = x.shape[0]
    out = np.empty(n)
    last = len(layers) - 1
    for r0 in range(0, max(n, 1), FORWARD_BLOCK_ROWS):
        a = x[r0:r0 + FORWARD_BLOCK_ROWS]
        for i, (w, b) in enumerate(layers):
            if i == inject_at:
                a = np.concatenate([a, extra[r0:r0 + FORWARD_BLOCK_ROWS]], axis=1)
            a = a @ w
            a += b
            if i != last:
                tanh_inplace(a)
        out[r0:r0 + a.shape[0]] = a[:, 0]
    return out


@dataclass(frozen=True)
class PackedMLP:
    """The MLP's layers in three flat arrays for :func:`mlp_step_row` (a compiled kernel
    takes no list of arrays of different shapes cheaply): ``w``/``b`` all weights and biases,
    ``layout`` (L, 4) int64 rows [weight offset, bias offset, n_in, n_out]."""

    w: FloatArray
    b: FloatArray
    layout: NDArray[np.int64]
    width: int

    @classmethod
    def of(cls, layers: Sequence[Dense]) -> PackedMLP:
        layout = np.zeros((len(layers), 4), dtype=np.int64)
        wo = bo = 0
        for i, (w, b) in enumerate(layers):
            layout[i] = (wo, bo, w.shape[0], w.shape[1])
            wo += w.size
            bo += b.size
        width = int(max(max(w.shape) for w, _ in layers)) + 1
        return cls(np.concatenate([np.ascontiguousarray(w).ravel() for w, _ in layers]),
                   np.concatenate([b for _, b in layers]), layout, width)


@numba.njit(cache=True)
def _dense_chain(h, acc, w, b, layout, inject_at, extra):  # noqa: ANN001, ANN201 - numba
    """Dense layers of a :class:`PackedMLP` on the vector in ``h``: tanh after every layer
    but the last, ``extra`` appended to the input of layer ``inject_at`` (none if < 0). The
    last layer's output (bias added, no tanh) is left in ``acc``; returns its width."""
    n_layers = layout.shape[0]
    n_in = layout[0, 2] if inject_at != 0 else layout[0, 2] - 1
    n_out = 0
    for layer in range(n_layers):
        wo, bo, k_all, n_out = layout[layer, 0], layout[layer, 1], layout[layer, 2], layout[layer, 3]
        if layer == inject_at:
            h[n_in] = extra
        for j in range(n_out):
            acc[j] = 0.0
        for k in range(k_all):
            hk = h[k]
            row = wo + k * n_out
            for j in range(n_out):
                acc[j] += hk * w[row + j]
        if layer == n_layers - 1:
            for j in range(n_out):
                acc[j] += b[bo + j]
        else:
            for j in range(n_out):
                h[j] = tanh_scalar(acc[j] + b[bo + j])
            n_in = n_out
    return n_out


@numba.njit(cache=True)
def _standardise_row(x, mean, std, lo, hi, margin, h):  # noqa: ANN001, ANN201 - numba
    """h = (x − mean)/std; returns whether every entry lies in [lo − margin, hi + margin]
    (False for NaN and ±inf), as :meth:`Standardizer.inside` decides it."""
    inside = True
    for j in range(x.shape[0]):
        xs = (x[j] - mean[j]) / std[j]
        h[j] = xs
        if not (xs >= lo[j] - margin and xs <= hi[j] + margin):
            inside = False
    return inside


@numba.njit(cache=True)
def mlp_step_row(x, n_meas, mean, std, lo, hi, margin, w, b, layout, inject_at, y_mean,
                 y_std, speed, min_speed, h, acc):  # noqa: ANN001, ANN201 - numba kernel
    """One streaming sample of the hybrid MLP observer, start to end in one compiled call.

    ``x`` (n_meas + 1,) holds the raw inputs [channels..., β_kin]; ``h``/``acc`` are scratch
    vectors. Standardisation, envelope test, forward pass (:func:`mlp_forward`'s network:
    tanh after every layer but the last, β_kin appended to the input of ``inject_at``) and
    target de-standardisation, as the batch path computes them (the element-wise steps to
    the bit; the matrix products may differ from NumPy's by rounding, ~1e-16).
    Returns (β̂ rad, valid).
    """
    inside = _standardise_row(x, mean, std, lo, hi, margin, h)
    _dense_chain(h, acc, w, b, layout, inject_at, h[n_meas])
    beta = acc[0] * y_std + y_mean
    return beta, inside and speed >= min_speed and math.isfinite(beta)


@numba.njit(cache=True)
def gru_step_row(x, mean, std, lo, hi, margin, gates_w, gates_b, gates_layout, w_hh, b_hh,
                 head_w, head_b, head_layout, state, y_mean, y_std, speed, min_speed, h,
                 acc):  # noqa: ANN001, ANN201 - numba kernel
    """One streaming sample of the hybrid GRU observer in one compiled call: standardise and
    test the envelope, zero non-finite inputs (``nan_to_num``), input gates
    gi = tanh(x_s P + p) W_i + b_i (``gates_*``: those two layers packed), one
    :func:`_gru_scan` step from ``state`` (updated in place), the head, de-standardise.
    Returns (β̂ rad, inside envelope and speed and finite β̂) — the warm-up is the caller's."""
    inside = _standardise_row(x, mean, std, lo, hi, margin, h)
    for j in range(x.shape[0]):
        if not math.isfinite(h[j]):
            h[j] = 0.0
    n3 = _dense_chain(h, acc, gates_w, gates_b, gates_layout, -1, 0.0)
    gi = np.empty((1, n3))
    for j in range(n3):
        gi[0, j] = acc[j]
    hs = _gru_scan(gi, state, w_hh, b_hh)
    nh = state.shape[0]
    for j in range(nh):
        state[j] = hs[0, j]
        h[j] = hs[0, j]
    _dense_chain(h, acc, head_w, head_b, head_layout, -1, 0.0)
    beta = acc[0] * y_std + y_mean
    return beta, inside and speed >= min_speed and math.isfinite(beta)


@numba.njit(cache=True)
def _gru_scan(gi, h0, w_hh, b_hh):  # noqa: ANN001, ANN202 - numba kernel
    """The GRU recurrence over precomputed input gates ``gi`` (n, 3H) from state ``h0`` (H,).

    Written out as loops (one compiled kernel for batch and streaming, so both give the same
    bits; ≈ 40× faster than a Python loop over NumPy cells). Returns the states (n, H).
    """
    n, h3 = gi.shape
    nh = h3 // 3
    hs = np.empty((n, nh))
    h = h0.copy()
    gh = np.empty(h3)
    for k in range(n):
        for j in range(h3):
            gh[j] = b_hh[j]
        for i in range(nh):
            hi = h[i]
            for j in range(h3):
                gh[j] += hi * w_hh[i, j]
        for j in range(nh):
            r = 0.5 * (1.0 + tanh_scalar(0.5 * (gi[k, j] + gh[j])))
            z = 0.5 * (1.0 + tanh_scalar(0.5 * (gi[k, nh + j] + gh[nh + j])))
            c = tanh_scalar(gi[k, 2 * nh + j] + r * gh[2 * nh + j])
            hs[k, j] = (1.0 - z) * c + z * h[j]
        for j in range(nh):
            h[j] = hs[k, j]
    return hs


@dataclass(frozen=True)
class GRUWeights:
    """Weights of :class:`~.networks.HybridGRU` as float64 arrays.

    PyTorch's GRU (gates r, z, n stacked in that order)::

        r = σ(W_ir x + b_ir + W_hr h + b_hr)
        z = σ(W_iz x + b_iz + W_hz h + b_hz)
        n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
        h' = (1 − z) ⊙ n + z ⊙ h
    """

    projection: Dense
    w_ih: FloatArray  # (in, 3H)
    b_ih: FloatArray
    w_hh: FloatArray  # (H, 3H)
    b_hh: FloatArray
    head: tuple[Dense, ...]  # tanh layers then the linear output

    @property
    def hidden(self) -> int:
        return int(self.w_hh.shape[0])

    @classmethod
    def from_state(cls, state: Mapping[str, NDArray[np.floating]], n_head: int) -> GRUWeights:
        f = np.float64
        proj = dense_layers(state, ["projection.0"])[0]
        head_names = [f"head.{2 * i}" for i in range(n_head)] + ["output"]
        return cls(
            projection=proj,
            w_ih=np.ascontiguousarray(np.asarray(state["gru.weight_ih_l0"], dtype=f).T),
            b_ih=np.asarray(state["gru.bias_ih_l0"], dtype=f).copy(),
            w_hh=np.ascontiguousarray(np.asarray(state["gru.weight_hh_l0"], dtype=f).T),
            b_hh=np.asarray(state["gru.bias_hh_l0"], dtype=f).copy(),
            head=tuple(dense_layers(state, head_names)),
        )

    def input_gates(self, x: FloatArray) -> FloatArray:
        """W_i· (tanh(x P + p)) + b_i· for all rows of ``x`` (n, in) -> (n, 3H)."""
        w, b = self.projection
        p = x @ w
        p += b
        return tanh_inplace(p) @ self.w_ih + self.b_ih

    def cell(self, gi: FloatArray, h: FloatArray) -> FloatArray:
        """One GRU step from precomputed input gates ``gi`` (3H,) and state ``h`` (H,)."""
        return _gru_scan(np.ascontiguousarray(gi, dtype=np.float64)[None, :],
                         np.asarray(h, dtype=np.float64), self.w_hh, self.b_hh)[0]

    def output(self, hs: FloatArray) -> FloatArray:
        """Regression head on hidden states ``hs`` (n, H) -> (n,)."""
        a = hs
        last = len(self.head) - 1
        for i, (w, b) in enumerate(self.head):
            a = a @ w
            a += b
            if i != last:
                tanh_inplace(a)
        return a[:, 0]

    def run(self, x: FloatArray, h0: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """The GRU over a whole sequence ``x`` (n, in): (β̂ (n,), final hidden state)."""
        gi = np.ascontiguousarray(self.input_gates(x))
        h = np.zeros(self.hidden) if h0 is None else np.asarray(h0, dtype=np.float64)
        hs = _gru_scan(gi, h, self.w_hh, self.b_hh)
        return self.output(hs), (hs[-1].copy() if hs.shape[0] else h)

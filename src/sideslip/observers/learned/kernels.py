"""Compiled float64 inference of the learned observers, shared by batch and streaming.

The networks run on :mod:`sideslip.kernels` (the one dense-chain forward pass, the one GRU
recurrence, the one tanh), packed from their :mod:`.spec` descriptions by :func:`pack`. The
single-sample kernels here wrap one network step in the observer's arithmetic —
standardisation, the envelope test, de-standardisation — so that :meth:`step` is one compiled
call; batch :meth:`estimate` computes the same with the same kernels (the element-wise steps
to the bit, the matrix products up to the rounding of the BLAS). Nothing here imports torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from ...kernels.dense import (
    ACT,
    PackedChain,
    accumulate_product,
    add_bias_activate,
    dense_chain_forward,
    product,
)
from ...kernels.gru import gru_scan
from .spec import CausalConv, DenseChain, GRUNet, TCNNet

FloatArray = NDArray[np.float64]


def pack(chain: DenseChain) -> PackedChain:
    """The float64 :class:`~sideslip.kernels.dense.PackedChain` of a :class:`~.spec.DenseChain`."""
    return PackedChain.of([(layer.weight, layer.bias, layer.tanh) for layer in chain.layers],
                          chain.inject_at)


@dataclass(frozen=True, eq=False)
class PackedGRU:
    """A :class:`~.spec.GRUNet` for the compiled kernels: input gates and head as packed
    chains, the recurrent ``w_hh`` (H, 3H) and ``b_hh`` (3H,)."""

    gates: PackedChain
    w_hh: FloatArray
    b_hh: FloatArray
    head: PackedChain

    @classmethod
    def of(cls, net: GRUNet) -> PackedGRU:
        return cls(pack(net.gates), net.w_hh, net.b_hh, pack(net.head))

    @property
    def hidden(self) -> int:
        return int(self.w_hh.shape[0])

    def run(self, x: FloatArray, h0: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """The GRU over a whole sequence ``x`` (n, in): (β̂ (n,), final hidden state)."""
        gi = self.gates.forward(x)
        h = np.zeros(self.hidden) if h0 is None else np.asarray(h0, dtype=np.float64)
        hs = gru_scan(gi, h, self.w_hh, self.b_hh)
        return self.head.forward(hs)[:, 0], (hs[-1].copy() if hs.shape[0] else h)


@numba.njit(cache=True)
def _standardise_row(x, mean, std, lo, hi, margin):  # noqa: ANN001, ANN202 - numba
    """((x − mean)/std as a (1, n) row, whether every entry lies in [lo − margin,
    hi + margin]) — False for NaN and ±inf — as :meth:`Standardizer.inside` decides it."""
    inside = True
    h = np.empty((1, x.shape[0]))
    for j in range(x.shape[0]):
        xs = (x[j] - mean[j]) / std[j]
        h[0, j] = xs
        if not (xs >= lo[j] - margin and xs <= hi[j] + margin):
            inside = False
    return h, inside


@numba.njit(cache=True)
def mlp_step_row(x, mean, std, lo, hi, margin, theta, layout, inject, y_mean, y_std,
                 speed, min_speed):  # noqa: ANN001, ANN201 - numba kernel
    """One streaming sample of the hybrid MLP observer, start to end in one compiled call.

    ``x`` (n + 1,) holds the raw inputs [channels..., β_kin]: standardisation, envelope
    test, the network (:func:`~sideslip.kernels.dense.dense_chain_forward` on one row,
    β_kin joining layer ``inject``) and target de-standardisation. Returns (β̂ rad, valid).
    """
    h, inside = _standardise_row(x, mean, std, lo, hi, margin)
    n = x.shape[0] - 1
    out, _ = dense_chain_forward(theta, layout, inject, h[:, :n], h[:, n])
    beta = out[0, 0] * y_std + y_mean
    return beta, inside and speed >= min_speed and math.isfinite(beta)


@numba.njit(cache=True)
def gru_step_row(x, mean, std, lo, hi, margin, gates_theta, gates_layout, w_hh, b_hh,
                 head_theta, head_layout, state, y_mean, y_std, speed,
                 min_speed):  # noqa: ANN001, ANN201 - numba kernel
    """One streaming sample of the hybrid GRU observer in one compiled call: standardise and
    test the envelope, zero non-finite inputs (``nan_to_num``), the input gates (a dense
    chain), one :func:`~sideslip.kernels.gru.gru_scan` step from ``state`` (updated in
    place), the head, de-standardise. Returns (β̂ rad, inside envelope and speed and finite
    β̂) — the warm-up is the caller's."""
    h, inside = _standardise_row(x, mean, std, lo, hi, margin)
    for j in range(x.shape[0]):
        if not math.isfinite(h[0, j]):
            h[0, j] = 0.0
    none = np.empty(1)
    gi, _ = dense_chain_forward(gates_theta, gates_layout, -1, h, none)
    hs = gru_scan(gi, state, w_hh, b_hh)
    state[:] = hs[0]
    out, _ = dense_chain_forward(head_theta, head_layout, -1, hs, none)
    beta = out[0, 0] * y_std + y_mean
    return beta, inside and speed >= min_speed and math.isfinite(beta)


# ------------------------------------------------------------------ the TCN
@dataclass(frozen=True, eq=False)
class PackedTCN:
    """A :class:`~.spec.TCNNet` for the compiled kernels: every conv layer a one-layer dense
    chain on its lag-stacked input (the rows of one :class:`PackedChain`, run one at a time),
    the head a chain. The geometry is the net's :class:`~.spec.TCNShape`, read here only:
    ``geometry`` its conv layers; for the compiled step, per layer its residual flag, the
    offset of its input history in a stream's state (:meth:`new_state`, a ring of
    history + 1 inputs) and, in ``lags`` from ``lag_off[i]`` on, the lags of its stacked input
    (:attr:`~.spec.CausalConv.lags`)."""

    geometry: tuple[CausalConv, ...]
    convs: PackedChain
    lags: NDArray[np.int64]
    lag_off: NDArray[np.int64]
    residual: NDArray[np.int64]
    hist_off: NDArray[np.int64]
    head: PackedChain

    @classmethod
    def of(cls, net: TCNNet) -> PackedTCN:
        geometry = net.shape.convs
        # each layer a chain of its own (the stacked inputs do not chain): one row each
        convs = PackedChain.of([(c.weight, c.bias, c.tanh) for c in (x.dense for x in net.layers)])
        sizes = [(c.history + 1) * c.n_in for c in geometry]
        offsets = np.cumsum([0] + [len(c.lags) for c in geometry])
        return cls(geometry, convs,
                   np.array([lag for c in geometry for lag in c.lags], dtype=np.int64),
                   offsets.astype(np.int64),
                   np.array([int(c.residual) for c in geometry], dtype=np.int64),
                   np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64), pack(net.head))

    def new_state(self) -> FloatArray:
        """A stream's state at the start of a drive: zero input histories, step 0 (last)."""
        return np.zeros(int(self.hist_off[-1]) + 1)

    def run(self, x: FloatArray) -> FloatArray:
        """The TCN over a whole sequence ``x`` (n, n_in) from zero history: (n, 2). Each conv
        layer is its dense layer on the lag-stacked input, computed without stacking: the
        product is the sum over the lags of the input shifted by the lag times that lag's rows
        of W (the streaming :func:`tcn_step` takes the same product in one row, so the two
        agree to the rounding of the sums), then bias and activation
        (:func:`~sideslip.kernels.dense.add_bias_activate`)."""
        a = np.ascontiguousarray(x, dtype=np.float64)
        n = a.shape[0]
        for (w, b), conv, i in zip(self.convs.weights(), self.geometry,
                                   range(self.convs.n_layers), strict=True):
            c = conv.n_in
            y = product(a, w[:c])
            for j, s in enumerate(conv.lags[1:], start=1):
                if s < n:
                    accumulate_product(a[:n - s], w[j * c:(j + 1) * c], y[s:])
            add_bias_activate(y, b, int(self.convs.layout[i, ACT]))
            a = a + y if conv.residual else y
        return self.head.forward(a)


@numba.njit(cache=True)
def tcn_step(z, state, conv_theta, conv_layout, lags, lag_off, residual, hist_off,
             head_theta, head_layout):  # noqa: ANN001, ANN201 - numba kernel
    """One streaming step of a :class:`PackedTCN` on the standardised input row ``z``:
    each layer's input goes into its ring of the last history + 1 inputs in ``state``
    (updated in place; its last entry counts the steps), the lag-stacked row (block j: the
    input ``lags[lag_off[i] + j]`` steps back) through the layer's dense chain row
    (:func:`~sideslip.kernels.dense.dense_chain_forward`, as :meth:`PackedTCN.run` uses it),
    then the head. Returns the (2,) outputs."""
    t = int(state[-1])
    a = np.empty((1, z.shape[0]))
    a[0, :] = z
    none = np.empty(1)
    for i in range(conv_layout.shape[0]):
        c = a.shape[1]
        k = lag_off[i + 1] - lag_off[i]
        length = lags[lag_off[i + 1] - 1] + 1
        off = hist_off[i]
        slot = t % length
        for j in range(c):
            state[off + slot * c + j] = a[0, j]
        stacked = np.zeros((1, k * c))
        for tap in range(k):
            back = lags[lag_off[i] + tap]
            if back <= t:
                src = off + ((t - back) % length) * c
                for j in range(c):
                    stacked[0, tap * c + j] = state[src + j]
        y, _ = dense_chain_forward(conv_theta, conv_layout[i:i + 1], -1, stacked, none)
        if residual[i]:
            for j in range(y.shape[1]):
                y[0, j] += a[0, j]
        a = y
    state[-1] = t + 1
    out, _ = dense_chain_forward(head_theta, head_layout, -1, a, none)
    return out[0]


@numba.njit(cache=True)
def tcn_step_row(x, mean, std, lo, hi, margin, signs, source, symmetric, state, state_m,
                 conv_theta, conv_layout, lags, lag_off, residual, hist_off, head_theta,
                 head_layout):  # noqa: ANN001, ANN201 - numba kernel
    """One streaming sample of the hybrid TCN's network in one compiled call: standardise the
    raw feature row ``x`` and test the envelope (:func:`_standardise_row`), zero non-finite
    entries, one :func:`tcn_step` on z and (``symmetric``) one on its mirror image
    S·z = signs · z[source] with its own state. Returns (outputs on z (2,), on S·z (2,),
    inside the envelope)."""
    h, inside = _standardise_row(x, mean, std, lo, hi, margin)
    z = h[0]
    for j in range(z.shape[0]):
        if not math.isfinite(z[j]):
            z[j] = 0.0
    out = tcn_step(z, state, conv_theta, conv_layout, lags, lag_off, residual, hist_off,
                   head_theta, head_layout)
    out_m = np.zeros_like(out)  # unused without the symmetry
    if symmetric:
        zm = np.empty(z.shape[0])
        for j in range(z.shape[0]):
            zm[j] = signs[j] * z[source[j]]
        out_m = tcn_step(zm, state_m, conv_theta, conv_layout, lags, lag_off, residual,
                         hist_off, head_theta, head_layout)
    return out, out_m, inside

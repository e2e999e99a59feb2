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

from ...kernels.dense import PackedChain, dense_chain_forward
from ...kernels.gru import gru_scan
from .spec import DenseChain, GRUNet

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

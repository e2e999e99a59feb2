"""One compiled optimiser step of a GRU network on a batch of chunks: no autograd, no Python
between the time steps.

The network is the hybrid GRU's (:class:`GRUParams`): an input chain of dense layers that
ends in the input gates ``g = x W_i + b_i`` (:mod:`sideslip.kernels.dense`), the recurrence of
:func:`sideslip.kernels.gru.gru_cell` (float32 here, the very function the float64 inference
scan runs), and a dense regression head on every hidden state. :func:`gru_batch_step` runs,
for a batch of B chunks of T steps from a zero state, the forward pass, the masked mean
squared error ``L = Σ m (ŷ − y)² / max(Σ m, 1)``, back-propagation through time within the
chunk, the gradient-norm clip of ``torch.nn.utils.clip_grad_norm_`` and Adam with coupled L2
(:func:`~.mlp_epoch.adam_update`, as ``torch.optim.Adam``) on one flat float32 parameter
vector. What autograd computes through ``torch.nn.GRU`` it computes, to float32 rounding
(tested against it: the gradients, and a few steps of training).

Back-propagation through the cell, per step k (⊙ element-wise; gh = h W_h + b_h)::

    dn = dh ⊙ (1 − z);  dz = dh ⊙ (h_prev − n);  dh_prev = dh ⊙ z
    du_n = dn ⊙ (1 − n²);  du_r = du_n ⊙ gh_n ⊙ r(1 − r);  du_z = dz ⊙ z(1 − z)
    dg = [du_r, du_z, du_n];  dgh = [du_r, du_z, du_n ⊙ r]
    dW_h += h_prevᵀ dgh;  db_h += Σ_rows dgh;  dh_prev += dgh W_hᵀ

and the input chain's backward from dg, the head's from dŷ = 2 m (ŷ − y)/max(Σ m, 1)
(:func:`~.mlp_epoch.dense_chain_backward`).

On a CPU this is several times faster than eager autograd through ``torch.nn.GRU`` at the
hybrid GRU's size (hidden 64, chunks of 100, batch 16), whose time goes into per-operation
overhead: ``benchmarks/bench_training.py --gru`` times both.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numba
import numpy as np
from numpy.typing import NDArray

from ..kernels.dense import B_OFF, N_IN, N_OUT, W_OFF, PackedChain, dense_chain_forward
from ..kernels.gru import gru_cell
from .config import TrainConfig
from .loop import ADAM_BETAS, ADAM_EPS, F32, DenseChainParams
from .mlp_epoch import adam_update, dense_chain_backward

#: ``torch.nn.utils.clip_grad_norm_``'s guard against a zero norm.
_CLIP_EPS = 1e-6


class GRUParams(Protocol):
    """What :class:`CompiledGRU` trains: the input chain ``gates`` (its last layer linear, the
    input gates in the order r, z, n), the recurrent ``w_hh`` (H, 3H), ``b_hh`` (3H,), and the
    ``head`` on each hidden state (its last layer linear, one output), e.g. the hybrid GRU's
    :class:`~sideslip.observers.learned.spec.GRUNet`."""

    @property
    def gates(self) -> DenseChainParams: ...

    @property
    def w_hh(self) -> NDArray[Any]: ...

    @property
    def b_hh(self) -> NDArray[Any]: ...

    @property
    def head(self) -> DenseChainParams: ...


#: Trained weights: (gates [(W, b), ...], w_hh, b_hh, head [(W, b), ...]), float32.
GRUWeights = tuple[list[tuple[NDArray[np.float32], NDArray[np.float32]]], NDArray[np.float32],
                   NDArray[np.float32], list[tuple[NDArray[np.float32], NDArray[np.float32]]]]


@numba.njit(cache=True, error_model="numpy")
def gru_forward(theta, g_layout, h_off, head_layout, x):  # noqa: ANN001, ANN201 - numba kernel
    """The network on a batch ``x`` (T, B, F), time-major, from zero states: (ŷ (T·B, 1), the
    head's layer inputs, the gate chain's layer inputs, the states (T + 1, B, H) from the zero
    one, r, z, n (T, B, H) and the recurrent products gh (T, B, 3H), for the backward pass)."""
    nt, nb, nf = x.shape
    rows = nt * nb
    none = np.zeros(rows, dtype=np.float32)
    gi, g_ins = dense_chain_forward(theta, g_layout, -1, x.reshape((rows, nf)), none)
    h3 = gi.shape[1]
    nh = h3 // 3
    w_hh = theta[h_off:h_off + nh * h3].reshape((nh, h3))
    b_hh = theta[h_off + nh * h3:h_off + nh * h3 + h3]
    gi3 = gi.reshape((nt, nb, h3))
    hs = np.zeros((nt + 1, nb, nh), dtype=np.float32)
    rs = np.empty((nt, nb, nh), dtype=np.float32)
    zs = np.empty((nt, nb, nh), dtype=np.float32)
    ns = np.empty((nt, nb, nh), dtype=np.float32)
    ghs = np.empty((nt, nb, h3), dtype=np.float32)
    half, one = np.float32(0.5), np.float32(1.0)
    for k in range(nt):
        gh = ghs[k]
        np.dot(hs[k], w_hh, gh)
        for b in range(nb):
            for j in range(h3):
                gh[b, j] += b_hh[j]
        gru_cell(gi3[k], gh, hs[k], hs[k + 1], half, one, rs[k], zs[k], ns[k])
    out, head_ins = dense_chain_forward(theta, head_layout, -1,
                                        hs[1:].reshape((rows, nh)), none)
    return out, head_ins, g_ins, hs, rs, zs, ns, ghs


@numba.njit(cache=True, error_model="numpy")
def gru_gradient(theta, grad, g_layout, h_off, head_layout, x, y, m):  # noqa: ANN001, ANN201, PLR0913
    """The masked MSE of a batch (x (T, B, F), y, m (T, B), time-major) and its gradient into
    ``grad`` (module docstring); returns (loss, Σ m)."""
    nt, nb, _ = x.shape
    out, head_ins, g_ins, hs, rs, zs, ns, ghs = gru_forward(theta, g_layout, h_off, head_layout,
                                                            x)
    rows = nt * nb
    w = np.float32(0.0)
    for k in range(nt):
        for b in range(nb):
            w += m[k, b]
    denom = max(w, np.float32(1.0))
    d = np.empty((rows, 1), dtype=np.float32)
    sq = np.float32(0.0)
    two = np.float32(2.0)
    for k in range(nt):
        for b in range(nb):
            e = out[k * nb + b, 0] - y[k, b]
            sq += m[k, b] * e * e
            d[k * nb + b, 0] = two * m[k, b] * e / denom
    dh_seq = dense_chain_backward(theta, grad, head_layout, -1, head_ins, d, True)
    h3 = ghs.shape[2]
    nh = h3 // 3
    w_hh = theta[h_off:h_off + nh * h3].reshape((nh, h3))
    g_whh = grad[h_off:h_off + nh * h3].reshape((nh, h3))
    g_bhh = grad[h_off + nh * h3:h_off + nh * h3 + h3]
    one = np.float32(1.0)
    dg = np.empty((nt, nb, h3), dtype=np.float32)  # the gate chain's output rows
    dgh = np.empty((nt, nb, h3), dtype=np.float32)
    dh = np.zeros((nb, nh), dtype=np.float32)  # dL/dh_k from the later steps, then in all
    back = np.empty((nb, nh), dtype=np.float32)
    for k in range(nt - 1, -1, -1):
        for b in range(nb):
            for j in range(nh):
                dhk = dh_seq[k * nb + b, j] + dh[b, j]
                r, z, n = rs[k, b, j], zs[k, b, j], ns[k, b, j]
                du_n = dhk * (one - z) * (one - n * n)
                du_r = du_n * ghs[k, b, 2 * nh + j] * r * (one - r)
                du_z = dhk * (hs[k, b, j] - n) * z * (one - z)
                dh[b, j] = dhk * z
                dg[k, b, j] = du_r
                dg[k, b, nh + j] = du_z
                dg[k, b, 2 * nh + j] = du_n
                dgh[k, b, j] = du_r
                dgh[k, b, nh + j] = du_z
                dgh[k, b, 2 * nh + j] = du_n * r
        np.dot(dgh[k], w_hh.T, back)
        for b in range(nb):
            for j in range(nh):
                dh[b, j] += back[b, j]
    # dW_h = Σ_k h_{k−1}ᵀ dgh_k in one product over all steps, db_h its column sums
    dgh_rows = dgh.reshape((rows, h3))
    np.dot(hs[:nt].reshape((rows, nh)).T, dgh_rows, g_whh)
    g_bhh[:] = 0.0
    for i in range(rows):
        for j in range(h3):
            g_bhh[j] += dgh_rows[i, j]
    dense_chain_backward(theta, grad, g_layout, -1, g_ins, dg.reshape((rows, h3)), False)
    return sq / denom, w


@numba.njit(cache=True, error_model="numpy")
def gru_batch_step(theta, grad, m1, m2, t, lr, b1, b2, eps, wd, clip,  # noqa: ANN001, ANN201, PLR0913
                   g_layout, h_off, head_layout, x, y, m):
    """One optimiser step on a batch (module docstring): the gradient, its norm clipped to
    ``clip`` (≤ 0: not clipped), Adam step ``t + 1``; returns (loss, Σ m, t + 1)."""
    loss, w = gru_gradient(theta, grad, g_layout, h_off, head_layout, x, y, m)
    if clip > 0.0:
        sq = np.float32(0.0)
        for k in range(grad.size):
            sq += grad[k] * grad[k]
        coef = np.float32(clip) / (np.sqrt(sq) + np.float32(_CLIP_EPS))
        if coef < 1.0:
            for k in range(grad.size):
                grad[k] *= coef
    t = adam_update(theta, grad, m1, m2, t, lr, b1, b2, eps, wd)
    return loss, w, t


class CompiledGRU:
    """Trains a :class:`GRUParams` network with :func:`gru_batch_step` (a ``compiled`` step
    of :func:`~.sequences.train_sequence`): ``step`` per batch, ``write`` hands the current
    weights to ``on_write`` (e.g. into the torch module being trained, for its validation)."""

    def __init__(self, net: GRUParams, config: TrainConfig,
                 on_write: Callable[[GRUWeights], None]) -> None:
        gates = [(layer.weight, layer.bias, layer.tanh) for layer in net.gates.layers]
        head = [(layer.weight, layer.bias, layer.tanh) for layer in net.head.layers]
        if gates[-1][2] or head[-1][2] or np.shape(head[-1][0])[1] != 1:
            raise ValueError("CompiledGRU: the gate chain and the head end in a linear layer, "
                             "the head in one output")
        g = PackedChain.of(gates, dtype=F32)
        hd = PackedChain.of(head, dtype=F32)
        w_hh = np.asarray(net.w_hh, dtype=F32)
        self._h_off = g.theta.size
        h_size = w_hh.size + w_hh.shape[1]
        self._g_layout = g.layout
        self._head_layout = hd.layout.copy()
        self._head_layout[:, [W_OFF, B_OFF]] += self._h_off + h_size  # into the one vector
        self.theta = np.concatenate([g.theta, w_hh.reshape(-1),
                                     np.asarray(net.b_hh, dtype=F32).reshape(-1), hd.theta])
        self._grad = np.zeros_like(self.theta)
        self._m1, self._m2 = np.zeros_like(self.theta), np.zeros_like(self.theta)
        self._t = 0
        self._config = config
        self._shape = (w_hh.shape, [np.shape(w) for w, _, _ in head])
        self._on_write = on_write

    def step(self, x: NDArray[np.float32], y: NDArray[np.float32],
             m: NDArray[np.float32]) -> float:
        """One optimiser step on a batch of chunks (x (B, T, F), y, m (B, T)); the loss."""
        c = self._config
        loss, _, self._t = gru_batch_step(
            self.theta, self._grad, self._m1, self._m2, self._t, c.lr, *ADAM_BETAS, ADAM_EPS,
            c.weight_decay, -1.0 if c.grad_clip is None else float(c.grad_clip),
            self._g_layout, self._h_off, self._head_layout,
            *(np.ascontiguousarray(np.swapaxes(a, 0, 1), F32) for a in (x, y, m)))
        return float(loss)

    def weights(self) -> GRUWeights:
        """The current weights (copies), in :class:`GRUParams`' layout."""
        return (_layers(self.theta, self._g_layout), self._w_hh().copy(),
                self.theta[self._h_off + self._w_hh().size:][:self._w_hh().shape[1]].copy(),
                _layers(self.theta, self._head_layout))

    def write(self) -> None:
        self._on_write(self.weights())

    def _w_hh(self) -> NDArray[np.float32]:
        (nh, h3), _ = self._shape
        return self.theta[self._h_off:self._h_off + nh * h3].reshape(nh, h3)


def _layers(theta: NDArray[np.float32], layout: NDArray[np.int64]
            ) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
    out = []
    for row in layout:
        ni, no, wo, bo = int(row[N_IN]), int(row[N_OUT]), int(row[W_OFF]), int(row[B_OFF])
        out.append((theta[wo:wo + ni * no].reshape(ni, no).copy(), theta[bo:bo + no].copy()))
    return out

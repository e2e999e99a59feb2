"""One training epoch of a dense chain, compiled with numba: no Python between the batches.

The forward pass is :func:`sideslip.kernels.dense.dense_chain_forward` (float32, keeping the
input of every layer); this module adds what only training needs: the backward pass of the
mean squared error and Adam on the flat parameter vector ``theta`` of a
:class:`~sideslip.kernels.dense.PackedChain`. It computes what autograd and
``torch.optim.Adam(weight_decay=λ)`` compute (tested against them step by step), with the
float32 rational tanh of :mod:`sideslip.kernels.activations`.

Backward, batch of B rows, loss L = Σ (ŷ − y)² / B::

    δ_out = 2 (ŷ − y) / B;   ∂L/∂W_i = a_iᵀ δ_i;   ∂L/∂b_i = Σ_rows δ_i
    δ_{i−1} = (δ_i W_iᵀ) ⊙ (1 − a_i²) where layer i − 1 ends in tanh (a_i its output),
              without the column of the extra input where it joins layer i

Adam with coupled L2 (as ``torch.optim.Adam``), step t::

    g ← g + λθ;  m ← β1 m + (1−β1) g;  v ← β2 v + (1−β2) g²
    θ ← θ − lr/(1−β1^t) · m / (√v / √(1−β2^t) + ε)
"""

from __future__ import annotations

import numba
import numpy as np

from ..kernels.dense import ACT, B_OFF, N_IN, N_OUT, W_OFF, dense_chain_forward


@numba.njit(cache=True, error_model="numpy")
def train_epoch(theta, grad, m1, m2, t, lr, b1, b2, eps, wd,  # noqa: ANN001, ANN201, PLR0913
                layout, inject, x, e, y, bs):
    """One pass over (x (n, n_in), e (n,), y (n,)) in batches of ``bs``, updating ``theta``
    and the Adam moments ``m1``, ``m2`` in place; returns (Σ batch MSE · B, steps t)."""
    n = x.shape[0]
    total = 0.0
    for s in range(0, n, bs):
        end = min(n, s + bs)
        nb = end - s
        a, ins = dense_chain_forward(theta, layout, inject, x[s:end], e[s:end])
        # ---------------------------------------------------------- loss, backward
        d = np.empty((nb, 1), dtype=np.float32)
        sq = 0.0
        for r in range(nb):
            diff = a[r, 0] - y[s + r]
            sq += float(diff) * float(diff)
            d[r, 0] = diff * np.float32(2.0 / nb)
        total += sq
        dense_chain_backward(theta, grad, layout, inject, ins, d, False)
        t = adam_update(theta, grad, m1, m2, t, lr, b1, b2, eps, wd)
    return total, t


@numba.njit(cache=True, error_model="numpy")
def dense_chain_backward(theta, grad, layout, inject, ins, d, need_input):  # noqa: ANN001, ANN201, PLR0913
    """The backward pass of a dense chain (module docstring) from ``d``, the gradient of the
    loss w.r.t. its last layer's output (a linear layer), ``ins`` the layer inputs its forward
    pass kept: each layer's weight and bias gradients into ``grad`` (at the chain's offsets);
    returns the gradient w.r.t. the chain's input where ``need_input`` (else ``d`` of the
    first layer)."""
    n_layers = layout.shape[0]
    nb = d.shape[0]
    for i in range(n_layers - 1, -1, -1):
        ni, no = layout[i, N_IN], layout[i, N_OUT]
        wo, bo = layout[i, W_OFF], layout[i, B_OFF]
        a_in = ins[i]
        gw = grad[wo:wo + ni * no].reshape((ni, no))
        np.dot(a_in.T, d, gw)
        gb = grad[bo:bo + no]
        for c in range(no):
            acc = np.float32(0.0)
            for r in range(nb):
                acc += d[r, c]
            gb[c] = acc
        w = theta[wo:wo + ni * no].reshape((ni, no))
        if i == 0:
            if need_input:
                return np.dot(d, w.T)
            break
        keep = ni - 1 if i == inject else ni  # the extra column gets no gradient
        da = np.dot(d, w[:keep].T)
        if layout[i - 1, ACT]:
            for r in range(nb):
                for c in range(keep):
                    h = a_in[r, c]
                    da[r, c] = da[r, c] * (np.float32(1.0) - h * h)
        d = da
    return d


@numba.njit(cache=True, error_model="numpy")
def adam_update(theta, grad, m1, m2, t, lr, b1, b2, eps, wd):  # noqa: ANN001, ANN201, PLR0913
    """Adam step ``t + 1`` with coupled L2 (module docstring) on the flat float32 ``theta``,
    moments ``m1``, ``m2`` in place; returns ``t + 1``."""
    t += 1
    bc1 = 1.0 - b1 ** t
    bc2 = 1.0 - b2 ** t
    step = np.float32(lr / bc1)
    inv = np.float32(1.0 / np.sqrt(bc2))
    fb1, fb2 = np.float32(b1), np.float32(b2)
    fwd, feps = np.float32(wd), np.float32(eps)
    for k in range(theta.size):
        g = grad[k] + fwd * theta[k]
        m1[k] = fb1 * m1[k] + (np.float32(1.0) - fb1) * g
        m2[k] = fb2 * m2[k] + (np.float32(1.0) - fb2) * g * g
        theta[k] -= step * m1[k] / (np.sqrt(m2[k]) * inv + feps)
    return t


@numba.njit(cache=True, error_model="numpy")
def chain_sse(theta, layout, inject, x, e, y, block):  # noqa: ANN001, ANN201 - numba kernel
    """Σ (ŷ − y)² over all rows (float64 sum of float32 errors), in blocks of ``block``."""
    n = x.shape[0]
    tot = 0.0
    for s in range(0, n, block):
        end = min(n, s + block)
        out, _ = dense_chain_forward(theta, layout, inject, x[s:end], e[s:end])
        for r in range(end - s):
            d = float(out[r, 0] - y[s + r])
            tot += d * d
    return tot

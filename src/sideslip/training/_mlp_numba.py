"""One training epoch of the hybrid MLP compiled with numba: no Python between the batches.

Same mathematics as :class:`sideslip.training.loop.FusedMLP` + :class:`~.loop.FlatAdam`
(tested against autograd + ``torch.optim.Adam``): float32, matrix products through BLAS
(``np.dot``), and tanh as the rational approximation that Eigen/XLA use for float32
(odd 13th-order numerator over even 6th-order denominator on [−7.905, 7.905]; max absolute
error 2.6e-7 against float64 tanh, i.e. float32 rounding level), which vectorises where the
libm call does not. Parameters live in one flat vector; layer ``i`` has its weight matrix
(n_in, n_out) at ``w_off[i]`` and its bias at ``b_off[i]``.
"""

from __future__ import annotations

import numba
import numpy as np

_C = np.float32(7.90531110763549805)


@numba.njit(cache=True, error_model="numpy", fastmath=False)
def tanh_inplace(z):  # noqa: ANN001, ANN201 - numba kernel
    f = z.ravel()
    for k in range(f.size):
        x = f[k]
        x = min(max(x, -_C), _C)
        x2 = x * x
        p = x2 * np.float32(-2.76076847742355e-16) + np.float32(2.00018790482477e-13)
        p = x2 * p + np.float32(-8.60467152213735e-11)
        p = x2 * p + np.float32(5.12229709037114e-08)
        p = x2 * p + np.float32(1.48572235717979e-05)
        p = x2 * p + np.float32(6.37261928875436e-04)
        p = x2 * p + np.float32(4.89352455891786e-03)
        p = x * p
        q = x2 * np.float32(1.19825839466702e-06) + np.float32(1.18534705686654e-04)
        q = x2 * q + np.float32(2.26843463243900e-03)
        q = x2 * q + np.float32(4.89352518554385e-03)
        f[k] = p / q


@numba.njit(cache=True, error_model="numpy")
def train_epoch(theta, grad, m1, m2, t, lr, b1, b2, eps, wd,  # noqa: ANN001, ANN201, PLR0913
                n_in, n_out, w_off, b_off, inject, x, e, y, bs):
    """One pass over (x, e, y) in batches of ``bs``; returns (sum of batch-MSE·B, steps t)."""
    n_layers = n_in.size
    n = x.shape[0]
    total = 0.0
    for s in range(0, n, bs):
        end = min(n, s + bs)
        nb = end - s
        # ---------------------------------------------------------- forward
        ins = []
        a = x[s:end]
        for i in range(n_layers):
            ni, no = n_in[i], n_out[i]
            w = theta[w_off[i]:w_off[i] + ni * no].reshape((ni, no))
            b = theta[b_off[i]:b_off[i] + no]
            if i == inject:
                cat = np.empty((nb, ni), dtype=np.float32)
                cat[:, :ni - 1] = a
                cat[:, ni - 1] = e[s:end, 0]
                a_in = cat
            else:
                a_in = np.ascontiguousarray(a)
            ins.append(a_in)
            z = np.dot(a_in, w)
            for r in range(nb):
                for c in range(no):
                    z[r, c] += b[c]
            if i != n_layers - 1:
                tanh_inplace(z)
            a = z
        # ---------------------------------------------------------- loss, backward
        d = np.empty((nb, 1), dtype=np.float32)
        sq = 0.0
        for r in range(nb):
            diff = a[r, 0] - y[s + r, 0]
            sq += float(diff) * float(diff)
            d[r, 0] = diff * np.float32(2.0 / nb)
        total += sq
        for i in range(n_layers - 1, -1, -1):
            ni, no = n_in[i], n_out[i]
            a_in = ins[i]
            gw = grad[w_off[i]:w_off[i] + ni * no].reshape((ni, no))
            np.dot(a_in.T, d, gw)
            gb = grad[b_off[i]:b_off[i] + no]
            for c in range(no):
                acc = np.float32(0.0)
                for r in range(nb):
                    acc += d[r, c]
                gb[c] = acc
            if i == 0:
                break
            w = theta[w_off[i]:w_off[i] + ni * no].reshape((ni, no))
            keep = ni - 1 if i == inject else ni  # the β_kin column gets no gradient
            da = np.dot(d, w[:keep].T)
            for r in range(nb):
                for c in range(keep):
                    h = a_in[r, c]
                    da[r, c] = da[r, c] * (np.float32(1.0) - h * h)
            d = da
        # ---------------------------------------------------------- Adam (coupled L2)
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
    return total, t

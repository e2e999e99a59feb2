"""The GRU recurrence (PyTorch's gate order r, z, n), compiled, float64.

Over precomputed input gates ``g = x W_i + b_i`` (a dense layer, :mod:`.dense`), with the
recurrent product ``h W_h + b_h`` as every dense layer takes it (:func:`~.dense.product`)::

    r  = σ(g_r + h W_hr + b_hr),  z = σ(g_z + h W_hz + b_hz),  σ(u) = (1 + tanh(u/2))/2
    n  = tanh(g_n + r ⊙ (h W_hn + b_hn)),  h' = (1 − z) ⊙ n + z ⊙ h

One kernel for a whole sequence and for one streaming step (a sequence of length one), so
both give the same bits; ``torch.nn.GRU`` is the reference it is tested against. Its cell,
:func:`gru_cell`, is also the float32 forward pass of training
(:mod:`sideslip.training.gru_step`).
"""

from __future__ import annotations

import numba
import numpy as np

from .activations import tanh
from .dense import product


@numba.njit(cache=True, error_model="numpy")
def gru_cell(gi, gh, h, h_out, half, one, r_out, z_out, n_out):  # noqa: ANN001, ANN201, PLR0913
    """One step of the recurrence (module docstring) for a block of rows: input gates ``gi``
    (B, 3H), recurrent products ``gh`` (B, 3H, with b_h), states ``h`` (B, H) -> ``h_out``;
    ``half``, ``one``: 0.5 and 1 in the arithmetic's precision (float32 in training, float64
    in inference). Where ``r_out`` is an array, r, z and n are kept there, in ``z_out`` and
    ``n_out`` (for a backward pass; None: not kept, compiled away)."""
    nh = h.shape[1]
    for b in range(h.shape[0]):
        for j in range(nh):
            r = half * (one + tanh(half * (gi[b, j] + gh[b, j])))
            z = half * (one + tanh(half * (gi[b, nh + j] + gh[b, nh + j])))
            c = tanh(gi[b, 2 * nh + j] + r * gh[b, 2 * nh + j])
            h_out[b, j] = (one - z) * c + z * h[b, j]
            if r_out is not None:
                r_out[b, j] = r
                z_out[b, j] = z
                n_out[b, j] = c


@numba.njit(cache=True, error_model="numpy")
def gru_scan(gi, h0, w_hh, b_hh):  # noqa: ANN001, ANN201 - numba kernel
    """The states (n, H) of the recurrence over input gates ``gi`` (n, 3H) from ``h0`` (H,);
    ``w_hh`` (H, 3H), ``b_hh`` (3H,)."""
    n, h3 = gi.shape
    nh = h3 // 3
    hs = np.empty((n, nh))
    h = np.ascontiguousarray(h0).copy()
    for k in range(n):
        gh = product(h, w_hh)
        for j in range(h3):
            gh[j] += b_hh[j]
        gru_cell(gi[k:k + 1], gh.reshape((1, h3)), h.reshape((1, nh)), hs[k:k + 1], 0.5, 1.0,
                 None, None, None)
        for j in range(nh):
            h[j] = hs[k, j]
    return hs

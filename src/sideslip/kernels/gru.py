"""The GRU recurrence (PyTorch's gate order r, z, n), compiled, float64.

Over precomputed input gates ``g = x W_i + b_i`` (a dense layer, :mod:`.dense`), with the
recurrent product ``h W_h + b_h`` as every dense layer takes it (:func:`~.dense.product`)::

    r  = σ(g_r + h W_hr + b_hr),  z = σ(g_z + h W_hz + b_hz),  σ(u) = (1 + tanh(u/2))/2
    n  = tanh(g_n + r ⊙ (h W_hn + b_hn)),  h' = (1 − z) ⊙ n + z ⊙ h

One kernel for a whole sequence and for one streaming step (a sequence of length one), so
both give the same bits; ``torch.nn.GRU`` is the reference it is tested against.
"""

from __future__ import annotations

import numba
import numpy as np

from .activations import tanh
from .dense import product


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
        for j in range(nh):
            r = 0.5 * (1.0 + tanh(0.5 * (gi[k, j] + gh[j])))
            z = 0.5 * (1.0 + tanh(0.5 * (gi[k, nh + j] + gh[nh + j])))
            c = tanh(gi[k, 2 * nh + j] + r * gh[2 * nh + j])
            hs[k, j] = (1.0 - z) * c + z * h[j]
        for j in range(nh):
            h[j] = hs[k, j]
    return hs

"""The extended Kalman filter's algebra as ONNX operators, independent of any model: the graph
twin of :mod:`sideslip.observers.filters.kalman` (same textbook forms, batched over N
streams; the model supplies F, Q, H, h(x) and R)::

    predict:  P ← F·P·Fᵀ + Q
    update:   S = H·P·Hᵀ + R,  K = P·Hᵀ·S⁻¹ (S⁻¹ of the 2×2 in closed form),  x ← x + K·ν,
              P ← (I − K·H)·P·(I − K·H)ᵀ + K·R·Kᵀ          (Joseph form)

Matrix products sum in onnxruntime's order, so float64 agrees with the compiled steps to
rounding, not bit for bit.
"""

from __future__ import annotations

import numpy as np

from .graph import GraphBuilder

_PERM = [0, 2, 1]


def predict_covariance(g: GraphBuilder, F: str, P: str, Q: str) -> str:
    """``F·P·Fᵀ + Q`` for F, P (N, n, n) and Q broadcastable to them."""
    return g.op("Add", g.op("MatMul", g.op("MatMul", F, P), g.op("Transpose", F, perm=_PERM)),
                Q)


def update(g: GraphBuilder, x: str, P: str, H: str, r_diag: tuple[float, float], nu: str,
           n: int, prefix: str) -> tuple[str, str]:
    """Kalman update of ``x`` (N, n) and ``P`` (N, n, n) with ``H`` (N, 2, n), ``R =
    diag(r_diag)`` and the innovation ``ν`` (N, 2); returns (x, P). ``prefix`` names the
    constants."""
    c = g.const
    pht = g.op("MatMul", P, g.op("Transpose", H, perm=_PERM))
    s_mat = g.op("Add", g.op("MatMul", H, pht), c(f"{prefix}.R", np.diag(r_diag)))
    s00, _, s10, s11 = g.op_n("Split", g.reshape(s_mat, [-1, 4]),
                              c(f"{prefix}.split4", [1, 1, 1, 1], np.int64), n_out=4, axis=1)
    det = g.op("Sub", g.op("Mul", s00, s11), g.op("Mul", s10, s10))
    neg = g.op("Neg", s10)
    s_inv = g.reshape(g.op("Div", g.op("Concat", s11, neg, neg, s00, axis=1), det),
                      [-1, 2, 2])
    gain = g.op("MatMul", pht, s_inv)
    x_new = g.op("Add", x, g.reshape(g.op("MatMul", gain, g.reshape(nu, [-1, 2, 1])),
                                     [-1, n]))
    eye = np.eye(n)
    a_mat = g.op("Sub", c(f"{prefix}.I", eye), g.op("MatMul", gain, H))
    k_r = g.op("Mul", gain, c(f"{prefix}.R_diag", [list(r_diag)]))
    cov_new = g.op("Add", g.op("MatMul", g.op("MatMul", a_mat, P),
                               g.op("Transpose", a_mat, perm=_PERM)),
                   g.op("MatMul", k_r, g.op("Transpose", gain, perm=_PERM)))
    return x_new, cov_new


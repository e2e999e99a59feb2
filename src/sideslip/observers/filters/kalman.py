"""The extended Kalman filter's algebra, independent of any model (compiled, no allocation).

A model supplies the transition Jacobian ``F`` with its process noise ``Q``, and the
measurement Jacobian ``H`` with the predicted measurement and its noise ``R`` (the DBM's are
in :mod:`.models`); these two steps do the rest, as filterpy's ``ExtendedKalmanFilter`` or
Stone Soup's predictor and updater do with the models injected into them. Textbook forms
(e.g. Y. Bar-Shalom, X. R. Li, T. Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 2001, Sec. 5.2 and 10.3):

    predict:  P ← F·P·Fᵀ + Q                (the model propagates x itself)
    update:   S = H·P·Hᵀ + R,  K = P·Hᵀ·S⁻¹,  ν = z − h(x),  x ← x + K·ν,
              P ← (I − K·H)·P·(I − K·H)ᵀ + K·R·Kᵀ          (Joseph form: stays symmetric
              positive semi-definite for any K)

Every array is passed in by the caller (scratch included), so a loop over samples allocates
nothing. The update is written for a two-dimensional measurement (closed-form inverse of
the symmetric 2×2 ``S``) with independent measurement noises, ``R`` diagonal; the state
dimension is free. The functions are inlined into the loop that calls them (``inline=
"always"``), where the dimensions are constants and the small loops unroll. Division
follows IEEE 754 (``error_model="numpy"``: no exception on a zero divisor; the caller checks
the result).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _mul_into(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """``out ← A·B`` for n×n arrays (sums in index order)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            s = 0.0
            for m in range(n):
                s += A[i, m] * B[m, j]
            out[i, j] = s


@njit(cache=True, inline="always")
def _row_dot(G: np.ndarray, i: int, M: np.ndarray, j: int) -> float:
    """Entry (i, j) of ``G·Mᵀ``: the dot product of row i of G and row j of M."""
    s = 0.0
    for m in range(G.shape[1]):
        s += G[i, m] * M[j, m]
    return s


@njit(cache=True, inline="always", error_model="numpy")
def predict_covariance(P: np.ndarray, F: np.ndarray, Q: np.ndarray, G: np.ndarray) -> None:
    """``P ← F·P·Fᵀ + Q`` in place; ``G`` is an n×n scratch array."""
    _mul_into(F, P, G)
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            P[i, j] = _row_dot(G, i, F, j) + Q[i, j]


@njit(cache=True, inline="always", error_model="numpy")
def update(x: np.ndarray, P: np.ndarray, H: np.ndarray, r0: float, r1: float, nu0: float,
           nu1: float, K: np.ndarray, A: np.ndarray, G: np.ndarray) -> tuple[float, float]:
    """Kalman update of ``x`` and ``P`` in place with the innovation ``ν = z − h(x) =
    (nu0, nu1)``.

    ``H`` (2, n); ``r0``, ``r1`` the measurement noise variances (``R = diag(r0, r1)``);
    scratch ``K`` (n, 2), ``A`` and ``G`` (n, n). ``S`` is
    symmetric: its lower triangle is computed and used for both halves. Returns the
    normalised innovation squared ``νᵀ·S⁻¹·ν`` and ``ln det S`` (NaN where det S ≤ 0).
    """
    n = x.shape[0]
    # K ← P·Hᵀ
    for i in range(n):
        for m in range(2):
            s = 0.0
            for j in range(n):
                s += P[i, j] * H[m, j]
            K[i, m] = s
    # S = H·P·Hᵀ + R (lower triangle) and its inverse
    s00 = 0.0
    s10 = 0.0
    s11 = 0.0
    for j in range(n):
        s00 += H[0, j] * K[j, 0]
        s10 += H[1, j] * K[j, 0]
        s11 += H[1, j] * K[j, 1]
    s00 += r0
    s11 += r1
    det = s00 * s11 - s10 * s10
    i00 = s11 / det
    i01 = -s10 / det
    i11 = s00 / det
    nis = nu0 * (i00 * nu0 + i01 * nu1) + nu1 * (i01 * nu0 + i11 * nu1)
    logdet = math.log(det) if det > 0.0 else math.nan
    # K ← P·Hᵀ·S⁻¹; x ← x + K·ν
    for i in range(n):
        a0 = K[i, 0]
        a1 = K[i, 1]
        K[i, 0] = a0 * i00 + a1 * i01
        K[i, 1] = a0 * i01 + a1 * i11
    for i in range(n):
        x[i] += K[i, 0] * nu0 + K[i, 1] * nu1
    # Joseph form with A = I − K·H
    for i in range(n):
        for j in range(n):
            A[i, j] = -(K[i, 0] * H[0, j] + K[i, 1] * H[1, j])
        A[i, i] += 1.0
    _mul_into(A, P, G)
    for i in range(n):
        for j in range(i, n):
            s = _row_dot(G, i, A, j)
            s += K[i, 0] * r0 * K[j, 0]
            s += K[i, 1] * r1 * K[j, 1]
            P[i, j] = s
            P[j, i] = s
    return nis, logdet

"""The numba kernel of the DBM EKF: one loop over samples, scalar algebra, no allocation inside.

The physics is not written here: the compiled scalar functions of :mod:`.models` are called
from the loop, so the kernel, the tests and the filterpy reference all evaluate the same
equations. Batch ``estimate()`` calls :func:`ekf_run` once over a whole
recording; streaming ``step()`` calls :func:`ekf_step`, which runs :func:`ekf_run` on one
sample with the carried state vector (one numba call with scalar inputs: no NumPy work in
Python per step), so both paths execute the same code and give identical numbers.

Layouts (indices are module constants so that Python and the kernel agree):

* ``prm`` — float64 parameter vector, indices ``P_*`` below.
* ``state`` — float64 filter state carried between calls, indices ``S_*``: the scaled state
  ``x = [β, r, Cf/Cf_nom, Cr/Cr_nom]`` (the stiffnesses are scaled by the preset values so that
  P is well conditioned: its entries would otherwise span 1e-6 rad² to 1e8 N²/rad²), the 4×4
  covariance P (row-major), the mode, the previous input and time, and an "initialised" flag.
* ``out`` — float64 ``(N_OUT, n)`` per-sample outputs, rows ``O_*``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..kinematic import kinematic_sideslip_scalar
from .models import dbm_measurement_and_jacobian, dbm_rates_and_jacobian

# ---------------------------------------------------------------- parameter vector
(P_MASS, P_IZ, P_LF, P_LR, P_CF_NOM, P_CR_NOM, P_PEAK_F, P_PEAK_R, P_SHAPE, P_TIRE,
 P_Q_BETA, P_Q_R, P_Q_C, P_TIED, P_R_AY, P_R_R, P_V_ENTER, P_V_EXIT, P_SIGMA_KIN,
 P_C_MIN, P_C_MAX, P_C0_F, P_C0_R, P_P0_BETA, P_P0_R, P_P0_C, P_DT_MAX, P_SUBSTEPS,
 P_INPUT_HOLD) = range(29)
N_PRM = 29

# ---------------------------------------------------------------- carried state
S_X = 0          # 4 entries
S_P = 4          # 16 entries, row-major
S_MODE = 20
S_DELTA = 21
S_V = 22
S_T = 23
S_INIT = 24
N_STATE = 25

# ---------------------------------------------------------------- outputs
(O_BETA, O_SIGMA, O_R, O_CF, O_CR, O_INNOV_AY, O_INNOV_R, O_NIS, O_LOGDET_S, O_MODE) = range(10)
N_OUT = 10

#: Modes (row ``O_MODE``): EKF on the dynamic model; kinematic (low speed or reverse);
#: (re)initialised at this sample (first sample, time gap, or numerical reset).
MODE_KINEMATIC = 0.0
MODE_DYNAMIC = 1.0
MODE_INIT = 2.0


def new_state() -> np.ndarray:
    """A fresh carried state (not initialised: the first sample initialises it)."""
    return np.zeros(N_STATE, dtype=np.float64)


@njit(cache=True)
def _init_covariance(P: np.ndarray, prm: np.ndarray, keep_stiffness: bool) -> None:
    """P0 = diag(σβ0², σr0², ·) with the stiffness block σc0²·I (axle) or σc0²·11ᵀ (tied)."""
    for i in range(4):
        for j in range(4):
            if i < 2 or j < 2 or not keep_stiffness:
                P[i, j] = 0.0
    P[0, 0] = prm[P_P0_BETA]
    P[1, 1] = prm[P_P0_R]
    if not keep_stiffness:
        P[2, 2] = prm[P_P0_C]
        P[3, 3] = prm[P_P0_C]
        if prm[P_TIED] != 0.0:
            P[2, 3] = prm[P_P0_C]
            P[3, 2] = prm[P_P0_C]


@njit(cache=True)
def _restart(x: np.ndarray, P: np.ndarray, prm: np.ndarray, beta_kin: float, r_meas: float,
             keep_stiffness: bool) -> None:
    """(Re)start from the kinematic state: β = β_kin, r measured; stiffnesses from the prior
    unless ``keep_stiffness`` (a restart after a time gap keeps what was learned)."""
    if not keep_stiffness:
        x[2] = prm[P_C0_F]
        x[3] = prm[P_C0_R]
    _init_covariance(P, prm, keep_stiffness)
    x[0] = beta_kin
    x[1] = r_meas


@njit(cache=True)
def ekf_run(t_s: np.ndarray, delta_rad: np.ndarray, speed_mps: np.ndarray, ay_mps2: np.ndarray,
            yaw_rate_radps: np.ndarray, beta_kin_rad: np.ndarray, meas_ok: np.ndarray,
            prm: np.ndarray, state: np.ndarray, out: np.ndarray) -> None:
    """Run the filter over ``n`` samples, updating ``state`` in place and writing ``out``.

    Per sample k (inputs ``u_k = (δ_k, v_k)``, measurements ``z_k = (ay_k, r_k)``):

    1. mode with hysteresis: dynamic → kinematic when ``v_k < v_enter``; kinematic → dynamic
       when ``v_k > v_exit`` (``v_enter ≤ v_exit``). Reverse driving (v < 0) is kinematic.
    2. kinematic: ``β = β_kin(δ_k)`` (paper eq. 1, passed in precomputed by the one
       implementation), ``r = r_k``; their covariance is reset to ``diag(σ_kin², R_r)`` and
       decoupled from the stiffnesses, which are held.
    3. dynamic: predict over ``Δt = t_k − t_{k−1}`` with the interval's input (``u_{k−1}``,
       or ``(u_{k−1} + u_k)/2`` for the mean hold; the speed is floored at ``v_enter``) by
       explicit Euler in ``n_sub`` sub-steps, ``F = Π(I + Δt/n_sub·J_i)``,
       ``Q = Δt·diag(qβ, qr, qc, qc)`` (a rank-one stiffness block ``qc·11ᵀ`` when tied);
       then update with ``z_k`` at ``u_k`` (Joseph form). Stiffness states are clipped to
       ``[c_min, c_max]`` × nominal.
    4. where ``meas_ok[k]`` is 0 (the input monitor finds the IMU stuck or spiking) the
       sample is treated like the kinematic mode of step 2:
       β = β_kin with its larger σ, stiffnesses held, no update from the suspect
       measurements. (Running the bicycle model open-loop instead can diverge when a fault
       has already pulled the stiffness states towards oversteer.) The hysteresis state is
       not changed, so the filter resumes in its previous mode when the fault clears.
    """
    n = t_s.shape[0]
    x = np.empty(4)
    P = np.empty((4, 4))
    G = np.empty((4, 4))
    A = np.empty((4, 4))
    Fr = np.empty((2, 4))   # the two non-trivial rows of F
    h = np.empty(4)
    K = np.empty((4, 2))
    for i in range(4):
        x[i] = state[S_X + i]
        for j in range(4):
            P[i, j] = state[S_P + 4 * i + j]
    mode = state[S_MODE]
    d_prev = state[S_DELTA]
    v_prev = state[S_V]
    t_prev = state[S_T]
    init = state[S_INIT] != 0.0

    m = prm[P_MASS]
    iz = prm[P_IZ]
    lf = prm[P_LF]
    lr = prm[P_LR]
    cfn = prm[P_CF_NOM]
    crn = prm[P_CR_NOM]
    pkf = prm[P_PEAK_F]
    pkr = prm[P_PEAK_R]
    shp = prm[P_SHAPE]
    tire = int(prm[P_TIRE])
    tied = prm[P_TIED] != 0.0
    r_ay = prm[P_R_AY]
    r_r = prm[P_R_R]
    v_enter = prm[P_V_ENTER]
    v_exit = prm[P_V_EXIT]
    var_kin = prm[P_SIGMA_KIN] * prm[P_SIGMA_KIN]
    n_sub = int(prm[P_SUBSTEPS])
    hold_mean = prm[P_INPUT_HOLD] != 0.0
    nan = math.nan

    for k in range(n):
        tk = t_s[k]
        dk = delta_rad[k]
        vk = speed_mps[k]
        dt = tk - t_prev
        innov_ay = nan
        innov_r = nan
        nis = nan
        logdet = nan
        if (not init) or not (dt > 0.0 and dt <= prm[P_DT_MAX]):
            # start (or restart after a time gap): kinematic β, measured r; stiffnesses are
            # kept across a gap (they are properties of the car, not of the manoeuvre)
            _restart(x, P, prm, beta_kin_rad[k], yaw_rate_radps[k], init)
            init = True
            out_mode = MODE_INIT
            mode = MODE_DYNAMIC if vk > v_exit else MODE_KINEMATIC
        else:
            if mode == MODE_DYNAMIC and not (vk >= v_enter):
                mode = MODE_KINEMATIC
            elif mode == MODE_KINEMATIC and vk > v_exit:
                mode = MODE_DYNAMIC
            gated = meas_ok[k] == 0.0
            out_mode = MODE_KINEMATIC if gated else mode
            if mode == MODE_KINEMATIC or gated:
                x[0] = beta_kin_rad[k]
                x[1] = yaw_rate_radps[k]
                for j in range(4):
                    P[0, j] = 0.0
                    P[j, 0] = 0.0
                    P[1, j] = 0.0
                    P[j, 1] = 0.0
                P[0, 0] = var_kin
                P[1, 1] = r_r
            else:
                # ---------------- predict with u_{k-1}; 1/v guarded by v_enter
                # n_sub explicit Euler sub-steps of h = Δt/n_sub; F = Π (I + h·J_i), whose
                # rows 2 and 3 stay unit rows (the stiffnesses are random walks)
                if hold_mean:
                    du = 0.5 * (d_prev + dk)
                    vp = 0.5 * (v_prev + vk)
                else:
                    du = d_prev
                    vp = v_prev
                if vp < v_enter:
                    vp = v_enter
                hs = dt / n_sub
                cf = x[2] * cfn
                cr = x[3] * crn
                for i in range(2):
                    for j in range(4):
                        Fr[i, j] = 1.0 if i == j else 0.0
                for _ in range(n_sub):
                    (db, dr, j00, j01, j02, j03, j10, j11, j12, j13) = dbm_rates_and_jacobian(
                        x[0], x[1], cf, cr, du, vp, m, iz, lf, lr, pkf, pkr, shp, tire)
                    x[0] += hs * db
                    x[1] += hs * dr
                    # (I + h·J)·F for the two non-trivial rows, J scaled to the state c = C/C_nom
                    a00 = 1.0 + hs * j00
                    a01 = hs * j01
                    a02 = hs * j02 * cfn
                    a03 = hs * j03 * crn
                    a10 = hs * j10
                    a11 = 1.0 + hs * j11
                    a12 = hs * j12 * cfn
                    a13 = hs * j13 * crn
                    for j in range(4):
                        f0 = Fr[0, j]
                        f1 = Fr[1, j]
                        Fr[0, j] = a00 * f0 + a01 * f1
                        Fr[1, j] = a10 * f0 + a11 * f1
                    Fr[0, 2] += a02
                    Fr[0, 3] += a03
                    Fr[1, 2] += a12
                    Fr[1, 3] += a13
                # G = F·P (rows 2, 3 of F are unit rows)
                for i in range(2):
                    for j in range(4):
                        G[i, j] = (Fr[i, 0] * P[0, j] + Fr[i, 1] * P[1, j]
                                   + Fr[i, 2] * P[2, j] + Fr[i, 3] * P[3, j])
                for j in range(4):
                    G[2, j] = P[2, j]
                    G[3, j] = P[3, j]
                # P = G·Fᵀ + Q
                for i in range(4):
                    for j in range(2):
                        P[i, j] = (G[i, 0] * Fr[j, 0] + G[i, 1] * Fr[j, 1]
                                   + G[i, 2] * Fr[j, 2] + G[i, 3] * Fr[j, 3])
                    P[i, 2] = G[i, 2]
                    P[i, 3] = G[i, 3]
                P[0, 0] += dt * prm[P_Q_BETA]
                P[1, 1] += dt * prm[P_Q_R]
                qc = dt * prm[P_Q_C]
                P[2, 2] += qc
                P[3, 3] += qc
                if tied:
                    P[2, 3] += qc
                    P[3, 2] += qc
                # ---------------- update with z_k at u_k
                cf = x[2] * cfn
                cr = x[3] * crn
                ay_hat, h0, h1, h2, h3 = dbm_measurement_and_jacobian(
                    x[0], x[1], cf, cr, dk, vk, m, lf, lr, pkf, pkr, shp, tire)
                h[0] = h0
                h[1] = h1
                h[2] = h2 * cfn
                h[3] = h3 * crn
                # P·Hᵀ: column 0 = P·h, column 1 = P[:, 1]
                for i in range(4):
                    K[i, 0] = P[i, 0] * h[0] + P[i, 1] * h[1] + P[i, 2] * h[2] + P[i, 3] * h[3]
                    K[i, 1] = P[i, 1]
                s00 = h[0] * K[0, 0] + h[1] * K[1, 0] + h[2] * K[2, 0] + h[3] * K[3, 0] + r_ay
                s01 = K[1, 0]
                s11 = P[1, 1] + r_r
                det = s00 * s11 - s01 * s01
                i00 = s11 / det
                i01 = -s01 / det
                i11 = s00 / det
                innov_ay = ay_mps2[k] - ay_hat
                innov_r = yaw_rate_radps[k] - x[1]
                nis = (innov_ay * (i00 * innov_ay + i01 * innov_r)
                       + innov_r * (i01 * innov_ay + i11 * innov_r))
                logdet = math.log(det) if det > 0.0 else nan
                for i in range(4):
                    a0 = K[i, 0]
                    a1 = K[i, 1]
                    K[i, 0] = a0 * i00 + a1 * i01
                    K[i, 1] = a0 * i01 + a1 * i11
                for i in range(4):
                    x[i] += K[i, 0] * innov_ay + K[i, 1] * innov_r
                # Joseph form P = A·P·Aᵀ + K·R·Kᵀ with A = I − K·H
                for i in range(4):
                    for j in range(4):
                        A[i, j] = -K[i, 0] * h[j]
                    A[i, 1] -= K[i, 1]
                    A[i, i] += 1.0
                for i in range(4):
                    for j in range(4):
                        G[i, j] = (A[i, 0] * P[0, j] + A[i, 1] * P[1, j]
                                   + A[i, 2] * P[2, j] + A[i, 3] * P[3, j])
                for i in range(4):
                    for j in range(i, 4):
                        pij = (G[i, 0] * A[j, 0] + G[i, 1] * A[j, 1] + G[i, 2] * A[j, 2]
                               + G[i, 3] * A[j, 3]
                               + K[i, 0] * r_ay * K[j, 0] + K[i, 1] * r_r * K[j, 1])
                        P[i, j] = pij
                        P[j, i] = pij
                for i in range(2, 4):
                    if x[i] < prm[P_C_MIN]:
                        x[i] = prm[P_C_MIN]
                    elif x[i] > prm[P_C_MAX]:
                        x[i] = prm[P_C_MAX]
                ok = P[0, 0] > 0.0 and P[1, 1] > 0.0 and P[2, 2] >= 0.0 and P[3, 3] >= 0.0
                for i in range(4):
                    ok = ok and math.isfinite(x[i])
                if not ok:
                    # numerical breakdown (should not happen): restart from the kinematic state
                    _restart(x, P, prm, beta_kin_rad[k], yaw_rate_radps[k], False)
                    out_mode = MODE_INIT
        out[O_BETA, k] = x[0]
        out[O_SIGMA, k] = math.sqrt(P[0, 0]) if P[0, 0] > 0.0 else 0.0
        out[O_R, k] = x[1]
        out[O_CF, k] = x[2] * cfn
        out[O_CR, k] = x[3] * crn
        out[O_INNOV_AY, k] = innov_ay
        out[O_INNOV_R, k] = innov_r
        out[O_NIS, k] = nis
        out[O_LOGDET_S, k] = logdet
        out[O_MODE, k] = out_mode
        t_prev = tk
        d_prev = dk
        v_prev = vk

    for i in range(4):
        state[S_X + i] = x[i]
        for j in range(4):
            state[S_P + 4 * i + j] = P[i, j]
    state[S_MODE] = mode
    state[S_DELTA] = d_prev
    state[S_V] = v_prev
    state[S_T] = t_prev
    state[S_INIT] = 1.0 if init else 0.0


@njit(cache=True)
def ekf_step(t_s: float, delta_rad: float, speed_mps: float, ay_mps2: float,
             yaw_rate_radps: float, meas_ok: float, prm: np.ndarray, state: np.ndarray,
             inp: np.ndarray, out: np.ndarray) -> tuple[float, float, float]:
    """One streaming sample: :func:`ekf_run` over it, β_kin computed here by the same compiled
    function as the batch path's. ``inp`` (7, 1) and ``out`` (N_OUT, 1) are scratch buffers.
    Returns (β̂, σ_β, mode)."""
    inp[0, 0] = t_s
    inp[1, 0] = delta_rad
    inp[2, 0] = speed_mps
    inp[3, 0] = ay_mps2
    inp[4, 0] = yaw_rate_radps
    inp[5, 0] = kinematic_sideslip_scalar(delta_rad, prm[P_LF], prm[P_LR])
    inp[6, 0] = meas_ok
    ekf_run(inp[0], inp[1], inp[2], inp[3], inp[4], inp[5], inp[6], prm, state, out)
    return out[O_BETA, 0], out[O_SIGMA, 0], out[O_MODE, 0]

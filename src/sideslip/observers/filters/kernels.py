"""The compiled loop of ``ekf-dbm``: the EKF steps of :mod:`.kalman` over the DBM of
:mod:`.models`, with the low-speed switch, the fault gate and the kinematic restart.

Batch ``estimate()`` calls :func:`ekf_run` once over a whole recording; streaming ``step()``
calls :func:`ekf_step`, which runs :func:`ekf_run` on one sample with the carried state (one
compiled call with scalar inputs: no NumPy work in Python per step), so both paths execute
the same code and give identical numbers.

Python holds the filter's description as named tuples (:class:`EKFSetup`: the model
:class:`~.models.DBMParams`, its :class:`~.models.DBMPrior` and this loop's
:class:`LoopConfig`); :func:`pack` turns it into the one float64 vector that crosses into
compiled code, where :func:`unpack` gives the named tuples back. The per-sample outputs come
back as the rows of a float64 array, read by name through :class:`FilterOutputs`.

Arithmetic follows IEEE 754 (``error_model="numpy"``): a zero divisor gives inf or NaN instead
of an exception, and the health check after an update turns that into a restart.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..kinematic import kinematic_sideslip_scalar
from .kalman import predict_covariance, update
from .layout import (
    I_AY,
    I_BETA_KIN,
    I_DELTA,
    I_MEAS_OK,
    I_SPEED,
    I_T,
    I_YAW_RATE,
    N_OUT,
    N_STATE,
    N_X,
    N_Z,
    O_BETA,
    O_INNOV_AY,
    O_INNOV_YAW_RATE,
    O_LOG_DET_S,
    O_MODE,
    O_NIS,
    O_SIGMA,
    O_SIGMA_FILTER,
    O_STIFF_FRONT,
    O_STIFF_REAR,
    O_YAW_RATE,
    S_DELTA,
    S_INIT,
    S_MODE,
    S_P,
    S_SPEED,
    S_T,
    S_X,
    X_BETA,
    X_STIFF_FRONT,
    X_STIFF_REAR,
    X_YAW_RATE,
    FilterOutputs,
    LogInputs,
)
from .models import (
    DBMParams,
    DBMPrior,
    dbm_constrain,
    dbm_healthy,
    dbm_hold_kinematic,
    dbm_measure,
    dbm_measurement_noise,
    dbm_model_variance,
    dbm_process_noise,
    dbm_start,
    dbm_transition,
)

#: Modes (:attr:`FilterOutputs.mode`): EKF on the dynamic model; kinematic (low speed,
#: reverse or gated); (re)initialised at this sample (first sample, time gap, or numerical
#: reset).
MODE_KINEMATIC = 0.0
MODE_DYNAMIC = 1.0
MODE_INIT = 2.0


class LoopConfig(NamedTuple):
    """Settings of the loop around the model (SI)."""

    #: Dynamic → kinematic below this speed, m/s.
    v_enter_mps: float
    #: Kinematic → dynamic above this speed, m/s (≥ ``v_enter_mps``: a hysteresis).
    v_exit_mps: float
    #: σ of β in the kinematic mode, rad.
    sigma_kinematic_rad: float
    #: A longer time step restarts the filter (a gap in the log), s.
    dt_max_s: float
    #: Interval input ``(u_{k−1} + u_k)/2`` (True) or ``u_{k−1}`` (False).
    input_mean_hold: bool


class EKFSetup(NamedTuple):
    """Everything the compiled loop needs: the model, its prior and the loop settings."""

    model: DBMParams
    prior: DBMPrior
    loop: LoopConfig


_N_MODEL = len(DBMParams._fields)
_N_PRIOR = len(DBMPrior._fields)
#: Length of the packed parameter vector.
N_PRM = _N_MODEL + _N_PRIOR + len(LoopConfig._fields)


def pack(setup: EKFSetup) -> NDArray[np.float64]:
    """The parameter vector of the compiled loop (fields in declaration order)."""
    return np.array([*setup.model, *setup.prior, *setup.loop], dtype=np.float64)


@njit(cache=True, error_model="numpy")
def unpack(v: np.ndarray) -> tuple[DBMParams, DBMPrior, LoopConfig]:
    """The inverse of :func:`pack`, in compiled code."""
    m = DBMParams(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], int(v[9]), int(v[10]),
                  v[11], v[12], v[13], v[14] != 0.0, v[15], v[16], v[17], v[18])
    o = _N_MODEL
    prior = DBMPrior(v[o], v[o + 1], v[o + 2], v[o + 3], v[o + 4])
    o += _N_PRIOR
    loop = LoopConfig(v[o], v[o + 1], v[o + 2], v[o + 3], v[o + 4] != 0.0)
    return m, prior, loop


def new_state() -> NDArray[np.float64]:
    """A fresh carried state (not initialised: the first sample initialises it)."""
    return np.zeros(N_STATE, dtype=np.float64)


def run(inputs: LogInputs, prm: NDArray[np.float64]) -> FilterOutputs:
    """:func:`ekf_run` over ``inputs`` from a fresh state with the packed parameters ``prm``."""
    out = np.empty((N_OUT, inputs.t_s.shape[0]))
    ekf_run(*inputs, prm, new_state(), out)
    return FilterOutputs(*out)


@njit(cache=True, error_model="numpy")
def ekf_run(t_s: np.ndarray, delta_rad: np.ndarray, speed_mps: np.ndarray, ay_mps2: np.ndarray,
            yaw_rate_radps: np.ndarray, beta_kin_rad: np.ndarray, meas_ok: np.ndarray,
            prm: np.ndarray, state: np.ndarray, out: np.ndarray) -> None:
    """Run the filter over ``n`` samples, updating ``state`` in place and writing ``out``
    (``N_OUT × n``, rows as :class:`FilterOutputs`).

    Per sample k (inputs ``u_k = (δ_k, v_k)``, measurements ``z_k = (ay_k, r_k)``):

    1. mode with hysteresis: dynamic → kinematic when ``v_k < v_enter``; kinematic → dynamic
       when ``v_k > v_exit``. Reverse driving (v < 0) is kinematic.
    2. kinematic: ``β = β_kin(δ_k)`` (paper eq. 1, passed in precomputed by the one
       implementation), ``r = r_k``, stiffnesses held (:func:`~.models.dbm_hold_kinematic`).
    3. dynamic: predict over ``Δt = t_k − t_{k−1}`` with the interval's input (``u_{k−1}``,
       or ``(u_{k−1} + u_k)/2`` for the mean hold; the speed is floored at ``v_enter``), then
       update with ``z_k`` at ``u_k``; stiffness states clipped to their bounds.
    4. where ``meas_ok[k]`` is 0 (the input monitor finds the IMU stuck or spiking) the
       sample is treated like the kinematic mode of step 2: no update from the suspect
       measurements. (Running the bicycle model open-loop instead can diverge when a fault
       has already pulled the stiffness states towards oversteer.) The hysteresis state is
       not changed, so the filter resumes in its previous mode when the fault clears.
    5. the first sample, a time step outside ``(0, dt_max]`` or a numerical breakdown
       (re)starts from the kinematic state (:func:`~.models.dbm_start`; a time gap keeps the
       stiffnesses).
    """
    p, prior, cfg = unpack(prm)
    n = t_s.shape[0]
    x = np.empty(N_X)
    P = np.empty((N_X, N_X))
    F = np.empty((N_X, N_X))
    Q = np.empty((N_X, N_X))
    G = np.empty((N_X, N_X))
    A = np.empty((N_X, N_X))
    H = np.empty((N_Z, N_X))
    K = np.empty((N_X, N_Z))
    r_ay, r_r = dbm_measurement_noise(p)
    for i in range(N_X):
        x[i] = state[S_X + i]
        for j in range(N_X):
            P[i, j] = state[S_P + N_X * i + j]
    mode = state[S_MODE]
    d_prev = state[S_DELTA]
    v_prev = state[S_SPEED]
    t_prev = state[S_T]
    init = state[S_INIT] != 0.0
    v_enter = cfg.v_enter_mps
    var_kin = cfg.sigma_kinematic_rad * cfg.sigma_kinematic_rad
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
        if (not init) or not (dt > 0.0 and dt <= cfg.dt_max_s):
            dbm_start(x, P, beta_kin_rad[k], yaw_rate_radps[k], p, prior, init)
            init = True
            out_mode = MODE_INIT
            mode = MODE_DYNAMIC if vk > cfg.v_exit_mps else MODE_KINEMATIC
        else:
            if mode == MODE_DYNAMIC and not (vk >= v_enter):
                mode = MODE_KINEMATIC
            elif mode == MODE_KINEMATIC and vk > cfg.v_exit_mps:
                mode = MODE_DYNAMIC
            gated = meas_ok[k] == 0.0
            out_mode = MODE_KINEMATIC if gated else mode
            if mode == MODE_KINEMATIC or gated:
                dbm_hold_kinematic(x, P, beta_kin_rad[k], yaw_rate_radps[k], var_kin, p)
            else:
                if cfg.input_mean_hold:
                    du = 0.5 * (d_prev + dk)
                    vp = 0.5 * (v_prev + vk)
                else:
                    du = d_prev
                    vp = v_prev
                if vp < v_enter:  # the model's 1/v guarded
                    vp = v_enter
                dbm_transition(x, F, G, du, vp, dt, p)
                dbm_process_noise(Q, dt, p)
                predict_covariance(P, F, Q, G)
                ay_hat, r_hat = dbm_measure(x, H, dk, vk, p)
                innov_ay = ay_mps2[k] - ay_hat
                innov_r = yaw_rate_radps[k] - r_hat
                nis, logdet = update(x, P, H, r_ay, r_r, innov_ay, innov_r, K, A, G)
                dbm_constrain(x, p)
                if not dbm_healthy(x, P):
                    # numerical breakdown (should not happen): restart from the kinematic state
                    dbm_start(x, P, beta_kin_rad[k], yaw_rate_radps[k], p, prior, False)
                    out_mode = MODE_INIT
        out[O_BETA, k] = x[X_BETA]
        var_b = P[X_BETA, X_BETA] if P[X_BETA, X_BETA] > 0.0 else 0.0
        out[O_SIGMA_FILTER, k] = math.sqrt(var_b)
        if out_mode == MODE_DYNAMIC:
            var_b += dbm_model_variance(x[X_BETA], yaw_rate_radps[k], ay_mps2[k], vk, p, prior)
        out[O_SIGMA, k] = math.sqrt(var_b)
        out[O_YAW_RATE, k] = x[X_YAW_RATE]
        out[O_STIFF_FRONT, k] = x[X_STIFF_FRONT] * p.stiffness_front_nom_npr
        out[O_STIFF_REAR, k] = x[X_STIFF_REAR] * p.stiffness_rear_nom_npr
        out[O_INNOV_AY, k] = innov_ay
        out[O_INNOV_YAW_RATE, k] = innov_r
        out[O_NIS, k] = nis
        out[O_LOG_DET_S, k] = logdet
        out[O_MODE, k] = out_mode
        t_prev = tk
        d_prev = dk
        v_prev = vk

    for i in range(N_X):
        state[S_X + i] = x[i]
        for j in range(N_X):
            state[S_P + N_X * i + j] = P[i, j]
    state[S_MODE] = mode
    state[S_DELTA] = d_prev
    state[S_SPEED] = v_prev
    state[S_T] = t_prev
    state[S_INIT] = 1.0 if init else 0.0


@njit(cache=True, error_model="numpy")
def ekf_step(t_s: float, delta_rad: float, speed_mps: float, ay_mps2: float,
             yaw_rate_radps: float, meas_ok: float, prm: np.ndarray, state: np.ndarray,
             inp: np.ndarray, out: np.ndarray) -> tuple[float, float, float]:
    """One streaming sample: :func:`ekf_run` over it, β_kin computed here by the same compiled
    function as the batch path's. ``inp`` (N_IN, 1) and ``out`` (N_OUT, 1) are scratch buffers.
    Returns (β̂, σ_β, mode)."""
    inp[I_T, 0] = t_s
    inp[I_DELTA, 0] = delta_rad
    inp[I_SPEED, 0] = speed_mps
    inp[I_AY, 0] = ay_mps2
    inp[I_YAW_RATE, 0] = yaw_rate_radps
    model = unpack(prm)[0]
    inp[I_BETA_KIN, 0] = kinematic_sideslip_scalar(delta_rad, model.lf_m, model.lr_m)
    inp[I_MEAS_OK, 0] = meas_ok
    ekf_run(inp[I_T], inp[I_DELTA], inp[I_SPEED], inp[I_AY], inp[I_YAW_RATE], inp[I_BETA_KIN],
            inp[I_MEAS_OK], prm, state, out)
    return out[O_BETA, 0], out[O_SIGMA, 0], out[O_MODE, 0]

"""The compiled loop of the EKF observers: the steps of :mod:`.kalman` over an injected
model (:class:`FilterModel`; the DBM's is :data:`~.models.DBM_FILTER`), with the low-speed
switch, the fault gate and the kinematic restart.

:func:`make_loop` compiles the loop for one model. Batch ``estimate()`` calls its
:attr:`~FilterLoop.ekf_run` once over a whole recording; streaming ``step()`` calls its
:attr:`~FilterLoop.ekf_step`, which runs ``ekf_run`` on one sample with the carried state (one
compiled call with scalar inputs: no NumPy work in Python per step), so both paths execute
the same code and give identical numbers.

Python holds the filter's description as named tuples (:class:`EKFSetup`: the model's
parameters, its prior and this loop's :class:`LoopConfig`); :func:`pack` turns it into the one
float64 vector that crosses into compiled code (the loop's settings, then the model's own
packed parameters, read back by the model's ``unpack``). The per-sample outputs come back as
the rows of a float64 array, read by name through :class:`~.layout.FilterOutputs`.

Arithmetic follows IEEE 754 (``error_model="numpy"``): a zero divisor gives inf or NaN instead
of an exception, and the health check after an update turns that into a restart.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, NamedTuple, TypeVar

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple
from numpy.typing import NDArray

from .kalman import predict_covariance, update
from .layout import (
    I_AY,
    I_BETA_KIN,
    I_DELTA,
    I_MEAS_OK,
    I_SPEED,
    I_T,
    I_YAW_RATE,
    N_IN,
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
    X_YAW_RATE,
    FilterOutputs,
    LogInputs,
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


M = TypeVar("M")
R = TypeVar("R")


class EKFSetup(NamedTuple, Generic[M, R]):
    """Everything the compiled loop needs: the model's parameters (for the DBM
    :class:`~.models.DBMParams`), its prior (:class:`~.models.DBMPrior`) and the loop's
    settings."""

    model: M
    prior: R
    loop: LoopConfig


#: Where the packed vector holds the loop's settings (from 0) and the model's parameters with
#: its prior (from :data:`PRM_MODEL`, as the model's ``pack`` order: its fields, then the
#: prior's).
N_LOOP = len(LoopConfig._fields)
PRM_MODEL = N_LOOP


def pack(setup: EKFSetup[Any, Any]) -> NDArray[np.float64]:
    """The parameter vector of the compiled loop: the loop's settings, then the model's
    parameters and its prior (each in field order)."""
    return np.array([*setup.loop, *setup.model, *setup.prior], dtype=np.float64)


@njit(cache=True)
def unpack_loop(v: np.ndarray) -> LoopConfig:
    """The loop's settings from the packed vector (the inverse of :func:`pack`'s first part;
    in compiled code a flag is a float, 0.0 false)."""
    return LoopConfig(*to_fixed_tuple(v[:N_LOOP], N_LOOP))  # type: ignore[call-arg]  # numba


class FilterModel(NamedTuple):
    """A model as the loop consumes it: compiled functions (``njit(inline="always")``: the
    loop inlines them, where the sizes are constants) on the layouts of :mod:`.layout`. The
    arrays are the loop's, written in place; ``p`` is the model's parameter tuple, ``prior``
    its prior, both from ``unpack``. The DBM's: :data:`~.models.DBM_FILTER`."""

    #: ``unpack(v, offset) -> (p, prior)``: the model's part of the packed vector.
    unpack: Callable[..., Any]
    #: ``start(x, P, beta_kin, r_meas, p, prior, keep_augmented)``: (re)start from the
    #: kinematic state.
    start: Callable[..., None]
    #: ``hold_kinematic(x, P, beta_kin, r_meas, var_beta, p)``: the kinematic substitute of
    #: a predict/update.
    hold_kinematic: Callable[..., None]
    #: ``transition(x, F, W, delta, v, dt, p)``: propagate x in place, write F (W scratch).
    transition: Callable[..., None]
    #: ``process_noise(Q, dt, p)``: write Q.
    process_noise: Callable[..., None]
    #: ``measurement_noise(p) -> (r_ay, r_r)``: the diagonal of R.
    measurement_noise: Callable[..., tuple[float, float]]
    #: ``measure(x, H, delta, v, p) -> (ay, r)``: predicted measurement, H written.
    measure: Callable[..., tuple[float, float]]
    #: ``constrain(x, p)``: clip the state to its bounds.
    constrain: Callable[..., None]
    #: ``healthy(x, P) -> bool``: no numerical breakdown.
    healthy: Callable[..., bool]
    #: ``model_variance(beta, r_meas, ay_meas, v, p, prior) -> var``: β's variance beyond P.
    model_variance: Callable[..., float]
    #: ``stiffness_npr(x, p) -> (Cf, Cr)``: the axle stiffnesses the state implies, N/rad.
    stiffness_npr: Callable[..., tuple[float, float]]
    #: ``beta_kinematic(delta, p) -> β_kin``: the kinematic side slip (streaming input).
    beta_kinematic: Callable[..., float]


#: Bound per model by :func:`make_loop` in the globals of the compiled copies of the two
#: templates below (here None: the templates are not called as they stand).
model: Any = None
ekf_run: Any = None


def _ekf_run(t_s: np.ndarray, delta_rad: np.ndarray, speed_mps: np.ndarray, ay_mps2: np.ndarray,
             yaw_rate_radps: np.ndarray, beta_kin_rad: np.ndarray, meas_ok: np.ndarray,
             prm: np.ndarray, state: np.ndarray, out: np.ndarray) -> None:
    """Run the filter over ``n`` samples, updating ``state`` in place and writing ``out``
    (``N_OUT × n``, rows as :class:`FilterOutputs`).

    Per sample k (inputs ``u_k = (δ_k, v_k)``, measurements ``z_k = (ay_k, r_k)``):

    1. mode with hysteresis: dynamic → kinematic when ``v_k < v_enter``; kinematic → dynamic
       when ``v_k > v_exit``. Reverse driving (v < 0) is kinematic.
    2. kinematic: ``β = β_kin(δ_k)`` (paper eq. 1, passed in precomputed by the one
       implementation), ``r = r_k``, the augmented states held (the model's
       ``hold_kinematic``).
    3. dynamic: predict over ``Δt = t_k − t_{k−1}`` with the interval's input (``u_{k−1}``,
       or ``(u_{k−1} + u_k)/2`` for the mean hold; the speed is floored at ``v_enter``), then
       update with ``z_k`` at ``u_k``; the state constrained to the model's bounds.
    4. where ``meas_ok[k]`` is 0 (the input monitor finds the IMU stuck or spiking) the
       sample is treated like the kinematic mode of step 2: no update from the suspect
       measurements. (Running the bicycle model open-loop instead can diverge when a fault
       has already pulled the stiffness states towards oversteer.) The hysteresis state is
       not changed, so the filter resumes in its previous mode when the fault clears.
    5. the first sample, a time step outside ``(0, dt_max]`` or a numerical breakdown
       (re)starts from the kinematic state (the model's ``start``; a time gap keeps the
       augmented states).

    ``model`` is the :class:`FilterModel` that :func:`make_loop` binds (a global of the
    compiled copy of this function, not of this module).
    """
    cfg = unpack_loop(prm)
    p, prior = model.unpack(prm, PRM_MODEL)
    n = t_s.shape[0]
    x = np.empty(N_X)
    P = np.empty((N_X, N_X))
    F = np.empty((N_X, N_X))
    Q = np.empty((N_X, N_X))
    G = np.empty((N_X, N_X))
    A = np.empty((N_X, N_X))
    H = np.empty((N_Z, N_X))
    K = np.empty((N_X, N_Z))
    r_ay, r_r = model.measurement_noise(p)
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
            model.start(x, P, beta_kin_rad[k], yaw_rate_radps[k], p, prior, init)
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
                model.hold_kinematic(x, P, beta_kin_rad[k], yaw_rate_radps[k], var_kin, p)
            else:
                if cfg.input_mean_hold:
                    du = 0.5 * (d_prev + dk)
                    vp = 0.5 * (v_prev + vk)
                else:
                    du = d_prev
                    vp = v_prev
                if vp < v_enter:  # the model's 1/v guarded
                    vp = v_enter
                model.transition(x, F, G, du, vp, dt, p)
                model.process_noise(Q, dt, p)
                predict_covariance(P, F, Q, G)
                ay_hat, r_hat = model.measure(x, H, dk, vk, p)
                innov_ay = ay_mps2[k] - ay_hat
                innov_r = yaw_rate_radps[k] - r_hat
                nis, logdet = update(x, P, H, r_ay, r_r, innov_ay, innov_r, K, A, G)
                model.constrain(x, p)
                if not model.healthy(x, P):
                    # numerical breakdown (should not happen): restart from the kinematic state
                    model.start(x, P, beta_kin_rad[k], yaw_rate_radps[k], p, prior, False)
                    out_mode = MODE_INIT
        out[O_BETA, k] = x[X_BETA]
        var_b = P[X_BETA, X_BETA] if P[X_BETA, X_BETA] > 0.0 else 0.0
        out[O_SIGMA_FILTER, k] = math.sqrt(var_b)
        if out_mode == MODE_DYNAMIC:
            var_b += model.model_variance(x[X_BETA], yaw_rate_radps[k], ay_mps2[k], vk, p, prior)
        out[O_SIGMA, k] = math.sqrt(var_b)
        out[O_YAW_RATE, k] = x[X_YAW_RATE]
        c_front, c_rear = model.stiffness_npr(x, p)
        out[O_STIFF_FRONT, k] = c_front
        out[O_STIFF_REAR, k] = c_rear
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


def _ekf_step(t_s: float, delta_rad: float, speed_mps: float, ay_mps2: float,
              yaw_rate_radps: float, meas_ok: float, prm: np.ndarray, state: np.ndarray,
              inp: np.ndarray, out: np.ndarray) -> tuple[float, float, float]:
    """One streaming sample: ``ekf_run`` over it, β_kin computed here by the model's compiled
    function (the batch path's inputs come from the same one). ``inp`` (N_IN, 1) and ``out``
    (N_OUT, 1) are scratch buffers. Returns (β̂, σ_β, mode)."""
    inp[I_T, 0] = t_s
    inp[I_DELTA, 0] = delta_rad
    inp[I_SPEED, 0] = speed_mps
    inp[I_AY, 0] = ay_mps2
    inp[I_YAW_RATE, 0] = yaw_rate_radps
    inp[I_BETA_KIN, 0] = model.beta_kinematic(delta_rad, model.unpack(prm, PRM_MODEL)[0])
    inp[I_MEAS_OK, 0] = meas_ok
    ekf_run(inp[I_T], inp[I_DELTA], inp[I_SPEED], inp[I_AY], inp[I_YAW_RATE], inp[I_BETA_KIN],
            inp[I_MEAS_OK], prm, state, out)
    return out[O_BETA, 0], out[O_SIGMA, 0], out[O_MODE, 0]


@dataclass(frozen=True)
class FilterLoop:
    """The loop compiled for one model (:func:`make_loop`)."""

    #: ``ekf_run(*LogInputs, prm, state, out)``: the batch kernel (see :func:`_ekf_run`).
    ekf_run: Any
    #: ``ekf_step(t, δ, v, ay, r, meas_ok, prm, state, inp, out) -> (β̂, σ, mode)``.
    ekf_step: Any

    def run(self, inputs: LogInputs, prm: NDArray[np.float64]) -> FilterOutputs:
        """``ekf_run`` over ``inputs`` from a fresh state with the packed parameters ``prm``."""
        out = np.empty((N_OUT, inputs.t_s.shape[0]))
        self.ekf_run(*inputs, prm, new_state(), out)
        return FilterOutputs(*out)

    @staticmethod
    def step_buffers() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Scratch ``inp`` (N_IN, 1) and ``out`` (N_OUT, 1) of ``ekf_step``."""
        return np.empty((N_IN, 1)), np.empty((N_OUT, 1))


def _bind(template: Callable[..., Any], namespace: dict[str, Any], name: str) -> Any:
    fn = types.FunctionType(template.__code__, namespace, name, template.__defaults__)
    fn.__qualname__ = name
    fn.__doc__ = template.__doc__
    fn.__annotations__ = template.__annotations__
    return njit(cache=True, error_model="numpy")(fn)


def make_loop(model: FilterModel, name: str) -> FilterLoop:
    """The loop compiled for ``model`` (lazily, on the first call; cached on disk as
    ``ekf_run_<name>``, ``ekf_step_<name>``).

    The compiled functions are copies of :func:`_ekf_run` and :func:`_ekf_step` whose global
    ``model`` is a module holding the model's functions. A module, because numba inlines a
    call ``model.f(...)`` through a module's attribute (not through a tuple's); globals, not
    a closure, because numba keys its on-disk cache of a closure by pickling its cells, and a
    compiled function pickles with a per-process id: a closure over the model's functions
    would be compiled anew in every process.
    """
    ns = types.ModuleType(f"{__name__}.{name}", f"the filter model {name!r}")
    for field, fn in model._asdict().items():
        setattr(ns, field, fn)
    namespace = dict(globals(), model=ns)
    run_kernel = _bind(_ekf_run, namespace, f"ekf_run_{name}")
    namespace["ekf_run"] = run_kernel
    return FilterLoop(run_kernel, _bind(_ekf_step, namespace, f"ekf_step_{name}"))


def new_state() -> NDArray[np.float64]:
    """A fresh carried state (not initialised: the first sample initialises it)."""
    return np.zeros(N_STATE, dtype=np.float64)


"""One step of the EKF-DBM (:mod:`sideslip.observers.filters`) as ONNX operators.

The graph reproduces the compiled loop :func:`~sideslip.observers.filters.kernels.ekf_run`
for one sample of each of N independent streams, its carried state an explicit tensor
(N, :data:`~sideslip.observers.filters.layout.N_STATE`) in the kernel's own layout
(:class:`~sideslip.observers.filters.layout.CarriedState`: x, P row-major, mode, previous u,
previous t, initialised flag) — zeros at the start of a drive. Per stream and sample
(inputs t, u = (δ, v), z = (a_y, r), β_kin, and whether the measurements may be used)::

    restart = not initialised, or Δt = t − t_prev outside (0, Δt_max]
    mode    = restart: v > v_exit;  else dynamic: v ≥ v_enter,  kinematic: v > v_exit
    hold    = the kinematic mode, or the measurements gated
    restart: x, P from the prior (stiffness and its block kept after a time gap)
    hold:    β = β_kin, r = r_meas, their covariance diag(σ_kin², σ_r²), stiffness held
    else:    predict over Δt with ū = (u_prev + u)/2 (or u_prev), v̄ ≥ v_enter, in n
             explicit-Euler sub-steps h = Δt/n of the DBM,
                 x ← x + h·f(x, ū),   F ← (I + h·∂f/∂x)·F,
             P ← F·P·Fᵀ + Δt·Q;  the update at u with ν = z − h(x) and H = ∂h/∂x
             (:mod:`.kalman_graph`, Joseph form), stiffness clipped;
             an unhealthy result restarts from the prior (output mode "initialised")

f, h and their Jacobians are the generated model (:mod:`~sideslip.observers.filters.
dbm_generated`, from the one symbolic description :mod:`~sideslip.observers.filters.
dbm_symbolic`) in the polynomial form the generator derives with the scalar functions numba
compiles: each rate and measurement a sum of coefficients (weights of the parameters times
powers of the input's atoms δ, v, cos δ) on the state's monomials. The coefficients are
formed once per step (:func:`~.expr_graph.coefficient_matrix`: one Pow, one ReduceProd, one
MatMul); each sub-step gathers the monomials and their derivatives from x and weights them in
one MatMul (:func:`~.expr_graph.polynomial_rows`), giving [h·f | I + h·∂f/∂x] at once, so a
sub-step is a dozen nodes whatever the number of terms. Every position in x, u, z and the
carried state comes from :mod:`~sideslip.observers.filters.layout`.

Every branch is computed and the taken one selected (``Where``), so a value a branch does
not use may be inf or NaN without reaching the outputs. The arithmetic is the kernel's
equations, not its operation order (matrix products sum in onnxruntime's order, v⁻² is a
Pow): float64 agrees with it to rounding. The linear tire only (the Pacejka tire is no
polynomial in the state, and its atan has no float64 kernel in onnxruntime).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ConfigError
from ..observers.filters import dbm_generated
from ..observers.filters.kernels import MODE_DYNAMIC, MODE_INIT, MODE_KINEMATIC, EKFSetup
from ..observers.filters.layout import (
    CARRIED,
    N_U,
    N_X,
    N_Z,
    U_DELTA,
    U_SPEED,
    X_BETA,
    X_MOTION,
    X_STIFF_FRONT,
    X_STIFF_REAR,
    X_STIFFNESS,
    X_YAW_RATE,
    Z_YAW_RATE,
    CarriedState,
)
from ..observers.filters.models import DYNAMIC_ROWS, N_DYN, TIRE_LINEAR
from . import kalman_graph
from .expr_graph import (
    Column,
    coefficient_matrix,
    on_graph,
    polynomial_rows,
)
from .graph import GraphBuilder, all_columns

_atoms = on_graph(dbm_generated.coefficient_atoms_linear)
MONOMIALS_LINEAR = dbm_generated.MONOMIALS_LINEAR


def _coefficients(g: GraphBuilder, weights: tuple[float, ...], n_rows: int, u: list[Column],
                  like: Column, name: str) -> str:
    """(N, n_rows, len(MONOMIALS_LINEAR)): the coefficients of the rates or the measurement
    at input ``u`` (:func:`~.expr_graph.coefficient_matrix`)."""
    return coefficient_matrix(g, _atoms(None, u, None),
                              dbm_generated.COEFFICIENT_EXPONENTS_LINEAR, weights,
                              (n_rows, len(MONOMIALS_LINEAR)), like, name)


def _run(start: int, stop: int) -> tuple[int, int]:
    """A contiguous run of indices as Slice bounds."""
    return start, stop + 1


def _vector(entries: dict[int, float]) -> list[float]:
    """A length-N_X vector with ``entries`` at their state positions, zeros elsewhere."""
    return [entries.get(i, 0.0) for i in range(N_X)]


class FilterTensors(NamedTuple):
    """The names of one filter step's outputs in the graph."""

    #: β̂ (N, 1), rad.
    beta: str
    #: The filter's own σ √max(P₀₀, 0) (N, 1), rad.
    sigma_filter: str
    #: Relative cornering stiffnesses C/C_nom (N, 2): front, rear.
    stiffness_rel: str
    #: Innovations (N, 2): a_y (m/s²), yaw rate (rad/s); NaN without an update.
    innovation: str
    #: The output mode (N, 1), ``MODE_*``.
    mode: str
    #: The carried state after the step (N, N_STATE).
    state: str


def ekf_step(g: GraphBuilder, setup: EKFSetup, t: str, u: str, z: str, beta_kin: str,
             meas_ok: str, state_in: str, state_out: str) -> FilterTensors:
    """Write one filter step into ``g`` (module docstring).

    ``t`` (N, 1) s; ``u`` (N, 2) the input (δ rad, v m/s); ``z`` (N, 2) the measurements
    (a_y m/s², r rad/s); ``beta_kin`` (N, 1) rad; ``meas_ok`` (N, 1) bool, False where the
    input monitor gates the measurements; ``state_in`` (N, N_STATE) the carried state;
    ``state_out`` names the state after the step. Raises
    :class:`~sideslip.errors.ConfigError` for the Pacejka tire."""
    p, prior, cfg = setup
    if int(p.tire) != TIRE_LINEAR:
        raise ConfigError("the ONNX export writes the EKF with the linear tire only (the "
                          "Pacejka tire needs a float64 atan that onnxruntime lacks); fit the "
                          "filter with tire='linear'")
    c = g.const
    st = CarriedState(*g.op_n("Split", state_in, c("ekf.split", list(CARRIED), np.int64),
                              n_out=len(CARRIED), axis=1))
    x, p16, mode = st.x, st.P, st.mode
    u_cols = g.op_n("Split", u, c("ekf.split_u", [1] * N_U, np.int64), n_out=N_U, axis=1)
    delta, v = u_cols[U_DELTA], u_cols[U_SPEED]
    r_meas = g.slice(z, Z_YAW_RATE, Z_YAW_RATE + 1, 1)
    dt = g.op("Sub", t, st.t_prev)
    zero = c("ekf.zero", 0.0)
    initialised = g.op("Not", g.op("Equal", st.initialised, zero))
    dt_ok = g.op("And", g.op("Greater", dt, zero),
                 g.op("LessOrEqual", dt, c("ekf.dt_max_s", cfg.dt_max_s)))
    restart = g.op("Not", g.op("And", initialised, dt_ok))
    fast = g.op("Greater", v, c("ekf.v_exit_mps", cfg.v_exit_mps))
    stays = g.op("GreaterOrEqual", v, c("ekf.v_enter_mps", cfg.v_enter_mps))
    was_dynamic = g.op("Equal", mode, c("ekf.mode_dynamic", MODE_DYNAMIC))
    # (onnxruntime has no bool Where): dynamic = stays where it was dynamic (and no restart),
    # else fast
    keep_rule = g.op("And", g.op("Not", restart), was_dynamic)
    dynamic = g.op("Or", g.op("And", keep_rule, stays), g.op("And", g.op("Not", keep_rule), fast))
    hold = g.op("Or", g.op("Not", dynamic), g.op("Not", meas_ok))

    # the starts and the kinematic hold (dbm_start, dbm_hold_kinematic)
    kin = {X_BETA: beta_kin, X_YAW_RATE: r_meas}
    kin_x = g.pad(g.op("Concat", *(kin[i] for i in X_MOTION), axis=1),
                  [0, X_MOTION[0], 0, N_X - 1 - X_MOTION[-1]])
    motion = c("ekf.motion_mask", [i in X_MOTION for i in range(N_X)], np.bool_)
    x_kept = g.op("Where", motion, kin_x, x)
    x_fresh = g.op("Add", kin_x, c("ekf.prior_x", _vector(
        {X_STIFF_FRONT: prior.stiffness_front_rel, X_STIFF_REAR: prior.stiffness_rear_rel})))
    block = np.zeros((N_X, N_X), dtype=bool)
    block[np.ix_(X_STIFFNESS, X_STIFFNESS)] = True
    p_fresh = np.diag(_vector({X_BETA: prior.var_beta_rad2,
                               X_YAW_RATE: prior.var_yaw_rate_rad2ps2,
                               X_STIFF_FRONT: prior.var_stiffness_rel,
                               X_STIFF_REAR: prior.var_stiffness_rel}))
    if p.stiffness_tied:
        p_fresh[np.ix_(X_STIFFNESS, X_STIFFNESS)] = prior.var_stiffness_rel
    # P as its N_X² entries (row-major), as the state holds it
    cov_fresh = c("ekf.prior_P", p_fresh.reshape(-1))
    block_c = c("ekf.stiffness_block", block.reshape(-1), np.bool_)
    cov_kept = g.op("Where", block_c, p16, c("ekf.restart_P", np.diag(_vector(
        {X_BETA: prior.var_beta_rad2, X_YAW_RATE: prior.var_yaw_rate_rad2ps2})).reshape(-1)))
    var_kin = cfg.sigma_kinematic_rad * cfg.sigma_kinematic_rad
    cov_hold = g.op("Where", block_c, p16, c("ekf.hold_P", np.diag(_vector(
        {X_BETA: var_kin, X_YAW_RATE: p.var_yaw_rate_rad2ps2})).reshape(-1)))

    x_upd, cov_upd, innov, healthy = _predict_update(
        g, setup, x, g.reshape(p16, [-1, N_X, N_X]), u, st.u_prev, dt, delta, v, z)
    x_dyn = g.op("Where", healthy, x_upd, x_fresh)
    cov_dyn = g.op("Where", healthy, cov_upd, cov_fresh)
    x_out = g.op("Where", restart, g.op("Where", initialised, x_kept, x_fresh),
                 g.op("Where", hold, x_kept, x_dyn))
    cov_out = g.op("Where", restart, g.op("Where", initialised, cov_kept, cov_fresh),
                   g.op("Where", hold, cov_hold, cov_dyn))
    gated = g.op("Not", meas_ok)
    mode_out = g.op("Where", restart, c("ekf.mode_init", MODE_INIT), g.op(
        "Where", gated, c("ekf.mode_kinematic", MODE_KINEMATIC), g.op(
            "Where", dynamic, g.op("Where", healthy, c("ekf.mode_dyn", MODE_DYNAMIC),
                                   c("ekf.mode_init2", MODE_INIT)),
            c("ekf.mode_kin2", MODE_KINEMATIC))), name="ekf_mode")
    updated = g.op("Not", g.op("Or", restart, hold))
    innov_out = g.op("Where", updated, innov, c("ekf.nan", np.nan), name="ekf_innovation")
    ones = g.op("Expand", c("ekf.one", [[1.0]]), g.op("Shape", t))  # the initialised flag
    pieces = CarriedState(x=x_out, P=cov_out, mode=g.op("Cast", dynamic, to=g.elem), u_prev=u,
                          t_prev=t, initialised=ones)
    g.op("Concat", *pieces, axis=1, name=state_out)
    beta = g.slice(x_out, X_BETA, X_BETA + 1, 1)
    p00 = g.slice(cov_out, X_BETA * (N_X + 1), X_BETA * (N_X + 1) + 1, 1)
    sigma_f = g.op("Sqrt", g.op("Max", p00, zero), name="ekf_sigma_filter_rad")
    return FilterTensors(beta, sigma_f, g.slice(x_out, *_run(X_STIFFNESS[0], X_STIFFNESS[-1]), 1),
                         innov_out, mode_out, state_out)


def _predict_update(g: GraphBuilder, setup: EKFSetup, x: str, cov: str, u: str, u_prev: str,
                    dt: str, delta: str, v: str, z: str) -> tuple[str, str, str, str]:
    """The dynamic branch: prediction over Δt and update at u (module docstring). Returns
    (x, P as its N_X² entries, ν, healthy)."""
    p, _, cfg = setup
    c = g.const
    # the interval's input ū
    u_bar = g.op("Mul", g.op("Add", u_prev, u), c("ekf.half", 0.5)) if cfg.input_mean_hold \
        else u_prev
    ub = g.op_n("Split", u_bar, c("ekf.split_ubar", [1] * N_U, np.int64), n_out=N_U, axis=1)
    v_bar = g.op("Max", ub[U_SPEED], c("ekf.v_floor_mps", cfg.v_enter_mps))
    u_bar_cols = [Column(g, ub[U_DELTA]), Column(g, v_bar)]  # DBMInput order
    assert (U_DELTA, U_SPEED) == (0, 1)
    h = Column(g, g.op("Div", dt, c("ekf.substeps", float(p.substeps))))
    # I + h·J: its dynamic rows from the model (the random walks' rows of F stay unit rows)
    eye = np.eye(N_X)
    walks = [i for i in range(N_X) if i not in DYNAMIC_ROWS]
    unit_rows = g.op("Expand", c("ekf.F_walks", eye[walks][None]),
                     g.op("Concat", g.op("Shape", dt), c("ekf.F_walks_shape", [N_X], np.int64),
                          axis=0))  # broadcast to (N, N_X − N_DYN, N_X)
    assert DYNAMIC_ROWS == tuple(range(N_DYN)), "the dynamic rows come first (Concat below)"
    # the rates' coefficients on the monomials of the state: functions of ū, the same in
    # every sub-step
    coef = _coefficients(g, dbm_generated.rate_weights_linear(None, None, p), N_DYN,
                         u_bar_cols, h, "ekf.rate_coef")
    h3 = g.reshape(h.name, [-1, 1, 1])
    # per sub-step: [h·f | I + h·∂f/∂x] from the polynomial rows; x's random walks held
    step_offset = c("ekf.step_offset", np.concatenate(
        [np.zeros((1, N_DYN, 1)), eye[list(DYNAMIC_ROWS)][None]], axis=2))
    walks_x = g.slice(x, N_DYN, N_X, 1)
    x_dyn = g.slice(x, 0, N_DYN, 1)
    f_mat = None
    for _ in range(p.substeps):
        rows = polynomial_rows(g, coef, MONOMIALS_LINEAR, [x_dyn, walks_x], h, "ekf.poly")
        z_step = g.op("Add", g.op("Mul", rows, h3), step_offset)
        step = g.slice(z_step, 1, 1 + N_X, 2)  # I + h·∂f/∂x, its dynamic rows
        f_dyn = step if f_mat is None else g.op("MatMul", step, f_mat)  # A·I = A
        f_mat = g.op("Concat", f_dyn, unit_rows, axis=1)
        x_dyn = g.op("Add", x_dyn, g.reshape(g.slice(z_step, 0, 1, 2), [-1, N_DYN]))
    assert f_mat is not None
    x_pred = g.op("Concat", x_dyn, walks_x, axis=1)
    q_c = np.diag(_vector({X_BETA: p.q_beta_rad2ps, X_YAW_RATE: p.q_yaw_rate_rad2ps3,
                           X_STIFF_FRONT: p.q_stiffness_rel_ps,
                           X_STIFF_REAR: p.q_stiffness_rel_ps}))
    if p.stiffness_tied:
        q_c[np.ix_(X_STIFFNESS, X_STIFFNESS)] = p.q_stiffness_rel_ps
    cov_pred = kalman_graph.predict_covariance(
        g, f_mat, cov, g.op("Mul", g.reshape(dt, [-1, 1, 1]), c("ekf.Q", q_c)))
    # the measurement model at u
    meas_coef = _coefficients(g, dbm_generated.measurement_weights_linear(None, None, p), N_Z,
                              [Column(g, delta), Column(g, v)], h, "ekf.meas_coef")
    # (N, N_Z, 1 + N_X): h and ∂h/∂x
    meas = polynomial_rows(g, meas_coef, MONOMIALS_LINEAR, [x_dyn, walks_x], h, "ekf.poly")
    hmat = g.slice(meas, 1, 1 + N_X, 2)
    innov = g.op("Sub", z, g.reshape(g.slice(meas, 0, 1, 2), [-1, N_Z]))
    x_new, cov_new = kalman_graph.update(
        g, x_pred, cov_pred, hmat, (p.var_ay_m2ps4, p.var_yaw_rate_rad2ps2), innov, N_X, "ekf")
    lo = _vector({i: p.stiffness_min_rel for i in X_STIFFNESS})
    hi = _vector({i: p.stiffness_max_rel for i in X_STIFFNESS})
    for i in X_MOTION:
        lo[i], hi[i] = -np.inf, np.inf
    x_new = g.op("Min", g.op("Max", x_new, c("ekf.x_lo", lo)), c("ekf.x_hi", hi))
    # healthy: positive motion variances, non-negative stiffness variances, a finite state
    cov_flat = g.reshape(cov_new, [-1, N_X * N_X])
    diag = g.op("Gather", cov_flat, c("ekf.diag_index", [i * (N_X + 1) for i in range(N_X)],
                                      np.int64), axis=1)
    tiny = float(np.finfo(g.np_dtype).tiny)
    diag_lo = [0.0 if i in X_MOTION else -tiny for i in range(N_X)]
    ok = g.op("And", g.op("Greater", diag, c("ekf.diag_lo", diag_lo)),
              g.op("Equal", g.op("Sub", x_new, x_new), c("ekf.zero4", 0.0)))
    return x_new, cov_flat, innov, all_columns(g, ok, "ekf_healthy")

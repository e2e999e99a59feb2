"""One step of the EKF-DBM (:mod:`sideslip.observers.filters`) as ONNX operators.

The graph reproduces the compiled loop :func:`~sideslip.observers.filters.kernels.ekf_run`
for one sample of each of N independent streams, its carried state an explicit tensor
(N, :data:`~sideslip.observers.filters.kernels.N_STATE`) in the kernel's own layout: x (4),
P (16, row-major), mode, previous δ and v, previous t, initialised flag — zeros at the start
of a drive. Per stream and sample (inputs t, u = (δ, v), z = (a_y, r), β_kin, and whether
the measurements may be used)::

    restart = not initialised, or Δt = t − t_prev outside (0, Δt_max]
    mode    = restart: v > v_exit;  else dynamic: v ≥ v_enter,  kinematic: v > v_exit
    hold    = the kinematic mode, or the measurements gated
    restart: x, P from the prior (stiffness and its block kept after a time gap)
    hold:    β = β_kin, r = r_meas, their covariance diag(σ_kin², σ_r²), stiffness held
    else:    predict over Δt with ū = (u_prev + u)/2 (or u_prev), v̄ ≥ v_enter, in n
             explicit-Euler sub-steps h = Δt/n of the linear-tire DBM (:mod:`~.models`)
                 ẋ_βr = A(C, v̄, δ̄)·x_βr + b,   M = I + h·A,
                 x_βr ← M·x_βr + h·b,   F_βr,C ← M·F_βr,C + h·∂f/∂C(α_s),   F_βr,βr = Mⁿ
             P ← F·P·Fᵀ + Δt·Q;  the update at u: ν = z − h(x), S = H·P·Hᵀ + R,
             K = P·Hᵀ·S⁻¹ (S⁻¹ of the 2×2 in closed form), x ← x + K·ν,
             P ← (I − K·H)·P·(I − K·H)ᵀ + K·R·Kᵀ (Joseph form), stiffness clipped;
             an unhealthy result restarts from the prior (output mode "initialised")

Every branch is computed and the taken one selected (``Where``), so a value a branch does
not use may be inf or NaN without reaching the outputs. The arithmetic is the kernel's
equations, not its operation order (matrix products sum in onnxruntime's order, the
linear-tire rates are written as A·x + b): float64 agrees with it to rounding. The linear
tire only (the Pacejka tire's atan has no float64 kernel in onnxruntime).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ConfigError
from ..observers.filters.kernels import MODE_DYNAMIC, MODE_INIT, MODE_KINEMATIC, EKFSetup
from ..observers.filters.layout import N_STATE, N_X
from ..observers.filters.models import TIRE_LINEAR
from .graph import GraphBuilder, all_columns

#: Where the pieces of the carried state start (the kernel's layout), and their sizes.
_SPLIT = (N_X, N_X * N_X, 1, 2, 1, 1)  # x, P, mode, (δ_prev, v_prev), t_prev, initialised
assert sum(_SPLIT) == N_STATE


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
    x, p16, mode, u_prev, t_prev, init = g.op_n("Split", state_in,
                                                c("ekf.split", list(_SPLIT), np.int64),
                                                n_out=len(_SPLIT), axis=1)
    delta, v = g.op_n("Split", u, c("ekf.split2", [1, 1], np.int64), n_out=2, axis=1)
    r_meas = g.slice(z, 1, 2, 1)
    dt = g.op("Sub", t, t_prev)
    zero = c("ekf.zero", 0.0)
    initialised = g.op("Not", g.op("Equal", init, zero))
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
    kin4 = g.pad(g.op("Concat", beta_kin, r_meas, axis=1), [0, 0, 0, N_X - 2])
    motion = c("ekf.motion_mask", [True, True, False, False], np.bool_)
    x_kept = g.op("Where", motion, kin4, x)
    x_fresh = g.op("Add", kin4, c("ekf.prior_x", [0.0, 0.0, prior.stiffness_front_rel,
                                                  prior.stiffness_rear_rel]))
    block = np.zeros((N_X, N_X), dtype=bool)
    block[2:, 2:] = True
    p_fresh = np.diag([prior.var_beta_rad2, prior.var_yaw_rate_rad2ps2,
                       prior.var_stiffness_rel, prior.var_stiffness_rel])
    if p.stiffness_tied:
        p_fresh[2, 3] = p_fresh[3, 2] = prior.var_stiffness_rel
    # P as its 16 entries (row-major), as the state holds it
    cov_fresh = c("ekf.prior_P", p_fresh.reshape(-1))
    block_c = c("ekf.stiffness_block", block.reshape(-1), np.bool_)
    cov_kept = g.op("Where", block_c, p16, c("ekf.restart_P", np.diag(
        [prior.var_beta_rad2, prior.var_yaw_rate_rad2ps2, 0.0, 0.0]).reshape(-1)))
    var_kin = cfg.sigma_kinematic_rad * cfg.sigma_kinematic_rad
    cov_hold = g.op("Where", block_c, p16, c("ekf.hold_P", np.diag(
        [var_kin, p.var_yaw_rate_rad2ps2, 0.0, 0.0]).reshape(-1)))

    x_upd, cov_upd, innov, healthy = _predict_update(
        g, setup, x, g.reshape(p16, [-1, N_X, N_X]), u, u_prev, dt, delta, v, z)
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
    mode_next = g.op("Cast", dynamic, to=g.elem)
    flat = g.op("Concat", x_out, cov_out, mode_next, u, t, axis=1)
    g.pad(flat, [0, 0, 0, 1], 1.0, name=state_out)  # the initialised flag: 1
    beta = g.slice(x_out, 0, 1, 1)
    p00 = g.slice(cov_out, 0, 1, 1)
    sigma_f = g.op("Sqrt", g.op("Max", p00, zero), name="ekf_sigma_filter_rad")
    return FilterTensors(beta, sigma_f, g.slice(x_out, 2, 4, 1), innov_out, mode_out,
                         state_out)


def _predict_update(g: GraphBuilder, setup: EKFSetup, x: str, cov: str, u: str, u_prev: str,
                    dt: str, delta: str, v: str, z: str) -> tuple[str, str, str, str]:
    """The dynamic branch: prediction over Δt and update at u (module docstring). Returns
    (x, P as its 16 entries, ν, healthy)."""
    p, _, cfg = setup
    c = g.const
    m, iz, lf, lr = p.mass_kg, p.yaw_inertia_kgm2, p.lf_m, p.lr_m
    cfn, crn = p.stiffness_front_nom_npr, p.stiffness_rear_nom_npr
    # the interval's input ū
    u_bar = g.op("Mul", g.op("Add", u_prev, u), c("ekf.half", 0.5)) if cfg.input_mean_hold \
        else u_prev
    d_bar, v_raw = g.op_n("Split", u_bar, c("ekf.split2b", [1, 1], np.int64), n_out=2, axis=1)
    v_bar = g.op("Max", v_raw, c("ekf.v_floor_mps", cfg.v_enter_mps))
    rel = g.slice(x, 2, 4, 1)
    stiff = g.op("Mul", rel, c("ekf.stiffness_nom", [cfn, crn]))  # (Cf, Cr), N/rad
    cos1 = g.pad(g.op("Cos", d_bar), [0, 0, 0, 1], 1.0)  # (cos δ̄, 1)
    q = g.op("Mul", stiff, cos1)  # (Cf cos δ̄, Cr)
    # A (row-major): [[−(q₀+q₁)/(m v̄), (−lf q₀ + lr q₁)/(m v̄²) − 1],
    #                 [(−lf q₀ + lr q₁)/Iz, −(lf² q₀ + lr² q₁)/(Iz v̄)]]
    # Aᵀ (row-major) of A = [[−(q₀+q₁)/(m v̄), (−lf q₀ + lr q₁)/(m v̄²) − 1],
    #                       [(−lf q₀ + lr q₁)/Iz, −(lf² q₀ + lr² q₁)/(Iz v̄)]]
    k_a = np.array([[-1.0 / m, -lf / iz, -lf / m, -lf * lf / iz],
                    [-1.0 / m, lr / iz, lr / m, -lr * lr / iz]])
    a4 = g.op("Add", g.op("Mul", g.op("MatMul", q, c("ekf.AT_numerators", k_a)),
                          g.op("Pow", v_bar, c("ekf.AT_speed_powers", [-1.0, 0.0, -2.0, -1.0]))),
              c("ekf.AT_offset", [0.0, 0.0, -1.0, 0.0]))
    h = g.op("Div", dt, c("ekf.substeps", float(p.substeps)))
    h3 = g.reshape(h, [-1, 1, 1])
    mat_t = g.reshape(g.op("Add", g.op("Mul", h, a4), c("ekf.I2", [1.0, 0.0, 0.0, 1.0])),
                      [-1, 2, 2])  # Mᵀ, M = I + h·A
    perm = [0, 2, 1]
    mat = g.op("Transpose", mat_t, perm=perm)
    inv_v = g.op("Reciprocal", v_bar)
    inv_v1 = g.pad(inv_v, [0, 0, 0, 1], 1.0)  # (1/v̄, 1)
    # slip angles as a row: αᵀ = (β, r)·Cαᵀ + (δ̄, 0): αf = δ̄ − β − lf r/v̄, αr = −β + lr r/v̄
    c_alpha_t = g.op("Add", g.op("Mul", g.reshape(inv_v, [-1, 1, 1]),
                                 c("ekf.CalphaT_r", [[0.0, 0.0], [-lf, lr]])),
                     c("ekf.CalphaT_b", [[-1.0, -1.0], [0.0, 0.0]]))
    alpha_off = g.reshape(g.pad(d_bar, [0, 0, 0, 1]), [-1, 1, 2])
    # h·∂f/∂c = h·W ⊙ (αf, αr) per row, W = [[cos δ̄ Cf,nom/(m v̄), Cr,nom/(m v̄)],
    #                                         [lf cos δ̄ Cf,nom/Iz, −lr Cr,nom/Iz]]
    w = g.op("Mul", g.op("Mul", g.reshape(inv_v1, [-1, 2, 1]), g.reshape(cos1, [-1, 1, 2])),
             c("ekf.W", [[cfn / m, crn / m], [lf * cfn / iz, -lr * crn / iz]]))
    hw = g.pad(g.op("Mul", h3, w), [0, 0, 2, 0, 0, 0])  # [0 | h·W] (N, 2, 4)
    # h·b, b = q₀ δ̄ (1/(m v̄), lf/Iz)
    b = g.op("Mul", g.op("Mul", g.slice(q, 0, 1, 1), d_bar),
             g.op("Mul", inv_v1, c("ekf.b_scale", [1.0 / m, lf / iz])))
    hb = g.reshape(g.op("Mul", h, b), [-1, 1, 2])
    # the sub-steps on the row y = (β, r, αf, αr): y ← y·T + o with T = [Mᵀ | Mᵀ Cαᵀ] over
    # (β, r) (zero rows for α), o = (h·bᵀ, h·bᵀ Cαᵀ + (δ̄, 0)); the top rows of F,
    # F_top = [F_βr,βr | F_βr,C] ← M·F_top + [0 | h·W] ⊙ y (before y's step), from [I | 0]
    step_t = g.pad(g.op("Concat", mat_t, g.op("MatMul", mat_t, c_alpha_t), axis=2),
                   [0, 0, 0, 0, 2, 0])
    offset = g.op("Concat", hb, g.op("Add", g.op("MatMul", hb, c_alpha_t), alpha_off), axis=2)
    x_row = g.reshape(g.slice(x, 0, 2, 1), [-1, 1, 2])
    y = g.op("Concat", x_row, g.op("Add", g.op("MatMul", x_row, c_alpha_t), alpha_off), axis=2)
    f_top = c("ekf.F_top0", np.eye(2, N_X))
    for _ in range(p.substeps):
        f_top = g.op("Add", g.op("MatMul", mat, f_top), g.op("Mul", hw, y))
        y = g.op("Add", g.op("MatMul", y, step_t), offset)
    x_pred = g.op("Concat", g.reshape(g.slice(y, 0, 2, 2), [-1, 2]), rel, axis=1)
    eye_c = np.zeros((N_X, N_X))
    eye_c[2, 2] = eye_c[3, 3] = 1.0
    f = g.op("Add", g.pad(f_top, [0, 0, 0, 0, 2, 0]), c("ekf.F_stiffness", eye_c))
    q_c = np.diag([p.q_beta_rad2ps, p.q_yaw_rate_rad2ps3, p.q_stiffness_rel_ps,
                   p.q_stiffness_rel_ps])
    if p.stiffness_tied:
        q_c[2, 3] = q_c[3, 2] = p.q_stiffness_rel_ps
    cov_pred = g.op("Add", g.op("MatMul", g.op("MatMul", f, cov), g.op("Transpose", f,
                                                                       perm=perm)),
                    g.op("Mul", g.reshape(dt, [-1, 1, 1]), c("ekf.Q", q_c)))
    # measurement model at u: ay = (Cf αf cos δ + Cr αr)/m, r
    inv_vk1 = g.pad(g.op("Reciprocal", v), [0, 1, 0, 0], 1.0)  # (1, 1/v)
    cos_k1 = g.pad(g.op("Cos", delta), [0, 0, 0, 1], 1.0)  # (cos δ, 1)
    qk = g.op("Mul", stiff, cos_k1)  # (Cf cos δ, Cr)
    br = g.op("Mul", g.slice(x_pred, 0, 2, 1), inv_vk1)  # (β, r/v)
    alpha_k = g.op("Add", g.op("MatMul", br, c("ekf.Calpha_k", [[-1.0, -1.0], [-lf, lr]])),
                   g.pad(delta, [0, 0, 0, 1]))
    ay_hat = g.op("MatMul", g.op("Mul", qk, alpha_k), c("ekf.sum_over_m", [[1.0 / m],
                                                                          [1.0 / m]]))
    h01 = g.op("Mul", g.op("MatMul", qk, c("ekf.H01", [[-1.0 / m, -lf / m],
                                                        [-1.0 / m, lr / m]])), inv_vk1)
    h23 = g.op("Mul", g.op("Mul", alpha_k, cos_k1), c("ekf.H23_scale", [cfn / m, crn / m]))
    h_row = g.reshape(g.op("Concat", h01, h23, axis=1), [-1, 1, N_X])
    e1 = np.zeros((2, N_X))
    e1[1, 1] = 1.0
    hmat = g.op("Add", g.pad(h_row, [0, 0, 0, 0, 1, 0]), c("ekf.H_yaw", e1))
    innov = g.op("Sub", z, g.op("Concat", ay_hat, g.slice(x_pred, 1, 2, 1), axis=1))
    # update (Joseph form)
    pht = g.op("MatMul", cov_pred, g.op("Transpose", hmat, perm=perm))
    s_mat = g.op("Add", g.op("MatMul", hmat, pht), c("ekf.R", np.diag(
        [p.var_ay_m2ps4, p.var_yaw_rate_rad2ps2])))
    s00, _, s10, s11 = g.op_n("Split", g.reshape(s_mat, [-1, 4]),
                              c("ekf.split4", [1, 1, 1, 1], np.int64), n_out=4, axis=1)
    det = g.op("Sub", g.op("Mul", s00, s11), g.op("Mul", s10, s10))
    neg = g.op("Neg", s10)
    s_inv = g.reshape(g.op("Div", g.op("Concat", s11, neg, neg, s00, axis=1), det),
                     [-1, 2, 2])
    gain = g.op("MatMul", pht, s_inv)
    x_new = g.op("Add", x_pred, g.reshape(g.op("MatMul", gain, g.reshape(innov, [-1, 2, 1])),
                                         [-1, N_X]))
    x_new = g.op("Min", g.op("Max", x_new, c("ekf.x_lo", [-np.inf, -np.inf,
                                                          p.stiffness_min_rel,
                                                          p.stiffness_min_rel])),
                 c("ekf.x_hi", [np.inf, np.inf, p.stiffness_max_rel, p.stiffness_max_rel]))
    a_mat = g.op("Sub", c("ekf.I4", np.eye(N_X)), g.op("MatMul", gain, hmat))
    k_r = g.op("Mul", gain, c("ekf.R_diag", [[p.var_ay_m2ps4, p.var_yaw_rate_rad2ps2]]))
    cov_new = g.op("Add", g.op("MatMul", g.op("MatMul", a_mat, cov_pred),
                               g.op("Transpose", a_mat, perm=perm)),
                   g.op("MatMul", k_r, g.op("Transpose", gain, perm=perm)))
    # healthy: P₀₀ > 0, P₁₁ > 0, P₂₂ ≥ 0, P₃₃ ≥ 0 and a finite state
    cov_flat = g.reshape(cov_new, [-1, N_X * N_X])
    diag = g.op("Gather", cov_flat, c("ekf.diag_index", [0, 5, 10, 15], np.int64), axis=1)
    tiny = float(np.finfo(g.np_dtype).tiny)
    ok = g.op("And", g.op("Greater", diag, c("ekf.diag_lo", [0.0, 0.0, -tiny, -tiny])),
              g.op("Equal", g.op("Sub", x_new, x_new), c("ekf.zero4", 0.0)))
    return x_new, cov_flat, innov, all_columns(g, ok, "ekf_healthy")

"""Integrate many scenarios at once: one compiled loop per scenario, parallel over scenarios.

The plant (:mod:`sideslip.vehicle.dynamics`) is stepped with classical RK4 at
``INTEGRATION_RATE_HZ`` (500 Hz); the drivers run at ``OUTPUT_RATE_HZ`` (100 Hz, the reference
sensor's rate) with their commands held in between, and the true signals are recorded at the
same 100 Hz. Scenarios are packed into flat arrays with offsets (ragged), and ``numba.prange``
distributes them over the cores.

Every driver has a stability recovery: above |β| = 12° it counter-steers (front wheels along
the front axle's velocity, with some yaw-rate damping) with the pedals released, until
|β| < 4° and β has stopped changing — a test driver with ESC off does the same. Past-the-limit
runs therefore peak near ±15-20°, as in the paper's Fig. 4.

Watchdog: after every driver period each scenario's state is checked; a non-finite state or a
divergence (|vx| > 100 m/s, |vy| > 50 m/s, |r| > 5 rad/s) stops that scenario only and is
reported as a :class:`sideslip.errors.SimulationError` with the scenario, time and state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from ..errors import SimulationError
from ..kernels.cache import refresh_kernel_cache
from ..vehicle.dynamics import (
    NAUX,
    NU,
    NX,
    P_CDA,
    P_FR,
    P_LF,
    P_LR,
    P_M,
    P_RHO,
    VX,
    VY,
    PlantParams,
    R,
    rk4_step,
    wheel_slips,
)
from .drivers import (
    D_RATE,
    D_TAU,
    D_TPREV,
    ND,
    PATH_DS_M,
    nearest_index,
    pure_pursuit,
    speed_force,
)

if TYPE_CHECKING:
    from .scenarios import Scenario

FloatArray = NDArray[np.float64]

INTEGRATION_RATE_HZ = 500.0
OUTPUT_RATE_HZ = 100.0
SUBSTEPS = int(round(INTEGRATION_RATE_HZ / OUTPUT_RATE_HZ))

#: Columns of the recorded truth at 100 Hz.
TRUTH_COLUMNS: tuple[str, ...] = (
    "t_s", "x_m", "y_m", "psi_rad", "vx_mps", "vy_mps", "yaw_rate_radps", "ax_mps2",
    "ay_mps2", "axf_mps2", "ayf_mps2", "steering_wheel_angle_rad", "wheel_speed_fl_mps",
    "wheel_speed_fr_mps", "wheel_speed_rl_mps", "wheel_speed_rr_mps", "road_wheel_angle_rad",
)
NOUT = len(TRUTH_COLUMNS)

#: The drivers' stability recovery starts above and ends below these |β|, rad.
BETA_RECOVER_RAD = math.radians(12.0)
BETA_RECOVERED_RAD = math.radians(4.0)
#: Yaw-rate damping of the recovery steering, s (rad of road-wheel angle per rad/s).
RECOVERY_YAW_DAMPING_S = 0.15

STATUS_OK, STATUS_NONFINITE, STATUS_DIVERGED = 0, 1, 2
V_MAX_MPS, VY_MAX_MPS, R_MAX_RADPS = 100.0, 50.0, 5.0


@njit(cache=True)
def _simulate_one(i, n_out, row0, x0, mu, p, tp, h, steer_mode, speed_mode,
                  path_x, path_y, path_k, path_v, stop_s, stop_dwell, tab_steer, tab_speed,
                  drv, ratio, out, status, fail_t, fail_x):  # noqa: ANN001, ANN202
    x = x0.copy()
    u = np.zeros(NU)
    aux = np.zeros(NAUX)
    scratch = np.zeros(NAUX)
    work = np.zeros((6, max(NX, NAUX)))
    dt = h * SUBSTEPS
    m = p[P_M]
    lf = p[P_LF]
    lr = p[P_LR]
    idx = 0
    k_stop = 0
    dwell = 0.0
    n_path = path_x.shape[0]
    n_tab = tab_steer.shape[0]
    delta_sw = 0.0
    recovering = False
    if steer_mode == 1 and n_tab > 0:
        delta_sw = tab_steer[0]
    for k in range(n_out):
        t = k * dt
        v = x[VX]
        # ---------------- driver (100 Hz)
        # stability recovery: past |β| > 12° any driver counter-steers (front wheels along
        # the front axle's velocity) and releases the pedals until |β| < 4°
        beta = math.atan2(x[VY], abs(x[VX]) + 0.1)
        # β̇ ≈ ay/v − r: recovery ends only once the slide has also stopped turning
        beta_rate = aux[1] / max(abs(x[VX]), 1.0) - x[R]
        if abs(x[VX]) > 3.0 and abs(beta) > BETA_RECOVER_RAD:
            recovering = True
        elif (abs(beta) < BETA_RECOVERED_RAD and abs(beta_rate) < 0.1) or abs(x[VX]) < 2.0:
            recovering = False
        if recovering:
            # front wheels along the front axle's velocity, less a yaw-rate damping term
            target = ratio * (math.atan2(x[VY] + lf * x[R], abs(x[VX]) + 0.1)
                              - RECOVERY_YAW_DAMPING_S * x[R])
            lim = drv[D_RATE] * dt
            delta_sw += min(max(target - delta_sw, -lim), lim)
        elif steer_mode == 0:
            d_road, idx = pure_pursuit(x, path_x, path_y, path_k, idx, lf, lr, drv)
            target = ratio * d_road
            step = (target - delta_sw) * min(dt / drv[D_TAU], 1.0)
            lim = drv[D_RATE] * dt
            delta_sw += min(max(step, -lim), lim)
        else:
            delta_sw = tab_steer[min(k, n_tab - 1)]
        resist = 0.5 * p[P_RHO] * p[P_CDA] * v * abs(v) + p[P_FR] * m * 9.81
        if recovering:
            f_dem = 0.0
            # keep the path index in step with the car so that following resumes afterwards
            if steer_mode == 0:
                idx = nearest_index(x[0] - lr * math.cos(x[2]), x[1] - lr * math.sin(x[2]),
                                    path_x, path_y, idx, 200)
        elif speed_mode == 0:
            s_now = idx * PATH_DS_M
            jp = min(idx + int(max(v, 2.0) * drv[D_TPREV] / PATH_DS_M), n_path - 1)
            v_t = path_v[jp]
            # stop lines: brake to a halt, wait, go on
            a_stop = 2.0
            if k_stop < stop_s.shape[0]:
                dist = stop_s[k_stop] - s_now
                v_stop = math.sqrt(max(0.0, 2.0 * a_stop * (dist - 1.0)))
                v_t = min(v_t, v_stop)
                if dist < 3.0 and abs(v) < 0.2:
                    dwell += dt
                    if dwell >= stop_dwell[k_stop]:
                        k_stop += 1
                        dwell = 0.0
            dist_end = (n_path - 1) * PATH_DS_M - s_now
            v_t = min(v_t, math.sqrt(max(0.0, 2.0 * a_stop * (dist_end - 10.0))))
            f_dem = speed_force(v, v_t, 0.0, m, resist, drv)
        else:
            kp = min(k + int(drv[D_TPREV] / dt), n_tab - 1)
            v_t = tab_speed[kp]
            k1 = min(k + int(1.0 / dt), n_tab - 1)
            a_ff = 0.0
            if not (math.isnan(tab_speed[k1]) or math.isnan(tab_speed[min(k, n_tab - 1)])):
                a_ff = (tab_speed[k1] - tab_speed[min(k, n_tab - 1)]) / ((k1 - min(k, n_tab - 1))
                                                                         * dt + 1e-9)
            f_dem = speed_force(v, v_t, a_ff, m, resist, drv)
        u[0] = delta_sw / ratio
        wheel_slips(x, f_dem, p, tp, mu, u)
        # ---------------- plant (500 Hz); the row holds the state and outputs at time t
        row = row0 + k
        out[row, 0] = t
        for c in range(6):  # X, Y, psi, vx, vy, r
            out[row, 1 + c] = x[c]
        out[row, 9] = x[10]
        out[row, 10] = x[11]
        rk4_step(x, u, p, tp, mu, h, aux, work)  # aux: outputs at the start of the step
        out[row, 7] = aux[0]
        out[row, 8] = aux[1]
        out[row, 11] = delta_sw
        for w in range(4):
            out[row, 12 + w] = aux[2 + w]
        out[row, 16] = aux[6]
        for _j in range(SUBSTEPS - 1):
            rk4_step(x, u, p, tp, mu, h, scratch, work)
        # ---------------- watchdog
        bad = False
        for c in range(NX):
            if not math.isfinite(x[c]):
                bad = True
        if bad:
            status[i] = 1
        elif abs(x[VX]) > 100.0 or abs(x[VY]) > 50.0 or abs(x[R]) > 5.0:
            status[i] = 2
        if status[i] != 0:
            fail_t[i] = t + dt
            for c in range(NX):
                fail_x[i, c] = x[c]
            return k + 1
    return n_out


@njit(parallel=True, cache=True)
def simulate_packed(n_out, out_off, x0, mu, p, tp, h, steer_mode, speed_mode,
                    path_x, path_y, path_k, path_v, path_off, path_len,
                    stop_s, stop_dwell, stop_off, stop_len,
                    tab_steer, tab_speed, tab_off, tab_len,
                    drv, ratio, out, status, fail_t, fail_x, n_done):  # noqa: ANN001, ANN201
    """Run every scenario; ragged inputs are flat arrays with per-scenario offsets/lengths."""
    n = n_out.shape[0]
    for i in prange(n):
        a, b = path_off[i], path_off[i] + path_len[i]
        sa, sb = stop_off[i], stop_off[i] + stop_len[i]
        ta, tb = tab_off[i], tab_off[i] + tab_len[i]
        n_done[i] = _simulate_one(i, n_out[i], out_off[i], x0[i], mu[i], p, tp, h, steer_mode[i],
                                  speed_mode[i], path_x[a:b], path_y[a:b], path_k[a:b],
                                  path_v[a:b], stop_s[sa:sb], stop_dwell[sa:sb],
                                  tab_steer[ta:tb], tab_speed[ta:tb], drv[i], ratio, out,
                                  status, fail_t, fail_x)


@dataclass(frozen=True, eq=False)
class SimResult:
    """Truth of one scenario at 100 Hz (columns :data:`TRUTH_COLUMNS`), or its failure."""

    scenario: Scenario
    truth: FloatArray | None
    error: SimulationError | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def column(self, name: str) -> FloatArray:
        assert self.truth is not None
        return self.truth[:, TRUTH_COLUMNS.index(name)]


def _cat(parts: list[FloatArray]) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64]]:
    lens = np.array([len(a) for a in parts], dtype=np.int64)
    offs = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
    flat = np.concatenate(parts).astype(np.float64) if parts and lens.sum() else np.zeros(1)
    return flat, offs, lens


def simulate(scenarios: Sequence[Scenario], plant: PlantParams | None = None) -> list[SimResult]:
    """Integrate ``scenarios`` (:class:`sideslip.sim.scenarios.Scenario`) on ``plant``.

    Returns one :class:`SimResult` per scenario, in order; a scenario that fails the watchdog
    has ``truth=None`` and ``error`` set (the others are unaffected).
    """
    refresh_kernel_cache()
    plant = plant or PlantParams()
    n = len(scenarios)
    if n == 0:
        return []
    dt_out = 1.0 / OUTPUT_RATE_HZ
    n_out = np.array([int(round(s.duration_s / dt_out)) for s in scenarios], dtype=np.int64)
    out_off = np.concatenate([[0], np.cumsum(n_out)[:-1]]).astype(np.int64)
    x0 = np.stack([np.asarray(s.x0, dtype=np.float64) for s in scenarios])
    mu = np.array([s.mu for s in scenarios], dtype=np.float64)
    steer_mode = np.array([0 if s.steer_table is None else 1 for s in scenarios], dtype=np.int64)
    speed_mode = np.array([0 if s.speed_table is None else 1 for s in scenarios], dtype=np.int64)
    empty = np.zeros(1)

    def path_part(s: Scenario, col: int) -> FloatArray:
        return empty if s.path is None else s.path[:, col]

    path_x, path_off, path_len = _cat([path_part(s, 0) for s in scenarios])
    path_y, _, _ = _cat([path_part(s, 1) for s in scenarios])
    path_k, _, _ = _cat([path_part(s, 2) for s in scenarios])
    path_v, _, _ = _cat([path_part(s, 3) for s in scenarios])
    stop_s, stop_off, stop_len = _cat([np.asarray(s.stops_s, dtype=np.float64)
                                       for s in scenarios])
    stop_dwell, _, _ = _cat([np.asarray(s.stops_dwell_s, dtype=np.float64) for s in scenarios])
    tab_len_each = [max(len(s.steer_table) if s.steer_table is not None else 0,
                        len(s.speed_table) if s.speed_table is not None else 0, 1)
                    for s in scenarios]

    def table(s: Scenario, which: str, n_t: int) -> FloatArray:
        a = getattr(s, which)
        if a is None:
            return np.zeros(n_t)
        a = np.asarray(a, dtype=np.float64)
        return np.concatenate([a, np.full(n_t - a.size, a[-1])]) if a.size < n_t else a

    tab_steer, tab_off, tab_len = _cat([table(s, "steer_table", k)
                                        for s, k in zip(scenarios, tab_len_each, strict=True)])
    tab_speed, _, _ = _cat([table(s, "speed_table", k)
                            for s, k in zip(scenarios, tab_len_each, strict=True)])
    drv = np.stack([s.driver.to_array() for s in scenarios])
    assert drv.shape[1] == ND
    out = np.zeros((int(n_out.sum()), NOUT))
    status = np.zeros(n, dtype=np.int64)
    fail_t = np.full(n, np.nan)
    fail_x = np.full((n, NX), np.nan)
    n_done = np.zeros(n, dtype=np.int64)
    simulate_packed(n_out, out_off, x0, mu, plant.to_array(), plant.tire_array(),
                    1.0 / INTEGRATION_RATE_HZ, steer_mode, speed_mode,
                    path_x, path_y, path_k, path_v, path_off, path_len,
                    stop_s, stop_dwell, stop_off, stop_len,
                    tab_steer, tab_speed, tab_off, tab_len,
                    drv, float(plant.vehicle.steering_ratio), out, status, fail_t, fail_x, n_done)
    results: list[SimResult] = []
    for i, s in enumerate(scenarios):
        if status[i] != STATUS_OK:
            what = "non-finite state" if status[i] == STATUS_NONFINITE else (
                f"divergence (|vx| ≤ {V_MAX_MPS:g} m/s, |vy| ≤ {VY_MAX_MPS:g} m/s, "
                f"|r| ≤ {R_MAX_RADPS:g} rad/s violated)")
            st = fail_x[i]
            err = SimulationError(
                f"scenario {s.name!r} ({s.label}, µ={s.mu:g}): {what} at t={fail_t[i]:.2f} s: "
                f"vx={st[VX]:.4g} m/s, vy={st[VY]:.4g} m/s, r={st[R]:.4g} rad/s; the scenario "
                "was dropped, the others are unaffected")
            results.append(SimResult(s, None, err))
            continue
        a = out_off[i]
        results.append(SimResult(s, out[a:a + n_out[i]].copy()))
    return results


__all__ = ["INTEGRATION_RATE_HZ", "NOUT", "OUTPUT_RATE_HZ", "TRUTH_COLUMNS", "SimResult",
           "simulate", "simulate_packed"]

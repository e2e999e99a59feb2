"""The two-track (four-wheel) plant: the truth of the simulator, as plain functions.

This model is deliberately richer than any observer's: four Magic Formula tires with combined
slip, degressive load dependence and first-order relaxation (:mod:`.tires`), longitudinal and
lateral load transfer from the CoG height with a first-order roll/pitch lag, steering
compliance, Ackermann geometry, drive and brake force split, aerodynamic drag and rolling
resistance, and a road friction coefficient µ.

State ``x`` (ISO 8855 vehicle frame at the CoG; earth frame x/y for position)::

    0  X_m          earth-frame position x, m
    1  Y_m          earth-frame position y, m
    2  psi_rad      yaw angle, rad
    3  vx_mps       longitudinal velocity at the CoG (body frame), m/s
    4  vy_mps       lateral velocity at the CoG (body frame), m/s
    5  r_radps      yaw rate, rad/s
    6-9  sy_*       deflection slip tan α' of the tires fl, fr, rl, rr (relaxation states)
    10 axf_mps2     ax through the roll/pitch lag (drives longitudinal load transfer), m/s²
    11 ayf_mps2     ay through the roll/pitch lag (drives lateral load transfer), m/s²

Input ``u`` (held over one integration step)::

    0  delta_rad    commanded front road-wheel angle = steering-wheel angle / ratio, rad
    1-4 kappa_*     longitudinal slip of the tires fl, fr, rl, rr (quasi-static, from the
                    drive/brake force demand by :func:`wheel_slips`)
    5-8 fx_*_n      wheel longitudinal forces (wheel frame), N   } filled per step by
    9-10 ack_*_rad  Ackermann offsets of the left/right wheel    } :func:`step_inputs`
    11-19           cache of cos/sin of the wheel and yaw angles (:func:`two_track_eval`)

Equations of motion (body frame)::

    m (v̇x − r vy) = Σ F_x,i − F_drag − F_roll        ax = (Σ F_x,i − F_drag − F_roll)/m
    m (v̇y + r vx) = Σ F_y,i                           ay = Σ F_y,i / m
    I_z ṙ = Σ (x_i F_y,i − y_i F_x,i)
    τ ȧxf = ax − axf,   τ ȧyf = ay − ayf
    σ_y ṡ_y,i = −v_sy,i − |v_sx,i| s_y,i

with wheel forces rotated from the wheel frame by the wheel's steer angle
``δ_i = δ − c_s ΣF_y,front`` (± Ackermann), and loads::

    F_z,f/2 ∓ χ_f m ayf h / b_f  (front left/right),  F_z,f = m g l_r/L − m axf h/L
    F_z,r/2 ∓ (1−χ_f) m ayf h / b_r  (rear),          F_z,r = m g l_f/L + m axf h/L

Low speed: the relaxation form needs no division by the speed; below ``low_speed_mps`` (total
wheel speed) a damping term −c_low v_sy, bounded by µ F_z, fades in (Pacejka 2012, §8.6,
low-speed damping), and brake forces are
multiplied by clip(v_sx/v_hold, −1, 1) so that a braked car stands still instead of reversing.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..units import G_MPS2
from .presets import STADTPILOT_A6, VehicleParams
from .tire_params import COMMONROAD_PAC2002, TireParams
from .tires import (
    SIGMA_Y,
    cornering_stiffness,
    cornering_stiffness_jit,
    lateral_force_combined_jit,
    longitudinal_force_combined_jit,
    slip_for_force_jit,
)

FloatArray = NDArray[np.float64]


# ------------------------------------------------------------------ state / input layout
X_M, Y_M, PSI, VX, VY, R, SY_FL, SY_FR, SY_RL, SY_RR, AXF, AYF = range(12)
NX = 12
U_DELTA, U_K_FL, U_K_FR, U_K_RL, U_K_RR, U_FX_FL, U_FX_FR, U_FX_RL, U_FX_RR, U_ACK_L, U_ACK_R = (
    range(11))
#: u[11:20]: (angle, cos, sin) of the front-left, front-right wheel and the yaw angle at the
#: first stage of the current step (a cache, see :func:`two_track_eval`)
U_TRIG = 11
NU = 20
#: Auxiliary outputs written by :func:`two_track_eval` (``aux``)::
#:   0 ax, 1 ay (m/s², at the CoG), 2-5 wheel circumferential speeds ωR of fl, fr, rl, rr (m/s),
#:   6 mean road-wheel angle after compliance (rad), 7-10 F_z of fl, fr, rl, rr (N),
#:   11-14 F_y of fl..rr (N, wheel frame), 15-18 F_x of fl..rr (N, wheel frame)
A_AX, A_AY, A_WS_FL, A_DELTA_EFF, A_FZ_FL, A_FY_FL, A_FX_FL = 0, 1, 2, 6, 7, 11, 15
NAUX = 19


@dataclass(frozen=True)
class PlantParams:
    """Everything the two-track plant needs beyond the :class:`VehicleParams` (SI).

    Values that are not in the vehicle preset's source are assumptions for a mid-size estate
    car (listed in ``assumptions``).
    """

    vehicle: VehicleParams = STADTPILOT_A6
    tire_front: TireParams = COMMONROAD_PAC2002
    tire_rear: TireParams = COMMONROAD_PAC2002
    #: Steering compliance: road-wheel angle lost per newton of front axle lateral force,
    #: rad/N (0.17 °/kN; makes the A6's linear understeer gradient ≈ the preset's).
    steering_compliance_rad_per_n: float = 3.0e-6
    #: Fraction of the front wheels' toe-out that Ackermann geometry would give (0 = parallel).
    ackermann_fraction: float = 0.5
    #: Front share of the roll stiffness (lateral load transfer), dimensionless.
    roll_stiffness_front_share: float = 0.6
    #: Time constant of the roll/pitch response that delays the load transfer, s.
    load_transfer_time_constant_s: float = 0.08
    #: Body roll per lateral acceleration, rad/(m/s²) (4 °/g).
    roll_gradient_rad_per_mps2: float = math.radians(4.0) / G_MPS2
    #: Body pitch (nose down positive) per longitudinal deceleration, rad/(m/s²) (1.5 °/g).
    pitch_gradient_rad_per_mps2: float = math.radians(1.5) / G_MPS2
    #: Aerodynamic drag area c_d·A, m² (A6 C7: c_d ≈ 0.29, A ≈ 2.3 m²).
    drag_area_m2: float = 0.67
    air_density_kgpm3: float = 1.2
    rolling_resistance: float = 0.012
    #: Front share of the brake force (commonroad-vehicle-models parameters_vehicle2: T_sb 0.66).
    brake_front_share: float = 0.66
    #: Largest drive force at the wheels, N, and drive power, W (A6 3.0 TDI ≈ 150 kW).
    max_drive_force_n: float = 7000.0
    max_drive_power_w: float = 150e3
    #: Demanded forces are limited to this fraction of the tire's capacity (ABS/TCS-like).
    slip_margin: float = 0.95
    #: Low-speed lateral damping per tire, N s/m, faded in below ``low_speed_mps``.
    low_speed_damping_nspm: float = 8000.0
    low_speed_mps: float = 2.0
    #: Speed scale of the brake/rolling-resistance standstill hold, m/s.
    hold_speed_mps: float = 0.1
    assumptions: tuple[str, ...] = field(default=(
        "steering_compliance_rad_per_n", "ackermann_fraction", "roll_stiffness_front_share",
        "load_transfer_time_constant_s", "roll_gradient_rad_per_mps2",
        "pitch_gradient_rad_per_mps2", "drag_area_m2", "rolling_resistance",
        "max_drive_force_n", "max_drive_power_w", "slip_margin", "low_speed_damping_nspm"))

    def replace(self, **changes: object) -> PlantParams:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def to_array(self) -> FloatArray:
        """The numeric parameters in the order of :data:`PLANT_FIELDS` (for the kernels)."""
        v = self.vehicle
        drive_front = {"front": 1.0, "rear": 0.0, "all": 0.5}[v.driven_axle]
        vals = {
            "m": v.mass_kg, "lf": v.lf_m, "lr": v.lr_m, "bf": v.track_front_m,
            "br": v.track_rear_m, "iz": v.yaw_inertia_kgm2, "h": v.cog_height_m,
            "rw": v.wheel_radius_m, "cs": self.steering_compliance_rad_per_n,
            "ack": self.ackermann_fraction, "chi_f": self.roll_stiffness_front_share,
            "tau_lt": self.load_transfer_time_constant_s,
            "cda": self.drag_area_m2, "rho": self.air_density_kgpm3,
            "fr": self.rolling_resistance, "brake_f": self.brake_front_share,
            "drive_f": drive_front, "fdrive": self.max_drive_force_n,
            "pdrive": self.max_drive_power_w, "margin": self.slip_margin,
            "c_low": self.low_speed_damping_nspm, "v_low": self.low_speed_mps,
            "v_hold": self.hold_speed_mps,
        }
        return np.array([float(vals[n]) for n in PLANT_FIELDS], dtype=np.float64)

    def tire_array(self) -> FloatArray:
        """Shape (2, n): front and rear tire coefficient vectors."""
        return np.stack([self.tire_front.to_array(), self.tire_rear.to_array()])

    def static_axle_loads_n(self) -> tuple[float, float]:
        """Static front and rear axle loads, N."""
        v = self.vehicle
        w = v.mass_kg * G_MPS2
        return w * v.lr_m / v.wheelbase_m, w * v.lf_m / v.wheelbase_m

    def effective_axle_cornering_stiffness_npr(self) -> tuple[float, float]:
        """Small-slip axle cornering stiffness (front incl. steering compliance, rear), N/rad.

        Per tire K_y = B·C·D at the static load (:func:`sideslip.vehicle.tires.
        cornering_stiffness`); the front axle's 2K_y is in series with the compliance:
        C_f,eff = 2K_y,f / (1 + 2K_y,f c_s).
        """
        fzf, fzr = self.static_axle_loads_n()
        cf = 2.0 * float(cornering_stiffness(fzf / 2.0, self.tire_front.to_array()))
        cr = 2.0 * float(cornering_stiffness(fzr / 2.0, self.tire_rear.to_array()))
        return cf / (1.0 + cf * self.steering_compliance_rad_per_n), cr

    def linear_understeer_gradient_rad_per_mps2(self) -> float:
        """K = m/L (l_r/C_f − l_f/C_r) with the plant's effective cornering stiffnesses."""
        cf, cr = self.effective_axle_cornering_stiffness_npr()
        return self.vehicle.replace(cornering_stiffness_front_npr=cf,
                                    cornering_stiffness_rear_npr=cr
                                    ).understeer_gradient_rad_per_mps2


PLANT_FIELDS: tuple[str, ...] = (
    "m", "lf", "lr", "bf", "br", "iz", "h", "rw", "cs", "ack", "chi_f", "tau_lt", "cda", "rho",
    "fr", "brake_f", "drive_f", "fdrive", "pdrive", "margin", "c_low", "v_low", "v_hold",
)
(P_M, P_LF, P_LR, P_BF, P_BR, P_IZ, P_H, P_RW, P_CS, P_ACK, P_CHI_F, P_TAU_LT, P_CDA, P_RHO,
 P_FR, P_BRAKE_F, P_DRIVE_F, P_FDRIVE, P_PDRIVE, P_MARGIN, P_CLOW, P_VLOW, P_VHOLD) = range(23)
assert len(PLANT_FIELDS) == 23

_G = G_MPS2


@njit(cache=True)
def wheel_loads(x: FloatArray, p: FloatArray, fz: FloatArray) -> None:
    """Vertical loads F_z of fl, fr, rl, rr (N, ≥ 0) into ``fz`` from the lagged accelerations."""
    m, lf, lr, h = p[P_M], p[P_LF], p[P_LR], p[P_H]
    L = lf + lr
    fzf = m * _G * lr / L - m * x[AXF] * h / L
    fzr = m * _G * lf / L + m * x[AXF] * h / L
    df = p[P_CHI_F] * m * x[AYF] * h / p[P_BF]
    dr = (1.0 - p[P_CHI_F]) * m * x[AYF] * h / p[P_BR]
    fz[0] = max(0.5 * fzf - df, 0.0)
    fz[1] = max(0.5 * fzf + df, 0.0)
    fz[2] = max(0.5 * fzr - dr, 0.0)
    fz[3] = max(0.5 * fzr + dr, 0.0)


@njit(cache=True)
def step_inputs(x: FloatArray, u: FloatArray, p: FloatArray, tp: FloatArray, mu: float) -> None:
    """Per-step held quantities: wheel longitudinal forces and Ackermann offsets into ``u``.

    The longitudinal forces F_x,i = G_xα(κ_i, α_i) F_x0(κ_i, F_z,i) are evaluated at the start
    of each integration step and held over it (2 ms: the loads and slip angles change by a few
    per cent at most); the lateral forces are evaluated at every RK stage.
    """
    for i in range(4):
        t = tp[0] if i < 2 else tp[1]
        fz = _wheel_load(x, p, i)
        u[U_FX_FL + i] = longitudinal_force_combined_jit(u[U_K_FL + i], x[SY_FL + i], fz, mu, t)
    # Ackermann: the inner wheel steers more; geometric angles blended by the fraction
    L = p[P_LF] + p[P_LR]
    d = u[U_DELTA]
    td = math.tan(d)
    u[U_ACK_L] = p[P_ACK] * (math.atan(L * td / (L - 0.5 * p[P_BF] * td)) - d)
    u[U_ACK_R] = p[P_ACK] * (math.atan(L * td / (L + 0.5 * p[P_BF] * td)) - d)


@njit(cache=True)
def _sat(z: float) -> float:
    """Saturation clip(z, −1, 1): the standstill hold of brakes and rolling resistance."""
    return min(max(z, -1.0), 1.0)


@njit(cache=True)
def _wheel_load(x: FloatArray, p: FloatArray, i: int) -> float:
    m, lf, lr, h = p[P_M], p[P_LF], p[P_LR], p[P_H]
    L = lf + lr
    if i < 2:
        half = 0.5 * (m * _G * lr - m * x[AXF] * h) / L
        d = p[P_CHI_F] * m * x[AYF] * h / p[P_BF]
    else:
        half = 0.5 * (m * _G * lf + m * x[AXF] * h) / L
        d = (1.0 - p[P_CHI_F]) * m * x[AYF] * h / p[P_BR]
    return max(half - d, 0.0) if i % 2 == 0 else max(half + d, 0.0)


@njit(cache=True)
def two_track_eval(x: FloatArray, u: FloatArray, p: FloatArray, tp: FloatArray, mu: float,
                   dx: FloatArray, aux: FloatArray, exact: bool = True) -> None:
    """Right-hand side ẋ = f(x, u) into ``dx`` and the outputs (layout ``NAUX``) into ``aux``.

    ``tp`` has shape (2, n): front and rear tire coefficients; ``mu`` is the road friction;
    ``u`` must have been completed by :func:`step_inputs`. With ``exact`` the wheel and yaw
    angles' cos/sin are computed and cached in ``u``; without it (the later RK stages of a
    step) they are expanded around the cached values.
    """
    m, lf, lr, bf, br = p[P_M], p[P_LF], p[P_LR], p[P_BF], p[P_BR]
    vx, vy, r = x[VX], x[VY], x[R]
    # front lateral forces of the (relaxed) slip states first: the compliance needs them
    fz_fl = _wheel_load(x, p, 0)
    fz_fr = _wheel_load(x, p, 1)
    fy_fl = lateral_force_combined_jit(u[U_K_FL], x[SY_FL], fz_fl, mu, tp[0])
    fy_fr = lateral_force_combined_jit(u[U_K_FR], x[SY_FR], fz_fr, mu, tp[0])
    delta = u[U_DELTA] - p[P_CS] * (fy_fl + fy_fr)
    fxb = 0.0
    fyb = 0.0
    mz = 0.0
    for i in range(4):
        if i == 0:
            xi, yi, di, fz, fy = lf, 0.5 * bf, delta + u[U_ACK_L], fz_fl, fy_fl
        elif i == 1:
            xi, yi, di, fz, fy = lf, -0.5 * bf, delta + u[U_ACK_R], fz_fr, fy_fr
        else:
            xi = -lr
            yi = 0.5 * br if i == 2 else -0.5 * br
            di = 0.0
            fz = _wheel_load(x, p, i)
            fy = lateral_force_combined_jit(u[U_K_FL + i], x[SY_FL + i], fz, mu, tp[1])
        # wheel-centre velocity (body frame) and in the wheel frame
        vxi = vx - r * yi
        vyi = vy + r * xi
        if i < 2:
            # exact at the first stage of a step; the later stages differ from it by the
            # compliance change only (≪ 0.01 rad): cos/sin by their Taylor series (error < 1e-9)
            j = U_TRIG + 3 * i
            if exact:
                c = math.cos(di)
                s = math.sin(di)
                u[j] = di
                u[j + 1] = c
                u[j + 2] = s
            else:
                e = di - u[j]
                c0 = u[j + 1]
                s0 = u[j + 2]
                e2 = 0.5 * e * e
                c = c0 * (1.0 - e2) - s0 * e
                s = s0 * (1.0 - e2) + c0 * e
            sigma = tp[0, SIGMA_Y]
        else:
            c = 1.0
            s = 0.0
            sigma = tp[1, SIGMA_Y]
        vsx = c * vxi + s * vyi
        vsy = -s * vxi + c * vyi
        dx[SY_FL + i] = (-vsy - abs(vsx) * x[SY_FL + i]) / sigma
        kappa = u[U_K_FL + i]
        fx = u[U_FX_FL + i]
        if kappa < 0.0:  # a brake force cannot push a standing car backwards
            fx *= _sat(vsx / p[P_VHOLD])
        # low-speed damping, faded in by the wheel's total speed (not v_sx: a car sliding
        # sideways is not slow) and bounded by the friction force µ·F_z
        vw2 = vsx * vsx + vsy * vsy
        if vw2 < p[P_VLOW] * p[P_VLOW]:
            w = 1.0 - math.sqrt(vw2) / p[P_VLOW]
            fd = p[P_CLOW] * w * vsy
            fmax = mu * fz
            fy -= min(max(fd, -fmax), fmax)
        fbx = fx * c - fy * s
        fby = fx * s + fy * c
        fxb += fbx
        fyb += fby
        mz += xi * fby - yi * fbx
        aux[A_WS_FL + i] = vsx * (1.0 + kappa)
        aux[A_FZ_FL + i] = fz
        aux[A_FY_FL + i] = fy
        aux[A_FX_FL + i] = fx
    drag = 0.5 * p[P_RHO] * p[P_CDA] * vx * abs(vx)
    roll = p[P_FR] * m * _G * _sat(vx / p[P_VHOLD])
    ax = (fxb - drag - roll) / m
    ay = fyb / m
    j = U_TRIG + 6
    if exact:
        cpsi = math.cos(x[PSI])
        spsi = math.sin(x[PSI])
        u[j] = x[PSI]
        u[j + 1] = cpsi
        u[j + 2] = spsi
    else:  # |ψ − ψ_0| ≤ |r|·h ≈ 0.01 rad within a step: Taylor (error < 2e-7)
        e = x[PSI] - u[j]
        e2 = 0.5 * e * e
        cpsi = u[j + 1] * (1.0 - e2) - u[j + 2] * e
        spsi = u[j + 2] * (1.0 - e2) + u[j + 1] * e
    dx[X_M] = vx * cpsi - vy * spsi
    dx[Y_M] = vx * spsi + vy * cpsi
    dx[PSI] = r
    dx[VX] = ax + r * vy
    dx[VY] = ay - r * vx
    dx[R] = mz / p[P_IZ]
    dx[AXF] = (ax - x[AXF]) / p[P_TAU_LT]
    dx[AYF] = (ay - x[AYF]) / p[P_TAU_LT]
    aux[A_AX] = ax
    aux[A_AY] = ay
    aux[A_DELTA_EFF] = delta


@njit(cache=True)
def wheel_slips(x: FloatArray, force_demand_n: float, p: FloatArray, tp: FloatArray, mu: float,
                u: FloatArray) -> None:
    """Split a total longitudinal force demand over the wheels and set the slips ``u[1:5]``.

    Drive (demand > 0) goes to the driven axle (open differential: equal halves), limited by
    the drive force and power; braking goes front/rear by ``brake_front_share``. Each wheel's
    κ comes from :func:`sideslip.vehicle.tires.slip_for_force_jit` (quasi-static wheel, demand
    limited to the combined-slip capacity).
    """
    f = force_demand_n
    if f >= 0.0:
        v = max(x[VX], 1.0)
        f = min(f, p[P_FDRIVE], p[P_PDRIVE] / v)
        sf = 0.5 * p[P_DRIVE_F]
    else:
        sf = 0.5 * p[P_BRAKE_F]
    for i in range(4):
        t = tp[0] if i < 2 else tp[1]
        share = sf if i < 2 else 0.5 - sf
        u[U_K_FL + i] = slip_for_force_jit(f * share, x[SY_FL + i], _wheel_load(x, p, i), mu, t,
                                           p[P_MARGIN])


@njit(cache=True)
def rk4_step(x: FloatArray, u: FloatArray, p: FloatArray, tp: FloatArray, mu: float, h: float,
             aux: FloatArray, work: FloatArray) -> None:
    """One classical Runge-Kutta step of size ``h`` (s) in place.

    ``aux`` receives the outputs at the start of the step (so that the recorded accelerations
    belong to the recorded state); ``work`` is scratch of shape (6, max(NX, NAUX)).
    """
    step_inputs(x, u, p, tp, mu)
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    scratch = work[5]
    two_track_eval(x, u, p, tp, mu, k1, aux)
    for j in range(NX):
        tmp[j] = x[j] + 0.5 * h * k1[j]
    two_track_eval(tmp, u, p, tp, mu, k2, scratch, False)
    for j in range(NX):
        tmp[j] = x[j] + 0.5 * h * k2[j]
    two_track_eval(tmp, u, p, tp, mu, k3, scratch, False)
    for j in range(NX):
        tmp[j] = x[j] + h * k3[j]
    two_track_eval(tmp, u, p, tp, mu, k4, scratch, False)
    for j in range(NX):
        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


def new_work() -> FloatArray:
    """Scratch space for :func:`rk4_step`."""
    return np.zeros((6, max(NX, NAUX)))


def initial_state(speed_mps: float = 0.0, psi_rad: float = 0.0, x_m: float = 0.0,
                  y_m: float = 0.0) -> FloatArray:
    """State of a car driving straight at ``speed_mps`` (no slip, no load transfer)."""
    x = np.zeros(NX)
    x[VX] = speed_mps
    x[PSI] = psi_rad
    x[X_M] = x_m
    x[Y_M] = y_m
    return x


def linear_single_track_steady_state(speed_mps: float, delta_rad: float,
                                     vehicle: VehicleParams) -> tuple[float, float, float]:
    """Steady-state cornering of the linear single-track model: (yaw rate, β, ay).

    With K the understeer gradient (:attr:`VehicleParams.understeer_gradient_rad_per_mps2`)
    and L the wheelbase (Gillespie, *Fundamentals of Vehicle Dynamics*, eq. 6-15)::

        r  = v δ / (L + K v²)
        β  = r (l_r / v − m v l_f / (L C_r))
        ay = v r

    Units: m/s, rad in; rad/s, rad, m/s² out.
    """
    v = float(speed_mps)
    L = vehicle.wheelbase_m
    K = vehicle.understeer_gradient_rad_per_mps2
    r = v * delta_rad / (L + K * v * v)
    beta = r * (vehicle.lr_m / v - vehicle.mass_kg * v * vehicle.lf_m
                / (L * vehicle.cornering_stiffness_rear_npr))
    return r, beta, v * r


def evaluate(x: FloatArray, u: FloatArray, plant: PlantParams, mu: float = 1.0
             ) -> tuple[FloatArray, FloatArray]:
    """Python convenience around :func:`two_track_eval`: returns (ẋ, aux).

    ``u`` may hold only δ and the four slips; the held forces are computed here."""
    dx = np.empty(NX)
    aux = np.empty(NAUX)
    uu = np.zeros(NU)
    uu[:len(u)] = np.asarray(u, dtype=np.float64)
    p, tp = plant.to_array(), plant.tire_array()
    xx = np.asarray(x, dtype=np.float64)
    step_inputs(xx, uu, p, tp, float(mu))
    two_track_eval(xx, uu, p, tp, float(mu), dx, aux)
    return dx, aux


__all__ = [
    "NAUX", "NU", "NX", "PLANT_FIELDS", "PlantParams", "cornering_stiffness_jit", "evaluate",
    "initial_state", "linear_single_track_steady_state", "new_work", "rk4_step", "step_inputs",
    "two_track_eval", "wheel_loads", "wheel_slips",
]

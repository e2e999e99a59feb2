"""The vector layouts of ``ekf-dbm``, named once: state, input, measurement, the carried state
between calls, the per-sample outputs and the loop's inputs.

Every backend reads its positions from here: the symbolic model and the code generated from
it (:mod:`.dbm_symbolic`, :mod:`.dbm_generated`), the compiled loop (:mod:`.kernels`), the
observer (:mod:`.ekf`) and the ONNX graph (:mod:`sideslip.export.ekf_graph`). Each layout is a
``NamedTuple`` (the field order is the vector order); the integer constants are the fields'
positions, read as compile-time constants by numba.

ISO 8855 (x forward, y left, z up); SI units.
"""

from __future__ import annotations

from typing import Generic, NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray


class DBMState(NamedTuple):
    """The state vector ``x`` of the augmented DBM, in this order (the filter's scaled state)."""

    #: Side-slip angle at the CoG, rad.
    beta_rad: float
    #: Yaw rate, rad/s.
    yaw_rate_radps: float
    #: Front axle cornering stiffness over its nominal value, Cf/Cf_nom (dimensionless).
    stiffness_front_rel: float
    #: Rear axle cornering stiffness over its nominal value, Cr/Cr_nom (dimensionless).
    stiffness_rear_rel: float


class DBMInput(NamedTuple):
    """The input ``u`` of the DBM."""

    #: Front road-wheel angle, rad.
    delta_rad: float
    #: Speed, m/s (> 0 in the model's equations).
    speed_mps: float


class DBMMeasurement(NamedTuple):
    """The measurement ``z`` of the DBM."""

    #: Lateral acceleration at the CoG, m/s².
    ay_mps2: float
    #: Yaw rate, rad/s.
    yaw_rate_radps: float


N_X = len(DBMState._fields)
N_U = len(DBMInput._fields)
N_Z = len(DBMMeasurement._fields)
X_BETA = DBMState._fields.index("beta_rad")
X_YAW_RATE = DBMState._fields.index("yaw_rate_radps")
X_STIFF_FRONT = DBMState._fields.index("stiffness_front_rel")
X_STIFF_REAR = DBMState._fields.index("stiffness_rear_rel")
#: The motion states (restarted from the kinematic state) and the stiffness states (random
#: walks, clipped to their bounds, kept over a time gap); each a contiguous run.
X_MOTION = (X_BETA, X_YAW_RATE)
X_STIFFNESS = (X_STIFF_FRONT, X_STIFF_REAR)
U_DELTA = DBMInput._fields.index("delta_rad")
U_SPEED = DBMInput._fields.index("speed_mps")
Z_AY = DBMMeasurement._fields.index("ay_mps2")
Z_YAW_RATE = DBMMeasurement._fields.index("yaw_rate_radps")
assert X_MOTION == (0, 1) and X_STIFFNESS == (2, 3), "the runs the graph slices"


T = TypeVar("T")


class CarriedState(NamedTuple, Generic[T]):
    """The filter's state between calls as one float64 vector, its pieces in this order: their
    sizes (:data:`CARRIED`), or the pieces themselves (the ONNX graph's tensors)."""

    #: The state x (:class:`DBMState`).
    x: T
    #: Its covariance P, row-major.
    P: T
    #: The hysteresis mode (``MODE_*`` of :mod:`.kernels`).
    mode: T
    #: The previous sample's input u (:class:`DBMInput`).
    u_prev: T
    #: The previous sample's time, s.
    t_prev: T
    #: 1.0 once initialised, 0.0 for a fresh state (all zeros: a new drive).
    initialised: T


#: The sizes of the carried state's pieces.
CARRIED: CarriedState[int] = CarriedState(x=N_X, P=N_X * N_X, mode=1, u_prev=N_U, t_prev=1, initialised=1)
_starts = np.cumsum((0, *CARRIED)).tolist()
#: Where each piece of the carried state starts.
S_X, S_P, S_MODE, S_U, S_T, S_INIT, N_STATE = (int(s) for s in _starts)
S_DELTA = S_U + U_DELTA
S_SPEED = S_U + U_SPEED


def describe_carried_state() -> str:
    """The carried state in words (for the ONNX file's state tensor), from the layouts."""
    return (f"the EKF-DBM's carried state ({N_STATE}): x = ({', '.join(DBMState._fields)}), "
            f"P ({N_X}×{N_X} row-major), mode, previous u = ({', '.join(DBMInput._fields)}), "
            "previous t, initialised flag")


class FilterOutputs(NamedTuple):
    """Per-sample outputs of the compiled loop (rows of its ``out`` array, in this order)."""

    #: Side-slip angle estimate, rad.
    beta_rad: NDArray[np.float64]
    #: Its standard deviation, rad: √(P[0, 0] + the model's variance,
    #: :func:`~.models.dbm_model_variance`) after an update of the dynamic mode, else √P[0, 0].
    sigma_rad: NDArray[np.float64]
    #: Yaw-rate estimate, rad/s.
    yaw_rate_radps: NDArray[np.float64]
    #: Axle cornering-stiffness estimates, N/rad.
    stiffness_front_npr: NDArray[np.float64]
    stiffness_rear_npr: NDArray[np.float64]
    #: Innovations ``z − h(x)`` of ay (m/s²) and yaw rate (rad/s); NaN without an update.
    innovation_ay_mps2: NDArray[np.float64]
    innovation_yaw_rate_radps: NDArray[np.float64]
    #: Normalised innovation squared νᵀ·S⁻¹·ν and ln det S; NaN without an update.
    nis: NDArray[np.float64]
    log_det_s: NDArray[np.float64]
    #: ``MODE_*`` per sample.
    mode: NDArray[np.float64]
    #: The filter's own standard deviation √P[0, 0], rad.
    sigma_filter_rad: NDArray[np.float64]


N_OUT = len(FilterOutputs._fields)
O_BETA = FilterOutputs._fields.index("beta_rad")
O_SIGMA = FilterOutputs._fields.index("sigma_rad")
O_YAW_RATE = FilterOutputs._fields.index("yaw_rate_radps")
O_STIFF_FRONT = FilterOutputs._fields.index("stiffness_front_npr")
O_STIFF_REAR = FilterOutputs._fields.index("stiffness_rear_npr")
O_INNOV_AY = FilterOutputs._fields.index("innovation_ay_mps2")
O_INNOV_YAW_RATE = FilterOutputs._fields.index("innovation_yaw_rate_radps")
O_NIS = FilterOutputs._fields.index("nis")
O_LOG_DET_S = FilterOutputs._fields.index("log_det_s")
O_MODE = FilterOutputs._fields.index("mode")
O_SIGMA_FILTER = FilterOutputs._fields.index("sigma_filter_rad")
#: The diagnostics ``Estimate.diagnostics`` carries (every output but β̂ and its σ).
DIAGNOSTICS = tuple(f for f in FilterOutputs._fields if f not in ("beta_rad", "sigma_rad"))


class LogInputs(NamedTuple):
    """The per-sample inputs of the compiled loop (contiguous float64 arrays of one length)."""

    #: Sample times, s.
    t_s: NDArray[np.float64]
    #: Front road-wheel angle, rad.
    delta_rad: NDArray[np.float64]
    #: Vehicle speed, m/s.
    speed_mps: NDArray[np.float64]
    #: Measurements: lateral acceleration (m/s²) and yaw rate (rad/s).
    ay_mps2: NDArray[np.float64]
    yaw_rate_radps: NDArray[np.float64]
    #: Kinematic side-slip angle β_kin(δ), rad.
    beta_kin_rad: NDArray[np.float64]
    #: 1.0 where the measurements may be used, 0.0 where they are gated.
    meas_ok: NDArray[np.float64]


N_IN = len(LogInputs._fields)
I_T = LogInputs._fields.index("t_s")
I_DELTA = LogInputs._fields.index("delta_rad")
I_SPEED = LogInputs._fields.index("speed_mps")
I_AY = LogInputs._fields.index("ay_mps2")
I_YAW_RATE = LogInputs._fields.index("yaw_rate_radps")
I_BETA_KIN = LogInputs._fields.index("beta_kin_rad")
I_MEAS_OK = LogInputs._fields.index("meas_ok")

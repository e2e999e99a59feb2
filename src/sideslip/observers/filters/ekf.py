"""``ekf-dbm``: EKF on the dynamic bicycle model with augmented cornering stiffness.

The classical baseline of the paper (Bou Ghosn et al., Section II-A and Tables II-IV, "DBM"):
G. Reina, A. Messina, "Vehicle dynamics estimation via augmented extended Kalman filtering",
Measurement 133 (2019) 383-395. The motion states of a single-track model are augmented with
the axle cornering stiffnesses (random walks), so that the filter adapts the tire model while
it estimates β from the lateral acceleration and the yaw rate. The model's equations, written
once: :mod:`.dbm_symbolic` (generated into :mod:`.dbm_generated`); the model as the filter
uses it (transition, noise, named parameters): :mod:`.models`; the vector layouts:
:mod:`.layout`; the filter's algebra: :mod:`.kalman`; the compiled loop: :mod:`.kernels`; the
parameter search of :meth:`~EKFDBMObserver.fit`: :mod:`.tuning`.

Inputs and why
--------------
* ``steer_angle_rad``: front road-wheel angle δ (rad).
* speed v from :func:`sideslip.signals.derived.vehicle_speed`: the mean of the **non-driven
  axle's** wheel speeds (free of drive slip; on the rear axle the left/right mean is exactly vx
  at the CoG), or the log's ``speed_mps`` channel where a log has no wheel speeds (the
  Stanford 250 LM export: there it is the INS vx, a reference-sensor quantity — stated in the
  recording's ``speed_source``).
* measurements ``ay_mps2`` and ``yaw_rate_radps``.

Low speed
---------
The model's 1/v terms blow up near standstill and the model is meaningless in reverse. Below
``v_kinematic_enter_mps`` (default 2.5 m/s) the filter switches to a kinematic prediction —
β = β_kin(δ) from :func:`sideslip.observers.kinematic.kinematic_sideslip` (paper eq. 1, the one
implementation) and r = the measured yaw rate — and returns to the EKF above
``v_kinematic_exit_mps`` (default 3.0 m/s): a hysteresis, so that noise on v near the threshold
does not toggle the mode. ``Estimate.diagnostics["mode"]`` holds the mode per sample (1 =
dynamic EKF, 0 = kinematic, 2 = initialised at this sample); ``Estimate.valid`` is True only in
the dynamic mode.

Tuning
------
By default the initial stiffnesses are the vehicle preset's; the noise parameters are generic
values for a car's in-car IMU (class constants ``DEFAULT_*``). :meth:`EKFDBMObserver.fit` tunes
the log-noise parameters and log-initial stiffness (and µ for the Pacejka tire) with
Nelder-Mead on the **training** recordings only, minimising the mean absolute error of β̂
against ``beta_ref_rad`` over :func:`~sideslip.signals.derived.usable_reference` samples
(``fit_objective="mae"``, default: the protocol's metric, so the baseline gets its best shot at
what it is scored on) or the innovation negative log-likelihood (``"nll"``: needs no reference
β). The validation recordings are only scored (before and after), and reported by
:meth:`describe`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...kernels.cache import refresh_kernel_cache
from ...signals.derived import sample_speed_getter, usable_reference, vehicle_speed
from ...signals.monitor import SPIKE, STUCK, input_faults
from ...signals.recording import Recording
from ...units import G_MPS2
from ...vehicle.presets import VehicleParams
from ..base import SPEED_NEED, Estimate, Observer, StepResult
from ..kinematic import kinematic_sideslip_for
from . import kernels as kn
from .layout import DIAGNOSTICS, FilterOutputs, LogInputs
from .models import DBM_LOOP, TIRE_CODES, DBMParams, DBMPrior, static_axle_loads
from .tuning import (
    FitPiece,
    mean_error,
    multistart_nelder_mead,
    search_key,
    spread_within_budget,
)

#: Input-monitor faults during which the filter falls back to the kinematic model (the IMU is
#: certainly wrong: stuck or spiking). The ay − v·r consistency flag is not among them: at the
#: limit ay − v·r = v·β̇ is large for real, and falling back there (tried) cost the EKF
#: accuracy on the simulated dynamic maneuver (the figure: docs/results.md, "Design choices
#: as measured"); that flag only marks the output invalid.
GATED_FAULTS = STUCK | SPIKE

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NoiseParams:
    """The tunable parameters of the filter (all SI; process noises are continuous-time).

    ``Q = Δt·diag(q_beta, q_yaw_rate, q_stiffness, q_stiffness)`` on the scaled state
    ``[β, r, Cf/Cf_nom, Cr/Cr_nom]`` (``Cf_nom``, ``Cr_nom``: the preset's stiffnesses), and
    ``R = diag(sigma_ay², sigma_yaw_rate²)``.
    """

    #: σ of the lateral-acceleration measurement, m/s².
    sigma_ay_mps2: float
    #: σ of the yaw-rate measurement, rad/s.
    sigma_yaw_rate_radps: float
    #: Random-walk intensity of β (model error of β̇), rad²/s.
    q_beta_rad2ps: float
    #: Random-walk intensity of r (model error of ṙ), rad²/s³.
    q_yaw_rate_rad2ps3: float
    #: Random-walk intensity of the relative stiffness, 1/s.
    q_stiffness_rel_ps: float
    #: Initial front axle cornering stiffness, N/rad.
    stiffness_front_npr: float
    #: Initial rear axle cornering stiffness, N/rad.
    stiffness_rear_npr: float
    #: Tire-road friction coefficient of the Pacejka tire (peak force µ·Fz).
    mu: float

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


class EKFDBMObserver(Observer):
    """EKF on the dynamic bicycle model, state ``[β, r, Cf, Cr]`` (Reina & Messina 2019).

    Parameters
    ----------
    vehicle:
        Mass, inertia, geometry and nominal cornering stiffnesses.
    tire:
        ``"linear"`` (``Fy = Cα·α``) or ``"pacejka"`` (``Fy = µFz·sin(C·atan(B·α))`` with
        ``B = Cα/(C·µFz)``) in the prediction and measurement model.
    stiffness:
        ``"axle"``: Cf and Cr are independent random walks. ``"scale"``: a single stiffness
        scale factor — the stiffness block of P0 and Q is rank one along ``[Cf_nom, Cr_nom]``,
        so every correction moves Cf and Cr by the same factor.
    pacejka_shape:
        Magic-formula shape factor C (dimensionless; 1.3 is the classical lateral value).
    v_kinematic_enter_mps, v_kinematic_exit_mps:
        Low-speed switch with hysteresis, m/s (see the module docstring).
    sigma_kinematic_rad:
        σ attached to β̂ in kinematic mode, rad (and the initial σ of β).
    sigma_stiffness0_rel:
        Initial σ of the stiffness states relative to the preset values (0 with
        ``q_stiffness_rel_ps = 0`` freezes the stiffness: the filter is then a linear KF).
    substeps:
        Explicit-Euler sub-steps of the prediction over one sample interval (the filter runs
        at the recording rate, one predict/update per sample; 0.02 s at 50 Hz). Default 4: on a
        simulated linear plant, 1 sub-step biases the stiffness estimates by 4-8 % through the
        Euler error of the fast lateral modes (eigenvalues ≈ −(Cf+Cr)/(m·v)); 4 bring it to
        ≤ 2 %.
    input_hold:
        Input over the interval ``[t_{k−1}, t_k]``: ``"mean"`` (default) uses
        ``(u_{k−1} + u_k)/2`` (first-order hold, second-order accurate for smooth steering);
        ``"zoh"`` holds ``u_{k−1}``. Both are causal: sample k brings ``u_k``.
    fit_objective:
        ``"mae"`` or ``"nll"`` (see the module docstring).
    fit_max_evals:
        Budget of filter runs for Nelder-Mead in :meth:`fit`, per start.
    fit_starts:
        Starting points of :meth:`fit` (default 3): the defaults, then ``fit_starts − 1``
        seeded random log-perturbations of them (each parameter ×/÷ up to 3); the start with
        the lowest *training* objective wins. On the ME227 training split five single starts
        ended between 2.32e-3 and 2.45e-3 rad training MAE: one start makes the baseline's
        number depend on where the simplex happened to begin.
    fit_max_samples:
        At most this many training samples are used per objective evaluation (whole training
        pieces are taken, evenly spread over the list), to bound the cost of ``fit``.
    fit_stiffness:
        Whether :meth:`fit` tunes the initial stiffnesses (and µ) with the noise (default) or
        the noise alone, the stiffnesses staying the vehicle's. Off where the training data are
        not the car: on a twin of randomised cars whose stiffnesses are drawn on purpose
        (``--pretrain sim``), a fitted stiffness is the cars' average, not the car's.
    noise:
        Overrides of :class:`NoiseParams` fields (e.g. ``{"sigma_ay_mps2": 0.3}``); what is not
        given comes from the defaults and the vehicle preset.
    """

    name = "ekf-dbm"
    needs_fit: ClassVar[bool] = False
    required_channels = ((("steer_angle_rad",),), (("ay_mps2",),), (("yaw_rate_radps",),),
                         SPEED_NEED)

    DEFAULT_SIGMA_AY_MPS2: ClassVar[float] = 0.5
    DEFAULT_SIGMA_YAW_RATE_RADPS: ClassVar[float] = 0.01
    DEFAULT_Q_BETA_RAD2PS: ClassVar[float] = 0.02**2
    DEFAULT_Q_YAW_RATE_RAD2PS3: ClassVar[float] = 0.1**2
    DEFAULT_Q_STIFFNESS_REL_PS: ClassVar[float] = 0.05**2
    #: Initial σ of the yaw rate, rad/s.
    P0_YAW_RATE_RADPS: ClassVar[float] = 0.02
    #: Stiffness states are kept within these multiples of the preset values.
    STIFFNESS_BOUNDS_REL: ClassVar[tuple[float, float]] = (0.05, 10.0)
    #: fit() searches the initial stiffnesses within the start value ×/÷ this factor.
    FIT_STIFFNESS_FACTOR: ClassVar[float] = 5.0
    #: A time step longer than this restarts the filter (a gap in the log), s.
    DT_MAX_S: ClassVar[float] = 0.5

    def __init__(self, vehicle: VehicleParams, *, tire: str = "linear", stiffness: str = "axle",
                 pacejka_shape: float = 1.3, v_kinematic_enter_mps: float = 2.5,
                 v_kinematic_exit_mps: float = 3.0, sigma_kinematic_rad: float = 0.02,
                 sigma_stiffness0_rel: float = 0.3, substeps: int = 4,
                 input_hold: str = "mean",
                 fit_objective: str = "mae", fit_max_evals: int = 600,
                 fit_max_samples: int = 200_000, fit_starts: int = 3,
                 fit_stiffness: bool = True,
                 noise: Mapping[str, float] | None = None) -> None:
        super().__init__(vehicle)
        if tire not in TIRE_CODES:
            raise ConfigError(f"ekf-dbm: tire must be one of {sorted(TIRE_CODES)}, got {tire!r}")
        if stiffness not in ("axle", "scale"):
            raise ConfigError(f"ekf-dbm: stiffness must be 'axle' or 'scale', got {stiffness!r}")
        if fit_objective not in ("mae", "nll"):
            raise ConfigError(f"ekf-dbm: fit_objective must be 'mae' or 'nll', "
                              f"got {fit_objective!r}")
        if not 0.0 < v_kinematic_enter_mps <= v_kinematic_exit_mps:
            raise ConfigError("ekf-dbm: need 0 < v_kinematic_enter_mps <= v_kinematic_exit_mps, "
                              f"got {v_kinematic_enter_mps} and {v_kinematic_exit_mps} m/s")
        if not (pacejka_shape > 1.0 and sigma_kinematic_rad > 0.0 and sigma_stiffness0_rel >= 0.0
                and fit_max_evals >= 0 and fit_max_samples > 0):
            raise ConfigError(f"ekf-dbm: pacejka_shape must be > 1 (got {pacejka_shape}), "
                              f"sigma_kinematic_rad > 0 (got {sigma_kinematic_rad}), "
                              f"sigma_stiffness0_rel >= 0 (got {sigma_stiffness0_rel}), "
                              f"fit_max_evals >= 0 (got {fit_max_evals}), fit_max_samples > 0 "
                              f"(got {fit_max_samples})")
        self.tire = tire
        self.stiffness = stiffness
        self.pacejka_shape = float(pacejka_shape)
        self.v_kinematic_enter_mps = float(v_kinematic_enter_mps)
        self.v_kinematic_exit_mps = float(v_kinematic_exit_mps)
        self.sigma_kinematic_rad = float(sigma_kinematic_rad)
        self.sigma_stiffness0_rel = float(sigma_stiffness0_rel)
        if not (isinstance(substeps, int) and 1 <= substeps <= 50):
            raise ConfigError(f"ekf-dbm: substeps must be an integer in 1..50, got {substeps!r}")
        self.substeps = substeps
        if input_hold not in ("mean", "zoh"):
            raise ConfigError(f"ekf-dbm: input_hold must be 'mean' or 'zoh', got {input_hold!r}")
        self.input_hold = input_hold
        self.fit_objective = fit_objective
        self.fit_max_evals = int(fit_max_evals)
        if not (isinstance(fit_starts, int) and fit_starts >= 1):
            raise ConfigError(f"ekf-dbm: fit_starts must be an integer >= 1, got {fit_starts!r}")
        self.fit_starts = fit_starts
        self.fit_max_samples = int(fit_max_samples)
        if not isinstance(fit_stiffness, bool):
            raise ConfigError(f"ekf-dbm: fit_stiffness must be true or false, got {fit_stiffness!r}")
        self.fit_stiffness = fit_stiffness
        self.noise_overrides = {k: float(v) for k, v in dict(noise or {}).items()}
        defaults = self.default_params()
        unknown = set(self.noise_overrides) - set(defaults.to_dict())
        if unknown:
            raise ConfigError(f"ekf-dbm: unknown noise parameter(s) {sorted(unknown)}; known: "
                              f"{sorted(defaults.to_dict())}")
        bad = {k: v for k, v in self.noise_overrides.items()
               if not (math.isfinite(v) and (v > 0 or (v == 0 and k == "q_stiffness_rel_ps")))}
        if bad:
            raise ConfigError(f"ekf-dbm: noise parameters must be positive and finite "
                              f"(q_stiffness_rel_ps may be 0: frozen stiffness), got {bad}")
        #: The parameters in use: defaults + overrides, replaced by :meth:`fit`.
        self.params: NoiseParams = replace(defaults, **self.noise_overrides)
        self.fit_info: dict[str, Any] = {}
        #: The compiled loop's parameter vector of :attr:`params` (:attr:`_prm`), packed on
        #: first use: :meth:`setup` runs compiled code, and a constructor only stores its
        #: configuration.
        self._packed: NDArray[np.float64] | None = None
        self._stream = kn.new_state()
        self._inp1, self._out1 = DBM_LOOP.step_buffers()

    # ------------------------------------------------------------ parameters
    def default_params(self) -> NoiseParams:
        """Defaults: generic IMU noise, the preset's stiffnesses and friction coefficient."""
        v = self.vehicle
        return NoiseParams(
            sigma_ay_mps2=self.DEFAULT_SIGMA_AY_MPS2,
            sigma_yaw_rate_radps=self.DEFAULT_SIGMA_YAW_RATE_RADPS,
            q_beta_rad2ps=self.DEFAULT_Q_BETA_RAD2PS,
            q_yaw_rate_rad2ps3=self.DEFAULT_Q_YAW_RATE_RAD2PS3,
            q_stiffness_rel_ps=self.DEFAULT_Q_STIFFNESS_REL_PS,
            stiffness_front_npr=v.cornering_stiffness_front_npr,
            stiffness_rear_npr=v.cornering_stiffness_rear_npr,
            mu=v.mu_nominal,
        )

    def setup(self, params: NoiseParams | None = None) -> kn.EKFSetup[DBMParams, DBMPrior]:
        """The filter's description with ``params`` (default: those in use): the model, its
        prior and the loop settings, as the compiled loop receives them (packed)."""
        p = params or self.params
        v = self.vehicle
        fzf, fzr = static_axle_loads(v.mass_kg, v.lf_m, v.lr_m, G_MPS2)
        cfn, crn = v.cornering_stiffness_front_npr, v.cornering_stiffness_rear_npr
        c_min, c_max = self.STIFFNESS_BOUNDS_REL
        model = DBMParams(
            mass_kg=v.mass_kg, yaw_inertia_kgm2=v.yaw_inertia_kgm2, lf_m=v.lf_m, lr_m=v.lr_m,
            stiffness_front_nom_npr=cfn, stiffness_rear_nom_npr=crn,
            peak_front_n=p.mu * fzf, peak_rear_n=p.mu * fzr, pacejka_shape=self.pacejka_shape,
            tire=TIRE_CODES[self.tire], substeps=self.substeps,
            q_beta_rad2ps=p.q_beta_rad2ps, q_yaw_rate_rad2ps3=p.q_yaw_rate_rad2ps3,
            q_stiffness_rel_ps=p.q_stiffness_rel_ps, stiffness_tied=self.stiffness == "scale",
            var_ay_m2ps4=p.sigma_ay_mps2**2, var_yaw_rate_rad2ps2=p.sigma_yaw_rate_radps**2,
            stiffness_min_rel=c_min, stiffness_max_rel=c_max)
        c0_front = p.stiffness_front_npr / cfn
        prior = DBMPrior(
            stiffness_front_rel=c0_front,
            # one factor: start on the preset's Cf/Cr ratio
            stiffness_rear_rel=c0_front if self.stiffness == "scale"
            else p.stiffness_rear_npr / crn,
            var_beta_rad2=self.sigma_kinematic_rad**2,
            var_yaw_rate_rad2ps2=self.P0_YAW_RATE_RADPS**2,
            var_stiffness_rel=self.sigma_stiffness0_rel**2)
        loop = kn.LoopConfig(
            v_enter_mps=self.v_kinematic_enter_mps, v_exit_mps=self.v_kinematic_exit_mps,
            sigma_kinematic_rad=self.sigma_kinematic_rad, dt_max_s=self.DT_MAX_S,
            input_mean_hold=self.input_hold == "mean")
        return kn.EKFSetup(model, prior, loop)

    def set_params(self, params: NoiseParams) -> None:
        """Use ``params`` from now on (what :meth:`fit` does with the tuned values)."""
        self.params = params
        self._packed = kn.pack(self.setup(params))

    @property
    def _prm(self) -> NDArray[np.float64]:
        """The packed :meth:`setup` of :attr:`params`, as the compiled loop takes it."""
        if self._packed is None:
            self._packed = kn.pack(self.setup(self.params))
        return self._packed

    # ------------------------------------------------------------ estimation
    def input_channels(self) -> tuple[str, ...]:
        """Channels always read; the speed comes from wheel speeds or ``speed_mps``."""
        return ("steer_angle_rad", "ay_mps2", "yaw_rate_radps")

    def _inputs(self, rec: Recording, faults: NDArray[np.int32]) -> LogInputs:
        """The loop's inputs; the measurements are gated where ``faults`` has a
        :data:`GATED_FAULTS` bit."""
        rec.require(*self.input_channels())
        d = np.ascontiguousarray(rec["steer_angle_rad"], dtype=np.float64)
        return LogInputs(
            np.ascontiguousarray(rec.t_s, dtype=np.float64), d,
            np.ascontiguousarray(vehicle_speed(rec, self.vehicle), dtype=np.float64),
            np.ascontiguousarray(rec["ay_mps2"], dtype=np.float64),
            np.ascontiguousarray(rec["yaw_rate_radps"], dtype=np.float64),
            np.ascontiguousarray(kinematic_sideslip_for(self.vehicle, d), dtype=np.float64),
            ((faults & GATED_FAULTS) == 0).astype(np.float64))

    def filter_outputs(self, recording: Recording,
                       faults: NDArray[np.int32] | None = None) -> FilterOutputs:
        """The filter's per-sample outputs over ``recording`` (:class:`~.layout.FilterOutputs`:
        β̂, its σ, r̂, stiffnesses, innovations, NIS, mode) with the input monitor's bits
        ``faults`` (None: none); what :meth:`estimate` reports, for observers that build on
        the filter."""
        refresh_kernel_cache()
        self._check_fitted()
        bits = np.zeros(len(recording), dtype=np.int32) if faults is None else faults
        return DBM_LOOP.run(self._inputs(recording, bits), self._prm)  # rows of a fresh array

    def filter_step(self, sample: Mapping[str, float], faults: int = 0) -> NDArray[np.float64]:
        """One streaming sample of the filter: its outputs as one row in the order of
        :class:`~.layout.FilterOutputs` (a view, overwritten by the next step; :meth:`reset`
        starts a drive). The same numbers as :meth:`filter_outputs`."""
        if not self._streaming:
            self.reset()
        self._step(sample, faults)
        return self._out1[:, 0]

    def _estimate(self, recording: Recording, faults: NDArray[np.int32]) -> Estimate:
        out = DBM_LOOP.run(self._inputs(recording, faults), self._prm)  # rows of a fresh array
        valid = (out.mode == kn.MODE_DYNAMIC) & np.isfinite(out.beta_rad)
        diag = {k: getattr(out, k) for k in DIAGNOSTICS}
        return Estimate(recording.t_s, out.beta_rad, out.sigma_rad, valid, diag,
                        observer=self.name)

    def _reset(self) -> None:
        self._stream = kn.new_state()
        self._speed: Callable[[Mapping[str, float]], float] | None = None

    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        if self._speed is None:
            self._speed = sample_speed_getter(sample, self.vehicle)
        b, sigma, mode = DBM_LOOP.ekf_step(
            float(sample["t_s"]), float(sample["steer_angle_rad"]), self._speed(sample),
            float(sample["ay_mps2"]), float(sample["yaw_rate_radps"]),
            0.0 if faults & GATED_FAULTS else 1.0, self._prm, self._stream,
            self._inp1, self._out1)
        return StepResult(b, sigma, mode == kn.MODE_DYNAMIC and math.isfinite(b))

    # ------------------------------------------------------------ tuning
    def _tuned_names(self) -> list[str]:
        names = ["sigma_ay_mps2", "sigma_yaw_rate_radps", "q_beta_rad2ps", "q_yaw_rate_rad2ps3",
                 "q_stiffness_rel_ps"]
        if not self.fit_stiffness:
            return names
        names.append("stiffness_front_npr")
        if self.stiffness == "axle":
            names.append("stiffness_rear_npr")
        if self.tire == "pacejka":
            names.append("mu")
        return names

    def _params_from_theta(self, base: NoiseParams, names: Sequence[str],
                           theta: FloatArray) -> NoiseParams:
        vals = {n: float(math.exp(t)) for n, t in zip(names, theta, strict=True)}
        if self.stiffness == "scale" and "stiffness_front_npr" in vals:  # one factor, both axles
            vals["stiffness_rear_npr"] = (vals["stiffness_front_npr"]
                                          / self.vehicle.cornering_stiffness_front_npr
                                          * self.vehicle.cornering_stiffness_rear_npr)
        return replace(base, **vals)

    def _piece(self, rec: Recording, objective: str) -> FitPiece:
        """``rec`` prepared once for any number of filter runs: inputs with the input
        monitor's gate, and the samples scored (usable reference for ``"mae"``, all for
        ``"nll"``)."""
        inputs = self._inputs(rec, input_faults(self.vehicle, rec, self.monitor_thresholds))
        if objective == "mae":
            return FitPiece(inputs, usable_reference(rec, vehicle=self.vehicle),
                          np.asarray(rec["beta_ref_rad"]))
        return FitPiece(inputs, np.ones(len(rec), dtype=bool), None)

    def _fit_data(self, recs: Sequence[Recording]) -> list[FitPiece]:
        """The pieces used for tuning (whole recordings, at most fit_max_samples)."""
        usable = [r for r in recs if len(r) >= 2]
        picked = spread_within_budget([len(r) for r in usable], self.fit_max_samples)
        pieces = [self._piece(usable[i], self.fit_objective) for i in picked]
        return [pc for pc in pieces if pc.mask.any()]

    def _scoring_pieces(self, recs: Sequence[Recording]) -> list[FitPiece]:
        """The recordings of ``recs`` with a reference β, prepared for scoring."""
        return [self._piece(r, "mae") for r in recs if len(r) >= 2 and "beta_ref_rad" in r]

    def score_mae_rad(self, recs: Sequence[Recording], params: NoiseParams | None = None) -> float:
        """MAE of β̂ against ``beta_ref_rad`` over usable samples of ``recs``, rad."""
        return mean_error(self._scoring_pieces(recs), kn.pack(self.setup(params)))

    def _fit(self, train: Sequence[Recording],
             validation: Sequence[Recording] | None = None) -> None:
        """Tune log-noise parameters and log-initial stiffness on ``train`` (Nelder-Mead from
        ``fit_starts`` starting points, the best training objective kept).

        Parameters not tuned: the mode thresholds and σ_kin (configuration). User overrides
        given as ``noise=`` are starting points like the defaults. ``validation`` is only
        scored. With ``fit_max_evals=0`` nothing is tuned.
        """
        t0 = time.perf_counter()
        start = replace(self.default_params(), **self.noise_overrides)
        # a parameter the user set to 0 (frozen stiffness) stays 0: log-scale cannot move it
        names = [n for n in self._tuned_names() if getattr(start, n) > 0]
        data = self._fit_data(train) if self.fit_max_evals else []
        if self.fit_max_evals == 0 or not data:
            self.set_params(start)
            self.fit_info = {"tuned": False, "reason": "fit_max_evals=0" if data else
                             "no training samples with a usable reference"}
            return
        theta0 = np.log([getattr(start, n) for n in names])
        # bounds: noise within 1e-3..1e3 × the start, stiffness ×/÷ FIT_STIFFNESS_FACTOR, µ 0.3..2
        lo, hi = theta0 - math.log(1e3), theta0 + math.log(1e3)
        for i, n in enumerate(names):
            if n.startswith("stiffness"):
                f = math.log(self.FIT_STIFFNESS_FACTOR)
                lo[i], hi[i] = theta0[i] - f, theta0[i] + f
            elif n == "mu":
                lo[i], hi[i] = math.log(0.3), math.log(2.0)

        def obj(theta: FloatArray) -> float:
            p = self._params_from_theta(start, names, np.clip(theta, lo, hi))
            err = mean_error(data, kn.pack(self.setup(p)))
            return err if math.isfinite(err) else float("inf")

        # the extra starts are seeded: fit() is reproducible, hence memoised (tuning's memo)
        context = {"config": {k: v for k, v in self.get_config().items() if k != "fit_starts"},
                   "vehicle": repr(self.vehicle), "names": names, "seed": 0}
        key = search_key(data, context, kn.pack(self.setup(start)), theta0)
        found = multistart_nelder_mead(obj, theta0, obj(theta0), lo, hi,
                                       starts=self.fit_starts, max_evals=self.fit_max_evals,
                                       seed=0, memo_key=key)
        tuned = self._params_from_theta(start, names, np.clip(found.theta, lo, hi))
        self.set_params(tuned)
        info: dict[str, Any] = {
            "tuned": True, "objective": self.fit_objective, "optimizer": "Nelder-Mead (log-scale)",
            "tuned_parameters": names, "n_evaluations": found.n_evaluations,
            "n_train_pieces": len(data),
            "n_train_samples": int(sum(len(pc.inputs.t_s) for pc in data)),
            "objective_start": found.objective_start, "objective_tuned": found.objective,
            "objective_per_start": found.objective_per_start,
            "fit_s": time.perf_counter() - t0,
        }
        if validation:
            val = self._scoring_pieces(validation)
            info["validation_mae_mrad_start"] = 1e3 * mean_error(
                val, kn.pack(self.setup(start)))
            info["validation_mae_mrad_tuned"] = 1e3 * mean_error(
                val, kn.pack(self.setup(tuned)))
        self.fit_info = info

    # ------------------------------------------------------------ description and persistence
    def _describe(self) -> dict[str, Any]:
        """The configuration and the parameters in use (tuned or default), JSON-able."""
        return {"observer": self.name, "config": self.get_config(),
                "params": self.params.to_dict(), "fit": dict(self.fit_info)}

    def get_config(self) -> dict[str, Any]:
        return {"tire": self.tire, "stiffness": self.stiffness,
                "pacejka_shape": self.pacejka_shape,
                "v_kinematic_enter_mps": self.v_kinematic_enter_mps,
                "v_kinematic_exit_mps": self.v_kinematic_exit_mps,
                "sigma_kinematic_rad": self.sigma_kinematic_rad,
                "sigma_stiffness0_rel": self.sigma_stiffness0_rel, "substeps": self.substeps,
                "input_hold": self.input_hold,
                "fit_objective": self.fit_objective, "fit_max_evals": self.fit_max_evals,
                "fit_max_samples": self.fit_max_samples, "fit_starts": self.fit_starts,
                "fit_stiffness": self.fit_stiffness, "noise": dict(self.noise_overrides)}

    def _get_state(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        p = self.params.to_dict()
        names = sorted(p)
        return ({"params": np.array([p[n] for n in names], dtype=np.float64)},
                {"param_names": names, "fit": self.fit_info})

    def _set_state(self, arrays: dict[str, NDArray[Any]], info: dict[str, Any]) -> None:
        names = list(info["param_names"])
        vals = np.asarray(arrays["params"], dtype=np.float64)
        self.set_params(replace(self.params, **{n: float(v)
                                                for n, v in zip(names, vals, strict=True)}))
        self.fit_info = dict(info.get("fit", {}))

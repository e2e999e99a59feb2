"""The observer interface that every side-slip estimator implements.

* configured at construction (constructors only store configuration, scikit-learn style);
* ``fit(train, validation=None)`` learns from training recordings (a no-op for physics
  observers that need nothing), then calibrates σ on held-out residuals
  (:class:`~.uncertainty.SigmaCalibration`, which reaches the observer through this public
  interface only);
* ``estimate(recording, faults=None) -> Estimate``: β̂ per sample, its σ (the observer's own
  physics σ through its σ model; see :mod:`.uncertainty`), validity, diagnostics;
* streaming ``reset()`` / ``step(sample, faults=0) -> StepResult`` giving the same numbers as
  ``estimate`` (tested for every observer);
* ``save(path)``: an artifact with arrays + config, never a pickle (read back by
  :func:`sideslip.observers.load_observer`).

``estimate`` and ``step`` here are the observer's own computation. ``faults`` are the input
monitor's bits (:mod:`sideslip.signals.monitor`) per sample, zeros when nobody monitors the
inputs; an observer may act on them (the EKF falls back to its kinematic model). The input
monitor itself, the validity it implies and the skipping of non-finite samples are added by
:class:`sideslip.observers.Monitored`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Self

import numpy as np
from numpy.typing import NDArray

from ..artifacts import Artifact, save_artifact
from ..errors import ArtifactError, ChannelMissingError, NotFittedError
from ..kernels.cache import refresh_kernel_cache
from ..signals.derived import sample_speed_getter, usable_reference, vehicle_speed
from ..signals.monitor import ALL_FAULTS, estimable_rows, input_faults, read_channels
from ..signals.monitor_fit import fit_thresholds
from ..signals.recording import Recording
from ..signals.redundancy import UNFITTED, MonitorThresholds
from ..signals.schema import WHEEL_SPEEDS
from ..vehicle.presets import VehicleParams
from .uncertainty import SIGMA_CALIBRATION, CalibratedSigma, Residuals, SigmaModel

FloatArray = NDArray[np.float64]

#: The need for a vehicle speed: the four wheel speeds, or ``speed_mps``.
SPEED_NEED: tuple[tuple[str, ...], ...] = (WHEEL_SPEEDS, ("speed_mps",))


class StepResult(NamedTuple):
    """One streaming output."""

    beta_rad: float
    sigma_rad: float = float("nan")
    valid: bool = True


@dataclass(frozen=True, eq=False)
class Estimate:
    """Batch output of an observer over one recording."""

    t_s: FloatArray
    beta_rad: FloatArray
    sigma_rad: FloatArray | None = None
    #: Per-sample validity: False where the observer knows its output is not to be trusted
    #: (input outside its envelope, filter in a fallback mode, sensor fault suspected…).
    valid: NDArray[np.bool_] | None = None
    diagnostics: Mapping[str, FloatArray] = field(default_factory=dict)
    observer: str = ""

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        if self.beta_rad.shape != (n,):
            raise ValueError(f"beta_rad has shape {self.beta_rad.shape}, expected ({n},)")
        if self.valid is None:
            object.__setattr__(self, "valid", np.ones(n, dtype=bool))

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def _no_speed(sample: Mapping[str, float]) -> float:
    return math.nan


def not_fitted_error(name: str) -> NotFittedError:
    """The error of using observer ``name`` before it was fitted."""
    return NotFittedError(f"observer {name!r} must be fitted (trained) before use; call "
                          "fit(train_recordings) or load a trained artifact")


class Observer(ABC):
    """Base class of every observer. Subclasses set ``name`` and implement the hooks
    :meth:`_estimate`, :meth:`_step` and :meth:`_reset`."""

    name: ClassVar[str] = "observer"
    #: Whether :meth:`estimate` needs a prior :meth:`fit`.
    needs_fit: ClassVar[bool] = False
    #: Input-monitor bits that make this observer's output invalid (see
    #: :mod:`sideslip.signals.monitor`); subclasses that read fewer inputs narrow it.
    monitor_bits: ClassVar[int] = ALL_FAULTS
    #: Whether the monitored observer reads substitutes for flagged inputs (what the other
    #: channels imply, :mod:`sideslip.signals.substitute`, done by
    #: :class:`~sideslip.observers.monitoring.Monitored`): True for the learned observers, which
    #: a flagged input leaves outside their training; a filter has its own fault handling.
    substitutes_inputs: ClassVar[bool] = False
    #: What a log must hold for this observer to run: one entry per need, each a tuple of
    #: alternatives (channel sets, any one of which will do), e.g. :data:`SPEED_NEED`.
    required_channels: ClassVar[tuple[tuple[tuple[str, ...], ...], ...]] = ()
    # The two facts σ's calibration (:class:`~.uncertainty.SigmaCalibration`) reads: facts of
    # how the observer fits, declared by its class as needs_fit is (pretrain reads
    # learns_from_data too), not a policy of σ's.
    #: Whether σ is calibrated on the training recordings as well as on the validation ones:
    #: True for observers that fit a handful of parameters (their training residuals are as
    #: honest as held-out ones), False for learned ones (validation residuals only).
    sigma_calibration_uses_train: ClassVar[bool] = True
    #: Whether :meth:`fit` learns anything from the training recordings (False: their
    #: residuals are as held out as the validation ones).
    learns_from_data: ClassVar[bool] = True

    def __init__(self, vehicle: VehicleParams) -> None:
        # configuration only: numba's cache is refreshed by the entry points that compute
        # (fit, held_out_residuals, estimate, reset, from_artifact; kernels.cache)
        self.vehicle = vehicle
        self._fitted = not self.needs_fit
        #: Whether :meth:`reset` started a stream (the first :meth:`step` starts one if not).
        self._streaming = False
        #: How the loaded artifact was trained (data, split); empty for a fresh observer.
        self.training_info: dict[str, Any] = {}
        #: σ of β̂ (:mod:`.uncertainty`): the observer's own σ until :meth:`fit` calibrates it.
        self.sigma_model = SigmaModel.uncalibrated()
        self._sigma_note = "not calibrated (nothing fitted)"
        #: The input monitor's fitted part (:mod:`sideslip.signals.redundancy`): set by
        #: :meth:`fit` from the training drives, stored in the artifact, read by
        #: :class:`~.monitoring.Monitored` in batch and streaming alike.
        self.monitor_thresholds: MonitorThresholds = UNFITTED
        self._sigma_speed: Callable[[Mapping[str, float]], float] | None = None

    # ------------------------------------------------------------ learning
    def fit(self, train: Sequence[Recording],
            validation: Sequence[Recording] | None = None, *, calibrate: bool = True,
            monitor_thresholds: MonitorThresholds | None = None) -> Self:
        """Learn from ``train`` (:meth:`_fit`; ``validation`` is held out), then calibrate σ
        (:data:`~.uncertainty.SIGMA_CALIBRATION`, a :class:`~.uncertainty.SigmaCalibration`:
        which residuals, out-of-fold copies where the validation part is short;
        ``calibrate=False``: not, for an observer used inside another one whose σ nobody
        reads, or a copy σ's calibration fits).

        First of all the input monitor's limits are fitted on ``train`` and ``validation``
        (:func:`~sideslip.signals.monitor_fit.fit_thresholds`: clean drives), so that the
        observer learns from the drives as it will see them; ``monitor_thresholds`` given:
        those instead (an out-of-fold copy keeps the limits of all the training drives)."""
        refresh_kernel_cache()  # once per process, before any compiled call of an observer
        self.monitor_thresholds = (
            fit_thresholds([*train, *(validation or ())], self.vehicle)
            if monitor_thresholds is None else monitor_thresholds)
        self._fit(train, validation)
        self._fitted = True
        if not calibrate:
            self._sigma_note = "not calibrated (fitted with calibrate=False)"
            return self
        return self.set_sigma(SIGMA_CALIBRATION.calibrate(self, train, validation))

    def set_sigma(self, calibrated: CalibratedSigma) -> Self:
        """Take the outcome of a σ calibration (:class:`~.uncertainty.SigmaCalibration`):
        its model (none fitted: the σ model stays as it is) and its note."""
        self._check_fitted()
        if calibrated.model is not None:
            self.sigma_model = calibrated.model
        self._sigma_note = calibrated.note
        return self

    def adopt_sigma(self, other: Observer, why: str) -> Self:
        """Take ``other``'s σ model (an observer fine-tuned where no reference can calibrate
        its own keeps that of the model it started from); ``why`` is said in its note."""
        self.sigma_model = other.sigma_model
        self._sigma_note = f"{other._sigma_note} ({why})"
        return self

    def held_out_residuals(self, recordings: Sequence[Recording]) -> list[Residuals]:
        """This fitted observer's residuals on ``recordings`` (each that has a reference), as
        σ's calibration reads them (:class:`~.uncertainty.SigmaCalibration`: held-out ones for
        the scale, a handful-of-parameters observer's training ones for the shape); small
        (four floats per sample), so a data set larger than memory gives them drive by
        drive."""
        refresh_kernel_cache()
        self._check_fitted()
        return [x for r in recordings if (x := self._residuals(r)) is not None]

    def out_of_fold_copies(self) -> Sequence[tuple[Observer, Sequence[Recording]]]:
        """Copies of this observer that its own fit made, each fitted without some training
        pieces, with the pieces it did not see: σ's out-of-fold residuals reuse them
        (:meth:`~.uncertainty.SigmaCalibration.out_of_fold`). Default: none (σ's calibration
        fits its own copies)."""
        return ()

    def _fit(self, train: Sequence[Recording],  # noqa: B027
             validation: Sequence[Recording] | None) -> None:
        """Learn from ``train``. Default: nothing to learn."""

    def _residuals(self, rec: Recording) -> Residuals | None:
        """β̂ − β_ref on the usable-reference samples of ``rec``, estimated as the monitored
        observer estimates them (samples with a non-finite input skipped), with the σ model's
        state there; None without a reference or samples."""
        if "beta_ref_rad" not in rec or len(rec) < 2:
            return None
        sub, flags = self._monitored_view(rec)
        if len(sub) < 2:
            return None
        raw = self._estimate(sub, flags)
        m = usable_reference(sub, vehicle=self.vehicle) & np.isfinite(raw.beta_rad)
        ay, v = self._sigma_state(sub)
        return Residuals((raw.beta_rad - sub["beta_ref_rad"])[m], ay[m], v[m],
                          None if raw.sigma_rad is None else raw.sigma_rad[m])

    def _monitored_view(self, recording: Recording) -> tuple[Recording, NDArray[np.int32]]:
        """``recording`` as :class:`~.monitoring.Monitored` gives it to this observer: the
        samples it is given (:func:`~sideslip.signals.monitor.estimable_rows`), with the input
        monitor's bits on them."""
        flags = input_faults(self.vehicle, recording, self.monitor_thresholds)
        keep = estimable_rows(flags, recording,
                              read_channels(self.input_channels(), recording.names))
        return (recording, flags) if keep.all() else (recording.select(keep), flags[keep])

    def _sigma_state(self, recording: Recording) -> tuple[FloatArray, FloatArray]:
        """(ay, speed) per sample for σ: the measured ay (0 where the log has none) and
        :func:`~sideslip.signals.derived.vehicle_speed` (NaN where the log has no speed)."""
        n = len(recording)
        ay = (np.asarray(recording["ay_mps2"], dtype=np.float64) if "ay_mps2" in recording
              else np.zeros(n))
        try:
            v = vehicle_speed(recording, self.vehicle)
        except ChannelMissingError:
            v = np.full(n, np.nan)
        return ay, v

    def _sample_sigma_state(self, sample: Mapping[str, float]) -> tuple[float, float]:
        """:meth:`_sigma_state` of one streaming sample."""
        if self._sigma_speed is None:
            try:
                self._sigma_speed = sample_speed_getter(sample, self.vehicle)
            except ChannelMissingError:
                self._sigma_speed = _no_speed
        return float(sample.get("ay_mps2", 0.0)), self._sigma_speed(sample)

    @property
    def is_fitted(self) -> bool:
        return self._fitted

    def _check_fitted(self) -> None:
        if not self._fitted:
            raise not_fitted_error(self.name)

    # ------------------------------------------------------------ estimation
    def estimate(self, recording: Recording,
                 faults: NDArray[np.int32] | None = None) -> Estimate:
        """β̂ over a whole recording. ``faults``: the input monitor's bits per sample (None:
        no monitor, all zeros)."""
        refresh_kernel_cache()
        self._check_fitted()
        bits = np.zeros(len(recording), dtype=np.int32) if faults is None else faults
        est = self._estimate(recording, bits)
        if est.sigma_rad is None and self.sigma_model.uses_own_sigma:
            return est  # no σ of its own and none calibrated
        ay, v = self._sigma_state(recording)
        diags = dict(est.diagnostics)
        if est.sigma_rad is not None:
            diags["sigma_own_rad"] = est.sigma_rad
        return Estimate(est.t_s, est.beta_rad, self.sigma_model.sigma(ay, v, est.sigma_rad),
                        est.valid, diags, est.observer)

    def reset(self) -> None:
        """Reset the streaming state to the start of a drive (the first :meth:`step` does)."""
        refresh_kernel_cache()
        self._streaming = True
        self._sigma_speed = None
        self._reset()

    def step(self, sample: Mapping[str, float], faults: int = 0) -> StepResult:
        """Process one sample (``{channel: value}`` incl. ``t_s``, finite inputs) with the
        input monitor's bits ``faults``; return β̂ at that time."""
        if not self._fitted:
            self._check_fitted()
        if not self._streaming:
            self.reset()
        out = self._step(sample, faults)
        if self.sigma_model.uses_own_sigma and out.sigma_rad != out.sigma_rad:
            return out  # no σ of its own and none calibrated
        ay, v = self._sample_sigma_state(sample)
        return StepResult(out.beta_rad, self.sigma_model.sigma_one(ay, v, out.sigma_rad),
                          out.valid)

    @abstractmethod
    def _estimate(self, recording: Recording, faults: NDArray[np.int32]) -> Estimate:
        """The observer's own batch estimate (vectorised where it allows it)."""

    @abstractmethod
    def _reset(self) -> None:
        """Reset the observer's own streaming state."""

    @abstractmethod
    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        """The observer's own streaming step (inputs are finite here)."""

    # ------------------------------------------------------------ description and persistence
    def input_channels(self) -> tuple[str, ...]:
        """Channels this observer reads (stored in artifacts)."""
        return ()

    def get_config(self) -> dict[str, Any]:
        """JSON-serialisable constructor arguments (besides the vehicle)."""
        return {}

    def describe(self) -> dict[str, Any]:
        """A JSON-able summary of the configuration, of what was fitted (:meth:`_describe`)
        and of the σ model."""
        return {**self._describe(), "sigma": {**self.sigma_model.to_dict(),
                                              "note": self._sigma_note},
                "monitor": self.monitor_thresholds.to_dict()}

    def _describe(self) -> dict[str, Any]:
        """The observer's own summary (default: nothing)."""
        return {}

    def _get_state(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Fitted arrays and JSON info to persist. Default: nothing fitted."""
        return {}, {}

    def _set_state(self, arrays: dict[str, NDArray[Any]], info: dict[str, Any]) -> None:  # noqa: B027
        """Restore what :meth:`_get_state` returned (default: nothing to restore)."""

    def save(self, path: str | Path, *, training: dict[str, Any] | None = None) -> Path:
        """Write an artifact; ``training`` (data, split, timings) is stored beside the state."""
        self._check_fitted()
        arrays, info = self._get_state()
        info = {**info, "sigma": {**self.sigma_model.to_dict(), "note": self._sigma_note},
                "monitor": self.monitor_thresholds.to_dict()}
        if training is not None:
            info = {**info, "training": training}
        return save_artifact(path, observer=self.name, config=self.get_config(),
                             vehicle=self.vehicle.to_dict(), channels=list(self.input_channels()),
                             arrays=arrays, info=info)

    @classmethod
    def from_artifact(cls, art: Artifact, origin: str) -> Self:
        """Rebuild a fitted observer from an artifact written by :meth:`save` (``origin``:
        where it was read from, for messages)."""
        refresh_kernel_cache()  # before _set_state, which may compile
        try:
            vehicle = VehicleParams.from_dict(art.vehicle, origin=origin)
            obs = cls(vehicle, **art.config)
        except (TypeError, ValueError) as e:
            raise ArtifactError(f"{origin}: artifact configuration does not fit observer "
                                f"{art.observer!r}: {e}") from None
        obs._set_state(art.arrays, {k: v for k, v in art.info.items()
                                    if k not in ("training", "sigma", "monitor")})
        obs._fitted = True
        if "sigma" in art.info:
            obs.sigma_model = SigmaModel.from_dict(art.info["sigma"], origin)
            obs._sigma_note = str(art.info["sigma"].get("note", ""))
        else:
            obs._sigma_note = "not calibrated (the artifact has no σ model: retrain for one)"
        obs.training_info = dict(art.info.get("training", {}))
        # an artifact written before the monitor was fitted: the unfitted monitor, as then
        if "monitor" in art.info:
            obs.monitor_thresholds = MonitorThresholds.from_dict(art.info["monitor"],
                                                                 f"{origin}: monitor")
        if tuple(art.channels) != tuple(obs.input_channels()):
            raise ArtifactError(f"{origin}: artifact channels {art.channels} do not match the "
                                f"observer's {list(obs.input_channels())}")
        return obs


def check_compatible(obs: Observer, recording: Recording, *,
                     vehicle_strict: bool = True) -> None:
    """Fail clearly when a trained observer is used on data it was not built for.

    The recording must hold the observer's input channels. With ``vehicle_strict`` its vehicle
    must have the observer's vehicle parameters (:meth:`VehicleParams.parameter_differences`:
    names and citations do not count, so a model of a car's TOML file fits every drive
    recorded with a file of the same parameters); a vehicle whose parameters the recording
    does not carry (neither a preset nor a vehicle file) must at least have the same name.
    """
    recording.require(*obs.input_channels())
    meta = recording.meta
    if not vehicle_strict or not meta.vehicle:
        return
    rec_vehicle = meta.vehicle_parameters()
    if rec_vehicle is None:
        if meta.vehicle != obs.vehicle.name:
            raise ArtifactError(
                f"{meta.name}: recorded with vehicle {meta.vehicle!r} (no preset of that name "
                f"and no parameters in the recording), but the observer was built for "
                f"{obs.vehicle.name!r}; read the log with the vehicle's TOML file (mapping "
                "[log].vehicle or --vehicle FILE.toml) or pass the right model")
        return
    diffs = obs.vehicle.parameter_differences(rec_vehicle)
    if diffs:
        shown = "; ".join(diffs[:5]) + (f"; and {len(diffs) - 5} more" if len(diffs) > 5 else "")
        raise ArtifactError(
            f"{meta.name}: recorded with vehicle {rec_vehicle.name!r}, whose parameters differ "
            f"from those the observer was built with ({obs.vehicle.name!r}; observer != "
            f"recording): {shown}. Retrain on this vehicle or pass the right model")

"""The shared input monitor around any observer: validity, non-finite samples, hold-last.

:class:`Monitored` wraps anything that estimates and steps like an
:class:`~sideslip.observers.Observer` (a Python observer, the ONNX runtime) and adds, in batch
and streaming alike:

* the input monitor (:mod:`sideslip.signals.monitor`), with the limits fitted with the
  observer (its ``monitor_thresholds``): its fault bits per sample are passed
  to the wrapped observer as ``faults`` and returned in ``diagnostics["input_faults"]``
  (plus :data:`~sideslip.signals.monitor.FILLED` on samples a reader interpolated, batch
  only);
* validity: a sample is invalid where the observer says so or where a fault bit of its
  ``monitor_bits`` is set;
* non-finite inputs: a sample with a non-finite input is not given to the observer (its state
  does not advance over it); it holds the last estimate (0 before the first), σ NaN, invalid.
  So batch and streaming agree, and a log with dropouts is still estimated in batch;
* graceful degradation, for an observer whose ``substitutes_inputs`` is true (the learned
  ones, and an ONNX file exported from one: metadata ``degradation``): while a bit names the
  faulty channel, the observer reads what the other channels imply instead
  (:mod:`sideslip.signals.substitute`: a dropped or frozen wheel from its partner and the
  gyro, a biased gyro less the bias the wheel speeds see, δ less the offset the steering
  check sees), batch and streaming alike; ``diagnostics["substituted_inputs"]`` holds the
  substituted channels' bits (``SUB_*``), and σ on every flagged sample is widened by
  :data:`FLAGGED_SIGMA_FACTOR` (the substitute's error, or the suspect input's). The sample
  stays invalid (its fault bit is still set): the estimate holds, it is not vouched for.

:func:`stream` runs ``reset`` + ``step`` over every sample of a recording.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, Self

import numpy as np
from numpy.typing import NDArray

from ..errors import TimeBaseError
from ..kernels.cache import refresh_kernel_cache
from ..signals.calibration import check_steer_offset
from ..signals.monitor import (
    ALL_FAULTS,
    FILLED,
    NONFINITE,
    InputMonitor,
    estimable_rows,
    input_faults,
    input_faults_and_residuals,
    monitored_channels,
    read_channels,
)
from ..signals.recording import Recording
from ..signals.redundancy import MonitorThresholds
from ..signals.schema import OBSERVER_RATE_HZ
from ..signals.substitute import Substitutor, substitute, unavailable
from ..signals.validation import check_rate
from ..streams import held_results
from ..vehicle.presets import VehicleParams
from .base import Estimate, FloatArray, Observer, StepResult, not_fitted_error

#: σ of an observer that substitutes (``substitutes_inputs``) on a sample the monitor flags
#: (any sensor-fault bit of its ``monitor_bits``), as a multiple of its calibrated σ there: the
#: inputs it reads are substitutes, or suspect where nothing substitutes them, and neither
#: error is in the calibration (made on clean drives). 2: on ME227 its ±1σ then covers at
#: least 0.6 of its errors on the flagged samples of every fault of bench_faults (README).
FLAGGED_SIGMA_FACTOR = 2.0
#: The bits after which σ is widened (sensor faults; not the reader's interpolation).
WIDENING_BITS = ALL_FAULTS & ~FILLED


class Monitorable(Protocol):
    """What :class:`Monitored` needs of the object it wraps."""

    @property
    def name(self) -> str: ...

    @property
    def vehicle(self) -> VehicleParams: ...

    @property
    def monitor_bits(self) -> int: ...

    @property
    def monitor_thresholds(self) -> MonitorThresholds: ...

    def input_channels(self) -> tuple[str, ...]: ...

    def estimate(self, recording: Recording,
                 faults: NDArray[np.int32] | None = None) -> Estimate: ...

    def reset(self) -> None: ...

    def step(self, sample: Mapping[str, float], faults: int = 0) -> StepResult: ...


class Streamable(Protocol):
    """What :func:`stream` needs: a name, ``reset`` and ``step(sample)``."""

    @property
    def name(self) -> str: ...

    def reset(self) -> None: ...

    def step(self, sample: Mapping[str, float]) -> StepResult: ...


class _NoMonitor:
    """Stands in for the input monitor on a stream without the channels it needs."""

    def prepare(self, sample: Mapping[str, float]) -> tuple[str, ...]:
        return ()

    def step(self, sample: Mapping[str, float]) -> int:
        return 0


class Monitored:
    """``observer`` with the shared input monitor, validity and hold-last (module docstring).

    ``estimate(recording)``, ``reset()`` and ``step(sample)`` give the monitored numbers; the
    wrapped object stays reachable as :attr:`observer`. The other members of an
    :class:`~sideslip.observers.Observer` (fitting, persistence, description) are forwarded.
    """

    def __init__(self, observer: Monitorable) -> None:
        self.observer = observer
        self._monitor: InputMonitor | _NoMonitor | None = None  # made by the first step
        self._last_beta = 0.0
        #: Time of a stream's first sample until the second has been checked (then NaN).
        self._t_first = math.nan
        #: Channels the observer reads that the stream's monitor does not check for finiteness.
        self._unchecked: tuple[str, ...] = ()
        self._observer_step = observer.step
        self._monitor_bits = observer.monitor_bits
        #: Whether flagged inputs are substituted (module docstring).
        self.substitutes_inputs = bool(getattr(observer, "substitutes_inputs", False))
        self._substitutor: Substitutor | None = None  # made by the first step
        self._widening = WIDENING_BITS & self._monitor_bits

    @classmethod
    def wrap(cls, observer: Monitorable | Monitored) -> Monitored:
        """``observer`` itself when it is monitored already, else ``Monitored(observer)``."""
        return observer if isinstance(observer, Monitored) else cls(observer)

    # ------------------------------------------------------------ what the observer is
    @property
    def name(self) -> str:
        return self.observer.name

    @property
    def vehicle(self) -> VehicleParams:
        return self.observer.vehicle

    @property
    def monitor_bits(self) -> int:
        return self._monitor_bits

    @property
    def monitor_thresholds(self) -> MonitorThresholds:
        """The input monitor's fitted part, the wrapped observer's."""
        return self.observer.monitor_thresholds

    def input_channels(self) -> tuple[str, ...]:
        return self.observer.input_channels()

    def _model(self, what: str) -> Observer:
        obs = self.observer
        if not isinstance(obs, Observer):
            raise TypeError(f"{type(obs).__name__} is not a sideslip Observer: it has no {what}")
        return obs

    @property
    def needs_fit(self) -> bool:
        return isinstance(self.observer, Observer) and self.observer.needs_fit

    @property
    def is_fitted(self) -> bool:
        return not isinstance(self.observer, Observer) or self.observer.is_fitted

    @property
    def training_info(self) -> dict[str, Any]:
        return self._model("training_info").training_info

    def fit(self, train: Sequence[Recording],
            validation: Sequence[Recording] | None = None) -> Self:
        self._model("fit").fit(train, validation)
        return self

    def get_config(self) -> dict[str, Any]:
        return self._model("get_config").get_config()

    def describe(self) -> dict[str, Any]:
        return self.observer.describe() if isinstance(self.observer, Observer) else {}

    def save(self, path: str | Path, *, training: dict[str, Any] | None = None) -> Path:
        return self._model("save").save(path, training=training)

    # ------------------------------------------------------------ batch
    def _read_channels(self, names: Iterable[str]) -> list[str]:
        """The channels the observer reads; all in-car channels of ``names`` if it does not
        say."""
        return read_channels(self.observer.input_channels(), names)

    def estimate(self, recording: Recording) -> Estimate:
        """β̂ over a whole recording with the monitor's verdict in ``valid`` and its bits in
        ``diagnostics["input_faults"]``; samples with a non-finite input are skipped as
        :meth:`step` skips them."""
        if not self.is_fitted:
            raise not_fitted_error(self.name)
        self._refresh_kernels()
        check_rate(recording)
        self._check_steer_offset(recording)
        thresholds = self.observer.monitor_thresholds
        sub = None
        if self.substitutes_inputs:
            flags, res = input_faults_and_residuals(self.vehicle, recording, thresholds)
            recording, sub = substitute(recording, flags, res, self.vehicle, thresholds)
        else:
            flags = input_faults(self.vehicle, recording, thresholds)
        skip = ~estimable_rows(flags, recording, self._read_channels(recording.names))
        est = (self._estimate_skipping(recording, skip, flags) if skip.any()
               else self.observer.estimate(recording, flags))
        bad = (flags & self._monitor_bits) != 0
        assert est.valid is not None
        diags = dict(est.diagnostics)
        diags["input_faults"] = flags.astype(np.float64)
        sigma = est.sigma_rad
        if sub is not None:
            diags["substituted_inputs"] = sub.astype(np.float64)
            wide = (flags & self._widening) != 0
            if sigma is not None and wide.any():
                sigma = np.where(wide, FLAGGED_SIGMA_FACTOR * sigma, sigma)
        return Estimate(est.t_s, est.beta_rad, sigma, est.valid & ~bad, diags,
                        observer=est.observer or self.name)

    def degradation(self, names: Iterable[str]) -> dict[str, str]:
        """The substitutes a log with channels ``names`` cannot have, each with the reason
        (:func:`sideslip.signals.substitute.unavailable`; all of them where the observer
        substitutes nothing)."""
        if not self.substitutes_inputs:
            return {"*": f"{self.name} reads its inputs as logged (its own fault handling)"}
        return unavailable(names)

    def _check_steer_offset(self, recording: Recording) -> None:
        """:func:`~sideslip.signals.calibration.check_steer_offset` against this vehicle's."""
        check_steer_offset(recording, float(self.vehicle.steer_offset_rad),
                           f"vehicle {self.vehicle.name!r}")

    def _estimate_skipping(self, recording: Recording, skip: NDArray[np.bool_],
                           flags: NDArray[np.int32]) -> Estimate:
        """The observer's estimate over the samples not in ``skip`` (with their fault bits, in
        order); skipped samples hold the last estimate (0 before the first), σ NaN, invalid;
        diagnostics NaN there."""
        keep = ~skip
        n = len(recording)
        beta = np.zeros(n)
        valid = np.zeros(n, dtype=bool)
        sigma: FloatArray | None = None
        diags: dict[str, Any] = {}
        if keep.any():
            sub = self.observer.estimate(recording.select(keep), flags[keep])
            assert sub.valid is not None
            beta, held_sigma, valid = held_results(
                keep, sub.beta_rad, np.full(len(sub.beta_rad), np.nan)
                if sub.sigma_rad is None else sub.sigma_rad, sub.valid)
            sigma = None if sub.sigma_rad is None else held_sigma
            for k, v in sub.diagnostics.items():
                if np.shape(v) == (int(keep.sum()),):
                    full = np.full(n, np.nan)
                    full[keep] = v
                    diags[k] = full
        return Estimate(recording.t_s, beta, sigma, valid, diags, observer=self.name)

    def _refresh_kernels(self) -> None:
        """numba's cache refreshed before the monitor's first compiled call
        (:func:`~sideslip.kernels.cache.refresh_kernel_cache`) where the observer is one of
        the package's (an ONNX runner imports neither numba's kernels nor torch for it)."""
        if isinstance(self.observer, Observer):
            refresh_kernel_cache()

    # ------------------------------------------------------------ streaming
    def reset(self) -> None:
        """Reset the streaming state (observer and input monitor) to the start of a drive."""
        self.observer.reset()
        self._monitor = None
        self._substitutor = None
        self._last_beta = 0.0
        self._t_first = math.nan

    def step(self, sample: Mapping[str, float]) -> StepResult:
        """Process one sample (``{channel: value}`` incl. ``t_s``); return β̂ at that time.

        A sample with a non-finite input is not passed to the observer: the last estimate is
        held and flagged invalid. ``steer_angle_rad`` is the angle the observer was fitted on:
        where the vehicle has a steering zero offset, the logged angle minus it (a single
        sample does not say; :meth:`estimate` checks a recording)."""
        mon = self._monitor
        if mon is None:
            mon = self._start_stream(sample)
        elif self._t_first == self._t_first:  # the second sample: the stream's rate
            self._check_period(sample)
        bits = mon.step(sample)
        if bits and self._substitutor is not None:  # a clean sample substitutes nothing
            sample, _ = self._substitutor.step(sample, bits, mon.held_residuals)  # type: ignore[union-attr]
        if bits & NONFINITE or (self._unchecked and not self._sample_finite(sample)):
            return StepResult(self._last_beta, math.nan, False)
        out = self._observer_step(sample, bits)
        self._last_beta = out.beta_rad
        if bits & self._widening and self._substitutor is not None:
            out = StepResult(out.beta_rad, FLAGGED_SIGMA_FACTOR * out.sigma_rad, out.valid)
        if bits & self._monitor_bits:
            return StepResult(out.beta_rad, out.sigma_rad, False)
        return out if out.valid is True else StepResult(out.beta_rad, out.sigma_rad,
                                                        bool(out.valid))

    def _start_stream(self, sample: Mapping[str, float]) -> InputMonitor | _NoMonitor:
        """The first step after a reset: the input monitor for this stream's channels, and
        the channels whose finiteness it does not check (tested here on every step)."""
        if not self.is_fitted:
            raise not_fitted_error(self.name)
        self._refresh_kernels()
        mon: InputMonitor | _NoMonitor = (
            InputMonitor(self.vehicle, OBSERVER_RATE_HZ, self.observer.monitor_thresholds)
            if monitored_channels(sample) else _NoMonitor())
        seen = set(mon.prepare(sample))
        if self.substitutes_inputs and isinstance(mon, InputMonitor):
            self._substitutor = Substitutor(self.vehicle, self.observer.monitor_thresholds)
        self._unchecked = tuple(c for c in self._read_channels(sample)
                                if c in sample and c not in seen)
        self._monitor = mon
        self._t_first = float(sample.get("t_s", math.nan))
        return mon

    def _check_period(self, sample: Mapping[str, float]) -> None:
        """Raise unless the first two samples of the stream are 1/OBSERVER_RATE_HZ apart (the
        monitor's time constants and every fitted observer assume that rate)."""
        dt = float(sample.get("t_s", math.nan)) - self._t_first
        self._t_first = math.nan
        if math.isfinite(dt) and abs(dt * OBSERVER_RATE_HZ - 1.0) > 0.25:
            raise TimeBaseError(
                f"stream of {self.name}: samples {dt:.4g} s apart ({1.0 / dt:.4g} Hz) at "
                f"t = {sample['t_s']:.3f} s, but the observers run at {OBSERVER_RATE_HZ:g} Hz; "
                f"resample the log (sideslip.io.load(path, rate_hz={OBSERVER_RATE_HZ:g}))")

    def _sample_finite(self, sample: Mapping[str, float]) -> bool:
        return all(math.isfinite(sample[c]) for c in self._unchecked)


def stream(obj: Streamable, recording: Recording) -> Estimate:
    """``obj.reset()`` then ``obj.step`` over every sample of ``recording``, as an
    :class:`Estimate` (σ None when every step's σ is NaN)."""
    obj.reset()
    out = [obj.step(s) for s in recording.samples()]
    beta = np.array([o.beta_rad for o in out], dtype=np.float64)
    sigma = np.array([o.sigma_rad for o in out], dtype=np.float64)
    valid = np.array([o.valid for o in out], dtype=bool)
    return Estimate(recording.t_s, beta, None if np.all(np.isnan(sigma)) else sigma, valid,
                    observer=obj.name)

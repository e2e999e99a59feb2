"""The observer interface that every side-slip estimator implements.

* configured at construction (constructors only store configuration, scikit-learn style);
* ``fit(train, validation=None)`` learns from training recordings (a no-op for physics
  observers that need nothing);
* ``estimate(recording) -> Estimate``: β̂ per sample, optional σ, validity, diagnostics;
* streaming ``reset()`` / ``step(sample) -> StepResult`` giving the same numbers as
  ``estimate`` (tested for every observer);
* ``save(path)`` / :func:`load_observer`: an artifact with arrays + config, never a pickle.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Self

import numpy as np
from numpy.typing import NDArray

from ..artifacts import load_artifact, save_artifact
from ..errors import ArtifactError, ConfigError, NotFittedError
from ..signals.monitor import ALL_FAULTS, FILLED, NONFINITE, InputMonitor
from ..signals.recording import Recording
from ..signals.schema import IN_CAR, WHEEL_SPEEDS
from ..vehicle.presets import VehicleParams, get_vehicle

#: The rate observers run at (paper: 50 Hz in-car sensors); streaming assumes it.
OBSERVER_RATE_HZ = 50.0

FloatArray = NDArray[np.float64]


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


_REGISTRY: dict[str, str] = {
    # name -> "module:Class", imported lazily (torch is heavy and not needed for physics)
    "kinematic": "sideslip.observers.kinematic:KinematicObserver",
    "ekf-dbm": "sideslip.observers.filters.ekf:EKFDBMObserver",
    "hybrid-mlp": "sideslip.observers.learned.mlp:HybridMLPObserver",
    "hybrid-mlp-stage1": "sideslip.observers.learned.mlp:HybridMLPStage1Observer",
    "hybrid-gru": "sideslip.observers.learned.gru:HybridGRUObserver",
}


def observer_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def observer_class(name: str) -> type[Observer]:
    try:
        target = _REGISTRY[name]
    except KeyError:
        raise ConfigError(f"unknown observer {name!r}; available: {', '.join(_REGISTRY)}") from None
    module, cls = target.split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"observer {name!r} is not available in this installation: {e}") from e


def make_observer(name: str, vehicle: VehicleParams | str, **config: Any) -> Observer:
    """Construct a registered observer by name."""
    return observer_class(name)(get_vehicle(vehicle), **config)


class _NoMonitor:
    """Stands in for the input monitor on a stream without the channels it needs."""

    def prepare(self, sample: Mapping[str, float]) -> tuple[str, ...]:
        return ()

    def step(self, sample: Mapping[str, float]) -> int:
        return 0

    def reset(self) -> None:
        pass


class Observer(ABC):
    """Base class of every observer. Subclasses set ``name`` and implement the abstract methods."""

    name: ClassVar[str] = "observer"
    #: Whether :meth:`estimate` needs a prior :meth:`fit`.
    needs_fit: ClassVar[bool] = False

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self._fitted = not self.needs_fit
        #: How the loaded artifact was trained (data, split); empty for a fresh observer.
        self.training_info: dict[str, Any] = {}

    # ------------------------------------------------------------ learning
    def fit(self, train: Sequence[Recording],
            validation: Sequence[Recording] | None = None) -> Self:
        """Learn from training recordings. Physics observers: nothing to learn."""
        self._fitted = True
        return self

    @property
    def is_fitted(self) -> bool:
        return self._fitted

    def _check_fitted(self) -> None:
        if not self._fitted:
            raise NotFittedError(f"observer {self.name!r} must be fitted (trained) before use; "
                                 "call fit(train_recordings) or load a trained artifact")

    # ------------------------------------------------------------ estimation
    #: Input-monitor bits that make this observer's output invalid (see
    #: :mod:`sideslip.signals.monitor`); subclasses that read fewer inputs narrow it.
    monitor_bits: ClassVar[int] = ALL_FAULTS

    def estimate(self, recording: Recording) -> Estimate:
        """β̂ over a whole recording, with the shared input monitor's verdict in ``valid``.

        ``diagnostics["input_faults"]`` holds the monitor's fault bits per sample. Samples with
        a non-finite input are treated as :meth:`step` treats them: the observer runs over the
        other samples only (its state does not advance over a skipped one), and a skipped
        sample holds the last estimate (0 before the first), with σ NaN and flagged invalid;
        so batch and streaming agree, and a log with dropouts is still estimated in batch.
        """
        self._check_fitted()
        flags = self._monitor_flags(recording)
        skip = ((flags & NONFINITE) != 0) | ~self._rows_finite(recording)
        est = self._estimate_skipping(recording, skip) if skip.any() else self._estimate(recording)
        bad = (flags & self.monitor_bits) != 0
        assert est.valid is not None
        diags = dict(est.diagnostics)
        diags["input_faults"] = flags.astype(np.float64)
        return Estimate(est.t_s, est.beta_rad, est.sigma_rad, est.valid & ~bad, diags,
                        observer=est.observer or self.name)

    def reset(self) -> None:
        """Reset the streaming state (observer and input monitor) to the start of a drive."""
        self._monitor: InputMonitor | _NoMonitor | None = None  # made by the first step
        self._last_beta = 0.0
        self._input_bits = 0
        self._stream_channels: list[str] | None = None
        self._reset()

    def step(self, sample: Mapping[str, float]) -> StepResult:
        """Process one sample (``{channel: value}`` incl. ``t_s``); return β̂ at that time.

        A sample with a non-finite input is not passed to the observer: the last estimate is
        held and flagged invalid. (Latency-critical: a few µs of Python around the
        observer's own step; see ``benchmarks/bench_latency.py``.)
        """
        if not self._fitted:
            self._check_fitted()
        mon = getattr(self, "_monitor", None)
        if mon is None:
            mon = self._start_stream(sample)
        bits = mon.step(sample)
        if bits & NONFINITE or (self._stream_channels and not self._sample_finite(sample)):
            return StepResult(self._last_beta, math.nan, False)
        self._input_bits = bits  # observers that act on faults read it in _step
        out = self._step(sample)
        self._last_beta = out.beta_rad
        if bits & self.monitor_bits:
            return StepResult(out.beta_rad, out.sigma_rad, False)
        return out if out.valid is True else StepResult(out.beta_rad, out.sigma_rad,
                                                        bool(out.valid))

    def _start_stream(self, sample: Mapping[str, float]) -> InputMonitor | _NoMonitor:
        """The first step after a reset: the input monitor for this stream's channels, and
        the channels whose finiteness it does not check (tested here on every step)."""
        if not hasattr(self, "_last_beta"):
            self.reset()
        mon = self._new_monitor(sample)
        self._monitor = mon if mon is not None else _NoMonitor()
        seen = set(self._monitor.prepare(sample))
        self._stream_channels = [c for c in self._read_channels(list(sample))
                                 if c in sample and c not in seen]
        return self._monitor

    @abstractmethod
    def _estimate(self, recording: Recording) -> Estimate:
        """The observer's own batch estimate (vectorised where it allows it)."""

    @abstractmethod
    def _reset(self) -> None:
        """Reset the observer's own streaming state."""

    @abstractmethod
    def _step(self, sample: Mapping[str, float]) -> StepResult:
        """The observer's own streaming step (inputs are finite here)."""

    def _monitored_channels(self, names: tuple[str, ...] | set[str]) -> bool:
        have = set(names)
        speed = set(WHEEL_SPEEDS) <= have or "speed_mps" in have
        return speed and {"ax_mps2", "ay_mps2", "yaw_rate_radps", "steer_angle_rad"} <= have

    def _new_monitor(self, sample: Mapping[str, float]) -> InputMonitor | None:
        if not self._monitored_channels(set(sample)):
            return None
        return InputMonitor(self.vehicle, OBSERVER_RATE_HZ)

    def _monitor_flags(self, recording: Recording) -> NDArray[np.int32]:
        if not self._monitored_channels(recording.names):
            flags = np.zeros(len(recording), dtype=np.int32)
        else:
            flags = InputMonitor(self.vehicle, recording.meta.rate_hz).flags(recording)
        if recording.meta.filled_spans:
            flags = flags | np.where(recording.meta.filled_mask(recording.t_s), FILLED, 0)
        return flags.astype(np.int32)

    def _read_channels(self, names: tuple[str, ...] | list[str]) -> list[str]:
        chans = list(self.input_channels())
        return chans if chans else [n for n in names if n in IN_CAR]

    def _rows_finite(self, recording: Recording) -> NDArray[np.bool_]:
        """Samples whose inputs (the channels this observer reads) are all finite."""
        ok = np.ones(len(recording), dtype=bool)
        for c in self._read_channels(recording.names):
            if c in recording:
                ok &= np.isfinite(recording[c])
        return ok

    def _estimate_skipping(self, recording: Recording, skip: NDArray[np.bool_]) -> Estimate:
        """:meth:`_estimate` over the samples not in ``skip``; skipped samples hold the last
        estimate (0 before the first), σ NaN, invalid; diagnostics NaN there."""
        keep = ~skip
        n = len(recording)
        last = np.maximum.accumulate(np.where(keep, np.arange(n), -1))
        src = np.cumsum(keep) - 1  # row of the kept sub-recording for each kept sample
        held = last >= 0
        beta = np.zeros(n)
        valid = np.zeros(n, dtype=bool)
        sigma: FloatArray | None = None
        diags: dict[str, Any] = {}
        if keep.any():
            sub = self._estimate(Recording(
                recording.t_s[keep], {k: v[keep] for k, v in recording.channels.items()},
                recording.meta))
            beta[held] = sub.beta_rad[src[last[held]]]
            assert sub.valid is not None
            valid[keep] = sub.valid
            if sub.sigma_rad is not None:
                sigma = np.full(n, np.nan)
                sigma[keep] = sub.sigma_rad
            for k, v in sub.diagnostics.items():
                if np.shape(v) == (int(keep.sum()),):
                    full = np.full(n, np.nan)
                    full[keep] = v
                    diags[k] = full
        return Estimate(recording.t_s, beta, sigma, valid, diags, observer=self.name)

    def _sample_finite(self, sample: Mapping[str, float]) -> bool:
        return all(math.isfinite(sample[c]) for c in self._stream_channels or ())

    def estimate_streaming(self, recording: Recording) -> Estimate:
        """:meth:`estimate` computed by :meth:`reset` + :meth:`step` over every sample."""
        self.reset()
        out = [self.step(s) for s in recording.samples()]
        beta = np.array([o.beta_rad for o in out], dtype=np.float64)
        sigma = np.array([o.sigma_rad for o in out], dtype=np.float64)
        valid = np.array([o.valid for o in out], dtype=bool)
        return Estimate(recording.t_s, beta, None if np.all(np.isnan(sigma)) else sigma, valid,
                        observer=self.name)

    # ------------------------------------------------------------ persistence
    def get_config(self) -> dict[str, Any]:
        """JSON-serialisable constructor arguments (besides the vehicle)."""
        return {}

    def input_channels(self) -> tuple[str, ...]:
        """Channels this observer reads (stored in artifacts)."""
        return ()

    def _get_state(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        """Fitted arrays and JSON info to persist. Default: nothing fitted."""
        return {}, {}

    def _set_state(self, arrays: dict[str, NDArray[Any]], info: dict[str, Any]) -> None:  # noqa: B027
        """Restore what :meth:`_get_state` returned (default: nothing to restore)."""

    def save(self, path: str | Path, *, training: dict[str, Any] | None = None) -> Path:
        """Write an artifact; ``training`` (data, split, timings) is stored beside the state."""
        self._check_fitted()
        arrays, info = self._get_state()
        if training is not None:
            info = {**info, "training": training}
        return save_artifact(path, observer=self.name, config=self.get_config(),
                             vehicle=self.vehicle.to_dict(), channels=list(self.input_channels()),
                             arrays=arrays, info=info)


def load_observer(path: str | Path) -> Observer:
    """Rebuild an observer from an artifact written by :meth:`Observer.save`."""
    art = load_artifact(path)
    cls = observer_class(art.observer)
    try:
        vehicle = VehicleParams.from_dict(art.vehicle, origin=str(path))
        obs = cls(vehicle, **art.config)
    except (TypeError, ValueError) as e:
        raise ArtifactError(f"{path}: artifact configuration does not fit observer "
                            f"{art.observer!r}: {e}") from None
    obs._set_state(art.arrays, {k: v for k, v in art.info.items() if k != "training"})
    obs._fitted = True
    obs.training_info = dict(art.info.get("training", {}))
    if tuple(art.channels) != tuple(obs.input_channels()):
        raise ArtifactError(f"{path}: artifact channels {art.channels} do not match the "
                            f"observer's {list(obs.input_channels())}")
    return obs


def check_compatible(obs: Observer, recording: Recording, *,
                     vehicle_strict: bool = True) -> None:
    """Fail clearly when a trained observer is used on data it was not built for."""
    recording.require(*obs.input_channels())
    v = recording.meta.vehicle
    if vehicle_strict and v and v != obs.vehicle.name:
        raise ArtifactError(
            f"{recording.meta.name}: recorded with vehicle {v!r}, but the observer was built "
            f"for {obs.vehicle.name!r}; retrain on this vehicle or pass the right model"
        )

"""The one list of observers and their traits.

Each observer is named here once, with what the rest of the package needs to know about it
without importing it (torch is heavy and not needed for physics): the class ("module:Class",
imported on first use), its label in reports, whether it is learned, exportable to ONNX or needs
fitting and its training presets; the channels it needs are declared by its class
(``required_channels``, read by :func:`missing_channels`). The command line's choices, the
benchmark's list, the exporter's list and the report's labels are built from it.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..artifacts import load_artifact
from ..errors import ConfigError
from ..training.config import TrainConfig
from ..vehicle.presets import VehicleParams, get_vehicle
from .base import Observer


@dataclass(frozen=True)
class ObserverTraits:
    """What is known about a registered observer without importing it."""

    name: str
    #: "module:Class" of the observer.
    target: str
    #: Its name in tables and figures.
    label: str
    learned: bool
    #: Whether :mod:`sideslip.export` can write it as an ONNX graph.
    exportable: bool
    #: Whether :meth:`~sideslip.observers.Observer.estimate` needs a prior ``fit``.
    needs_fit: bool
    #: "module:attribute" of its training presets (a dict name -> configuration); "" for
    #: observers without training presets.
    presets_target: str
    #: The cost of one benchmark fit (fit, estimate, score) on the machine of
    #: :data:`sideslip.evaluation.runtime.REFERENCE_CALIBRATION_S`: (a, b, c) of
    #: ``a + b · work + c · samples estimated`` seconds, ``work`` as
    #: :func:`sideslip.evaluation.runtime.fit_work` counts it (for the benchmark's up-front
    #: run-time estimate and the order of its parallel fits).
    fit_cost: tuple[float, float, float] = (10.0, 1e-5, 1e-5)
    #: Observers whose fit its own fit repeats (the hybrid TCN tunes the EKF-DBM it runs
    #: on): the benchmark fits those first and hands their memoised searches over
    #: (:mod:`sideslip.observers.filters.tuning`), which changes the time, never a number.
    fit_repeats: tuple[str, ...] = ()

    def training_config(self, preset: str) -> TrainConfig | None:
        """Its training preset ``preset`` (None: an observer without training presets)."""
        if not self.presets_target:
            return None
        presets: dict[str, TrainConfig] = _resolve(self.presets_target,
                                                   f"the presets of {self.name!r}")
        return presets[preset]

    @property
    def presets(self) -> tuple[str, ...]:
        """Names of its training presets (``preset=`` of its constructor); () if none."""
        if not self.presets_target:
            return ()
        return tuple(_resolve(self.presets_target, f"the presets of {self.name!r}"))


#: In the order of the paper's tables, then our additions.
_OBSERVERS: tuple[ObserverTraits, ...] = (
    ObserverTraits("kinematic", "sideslip.observers.kinematic:KinematicObserver",
                   "Kinematic (eq. 1)", learned=False, exportable=False, needs_fit=False,
                   presets_target="", fit_cost=(0.0, 2.6e-6, 3e-7)),
    ObserverTraits("ekf-dbm", "sideslip.observers.filters.ekf:EKFDBMObserver",
                   "DBM EKF [Reina]", learned=False, exportable=False, needs_fit=False,
                   presets_target="", fit_cost=(39.0, 5.9e-5, 9e-7)),
    ObserverTraits("hybrid-gru", "sideslip.observers.learned.gru:HybridGRUObserver",
                   "Hybrid GRU [Graber]", learned=True, exportable=True, needs_fit=True,
                   presets_target="sideslip.training.config:GRU_PRESETS",
                   fit_cost=(0.5, 2.8e-5, 6.8e-6)),
    ObserverTraits("hybrid-mlp", "sideslip.observers.learned.mlp:HybridMLPObserver",
                   "Hybrid MLP (ours)", learned=True, exportable=True, needs_fit=True,
                   presets_target="sideslip.training.config:MLP_PRESETS",
                   fit_cost=(0.4, 2.1e-6, 5.6e-6)),
    ObserverTraits("hybrid-mlp-stage1", "sideslip.observers.learned.mlp:HybridMLPStage1Observer",
                   "Hybrid MLP, β_kin in stage 1", learned=True, exportable=True,
                   needs_fit=True, presets_target="sideslip.training.config:MLP_PRESETS",
                   fit_cost=(0.3, 2.0e-6, 5.0e-6)),
    ObserverTraits("hybrid-tcn", "sideslip.observers.learned.tcn:HybridTCNObserver",
                   "Hybrid TCN on the EKF (ours)", learned=True, exportable=True,
                   needs_fit=True, presets_target="sideslip.training.config:TCN_PRESETS",
                   fit_cost=(9.0, 1.4e-5, 1.07e-5), fit_repeats=("ekf-dbm",)),
)
_BY_NAME = {t.name: t for t in _OBSERVERS}


def _resolve(target: str, what: str) -> Any:
    module, attr = target.split(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"{what} is not available in this installation: {e}") from e


def observer_names(*, learned: bool | None = None,
                   exportable: bool | None = None) -> tuple[str, ...]:
    """Names of the registered observers (in the order of the paper's tables), optionally only
    those that are (not) learned or (not) exportable."""
    return tuple(t.name for t in _OBSERVERS
                 if (learned is None or t.learned == learned)
                 and (exportable is None or t.exportable == exportable))


def observer_traits(name: str) -> ObserverTraits:
    """The traits of observer ``name``; :class:`~sideslip.errors.ConfigError` if unknown."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ConfigError(f"unknown observer {name!r}; available: "
                          f"{', '.join(observer_names())}") from None


def observer_label(name: str) -> str:
    """The label of observer ``name`` in tables and figures (``name`` if not registered)."""
    t = _BY_NAME.get(name)
    return t.label if t is not None else name


def training_presets() -> tuple[str, ...]:
    """Every training preset name of the registered observers, in first-seen order."""
    return tuple(dict.fromkeys(p for t in _OBSERVERS for p in t.presets))


def observer_class(name: str) -> type[Observer]:
    """The class of observer ``name`` (imported on first use)."""
    cls: type[Observer] = _resolve(observer_traits(name).target, f"observer {name!r}")
    return cls


def make_observer(name: str, vehicle: VehicleParams | str, **config: Any) -> Observer:
    """Construct a registered observer by name; a keyword it does not take is refused with
    the ones it does (a learned observer checks its own ``options``)."""
    cls = observer_class(name)
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        known = sorted(n for n, p in params.items()
                       if n not in ("self", "vehicle") and p.kind is p.KEYWORD_ONLY)
        unknown = sorted(set(config) - set(known))
        if unknown:
            raise ConfigError(f"{name}: unknown configuration {unknown}; known: {known}")
    return cls(get_vehicle(vehicle), **config)


def observer_config(name: str, preset: str,
                    inputs: Sequence[str] | None = None) -> dict[str, Any]:
    """Constructor keywords that select training preset ``preset`` (none for observers
    without presets) and, for learned observers, the input channels ``inputs`` (None: their
    default; observers that are not learned ignore it)."""
    t = observer_traits(name)
    cfg: dict[str, Any] = {"preset": preset} if t.presets_target else {}
    if inputs is not None and t.learned:
        cfg["inputs"] = list(inputs)
    return cfg


def missing_channels(name: str, channels: Iterable[str]) -> tuple[str, ...]:
    """What a log with ``channels`` lacks for observer ``name``, one entry per unmet need of
    its class (:attr:`~sideslip.observers.Observer.required_channels`) in words: a channel
    name, or its alternatives (``"speed_mps or wheel_speed_fl_mps+…+wheel_speed_rr_mps"``). An observer that
    must be fitted also needs the reference ``beta_ref_rad`` to be trained on. Empty: it can
    run (be trained) on the log."""
    have = set(channels)
    out: list[str] = []
    for need in observer_class(name).required_channels:
        if any(have.issuperset(alt) for alt in need):
            continue
        out.append(" or ".join("+".join(alt) for alt in sorted(need, key=len)))
    if observer_traits(name).needs_fit and "beta_ref_rad" not in have:
        out.append("beta_ref_rad (a reference, to train on)")
    return tuple(out)


def load_observer(path: str | Path) -> Observer:
    """Rebuild an observer from an artifact written by :meth:`Observer.save`."""
    art = load_artifact(path)
    return observer_class(art.observer).from_artifact(art, origin=str(path))

"""The one list of observers and their traits.

Each observer is named here once, with what the rest of the package needs to know about it
without importing it (torch is heavy and not needed for physics): the class ("module:Class",
imported on first use), its label in reports and its line in the command line's help, whether
it is learned, exportable to ONNX, needs fitting, trains from a stream of drives
(``train --stream``) or from a pre-trained model (``train --pretrain``), its training presets
and its tuning grid (:mod:`.learned_presets`: plain data, no torch); the channels it needs are
declared by its class (``required_channels``, read by :func:`missing_channels`). The command
line's choices and help, the benchmark's list, the exporter's list, the grid search's default
grid and the report's labels are built from it: nothing outside this module and the observer's
own names an observer to know a fact about it.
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
    #: Its line in the command line's help (what it is, in a few words).
    help: str = ""
    #: Whether it trains on a stream of drives (``train --stream``: ``fix_inputs``,
    #: ``training_rows`` or ``training_sequence``, ``fit_streamed``).
    streamable: bool = False
    #: Whether its fit can start from a pre-trained artifact (its configuration ``init``:
    #: ``train --pretrain``).
    warm_start: bool = False
    #: "module:attribute" of its default tuning grid (a dict keyword -> values, for
    #: ``sideslip tune``); "" for observers without one.
    grid_target: str = ""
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

    @property
    def grid(self) -> dict[str, list[Any]]:
        """Its default tuning grid (a copy), keyword -> values; {} for observers without one."""
        if not self.grid_target:
            return {}
        return dict(_resolve(self.grid_target, f"the tuning grid of {self.name!r}"))


#: The module of the learned observers' presets and grids (plain data, no torch).
_PRESETS = "sideslip.observers.learned_presets"

#: In the order of the paper's tables, then our additions.
_OBSERVERS: tuple[ObserverTraits, ...] = (
    ObserverTraits("kinematic", "sideslip.observers.kinematic:KinematicObserver",
                   "Kinematic (eq. 1)", learned=False, exportable=False, needs_fit=False,
                   presets_target="", fit_cost=(0.0, 1.51e-6, 1.39e-7),
                   help="β_kin from the steering angle alone (paper eq. 1)"),
    ObserverTraits("ekf-dbm", "sideslip.observers.filters.ekf:EKFDBMObserver",
                   "DBM EKF [Reina]", learned=False, exportable=False, needs_fit=False,
                   presets_target="", fit_cost=(50.1, 5.04e-5, 8.53e-7),
                   help="extended Kalman filter on the dynamic bicycle model"),
    ObserverTraits("hybrid-gru", "sideslip.observers.learned.gru:HybridGRUObserver",
                   "Hybrid GRU [Graber]", learned=True, exportable=True, needs_fit=True,
                   presets_target=f"{_PRESETS}:GRU_PRESETS", fit_cost=(2.98, 9.93e-6, 8.29e-6),
                   help="recurrent network on the measurements and β̇_kin (Graber 2019)",
                   streamable=True, grid_target=f"{_PRESETS}:GRU_GRID"),
    ObserverTraits("hybrid-mlp", "sideslip.observers.learned.mlp:HybridMLPObserver",
                   "Hybrid MLP (ours)", learned=True, exportable=True, needs_fit=True,
                   presets_target=f"{_PRESETS}:MLP_PRESETS", fit_cost=(1.17, 2.52e-6, 5.2e-6),
                   help="the paper's network on the measurements, β_kin in stage 2",
                   streamable=True, grid_target=f"{_PRESETS}:PAPER_GRID"),
    ObserverTraits("hybrid-mlp-stage1", "sideslip.observers.learned.mlp:HybridMLPStage1Observer",
                   "Hybrid MLP, β_kin in stage 1", learned=True, exportable=True,
                   needs_fit=True, presets_target=f"{_PRESETS}:MLP_PRESETS",
                   fit_cost=(0.628, 2.6e-6, 5.09e-6),
                   help="the paper's ablation: β_kin fed into stage 1",
                   streamable=True, grid_target=f"{_PRESETS}:PAPER_GRID"),
    ObserverTraits("hybrid-tcn", "sideslip.observers.learned.tcn:HybridTCNObserver",
                   "Hybrid TCN on the EKF (ours)", learned=True, exportable=True,
                   needs_fit=True, presets_target=f"{_PRESETS}:TCN_PRESETS",
                   fit_cost=(12.2, 1.28e-5, 1.14e-5), fit_repeats=("ekf-dbm",),
                   help="causal temporal network correcting the EKF, with its own σ",
                   warm_start=True, grid_target=f"{_PRESETS}:TCN_GRID"),
)
_BY_NAME = {t.name: t for t in _OBSERVERS}


def _resolve(target: str, what: str) -> Any:
    module, attr = target.split(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"{what} is not available in this installation: {e}") from e


def observer_names(*, learned: bool | None = None, exportable: bool | None = None,
                   streamable: bool | None = None,
                   warm_start: bool | None = None) -> tuple[str, ...]:
    """Names of the registered observers (in the order of the paper's tables), optionally only
    those that are (not) learned, exportable, streamable or warm-start capable."""
    return tuple(t.name for t in _OBSERVERS
                 if (learned is None or t.learned == learned)
                 and (exportable is None or t.exportable == exportable)
                 and (streamable is None or t.streamable == streamable)
                 and (warm_start is None or t.warm_start == warm_start))


def observer_help(names: Iterable[str]) -> str:
    """The command line's help for a choice of ``names``: each with its help line."""
    return "; ".join(f"{n}: {_BY_NAME[n].help}" if n in _BY_NAME and _BY_NAME[n].help else n
                     for n in names)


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
    the ones it does (a learned observer checks its own configuration,
    :attr:`~.learned.common.LearnedObserver.config_type`)."""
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

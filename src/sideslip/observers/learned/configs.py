"""The typed configuration of each learned observer: one frozen dataclass per observer, its
defaults declared once, validated on construction.

An observer's constructor takes the fields as keyword arguments (besides ``preset``,
``inputs`` and the training fields of :class:`~sideslip.training.config.TrainConfig`), builds
its configuration (:attr:`~.common.LearnedObserver.config_type`) and reads it as
:attr:`~.common.LearnedObserver.config`; :meth:`~.common.LearnedObserver.get_config` writes its
fields under their names, the keys an artifact's configuration has always had, so saved
artifacts load as before. The meaning of each field: the observer's module docstring
(:mod:`.mlp`, :mod:`.gru`, :mod:`.tcn`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...errors import ConfigError
from ...signals.derived import MIN_SPEED_MPS
from ...training.self_supervised import SelfSupervision
from .features import RATE_MIN_SPEED_MPS
from .networks import PAPER_STAGE1, PAPER_STAGE2
from .spec import TCNShape

#: The scalar field types :meth:`LearnedConfig.__post_init__` checks, by their annotation
#: (``float | str`` and the like, which take either, are not checked there).
_SCALAR: dict[str, type] = {"int": int, "bool": bool, "float": float, "int | None": int,
                            "float | None": float}


def _ints(values: Any) -> tuple[int, ...]:
    return tuple(int(v) for v in values)


@dataclass(frozen=True)
class LearnedConfig:
    """What every learned observer is configured with (besides its inputs and training)."""

    #: Train on the standardised target (False: on β in rad).
    standardize_target: bool = True
    #: Speed below which an estimate is not valid, m/s.
    min_speed_mps: float = MIN_SPEED_MPS
    #: k of the training envelope [min − k, max + k] of every standardised input.
    envelope_margin_sigma: float = 1.0

    def __post_init__(self) -> None:
        """Each scalar field of a declared ``int``, ``bool`` or ``float`` type checked (an
        integral float for an ``int`` field taken as that int): a wrong type is a
        ConfigError naming the field here, not a TypeError deep inside a network's
        construction."""
        for f in dataclasses.fields(self):
            kind, value = _SCALAR.get(str(f.type)), getattr(self, f.name)
            if kind is None or value is None:
                continue
            if kind is bool and not isinstance(value, bool | np.bool_):
                raise ConfigError(f"{f.name} must be true or false, got {value!r}")
            if kind is int:
                if isinstance(value, bool) or not isinstance(value, int | float | np.number) \
                        or not float(value).is_integer():
                    raise ConfigError(f"{f.name} must be a whole number, got {value!r}")
                self._set(f.name, int(value))
            if kind is float:
                if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                    raise ConfigError(f"{f.name} must be a number, got {value!r}")
                self._set(f.name, float(value))
            if kind is bool:
                self._set(f.name, bool(value))

    def _set(self, name: str, value: Any) -> None:
        """Normalise a field in ``__post_init__`` (the dataclass is frozen)."""
        object.__setattr__(self, name, value)

    def options(self) -> dict[str, Any]:
        """The fields by name, in declaration order (a new dict; values not copied)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """The fields' defaults by name."""
        return cls().options()


@dataclass(frozen=True)
class GainConfig(LearnedConfig):
    """A learned observer whose correction of a physics filter is scaled by a gain
    (:mod:`.support`)."""

    #: g of β̂ = β̂_filter + g·(β̂_net − β̂_filter): ``"auto"`` (chosen on held-out training
    #: drives) or a number in [0, 1].
    correction_gain: float | str = "auto"


@dataclass(frozen=True)
class CoreConfig(GainConfig):
    """A learned observer with an optional physics core (:mod:`.support`)."""

    #: None (the network alone) or ``"ekf-dbm"``.
    physics_core: str | None = None
    #: Keyword arguments of the core's :class:`~sideslip.observers.filters.ekf.EKFDBMObserver`.
    ekf: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        self._set("ekf", dict(self.ekf or {}))


@dataclass(frozen=True)
class MLPConfig(CoreConfig):
    """The hybrid MLP (:mod:`.mlp`)."""

    #: Layer sizes of stage 1 and stage 2.
    stage1: tuple[int, ...] = PAPER_STAGE1
    stage2: tuple[int, ...] = PAPER_STAGE2
    #: The stage β_kin joins (2: the paper; 1: its ablation).
    kin_stage: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        self._set("stage1", _ints(self.stage1))
        self._set("stage2", _ints(self.stage2))
        if self.kin_stage not in (1, 2):
            raise ConfigError(f"kin_stage must be 1 or 2, got {self.kin_stage!r}")


@dataclass(frozen=True)
class MLPStage1Config(MLPConfig):
    """The paper's ablation: β_kin fed into stage 1."""

    kin_stage: int = 1


@dataclass(frozen=True)
class GRUConfig(CoreConfig):
    """The hybrid GRU (:mod:`.gru`)."""

    #: GRU hidden size, input projection width, head layer sizes.
    hidden: int = 64
    projection: int = 64
    head: tuple[int, ...] = (32,)
    #: Steps per training chunk; of them, the first ``burn_in`` are left out of the loss.
    chunk_len: int = 100
    burn_in: int = 10
    #: β̇_kin in its small-angle form, and the speed floor of its division, m/s.
    small_angle: bool = False
    rate_min_speed_mps: float = RATE_MIN_SPEED_MPS
    #: Steps after a reset that are not valid.
    warmup_steps: int = 25

    def __post_init__(self) -> None:
        super().__post_init__()
        self._set("head", _ints(self.head))
        if int(self.chunk_len) < 2 or not 0 <= int(self.burn_in) < int(self.chunk_len):
            raise ConfigError(f"chunk_len must be ≥ 2 and 0 ≤ burn_in < chunk_len, got "
                              f"{self.chunk_len}, {self.burn_in}")


#: The TCN's network sizes as configured: the :class:`~.spec.TCNShape` fields of its configuration.
TCN_SHAPE_OPTIONS = ("channels", "kernel", "dilations", "head")
_SHAPE: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(TCNShape)}


@dataclass(frozen=True)
class TCNConfig(GainConfig):
    """The hybrid TCN (:mod:`.tcn`); the network's sizes default to :class:`~.spec.TCNShape`'s."""

    channels: int = _SHAPE["channels"]
    kernel: int = _SHAPE["kernel"]
    dilations: tuple[int, ...] = _SHAPE["dilations"]
    head: tuple[int, ...] = _SHAPE["head"]
    #: Steps per training window.
    window_len: int = 384
    #: Mirror symmetry by construction; the filter's outputs among the features.
    symmetric: bool = True
    ekf_features: bool = True
    #: Keyword arguments of the inner :class:`~sideslip.observers.filters.ekf.EKFDBMObserver`.
    ekf: Mapping[str, Any] = field(default_factory=lambda: {"fit_starts": 1})
    #: A warm start: the pre-trained artifact, its statistics (``"refit"`` | ``"keep"``), the
    #: fine-tune's training overrides.
    init: str | None = None
    init_statistics: str = "refit"
    finetune: Mapping[str, Any] = field(default_factory=dict)
    #: μ's even offset (:class:`~.networks.HybridTCN`).
    even_offset: bool = False
    #: ``"supervised"`` | ``"self-supervised"`` fine-tune, and the latter's settings.
    finetune_objective: str = "supervised"
    self_supervision: Mapping[str, Any] = field(default_factory=dict)
    #: None (``channels`` and ``head`` as configured) or ``"auto"``.
    capacity: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self._set("dilations", _ints(self.dilations))
        self._set("head", _ints(self.head))
        self._set("ekf", dict(self.ekf))
        self._set("finetune", dict(self.finetune or {}))
        self._set("self_supervision", dict(self.self_supervision or {}))
        if self.capacity not in (None, "auto"):
            raise ConfigError(f"capacity must be None (channels and head as configured) or "
                              "'auto' (small, default, chosen on whole held-out training "
                              f"drives), got {self.capacity!r}")
        if self.finetune_objective not in ("supervised", "self-supervised"):
            raise ConfigError(f"finetune_objective must be 'supervised' or "
                              f"'self-supervised', got {self.finetune_objective!r}")
        SelfSupervision(**self.self_supervision)  # its ConfigError now, not after training
        if self.init_statistics not in ("keep", "refit"):
            raise ConfigError(f"init_statistics must be 'keep' or 'refit', got "
                              f"{self.init_statistics!r}")
        try:  # the shape's own rules, over any number of inputs
            TCNShape(1, *(getattr(self, k) for k in TCN_SHAPE_OPTIONS))
        except ValueError as e:
            raise ConfigError(str(e)) from None

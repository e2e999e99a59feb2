"""The warm start of a learned observer: its fit from a pre-trained artifact.

The configuration key ``init`` names an artifact of the same observer, vehicle and network
(:data:`WARM_START_KEYS` are the keys that may differ); :meth:`WarmStart._warm_start` loads
its fitted state (channels, statistics, physics core, weights) without marking the observer
fitted, and the fit continues from it with :attr:`WarmStart.finetune_config`. Whether an
observer can is its registry trait ``warm_start`` (:attr:`WarmStart.finetune_presets`
non-empty, tested to agree).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any, ClassVar

from numpy.typing import NDArray

from ...artifacts import load_artifact
from ...errors import ConfigError
from ...training.config import TRAIN_FIELDS, TrainConfig, resolve
from ...vehicle.presets import VehicleParams
from .configs import LearnedConfig, TCNConfig

#: Configuration keys of a warm start (the other model keys describe the network, which a
#: pre-trained artifact must share): the artifact, its statistics kept or refitted, the
#: fine-tune's training overrides, the correction's gain (chosen again on the fine-tuning data).
WARM_START_KEYS = frozenset({"init", "init_statistics", "finetune", "correction_gain",
                             "finetune_objective", "self_supervision"})


class WarmStart:
    """What :class:`~.common.LearnedObserver` does to start its fit from ``init``."""

    #: Fine-tune presets (:attr:`finetune_config`) of observers whose ``fit`` can start from
    #: a pre-trained artifact (configuration ``init``); empty: it cannot.
    finetune_presets: ClassVar[dict[str, TrainConfig]] = {}

    if TYPE_CHECKING:  # what it reads of the observer (:class:`~.common.LearnedObserver`)
        name: ClassVar[str]
        model_defaults: ClassVar[dict[str, Any]]
        vehicle: VehicleParams
        config: LearnedConfig
        preset: str
        train_config: TrainConfig
        _info: dict[str, Any]

        def get_config(self) -> dict[str, Any]: ...

        def _load_state(self, arrays: dict[str, NDArray[Any]], info: dict[str, Any]
                        ) -> None: ...

    @classmethod
    def can_warm_start(cls) -> bool:
        """Whether ``fit`` can start from a pre-trained artifact (configuration ``init``)."""
        return bool(cls.finetune_presets)

    @property
    def finetune_config(self) -> TrainConfig:
        """How a fit from ``init`` trains: the fine-tune preset of the observer's preset name,
        with its seed, threads and progress, and the overrides of the ``finetune``
        configuration (a dict of :class:`~sideslip.training.config.TrainConfig` fields)."""
        c = self.config
        changes = dict(c.finetune) if isinstance(c, TCNConfig) else {}
        unknown = sorted(set(changes) - TRAIN_FIELDS)
        if unknown:
            raise ConfigError(f"{self.name}: finetune={changes}: unknown training fields "
                              f"{unknown}; known: {sorted(TRAIN_FIELDS)}")
        tc = self.train_config
        base = resolve(self.finetune_presets, self.preset, {})
        return base.replace(**{"seed": tc.seed, "num_threads": tc.num_threads,
                               "progress": tc.progress, **changes})

    def _pretrained_state(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]] | None:
        """The fitted state of the artifact named by the configuration ``init`` (None where it
        names none), which must be of this observer, vehicle and architecture (ConfigError
        naming what differs)."""
        c = self.config
        path = c.init if isinstance(c, TCNConfig) else None
        if path is None:
            return None
        art = load_artifact(path)
        if art.observer != self.name:
            raise ConfigError(f"init={path}: a {art.observer} model; {self.name} starts only "
                              f"from a {self.name} model")
        diffs = self.vehicle.parameter_differences(VehicleParams.from_dict(art.vehicle,
                                                                           origin=str(path)))
        if diffs:
            raise ConfigError(f"init={path}: built for another vehicle ({'; '.join(diffs[:3])})")
        mine = self.get_config()
        arch = [k for k in self.model_defaults if k not in WARM_START_KEYS
                and json.dumps(art.config.get(k, self.model_defaults[k]), default=str)
                != json.dumps(mine[k], default=str)]
        if arch:
            raise ConfigError(f"init={path}: its network differs from this configuration in "
                              + ", ".join(f"{k} ({art.config.get(k)!r} vs {mine[k]!r})"
                                          for k in arch))
        return dict(art.arrays), {k: v for k, v in art.info.items()
                                  if k not in ("training", "sigma", "monitor")}

    def _warm_start(self) -> dict[str, Any] | None:
        """Load the state of the artifact ``init`` names (:meth:`_pretrained_state`: channels,
        statistics, physics core, weights), the observer still unfitted; returns what that
        artifact says of its training (its ``info`` without the epochs' history), or None
        where ``init`` names no artifact (nothing loaded)."""
        start = self._pretrained_state()
        if start is None:
            return None
        self._load_state(*start)
        return {k: v for k, v in self._info.items() if k != "history"}

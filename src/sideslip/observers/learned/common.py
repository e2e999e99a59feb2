"""What every learned observer is: configuration, inputs and their checks, validity, the
physics core (:mod:`.support`), the fit's outline, export and persistence.

The base is split by concern: this module (what a learned observer is, its fit in outline,
its artifact state), :mod:`.warm_start` (its fit from a pre-trained artifact) and
:mod:`.streamable` (observers trained on their own feature rows or sequences, in memory or
streamed from disk). A subclass implements the hooks marked abstract here
(:meth:`LearnedObserver._fit_network`, :meth:`LearnedObserver._new_model`,
:meth:`LearnedObserver._refresh_inference`, :meth:`LearnedObserver._network_spec`) and
those of :class:`~sideslip.observers.base.Observer`.

**Inputs** (:mod:`.inputs`). The configuration key ``inputs`` chooses the measurement channels a learned
observer reads. ``None`` (default): automatic, by
:func:`~sideslip.signals.schema.input_channels` over the channels every training log has —
the paper's eight measurements (or five with ``speed_mps`` where the logs have no wheel
speeds) where the logs have them, else the paper's vector restricted to what they have (e.g.
without ``ax_mps2``). A list: exactly those channels, in that order
(:func:`~sideslip.signals.schema.check_inputs`: in-car channels with ``steer_angle_rad`` and a
speed). The speed the observer uses (validity, β̇_kin) is read from its inputs only.

A fitted observer is bound to its inputs (stored in artifacts) and to its vehicle (β_kin uses
its lf, lr): a log that lacks one of its inputs, or comes from another vehicle, raises
:class:`~sideslip.errors.ArtifactError` naming the missing channels, rather than silently
feeding a wrong input vector; further channels of a log are ignored.
"""

from __future__ import annotations

import dataclasses
from abc import abstractmethod
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, ClassVar, Generic, TypeVar

import numpy as np
import torch
from numpy.typing import NDArray

from ...errors import ArtifactError, ConfigError
from ...signals.derived import speed_weights, usable_reference
from ...signals.recording import Recording
from ...signals.schema import check_inputs
from ...training.config import TRAIN_FIELDS, TrainConfig, drop_retired, resolve
from ...vehicle.presets import VehicleParams
from ..base import SPEED_NEED, Observer, check_compatible
from ..filters.ekf import EKFDBMObserver, NoiseParams
from .configs import CoreConfig, GainConfig, LearnedConfig
from .features import Standardizer, input_speed, input_speed_getter
from .networks import load_state_arrays, state_arrays
from .spec import DenseChain, ExtraFeature, GRUNet, LearnedExport, TCNNet
from .support import Crossfitted, check_core, check_gain, choose_gain, drive_of
from .warm_start import WarmStart

#: The torch module (architecture and weights) of a learned observer.
ModelT = TypeVar("ModelT", bound=torch.nn.Module)


class LearnedObserver(Observer, WarmStart, Generic[ModelT]):
    """Base of the learned observers: a network (``ModelT``, its torch module) on standardised
    inputs, beside an optional physics core; configuration, channels, validity, the fit's
    outline (:meth:`_fit`), export description and artifact state (module docstring)."""

    needs_fit = True
    sigma_calibration_uses_train = False
    substitutes_inputs = True
    #: The least set of inputs (the ``inputs`` configuration chooses more).
    required_channels: ClassVar[tuple[tuple[tuple[str, ...], ...], ...]] = (
        (("steer_angle_rad",),), SPEED_NEED)
    #: Training presets of this observer family.
    presets: ClassVar[dict[str, TrainConfig]] = {}
    #: The typed configuration (:mod:`.configs`): its fields are the architecture/feature
    #: keyword arguments (besides ``preset``, ``inputs`` and the training fields).
    config_type: ClassVar[type[LearnedConfig]] = LearnedConfig
    #: Those keywords and their defaults (:meth:`~.configs.LearnedConfig.defaults` of
    #: :attr:`config_type`, set for each subclass).
    model_defaults: ClassVar[dict[str, Any]] = LearnedConfig.defaults()
    #: The typed configuration (an instance of :attr:`config_type`, validated); each
    #: subclass declares its own type, which is what its code reads hyper-parameters from.
    config: LearnedConfig

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.model_defaults = cls.config_type.defaults()
    #: Name of the model-derived input appended to the measurements (in messages).
    extra_feature: ClassVar[str] = "β_kin"

    def __init__(self, vehicle: VehicleParams, *, preset: str = "paper",
                 inputs: Sequence[str] | None = None, **config: Any) -> None:
        super().__init__(vehicle)
        config = drop_retired(config)
        unknown = sorted(set(config) - TRAIN_FIELDS - set(self.model_defaults))
        if unknown:
            raise ConfigError(f"{self.name}: unknown configuration {unknown}; known: "
                              f"{sorted(TRAIN_FIELDS | set(self.model_defaults) | {'inputs'})}")
        #: The configured input channels (None: chosen from the training logs at fit).
        self.inputs: tuple[str, ...] | None = (
            None if inputs is None else self._checked_inputs(inputs))
        self.preset = preset
        self.train_config = resolve(self.presets, preset, config)
        try:
            self.config = self.config_type(**{k: v for k, v in config.items()
                                              if k in self.model_defaults})
        except ConfigError as e:
            raise ConfigError(f"{self.name}: {e}") from None
        self.model: ModelT | None = None
        self._channels: tuple[str, ...] = ()
        self._in_stats: Standardizer | None = None
        self._y_stats: Standardizer | None = None
        self._info: dict[str, Any] = {}
        self._checked_stream = False
        self._speed_get: Callable[[Mapping[str, float]], float] | None = None
        #: The physics filter the correction falls back to (:mod:`.support`), or None.
        self._core: EKFDBMObserver | None = None
        #: g of β̂ = β̂_core + g·Δ̂, set by fit or the artifact (1 without a core).
        self._gain = 1.0
        #: The cross-fitted copies of the gain and the pieces each held out (σ reuses them).
        self._crossfit: list[tuple[LearnedObserver[Any], list[Recording]]] = []
        c = self.config
        if isinstance(c, GainConfig):
            check_gain(self.name, c.correction_gain)
        if isinstance(c, CoreConfig):
            check_core(self.name, c.physics_core)
            if c.physics_core is not None:
                self._core = EKFDBMObserver(vehicle, **c.ekf)

    def record_training(self, **facts: Any) -> None:
        """Add ``facts`` (JSON-able) about how the observer was trained, e.g. its pre-training
        data, to what :meth:`describe` reports and the artifact stores."""
        self._info.update(facts)

    # ------------------------------------------------------------ configuration
    @classmethod
    def _required_single(cls) -> tuple[str, ...]:
        """The channels of :attr:`required_channels` that have no alternative."""
        return tuple(alt[0] for need in cls.required_channels if len(need) == 1
                     for alt in need if len(alt) == 1)

    @classmethod
    def _checked_inputs(cls, inputs: object) -> tuple[str, ...]:
        """An explicit ``inputs`` list validated for this observer (ConfigError naming what is
        wrong): in-car channels with δ, a speed and the single channels it requires."""
        try:
            return check_inputs(inputs, required=cls._required_single())
        except ConfigError as e:
            raise ConfigError(f"{cls.name}: {e}") from None

    def _configure(self, **changes: Any) -> None:
        """:attr:`config` with ``changes`` (e.g. a size chosen at fit)."""
        self.config = dataclasses.replace(self.config, **changes)

    def get_config(self) -> dict[str, Any]:
        opts = {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in self.config.options().items()}
        # inputs only where configured: None is the default, and configurations (artifacts)
        # written before the key existed stay as they were
        chosen = {} if self.inputs is None else {"inputs": list(self.inputs)}
        return {"preset": self.preset, **chosen, **opts, **self.train_config.to_dict()}

    def input_channels(self) -> tuple[str, ...]:
        """The measurement channels the network reads, in its column order: after fit (or
        load) those it was trained on; before, the configured ``inputs`` (() if automatic)."""
        return self._channels or (self.inputs or ())

    @property
    def min_speed_mps(self) -> float:
        return self.config.min_speed_mps

    @property
    def envelope_margin_sigma(self) -> float:
        """k of the training envelope (:meth:`_valid`)."""
        return self.config.envelope_margin_sigma

    @property
    def physics_core(self) -> str | None:
        """The configured physics core (None: none, or a configuration without one)."""
        c = self.config
        return c.physics_core if isinstance(c, CoreConfig) else None

    @property
    def configured_gain(self) -> float | str:
        """The configured ``correction_gain`` (``"auto"`` or a number; 1 where the
        configuration has none: the network as trained)."""
        c = self.config
        return c.correction_gain if isinstance(c, GainConfig) else 1.0

    def _describe(self) -> dict[str, Any]:
        """Configuration and what was fitted; ``channels`` are the inputs it uses and
        ``inputs_chosen`` says how they were chosen."""
        how = self._info.get("inputs_chosen") or (
            "explicit (configuration key inputs)" if self.inputs is not None else
            "automatic" if not self._fitted else "as stored in the artifact")
        return {"channels": list(self._channels), "inputs_chosen": how,
                "config": self.get_config(),
                **{k: v for k, v in self._info.items() if k != "history"},
                "best_epoch": self._info.get("history", {}).get("best_epoch")}

    # ------------------------------------------------------------ fit
    def _fit(self, train: Sequence[Recording],
             validation: Sequence[Recording] | None = None) -> None:
        """The outline of every learned observer's fit: a warm start from ``init`` where
        configured (:meth:`~.warm_start.WarmStart._warm_start`), the network trained
        (:meth:`_fit_network`: inputs, statistics, the physics core, weights), then the gain
        of the correction chosen on held-out training drives (:meth:`_choose_gain`)."""
        pretrained = self._warm_start()
        n_train, crossfitted = self._fit_network(train, validation, pretrained)
        self._choose_gain(train, validation, n_train, crossfitted)

    @abstractmethod
    def _fit_network(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                     pretrained: dict[str, Any] | None) -> tuple[int, Crossfitted | None]:
        """Choose the inputs, fit the statistics and the physics core, train the network on
        ``train`` (``validation``: its loss per epoch, early stopping); ``pretrained``: what
        the warm start's artifact says of its training (its state is loaded), None for a
        fresh network. Returns the training samples' number and the cross-fitted copies
        already trained (:func:`.support.choose_capacity`; None: none)."""

    def _choose_gain(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                     n_train: int, crossfitted: Crossfitted | None = None) -> None:
        """After the network is trained: the gain of β̂ = β̂_core + g·Δ̂
        (:func:`.support.choose_gain`), recorded where there is a core."""
        self._fitted = True  # trained: the gain's held-out estimates run it
        self._gain, how, self._crossfit = choose_gain(self, train, validation, n_train,
                                                      crossfitted)
        if self._core is not None:
            self._info.update({"correction_gain": self._gain, "correction_gain_chosen": how,
                               "drives": sorted({drive_of(p) for p in train})})

    # ------------------------------------------------------------ the physics core
    @property
    def has_physics_core(self) -> bool:
        """Whether a physics filter runs beside the network and its correction has a gain."""
        return self._core is not None

    def out_of_fold_copies(self) -> Sequence[tuple[Observer, Sequence[Recording]]]:
        """The cross-fitted copies of the gain (at the chosen gain) and the whole drives each
        held out (σ's scale then rests on unseen drives); none where the gain was not
        cross-fitted (σ's calibration then makes its own folds)."""
        return list(self._crossfit)

    def correction_deltas(self, recording: Recording
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(Δ = β_ref − β̂_core, Δ̂ = the correction at gain 1) of this fitted observer on the
        usable reference samples of ``recording``, estimated as the monitored observer
        estimates them (the estimate's diagnostic ``ekf_beta_rad`` is the core's β̂): what the
        gain of the correction is chosen on (:func:`.support.choose_gain`)."""
        self._check_fitted()
        sub, flags = self._monitored_view(recording)
        gain, self._gain = self._gain, 1.0
        try:
            est = self._estimate(sub, flags)
        finally:
            self._gain = gain
        core = est.diagnostics["ekf_beta_rad"]
        m = usable_reference(sub, self.min_speed_mps) & np.isfinite(est.beta_rad)
        return (sub["beta_ref_rad"] - core)[m], (est.beta_rad - core)[m]

    def _core_state(self) -> dict[str, Any]:
        """What an artifact stores of the physics core (nothing without one)."""
        if self._core is None:
            return {}
        return {"ekf_params": self._core.params.to_dict(), "ekf_fit": self._core.fit_info}

    def _load_core_state(self, info: Mapping[str, Any]) -> None:
        """The physics core's parameters and the gain from an artifact's ``info``."""
        if self._core is not None:
            try:
                self._core.set_params(NoiseParams(**info["ekf_params"]))
            except (KeyError, TypeError) as e:
                raise ArtifactError(f"{self.name} artifact lacks or garbles {e}") from None
            self._core.fit_info = dict(info.get("ekf_fit", {}))
        self._gain = float(info.get("correction_gain", 1.0))  # artifacts before it: 1

    def _with_core(self, beta_net: NDArray[np.float64], rec: Recording,
                   faults: NDArray[np.int32], diagnostics: dict[str, Any]
                   ) -> NDArray[np.float64]:
        """β̂ = β̂_EKF + g·(β̂_net − β̂_EKF) over ``rec`` (the core's β̂ into ``diagnostics``
        as ``ekf_beta_rad``); ``beta_net`` itself without a core."""
        if self._core is None:
            return beta_net
        core = self._core.filter_outputs(rec, faults).beta_rad
        diagnostics["ekf_beta_rad"] = core
        return core + self._gain * (beta_net - core)

    def _reset_core(self) -> None:
        """Start of a drive for the core's streaming step."""
        if self._core is not None:
            self._core.reset()

    def _step_core(self, beta_net: float, sample: Mapping[str, float], faults: int) -> float:
        """:meth:`_with_core` of one sample (the core's streaming step)."""
        if self._core is None:
            return beta_net
        core = float(self._core.filter_step(sample, faults)[0])
        return core + self._gain * (beta_net - core)

    # ------------------------------------------------------------ export
    #: Kind of network and the extra input column, for :meth:`export_description`.
    export_kind: ClassVar[str] = "mlp"
    export_extra: ClassVar[ExtraFeature] = "beta_kin_rad"

    @abstractmethod
    def _network_spec(self) -> DenseChain | GRUNet | TCNNet:
        """The trained network's description (:mod:`.spec`), for export."""

    def _export_extras(self) -> dict[str, Any]:
        """Observer-specific fields of :class:`~.spec.LearnedExport` (warm-up, rate options)."""
        return {}

    def export_description(self) -> LearnedExport:
        """The trained observer as plain arrays and numbers (:class:`~.spec.LearnedExport`):
        what a deployment target needs to reproduce :meth:`estimate` from raw measurements."""
        self._check_fitted()
        assert self._in_stats is not None and self._y_stats is not None
        if self.physics_core is not None:
            raise ConfigError(f"{self.name} with physics_core={self.physics_core!r}"
                              ": its export (the filter beside the network) is not written "
                              "yet; export a model trained without physics_core, or hybrid-tcn "
                              "(its filter is in its graph)")
        v = self.vehicle
        return LearnedExport(
            observer=self.name, kind=self.export_kind,  # type: ignore[arg-type]
            channels=tuple(self._channels), extra_feature=self.export_extra,
            network=self._network_spec(), inputs=self._in_stats, target=self._y_stats,
            vehicle=v.to_dict(), lf_m=float(v.lf_m), lr_m=float(v.lr_m),
            speed_weights=speed_weights(self._channels, v),
            envelope_margin_sigma=self.envelope_margin_sigma,
            min_speed_mps=self.min_speed_mps, config=self.get_config(),
            training=dict(self.training_info), n_train_samples=self._info.get("n_train"),
            sigma=None if self.sigma_model.uses_own_sigma else self.sigma_model,
            monitor=self.monitor_thresholds.to_dict(), **self._export_extras())

    # ------------------------------------------------------------ compatibility
    def _missing_message(self, where: str, missing: Sequence[str], present: Iterable[str]) -> str:
        return (f"{where}: {self.name} was trained on channels {', '.join(self._channels)}; "
                f"this log lacks {', '.join(missing)} (present: "
                f"{', '.join(c for c in present if c != 't_s')}); map the missing channel(s) "
                "or retrain with inputs this log has")

    def _check_recording(self, rec: Recording) -> None:
        self._check_fitted()
        missing = [c for c in self._channels if c not in rec]
        if missing:
            raise ArtifactError(self._missing_message(rec.meta.name, missing, rec.names))
        check_compatible(self, rec)

    def _check_sample(self, sample: Mapping[str, float]) -> None:
        if self._checked_stream:
            return
        self._check_fitted()
        missing = [c for c in self._channels if c not in sample]
        if missing:
            raise ArtifactError(self._missing_message(
                f"sample at t={sample.get('t_s', float('nan')):.3f} s", missing, sample))
        self._checked_stream = True

    def _usable(self, recordings: Sequence[Recording] | None) -> list[Recording]:
        """The ``recordings`` that hold every input (validation logs without one are left
        out)."""
        return [r for r in recordings or () if all(c in r for c in self._channels)]

    # ------------------------------------------------------------ validity
    def _valid(self, xs: NDArray[np.float64], speed_mps: NDArray[np.float64],
               beta: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Inside the training envelope (every standardised input within
        [min − k, max + k] of its training range, k = ``envelope_margin_sigma``), driving
        forward at ``min_speed_mps`` or more (the networks learn from forward driving; a
        signed speed below it, reversing included, is outside what they saw), and a finite
        output."""
        assert self._in_stats is not None
        return (self._in_stats.inside(xs, self.envelope_margin_sigma)
                & (speed_mps >= self.min_speed_mps) & np.isfinite(beta))

    def _speed(self, rec: Recording) -> NDArray[np.float64]:
        return input_speed(rec, self._channels, self.vehicle)

    def _sigma_state(self, recording: Recording) -> tuple[NDArray[np.float64],
                                                          NDArray[np.float64]]:
        """(ay, speed) for σ from the network's own inputs only (ay 0 where it does not read
        it), as the exported graph computes them."""
        ay = (np.asarray(recording["ay_mps2"], dtype=np.float64) if "ay_mps2" in self._channels
              else np.zeros(len(recording)))
        return ay, self._speed(recording)

    def _sample_sigma_state(self, sample: Mapping[str, float]) -> tuple[float, float]:
        return (float(sample["ay_mps2"]) if "ay_mps2" in self._channels else 0.0,
                self._sample_speed(sample))

    def _sample_speed(self, sample: Mapping[str, float]) -> float:
        if self._speed_get is None:
            self._speed_get = input_speed_getter(self._channels, self.vehicle)
        return self._speed_get(sample)

    # ------------------------------------------------------------ persistence
    @abstractmethod
    def _new_model(self) -> ModelT:
        """A fresh network (initialised from the global torch seed) for the configuration and
        the chosen inputs."""

    @abstractmethod
    def _refresh_inference(self) -> None:
        """Rebuild what inference runs (packed weights, streaming buffers) from
        :attr:`model`, after training or loading."""

    @property
    def n_input_columns(self) -> int:
        """Columns of the standardised input: the channels and the extra feature."""
        return len(self._channels) + 1

    def _get_state(self) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        assert self.model is not None and self._in_stats is not None
        assert self._y_stats is not None
        arrays = {**state_arrays(self.model), **self._in_stats.to_arrays("inputs"),
                  **self._y_stats.to_arrays("target")}
        return arrays, {**self._info, "channels": list(self._channels), **self._core_state()}

    def _set_state(self, arrays: dict[str, NDArray[Any]], info: dict[str, Any]) -> None:
        self._load_state(arrays, info)
        self._fitted = True

    def _load_state(self, arrays: dict[str, NDArray[Any]], info: dict[str, Any]) -> None:
        """An artifact's fitted state (channels, statistics, physics core, weights) loaded,
        the observer not marked fitted (:meth:`_set_state` does; a warm start fits on)."""
        try:
            self._channels = tuple(info["channels"])
            self._in_stats = Standardizer.from_arrays(arrays, "inputs")
            self._y_stats = Standardizer.from_arrays(arrays, "target")
        except KeyError as e:
            raise ArtifactError(f"{self.name} artifact lacks {e}") from None
        if self._in_stats.mean.shape != (self.n_input_columns,):
            raise ArtifactError(f"{self.name} artifact: input statistics for "
                                f"{self._in_stats.mean.shape} columns, channels "
                                f"{list(self._channels)} + {self.extra_feature}")
        self._load_core_state(info)
        self.model = self._new_model()
        load_state_arrays(self.model, arrays)
        self.model.eval()
        self._refresh_inference()
        self._info = {k: v for k, v in info.items()
                      if k not in ("channels", "ekf_params", "ekf_fit")}

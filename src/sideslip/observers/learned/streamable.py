"""Learned observers trained on their own features, in memory or streamed from disk.

A :class:`StreamableObserver` learns from what :meth:`~StreamableObserver._features` computes
per recording: independent feature rows (:meth:`~StreamableObserver.training_rows`, the
default) or whole sequences (an observer that sets :attr:`~StreamableObserver.stream_files`
to :class:`~sideslip.training.stream.SequenceFiles` and writes them in
:meth:`~StreamableObserver.write_training`). Its fit (:meth:`~StreamableObserver._fit_network`)
fixes the inputs, standardises on the training samples, trains the network
(:meth:`~StreamableObserver._train_network`) and then fits the physics core; ``fit_streamed``
trains the same network on the files a fleet's drives were written to
(:mod:`sideslip.commands.fleet_train`), the standardisation from a first pass. Which observers
are streamable is their registry trait ``streamable`` (tested to agree with this class).
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable, Collection, Mapping, Sequence
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from ...errors import ChannelMissingError, ConfigError
from ...kernels.cache import refresh_kernel_cache
from ...signals.recording import Recording
from ...training.stream import RowFiles, SequenceFiles, write_rows
from .common import LearnedObserver, ModelT
from .features import Standardizer, training_mask
from .inputs import inputs_of_channel_sets
from .support import Crossfitted


class StreamableObserver(LearnedObserver[ModelT]):
    """A learned observer trained on its own feature rows or sequences (module docstring)."""

    #: How its training data lie on disk for ``fit_streamed``: feature rows
    #: (:class:`~sideslip.training.stream.RowFiles`) or whole sequences
    #: (:class:`~sideslip.training.stream.SequenceFiles`).
    stream_files: ClassVar[type[RowFiles] | type[SequenceFiles]] = RowFiles

    # ------------------------------------------------------------ fit in memory
    def _fit_network(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                     pretrained: dict[str, Any] | None) -> tuple[int, Crossfitted | None]:
        """Inputs and statistics from ``train`` (:meth:`_fit_statistics`), the network
        trained on :meth:`_training_data`, then the physics core fitted on ``train``."""
        x, y = self._fit_statistics(train)
        data, val = self._training_data(train, validation, x, y)
        self._train_network(data, val, {"speed_source": sorted(
            {r.meta.speed_source for r in train if r.meta.speed_source})})
        self._fit_core(train, validation)
        return int(x.shape[0]), None

    @abstractmethod
    def _training_data(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                       x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[Any, Any]:
        """What :meth:`_train_network` trains on (and validates on, None: nothing) from the
        ``train`` recordings, their usable feature rows ``x`` and β_ref ``y``, and
        ``validation``."""

    def _fit_core(self, train: Sequence[Recording],
                  validation: Sequence[Recording] | None) -> None:
        """After the network is trained: fit the physics core on ``train`` (its own σ is
        not used: ``calibrate=False``)."""
        if self._core is not None:
            self._core.fit(train, validation, calibrate=False)
            self._info["ekf"] = self._core.describe()

    # ------------------------------------------------------------ fit from a stream
    @abstractmethod
    def fit_streamed(self, train: Any, validation: Any = None, *,
                     info: Mapping[str, Any] | None = None) -> Self:
        """Train on the files of :attr:`stream_files` (:meth:`write_training` of every
        training piece; inputs fixed by :meth:`fix_inputs`), never holding them."""

    def write_training(self, path: str, pieces: Sequence[Recording]) -> int:
        """Write the training data of ``pieces`` to ``path`` (nothing where there is none):
        their feature rows and β_ref (:meth:`training_rows`,
        :func:`~sideslip.training.stream.write_rows`). Returns the rows written."""
        rows = [self.training_rows(p) for p in pieces]
        x = np.concatenate([r[0] for r in rows]) if rows else np.empty((0, 0))
        if x.shape[0]:
            write_rows(path, x, np.concatenate([r[1] for r in rows]))
        return int(x.shape[0])

    @abstractmethod
    def _features(self, rec: Recording) -> NDArray[np.float64]:
        """Raw inputs [channels..., the extra feature] per sample, (n, n_channels + 1)."""

    def _training_samples(self, recs: Sequence[Recording]) -> tuple[NDArray[np.float64],
                                                                    NDArray[np.float64]]:
        """Feature rows and β_ref of the samples usable for training (:func:`training_mask`),
        over all ``recs``."""
        xs, ys = [], []
        for r in recs:
            f = self._features(r)
            m = training_mask(r, f, self.min_speed_mps)
            xs.append(f[m])
            ys.append(np.asarray(r["beta_ref_rad"])[m])
        n_cols = len(self._channels) + 1
        return (np.concatenate(xs) if xs else np.empty((0, n_cols)),
                np.concatenate(ys) if ys else np.empty(0))

    def fix_inputs(self, channel_sets: Sequence[tuple[str, Collection[str]]]) -> None:
        """Choose the input channels from each training recording's (name, channels)
        (:func:`inputs_of_channel_sets`), before :meth:`training_rows` of a data set read
        drive by drive."""
        self._channels, how = inputs_of_channel_sets(channel_sets, self.inputs)
        lacking = [c for c in self._required_single() if c not in self._channels]
        if lacking:
            raise ChannelMissingError(
                f"{self.name}: the training logs lack {', '.join(lacking)}, which its "
                f"{self.extra_feature} input needs (inputs found: {', '.join(self._channels)});"
                " map the channel or train another observer (hybrid-mlp needs only "
                "steer_angle_rad and a speed)")
        self._info = {"inputs_chosen": how}

    def training_rows(self, recording: Recording) -> tuple[NDArray[np.float64],
                                                           NDArray[np.float64]]:
        """The feature rows and β_ref of ``recording``'s samples usable for training (inputs
        fixed by :meth:`fix_inputs` or a fit)."""
        return self._training_samples([recording])

    def _fit_statistics(self, train: Sequence[Recording]) -> tuple[NDArray[np.float64],
                                                                   NDArray[np.float64]]:
        """Fix the channel set, collect the training samples and fit the input (and, with
        ``standardize_target``, target) standardisation on them; returns (features, β_ref)."""
        self.fix_inputs([(r.meta.name, frozenset(r.names)) for r in train])
        x, y = self._training_samples(train)
        self._check_count(x.shape[0])
        self._set_statistics(Standardizer.fit(x), Standardizer.fit(y))
        return x, y

    def _fit_from_stream(self, train: RowFiles, validation: RowFiles | None,
                         source: Callable[[Any], Any],
                         info: Mapping[str, Any] | None) -> Self:
        """What ``fit_streamed`` of a learned observer does: the standardisation from the
        first pass over ``train`` (its moments), then :meth:`_train_network` on
        ``source(train)`` (and ``source(validation)``): the files as the training loop reads
        them."""
        refresh_kernel_cache()  # before the training loop's first compiled call
        mx, my = train.moments()
        self._check_count(mx.n)
        self._set_statistics(Standardizer.from_moments(mx), Standardizer.from_moments(my))
        self._train_network(source(train), None if validation is None or not len(validation)
                            else source(validation),
                            {**(info or {}), "buffer_rows": train.buffer_rows})
        self._fitted = True
        self._sigma_note = "not calibrated (trained on a stream: σ from held-out residuals, set_sigma)"
        return self

    @abstractmethod
    def _train_network(self, data: Any, validation: Any, info: Mapping[str, Any]) -> None:
        """A new network (initialised from the training seed) trained on ``data`` (a source
        of the observer's training loop, in memory or streamed), recording ``info``."""

    def _check_count(self, n: int) -> None:
        if n < 2:
            raise ConfigError(f"{self.name}: only {n} usable training samples (speed "
                              f"≥ {self.min_speed_mps} m/s with a finite reference)")

    def _set_statistics(self, inputs: Standardizer, target: Standardizer) -> None:
        """The input standardisation, and the target's where ``standardize_target``."""
        self._in_stats = inputs
        self._y_stats = (target if self.config.standardize_target else
                         Standardizer.scale_only())

    def _refuse_core_on_stream(self) -> None:
        if self._core is not None:
            raise ConfigError(f"{self.name}: physics_core={self.physics_core!r} "
                              "fits its filter on recordings; a streamed fit (train --stream) "
                              "trains the network alone: drop --stream, or physics_core")


"""``hybrid-tcn``: a causal temporal network on the EKF, mirror-symmetric, with its own σ.

Beyond the paper: where the hybrid MLP sees one instant and β_kin, this observer sees the last
seconds of the measurements *and* of a physics filter running alongside, and corrects the
filter::

    f_k   = [measurements, β_kin, β̇_kin, β̂_EKF, ln σ_EKF, Cf/Cf0, Cr/Cr0, ν_ay, ν_r, dyn]_k
    z_k   = standardise(f_k)                                   (mirror-consistent statistics)
    (μ, s) = TCN(z_{k−R+1…k})                                  causal, receptive field R
    μ_k   = (μ(z) − μ(S·z)) / 2,   s_k = (s(z) + s(S·z)) / 2   (odd and even under S)
    β̂_k   = β̂_EKF,k + g · σ_Δ · μ_k,   σ_own,k = σ_Δ · exp(s_k)

* **Physics as input**: the EKF-DBM (:mod:`~sideslip.observers.filters.ekf`, fitted on the
  training split first, from its default start only: ``ekf={"fit_starts": 1}``) runs
  alongside; its β̂, filter σ, cornering-stiffness states and
  innovations are inputs, and the network learns the residual Δ = β_ref − β̂_EKF (σ_Δ its
  training-split standard deviation) — where the data say nothing new the estimate stays the
  filter's. β̇_kin is the Graber side-slip rate (:func:`~.features.kinematic_sideslip_rate`).
* **Temporal context**: a dilated causal TCN (:class:`~.networks.HybridTCN`, kernel 3,
  dilations 1…32: R = 127 steps, 2.5 s at 50 Hz, with residual connections), trained on
  windows whose first R − 1 steps only warm the history (:mod:`sideslip.training.windows`);
  inference runs over whole drives from a zero history, batch (the lag-stacked dense layers of
  :class:`~.kernels.PackedTCN`) and streaming (:func:`~.kernels.tcn_step`, ring buffers) alike.
* **Mirror symmetry by construction** (:mod:`sideslip.signals.mirror`): S negates ay, ψ̇, δ and
  the odd features (β_kin, β̇_kin, β̂_EKF, the innovations) and swaps left and right wheels;
  the statistics are those of the training samples and their mirror images (odd columns have
  mean 0, swapped pairs share theirs), so standardise(S·f) = S·standardise(f) exactly and
  β̂(S·x) = −β̂(x) wherever the filter is odd.
* **Its own σ**: the second output is trained with the Gaussian NLL on the residuals of the
  mean; :meth:`Observer.fit <sideslip.observers.Observer.fit>` then calibrates it on the
  validation part like every observer's (:mod:`sideslip.observers.uncertainty`).
* **A correction only as strong as its support** (:mod:`.support`): the gain g ∈ [0, 1]
  shrinks the learned correction toward the filter. ``correction_gain="auto"`` chooses it on
  whole training drives held out of training: cross-fitted over :data:`CROSSFIT_FOLDS` folds of
  drives where the labelled data are small (≤ :data:`CROSSFIT_MAX_SAMPLES` samples: a few
  minutes of labels get a g well below 1 when the network merely memorised them), else on the
  validation part; a number fixes it (1: as trained). ``even_offset``: :class:`~.networks.HybridTCN`.
  ``capacity="auto"`` chooses the network's size the same way (the smaller where a few minutes
  of labels support no more).
* **No labels**: pre-trained on the simulated twin, fine-tuned on the car's unlabelled drives
  (``finetune_objective="self-supervised"``, :mod:`.adaptation`).
* **Ablations** (configuration): ``kernel=1`` (no temporal context), ``ekf_features=False``
  (β_kin, β̇_kin only; the target is β itself), ``symmetric=False``.
* **Validity**: inside the training envelope (``envelope_margin_sigma``), speed ≥ 3 m/s, a
  finite output, the filter in its dynamic mode, and not in the first R − 1 steps of a drive.
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...signals.mirror import mirror_columns, mirror_rows
from ...signals.recording import Recording
from ...training.config import TrainConfig
from ...training.loop import TrainHistory, seed_everything, thread_limit
from ...training.sequences import SequenceData
from ...training.windows import train_windows
from ...vehicle.presets import VehicleParams
from ..base import SPEED_NEED, Estimate, StepResult
from ..filters import kernels as ekf_kn
from ..filters.ekf import EKFDBMObserver
from ..kinematic import kinematic_sideslip_scalar
from ..learned_presets import TCN_FINETUNE_PRESETS, TCN_PRESETS
from .adaptation import fit_self_supervised
from .common import LearnedObserver
from .configs import LearnedConfig, TCNConfig
from .features import (
    Standardizer,
    finite_inputs,
    floored_std,
    kinematic_input,
    rate_input,
    sample_rate_input,
    training_mask,
)
from .inputs import training_inputs
from .kernels import PackedTCN, tcn_step_row
from .networks import HybridTCN, tcn_spec
from .spec import TCNNet, TCNShape, mirror_combine
from .support import (
    CROSSFIT_FOLDS,
    CROSSFIT_MAX_SAMPLES,
    Crossfitted,
    choose_capacity,
)
from .tcn_features import ODD_FEATURES, SIGMA_FILTER_FLOOR_RAD, feature_names

FloatArray = NDArray[np.float64]

__all__ = ["CROSSFIT_FOLDS", "CROSSFIT_MAX_SAMPLES", "HybridTCNObserver"]
#: The network sizes ``capacity="auto"`` chooses between (:func:`.support.choose_capacity`):
#: the receptive field is the same, the weights ~1/10 in ``small``.
CAPACITIES: dict[str, dict[str, Any]] = {"small": {"channels": 8, "head": (8,)},
                                         "default": {"channels": 32, "head": (32,)}}


def symmetric_standardizer(x: FloatArray, signs: FloatArray,
                           source: NDArray[np.int64]) -> Standardizer:
    """Statistics of the rows of ``x`` together with their mirror images, made exactly
    mirror-consistent: mean m = (m̂ + S·m̂)/2 (0 for odd columns, shared by swapped pairs),
    variance likewise averaged over swapped pairs, so standardise(S·x) = S·standardise(x)."""
    both = np.concatenate([x, mirror_rows(x, signs, source)])
    m = both.mean(axis=0)
    mean = 0.5 * (m + mirror_rows(m, signs, source))
    var = np.mean((both - mean) ** 2, axis=0)
    std = np.sqrt(0.5 * (var + var[source]))
    std = floored_std(std, mean)
    zs = (both - mean) / std
    return Standardizer(mean, std, zs.min(axis=0), zs.max(axis=0))


class HybridTCNObserver(LearnedObserver[HybridTCN]):
    """The temporal, physics-informed, mirror-symmetric hybrid observer (module docstring).

    Keyword arguments: ``preset`` (``"paper"`` | ``"quick"``), the training fields of
    :class:`~sideslip.training.config.TrainConfig`, ``inputs`` (:mod:`~.common`), and
    ``channels`` (32), ``kernel`` (3), ``dilations`` ((1, 2, 4, 8, 16, 32)), ``head``
    ((32,)), ``window_len`` (384), ``symmetric`` (True), ``ekf_features`` (True), ``ekf``
    (keyword arguments of the inner :class:`~sideslip.observers.filters.ekf.EKFDBMObserver`),
    ``min_speed_mps``, ``envelope_margin_sigma``; a warm start: ``init`` (a pre-trained
    artifact of this observer to start from, None), ``init_statistics`` (``"refit"`` |
    ``"keep"``), ``finetune`` (training overrides of :attr:`finetune_config`, {}).
    """

    name: ClassVar[str] = "hybrid-tcn"
    presets: ClassVar[dict[str, TrainConfig]] = TCN_PRESETS
    finetune_presets: ClassVar[dict[str, TrainConfig]] = TCN_FINETUNE_PRESETS
    required_channels: ClassVar[tuple[tuple[tuple[str, ...], ...], ...]] = (
        (("steer_angle_rad",),), (("ay_mps2",),), (("yaw_rate_radps",),), SPEED_NEED)
    config_type: ClassVar[type[LearnedConfig]] = TCNConfig
    config: TCNConfig
    extra_feature: ClassVar[str] = "β_kin, β̇_kin and the EKF's outputs"

    def __init__(self, vehicle: VehicleParams, **config: Any) -> None:
        super().__init__(vehicle, **config)
        self._ekf = EKFDBMObserver(vehicle, **self.config.ekf)
        self._core = self._ekf  # its parameters stored as every core's (LearnedObserver)
        self.history: TrainHistory | None = None
        self._packed: PackedTCN | None = None
        self._rf = 0
        self._even = 0.0  # μ's even offset (HybridTCN), from the spec

    @property
    def has_physics_core(self) -> bool:
        """The filter runs always; its β̂ is the core of β̂ with its features only."""
        return self.config.ekf_features

    # ------------------------------------------------------------ features
    @property
    def feature_names(self) -> tuple[str, ...]:
        """The columns of f (module docstring) in order."""
        return feature_names(self._channels, self.config.ekf_features)

    @property
    def receptive_field(self) -> int:
        """Steps one output depends on (:attr:`~.spec.TCNNet.receptive_field` of the fitted
        network; 0 before fitting)."""
        return self._rf

    def _mirror(self) -> tuple[FloatArray, NDArray[np.int64]]:
        return mirror_columns(self.feature_names, ODD_FEATURES)

    def _ekf_columns(self, out: NDArray[np.float64] | ekf_kn.FilterOutputs) -> list[Any]:
        """The EKF feature columns (:data:`.tcn_features.EKF_FEATURES`) from the filter's outputs (rows of
        :class:`FilterOutputs`, or one row of them): stiffnesses over the vehicle's, innovations
        0 where there was no update."""
        o = ekf_kn.FilterOutputs(*out)
        v = self.vehicle
        return [o.beta_rad, np.log(np.maximum(o.sigma_filter_rad, SIGMA_FILTER_FLOOR_RAD)),
                o.stiffness_front_npr / v.cornering_stiffness_front_npr,
                o.stiffness_rear_npr / v.cornering_stiffness_rear_npr,
                np.where(np.isfinite(o.innovation_ay_mps2), o.innovation_ay_mps2, 0.0),
                np.where(np.isfinite(o.innovation_yaw_rate_radps),
                         o.innovation_yaw_rate_radps, 0.0),
                np.where(o.mode == ekf_kn.MODE_DYNAMIC, 1.0, 0.0)]

    def _features_and_filter(self, rec: Recording, faults: NDArray[np.int32] | None
                             ) -> tuple[FloatArray, ekf_kn.FilterOutputs]:
        """Raw features f (n, n_features) and the filter's outputs."""
        filt = self._ekf.filter_outputs(rec, faults)
        cols = [rec.matrix(self._channels), kinematic_input(rec, self.vehicle)[:, None],
                rate_input(rec, self.vehicle, channels=self._channels)[:, None]]
        if self.config.ekf_features:
            cols.append(np.column_stack(self._ekf_columns(filt)))
        return np.column_stack(cols), filt

    def _standardised(self, f: FloatArray) -> FloatArray:
        assert self._in_stats is not None
        return finite_inputs(self._in_stats.transform(f))

    # ------------------------------------------------------------ learning
    def _fit(self, train: Sequence[Recording],
             validation: Sequence[Recording] | None = None) -> None:
        """The learned observers' fit (:meth:`~.common.LearnedObserver._fit`); with
        ``finetune_objective="self-supervised"`` the fine-tune on unlabelled drives of
        :func:`.adaptation.fit_self_supervised` instead."""
        if self.config.finetune_objective == "self-supervised":
            fit_self_supervised(self, train, validation)
            return
        super()._fit(train, validation)

    def _fit_network(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                     pretrained: dict[str, Any] | None
                     ) -> tuple[int, Crossfitted | None]:
        """Fit the filter on ``train``, then the network on windows of the ``train`` pieces
        (``validation``: its loss per epoch, and early stopping where configured).

        From a warm start (``pretrained``: ``init``'s state loaded) the network starts from
        its weights, reads its channels, refits its standardisation on ``train``
        (``init_statistics="refit"``, the default) or keeps it (``"keep"``), and trains with
        :attr:`finetune_config`; the filter is refitted on ``train``."""
        start = pretrained is not None
        self._channels, how = training_inputs(train, self._channels if start else self.inputs)
        if start:
            how = "those of the pre-trained model (configuration key init)"
        missing = [c for c in ("ay_mps2", "yaw_rate_radps") if c not in self._channels]
        if missing:
            raise ConfigError(f"{self.name}: its inputs must include {', '.join(missing)} "
                              "(the EKF and β̇_kin read them)")
        self._info = {"inputs_chosen": how}
        self._ekf.fit(train, validation, calibrate=False)  # its own σ is not used here
        # the pieces as the monitored observer sees them: skipped rows out, the monitor's
        # bits in (the filter gates on them)
        views = [self._monitored_view(r) for r in train]
        pieces = [v for v, _ in views]
        parts = [self._features_and_filter(v, bits) for v, bits in views]
        feats = [f for f, _ in parts]
        resid = [self._target(r, filt) for r, (_, filt) in zip(pieces, parts, strict=True)]
        masks = [training_mask(r, f, self.min_speed_mps) & np.isfinite(y)
                 for r, f, y in zip(pieces, feats, resid, strict=True)]
        x_all = np.concatenate([f[m] for f, m in zip(feats, masks, strict=True)])
        if x_all.shape[0] < 2:
            raise ConfigError(f"{self.name}: only {x_all.shape[0]} usable training samples")
        if not start or self.config.init_statistics == "refit":
            signs, source = self._mirror()
            self._in_stats = symmetric_standardizer(x_all, signs, source)
            y_all = np.concatenate([y[m] for y, m in zip(resid, masks, strict=True)])
            s = float(np.sqrt(np.mean(y_all**2)))  # mean 0: the target is odd under S
            self._y_stats = Standardizer.scale_only(max(s, 1e-6))
        crossfitted = None
        if self.config.capacity == "auto" and not start:
            size, how, crossfitted = choose_capacity(self, train, int(x_all.shape[0]),
                                                     CAPACITIES)
            self._configure(**CAPACITIES.get(size or "", {}))
            self._info["capacity_chosen"] = f"{size or 'as configured'}: {how}"
        config = self.finetune_config if start else self.train_config
        rng = seed_everything(config.seed)
        if not start:
            self.model = self._new_model()
        seqs = [self._sequence(f, y, m) for f, y, m in zip(feats, resid, masks, strict=True)]
        vseqs = []
        for r, bits in map(self._monitored_view, self._usable(validation)):
            f, filt = self._features_and_filter(r, bits)
            y = self._target(r, filt)
            vseqs.append(self._sequence(f, y, training_mask(r, f, self.min_speed_mps)
                                        & np.isfinite(y)))
        assert self.model is not None
        self.history = train_windows(self.model, seqs, vseqs or None, config,
                                     window_len=self.config.window_len,
                                     burn_in=tcn_spec(self.model).receptive_field - 1,
                                     rng=rng, desc=self.name)
        self._refresh_inference()
        self._info.update({"n_train": int(x_all.shape[0]),
                           "n_validation": int(sum(int(v.mask.sum()) for v in vseqs)),
                           "receptive_field_steps": self.receptive_field,
                           "ekf": self._ekf.describe(),
                           "history": self.history.to_dict()})
        if pretrained is not None:
            self._info["init"] = {"artifact": str(self.config.init),
                                  "statistics": self.config.init_statistics,
                                  "finetune": config.to_dict(), "pretrained": pretrained}
        return int(x_all.shape[0]), crossfitted

    def _target(self, rec: Recording, filt: ekf_kn.FilterOutputs) -> FloatArray:
        beta = np.asarray(rec["beta_ref_rad"], dtype=np.float64)
        return beta - filt.beta_rad if self.config.ekf_features else beta

    def _sequence(self, f: FloatArray, y: FloatArray, mask: NDArray[np.bool_]) -> SequenceData:
        assert self._y_stats is not None
        ys = np.nan_to_num(y / self._y_stats.std[0])
        return SequenceData(self._standardised(f).astype(np.float32), ys.astype(np.float32),
                            mask)

    def network_shape(self) -> TCNShape:
        """The network's architecture as configured (:class:`~.spec.TCNShape`), over the
        feature columns of the chosen inputs."""
        c = self.config
        return TCNShape(len(self.feature_names), c.channels, c.kernel, c.dilations, c.head,
                        symmetric=c.symmetric, even_offset=c.even_offset)

    def _new_model(self) -> HybridTCN:
        shape = self.network_shape()
        return HybridTCN(shape, self._mirror() if shape.symmetric else None)

    def _refresh_inference(self) -> None:
        assert self.model is not None
        spec = tcn_spec(self.model)
        self._packed = PackedTCN.of(spec)
        self._even = spec.even_offset
        self._rf = spec.receptive_field
        self._signs, self._source = self._mirror()
        n = len(self._channels)
        self._x1 = np.zeros(len(self.feature_names))
        self._x1_mv = self._x1.data
        self._pack_row = struct.Struct(f"={n}d").pack_into
        self._get_row = operator.itemgetter(*self._channels)
        self._with_ax = "ax_mps2" in self._channels
        self._i_delta = self._channels.index("steer_angle_rad")

    def _network_spec(self) -> TCNNet:
        assert self.model is not None
        return tcn_spec(self.model)

    # ------------------------------------------------------------ estimation
    def _combine(self, out: FloatArray, out_m: FloatArray | None,
                 ekf_beta: FloatArray | float) -> tuple[Any, Any]:
        """(β̂, σ_own) from the network's outputs on z (and S·z)."""
        assert self._y_stats is not None
        s = float(self._y_stats.std[0])
        if out_m is None:
            mu, log_sigma = out[..., 0], out[..., 1]
        else:
            mu, log_sigma = mirror_combine(out, out_m, self._even)
        base = ekf_beta if self.config.ekf_features else 0.0
        return base + (s * self._gain) * mu, s * np.exp(log_sigma)

    def _estimate(self, recording: Recording, faults: NDArray[np.int32]) -> Estimate:
        self._check_recording(recording)
        assert self._packed is not None
        f, filt = self._features_and_filter(recording, faults)
        z = self._standardised(f)
        with thread_limit(1):  # small products: one BLAS thread, none competing
            out = self._packed.run(z)
            out_m = (self._packed.run(mirror_rows(z, self._signs, self._source))
                     if self.config.symmetric else None)
        beta, sigma = self._combine(out, out_m, filt.beta_rad)
        assert self._in_stats is not None
        valid = (self._valid(self._in_stats.transform(f), self._speed(recording), beta)
                 & (filt.mode == ekf_kn.MODE_DYNAMIC))
        valid[:self.receptive_field - 1] = False
        return Estimate(recording.t_s, beta, sigma, valid,
                        diagnostics={"ekf_beta_rad": filt.beta_rad,
                                     "beta_kin_rad": f[:, len(self._channels)]},
                        observer=self.name)

    def _reset(self) -> None:
        self._checked_stream = False
        self._speed_get = None
        self._ekf.reset()
        if self._packed is not None:
            self._state = self._packed.new_state()
            self._state_m = self._packed.new_state()
        self._k = 0

    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        """One sample: the filter's step, the feature row, the network's step on z (and on
        S·z) in one compiled call (:func:`~.kernels.tcn_step_row`) — the batch path's
        arithmetic (to the rounding of the BLAS)."""
        self._check_sample(sample)
        pk, st, x = self._packed, self._in_stats, self._x1
        assert pk is not None and st is not None
        n = len(self._channels)
        self._pack_row(self._x1_mv, 0, *self._get_row(sample))
        v = self.vehicle
        x[n] = kinematic_sideslip_scalar(x[self._i_delta], v.lf_m, v.lr_m)
        speed = self._sample_speed(sample)
        x[n + 1] = sample_rate_input(sample, v, speed_mps=speed, with_ax=self._with_ax)
        row = self._ekf.filter_step(sample, faults)
        if self.config.ekf_features:
            x[n + 2:] = self._ekf_columns(row)
        out, out_m, inside = tcn_step_row(
            x, st.mean, st.std, st.lo, st.hi, self.envelope_margin_sigma,
            self._signs, self._source, self.config.symmetric, self._state,
            self._state_m, pk.convs.theta, pk.convs.layout, pk.lags, pk.lag_off, pk.residual,
            pk.hist_off, pk.head.theta, pk.head.layout)
        filt = ekf_kn.FilterOutputs(*row)
        beta, sigma = self._combine(out, out_m if self.config.symmetric else None,
                                    float(filt.beta_rad))
        valid = (inside and speed >= self.min_speed_mps and math.isfinite(beta)
                 and filt.mode == ekf_kn.MODE_DYNAMIC and self._k >= self.receptive_field - 1)
        self._k += 1
        return StepResult(float(beta), float(sigma), bool(valid))

    # ------------------------------------------------------------ persistence
    @property
    def n_input_columns(self) -> int:
        """Columns of the standardised input: the features (:attr:`feature_names`)."""
        return len(self.feature_names)

    # ------------------------------------------------------------ export
    def export_description(self) -> Any:
        """The trained observer for export (:class:`~.spec.LearnedExport` of kind ``"tcn"``):
        the network, its feature columns and statistics, the mirror map, the inner filter as
        its compiled loop runs it (and the monitor bits that gate it), the warm-up of R − 1
        steps, β̇_kin's options and the σ model with its own-σ coefficient."""
        from dataclasses import replace

        from ..filters.ekf import GATED_FAULTS
        from .features import RATE_MIN_SPEED_MPS

        n = len(self._channels)
        return replace(
            super().export_description(), kind="tcn", sigma=self.sigma_model,
            warmup_steps=max(self.receptive_field - 1, 0),
            rate={"small_angle": False, "min_speed_mps": RATE_MIN_SPEED_MPS},
            feature_names=self.feature_names[n:],
            mirror=self._mirror() if self.config.symmetric else None,
            filter=self._ekf.setup(), filter_gated_bits=GATED_FAULTS,
            filter_features=self.config.ekf_features, correction_gain=self._gain)


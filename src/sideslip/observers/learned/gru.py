"""The hybrid GRU baseline (Graber et al. 2019), the paper's second reference observer.

T. Graber, S. Lupberger, M. Unterreiner, D. Schramm, "A hybrid approach to side-slip angle
estimation with recurrent neural networks and kinematic vehicle models", IEEE Transactions on
Intelligent Vehicles 4(1):39–47, 2019. Its idea: a recurrent network gets the measurements
*and* the side-slip rate of the kinematic single-track model, which it can integrate::

    β̇_kin,k = (a_y,k cos β_k − a_x,k sin β_k) / v_k − ψ̇_k
    f_k     = standardise([a_x, a_y, ψ̇, W_fl, W_fr, W_rl, W_rr, δ, β̇_kin])  (or v for W_ij)
    p_k     = tanh(P f_k + p)                          input projection (dense)
    h_k     = GRU(p_k, h_{k−1})                        one layer, hidden 64
    β̂_k    = out(tanh(H h_k + c))                     regression head (dense 32, linear)

Choices the public description leaves open, made here (all configurable):

* **β in β̇_kin** is β_kin(δ_k) of eq. 1 (:func:`~sideslip.observers.kinematic.kinematic_sideslip`),
  not the network's running estimate: it keeps the input a function of the measurements at k,
  so training needs no feedback of predictions and streaming equals batch exactly.
  ``small_angle=True`` uses β̇ ≈ (a_y − a_x β)/v − ψ̇.
* **v** is the in-car speed (non-driven wheels, else ``speed_mps``, whichever the inputs
  hold), floored at ``rate_min_speed_mps`` = 3 m/s in the division (β̇ stays bounded at
  standstill).
* **Inputs** (``inputs``, :mod:`~.common`): the paper's vector where the training logs have it,
  else the channels of it they have, or the configured list; a_y, ψ̇, δ and a speed are
  required (β̇_kin). Without a_x among the inputs, β̇_kin drops its a_x term:
  β̇_kin ≈ a_y cos β_kin / v − ψ̇ (the approximation and its size:
  :func:`~.features.kinematic_sideslip_rate`); the ONNX graph computes the same.
* **Sizes**: projection 64, GRU hidden 64, head (32,), tanh; Xavier init, zero biases.
* **Training**: contiguous chunks of ``chunk_len`` = 100 steps (2 s at 50 Hz) cut from every
  training piece at a random offset per epoch, zero initial hidden state per chunk, MSE at
  every step with a usable reference after a burn-in of ``burn_in`` = 10 steps (0.2 s),
  truncated BPTT within the chunk, Adam (lr 2e-3, coupled L2 1e-5), batch 16 chunks, 40
  epochs, gradient norm clipped at 1; no early stopping. Inputs and target standardised with
  training-split statistics, as for the MLP. The burn-in keeps the steps right after the
  artificial zero state (never seen at inference, where the state is warm) out of the loss;
  it lowered the validation MAE on both real logs, and longer chunks raised it (the figures:
  docs/results.md, "Design choices as measured").
* **Inference** carries the hidden state over the whole recording (batch and streaming alike,
  float64, the compiled kernels of :mod:`sideslip.kernels` through
  :class:`~.kernels.PackedGRU`: the input gates and the head on the dense-chain forward pass,
  the one GRU recurrence). Validity: ``valid=False`` in the first
  ``warmup_steps`` (25 = 0.5 s) after a reset, outside the training input envelope
  (``envelope_margin_sigma``) and below 3 m/s.
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from ...signals.recording import Recording
from ...training.config import TrainConfig
from ...training.gru_step import CompiledGRU
from ...training.loop import TrainHistory, seed_everything
from ...training.sequences import SequenceData, SequenceSource, train_sequence
from ...training.stream import SequenceFiles, write_sequences
from ...vehicle.presets import VehicleParams
from ..base import SPEED_NEED, Estimate, StepResult
from ..learned_presets import GRU_PRESETS
from .configs import GRUConfig, LearnedConfig
from .features import (
    finite_inputs,
    rate_input,
    sample_rate_input,
    training_mask,
)
from .kernels import PackedGRU, gru_step_row
from .networks import HybridGRU, gru_spec, load_gru_weights
from .spec import ExtraFeature, GRUNet
from .streamable import StreamableObserver


class HybridGRUObserver(StreamableObserver[HybridGRU]):
    """The hybrid GRU of Graber et al. (2019); see the module docstring.

    Keyword arguments: ``preset`` (``"paper"`` | ``"quick"``), the training fields of
    :class:`~sideslip.training.config.TrainConfig`, and ``hidden``, ``projection``, ``head``,
    ``inputs`` (None: automatic; or a list of in-car channels with a_y and ψ̇), ``chunk_len``,
    ``burn_in``, ``small_angle``, ``rate_min_speed_mps``,
    ``standardize_target``, ``min_speed_mps``, ``envelope_margin_sigma``, ``warmup_steps``,
    and the physics core ``physics_core`` (None | ``"ekf-dbm"``), ``correction_gain``, ``ekf``
    (as the hybrid MLP's: :mod:`.support`).
    """

    name: ClassVar[str] = "hybrid-gru"
    #: β̇_kin needs a_y and ψ̇ besides δ and a speed (a_x is optional).
    required_channels = ((("steer_angle_rad",),), (("ay_mps2",),), (("yaw_rate_radps",),),
                         SPEED_NEED)
    extra_feature: ClassVar[str] = "β̇_kin"
    export_kind: ClassVar[str] = "gru"
    export_extra: ClassVar[ExtraFeature] = "beta_dot_kin_radps"
    presets: ClassVar[dict[str, TrainConfig]] = GRU_PRESETS
    stream_files = SequenceFiles
    config_type: ClassVar[type[LearnedConfig]] = GRUConfig
    config: GRUConfig

    def __init__(self, vehicle: VehicleParams, **config: Any) -> None:
        super().__init__(vehicle, **config)
        self._net: PackedGRU | None = None
        self.history: TrainHistory | None = None
        self._h = np.zeros(0)
        self._k = 0

    # ------------------------------------------------------------ features
    def _rate(self, rec: Recording) -> NDArray[np.float64]:
        return rate_input(rec, self.vehicle, small_angle=self.config.small_angle,
                          min_speed_mps=self.config.rate_min_speed_mps,
                          channels=self._channels)

    def _features(self, rec: Recording) -> NDArray[np.float64]:
        """Raw inputs [channels..., β̇_kin] per sample, (n, n_channels + 1)."""
        return np.column_stack([rec.matrix(self._channels), self._rate(rec)])

    def _network_spec(self) -> GRUNet:
        assert self.model is not None
        return gru_spec(self.model)

    def _export_extras(self) -> dict[str, Any]:
        c = self.config
        return {"warmup_steps": c.warmup_steps,
                "rate": {"small_angle": c.small_angle,
                         "min_speed_mps": c.rate_min_speed_mps}}

    def _new_model(self) -> HybridGRU:
        c = self.config
        return HybridGRU(len(self._channels) + 1, c.hidden, c.projection, c.head)

    def _refresh_inference(self) -> None:
        assert self.model is not None
        self._net = PackedGRU.of(gru_spec(self.model))
        n = len(self._channels)
        self._x1 = np.zeros(n + 1)  # streaming buffer: [channels..., β̇_kin]
        self._x1_mv = self._x1.data
        self._pack_row = struct.Struct(f"={n}d").pack_into
        self._get_row = operator.itemgetter(*self._channels)
        self._with_ax = "ax_mps2" in self._channels

    def _sequence(self, rec: Recording) -> SequenceData:
        f = self._features(rec)
        return self._standardised(f, np.asarray(rec["beta_ref_rad"], dtype=np.float64),
                                  training_mask(rec, f, self.min_speed_mps))

    def _standardised(self, f: NDArray[np.float64], beta_ref: NDArray[np.float64],
                      mask: NDArray[np.bool_]) -> SequenceData:
        """Raw features, β_ref and loss mask of a sequence → what training reads (non-finite
        values 0: they are masked out of the loss)."""
        assert self._in_stats is not None and self._y_stats is not None
        xs = finite_inputs(self._in_stats.transform(f))
        ys = np.nan_to_num(self._y_stats.transform(beta_ref[:, None])[:, 0])
        return SequenceData(xs.astype(np.float32), ys.astype(np.float32), mask)

    def training_sequence(self, recording: Recording) -> tuple[NDArray[np.float64],
                                                               NDArray[np.float64],
                                                               NDArray[np.bool_]]:
        """The raw feature sequence, β_ref and loss mask of one contiguous training piece
        (inputs fixed by :meth:`fix_inputs` or a fit), as :meth:`fit` trains on it."""
        f = self._features(recording)
        return (f, np.asarray(recording["beta_ref_rad"], dtype=np.float64),
                training_mask(recording, f, self.min_speed_mps))

    # ------------------------------------------------------------ learning
    def _training_data(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                       x: NDArray[np.float64], y: NDArray[np.float64]
                       ) -> tuple[list[SequenceData], list[SequenceData] | None]:
        """The ``train`` pieces (each a contiguous recording) as standardised sequences, to
        cut chunks from; those of ``validation`` that hold every input."""
        return ([self._sequence(r) for r in train],
                [self._sequence(r) for r in self._usable(validation)] or None)

    def write_training(self, path: str, pieces: Sequence[Recording]) -> int:
        """Write ``pieces`` as whole sequences (:meth:`training_sequence`,
        :func:`~sideslip.training.stream.write_sequences`; nothing where there is none).
        Returns the masked-in samples written."""
        seqs = [self.training_sequence(p) for p in pieces]
        if seqs:
            write_sequences(path, seqs)
        return int(sum(int(m.sum()) for _, _, m in seqs))

    def fit_streamed(self, train: SequenceFiles, validation: SequenceFiles | None = None, *,
                     info: Mapping[str, Any] | None = None) -> Self:
        """Train on sequences on disk (:meth:`training_sequence` of every training piece,
        written by :func:`~sideslip.training.stream.write_sequences`; inputs fixed by
        :meth:`fix_inputs`), never holding them: the standardisation from a first pass over
        their masked rows, then each epoch's chunks cut from buffers of ``train.buffer_rows``
        rows of whole sequences. Where every sequence fits in one buffer this trains what
        :meth:`fit` trains on the same pieces. σ is not calibrated here: :meth:`calibrate` on
        held-out residuals. Without a physics core only (its filter is fitted on recordings)."""
        self._refuse_core_on_stream()
        return self._fit_from_stream(train, validation,
                                     lambda files: files.sequences(self._standardised), info)

    def _train_network(self, seqs: Sequence[SequenceData] | SequenceSource,
                       vseqs: Sequence[SequenceData] | SequenceSource | None,
                       info: Mapping[str, Any]) -> None:
        """A new network (initialised from the training seed) trained on ``seqs``."""
        rng = seed_everything(self.train_config.seed)
        model = self._new_model()
        self.model = model
        step = CompiledGRU(gru_spec(model), self.train_config,
                           lambda weights: load_gru_weights(model, *weights))
        self.history = train_sequence(model, seqs, vseqs, self.train_config,
                                      chunk_len=self.config.chunk_len,
                                      burn_in=self.config.burn_in, rng=rng,
                                      desc=self.name, compiled=step)
        self._refresh_inference()
        self._info.update({"n_train": self.history.n_train,
                           "n_validation": self.history.n_val, **info,
                           "history": self.history.to_dict()})

    # ------------------------------------------------------------ estimation
    def _out(self, raw: NDArray[np.float64]) -> NDArray[np.float64]:
        assert self._y_stats is not None
        return self._y_stats.inverse(raw[:, None])[:, 0]

    def _estimate(self, recording: Recording, faults: NDArray[np.int32]) -> Estimate:
        self._check_recording(recording)
        assert self._in_stats is not None and self._net is not None
        f = self._features(recording)
        xs = self._in_stats.transform(f)
        inside = self._valid(xs, self._speed(recording), np.zeros(len(recording)))
        raw, _ = self._net.run(finite_inputs(xs))
        diagnostics: dict[str, Any] = {"beta_dot_kin_radps": f[:, -1]}
        beta = self._with_core(self._out(raw), recording, faults, diagnostics)
        valid = inside & np.isfinite(beta)
        valid[:self.config.warmup_steps] = False
        return Estimate(recording.t_s, beta, None, valid, diagnostics=diagnostics,
                        observer=self.name)

    def _reset(self) -> None:
        self._checked_stream = False
        self._speed_get = None  # the stream's speed channels are looked up again
        self._h = np.zeros(self.config.hidden)
        self._k = 0
        self._reset_core()

    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        """One sample in one compiled call (:func:`~.kernels.gru_step_row`) after β̇_kin:
        the batch path's arithmetic on one row (validity to the bit, β̂ to the rounding of
        the BLAS)."""
        self._check_sample(sample)
        st, ys, w, x = self._in_stats, self._y_stats, self._net, self._x1
        assert st is not None and ys is not None and w is not None
        if self._h.size != w.hidden:
            self._reset()
            self._checked_stream = True
        self._pack_row(self._x1_mv, 0, *self._get_row(sample))
        speed = self._sample_speed(sample)
        x[-1] = sample_rate_input(sample, self.vehicle,
                                  small_angle=self.config.small_angle,
                                  min_speed_mps=self.config.rate_min_speed_mps,
                                  speed_mps=speed, with_ax=self._with_ax)
        g, hd = w.gates, w.head
        beta, ok = gru_step_row(
            x, st.mean, st.std, st.lo, st.hi, self.envelope_margin_sigma,
            g.theta, g.layout, w.w_hh, w.b_hh, hd.theta, hd.layout, self._h,
            float(ys.mean[0]), float(ys.std[0]), speed, self.min_speed_mps)
        beta = self._step_core(beta, sample, faults)
        valid = ok and math.isfinite(beta) and self._k >= self.config.warmup_steps
        self._k += 1
        return StepResult(beta, math.nan, bool(valid))

"""The paper's hybrid MLP observer (Bou Ghosn et al., Section V-B).

At each time step k, independently of the past::

    u_k   = standardise([a_x, a_y, ψ̇, W_fl, W_fr, W_rl, W_rr, δ])     (or v instead of the W_ij)
    b_k   = standardise(β_kin(δ_k)),  β_kin = atan(l_r tan δ / (l_f + l_r))      (eq. 1)
    h_k   = stage1(u_k)                        dense 16, 32, 64, 128, tanh
    β̂_k  = out(stage2([h_k, b_k]))            dense 32, 16, tanh; linear output
    loss  = MSE(β̂, β_ref) + L2 (rate 1e-5);   Adam, 30 epochs, batch 64, Xavier init

Choices the paper leaves open, made here (all configurable):

* **Standardisation.** Inputs (incl. β_kin) and the target are standardised with the mean and
  standard deviation of the *training* samples (``standardize_target=False`` trains on β in
  rad). β in rad is ~0.01–0.1, so without it the MSE is ~1e-4 and the L2 term would dominate.
* **L2.** λ = 1e-5 as Adam's coupled ``weight_decay`` on every parameter (gradient += λθ, i.e.
  the loss MSE + (λ/2)·‖θ‖²), computed on the standardised target.
* **Learning rate** 1e-3 (Adam's default), constant; no early stopping in the paper preset.
* **Training samples**: usable reference only (finite, reference speed ≥ 3 m/s).
* **Inputs** (``inputs``): u_k is the paper's vector where the training logs have it, else the
  channels of it they have (e.g. without a_x), or the configured list
  (:mod:`~.common`); δ and a speed are always among them.
* **Ablation** ``kin_stage=1`` (class :class:`HybridMLPStage1Observer`): β_kin appended to
  the measurements at the input of stage 1.
* **Validity**: ``valid=False`` where a standardised input leaves the training range by more
  than ``envelope_margin_sigma`` (default 1 σ), or the in-car speed is below 3 m/s.
* **Beyond the paper: a physics core** (``physics_core="ekf-dbm"``; default None, the paper's
  network alone): an EKF-DBM fitted on the same training recordings runs beside the network,
  and β̂ = β̂_EKF + g·(β̂_net − β̂_EKF), the gain g chosen on whole held-out training drives
  (``correction_gain="auto"``) or configured (:mod:`.support`). Where the network has seen
  too little (a few minutes of labels, a drive unlike the training ones) g falls toward the
  filter.

The network is described once (:func:`~.networks.mlp_spec`: the torch module's layers as a
:class:`~.spec.DenseChain`) and runs on the one compiled dense-chain forward pass of
:mod:`sideslip.kernels.dense`: inference in float64 (tanh as ``(1 − e)/(1 + e)``,
``e = exp(−2|x|)``, within 3e-16 of the exact value), the same kernel for :meth:`estimate` (in
blocks of rows) and :meth:`step` (one row); training in float32 by the compiled epoch of
:func:`sideslip.training.loop.train_mlp` (tanh as the float32 rational approximation, within
3e-7). See :mod:`sideslip.kernels.activations`.
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Self

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...signals.recording import Recording
from ...training.config import TrainConfig
from ...training.loop import MLPData, RowSource, TrainHistory, seed_everything, train_mlp
from ...training.stream import Chunk, RowFiles
from ...vehicle.presets import VehicleParams
from ..base import Estimate, StepResult
from ..kinematic import kinematic_sideslip_scalar
from ..learned_presets import MLP_PRESETS
from .configs import LearnedConfig, MLPConfig, MLPStage1Config
from .features import kinematic_input
from .kernels import mlp_step_row, pack
from .networks import HybridMLP, load_mlp_spec, mlp_spec
from .spec import DenseChain
from .streamable import StreamableObserver


class HybridMLPObserver(StreamableObserver[HybridMLP]):
    """The hybrid MLP of the paper; see the module docstring.

    Keyword arguments: ``preset`` (``"paper"`` | ``"quick"``), the training fields of
    :class:`~sideslip.training.config.TrainConfig` (``epochs``, ``batch_size``, ``lr``,
    ``weight_decay``, ``seed``, ``num_threads``, ``early_stopping_patience``, ``progress``),
    and
    ``inputs`` (None: automatic; or a list of in-car channels, see :mod:`~.common`),
    ``stage1``, ``stage2`` (layer sizes), ``kin_stage`` (2 paper, 1 ablation),
    ``standardize_target``, ``min_speed_mps``, ``envelope_margin_sigma``, and the physics core
    ``physics_core`` (None | ``"ekf-dbm"``), ``correction_gain``, ``ekf`` (module docstring).
    """

    name: ClassVar[str] = "hybrid-mlp"
    presets: ClassVar[dict[str, TrainConfig]] = MLP_PRESETS
    config_type: ClassVar[type[LearnedConfig]] = MLPConfig
    config: MLPConfig

    def __init__(self, vehicle: VehicleParams, **config: Any) -> None:
        super().__init__(vehicle, **config)
        self.history: TrainHistory | None = None

    # ------------------------------------------------------------ model
    def _new_model(self) -> HybridMLP:
        c = self.config
        return HybridMLP(len(self._channels), c.stage1, c.stage2, c.kin_stage)

    def _refresh_inference(self) -> None:
        assert self.model is not None
        self._packed = pack(mlp_spec(self.model))
        n = len(self._channels)
        # streaming buffer: raw inputs [channels..., β_kin], written by struct from a sample
        self._x1 = np.zeros(n + 1)
        self._x1_mv = self._x1.data
        self._pack_row = struct.Struct(f"={n}d").pack_into
        self._get_row = operator.itemgetter(*self._channels)
        self._i_delta = self._channels.index("steer_angle_rad")

    def _network_spec(self) -> DenseChain:
        assert self.model is not None
        return mlp_spec(self.model)

    def _features(self, rec: Recording) -> NDArray[np.float64]:
        """Raw inputs [channels..., β_kin] per sample, (n, n_channels + 1)."""
        return np.column_stack([rec.matrix(self._channels), kinematic_input(rec, self.vehicle)])

    def _predict(self, xs: NDArray[np.float64]) -> NDArray[np.float64]:
        assert self._y_stats is not None
        out = self._packed.forward(xs[:, :-1], xs[:, -1])
        return self._y_stats.inverse(out)[:, 0]

    # ------------------------------------------------------------ learning
    def _dataset(self, recs: Sequence[Recording]) -> tuple[NDArray[np.float64],
                                                           NDArray[np.float64]]:
        return self._training_samples(recs)

    def _training_data(self, train: Sequence[Recording], validation: Sequence[Recording] | None,
                       x: NDArray[np.float64], y: NDArray[np.float64]
                       ) -> tuple[MLPData, MLPData | None]:
        """The usable samples of ``train`` (``x``, ``y``), standardised; those of
        ``validation`` are only reported (and used for early stopping when
        ``early_stopping_patience`` is set)."""
        data = MLPData.of(*self._standardised(x, y))
        val = None
        if validation:
            xv, yv = self._dataset(self._usable(validation))
            if xv.shape[0]:
                val = MLPData.of(*self._standardised(xv, yv))
        return data, val

    def fit_streamed(self, train: RowFiles, validation: RowFiles | None = None, *,
                     info: Mapping[str, Any] | None = None) -> Self:
        """Train on feature rows on disk (:meth:`training_rows` of every training recording,
        written by :func:`~sideslip.training.stream.write_rows`; inputs fixed by
        :meth:`fix_inputs`), never holding them: the standardisation from a first pass
        (:meth:`~sideslip.training.stream.RowFiles.moments`), then the epochs through a
        shuffle buffer of ``train.buffer_rows`` rows. Where every row fits in one buffer this
        trains what :meth:`fit` trains on the same rows. σ is not calibrated here:
        :meth:`calibrate` on held-out residuals. Without a physics core only (its filter is
        fitted on recordings, not rows)."""
        self._refuse_core_on_stream()
        return self._fit_from_stream(train, validation,
                                     lambda files: files.stream(self._standardised), info)

    def _standardised(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> Chunk:
        """Raw feature rows and β_ref → the float32 (inputs, β_kin, target) of training."""
        st, ys = self._in_stats, self._y_stats
        assert st is not None and ys is not None
        xs = st.transform(x)
        return (np.ascontiguousarray(xs[:, :-1], dtype=np.float32),
                np.ascontiguousarray(xs[:, -1], dtype=np.float32),
                np.ascontiguousarray(ys.transform(y[:, None])[:, 0], dtype=np.float32))

    def _train_network(self, data: RowSource, val: RowSource | None,
                       info: Mapping[str, Any]) -> None:
        """A new network (initialised from the training seed) trained on ``data``."""
        rng = seed_everything(self.train_config.seed)
        self.model = self._new_model()
        chain = mlp_spec(self.model)
        weights, self.history = train_mlp(chain, data, val, self.train_config, rng=rng,
                                          desc=self.name)
        load_mlp_spec(self.model, chain.with_weights(weights))
        self.model.eval()
        self._refresh_inference()
        self._info.update({"n_train": len(data), "n_validation": 0 if val is None else len(val),
                           **info, "history": self.history.to_dict()})

    # ------------------------------------------------------------ estimation
    def _estimate(self, recording: Recording, faults: NDArray[np.int32]) -> Estimate:
        self._check_recording(recording)
        assert self._in_stats is not None
        f = self._features(recording)
        xs = self._in_stats.transform(f)
        diagnostics: dict[str, Any] = {"beta_kin_rad": f[:, -1]}
        beta = self._with_core(self._predict(xs), recording, faults, diagnostics)
        valid = self._valid(xs, self._speed(recording), beta)
        return Estimate(recording.t_s, beta, None, valid, diagnostics=diagnostics,
                        observer=self.name)

    def _reset(self) -> None:
        self._checked_stream = False
        self._speed_get = None  # the stream's speed channels are looked up again
        self._reset_core()

    def _step(self, sample: Mapping[str, float], faults: int) -> StepResult:
        """One sample in one compiled call (:func:`~.kernels.mlp_step_row`): the batch path's
        arithmetic on one row (validity to the bit, β̂ to the rounding of the BLAS)."""
        self._check_sample(sample)
        st, ys, pk, x = self._in_stats, self._y_stats, self._packed, self._x1
        assert st is not None and ys is not None
        self._pack_row(self._x1_mv, 0, *self._get_row(sample))
        v = self.vehicle
        x[-1] = kinematic_sideslip_scalar(x[self._i_delta], v.lf_m, v.lr_m)
        beta, valid = mlp_step_row(
            x, st.mean, st.std, st.lo, st.hi,
            self.envelope_margin_sigma, pk.theta, pk.layout,
            pk.inject, float(ys.mean[0]), float(ys.std[0]), self._sample_speed(sample),
            self.min_speed_mps)
        beta = self._step_core(beta, sample, faults)
        return StepResult(beta, math.nan, valid and math.isfinite(beta))


class HybridMLPStage1Observer(HybridMLPObserver):
    """The paper's ablation: β_kin fed into stage 1 together with the measurements."""

    name: ClassVar[str] = "hybrid-mlp-stage1"
    config_type: ClassVar[type[LearnedConfig]] = MLPStage1Config

    def __init__(self, vehicle: VehicleParams, **config: Any) -> None:
        if config.get("kin_stage", 1) != 1:
            raise ConfigError(f"{self.name} feeds β_kin into stage 1 (kin_stage=1); use "
                              "hybrid-mlp for kin_stage=2")
        super().__init__(vehicle, **config)

"""The one description of each learned network, and of a trained learned observer for export.

A network is defined once, as a torch ``nn.Module`` in :mod:`.networks` (the architecture and
the autograd reference). :func:`~.networks.mlp_spec` / :func:`~.networks.gru_spec` read such a
module (its ``state_dict`` layout is parsed there and nowhere else) into the plain-array
descriptions below, from which everything else is generated:

* the compiled forward pass (:mod:`sideslip.kernels.dense`, packed by :func:`.kernels.pack`),
  used by training and inference alike;
* the ONNX graph builders (:mod:`sideslip.export`).

:class:`LearnedExport` describes a whole trained observer for export; for the hybrid TCN it
also carries the inner filter (:class:`~sideslip.observers.filters.kernels.EKFSetup`), the
mirror map S of its input columns and the names of its feature columns.

Conventions: a dense layer computes ``y = x @ weight + bias`` with ``weight`` of shape
(n_in, n_out) (the transpose of torch's ``Linear.weight``), then ``tanh`` where ``tanh`` is
True. A :class:`DenseChain` appends one extra column (β_kin for the hybrid MLP) as the *last*
input column of layer ``inject_at`` (``-1``: no extra column). PyTorch's GRU gate order
(r, z, n) is kept::

    r  = σ(g_r + W_hr h + b_hr),  z = σ(g_z + W_hz h + b_hz)
    n  = tanh(g_n + r ⊙ (W_hn h + b_hn)),  h' = (1 − z) ⊙ n + z ⊙ h

with ``g = gates(x)`` the input chain (projection with tanh, then the linear input gates).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..filters.kernels import EKFSetup
from ..uncertainty import SigmaModel
from .features import Standardizer

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class DenseLayer:
    """``y = x @ weight + bias``, then tanh if ``tanh``. ``weight`` (n_in, n_out) float64."""

    weight: FloatArray
    bias: FloatArray
    tanh: bool

    def __post_init__(self) -> None:
        w = np.ascontiguousarray(self.weight, dtype=np.float64)
        b = np.ascontiguousarray(self.bias, dtype=np.float64).reshape(-1)
        if w.ndim != 2 or b.shape != (w.shape[1],):
            raise ValueError(f"dense layer: weight {w.shape} and bias {b.shape} do not fit "
                             "(expected (n_in, n_out) and (n_out,))")
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "bias", b)

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[0])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[1])


@dataclass(frozen=True, eq=False)
class DenseChain:
    """Dense layers applied in order; the extra column joins the input of ``inject_at``."""

    layers: tuple[DenseLayer, ...]
    inject_at: int = -1

    def __post_init__(self) -> None:
        if not self.layers:
            raise ValueError("a dense chain needs at least one layer")
        if not -1 <= self.inject_at < len(self.layers):
            raise ValueError(f"inject_at {self.inject_at} outside the chain's "
                             f"{len(self.layers)} layers")
        for i in range(1, len(self.layers)):
            want = self.layers[i - 1].n_out + (1 if i == self.inject_at else 0)
            if self.layers[i].n_in != want:
                raise ValueError(f"layer {i} takes {self.layers[i].n_in} inputs, the chain "
                                 f"gives it {want}")

    @property
    def n_inputs(self) -> int:
        """Inputs of the chain, without the extra column."""
        return self.layers[0].n_in - (1 if self.inject_at == 0 else 0)

    @property
    def has_extra(self) -> bool:
        return self.inject_at >= 0

    @property
    def n_outputs(self) -> int:
        return self.layers[-1].n_out

    def with_weights(self, weights: Sequence[tuple[NDArray[Any], NDArray[Any]]]) -> DenseChain:
        """The same chain with new ``[(weight, bias), ...]`` (e.g. after training)."""
        if len(weights) != len(self.layers):
            raise ValueError(f"{len(weights)} (weight, bias) pairs for a chain of "
                             f"{len(self.layers)} layers")
        return DenseChain(tuple(DenseLayer(w, b, layer.tanh)
                                for layer, (w, b) in zip(self.layers, weights, strict=True)),
                          self.inject_at)


@dataclass(frozen=True, eq=False)
class GRUNet:
    """A single-layer GRU between an input chain and a regression head (see module doc)."""

    gates: DenseChain  # x (n, n_in) -> input gates (n, 3H), order r, z, n; no extra column
    w_hh: FloatArray  # (H, 3H)
    b_hh: FloatArray  # (3H,)
    head: DenseChain  # h (n, H) -> (n, 1)

    def __post_init__(self) -> None:
        w = np.ascontiguousarray(self.w_hh, dtype=np.float64)
        b = np.ascontiguousarray(self.b_hh, dtype=np.float64).reshape(-1)
        h = w.shape[0]
        if w.shape != (h, 3 * h) or b.shape != (3 * h,) or self.gates.n_outputs != 3 * h \
                or self.head.n_inputs != h or self.gates.has_extra or self.head.has_extra:
            raise ValueError(f"GRU description does not fit together: w_hh {w.shape}, b_hh "
                             f"{b.shape}, gates → {self.gates.n_outputs}, head ← "
                             f"{self.head.n_inputs}")
        object.__setattr__(self, "w_hh", w)
        object.__setattr__(self, "b_hh", b)

    @property
    def hidden(self) -> int:
        return int(self.w_hh.shape[0])

    @property
    def n_inputs(self) -> int:
        return self.gates.n_inputs


#: The model-derived input column each learned observer appends to its measurements.
ExtraFeature = Literal["beta_kin_rad", "beta_dot_kin_radps"]


@dataclass(frozen=True, eq=False)
class LearnedExport:
    """Everything a deployment target needs to reproduce a trained learned observer from raw
    SI measurements: handed out by ``LearnedObserver.export_description()``, read by
    :mod:`sideslip.export` (which never reads an observer's private state).

    The observer's computation, in these terms::

        f      = [measurements[channels], extra]        extra: β_kin(δ) or β̇_kin (see ``rate``)
        f_s    = (f − inputs.mean) / inputs.std
        β̂      = network(f_s) · target.std + target.mean     (MLP: extra joins at inject_at)
        valid  = inputs.inside(f_s, envelope_margin_sigma) and speed ≥ min_speed_mps
                 and β̂ finite; the GRU also: not in its first ``warmup_steps`` after a reset
        σ      = sigma.scale · exp(c₀ + c₁·a + c₂·a² + c₃·ln(max(speed, 1 m/s) / 10 m/s)),
                 at least 1e-4 rad; a = |ay|/g from the ``ay_mps2`` column (0 where the
                 observer does not read ay); see :mod:`sideslip.observers.uncertainty`

    ``speed = measurements @ speed_weights`` is the in-car vehicle speed (signed).

    The hybrid TCN (``kind="tcn"``, network a :class:`TCNNet`) extends this: its extra
    columns are ``feature_names`` after the channels (β_kin, β̇_kin and, with
    ``filter_features``, the outputs of the inner filter ``filter``, fed with the same speed
    and the input monitor's bits); z = nan_to_num(f_s); its network runs on z and, with
    ``mirror`` = (signs, source), on S·z = signs · z[source]; with the outputs (μ, s) on z and
    (μ_m, s_m) on S·z (or μ, s alone without ``mirror``)::

        β̂      = [β̂_filter +] (target.std · correction_gain) · ((μ − μ_m)/2 + network.even_offset),
        σ_own  = target.std · exp((s + s_m)/2)
        σ      = the σ above · max(σ_own, 1e-4 rad)^c₄      (``sigma`` has five coefficients)
        valid  = as above, and the filter in its dynamic mode, and not in the first
                 ``warmup_steps`` (R − 1) steps after a reset
    """

    observer: str
    kind: Literal["mlp", "gru", "tcn"]
    channels: tuple[str, ...]
    extra_feature: ExtraFeature
    network: DenseChain | GRUNet | TCNNet
    inputs: Standardizer
    target: Standardizer
    #: VehicleParams.to_dict() of the observer's vehicle (β_kin uses lf_m, lr_m).
    vehicle: Mapping[str, Any]
    lf_m: float
    lr_m: float
    speed_weights: FloatArray
    envelope_margin_sigma: float
    min_speed_mps: float
    warmup_steps: int = 0
    #: β̇_kin options of the GRU: {"small_angle": bool, "min_speed_mps": float}; empty for the MLP.
    rate: Mapping[str, Any] = field(default_factory=dict)
    #: Constructor configuration (JSON), how it was trained (JSON), and its describe() summary.
    config: Mapping[str, Any] = field(default_factory=dict)
    training: Mapping[str, Any] = field(default_factory=dict)
    n_train_samples: int | None = None
    #: The calibrated σ model (four coefficients; five for an observer with its own σ, the
    #: TCN); None when the observer was not calibrated (no σ output).
    sigma: SigmaModel | None = None
    #: TCN: the names of the input columns after the channels (() for the MLP and GRU, whose
    #: one extra column is ``extra_feature``).
    feature_names: tuple[str, ...] = ()
    #: TCN: (signs, source) of the mirror map S over all input columns
    #: (:func:`sideslip.signals.mirror.mirror_columns`); None without the symmetry.
    mirror: tuple[FloatArray, NDArray[np.int64]] | None = None
    #: TCN: the inner EKF-DBM as its compiled loop runs it; ``filter_gated_bits``: the input
    #: monitor's bits that gate its measurements; ``filter_features``: whether its outputs
    #: are inputs and β̂ its correction (False: the filter only decides the validity).
    filter: EKFSetup | None = None
    filter_gated_bits: int = 0
    filter_features: bool = False
    #: TCN: g of β̂ = β̂_filter + g·Δ̂, the learned correction's shrinkage toward the filter
    #: (:mod:`~sideslip.observers.learned.support`); 1 without a filter.
    correction_gain: float = 1.0
    #: The input monitor's limits fitted with the observer (``MonitorThresholds.to_dict()``
    #: of :mod:`sideslip.signals.redundancy`); None: the unfitted monitor.
    monitor: Mapping[str, Any] | None = None


@dataclass(frozen=True, eq=False)
class CausalConvLayer:
    """One causal dilated convolution as a dense layer on lagged inputs::

        y_t = tanh([x_t, x_{t−d}, …, x_{t−(k−1)d}] @ weight + bias)   (+ x_t if residual)

    ``weight`` (k·n_in, n_out): rows ``ℓ·n_in … (ℓ+1)·n_in − 1`` multiply x_{t−ℓ·d}; inputs
    before the start of a drive are zeros."""

    weight: FloatArray
    bias: FloatArray
    dilation: int
    kernel: int
    residual: bool

    def __post_init__(self) -> None:
        w = np.ascontiguousarray(self.weight, dtype=np.float64)
        b = np.ascontiguousarray(self.bias, dtype=np.float64).reshape(-1)
        if (w.ndim != 2 or b.shape != (w.shape[1],) or self.kernel < 1 or self.dilation < 1
                or w.shape[0] % self.kernel or (self.residual and w.shape[0] // self.kernel
                                                 != w.shape[1])):
            raise ValueError(f"causal conv layer: weight {w.shape}, bias {b.shape}, kernel "
                             f"{self.kernel}, dilation {self.dilation}, residual "
                             f"{self.residual} do not fit")
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "bias", b)

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[0]) // self.kernel

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[1])

    @property
    def history(self) -> int:
        """Past steps the layer reads, (k − 1)·d."""
        return (self.kernel - 1) * self.dilation


@dataclass(frozen=True, eq=False)
class TCNNet:
    """A causal temporal convolutional network: conv layers, then a dense head with two
    outputs per step (the standardised mean and the log-σ of the residual target)."""

    layers: tuple[CausalConvLayer, ...]
    head: DenseChain
    #: Added to the mirror-combined mean, μ = (μ(z) − μ(S·z))/2 + even_offset (standardised
    #: units; the μ output's bias, which the difference cancels); 0: none.
    even_offset: float = 0.0

    def __post_init__(self) -> None:
        if not self.layers:
            raise ValueError("a TCN needs at least one layer")
        for i in range(1, len(self.layers)):
            if self.layers[i].n_in != self.layers[i - 1].n_out:
                raise ValueError(f"TCN layer {i} takes {self.layers[i].n_in} inputs, layer "
                                 f"{i - 1} gives {self.layers[i - 1].n_out}")
        if self.head.n_inputs != self.layers[-1].n_out or self.head.has_extra \
                or self.head.n_outputs != 2:
            raise ValueError("the TCN head must map the last layer's outputs to 2 outputs")

    @property
    def n_inputs(self) -> int:
        return self.layers[0].n_in

    @property
    def receptive_field(self) -> int:
        """Steps that one output depends on, 1 + Σ (k − 1)·d."""
        return 1 + sum(layer.history for layer in self.layers)

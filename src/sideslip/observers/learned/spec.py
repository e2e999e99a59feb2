"""The one description of each learned network, and of a trained learned observer for export.

A network is defined once, as a torch ``nn.Module`` in :mod:`.networks` (the architecture and
the autograd reference). :func:`~.networks.mlp_spec` / :func:`~.networks.gru_spec` /
:func:`~.networks.tcn_spec` read such a module (its ``state_dict`` layout is parsed there and
nowhere else) into the plain-array descriptions below, from which everything else is
generated. The TCN's architecture itself is described here first (:class:`TCNShape`: its
conv layers' geometry, head, activation, receptive field, and the outputs' mirror parity with
their combination :func:`mirror_combine`), and the torch module is built from it too:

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


#: The TCN's outputs per step and their parity under the mirror map S: the standardised mean μ
#: of the residual target is odd (it changes sign with the turn), its log-σ s even.
TCN_OUTPUTS: tuple[str, ...] = ("mu", "log_sigma")
TCN_OUTPUT_PARITY: tuple[int, ...] = (-1, 1)
#: The activations a TCN layer may have (each backend maps the name to its own function).
TCN_ACTIVATIONS: tuple[str, ...] = ("tanh",)


def mirror_combine(out: Any, out_m: Any, even_offset: Any = None) -> tuple[Any, ...]:
    """The mirror-symmetric outputs (μ, s) from the network's outputs ``out`` on z and
    ``out_m`` on S·z (arrays or tensors, outputs on the last axis), by their parity
    (:data:`TCN_OUTPUT_PARITY`)::

        μ = (μ(z) − μ(S·z))/2 [+ even_offset],   s = (s(z) + s(S·z))/2

    — odd and even under S by construction. The one statement of the combination: the torch
    module, the observer and (as the matrix of this linear map) the ONNX graph use it."""
    cols = [0.5 * (out[..., j] + out_m[..., j]) if parity > 0
            else 0.5 * (out[..., j] - out_m[..., j])
            for j, parity in enumerate(TCN_OUTPUT_PARITY)]
    if even_offset is not None:
        cols[0] = cols[0] + even_offset
    return tuple(cols)


@dataclass(frozen=True)
class CausalConv:
    """The geometry of one causal dilated convolution as a dense layer on lagged inputs::

        y_t = act([x_{t−ℓ₀}, x_{t−ℓ₁}, …] @ W + b)   (+ x_t if residual),   ℓ_j = j·d

    the lag-stacked input's rows ``j·n_in … (j+1)·n_in − 1`` hold x_{t−ℓ_j} (:attr:`lags`);
    inputs before the start of a drive are zeros."""

    n_in: int
    n_out: int
    kernel: int
    dilation: int
    residual: bool

    @property
    def lags(self) -> tuple[int, ...]:
        """The lag of each block of the stacked input, in steps (j·d, j = 0 … k − 1)."""
        return tuple(j * self.dilation for j in range(self.kernel))

    @property
    def history(self) -> int:
        """Past steps the layer reads, (k − 1)·d."""
        return self.lags[-1]


@dataclass(frozen=True)
class TCNShape:
    """The architecture of the hybrid TCN, described once and read by every backend: the torch
    module (:class:`~.networks.HybridTCN`), the compiled inference (:class:`~.kernels.
    PackedTCN`, :func:`~.kernels.tcn_step`) and the ONNX graph (:mod:`sideslip.export.
    tcn_graph`).

    Conv layer i (:attr:`convs`): kernel ``kernel``, dilation ``dilations[i]``, ``channels``
    outputs, then ``activation``; from the second layer on with a residual connection. The head:
    dense ``head`` layers with the activation, then a linear layer to the outputs
    :data:`TCN_OUTPUTS`. ``symmetric``: the network runs on z and S·z and combines the two by
    :func:`mirror_combine`; ``even_offset`` (symmetric only): the μ output's bias, which the
    combination cancels, is added back."""

    n_inputs: int
    channels: int = 32
    kernel: int = 3
    dilations: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
    head: tuple[int, ...] = (32,)
    activation: str = "tanh"
    symmetric: bool = False
    even_offset: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "dilations", tuple(int(d) for d in self.dilations))
        object.__setattr__(self, "head", tuple(int(h) for h in self.head))
        object.__setattr__(self, "even_offset", bool(self.even_offset and self.symmetric))
        if (self.n_inputs < 1 or self.channels < 1 or self.kernel < 1 or not self.dilations
                or any(d < 1 for d in self.dilations) or any(h < 1 for h in self.head)):
            raise ValueError(f"a TCN needs inputs, channels, kernel ≥ 1 and at least one "
                             f"dilation, each ≥ 1: got {self}")
        if self.activation not in TCN_ACTIVATIONS:
            raise ValueError(f"TCN activation {self.activation!r}: one of {TCN_ACTIVATIONS}")

    @property
    def convs(self) -> tuple[CausalConv, ...]:
        """The conv layers in order."""
        n_in = [self.n_inputs] + [self.channels] * (len(self.dilations) - 1)
        return tuple(CausalConv(n, self.channels, self.kernel, d, i > 0)
                     for i, (n, d) in enumerate(zip(n_in, self.dilations, strict=True)))

    @property
    def dense(self) -> tuple[tuple[int, int, bool], ...]:
        """The head's layers as (n_in, n_out, activation), the linear output layer last."""
        sizes = (self.channels, *self.head, len(TCN_OUTPUTS))
        return tuple((a, b, i < len(self.head))
                     for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)))

    @property
    def receptive_field(self) -> int:
        """Steps that one output depends on, 1 + Σ (k − 1)·d."""
        return 1 + sum(conv.history for conv in self.convs)

    @property
    def branches(self) -> int:
        """Network evaluations per step: 2 (z and S·z) when symmetric, else 1."""
        return 2 if self.symmetric else 1


@dataclass(frozen=True, eq=False)
class CausalConvLayer:
    """The weights of one conv layer of geometry ``conv`` (:class:`CausalConv`): the dense
    layer on its lag-stacked input, ``weight`` (k·n_in, n_out) with its rows stacked as
    :attr:`CausalConv.lags` orders them."""

    conv: CausalConv
    dense: DenseLayer

    def __post_init__(self) -> None:
        c = self.conv
        if (self.dense.n_in, self.dense.n_out) != (c.kernel * c.n_in, c.n_out):
            raise ValueError(f"causal conv layer {c}: a dense layer of {self.dense.n_in} "
                             f"inputs and {self.dense.n_out} outputs does not fit")


@dataclass(frozen=True, eq=False)
class TCNNet:
    """A trained TCN: its :class:`TCNShape`, the weights of its conv layers (one
    :class:`CausalConvLayer` per :attr:`TCNShape.convs`, in order) and its head (the dense
    chain of :attr:`TCNShape.dense`, two outputs per step: the standardised mean and the log-σ
    of the residual target)."""

    shape: TCNShape
    layers: tuple[CausalConvLayer, ...]
    head: DenseChain
    #: Added to the mirror-combined mean, μ = (μ(z) − μ(S·z))/2 + even_offset (standardised
    #: units; the μ output's bias, which the difference cancels); 0: none.
    even_offset: float = 0.0

    def __post_init__(self) -> None:
        convs = tuple(layer.conv for layer in self.layers)
        dense = tuple((d.n_in, d.n_out, d.tanh) for d in self.head.layers)
        if convs != self.shape.convs or dense != self.shape.dense or self.head.has_extra:
            raise ValueError(f"TCN weights do not fit its shape {self.shape}: conv layers "
                             f"{convs}, head {dense}")

    @property
    def n_inputs(self) -> int:
        return self.shape.n_inputs

    @property
    def receptive_field(self) -> int:
        """Steps that one output depends on (:attr:`TCNShape.receptive_field`)."""
        return self.shape.receptive_field

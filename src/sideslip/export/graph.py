"""ONNX graph building blocks shared by the MLP, GRU and TCN graphs, and the validity rule.

:class:`GraphBuilder` makes typed initializers and auto-named nodes (and shape helpers:
reshape, slice, pad). The helpers below write the pieces the graphs need: β_kin (paper eq. 1)
and β̇_kin, a dense chain layer by layer, the input standardisation, the target
de-standardisation folded into the output layer, the envelope test, and the calibrated σ of
β̂ (:func:`sigma`, the one ONNX statement of the observers' σ model, with or without the
observer's own σ). :func:`envelope` is the one statement of the learned observers' validity
rule in the exporter (every graph realises it, each in its own form).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..observers.learned.spec import DenseLayer, LearnedExport
from ..observers.uncertainty import (
    N_STATE_FEATURES,
    SIGMA_FLOOR_RAD,
    SIGMA_SPEED_REF_MPS,
)
from ..units import G_MPS2
from .metadata import MEASUREMENTS, SIGMA

FloatArray = NDArray[np.float64]


class GraphBuilder:
    """A minimal ONNX graph builder: typed constants and auto-named nodes.

    ``dtype`` ("float32" or "float64") is the arithmetic of the graph; ``opset`` the opset of
    the default domain (some operators changed their signature between opsets).
    """

    def __init__(self, dtype: str, opset: int) -> None:
        from onnx import TensorProto

        self.np_dtype = np.dtype(dtype)
        self.elem = TensorProto.DOUBLE if dtype == "float64" else TensorProto.FLOAT
        self.opset = opset
        self.nodes: list[Any] = []
        self.inits: list[Any] = []
        self._names: set[str] = set()
        self._count = 0

    @property
    def is_float32(self) -> bool:
        return self.np_dtype == np.float32

    def const(self, name: str, value: Any, dtype: Any = None) -> str:
        """An initializer ``name`` holding ``value`` (in the graph dtype unless given)."""
        from onnx import numpy_helper

        arr = np.asarray(value, dtype=self.np_dtype if dtype is None else dtype)
        if name in self._names:
            raise ValueError(f"duplicate initializer {name}")
        self._names.add(name)
        self.inits.append(numpy_helper.from_array(np.ascontiguousarray(arr), name))
        return name

    def op(self, op_type: str, *inputs: str, name: str | None = None, **attrs: Any) -> str:
        """A node with one output, named ``name`` (or automatically); returns the output."""
        return self.op_n(op_type, *inputs, n_out=1, name=name, **attrs)[0]

    def op_n(self, op_type: str, *inputs: str, n_out: int, name: str | None = None,
             **attrs: Any) -> list[str]:
        """A node with ``n_out`` outputs; returns their names."""
        from onnx import helper

        self._count += 1
        base = name or f"{op_type.lower()}_{self._count}"
        outs = [base] if n_out == 1 else [f"{base}_{i}" for i in range(n_out)]
        self.nodes.append(helper.make_node(op_type, list(inputs), outs, name=f"n_{base}",
                                           **attrs))
        return outs

    def shared(self, name: str, value: Any, dtype: Any = None) -> str:
        """The initializer ``name``, made with ``value`` on first use (a constant that several
        nodes read)."""
        return name if name in self._names else self.const(name, value, dtype)

    def reshape(self, x: str, shape: list[int]) -> str:
        """``x`` reshaped to ``shape`` (−1: inferred, 0: kept)."""
        key = "shape." + ".".join(str(d) for d in shape)
        return self.op("Reshape", x, self.shared(key, shape, np.int64))

    def slice(self, x: str, start: int, end: int, axis: int) -> str:
        """``x[start:end]`` along ``axis``."""
        key = f"slice.{start}.{end}.{axis}"
        return self.op("Slice", x, self.shared(key + ".start", [start], np.int64),
                       self.shared(key + ".end", [end], np.int64),
                       self.shared(key + ".axis", [axis], np.int64))

    def pad(self, x: str, pads: list[int], value: float = 0.0, name: str | None = None) -> str:
        """``x`` padded with ``value`` (``pads``: the begins, then the ends, of every axis)."""
        key = "pad." + ".".join(str(d) for d in pads)
        return self.op("Pad", x, self.shared(key, pads, np.int64),
                       self.shared(f"pad_value.{value!r}", value), name=name)

    def column(self, x: str, index: int) -> str:
        """Column ``index`` of a (N, C) tensor as (N, 1)."""
        key = f"col{index}"
        if f"{key}.start" not in self._names:
            self.const(f"{key}.start", [index], np.int64)
            self.const(f"{key}.end", [index + 1], np.int64)
        return self.op("Slice", x, f"{key}.start", f"{key}.end", self.axis1())

    def axis1(self) -> str:
        """The int64 constant [1] (an axes input)."""
        if "axis1" not in self._names:
            self.const("axis1", [1], np.int64)
        return "axis1"

    def reduce(self, op_type: str, x: str, axis: int, name: str | None = None) -> str:
        """``op_type`` ("ReduceMin", "ReduceMax") over ``axis``, kept as a dimension of size 1
        (the axes are an input from opset 18 on, an attribute before)."""
        if self.opset >= 18:
            return self.op(op_type, x, self.const(f"axes{self._count}", [axis], np.int64),
                           keepdims=1, name=name)
        return self.op(op_type, x, axes=[axis], keepdims=1, name=name)

    def dense(self, x: str, weight: FloatArray, bias: FloatArray, prefix: str, tanh: bool,
              out: str | None = None) -> str:
        """x W + b as one Gemm (W (n_in, n_out)), then tanh (onnxruntime fuses Gemm + Tanh
        into one kernel); ``out`` names the output."""
        w, c = self.const(f"{prefix}.weight", weight), self.const(f"{prefix}.bias", bias)
        if not tanh:
            return self.op("Gemm", x, w, c, name=out)
        return self.op("Tanh", self.op("Gemm", x, w, c), name=out)

    def chain(self, x: str, layers: tuple[DenseLayer, ...], prefix: str) -> str:
        """The dense ``layers`` applied in order to ``x`` (no extra column)."""
        for i, layer in enumerate(layers):
            x = self.dense(x, layer.weight, layer.bias, f"{prefix}.{i}", layer.tanh)
        return x


def output_layer(layer: DenseLayer, desc: LearnedExport) -> tuple[FloatArray, FloatArray]:
    """The linear output layer with the target de-standardisation folded in:
    β̂ = (h W + b)·std + mean = h (W·std) + (b·std + mean)."""
    t = desc.target
    return layer.weight * t.std[None, :], layer.bias * t.std + t.mean


def beta_kin(g: GraphBuilder, delta: str, desc: LearnedExport) -> str:
    """β_kin = atan(l_r tan δ / (l_f + l_r)) (paper eq. 1) of a (N, 1) steering angle, rad.

    float32: atan(k·tan δ), k = l_r/(l_f + l_r). float64: onnxruntime lacks float64 Atan/Tan,
    so t = k·sin δ / cos δ in float64, β₀ = atan(t) in float32, then one Newton step on
    g(β) = tan β − t in float64: β₁ = β₀ − (tan β₀ − t)·cos²β₀ = β₀ − cos β₀·(sin β₀ − t cos β₀)
    (quadratic convergence: the float32 error squared).
    """
    from onnx import TensorProto

    k = g.const("vehicle.lr_over_wheelbase", desc.lr_m / (desc.lf_m + desc.lr_m))
    if g.is_float32:
        return g.op("Atan", g.op("Mul", k, g.op("Tan", delta)), name="beta_kin_rad")
    t = g.op("Mul", k, g.op("Div", g.op("Sin", delta), g.op("Cos", delta)))
    b0 = g.op("Cast", g.op("Atan", g.op("Cast", t, to=TensorProto.FLOAT)),
              to=TensorProto.DOUBLE)
    cb = g.op("Cos", b0)
    corr = g.op("Mul", cb, g.op("Sub", g.op("Sin", b0), g.op("Mul", t, cb)))
    return g.op("Sub", b0, corr, name="beta_kin_rad")


def beta_kin_row(g: GraphBuilder, desc: LearnedExport) -> str:
    """β_kin (N, 1) from the measurement row. float32: atan(tan(x) · k e_δ) — a Tan over the
    row and a MatMul with the column k·e_δ, two nodes where a Slice and a Mul would be three
    (the other columns' tangents meet exact zeros: finite tangents add 0; a non-finite input
    makes β_kin NaN, as it makes β̂ invalid). float64: :func:`beta_kin` of the sliced column."""
    index = desc.channels.index("steer_angle_rad")
    if not g.is_float32:
        return beta_kin(g, g.column(MEASUREMENTS, index), desc)
    sel = np.zeros((len(desc.channels), 1))
    sel[index, 0] = desc.lr_m / (desc.lf_m + desc.lr_m)
    t = g.op("MatMul", g.op("Tan", MEASUREMENTS),
             g.const("vehicle.lr_over_wheelbase.column", sel))
    return g.op("Atan", t, name="beta_kin_rad")


def speed(g: GraphBuilder, desc: LearnedExport) -> str:
    """The in-car vehicle speed (N, 1), m/s: measurements @ ``desc.speed_weights`` (the mean
    of the speed wheels, or ``speed_mps``). The zero weights add exactly, so the mean of two
    wheels is (a + b)/2 to the bit; a non-finite input makes it NaN (such a sample is
    invalid anyway)."""
    w = np.asarray(desc.speed_weights, dtype=np.float64)[:, None]
    return g.op("MatMul", MEASUREMENTS, g.const("speed.weights", w), name="speed_mps")


def kinematic_rate(g: GraphBuilder, desc: LearnedExport, v: str) -> tuple[str, str]:
    """(β̇_kin, β_kin) (N, 1), rad/s and rad: β̇_kin with β = β_kin(δ) (:func:`beta_kin`) and
    the speed ``v`` floored at the rate's minimum speed (``desc.rate``); without ``ax_mps2``
    among the channels the a_x term is left out
    (:func:`~sideslip.observers.learned.features.kinematic_sideslip_rate`)."""
    needed = ("ay_mps2", "yaw_rate_radps", "steer_angle_rad")
    lacking = [c for c in needed if c not in desc.channels]
    if lacking:
        raise ConfigError(f"{desc.observer}: β̇_kin needs {', '.join(lacking)} among the "
                          f"channels {', '.join(desc.channels)}")
    with_ax = "ax_mps2" in desc.channels
    col = {c: g.column(MEASUREMENTS, desc.channels.index(c))
           for c in (*(("ax_mps2",) if with_ax else ()), *needed)}
    bk = beta_kin(g, col["steer_angle_rad"], desc)
    v_rate = g.op("Max", g.op("Abs", v),
                  g.const("rate.min_speed_mps", float(desc.rate["min_speed_mps"])))
    small = desc.rate["small_angle"]
    lateral = col["ay_mps2"] if small else g.op("Mul", col["ay_mps2"], g.op("Cos", bk))
    if with_ax:
        lateral = g.op("Sub", lateral, g.op("Mul", col["ax_mps2"],
                                            bk if small else g.op("Sin", bk)))
    return g.op("Sub", g.op("Div", lateral, v_rate), col["yaw_rate_radps"],
                name="beta_dot_kin_radps"), bk


def standardise(g: GraphBuilder, f: str, desc: LearnedExport) -> str:
    """(f − mean) / std with the training-split input statistics (Sub, Div: as the observer)."""
    st = desc.inputs
    return g.op("Div", g.op("Sub", f, g.const("inputs.mean", st.mean[None, :])),
                g.const("inputs.std", st.std[None, :]), name="inputs_standardised")


@dataclass(frozen=True)
class Envelope:
    """The learned observers' validity rule: a sample is valid where every standardised
    input column f_s (the measurements and the extra feature) lies in [lo, hi], the in-car
    speed is ≥ ``min_speed_mps``, and β̂ is finite (GRU: after its warm-up)."""

    lo: FloatArray
    hi: FloatArray
    min_speed_mps: float


def envelope(desc: LearnedExport) -> Envelope:
    """:class:`Envelope` of ``desc``: the training range of each standardised input ± the
    margin ``envelope_margin_sigma``, and the minimum speed."""
    st, margin = desc.inputs, desc.envelope_margin_sigma
    if not (np.all(np.isfinite(st.lo)) and np.all(np.isfinite(st.hi))):
        raise ConfigError("input statistics have non-finite training ranges; cannot export "
                          "the validity check")
    return Envelope(st.lo - margin, st.hi + margin, desc.min_speed_mps)


def inside(g: GraphBuilder, chk: str, lo: FloatArray, hi: FloatArray,
           name: str = "inside") -> str:
    """(N, 1) bool: lo ≤ chk ≤ hi in every column of ``chk``. Comparisons with NaN are false,
    so a NaN input is outside; ±inf inputs are outside finite bounds (:func:`all_columns`
    reduces the columns)."""
    ok = g.op("And", g.op("GreaterOrEqual", chk, g.const("envelope.lo", lo[None, :])),
              g.op("LessOrEqual", chk, g.const("envelope.hi", hi[None, :])))
    return all_columns(g, ok, name)


def all_columns(g: GraphBuilder, ok: str, name: str | None = None) -> str:
    """(N, 1) bool: every column of the (N, C) bool ``ok`` true. A bool ReduceMin from opset
    20 on, before that via int32."""
    from onnx import TensorProto

    if g.opset >= 20:
        return g.reduce("ReduceMin", ok, 1, name=name)
    return g.op("Cast", g.reduce("ReduceMin", g.op("Cast", ok, to=TensorProto.INT32), 1),
                to=TensorProto.BOOL, name=name)


#: Bias of the σ graph's placeholder columns: exp of it is 0 (float32 and float64).
_EXP_ZERO = -1000.0


def sigma(g: GraphBuilder, desc: LearnedExport, own: str | None = None) -> str:
    """The calibrated σ of β̂ (N, 1), rad, output :data:`~.metadata.SIGMA`: the observer's σ
    model ``desc.sigma`` (:mod:`sideslip.observers.uncertainty`)::

        σ = max(s·exp(c₀ + c₁·a + c₂·a² + c₃·ln(v / v₀)), σ_min),
        a = min(|a_y|, a_max) / g,  v = min(max(speed, v_min), v_max),
        speed = measurements @ speed_weights

    (a_y from the ``ay_mps2`` column, 0 where it is not an input, as the observer), written
    as max(exp(k + b₁|a_y| + b₂a_y²)·v^c₃, σ_min) with k = ln s + c₀ − c₃ ln v₀, b₁ = c₁/g,
    b₂ = c₂/g² folded into constants, in nine nodes (in a single-sample run onnxruntime's
    cost grows with the node count)::

        q = measurements @ [e_ay, e_ay, speed_weights, 0]          (a_y, a_y, speed, 0)
        p = min(|max(q, [−∞, −∞, v_min, σ_min])|, [a_max, a_max, v_max, σ_min])
              ^ [1, 2, c₃, 1]                                       (|a_y|, a_y², v^c₃, σ_min)
        y = exp(p B + [−1000, −1000, k, 0]) ⊙ p                    (0, 0, σ before the floor, σ_min)
        σ = max over the columns of y

    B is zero but for b₁, b₂ in its third column; exp(−1000) is 0, so the first two columns
    of y are 0. The zero weights of the MatMul add exactly (a_y to the bit, the speed as
    :func:`speed`); a non-finite input makes σ NaN or meaningless (such a sample is invalid).

    With the observer's own σ (``own``, (N, 1) rad; a model of five coefficients) the Gemm
    also reads ln max(σ_own, σ_min) as a fifth column, weighted c₄ into the third: the
    exponent gains c₄·ln max(σ_own, σ_min), as in
    :func:`~sideslip.observers.uncertainty.sigma_row`.
    """
    model = desc.sigma
    n_coef = N_STATE_FEATURES + (own is not None)
    if model is None or len(model.coef) != n_coef:
        raise ConfigError(f"{desc.observer}: no σ model of {n_coef} coefficients to export "
                          f"(got {None if model is None else model.coef})")
    c0, c1, c2, c3 = model.coef[:N_STATE_FEATURES]
    n_c = len(desc.channels)
    pick = np.zeros((n_c, 4))
    if "ay_mps2" in desc.channels:
        pick[desc.channels.index("ay_mps2"), :2] = 1.0
    pick[:, 2] = desc.speed_weights
    q = g.op("MatMul", MEASUREMENTS, g.const("sigma.state", pick))
    lo = g.const("sigma.lower", [[-np.inf, -np.inf, model.speed_min_mps, SIGMA_FLOOR_RAD]])
    hi = g.const("sigma.upper", [[model.ay_max_mps2, model.ay_max_mps2, model.speed_max_mps,
                                  SIGMA_FLOOR_RAD]])
    p = g.op("Pow", g.op("Min", g.op("Abs", g.op("Max", q, lo)), hi),
             g.const("sigma.powers", [[1.0, 2.0, c3, 1.0]]), name="sigma_features")
    b = np.zeros((n_coef, 4))
    b[0, 2], b[1, 2] = c1 / G_MPS2, c2 / G_MPS2**2
    k = np.log(model.scale) + c0 - c3 * np.log(SIGMA_SPEED_REF_MPS)
    gemm_in = p
    if own is not None:
        b[4, 2] = model.coef[N_STATE_FEATURES]
        log_own = g.op("Log", g.op("Max", own, g.const("sigma.own_floor", SIGMA_FLOOR_RAD)))
        gemm_in = g.op("Concat", p, log_own, axis=1)
    z = g.op("Gemm", gemm_in, g.const("sigma.weight", b),
             g.const("sigma.bias", [_EXP_ZERO, _EXP_ZERO, k, 0.0]))
    y = g.op("Mul", g.op("Exp", z), p)
    return g.reduce("ReduceMax", y, 1, name=SIGMA)

"""ONNX export of the learned observers, and an onnxruntime runner for the exported files.

:func:`export_onnx` writes a self-contained graph that a consumer (an ECU, a C++ node) feeds
with **raw SI measurements**: everything between the sensors and β̂ is inside the graph.

Hybrid MLP (``hybrid-mlp``, ``hybrid-mlp-stage1``; paper Section V-B, Fig. 5)::

    inputs   measurements (N, C)  raw SI, columns in the observer's channel order
    graph    β_kin = atan(l_r tan δ / (l_f + l_r))                          (paper eq. 1)
             x_s   = ([measurements, β_kin] − mean) / std                  (training split)
             β̂_s  = out(stage2([stage1(x_s[:, :C]), x_s[:, C]]))          (or kin_stage 1)
             β̂    = β̂_s · std_β + mean_β                      (target de-standardisation)
    outputs  beta_rad (N, 1) rad;  valid (N, 1) bool

Hybrid GRU (``hybrid-gru``; Graber et al. 2019) as a **single-step cell**; row i of the batch
is an independent stream with its own hidden state::

    inputs   measurements (N, C) raw SI;  hidden_in (1, N, H)  (zeros at the start of a drive)
    graph    v      = max(|mean of the non-driven wheel speeds (or speed_mps)|, v_min)
             β̇_kin = (a_y cos β_kin − a_x sin β_kin) / v − ψ̇          (small_angle: a_y − a_x β)
             f_s    = nan_to_num(([measurements, β̇_kin] − mean) / std)
             p      = tanh(P f_s + p₀);  h' = GRU(p, h)  (PyTorch gate order r, z, n)
             β̂     = out(tanh(H h' + c)) · std_β + mean_β
    outputs  beta_rad (N, 1) rad;  hidden_out (1, N, H);  valid (N, 1) bool

``export_onnx(gru, path, sequence=True)`` (float32) writes the same network as a sequence
graph instead: its T input rows are T consecutive steps of one stream (``hidden_in`` /
``hidden_out`` (1, 1, H) the state before the first and after the last row), for batch runs
over whole logs in a few calls (:meth:`OnnxStepper.run_batch`).

``valid`` is the observer's validity without the GRU's warm-up: every standardised input inside
the training envelope ± ``envelope_margin_sigma``, driving forward at ≥ ``min_speed_mps``
(in-car speed), finite inputs (a NaN or ±inf in any column makes its row invalid).
The GRU observer additionally marks its first ``warmup_steps`` steps after a reset invalid;
a graph cannot count steps, so :class:`OnnxStepper` does (the number is in the metadata).

Precision (``dtype``). The network was trained in float32; the observers infer in float64
NumPy. ``dtype="float32"`` (default) runs the whole graph in float32: its deviation from the
observer is ~1e-8 rad (measured: ≤ 8e-9 rad on synthetic drives, ≤ 3.2e-8 rad over the race log;
the tests require < 1e-6 rad), so float64 is not needed for the 1e-6 rad parity, and float32
is 2.2× faster per step and 2.8× in batch (bench_latency.py). ``dtype="float64"`` reproduces the observer to
~1e-16 rad. onnxruntime has no float64 ``Atan``/``Tan`` kernel, so there β_kin is
t = (l_r/L)·sin δ / cos δ in float64, β₀ = atan(t) in float32, and one Newton step on
tan β − t in float64 (squares the float32 error: ~1e-8 → ~1e-16 rad); the float64 GRU cell is
written out in elementary ops (onnxruntime's ``GRU`` is float32 only).

Graph simplifications that keep the function (the MLP's are listed in :func:`_mlp_graph`;
each node costs ≈ 1 µs in a single-sample run): the target de-standardisation is folded into
the output layer (W·std_β, b·std_β + mean_β) and the input standardisation into the first
layer; the layer that reads β_kin is a Gemm on h plus a Gemm on the raw β_kin instead of a
concatenation; the MLP's validity rides on its first tanh layer; onnxruntime fuses each Gemm
with its tanh. File format 2 (``format_version``): ``beta_rad`` and ``valid`` are (N, 1)
(format 1 had (N,)).

Everything the consumer needs to know is in the model's ``metadata_props`` (keys
``sideslip.*``, JSON values): input/output names, shapes, units and channel order, the
vehicle, the observer and its configuration, the standardisation statistics and their origin
(the training split), the validity rule and the package version. See :func:`read_metadata`.
"""

from __future__ import annotations

import functools
import json
import math
import operator
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import __version__
from ..errors import ArtifactError, ChannelMissingError, ConfigError, NotFittedError
from ..signals.derived import speed_wheels
from ..signals.recording import Recording
from ..signals.schema import CHANNELS, WHEEL_SPEEDS

FloatArray = NDArray[np.float64]

#: Version of the graph interface (input/output names and metadata keys) written here.
FORMAT_VERSION = 2
#: Prefix of every metadata key written by :func:`export_onnx`.
META_PREFIX = "sideslip."
SUPPORTED = ("hybrid-mlp", "hybrid-mlp-stage1", "hybrid-gru")
#: Scale of the envelope slacks inside the MLP's first tanh layer: tanh(2⁴⁰·s) is ±1 for
#: |s| > 1e-11, far below the float32 rounding of the slack itself (see :func:`_mlp_graph`).
SIGN_SCALE = 2.0**40
_DTYPES = ("float64", "float32")


# ====================================================================== graph building
class _Builder:
    """A minimal ONNX graph builder: typed constants and auto-named nodes."""

    def __init__(self, dtype: str, opset: int) -> None:
        from onnx import TensorProto

        self.np_dtype = np.dtype(dtype)
        self.elem = TensorProto.DOUBLE if dtype == "float64" else TensorProto.FLOAT
        self.opset = opset
        self.nodes: list[Any] = []
        self.inits: list[Any] = []
        self._names: set[str] = set()
        self._count = 0

    def const(self, name: str, value: Any, dtype: Any = None) -> str:
        """An initializer ``name`` holding ``value`` (in the graph dtype unless given)."""
        from onnx import numpy_helper

        arr = np.asarray(value, dtype=self.np_dtype if dtype is None else dtype)
        if name in self._names:
            raise ValueError(f"duplicate initializer {name}")
        self._names.add(name)
        self.inits.append(numpy_helper.from_array(np.ascontiguousarray(arr), name))
        return name

    def op(self, op_type: str, *inputs: str, n_out: int = 1, name: str | None = None,
           **attrs: Any) -> Any:
        from onnx import helper

        self._count += 1
        base = name or f"{op_type.lower()}_{self._count}"
        outs = [base] if n_out == 1 else [f"{base}_{i}" for i in range(n_out)]
        self.nodes.append(helper.make_node(op_type, list(inputs), outs, name=f"n_{base}",
                                           **attrs))
        return outs[0] if n_out == 1 else outs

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

    def reduce_min(self, x: str, axis: int, name: str | None = None) -> str:
        """Minimum over ``axis``, kept as a dimension of size 1."""
        if self.opset >= 18:
            return self.op("ReduceMin", x, self.const(f"axes{self._count}", [axis], np.int64),
                           keepdims=1, name=name)
        return self.op("ReduceMin", x, axes=[axis], keepdims=1, name=name)

    def dense(self, x: str, w_t: FloatArray, b: FloatArray, prefix: str, tanh: bool,
              out: str | None = None) -> str:
        """x W + b as one Gemm (W stored transposed, (n_in, n_out)), then tanh
        (onnxruntime fuses Gemm + Tanh into one kernel); ``out`` names the output."""
        w, c = self.const(f"{prefix}.weight_t", w_t), self.const(f"{prefix}.bias", b)
        if not tanh:
            return self.op("Gemm", x, w, c, name=out)
        return self.op("Tanh", self.op("Gemm", x, w, c), name=out)


def _linear_arrays(layer: Any) -> tuple[FloatArray, FloatArray]:
    """(Wᵀ, b) of an ``nn.Linear`` as float64 (exact copies of the float32 weights)."""
    w = layer.weight.detach().cpu().numpy().astype(np.float64)
    b = layer.bias.detach().cpu().numpy().astype(np.float64)
    return np.ascontiguousarray(w.T), b


def _output_layer(layer: Any, y_stats: Any) -> tuple[FloatArray, FloatArray]:
    """The linear output layer with the target de-standardisation folded in:
    β̂ = (h W + b)·std + mean = h (W·std) + (b·std + mean)."""
    w, b = _linear_arrays(layer)
    return w * y_stats.std[None, :], b * y_stats.std + y_stats.mean


def _beta_kin(g: _Builder, delta: str, lf_m: float, lr_m: float) -> str:
    """β_kin = atan(l_r tan δ / (l_f + l_r)) (paper eq. 1) of a (N, 1) steering angle, rad.

    float32: atan(k·tan δ), k = l_r/(l_f + l_r). float64: onnxruntime lacks float64 Atan/Tan,
    so t = k·sin δ / cos δ in float64, β₀ = atan(t) in float32, then one Newton step on
    g(β) = tan β − t in float64: β₁ = β₀ − (tan β₀ − t)·cos²β₀ = β₀ − cos β₀·(sin β₀ − t cos β₀)
    (quadratic convergence: ~1e-8 → ~1e-16 rad).
    """
    from onnx import TensorProto

    k = g.const("vehicle.lr_over_wheelbase", lr_m / (lf_m + lr_m))
    if g.np_dtype == np.float32:
        return g.op("Atan", g.op("Mul", k, g.op("Tan", delta)), name="beta_kin_rad")
    t = g.op("Mul", k, g.op("Div", g.op("Sin", delta), g.op("Cos", delta)))
    b0 = g.op("Cast", g.op("Atan", g.op("Cast", t, to=TensorProto.FLOAT)),
              to=TensorProto.DOUBLE)
    cb = g.op("Cos", b0)
    corr = g.op("Mul", cb, g.op("Sub", g.op("Sin", b0), g.op("Mul", t, cb)))
    return g.op("Sub", b0, corr, name="beta_kin_rad")


def _beta_kin_row(g: _Builder, x: str, index: int, n_c: int, lf_m: float, lr_m: float) -> str:
    """β_kin (N, 1) from the measurement row, δ in column ``index``. float32:
    atan(tan(x) · k e_δ) — a Tan over the row and a MatMul with the column k·e_δ, two nodes
    where a Slice and a Mul would be three (the other columns' tangents meet exact zeros:
    finite tangents add 0; a non-finite input makes β_kin NaN, as it makes β̂ invalid).
    float64: :func:`_beta_kin` of the sliced column."""
    if g.np_dtype != np.float32:
        return _beta_kin(g, g.column(x, index), lf_m, lr_m)
    sel = np.zeros((n_c, 1))
    sel[index, 0] = lr_m / (lf_m + lr_m)
    t = g.op("MatMul", g.op("Tan", x), g.const("vehicle.lr_over_wheelbase.column", sel))
    return g.op("Atan", t, name="beta_kin_rad")


def _standardise(g: _Builder, f: str, stats: Any, prefix: str) -> str:
    """(f − mean) / std with the training-split statistics (Sub, Div: as the observer)."""
    return g.op("Div", g.op("Sub", f, g.const(f"{prefix}.mean", stats.mean[None, :])),
                g.const(f"{prefix}.std", stats.std[None, :]), name=f"{prefix}_standardised")


def _check_ranges(stats: Any) -> None:
    if not (np.all(np.isfinite(stats.lo)) and np.all(np.isfinite(stats.hi))):
        raise ConfigError("input statistics have non-finite training ranges; cannot export "
                          "the validity check")


def _envelope(stats: Any, margin: float, n_wheels: int,
              min_speed: float) -> tuple[FloatArray, FloatArray]:
    """Bounds of the check vector [x_s, S]: [lo − margin, n·v_min] and [hi + margin, ∞]."""
    _check_ranges(stats)
    return (np.append(stats.lo - margin, n_wheels * min_speed)[None, :],
            np.append(stats.hi + margin, np.inf)[None, :])


def _inside(g: _Builder, chk: str, lo: FloatArray, hi: FloatArray, name: str = "inside") -> str:
    """(N, 1) bool: lo ≤ chk ≤ hi in every column, chk = [x_s, S] (:meth:`LearnedObserver._valid`:
    every standardised input within the training range ± margin, and S/n ≥ v_min ⇔
    S ≥ n·v_min, exact for n a power of two; the GRU graph's test). Comparisons with NaN
    are false, so a NaN input is invalid; ±inf inputs are outside the finite bounds. The
    all-columns reduction is a bool ReduceMin from opset 20 on, before that via int32."""
    from onnx import TensorProto

    ok = g.op("And", g.op("GreaterOrEqual", chk, g.const("envelope.lo", lo)),
              g.op("LessOrEqual", chk, g.const("envelope.hi", hi)))
    if g.opset >= 20:
        return g.reduce_min(ok, 1, name=name)
    return g.op("Cast", g.reduce_min(g.op("Cast", ok, to=TensorProto.INT32), 1),
                to=TensorProto.BOOL, name=name)


def _speed_selector(channels: tuple[str, ...], vehicle: Any) -> tuple[FloatArray, int]:
    """(C, 1) 0/1 column with x·sel = S, the sum of the speed wheels (non-driven axle, else
    ``speed_mps``), and their number n (the in-car speed of
    :func:`sideslip.signals.derived.vehicle_speed` is S/n). The zeros add exactly, so for
    two wheels S is exactly a + b; 0·NaN = NaN only where an input is non-finite, and such a
    sample is invalid anyway."""
    names = (speed_wheels(vehicle) if all(w in channels for w in WHEEL_SPEEDS)
             else ("speed_mps",))
    sel = np.zeros((len(channels), 1))
    sel[[channels.index(c) for c in names], 0] = 1.0
    return sel, len(names)


def _envelope_slack(obs: Any, channels: tuple[str, ...]) -> tuple[FloatArray, FloatArray]:
    """(A, c) with ``x A + c ≥ 0`` in every column ⇔ the MLP observer's validity rule
    (:meth:`LearnedObserver._valid`) for a raw measurement row x:

    * every standardised input within its training range ± margin: in raw units
      μ + σ(lo − m) ≤ x_j ≤ μ + σ(hi + m) (σ > 0), columns x_j − lo_j and hi_j − x_j;
    * β_kin,s within its range: β_kin = atan(k tan δ) is increasing in δ on (−π/2, π/2), so
      its bounds are bounds on δ, atan(tan(β_bound)/k), intersected with δ's own;
    * in-car speed ≥ v_min: S − n·v_min with S the sum of the n speed wheels (or
      ``speed_mps``, n = 1);
    * a finite β̂: it is finite wherever every input is, and a non-finite input makes every
      column NaN (each is a dot product over the whole row, 0·NaN = 0·inf = NaN), so the
      test fails.

    The rewritten bounds equal the observer's up to rounding at the boundary itself.
    """
    st = obs._in_stats
    margin = float(obs.options["envelope_margin_sigma"])
    _check_ranges(st)
    lo = st.mean + st.std * (st.lo - margin)
    hi = st.mean + st.std * (st.hi + margin)
    n_c = len(channels)
    k = obs.vehicle.lr_m / (obs.vehicle.lf_m + obs.vehicle.lr_m)
    i_d = channels.index("steer_angle_rad")
    half_pi = 0.5 * math.pi
    d_lo = math.atan(math.tan(lo[n_c]) / k) if lo[n_c] > -half_pi else -half_pi
    d_hi = math.atan(math.tan(hi[n_c]) / k) if hi[n_c] < half_pi else half_pi
    lo_x, hi_x = lo[:n_c].copy(), hi[:n_c].copy()
    lo_x[i_d] = max(lo_x[i_d], d_lo)
    hi_x[i_d] = min(hi_x[i_d], d_hi)
    sel, n_w = _speed_selector(channels, obs.vehicle)
    eye = np.eye(n_c)
    a_mat = np.hstack([eye, -eye, sel])
    c = np.concatenate([-lo_x, hi_x, [-n_w * obs.min_speed_mps]])
    return a_mat, c


def _mlp_graph(g: _Builder, obs: Any, validity: bool) -> tuple[list[str], list[str]]:
    """The hybrid MLP from raw measurements, in as few nodes as keep the function (each node
    costs ≈ 1 µs of onnxruntime overhead in a single-sample run):

    * the input standardisation is folded into the first layer:
      (x − μ)/σ · W + b = x (W/σ) + (b − (μ/σ) W);
    * the layer whose input includes β_kin (stage 2's first, or stage 1's in the ablation) is
      split instead of fed a concatenation: h W_h + β_kin,s w_k + b, with
      β_kin,s = (β_kin − μ_k)/σ_k, is one Gemm on h whose bias input is the Gemm
      β_kin (w_k/σ_k) + (b − μ_k w_k/σ_k);
    * β_kin = atan(k · tan(x) e_δ) (float32): a Tan over the whole row and a MatMul with the
      column k·e_δ instead of a Slice and a Mul (the other columns' tangents are multiplied by
      exact zeros);
    * validity rides on the first layer: its Gemm also computes the slack columns of
      :func:`_envelope_slack`, scaled by ``2**40``, so that its tanh turns each into a sign,
      +1 inside and −1 outside (NaN for a non-finite input); the next layer reads those
      columns with zero weights (0·(±1) is exactly 0), and ``valid`` is one Gemm summing the
      signs and one comparison, sum ≥ n − ½. Two nodes where a separate Gemm, a ReduceMin
      and a comparison cost three (measured: ≈ 1.2 µs less per single-sample run).
    onnxruntime fuses each Gemm with its tanh.
    """
    channels = tuple(obs.input_channels())
    x = "measurements"
    n_c = len(channels)
    st = obs._in_stats
    bk = _beta_kin_row(g, x, channels.index("steer_angle_rad"), n_c, obs.vehicle.lf_m,
                       obs.vehicle.lr_m)
    model = obs.model
    layers = model.linear_layers()
    names = ([f"stage1.{2 * i}" for i in range(len(model.stage1) // 2)]
             + [f"stage2.{2 * i}" for i in range(len(model.stage2) // 2)] + ["output"])
    a_mat, c_slack = _envelope_slack(obs, channels) if validity else (None, None)
    a = h1 = x
    n_net = 0  # width of the first layer's network part (the sign columns follow it)
    for i, (layer, name) in enumerate(zip(layers, names, strict=True)):
        last = i == len(layers) - 1
        w, b = _output_layer(layer, obs._y_stats) if last else _linear_arrays(layer)
        if i == model.inject_layer:
            # β_kin's row: standardisation folded in, fed as the bias input
            w_k = w[-1:] / st.std[n_c]
            b = b - st.mean[n_c] * w_k[0]
            w = w[:-1]
        if i == 0:
            w_x = w / st.std[:n_c, None]
            w, b = w_x, b - (st.mean[:n_c] / st.std[:n_c]) @ w
            n_net = w.shape[1]
            if a_mat is not None:
                w = np.hstack([w, SIGN_SCALE * a_mat])
                b = np.concatenate([b, SIGN_SCALE * c_slack])
                if i == model.inject_layer:
                    w_k = np.hstack([w_k, np.zeros((1, a_mat.shape[1]))])
        elif i == 1 and a_mat is not None:
            w = np.vstack([w, np.zeros((a_mat.shape[1], w.shape[1]))])
        if i == model.inject_layer:
            c = g.op("Gemm", bk, g.const(f"{name}.weight_t.beta_kin", w_k),
                     g.const(f"{name}.bias", b))
            y = g.op("Gemm", a, g.const(f"{name}.weight_t", w), c)
            a = y if last else g.op("Tanh", y)
        else:
            a = g.dense(a, w, b, name, tanh=not last, out="beta_rad" if last else None)
        if i == 0:
            h1 = a
    beta = a
    if a_mat is None:
        return [beta], ["beta_rad"]
    n_sign = a_mat.shape[1]
    pick = np.zeros((n_net + n_sign, 1))
    pick[n_net:] = 1.0
    total = g.op("Gemm", h1, g.const("envelope.sign_sum", pick), name="envelope_signs")
    valid = g.op("GreaterOrEqual", total, g.const("envelope.all_inside", n_sign - 0.5),
                 name="valid")
    return [beta, valid], ["beta_rad", "valid"]


def _gru_weights(gru: Any) -> dict[str, FloatArray]:
    f = np.float64
    return {k: getattr(gru, k).detach().cpu().numpy().astype(f)
            for k in ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")}


def _gru_cell(g: _Builder, p: str, gru: Any, n_h: int,
              sequence: bool = False) -> tuple[str, str]:
    """One GRU step (PyTorch gate order r, z, n): (h' as (N, H), hidden_out (1, N, H)).

    ``sequence`` (float32 only): the N rows of ``p`` are N consecutive time steps of one
    stream; returns (every step's h as (N, H), the last state (1, 1, H)).

    float32: the ONNX ``GRU`` operator with ``linear_before_reset=1`` (PyTorch's variant);
    its gate order is z, r, h, so the blocks are reordered. float64 (onnxruntime's GRU has no
    float64 kernel): the equations of :class:`~sideslip.observers.learned.kernels.GRUWeights`.
    """
    wt = _gru_weights(gru)
    if g.np_dtype == np.float32:
        def zrh(a: FloatArray) -> FloatArray:
            r, z, n = np.split(a, 3, axis=0)
            return np.concatenate([z, r, n], axis=0)

        w = g.const("gru.W", zrh(wt["weight_ih_l0"])[None])
        r = g.const("gru.R", zrh(wt["weight_hh_l0"])[None])
        b = g.const("gru.B", np.concatenate([zrh(wt["bias_ih_l0"]), zrh(wt["bias_hh_l0"])])[None])
        # X of the ONNX GRU is (time, batch, in): a cell is 1 step of N streams, a sequence
        # N steps of 1 stream
        x3 = g.op("Unsqueeze", p, g.const("axes.step", [1 if sequence else 0], np.int64))
        y, h_out = g.op("GRU", x3, w, r, b, "", "hidden_in", n_out=2, name="gru",
                        hidden_size=n_h, linear_before_reset=1)
        hidden_out = g.op("Identity", h_out, name="hidden_out")
        return g.op("Reshape", y if sequence else hidden_out,
                    g.const("shape.hidden2d", [-1, n_h], np.int64)), hidden_out
    gi = g.dense(p, np.ascontiguousarray(wt["weight_ih_l0"].T), wt["bias_ih_l0"], "gru.ih",
                 tanh=False)
    h = g.op("Reshape", "hidden_in", g.const("shape.hidden2d", [-1, n_h], np.int64))
    gh = g.dense(h, np.ascontiguousarray(wt["weight_hh_l0"].T), wt["bias_hh_l0"], "gru.hh",
                 tanh=False)
    split = g.const("split.rz_n", [2 * n_h, n_h], np.int64)
    gi_rz, gi_n = g.op("Split", gi, split, n_out=2, axis=1)
    gh_rz, gh_n = g.op("Split", gh, split, n_out=2, axis=1)
    rz = g.op("Sigmoid", g.op("Add", gi_rz, gh_rz))
    r_, z = g.op("Split", rz, g.const("split.r_z", [n_h, n_h], np.int64), n_out=2, axis=1)
    n = g.op("Tanh", g.op("Add", gi_n, g.op("Mul", r_, gh_n)))
    # h' = (1 − z) n + z h
    h_new = g.op("Add", g.op("Mul", g.op("Sub", g.const("one", 1.0), z), n), g.op("Mul", z, h))
    hidden_out = g.op("Reshape", h_new, g.const("shape.hidden3d", [1, -1, n_h], np.int64),
                      name="hidden_out")
    return h_new, hidden_out


def _gru_graph(g: _Builder, obs: Any, validity: bool,
               sequence: bool = False) -> tuple[list[str], list[str]]:
    channels = tuple(obs.input_channels())
    o = obs.options
    x = "measurements"
    n_h = int(o["hidden"])
    col = {c: g.column(x, channels.index(c)) for c in ("ax_mps2", "ay_mps2", "yaw_rate_radps",
                                                        "steer_angle_rad")}
    bk = _beta_kin(g, col["steer_angle_rad"], obs.vehicle.lf_m, obs.vehicle.lr_m)
    sel, n_w = _speed_selector(channels, obs.vehicle)
    s = g.op("MatMul", x, g.const("speed.selector", sel), name="speed_wheel_sum")
    abs_s = g.op("Abs", s)
    # v = max(|S/n|, v_min) = max(|S|/n, v_min): division by a power of two is exact
    v = abs_s if n_w == 1 else g.op("Div", abs_s, g.const("speed.n_wheels", float(n_w)))
    v = g.op("Max", v, g.const("rate.min_speed_mps", float(o["rate_min_speed_mps"])))
    if o["small_angle"]:
        lateral = g.op("Sub", col["ay_mps2"], g.op("Mul", col["ax_mps2"], bk))
    else:
        lateral = g.op("Sub", g.op("Mul", col["ay_mps2"], g.op("Cos", bk)),
                       g.op("Mul", col["ax_mps2"], g.op("Sin", bk)))
    rate = g.op("Sub", g.op("Div", lateral, v), col["yaw_rate_radps"],
                name="beta_dot_kin_radps")
    xs = _standardise(g, g.op("Concat", x, rate, axis=1), obs._in_stats, "inputs")
    # nan_to_num(nan=0, posinf=0, neginf=0), as the observer does before the network:
    # x − x is 0 for finite x and NaN for ±inf and NaN
    finite = g.op("Equal", g.op("Sub", xs, xs), g.const("zero", 0.0))
    xs0 = g.op("Where", finite, xs, "zero")
    model = obs.model
    w, b = _linear_arrays(model.projection[0])
    p = g.dense(xs0, w, b, "projection.0", tanh=True)
    a, hidden_out = _gru_cell(g, p, model.gru, n_h, sequence)
    head = [m for m in model.head if hasattr(m, "weight")]
    for i, layer in enumerate([*head, model.output]):
        last = i == len(head)
        w, b = _output_layer(layer, obs._y_stats) if last else _linear_arrays(layer)
        a = g.dense(a, w, b, "output" if last else f"head.{2 * i}", tanh=not last,
                    out="beta_rad" if last else None)
    beta = a
    if not validity:
        return [beta, hidden_out], ["beta_rad", "hidden_out"]
    lo, hi = _envelope(obs._in_stats, float(o["envelope_margin_sigma"]), n_w, obs.min_speed_mps)
    inside = _inside(g, g.op("Concat", xs, s, axis=1), lo, hi)
    # a NaN/inf hidden_in would reach β̂ without touching the inputs: test β̂ itself
    fin = g.op("Less", g.op("Abs", beta), g.const("inf", np.inf))
    valid = g.op("And", inside, fin, name="valid")
    return [beta, hidden_out, valid], ["beta_rad", "hidden_out", "valid"]


# ====================================================================== metadata
def _channel_doc(name: str) -> dict[str, str]:
    c = CHANNELS[name]
    return {"channel": name, "unit": c.unit, "description": c.description}


def _interface(obs: Any, kind: str, dtype: str,
               validity: bool) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    channels = list(obs.input_channels())
    rows = {"mlp": "one row per sample", "gru": "one row per independent stream (one step)",
            "gru-sequence": "one row per time step of one stream, in time order"}[kind]
    n = "T" if kind == "gru-sequence" else "N"
    inputs: list[dict[str, Any]] = [{
        "name": "measurements", "dtype": dtype, "shape": [n, len(channels)],
        "unit": "SI, per column", "columns": [_channel_doc(c) for c in channels],
        "description": f"raw in-car measurements, {rows}, columns in this order",
    }]
    outputs: list[dict[str, Any]] = [{
        "name": "beta_rad", "dtype": dtype, "shape": [n, 1], "unit": "rad",
        "description": "side-slip angle at the CoG, β = atan2(vy, vx), ISO 8855",
    }]
    if kind != "mlp":
        h = int(obs.options["hidden"])
        streams = 1 if kind == "gru-sequence" else "N"
        inputs.append({"name": "hidden_in", "dtype": dtype, "shape": [1, streams, h],
                       "unit": "1", "description": "GRU hidden state before this step (the "
                       "first row); zeros at the start of a drive (after a reset)"})
        outputs.append({"name": "hidden_out", "dtype": dtype, "shape": [1, streams, h],
                        "unit": "1", "description": "GRU hidden state after this step (the "
                        "last row); feed it back as hidden_in at the next call"})
    if validity:
        outputs.append({"name": "valid", "dtype": "bool", "shape": [n, 1], "unit": "1",
                        "description": "inputs inside the training envelope, speed above "
                                       "the minimum, finite output (GRU: the consumer also "
                                       "discards the first warmup_steps steps after a "
                                       "reset)"})
    return inputs, outputs


def _metadata(obs: Any, kind: str, dtype: str, validity: bool) -> dict[str, Any]:
    from ..io import OBSERVER_RATE_HZ

    inputs, outputs = _interface(obs, kind, dtype, validity)
    in_cols = [*obs.input_channels(), "beta_kin_rad" if kind == "mlp" else "beta_dot_kin_radps"]
    o = obs.options
    validity_rule: dict[str, Any] = {
        "envelope_margin_sigma": float(o["envelope_margin_sigma"]),
        "min_speed_mps": obs.min_speed_mps,
        "warmup_steps": int(o.get("warmup_steps", 0)) if kind != "mlp" else 0,
    }
    return {
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        "observer": obs.name,
        "graph": {"mlp": "mlp", "gru": "gru-cell", "gru-sequence": "gru-sequence"}[kind],
        "config": obs.get_config(),
        "vehicle": obs.vehicle.to_dict(),
        "channels": list(obs.input_channels()),
        "inputs": inputs,
        "outputs": outputs,
        "dtype": dtype,
        # the rate sideslip.io.load resamples every log to, and the observers are trained at
        # (the GRU's dynamics, the warm-up length in steps assume it)
        "rate_hz": OBSERVER_RATE_HZ,
        "standardisation": {
            "origin": "training split",
            "n_train_samples": obs._info.get("n_train"),
            "input_columns": in_cols,
            "inputs": {"mean": obs._in_stats.mean.tolist(), "std": obs._in_stats.std.tolist(),
                       "lo": obs._in_stats.lo.tolist(), "hi": obs._in_stats.hi.tolist()},
            "target": {"column": "beta_rad", "mean": obs._y_stats.mean.tolist(),
                       "std": obs._y_stats.std.tolist()},
        },
        "validity": validity_rule if validity else None,
        # input-monitor fault bits (sideslip.signals.monitor) that invalidate this observer's
        # output; the monitor is causal NumPy/numba code beside the graph, not in it
        "monitor_bits": int(getattr(obs, "monitor_bits", 0)),
        "training": obs.training_info or None,
    }


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The ``sideslip.*`` metadata of an exported file, JSON-decoded, without the prefix."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return _decode_metadata({p.key: p.value for p in model.metadata_props}, path)


def _decode_metadata(props: Mapping[str, str], origin: Any) -> dict[str, Any]:
    meta = {k[len(META_PREFIX):]: json.loads(v) for k, v in props.items()
            if k.startswith(META_PREFIX)}
    if "graph" not in meta or "channels" not in meta:
        raise ArtifactError(f"{origin}: not an ONNX file exported by sideslip (no "
                            f"{META_PREFIX}graph / {META_PREFIX}channels metadata); found keys "
                            f"{sorted(props)}")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise ArtifactError(f"{origin}: exported in sideslip ONNX format {version} (package "
                            f"{meta.get('package_version', '?')}); this version reads format "
                            f"{FORMAT_VERSION} only (format 1 had beta_rad/valid of shape (N,), "
                            "format 2 has (N, 1)); export the model again")
    return meta


# ====================================================================== export
def _kind(observer: Any) -> str:
    from ..observers.learned.gru import HybridGRUObserver
    from ..observers.learned.mlp import HybridMLPObserver

    if isinstance(observer, HybridMLPObserver):
        return "mlp"
    if isinstance(observer, HybridGRUObserver):
        return "gru"
    raise ConfigError(f"cannot export observer {getattr(observer, 'name', type(observer))!r} to "
                      f"ONNX: only the learned observers ({', '.join(SUPPORTED)}) have a "
                      "network graph; the kinematic and EKF observers are closed-form / "
                      "recursive NumPy code to run as is")


def export_onnx(observer: Any, path: str | Path, *, opset: int = 17,
                dtype: str = "float32", validity: bool = True, sequence: bool = False) -> Path:
    """Write ``observer`` (a fitted hybrid MLP or GRU) as an ONNX model to ``path``.

    Parameters
    ----------
    observer:
        A fitted :class:`~sideslip.observers.learned.mlp.HybridMLPObserver` (either
        ``kin_stage``) or :class:`~sideslip.observers.learned.gru.HybridGRUObserver`.
    path:
        Output file (``.onnx``); parent folders are created.
    opset:
        ONNX opset of the default domain, 17–21.
    dtype:
        ``"float32"`` (default: the precision the network was trained in; deviation from the
        observer's float64 inference of order 1e-8 rad, faster) or ``"float64"`` (matches
        the observer to ~1e-16 rad).
    validity:
        Also output ``valid`` (the observer's validity flags, see the module docstring).
        ``False`` gives a smaller graph (lower latency) with β̂ (and the hidden state) only.
    sequence:
        GRU, float32 only: instead of the single-step cell, a graph whose T input rows are T
        consecutive steps of one stream (``hidden_in``/``hidden_out`` (1, 1, H): the state
        before the first and after the last row), for whole-log batch runs in one call.

    Returns the path written. Raises :class:`~sideslip.errors.ConfigError` for an observer
    without a network, or a bad ``opset``/``dtype``; :class:`~sideslip.errors.NotFittedError`
    for an unfitted one. The graph's interface is described in the module docstring and in the
    file's metadata (:func:`read_metadata`).
    """
    kind = _kind(observer)
    if not observer.is_fitted or observer.model is None or observer._in_stats is None:
        raise NotFittedError(f"cannot export {observer.name!r}: it is not fitted; train it "
                             "(fit) or load a trained artifact (load_observer) first")
    if dtype not in _DTYPES:
        raise ConfigError(f"dtype must be one of {_DTYPES}, got {dtype!r}")
    if not 17 <= int(opset) <= 21:
        raise ConfigError(f"opset must be between 17 and 21, got {opset}")
    if sequence and (kind != "gru" or dtype != "float32"):
        raise ConfigError(f"sequence=True exists for the hybrid GRU in float32 only (the ONNX "
                          f"GRU operator); got {observer.name} in {dtype}")
    try:
        import onnx
        from onnx import helper
    except ImportError as e:  # pragma: no cover - optional dependency
        raise ConfigError(f"ONNX export needs the 'export' extra (pip install "
                          f"'sideslip[export]'): {e}") from None

    g = _Builder(dtype, int(opset))
    n_c = len(observer.input_channels())
    if kind == "mlp":
        outs, out_names = _mlp_graph(g, observer, validity)
    else:
        outs, out_names = _gru_graph(g, observer, validity, sequence)
        kind = "gru-sequence" if sequence else "gru"
    assert outs == out_names, (outs, out_names)
    rows, streams = ("T", 1) if sequence else ("N", "N")
    n_h = int(observer.options.get("hidden", 0))
    inputs = [helper.make_tensor_value_info("measurements", g.elem, [rows, n_c])]
    if kind != "mlp":
        inputs.append(helper.make_tensor_value_info("hidden_in", g.elem, [1, streams, n_h]))
    from onnx import TensorProto

    shapes: dict[str, tuple[int, list[Any]]] = {
        "beta_rad": (g.elem, [rows, 1]), "valid": (TensorProto.BOOL, [rows, 1]),
              "hidden_out": (g.elem, [1, streams, n_h])}
    outputs = [helper.make_tensor_value_info(n, *shapes[n]) for n in out_names]
    meta = _metadata(observer, kind, dtype, validity)
    doc = (f"sideslip {observer.name} observer for vehicle {observer.vehicle.name}: raw SI "
           f"measurements ({', '.join(observer.input_channels())}) -> beta_rad (rad). See "
           f"metadata keys {META_PREFIX}*.")
    graph = helper.make_graph(g.nodes, f"sideslip_{observer.name.replace('-', '_')}", inputs,
                              outputs, g.inits, doc_string=doc)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", int(opset))],
                              producer_name="sideslip", producer_version=__version__,
                              doc_string=doc)
    # the lowest IR version of the opset: readable by older runtimes
    model.ir_version = 8 if opset <= 18 else 9 if opset <= 20 else 10
    helper.set_model_props(model, {META_PREFIX + k: json.dumps(v) for k, v in meta.items()})
    onnx.checker.check_model(model, full_check=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))
    return path


# ====================================================================== running
class OnnxStepper:
    """Runs an exported file with onnxruntime, one thread, all graph optimisations.

    * :meth:`step` — streaming: one sample dict ``{channel: value}`` (SI) -> β̂ in rad; carries
      the GRU hidden state between calls; :attr:`valid` holds the last step's validity (incl.
      the GRU warm-up). Inputs and outputs are preallocated and bound once (IOBinding), so a
      step costs one ``run_with_iobinding`` plus copying the sample into the input buffer.
    * :meth:`run_batch` — a whole recording: MLP in calls over chunks of samples; GRU cell by
      stepping through the samples (the cell's N rows are N independent streams, not N time
      steps); a GRU exported with ``sequence=True`` in chunks of time steps.
    * :meth:`reset` — start of a drive (GRU: zero hidden state, warm-up counter 0).

    As :meth:`sideslip.observers.base.Observer.step`: a sample with a non-finite input is not
    run; the last estimate (0 after a reset) is held and flagged invalid (and the GRU state
    and warm-up count do not advance). ``monitor=True`` also runs the shared causal input
    monitor (:class:`sideslip.signals.monitor.InputMonitor`, numba, beside the graph) and
    clears ``valid`` where it raises one of the observer's ``monitor_bits`` (in the
    metadata): then ``valid`` equals the observer's ``Estimate.valid`` exactly. Without it,
    ``valid`` is the graph's (envelope, speed, finite output; GRU warm-up).
    """

    def __init__(self, path: str | Path, *, monitor: bool = False) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own (non-sideslip) exception types
            raise ArtifactError(f"{self.path}: onnxruntime cannot load the model: {e}") from None
        self.metadata = _decode_metadata(self.session.get_modelmeta().custom_metadata_map,
                                         self.path)
        self.channels: tuple[str, ...] = tuple(self.metadata["channels"])
        self.is_gru = self.metadata["graph"] in ("gru-cell", "gru-sequence")
        self.is_sequence = self.metadata["graph"] == "gru-sequence"
        self.dtype = np.dtype(self.metadata["dtype"])
        self.has_valid = self.metadata.get("validity") is not None
        self.warmup_steps = int(self.metadata["validity"]["warmup_steps"]) if (
            self.has_valid) else int(self.metadata["config"].get("warmup_steps", 0))
        self.hidden = int(self.metadata["config"]["hidden"]) if self.is_gru else 0
        self._get = operator.itemgetter(*self.channels)
        n_c = len(self.channels)
        self._x = np.zeros((1, n_c), dtype=self.dtype)
        # struct.pack_into writes the sample straight into the bound input buffer
        self._pack = struct.Struct(f"={n_c}{'f' if self.dtype == np.float32 else 'd'}").pack_into
        self._beta = np.zeros((1, 1), dtype=self.dtype)
        self._valid = np.ones((1, 1), dtype=bool)
        # memoryviews index to Python float / bool without creating NumPy scalars
        self._beta_mv: Any = self._beta.reshape(-1).data
        self._valid_mv: Any = self._valid.reshape(-1).data
        self._xbuf: Any = self._x.data
        self._h = [np.zeros((1, 1, self.hidden), dtype=self.dtype) for _ in range(2)]
        self._bindings = [self._bind(i) for i in range(2 if self.is_gru else 1)]
        self._run = self._runner()
        #: Validity of the last :meth:`step` (True where the file has no ``valid`` output,
        #: apart from the GRU warm-up).
        self.valid = False
        self.monitor_bits = int(self.metadata.get("monitor_bits", 0))
        self._monitor: Any = None
        if monitor:
            from ..signals.monitor import InputMonitor
            from ..vehicle.presets import VehicleParams

            vehicle = VehicleParams.from_dict(self.metadata["vehicle"], origin=str(self.path))
            self._monitor = InputMonitor(vehicle, float(self.metadata["rate_hz"]))
        self._b0 = self._bindings[0]
        if not self.is_gru and self._monitor is None:
            self.step = self._mlp_stepper()  # type: ignore[method-assign]
        self.reset()

    def _bind(self, i: int) -> Any:
        b = self.session.io_binding()
        self._bind_in(b, "measurements", self._x)
        self._bind_out(b, "beta_rad", self._beta)
        if self.has_valid:
            self._bind_out(b, "valid", self._valid)
        if self.is_gru:
            self._bind_in(b, "hidden_in", self._h[i])
            self._bind_out(b, "hidden_out", self._h[1 - i])
        return b

    def _runner(self) -> Any:
        """``run(binding)``: the C++ session's ``run_with_iobinding`` called directly where
        this onnxruntime exposes it (the public wrapper adds a Python frame and argument
        handling), else the public method; both with one preallocated ``RunOptions``."""
        import onnxruntime as ort

        c_sess = getattr(self.session, "_sess", None)
        c_bind = [getattr(b, "_iobinding", None) for b in self._bindings]
        # one RunOptions for every run: passing None makes onnxruntime build a default one
        # per call, ≈ 3 µs (measured: 16.0 → 13.5 µs per single-sample run of the MLP)
        run_options = ort.RunOptions()
        if c_sess is not None and hasattr(c_sess, "run_with_iobinding") and all(c_bind):
            self._bindings = c_bind
            run = c_sess.run_with_iobinding
        else:
            run = self.session.run_with_iobinding
        self._run_raw, self._run_options = run, run_options
        return lambda b: run(b, run_options)
        return lambda b: self.session.run_with_iobinding(b, run_options)

    @staticmethod
    def _bind_in(b: Any, name: str, arr: np.ndarray) -> None:
        # by pointer: each run reads the buffer as it is then (no copy at bind time)
        b.bind_input(name, "cpu", 0, arr.dtype, list(arr.shape), arr.ctypes.data)

    @staticmethod
    def _bind_out(b: Any, name: str, arr: np.ndarray) -> None:
        b.bind_output(name, "cpu", 0, arr.dtype, list(arr.shape), arr.ctypes.data)

    def reset(self) -> None:
        """Start of a drive: zero hidden state, warm-up counter 0, held estimate 0."""
        for h in self._h:
            h[...] = 0.0
        self._cur = 0
        self._k = 0
        self._last = 0.0
        if self._monitor is not None:
            self._monitor.reset()

    def _missing(self, sample: Mapping[str, float]) -> ChannelMissingError:
        missing = [c for c in self.channels if c not in sample]
        return ChannelMissingError(
            f"sample at t={sample.get('t_s', float('nan'))} s lacks channel(s) "
            f"{', '.join(missing)} needed by {self.path.name} (channels "
            f"{', '.join(self.channels)}, SI units)")

    def step(self, sample: Mapping[str, float]) -> float:
        """β̂ (rad) for one sample ``{channel: value}`` (SI); sets :attr:`valid`."""
        try:
            vals = self._get(sample)
        except KeyError:
            raise self._missing(sample) from None
        bits = self._monitor.step(sample) if self._monitor is not None else 0
        if not math.isfinite(sum(vals)):  # NaN/inf anywhere: hold the last estimate
            self.valid = False
            return self._last
        self._pack(self._xbuf, 0, *vals)
        if self.is_gru:
            self._run(self._bindings[self._cur])
            self._cur ^= 1  # hidden_out of this step is hidden_in of the next
            self.valid = self._valid_mv[0] and self._k >= self.warmup_steps
            self._k += 1
        else:
            self._run(self._bindings[0])
            self.valid = self._valid_mv[0]
        if bits & self.monitor_bits:
            self.valid = False
        self._last = beta = self._beta_mv[0]
        return beta

    def _mlp_stepper(self) -> Any:
        """:meth:`step` for an MLP file without the monitor: the same, as a closure over its
        buffers (no attribute look-ups, no extra frame: this is the latency-critical path;
        installed as ``self.step`` by ``__init__``)."""
        get, pack, xbuf = self._get, self._pack, self._xbuf
        beta_mv, valid_mv = self._beta_mv, self._valid_mv
        fire = functools.partial(self._run_raw, self._b0, self._run_options)
        isfinite = math.isfinite
        stepper = self

        def step(sample: Mapping[str, float]) -> float:
            """β̂ (rad) for one sample ``{channel: value}`` (SI); sets :attr:`valid`."""
            try:
                vals = get(sample)
            except KeyError:
                raise stepper._missing(sample) from None
            if not isfinite(sum(vals)):  # NaN/inf anywhere: hold the last estimate
                stepper.valid = False
                return stepper._last
            pack(xbuf, 0, *vals)
            fire()
            stepper.valid = valid_mv[0]
            stepper._last = beta = beta_mv[0]
            return beta

        def step_checked_by_graph(sample: Mapping[str, float]) -> float:
            """As ``step``; the graph's validity columns make β̂ NaN for any non-finite input
            (0·NaN and 0·inf are NaN, :func:`_mlp_graph`), so the check comes after the run."""
            try:
                vals = get(sample)
            except KeyError:
                raise stepper._missing(sample) from None
            pack(xbuf, 0, *vals)
            fire()
            beta = beta_mv[0]
            if beta != beta:  # a non-finite input: hold the last estimate
                stepper.valid = False
                return stepper._last
            stepper.valid = valid_mv[0]
            stepper._last = beta
            return beta

        return step_checked_by_graph if self.has_valid else step

    def run_batch(self, recording: Recording, *, with_valid: bool = False,
                  chunk_rows: int = 4096) -> FloatArray | tuple[FloatArray, NDArray[np.bool_]]:
        """β̂ over a whole recording, rad (and the validity flags with ``with_valid``).

        MLP: runs over chunks of ``chunk_rows`` samples (activations stay in cache: faster
        than one call over the whole log). GRU sequence graph: the same chunks, the hidden
        state carried from one to the next. GRU cell: a reset, then one run per sample.
        """
        missing = [c for c in self.channels if c not in recording]
        if missing:
            raise ChannelMissingError(f"{recording.meta.name}: {self.path.name} needs channels "
                                      f"{', '.join(missing)}; present: "
                                      f"{', '.join(recording.names)}")
        x = np.ascontiguousarray(recording.matrix(self.channels), dtype=self.dtype)
        n = x.shape[0]
        finite: NDArray[np.bool_] = np.asarray(np.isfinite(x).all(axis=1))
        beta = np.empty(n, dtype=self.dtype)
        valid = np.ones(n, dtype=bool)
        if not self.is_gru or (self.is_sequence and finite.all()):
            names = ["beta_rad", "valid"] if self.has_valid else ["beta_rad"]
            if self.is_sequence:
                names.append("hidden_out")
            h = np.zeros((1, 1, self.hidden), dtype=self.dtype)
            run = self.session.run
            for i in range(0, n, chunk_rows):
                feeds = {"measurements": x[i:i + chunk_rows]}
                if self.is_sequence:
                    feeds["hidden_in"] = h
                res = run(names, feeds)
                beta[i:i + chunk_rows] = res[0][:, 0]
                if self.has_valid:
                    valid[i:i + chunk_rows] = res[1][:, 0]
                if self.is_sequence:
                    h = res[-1]
            if self.is_gru:
                valid[:self.warmup_steps] = False
            elif not finite.all():
                # hold the last finite sample's estimate (0 before the first), as streaming
                last = np.maximum.accumulate(np.where(finite, np.arange(n), -1))
                beta = np.where(last >= 0, beta[np.maximum(last, 0)], 0.0).astype(self.dtype)
                valid &= finite
        else:
            self.reset()
            cell, bindings, xbuf = self._run, self._bindings, self._x
            held, k = 0.0, 0
            for i in range(n):
                if not finite[i]:
                    beta[i], valid[i] = held, False
                    continue
                xbuf[0] = x[i]
                cell(bindings[k & 1])
                beta[i] = held = self._beta[0, 0]
                valid[i] = self._valid[0, 0] and k >= self.warmup_steps
                k += 1
            self._cur, self._k, self._last = k & 1, k, float(held)
        if self._monitor is not None:
            from ..signals.monitor import InputMonitor

            flags = InputMonitor(self._monitor.vehicle, recording.meta.rate_hz).flags(recording)
            valid &= (flags & self.monitor_bits) == 0
        out = beta.astype(np.float64)
        return (out, valid) if with_valid else out

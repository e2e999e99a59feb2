"""The hybrid TCN (:mod:`sideslip.observers.learned.tcn`) as a streaming ONNX graph: one step
of N independent streams, the inner filter and the network's input histories as explicit
state tensors::

    inputs   measurements (N, C) raw SI;  t_s (N, 1) s;  faults (N, 1) int32, the input
             monitor's bits of this sample (0 where nobody monitors);
             filter_state_in (N, N_STATE);  history{i}_in (N, B, L_i, C_i)  (zeros: a new drive)
    graph    v      = measurements @ speed_weights                       (in-car speed)
             β_kin, β̇_kin                               (:func:`.graph.kinematic_rate`)
             filter = EKF-DBM step at u = (δ, v), z = (a_y, r), gated where faults has
                      a bit of filter_gated_bits                       (:mod:`.ekf_graph`)
             f      = the features of :mod:`~sideslip.observers.learned.tcn_features`
             z      = nan_to_num((f − mean) / std)
             (μ, s) = the network on z and S·z, mirror-combined      (:func:`network`)
             β̂      = β̂_f + (σ_Δ g) μ, g the correction's gain (without the filter's
                      features: σ_Δ μ, g = 1),
             σ_own  = σ_Δ exp(s);  σ = the calibrated σ with σ_own   (:func:`.graph.sigma`)
    outputs  beta_rad (N, 1) rad;  valid (N, 1) bool;  sigma_rad (N, 1) rad;
             filter_state_out, history{i}_out (feed back at the next step)

``valid`` is the envelope rule over every feature column, the speed, a finite β̂ and the
filter in its dynamic mode; the first R − 1 steps after a reset (the receptive field's
warm-up) are the consumer's to discard (``validity.warmup_steps`` in the metadata; the
runtime counts them). The network is the :class:`~sideslip.observers.learned.spec.TCNNet`
of the export description, its layers as its :class:`~sideslip.observers.learned.spec.
TCNShape` describes them — the description the torch module and the compiled kernels read
(which keep ring buffers; the graph shifts its histories instead).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ConfigError
from ..observers.filters.kernels import MODE_DYNAMIC
from ..observers.filters.layout import N_STATE, describe_carried_state
from ..observers.learned.spec import LearnedExport, TCNNet, mirror_combine
from ..observers.learned.tcn_features import SIGMA_FILTER_FLOOR_RAD, feature_names
from .ekf_graph import ekf_step
from .graph import GraphBuilder, envelope, inside, kinematic_rate, sigma, speed, standardise
from .metadata import BETA, FAULTS, FILTER_STATE_IN, FILTER_STATE_OUT, MEASUREMENTS, T_S, VALID

#: The ONNX operator of each activation a TCN shape names.
_ACTIVATIONS = {"tanh": "Tanh"}


class StateTensor(NamedTuple):
    """A state the graph carries between steps: its input and output names and its shape
    after the stream dimension N."""

    input: str
    output: str
    shape: tuple[int, ...]
    description: str


def tcn_states(desc: LearnedExport) -> list[StateTensor]:
    """The state tensors of the TCN graph of ``desc``: the filter's, then one input history
    per layer that reads past steps (:func:`network`)."""
    return [StateTensor(FILTER_STATE_IN, FILTER_STATE_OUT, (N_STATE,),
                        describe_carried_state()), *history_states(_network(desc))]


def history_states(net: TCNNet) -> list[StateTensor]:
    """The input history of each conv layer of ``net`` that reads past steps, as
    :func:`network` carries it."""
    branches = net.shape.branches
    return [StateTensor(f"history{i}_in", f"history{i}_out",
                        (branches, conv.history, conv.n_in),
                        f"the last {conv.history} inputs of conv layer {i}, oldest first, each "
                        f"its {conv.n_in} values" + (" (rows: z, S·z)" if branches == 2 else ""))
            for i, conv in enumerate(net.shape.convs) if conv.history]


def _network(desc: LearnedExport) -> TCNNet:
    """The TCN of ``desc``, checked against what the graph computes: its feature columns
    (:mod:`~sideslip.observers.learned.tcn_features`), its mirror map iff it is symmetric, a
    linear output layer."""
    net = desc.network
    if not isinstance(net, TCNNet) or desc.filter is None:
        raise ConfigError(f"{desc.observer}: a TCN export needs a TCN description with its "
                          f"filter, got {type(net).__name__}")
    want = feature_names((), desc.filter_features)
    if (desc.feature_names != want or net.shape.symmetric != (desc.mirror is not None)
            or net.head.layers[-1].tanh):
        raise ConfigError(f"{desc.observer}: the TCN graph computes the features {want}, a "
                          f"mirror map iff the network is symmetric, and a linear output; got "
                          f"{desc.feature_names}, mirror {desc.mirror is not None}, symmetric "
                          f"{net.shape.symmetric}")
    return net


def _meas_ok(g: GraphBuilder, gated_bits: int) -> str:
    """(N, 1) bool: no bit of ``gated_bits`` set in the int32 ``faults`` input (bit b of f is
    ⌊f / 2^b⌋ mod 2: integer operators of every opset)."""
    bits = [1 << b for b in range(31) if gated_bits >> b & 1]
    if not bits:
        return g.op("Equal", FAULTS, FAULTS)
    set_ = g.op("Mod", g.op("Div", FAULTS, g.const("faults.bit_values", [bits], np.int32)),
                g.const("faults.two", 2, np.int32))
    return g.op("Equal", g.reduce("ReduceMax", set_, 1), g.const("faults.zero", 0, np.int32))


def _selection(desc: LearnedExport, columns: list[str | np.ndarray]) -> np.ndarray:
    """The (C, k) matrix whose product with the measurements gives ``columns`` (a channel
    name: that channel; an array: those weights)."""
    sel = np.zeros((len(desc.channels), len(columns)))
    for j, col in enumerate(columns):
        if isinstance(col, str):
            sel[desc.channels.index(col), j] = 1.0
        else:
            sel[:, j] = col
    return sel


def network(g: GraphBuilder, net: TCNNet, zs: str,
            mirror: tuple[np.ndarray, np.ndarray] | None) -> str:
    """The network on the standardised inputs ``zs`` (N, F), read from its description
    ``net`` (its :class:`~sideslip.observers.learned.spec.TCNShape` and weights): (N, 2), the
    mirror-combined (μ, s) with ``mirror`` (signs, source) (:func:`~sideslip.observers.
    learned.spec.mirror_combine`, the even offset included), else the outputs on z.

    The B branches of a stream (z and S·z; z alone without the symmetry) are its B rows,
    a (N, B, 1, C). Layer i keeps its last L = (k − 1)·d inputs in ``history{i}``
    (N, B, L, n_in), oldest first::

        window   = [history_i, a]                         (N, B, L + 1, n_in)
        history_i ← window[:, :, 1:]
        a        ← act([a_{t−ℓ} for ℓ in lags] @ W_i + b_i)  (+ a: residual)

    the lag-stacked input gathered from the window in one node (block ℓ: the row at
    position L − ℓ)."""
    c = g.const
    n = net.n_inputs
    if mirror is None:
        a = g.reshape(zs, [-1, 1, 1, n])
    else:
        signs, source = mirror
        # [z, S·z] = z @ [I, P], P[source[j], j] = signs[j]: one product a column, exact
        both = np.zeros((n, 2 * n))
        both[:, :n] = np.eye(n)
        both[np.asarray(source), n + np.arange(n)] = signs
        a = g.reshape(g.op("MatMul", zs, c("mirror.both", both)), [-1, 2, 1, n])
    act = _ACTIVATIONS[net.shape.activation]
    for i, layer in enumerate(net.layers):
        conv = layer.conv
        lags = a
        if conv.history:
            window = g.op("Concat", f"history{i}_in", a, axis=2)
            g.op("Slice", window, c(f"history{i}.start", [1], np.int64),
                 c(f"history{i}.end", [conv.history + 1], np.int64),
                 g.shared("axis2", [2], np.int64), name=f"history{i}_out")
            # whole rows (a step's n_in values each): faster than gathering single values
            index = [conv.history - lag for lag in conv.lags]
            lags = g.reshape(g.op("Gather", window, c(f"conv{i}.lags", index, np.int64),
                                  axis=2), [0, 0, 1, -1])
        y = g.op(act, g.op("Add", g.op("MatMul", lags, c(f"conv{i}.weight", layer.dense.weight)),
                           c(f"conv{i}.bias", layer.dense.bias)))
        a = g.op("Add", a, y) if conv.residual else y
    for i, dense in enumerate(net.head.layers):
        a = g.op("Add", g.op("MatMul", a, c(f"head.{i}.weight", dense.weight)),
                 c(f"head.{i}.bias", dense.bias))
        if dense.tanh:
            a = g.op(act, a)
    a = g.reshape(a, [-1, net.shape.branches * net.head.n_outputs])
    if mirror is None:
        return a
    # the combination (spec.mirror_combine) is linear: its matrix from the basis vectors;
    # products with ±½ and 0 are exact, one rounding each
    n_out = net.head.n_outputs
    basis = np.eye(2 * n_out)
    combine = np.column_stack(mirror_combine(basis[:, :n_out], basis[:, n_out:]))
    out = g.op("MatMul", a, c("mirror.combine", combine))
    if not net.even_offset:
        return out
    # the symmetric network's even constant, after (μ − μ_m)/2 (+ 0 leaves s as it is)
    offset = mirror_combine(np.zeros((1, n_out)), np.zeros((1, n_out)), net.even_offset)
    return g.op("Add", out, c("output.even_offset", np.column_stack(offset)))


def tcn_graph(g: GraphBuilder, desc: LearnedExport, validity: bool,
              with_sigma: bool) -> list[str]:
    """Write the hybrid TCN of ``desc`` into ``g`` (with ``valid`` if ``validity``, with
    ``sigma_rad`` if ``with_sigma``); returns its output names: beta_rad, valid, sigma_rad,
    then the states' outputs (:func:`tcn_states`)."""
    net = _network(desc)
    assert desc.filter is not None
    c = g.const
    v = speed(g, desc)
    rate, bk = kinematic_rate(g, desc, v)
    u = g.op("MatMul", MEASUREMENTS, c("filter.u_select", _selection(
        desc, ["steer_angle_rad", np.asarray(desc.speed_weights, dtype=np.float64)])))
    z_meas = g.op("MatMul", MEASUREMENTS, c("filter.z_select", _selection(
        desc, ["ay_mps2", "yaw_rate_radps"])))
    filt = ekf_step(g, desc.filter, T_S, u, z_meas, bk, _meas_ok(g, desc.filter_gated_bits),
                    FILTER_STATE_IN, FILTER_STATE_OUT)
    cols = [MEASUREMENTS, bk, rate]
    if desc.filter_features:
        nom = c("filter.stiffness_nom", [desc.filter.model.stiffness_front_nom_npr,
                                         desc.filter.model.stiffness_rear_nom_npr])
        innov = filt.innovation
        cols += [filt.beta,
                 g.op("Log", g.op("Max", filt.sigma_filter,
                                  c("filter.sigma_floor", SIGMA_FILTER_FLOOR_RAD))),
                 g.op("Div", g.op("Mul", filt.stiffness_rel, nom), nom),
                 g.op("Where", g.op("Equal", g.op("Sub", innov, innov), g.shared("zero", 0.0)),
                      innov, "zero")]
    dynamic = g.op("Equal", filt.mode, c("filter.mode_dynamic", MODE_DYNAMIC))
    if desc.filter_features:
        cols.append(g.op("Cast", dynamic, to=g.elem))
    xs = standardise(g, g.op("Concat", *cols, axis=1), desc)
    # nan_to_num(nan=0, posinf=0, neginf=0), as the observer does before the network
    zero = g.shared("zero", 0.0)
    zs = g.op("Where", g.op("Equal", g.op("Sub", xs, xs), zero), xs, zero)
    out = network(g, net, zs, desc.mirror)
    mu, log_s = g.op_n("Split", out, c("output.split", [1, 1], np.int64), n_out=2, axis=1)
    scale = c("target.std", float(desc.target.std[0]))
    # the correction's scale σ_Δ·g, one float64 product as the observer forms it
    corr_scale = c("correction.scale", float(desc.target.std[0]) * float(desc.correction_gain))
    corr = g.op("Mul", mu, corr_scale, name=None if desc.filter_features else BETA)
    if desc.filter_features:
        g.op("Add", filt.beta, corr, name=BETA)
    own = g.op("Mul", g.op("Exp", log_s), scale, name="sigma_own_rad")
    outputs = [BETA]
    if validity:
        env = envelope(desc)
        ok = inside(g, g.op("Concat", xs, v, axis=1), np.append(env.lo, env.min_speed_mps),
                    np.append(env.hi, np.inf))
        fin = g.op("Less", g.op("Abs", BETA), c("inf", np.inf))
        outputs.append(g.op("And", g.op("And", ok, fin), dynamic, name=VALID))
    if with_sigma:
        outputs.append(sigma(g, desc, own))
    return outputs + [s.output for s in tcn_states(desc)]

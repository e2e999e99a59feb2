"""The hybrid GRU (Graber et al. 2019) as an ONNX graph fed with raw SI measurements.

As a **single-step cell**, row i of the batch an independent stream with its own state::

    inputs   measurements (N, C) raw SI;  hidden_in (1, N, H)  (zeros at the start of a drive)
    graph    v      = measurements @ speed_weights                  (in-car speed, signed)
             β̇_kin = (a_y cos β_kin − a_x sin β_kin) / max(|v|, v_rate) − ψ̇
                                                        (small_angle: a_y − a_x β_kin)
                      (without a_x among the channels: its term dropped, as the observer)
             f_s    = nan_to_num(([measurements, β̇_kin] − mean) / std)
             g      = gates(f_s);  h' = GRU(g, h)           (PyTorch gate order r, z, n)
             β̂     = head(h') · std_β + mean_β
             σ      = the calibrated σ of β̂ of |a_y| and v                (:func:`.graph.sigma`)
    outputs  beta_rad (N, 1) rad;  hidden_out (1, N, H);  valid (N, 1) bool;
             sigma_rad (N, 1) rad

As a **sequence** (float32 only), its T input rows are T consecutive steps of one stream
(``hidden_in`` / ``hidden_out`` (1, 1, H) the state before the first and after the last row).
The network is the :class:`~sideslip.observers.learned.spec.GRUNet` of the observer's export
description, the one the compiled inference kernels run.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..observers.learned.spec import GRUNet, LearnedExport
from .graph import (
    GraphBuilder,
    envelope,
    inside,
    kinematic_rate,
    output_layer,
    sigma,
    speed,
    standardise,
)
from .metadata import BETA, HIDDEN_IN, HIDDEN_OUT, MEASUREMENTS, VALID

FloatArray = NDArray[np.float64]


def _zrh(a: FloatArray) -> FloatArray:
    """Gate blocks (r, z, n) along axis 0 reordered to the ONNX GRU's (z, r, h)."""
    r, z, n = np.split(a, 3, axis=0)
    return np.concatenate([z, r, n], axis=0)


def gru_cell(g: GraphBuilder, x: str, net: GRUNet, sequence: bool) -> tuple[str, str]:
    """The gate chain and one GRU step from ``x`` (N, n_in): (h' as (N, H), hidden_out).

    ``sequence`` (float32 only): the N rows of ``x`` are N consecutive time steps of one
    stream; returns (every step's h as (N, H), the last state (1, 1, H)).

    float32: the ONNX ``GRU`` operator with ``linear_before_reset=1`` (PyTorch's variant) on
    the gate chain without its last (linear input-gate) layer, which becomes the operator's
    W; its gate order is z, r, h, so the blocks are reordered. float64 (onnxruntime's GRU
    has no float64 kernel): the equations of :mod:`~sideslip.observers.learned.spec` in
    elementary operators.
    """
    n_h = net.hidden
    *pre, gates = net.gates.layers
    if gates.tanh:
        raise ConfigError("the last layer of the GRU's gate chain must be linear (the input "
                          "gates)")
    shape2d = g.const("shape.hidden2d", [-1, n_h], np.int64)
    if g.is_float32:
        p = g.chain(x, tuple(pre), "gates")
        w = g.const("gru.W", _zrh(gates.weight.T)[None])
        r = g.const("gru.R", _zrh(net.w_hh.T)[None])
        b = g.const("gru.B", np.concatenate([_zrh(gates.bias), _zrh(net.b_hh)])[None])
        # X of the ONNX GRU is (time, batch, in): a cell is 1 step of N streams, a sequence
        # N steps of 1 stream
        x3 = g.op("Unsqueeze", p, g.const("axes.step", [1 if sequence else 0], np.int64))
        y, h_out = g.op_n("GRU", x3, w, r, b, "", HIDDEN_IN, n_out=2, name="gru",
                          hidden_size=n_h, linear_before_reset=1)
        hidden_out = g.op("Identity", h_out, name=HIDDEN_OUT)
        return g.op("Reshape", y if sequence else hidden_out, shape2d), hidden_out
    gi = g.chain(x, net.gates.layers, "gates")
    h = g.op("Reshape", HIDDEN_IN, shape2d)
    gh = g.dense(h, net.w_hh, net.b_hh, "gru.hh", tanh=False)
    split = g.const("split.rz_n", [2 * n_h, n_h], np.int64)
    gi_rz, gi_n = g.op_n("Split", gi, split, n_out=2, axis=1)
    gh_rz, gh_n = g.op_n("Split", gh, split, n_out=2, axis=1)
    rz = g.op("Sigmoid", g.op("Add", gi_rz, gh_rz))
    r_, z = g.op_n("Split", rz, g.const("split.r_z", [n_h, n_h], np.int64), n_out=2, axis=1)
    n = g.op("Tanh", g.op("Add", gi_n, g.op("Mul", r_, gh_n)))
    # h' = (1 − z) n + z h
    h_new = g.op("Add", g.op("Mul", g.op("Sub", g.const("one", 1.0), z), n), g.op("Mul", z, h))
    hidden_out = g.op("Reshape", h_new, g.const("shape.hidden3d", [1, -1, n_h], np.int64),
                      name=HIDDEN_OUT)
    return h_new, hidden_out


def gru_graph(g: GraphBuilder, desc: LearnedExport, validity: bool, sequence: bool,
              with_sigma: bool) -> list[str]:
    """Write the hybrid GRU of ``desc`` into ``g`` (cell, or ``sequence``; with the ``valid``
    output if ``validity``, the ``sigma_rad`` output of ``desc.sigma`` if ``with_sigma``);
    returns its output names. The target de-standardisation is folded into the output
    layer."""
    net = desc.network
    if not isinstance(net, GRUNet):
        raise ConfigError(f"{desc.observer}: a GRU export needs a GRU description, got "
                          f"{type(net).__name__}")
    head = net.head.layers
    if head[-1].tanh:
        raise ConfigError(f"{desc.observer}: the output layer must be linear (the target "
                          "de-standardisation is folded into it)")
    v = speed(g, desc)
    xs = standardise(g, g.op("Concat", MEASUREMENTS, kinematic_rate(g, desc, v)[0], axis=1), desc)
    # nan_to_num(nan=0, posinf=0, neginf=0), as the observer does before the network:
    # x − x is 0 for finite x and NaN for ±inf and NaN
    finite = g.op("Equal", g.op("Sub", xs, xs), g.const("zero", 0.0))
    a, _ = gru_cell(g, g.op("Where", finite, xs, "zero"), net, sequence)
    for i, layer in enumerate(head):
        last = i == len(head) - 1
        w, b = output_layer(layer, desc) if last else (layer.weight, layer.bias)
        a = g.dense(a, w, b, "output" if last else f"head.{i}", tanh=layer.tanh,
                    out=BETA if last else None)
    outputs = [BETA, HIDDEN_OUT]
    if validity:
        env = envelope(desc)
        ok = inside(g, g.op("Concat", xs, v, axis=1), np.append(env.lo, env.min_speed_mps),
                    np.append(env.hi, np.inf))
        # a NaN/inf hidden_in would reach β̂ without touching the inputs: test β̂ itself
        fin = g.op("Less", g.op("Abs", BETA), g.const("inf", np.inf))
        outputs.append(g.op("And", ok, fin, name=VALID))
    if with_sigma:
        outputs.append(sigma(g, desc))
    return outputs

"""The hybrid MLP as an ONNX graph fed with raw SI measurements (paper Section V-B, Fig. 5)::

    inputs   measurements (N, C)  raw SI, columns in the observer's channel order
    graph    β_kin = atan(l_r tan δ / (l_f + l_r))                          (paper eq. 1)
             x_s   = ([measurements, β_kin] − mean) / std                  (training split)
             β̂_s  = chain(x_s)             (β_kin,s joins the input of layer inject_at)
             β̂    = β̂_s · std_β + mean_β                      (target de-standardisation)
             σ     = the calibrated σ of β̂ of |a_y| and the speed          (:func:`.graph.sigma`)
    outputs  beta_rad (N, 1) rad;  valid (N, 1) bool;  sigma_rad (N, 1) rad

The network is the :class:`~sideslip.observers.learned.spec.DenseChain` of the observer's
export description, the one the compiled inference kernels run.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..observers.learned.spec import DenseChain, LearnedExport
from .graph import GraphBuilder, beta_kin_row, envelope, output_layer, sigma
from .metadata import BETA, MEASUREMENTS, VALID

FloatArray = NDArray[np.float64]

#: Scale of the envelope slacks inside the MLP's first tanh layer: tanh(2⁴⁰·s) is ±1 for
#: |s| > 1e-11, far below the float32 rounding of the slack itself (see :func:`mlp_graph`).
SIGN_SCALE = 2.0**40


def envelope_slack(desc: LearnedExport) -> tuple[FloatArray, FloatArray]:
    """(A, c) with ``x A + c ≥ 0`` in every column ⇔ the :func:`~.graph.envelope` rule for a
    raw measurement row x:

    * every standardised input within its bounds [lo, hi]: in raw units
      μ + σ·lo ≤ x_j ≤ μ + σ·hi (σ > 0), columns x_j − lo_j and hi_j − x_j;
    * β_kin,s within its bounds: β_kin = atan(k tan δ) is increasing in δ on (−π/2, π/2), so
      its bounds are bounds on δ, atan(tan(β_bound)/k), intersected with δ's own;
    * in-car speed ≥ v_min: x·w − v_min with w the speed weights of the description;
    * a finite β̂: it is finite wherever every input is, and a non-finite input makes every
      column NaN (each is a dot product over the whole row, 0·NaN = 0·inf = NaN), so the
      test fails.

    The rewritten bounds equal the observer's up to rounding at the boundary itself.
    """
    env, st = envelope(desc), desc.inputs
    lo = st.mean + st.std * env.lo
    hi = st.mean + st.std * env.hi
    n_c = len(desc.channels)
    k = desc.lr_m / (desc.lf_m + desc.lr_m)
    i_d = desc.channels.index("steer_angle_rad")
    half_pi = 0.5 * math.pi
    d_lo = math.atan(math.tan(lo[n_c]) / k) if lo[n_c] > -half_pi else -half_pi
    d_hi = math.atan(math.tan(hi[n_c]) / k) if hi[n_c] < half_pi else half_pi
    lo_x, hi_x = lo[:n_c].copy(), hi[:n_c].copy()
    lo_x[i_d] = max(lo_x[i_d], d_lo)
    hi_x[i_d] = min(hi_x[i_d], d_hi)
    eye = np.eye(n_c)
    a_mat = np.hstack([eye, -eye, np.asarray(desc.speed_weights, dtype=np.float64)[:, None]])
    c = np.concatenate([-lo_x, hi_x, [-env.min_speed_mps]])
    return a_mat, c


def mlp_graph(g: GraphBuilder, desc: LearnedExport, validity: bool,
              with_sigma: bool) -> list[str]:
    """Write the hybrid MLP of ``desc`` into ``g`` (with the ``valid`` output if
    ``validity``, the ``sigma_rad`` output of ``desc.sigma`` if ``with_sigma``); returns its
    output names.

    The graph has as few nodes as keep the function (in a single-sample run onnxruntime's
    cost grows with the node count):

    * the input standardisation is folded into the first layer:
      (x − μ)/σ · W + b = x (W/σ) + (b − (μ/σ) W);
    * the layer whose input includes β_kin (``inject_at``) is split instead of fed a
      concatenation: h W_h + β_kin,s w_k + b, with β_kin,s = (β_kin − μ_k)/σ_k, is one Gemm
      on h whose bias input is the Gemm β_kin (w_k/σ_k) + (b − μ_k w_k/σ_k);
    * β_kin = atan(k · tan(x) e_δ) (float32, :func:`~.graph.beta_kin_row`);
    * validity rides on the first (tanh) layer: its Gemm also computes the slack columns of
      :func:`envelope_slack`, scaled by :data:`SIGN_SCALE`, so that its tanh turns each into
      a sign, +1 inside and −1 outside (NaN for a non-finite input); the next layer reads
      those columns with zero weights (0·(±1) is exactly 0), and ``valid`` is one Gemm
      summing the signs and one comparison, sum ≥ n − ½ (two nodes where a separate Gemm, a
      ReduceMin and a comparison cost three);
    * the target de-standardisation is folded into the output layer.

    onnxruntime fuses each Gemm with its tanh.
    """
    chain = desc.network
    if not isinstance(chain, DenseChain):
        raise ConfigError(f"{desc.observer}: an MLP export needs a dense chain, got "
                          f"{type(chain).__name__}")
    layers = chain.layers
    if layers[-1].tanh:
        raise ConfigError(f"{desc.observer}: the output layer must be linear (the target "
                          "de-standardisation is folded into it)")
    if validity and (len(layers) < 2 or not layers[0].tanh):
        raise ConfigError(f"{desc.observer}: the validity output needs a first tanh layer "
                          "before the output layer")
    st = desc.inputs
    n_c = len(desc.channels)
    bk = beta_kin_row(g, desc)
    a_mat, c_slack = envelope_slack(desc) if validity else (None, None)
    a = h1 = MEASUREMENTS
    n_net = 0  # width of the first layer's network part (the sign columns follow it)
    for i, layer in enumerate(layers):
        last = i == len(layers) - 1
        name = "output" if last else f"dense.{i}"
        w, b = output_layer(layer, desc) if last else (layer.weight, layer.bias)
        if i == chain.inject_at:
            # β_kin's row: standardisation folded in, fed as the bias input
            w_k = w[-1:] / st.std[n_c]
            b = b - st.mean[n_c] * w_k[0]
            w = w[:-1]
        if i == 0:
            w, b = w / st.std[:n_c, None], b - (st.mean[:n_c] / st.std[:n_c]) @ w
            n_net = w.shape[1]
            if a_mat is not None and c_slack is not None:
                w = np.hstack([w, SIGN_SCALE * a_mat])
                b = np.concatenate([b, SIGN_SCALE * c_slack])
                if i == chain.inject_at:
                    w_k = np.hstack([w_k, np.zeros((1, a_mat.shape[1]))])
        elif i == 1 and a_mat is not None:
            w = np.vstack([w, np.zeros((a_mat.shape[1], w.shape[1]))])
        out = BETA if last else None
        if i == chain.inject_at:
            c = g.op("Gemm", bk, g.const(f"{name}.weight.beta_kin", w_k),
                     g.const(f"{name}.bias", b))
            y = g.op("Gemm", a, g.const(f"{name}.weight", w), c, name=out if not layer.tanh
                     else None)
            a = g.op("Tanh", y, name=out) if layer.tanh else y
        else:
            a = g.dense(a, w, b, name, tanh=layer.tanh, out=out)
        if i == 0:
            h1 = a
    outputs = [BETA]
    if a_mat is not None:
        n_sign = a_mat.shape[1]
        pick = np.zeros((n_net + n_sign, 1))
        pick[n_net:] = 1.0
        total = g.op("Gemm", h1, g.const("envelope.sign_sum", pick), name="envelope_signs")
        g.op("GreaterOrEqual", total, g.const("envelope.all_inside", n_sign - 0.5), name=VALID)
        outputs.append(VALID)
    if with_sigma:
        outputs.append(sigma(g, desc))
    return outputs

"""ONNX export of the learned observers: :func:`export_onnx`.

The file is a self-contained graph that a consumer (an ECU, a C++ node) feeds with **SI
measurements** carrying the vehicle file's calibration (the steering angle minus the vehicle's
``steer_offset_rad``, which the reader applies: :func:`sideslip.io.read` given the vehicle
file; metadata key ``calibration``): everything else between the sensors and β̂ is inside
the graph (β_kin or β̇_kin, both standardisations, the network, the validity flags, the calibrated σ of β̂). The
exporter reads only the observer's public :meth:`export_description`
(:class:`~sideslip.observers.learned.spec.LearnedExport`); the graphs are written by
:mod:`.mlp_graph`, :mod:`.gru_graph` and :mod:`.tcn_graph` (with :mod:`.ekf_graph`), the
metadata by :mod:`.metadata`, and :mod:`.runtime` runs the files.

The hybrid TCN is a streaming step (graph ``"tcn-step"``): besides the measurements it reads
the sample's time ``t_s`` (its filter integrates over the time step) and the input monitor's
fault bits ``faults`` (int32; where one of the filter's gated bits is set, the filter ignores
its measurements, as the observer does with the bits :class:`~sideslip.observers.Monitored`
hands it; 0 where nobody monitors the inputs), and carries the filter's state and one input
history per conv layer between steps as explicit state tensors (zeros at the start of a
drive; names and shapes in the metadata key ``states``). Its σ is the calibrated σ with the
network's own σ as the fifth feature.

``sigma_rad`` is the observer's ``Estimate.sigma_rad``: its σ model of |a_y| and the in-car
speed (:func:`.graph.sigma`), calibrated by ``fit`` on held-out residuals of the training data
(its validation recordings, and out-of-fold residuals of its training pieces where those are
short; :mod:`sideslip.observers.uncertainty`); an observer whose fit found too few residuals
with a reference has no σ model, and its file no ``sigma_rad``.

``valid`` is the observer's validity without the GRU's warm-up (:func:`.graph.envelope`):
every standardised input inside the training envelope ± ``envelope_margin_sigma``, driving
forward at ≥ ``min_speed_mps`` (in-car speed), finite inputs (a NaN or ±inf in any column
makes its row invalid); the TCN's also its filter in the dynamic mode. The GRU observer
additionally marks its first ``warmup_steps`` steps after a reset invalid, the TCN its first
R − 1 (its receptive field); a graph cannot count steps, so the runtime does (the number is
in the metadata).

Precision (``dtype``). The network was trained in float32; the observers infer in float64.
``dtype="float32"`` (default) runs the whole graph in float32; its deviation from the
observer is of order 1e-8 rad (the tests require < 1e-6 rad; σ: a relative 1e-5).
``dtype="float64"`` reproduces the observer to about 1e-16 rad. onnxruntime has no float64
``Atan``/``Tan`` kernel, so there β_kin takes one Newton step from a float32 ``Atan``
(:func:`.graph.beta_kin`), and the float64 GRU cell is written out in elementary operators
(onnxruntime's ``GRU`` is float32 only). The TCN's file is float64 by default: in float32
its β̂ stays within 1e-6 rad of the observer, but its σ, whose exponent adds the network's
own log-σ to terms of several units, only to a relative error of order 1e-5, and the
filter's time step is the difference of two float32 times.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from .. import __version__
from ..errors import ConfigError, NotFittedError
from ..observers import observer_names
from .graph import GraphBuilder
from .gru_graph import gru_graph
from .metadata import (
    BETA,
    CALIBRATION_HOME,
    FAULTS,
    HIDDEN_IN,
    HIDDEN_OUT,
    MEASUREMENTS,
    META_PREFIX,
    SIGMA,
    T_S,
    VALID,
    build_metadata,
    encode_metadata,
    hidden_size,
)
from .mlp_graph import mlp_graph
from .tcn_graph import tcn_graph, tcn_states

_DTYPES = ("float64", "float32")


def exportable_observers() -> tuple[str, ...]:
    """Names of the observers :func:`export_onnx` can write (the registry's exportable ones)."""
    return tuple(observer_names(exportable=True))


def export_onnx(observer: Any, path: str | Path, *, opset: int = 17,
                dtype: str | None = None, validity: bool = True, sequence: bool = False,
                sigma: bool | Literal["auto"] = "auto") -> Path:
    """Write ``observer`` (a fitted exportable observer: the hybrid MLP, either ``kin_stage``,
    the hybrid GRU, or the hybrid TCN) as an ONNX model to ``path``.

    Parameters
    ----------
    observer:
        A fitted observer whose name the registry marks exportable.
    path:
        Output file (``.onnx``); parent folders are created.
    opset:
        ONNX opset of the default domain, 17–21.
    dtype:
        ``"float32"`` (the precision the network was trained in; deviation from the
        observer's float64 inference of order 1e-8 rad; the default of the MLP and GRU) or
        ``"float64"`` (matches the observer to about 1e-16 rad; the default of the TCN, whose
        recursive filter in float32 drifts further, see the module docstring).
    validity:
        Also output ``valid`` (the observer's validity flags, see the module docstring).
        ``False`` gives a smaller graph with β̂ (and the hidden state) only.
    sequence:
        GRU, float32 only: instead of the single-step cell, a graph whose T input rows are T
        consecutive steps of one stream (``hidden_in``/``hidden_out`` (1, 1, H): the state
        before the first and after the last row), for whole-log batch runs in one call.
    sigma:
        Also output ``sigma_rad``, the observer's calibrated σ of β̂ (rad, see the module
        docstring). ``"auto"`` (default): where the observer has a σ model; ``True``: it
        must have one; ``False``: no σ (the graph interface of file format 2).

    Returns
    -------
    Path
        The path written. The graph's interface is described in the file's metadata
        (:func:`~.metadata.read_metadata`).

    Raises
    ------
    ConfigError
        For an observer without a network, a bad ``opset``/``dtype``/``sigma``, or
        ``sigma=True`` for an observer without a σ model.
    NotFittedError
        For an unfitted observer.
    """
    name = getattr(observer, "name", type(observer).__name__)
    exportable = exportable_observers()
    if name not in exportable:
        raise ConfigError(f"cannot export observer {name!r} to ONNX: only the learned "
                          f"observers ({', '.join(exportable)}) have a network graph; the "
                          "kinematic and EKF observers are closed-form / recursive NumPy code "
                          "to run as is")
    if not observer.is_fitted:
        raise NotFittedError(f"cannot export {name!r}: it is not fitted; train it (fit) or "
                             "load a trained artifact (load_observer) first")
    desc = observer.export_description()
    if dtype is None:
        dtype = "float64" if desc.kind == "tcn" else "float32"
    if dtype not in _DTYPES:
        raise ConfigError(f"dtype must be one of {_DTYPES}, got {dtype!r}")
    if not 17 <= int(opset) <= 21:
        raise ConfigError(f"opset must be between 17 and 21, got {opset}")
    if sigma not in (True, False, "auto"):
        raise ConfigError(f"sigma must be True, False or 'auto', got {sigma!r}")
    if sequence and (desc.kind != "gru" or dtype != "float32"):
        raise ConfigError(f"sequence=True exists for the hybrid GRU in float32 only (the ONNX "
                          f"GRU operator); got {name} in {dtype}")
    if sigma is True and desc.sigma is None:
        raise ConfigError(f"cannot export the σ of {name!r}: it has no calibrated σ model (fit "
                          "it on recordings with a beta_ref_rad reference, with a validation "
                          "part as the training protocol does), or export with sigma=False")
    with_sigma = desc.sigma is not None if sigma == "auto" else bool(sigma)
    try:
        import onnx
        from onnx import TensorProto, helper
    except ImportError as e:  # pragma: no cover - optional dependency
        raise ConfigError(f"ONNX export needs the 'export' extra (pip install "
                          f"'sideslip[export]'): {e}") from None
    g = GraphBuilder(dtype, int(opset))
    states = tcn_states(desc) if desc.kind == "tcn" else []
    if desc.kind == "mlp":
        graph, out_names = "mlp", mlp_graph(g, desc, validity, with_sigma)
    elif desc.kind == "tcn":
        graph, out_names = "tcn-step", tcn_graph(g, desc, validity, with_sigma)
    else:
        graph = "gru-sequence" if sequence else "gru-cell"
        out_names = gru_graph(g, desc, validity, sequence, with_sigma)
    rows, streams = ("T", 1) if sequence else ("N", "N")
    n_h = hidden_size(desc)
    offset = float(desc.vehicle.get("steer_offset_rad", 0.0))
    calib = (f" (steer_angle_rad minus the vehicle's steer_offset_rad = {offset!r} rad)"
             if offset and "steer_angle_rad" in desc.channels else "")
    inputs = [helper.make_tensor_value_info(
        MEASUREMENTS, g.elem, [rows, len(desc.channels)],
        doc_string=f"columns {', '.join(desc.channels)}, SI{calib}; "
                   + (CALIBRATION_HOME if calib else "no calibration to apply"))]
    if graph.startswith("gru"):
        inputs.append(helper.make_tensor_value_info(HIDDEN_IN, g.elem, [1, streams, n_h]))
    if states:
        inputs += [helper.make_tensor_value_info(T_S, g.elem, [rows, 1]),
                   helper.make_tensor_value_info(FAULTS, TensorProto.INT32, [rows, 1])]
        inputs += [helper.make_tensor_value_info(st.input, g.elem, [rows, *st.shape])
                   for st in states]
    shapes: dict[str, tuple[int, list[Any]]] = {
        BETA: (g.elem, [rows, 1]), VALID: (TensorProto.BOOL, [rows, 1]),
        HIDDEN_OUT: (g.elem, [1, streams, n_h]), SIGMA: (g.elem, [rows, 1]),
        **{st.output: (g.elem, [rows, *st.shape]) for st in states}}
    outputs = [helper.make_tensor_value_info(n, *shapes[n]) for n in out_names]
    meta = build_metadata(desc, graph, dtype, validity, int(observer.monitor_bits),
                          with_sigma, states)
    doc = (f"sideslip {name} observer for vehicle {desc.vehicle['name']}: SI "
           f"measurements{calib} ({', '.join(desc.channels)}) -> beta_rad (rad)"
           f"{' and its sigma_rad (rad)' if with_sigma else ''}. See "
           f"metadata keys {META_PREFIX}*.")
    onnx_graph = helper.make_graph(g.nodes, f"sideslip_{name.replace('-', '_')}", inputs,
                                   outputs, g.inits, doc_string=doc)
    model = helper.make_model(onnx_graph, opset_imports=[helper.make_opsetid("", int(opset))],
                              producer_name="sideslip", producer_version=__version__,
                              doc_string=doc)
    # the lowest IR version of the opset: readable by older runtimes
    model.ir_version = 8 if opset <= 18 else 9 if opset <= 20 else 10
    helper.set_model_props(model, encode_metadata(meta))
    onnx.checker.check_model(model, full_check=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))
    return path

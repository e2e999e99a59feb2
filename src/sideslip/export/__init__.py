"""Export of trained observers for deployment: ONNX graphs fed with raw SI measurements.

:func:`export_onnx` (:mod:`.onnx`) writes the hybrid MLP (with input standardisation, β_kin
and the target de-standardisation inside the graph), the hybrid GRU (as a single-step cell
with its hidden state as explicit input/output, or a sequence graph) or the hybrid TCN (a
streaming step: its EKF-DBM and the network's input histories as explicit states, the input
monitor's bits an input), each with its validity flags and its calibrated σ of β̂
(``sigma_rad``); the graphs are built by :mod:`.graph`, :mod:`.mlp_graph`,
:mod:`.gru_graph`, :mod:`.tcn_graph` and :mod:`.ekf_graph`, the metadata format lives in
:mod:`.metadata`. :class:`OnnxStepper` (:mod:`.runtime`) runs such a file with onnxruntime,
in the runner of its graph kind (:func:`~.runners.open_graph`, :mod:`.runners`).
Needs the ``export`` extra (onnx, onnxruntime). The names are imported on first use (PEP 562):
the runtime must not pull in the exporter's dependencies (torch, numba).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_EXPORTS = {
    "export_onnx": "sideslip.export.onnx",
    "exportable_observers": "sideslip.export.onnx",
    "OnnxGraph": "sideslip.export.runners",
    "open_graph": "sideslip.export.runners",
    "OnnxStepper": "sideslip.export.runtime",
    "FORMAT_VERSION": "sideslip.export.metadata",
    "read_metadata": "sideslip.export.metadata",
}

__all__ = ["FORMAT_VERSION", "OnnxGraph", "OnnxStepper", "export_onnx", "exportable_observers",
           "open_graph", "read_metadata"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


if TYPE_CHECKING:
    from .metadata import FORMAT_VERSION, read_metadata
    from .onnx import export_onnx, exportable_observers
    from .runners import OnnxGraph, open_graph
    from .runtime import OnnxStepper

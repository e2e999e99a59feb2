"""Export of trained observers for deployment: ONNX graphs fed with raw SI measurements.

:func:`export_onnx` writes the hybrid MLP (with input standardisation, β_kin and the target
de-standardisation inside the graph) or the hybrid GRU (as a single-step cell with its hidden
state as explicit input/output); :class:`OnnxStepper` runs such a file with onnxruntime.
Needs the ``export`` extra (onnx, onnxruntime), imported only when used.
"""

from .onnx import OnnxStepper, export_onnx, read_metadata

__all__ = ["OnnxStepper", "export_onnx", "read_metadata"]

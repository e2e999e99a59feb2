"""Low-level compiled numerics shared by training and inference (numba; no package imports).

* :mod:`.activations` — :func:`~.activations.tanh`, the one tanh of every compiled kernel
  (float32 and float64 forms chosen by the argument's type).
* :mod:`.dense` — :class:`~.dense.PackedChain` (the parameters of a chain of dense layers in
  one flat vector) and :func:`~.dense.dense_chain_forward`, its one compiled forward pass.
* :mod:`.gru` — :func:`~.gru.gru_scan`, the GRU recurrence over precomputed input gates.

The kernels are compiled on first use and cached on disk (``cache=True``). numba checks a
cached kernel against its own source file only, not against the kernels it calls from other
modules: after editing one of these modules, delete the ``*.nbi``/``*.nbc`` files under the
package's ``__pycache__`` folders so that the kernels that call it are compiled again.
"""

from .activations import tanh
from .dense import PackedChain, dense_chain_forward, dense_chain_rows
from .gru import gru_scan

__all__ = ["PackedChain", "dense_chain_forward", "dense_chain_rows", "gru_scan", "tanh"]

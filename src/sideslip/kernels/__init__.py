"""Low-level compiled numerics shared by training, inference and evaluation (numba; no package
imports).

* :mod:`.activations` — :func:`~.activations.tanh`, the one tanh of every compiled kernel
  (float32 and float64 forms chosen by the argument's type).
* :mod:`.dense` — :class:`~.dense.PackedChain` (the parameters of a chain of dense layers in
  one flat vector) and :func:`~.dense.dense_chain_forward`, its one compiled forward pass.
* :mod:`.dense` also has :func:`~.dense.product`, the one matrix product of every compiled
  network: BLAS for float32 training, a fixed-order loop for float64 inference (the same bits
  on any thread count and CPU).
* :mod:`.exact` — :class:`~.exact.ExactSum`: exactly rounded sums that do not depend on how
  the values were chunked, ordered or aligned (the pooled scores of the evaluation).
* :mod:`.gru` — :func:`~.gru.gru_scan`, the GRU recurrence over precomputed input gates.
* :mod:`.cache` — :func:`~.cache.refresh_kernel_cache`: numba checks a cached kernel against
  its own source file only, not against the kernels it calls from other modules; this drops
  the package's kernel caches when any compiled source changed (called once per process by
  the observers' and the simulator's entry points, and by the test session).

The kernels are compiled on first use and cached on disk (``cache=True``).
"""

from .activations import tanh
from .dense import PackedChain, accumulate_product, dense_chain_forward, dense_chain_rows, product
from .exact import ExactSum, exact_sum
from .gru import gru_scan

__all__ = ["ExactSum", "PackedChain", "accumulate_product", "dense_chain_forward",
           "dense_chain_rows", "exact_sum", "gru_scan", "product", "tanh"]

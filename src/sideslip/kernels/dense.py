"""The one compiled forward pass of a chain of dense layers (float32 or float64).

A chain is a sequence of dense layers ``z = a @ W + b`` (``W`` of shape (n_in, n_out)), each
followed by :func:`~.activations.tanh` or by nothing; one extra input column (β_kin for the
hybrid MLP) can be appended to the input of one layer, ``inject`` (``-1``: none). The
parameters of all layers live in one flat vector ``theta`` (layer ``i``: its weight matrix
row-major at ``layout[i, W_OFF]``, its bias at ``layout[i, B_OFF]``), so that training can run
Adam on that vector and a compiled kernel takes the whole chain as two arrays.

:func:`dense_chain_forward` is used for every dense layer of every network: by the training
epoch (which keeps the layer inputs for its backward pass), by batch inference in blocks of
rows (:func:`dense_chain_rows`) and by the single-sample streaming kernels (a block of one
row). The products are :func:`product`, one name with two implementations chosen by numba
from the arrays' type (as :func:`~.activations.tanh`):

* **float32** (training): the BLAS (``np.dot``), for speed. Its order of summation depends on
  the BLAS's thread count and the CPU's kernels, so a training run is reproducible bit for bit
  on one machine with one BLAS configuration, not across machines (a documented dependence).
* **float64** (inference): a fixed-order loop, z[r, j] = (((a[r,0]·W[0,j]) + a[r,1]·W[1,j]) + …),
  each term rounded as IEEE 754 says (no fused multiply-add, no reassociation). The same rows
  give the same bits in any block, on any thread count, process or x86-64 CPU, and in a
  streaming step of one row: β̂ pooled over workers is β̂ computed in one process.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numba import types
from numba.extending import overload
from numpy.typing import DTypeLike, NDArray

from .activations import tanh

#: Columns of a chain's ``layout`` rows.
N_IN, N_OUT, W_OFF, B_OFF, ACT = 0, 1, 2, 3, 4

#: Rows per block of :func:`dense_chain_rows`: the activations of a block stay in the cache.
BLOCK_ROWS = 1024


@dataclass(frozen=True, eq=False)
class PackedChain:
    """The parameters of a dense chain in one flat vector (see the module docstring).

    ``theta`` (float32 or float64) holds layer by layer the weight matrix (n_in, n_out),
    row-major, then the bias (n_out,); ``layout`` (L, 5) int64 rows are
    [n_in, n_out, weight offset, bias offset, tanh (1) or linear (0)].
    """

    theta: NDArray[Any]
    layout: NDArray[np.int64]
    inject: int = -1

    @classmethod
    def of(cls, layers: Sequence[tuple[NDArray[Any], NDArray[Any], bool]], inject: int = -1,
           dtype: DTypeLike = np.float64) -> PackedChain:
        """Pack ``[(weight (n_in, n_out), bias (n_out,), tanh), ...]`` as ``dtype``."""
        layout = np.zeros((len(layers), 5), dtype=np.int64)
        off = 0
        for i, (w, _, act) in enumerate(layers):
            n_in, n_out = np.shape(w)
            layout[i] = (n_in, n_out, off, off + n_in * n_out, 1 if act else 0)
            off += n_in * n_out + n_out
        theta = np.zeros(off, dtype=dtype)
        chain = cls(theta, layout, int(inject))
        for (w, b), (w_new, b_new, _) in zip(chain.weights(), layers, strict=True):
            w[...] = w_new
            b[...] = b_new
        return chain

    @property
    def n_layers(self) -> int:
        return int(self.layout.shape[0])

    @property
    def n_outputs(self) -> int:
        return int(self.layout[-1, N_OUT])

    @property
    def width(self) -> int:
        """The widest layer input or output (scratch size of a one-row forward pass)."""
        return int(self.layout[:, :2].max())

    def weights(self) -> list[tuple[NDArray[Any], NDArray[Any]]]:
        """``[(W, b), ...]``: views into :attr:`theta` (writing them writes the chain)."""
        out = []
        for n_in, n_out, w_off, b_off, _ in self.layout:
            out.append((self.theta[w_off:w_off + n_in * n_out].reshape(n_in, n_out),
                        self.theta[b_off:b_off + n_out]))
        return out

    def forward(self, x: NDArray[Any], extra: NDArray[Any] | None = None) -> NDArray[Any]:
        """The chain on the rows of ``x`` (n, n_in) with ``extra`` (n,) joining at
        :attr:`inject`; (n, n_out) in the dtype of :attr:`theta`."""
        x = np.ascontiguousarray(x, dtype=self.theta.dtype)
        e = (np.zeros(x.shape[0], dtype=self.theta.dtype) if extra is None else
             np.ascontiguousarray(np.reshape(extra, -1), dtype=self.theta.dtype))
        out = np.empty((x.shape[0], self.n_outputs), dtype=self.theta.dtype)
        dense_chain_rows(self.theta, self.layout, self.inject, x, e, out)
        return out


@numba.njit(cache=True, error_model="numpy")
def dense_chain_forward(theta, layout, inject, x, extra):  # noqa: ANN001, ANN201
    """The chain on the rows of ``x`` (nb, n_in); ``extra`` (nb,) joins layer ``inject``.

    Returns (output (nb, n_out), the input of every layer, for a backward pass): each layer
    computes ``z = a @ W`` (:func:`product`), adds the bias, and applies :func:`~.activations.tanh` if
    its layout row says so.
    """
    nb = x.shape[0]
    a = np.ascontiguousarray(x)
    inputs = []
    for i in range(layout.shape[0]):
        ni, no, wo, bo = layout[i, N_IN], layout[i, N_OUT], layout[i, W_OFF], layout[i, B_OFF]
        w = theta[wo:wo + ni * no].reshape((ni, no))
        b = theta[bo:bo + no]
        if i == inject:
            cat = np.empty((nb, ni), dtype=theta.dtype)
            cat[:, :ni - 1] = a
            cat[:, ni - 1] = extra
            a = cat
        inputs.append(a)
        z = product(a, w)
        add_bias_activate(z, b, layout[i, ACT])
        a = z
    return a, inputs


def product(a: NDArray[Any], w: NDArray[Any]) -> NDArray[Any]:
    """``a @ w`` for 2-D (or ``a`` 1-D) float arrays (module docstring: the BLAS for float32,
    a fixed-order loop for float64). Callable from compiled kernels and from Python."""
    return _product_compiled(a, w)  # type: ignore[no-any-return]


@numba.njit(cache=True, error_model="numpy")
def accumulate_product(a, w, out):  # noqa: ANN001, ANN201 - numba kernel
    """``out += a @ w`` (a (nb, ni), w (ni, no), out (nb, no)) in a fixed order: every
    out[r, j] gets its terms a[r, k]·w[k, j] added for k = 0, 1, … in turn. The innermost
    loop runs over independent sums, so it vectorises without reordering any of them: over
    the outputs j of a row, or, for a narrow layer (fewer than 8 outputs, e.g. the output
    layer), over the rows of a block of 64 (the same bits either way)."""
    nb, ni = a.shape
    no = w.shape[1]
    if no >= 8:
        for r in range(nb):
            for k in range(ni):
                ark = a[r, k]
                for j in range(no):
                    out[r, j] += ark * w[k, j]
        return
    for r0 in range(0, nb, 64):
        r1 = min(nb, r0 + 64)
        for k in range(ni):
            for j in range(no):
                wkj = w[k, j]
                for r in range(r0, r1):
                    out[r, j] += a[r, k] * wkj


def _product_f32(a, w):  # noqa: ANN001, ANN202 - compiled by numba through the overload
    return np.dot(a, w)


def _product_f64_2d(a, w):  # noqa: ANN001, ANN202 - compiled by numba through the overload
    out = np.zeros((a.shape[0], w.shape[1]), dtype=np.float64)
    accumulate_product(a, w, out)
    return out


def _product_f64_1d(a, w):  # noqa: ANN001, ANN202 - compiled by numba through the overload
    out = np.zeros((1, w.shape[1]), dtype=np.float64)
    accumulate_product(a.reshape((1, a.shape[0])), w, out)
    return out[0]


@overload(product, jit_options={"error_model": "numpy"})
def _product_overload(a, w):  # noqa: ANN001, ANN202 - numba typing hook
    if not (isinstance(a, types.Array) and isinstance(w, types.Array)):
        return None
    if a.dtype == types.float32:
        return _product_f32
    return _product_f64_1d if a.ndim == 1 else _product_f64_2d


@numba.njit(cache=True, error_model="numpy")
def _product_compiled(a, w):  # noqa: ANN001, ANN202 - numba kernel
    return product(a, w)


@numba.njit(cache=True, error_model="numpy")
def add_bias_activate(z, b, act):  # noqa: ANN001, ANN201 - numba kernel
    """The element-wise half of a dense layer, in place on ``z = a @ W`` (nb, n_out):
    ``z + b``, then :func:`~.activations.tanh` where ``act`` is nonzero."""
    nb, no = z.shape
    if act:
        for r in range(nb):
            for c in range(no):
                z[r, c] = tanh(z[r, c] + b[c])
    else:
        for r in range(nb):
            for c in range(no):
                z[r, c] += b[c]


@numba.njit(cache=True, error_model="numpy")
def dense_chain_rows(theta, layout, inject, x, extra, out):  # noqa: ANN001, ANN201
    """:func:`dense_chain_forward` over all rows of ``x`` in blocks of :data:`BLOCK_ROWS`,
    into ``out`` (n, n_out); rows are independent, so blocks give what one pass would."""
    n = x.shape[0]
    for r0 in range(0, n, BLOCK_ROWS):
        r1 = min(n, r0 + BLOCK_ROWS)
        y, _ = dense_chain_forward(theta, layout, inject, x[r0:r1], extra[r0:r1])
        out[r0:r1] = y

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
row). The products go through the BLAS (``np.dot``) for any number of rows; the BLAS may sum
in a different order for a block than for a single row, so the two can differ in the last bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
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
    computes ``z = a @ W`` (BLAS), adds the bias, and applies :func:`~.activations.tanh` if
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
        z = np.dot(a, w)
        add_bias_activate(z, b, layout[i, ACT])
        a = z
    return a, inputs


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

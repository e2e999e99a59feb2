"""The generated model code (:mod:`sideslip.observers.filters.dbm_generated`) on ONNX tensors.

Two forms. A generated scalar function run on :class:`Column` entries in ``x`` and ``u``
(plain floats in ``p``) writes each ``+ − · /`` and ``cos``/``sin`` as a graph node, in the
generated order, the arithmetic on parameters alone done once here in float64: the graph
computes those expressions operation for operation (:func:`on_graph`; the exporter uses it
for the input's atoms of the coefficients). The polynomial form the generator also writes
(rows Σ_k C[i, k]·x^m_k, each coefficient Σ_j w_j(p)·φ_j(u)) becomes a few larger nodes:
:func:`coefficient_matrix` and :func:`polynomial_rows`, the EKF's graph per sub-step
(:mod:`.ekf_graph`).
"""

from __future__ import annotations

import math
import types
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError
from .graph import GraphBuilder

#: Per graph: the node already written for (operator, inputs), so that a subexpression the
#: generated code repeats (the input's terms in every sub-step) is one node.
_NODES: weakref.WeakKeyDictionary[GraphBuilder, dict[tuple[str, ...], str]] = \
    weakref.WeakKeyDictionary()


def node(g: GraphBuilder, op: str, *inputs: str) -> str:
    """``g.op(op, *inputs)``, written once per graph for the same operator and inputs."""
    cache = _NODES.setdefault(g, {})
    key = (op, *inputs)
    if key not in cache:
        cache[key] = g.op(op, *inputs)
    return cache[key]


class Column:
    """A (N, 1) tensor of the graph in the generated code's arithmetic."""

    __slots__ = ("g", "name")

    def __init__(self, g: GraphBuilder, name: str) -> None:
        self.g = g
        self.name = name

    def _name(self, other: Any) -> str:
        if isinstance(other, Column):
            return other.name
        v = float(other)
        return self.g.shared(f"model.k.{v!r}", v)

    def _op(self, op: str, other: Any, reflected: bool = False) -> Column:
        a, b = self.name, self._name(other)
        return Column(self.g, node(self.g, op, *((b, a) if reflected else (a, b))))

    def __add__(self, o: Any) -> Column:
        return self._op("Add", o)

    def __radd__(self, o: Any) -> Column:
        return self._op("Add", o, True)

    def __sub__(self, o: Any) -> Column:
        return self._op("Sub", o)

    def __rsub__(self, o: Any) -> Column:
        return self._op("Sub", o, True)

    def __mul__(self, o: Any) -> Column:
        return self._op("Mul", o)

    def __rmul__(self, o: Any) -> Column:
        return self._op("Mul", o, True)

    def __truediv__(self, o: Any) -> Column:
        return self._op("Div", o)

    def __rtruediv__(self, o: Any) -> Column:
        return self._op("Div", o, True)

    def __neg__(self) -> Column:
        return Column(self.g, node(self.g, "Neg", self.name))


def _unary(op: str, scalar: Callable[[float], float]) -> Callable[[Any], Any]:
    def f(a: Any) -> Any:
        if isinstance(a, Column):
            return Column(a.g, node(a.g, op, a.name))
        return scalar(a)
    return f


def _no_atan(a: Any) -> Any:
    if isinstance(a, Column):
        raise ConfigError("the ONNX export has no float64 atan (onnxruntime lacks the kernel): "
                          "the Pacejka tire cannot be exported; fit the filter with "
                          "tire='linear'")
    return math.atan(a)


_NAMESPACE = {"cos": _unary("Cos", math.cos), "sin": _unary("Sin", math.sin), "atan": _no_atan}


def on_graph(fn: Callable[..., tuple[Any, ...]]) -> Callable[..., tuple[Any, ...]]:
    """The generated function ``fn`` with the graph's ``cos``, ``sin`` and ``atan``."""
    ns = dict(fn.__globals__)
    ns.update(_NAMESPACE)
    return types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)


def columns(g: GraphBuilder, x: str, n: int) -> list[Column]:
    """The ``n`` columns of a (N, n) tensor."""
    return [Column(g, g.column(x, i)) for i in range(n)]


def stack(g: GraphBuilder, values: Sequence[Any], like: Column, name: str | None = None) -> str:
    """The (N, k) tensor of ``values`` (columns, or floats broadcast to ``like``'s rows)."""
    cols = [v.name if isinstance(v, Column) else constant_column(g, v, like) for v in values]
    return g.op("Concat", *cols, axis=1, name=name)


def constant_column(g: GraphBuilder, value: float, like: Column) -> str:
    """The (N, 1) tensor of ``value``, N the rows of ``like`` (one node per value)."""
    x = float(value)
    return node(g, "Expand", g.shared(f"model.col.{x!r}", np.full((1, 1), x)),
                node(g, "Shape", like.name))


def polynomial_rows(g: GraphBuilder, coef: str, monomials: Sequence[Sequence[int]],
                    pieces: Sequence[str], like: Column, name: str) -> str:
    """The rows of polynomials in the state and their gradients: ``coef`` (N, R, M) holds
    row i's coefficient of monomial k, ``x^monomials[k]``, x the concatenation of ``pieces``
    ((N, ·) tensors along axis 1, n entries in all); returns (N, R, 1 + n): row i's value
    Σ_k coef[i, k]·x^m_k in column 0, its derivative in x_j in column 1 + j.

    Every entry of the (M, 1 + n) table of the monomials and their derivatives is a number
    times a product of at most D entries of x (D the largest degree): it is gathered D
    times from [x, 1, 0] and multiplied, then weighted by ``coef`` in one MatMul, a few nodes
    whatever the number of terms. ``like``: a column with the rows N; ``name``: the prefix of
    the constants (the calls with one name share them: give one name per monomial set)."""
    n = len(monomials[0]) if monomials else 0
    one, zero = n, n + 1  # positions in the table [x, 1, 0]
    rows: list[list[int]] = []
    factors: list[float] = []
    for m in monomials:
        m = tuple(int(k) for k in m)
        for j in (None, *range(n)):
            if j is not None and m[j] == 0:
                rows.append([zero])
                factors.append(0.0)
                continue
            e = m if j is None else tuple(k - (i == j) for i, k in enumerate(m))
            rows.append([i for i, k in enumerate(e) for _ in range(k)])
            factors.append(1.0 if j is None else float(m[j]))
    degree = max(1, max(len(r) for r in rows))
    table = g.op("Concat", *pieces, constant_column(g, 1.0, like), constant_column(g, 0.0, like),
                 axis=1)
    product = None
    for q in range(degree):
        index = [r[q] if q < len(r) else one for r in rows]
        picked = g.op("Gather", table, g.shared(f"{name}.index{q}", index, np.int64), axis=1)
        product = picked if product is None else g.op("Mul", product, picked)
    assert product is not None
    product = g.reshape(product, [-1, len(monomials), 1 + n])
    scale = np.array(factors).reshape(len(monomials), 1 + n)
    if np.any((scale != 1.0) & (scale != 0.0)):
        product = g.op("Mul", product, g.shared(f"{name}.factor", scale))
    return g.op("MatMul", coef, product)


def coefficient_matrix(g: GraphBuilder, atoms: Sequence[Any], exponents: Sequence[Sequence[int]],
                       weights: Sequence[float], shape: tuple[int, int], like: Column,
                       name: str) -> str:
    """(N, R, M) coefficients C[i, k] = Σ_j weights[j, i·M + k]·φ_j, φ_j = Π_a
    atoms[a]^exponents[j][a] (``atoms`` columns of the input, or floats; ``weights`` j-major,
    floats of the parameters alone), ``shape`` = (R, M): the powers in one Pow, their
    products in one ReduceProd and the weighted sums in one MatMul; ``name``: the prefix of
    its constants (one per call)."""
    n_terms, n_atoms = len(exponents), len(atoms)
    phi = g.reduce("ReduceProd", g.op("Pow", g.reshape(stack(g, atoms, like), [-1, 1, n_atoms]),
                                      g.shared(f"{name}.exponents", np.array(exponents, float))),
                   axis=2)
    w = np.array(weights, dtype=float).reshape(n_terms, shape[0] * shape[1])
    return g.reshape(g.op("MatMul", g.reshape(phi, [-1, 1, n_terms]),
                          g.const(f"{name}.weights", w)), [-1, *shape])

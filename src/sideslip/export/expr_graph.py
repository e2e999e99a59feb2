"""Generated scalar model code run on ONNX tensors: each ``+ − · /`` and ``cos``/``sin`` of
a function of :mod:`sideslip.observers.filters.dbm_generated` becomes a graph node.

The generated functions are plain Python (``x``, ``u`` indexable, ``p`` with attributes); run
with :class:`Column` entries in ``x`` and ``u`` and plain floats in ``p``, the arithmetic on
parameters alone is done once here in float64 (as numba does it at run time: the same
operations in the same order), and the rest is written into the graph in the generated
order, so that the graph computes the compiled model's expressions, operation for operation.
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
    cols = []
    for v in values:
        if isinstance(v, Column):
            cols.append(v.name)
            continue
        x = float(v)
        cols.append(node(g, "Expand", g.shared(f"model.col.{x!r}", np.full((1, 1), x)),
                         node(g, "Shape", like.name)))
    return g.op("Concat", *cols, axis=1, name=name)

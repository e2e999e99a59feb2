"""The EKF-DBM's one description drives both backends: a coefficient changed in the symbolic
model (:mod:`sideslip.observers.filters.dbm_symbolic`) changes the generated code that numba
compiles and that the ONNX exporter writes alike, both checked against a finite-difference
reference of the changed description itself (SymPy, lambdified)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from numba import njit

from sideslip import get_vehicle, make_observer
from sideslip.observers.filters import dbm_generated
from sideslip.observers.filters.layout import N_U, N_X, N_Z, X_YAW_RATE
from sideslip.observers.filters.models import DYNAMIC_ROWS, N_DYN

sp = pytest.importorskip("sympy", reason="the generator needs SymPy (the 'dev' extra)")
onnx = pytest.importorskip("onnx", reason="ONNX export needs the 'export' extra")
ort = pytest.importorskip("onnxruntime", reason="ONNX export needs the 'export' extra")

from sideslip.export.expr_graph import (  # noqa: E402
    coefficient_matrix,
    columns,
    on_graph,
    polynomial_rows,
)
from sideslip.export.graph import GraphBuilder  # noqa: E402
from sideslip.observers.filters import dbm_symbolic as ds  # noqa: E402

#: The changed coefficient: the yaw equation's 1/Iz becomes 1.1/Iz.
SCALE = 1.1


def _perturbed_model(tire: str):
    f, h, inter = _ORIGINAL(tire)
    f = list(f)
    f[X_YAW_RATE] = SCALE * f[X_YAW_RATE]
    return f, h, inter


_ORIGINAL = ds.model


@pytest.fixture(scope="module")
def perturbed(tmp_path_factory):
    """The generated module of the changed description (a sibling of dbm_generated)."""
    mp = pytest.MonkeyPatch()
    mp.setattr(ds, "model", _perturbed_model)
    try:
        text = ds.source(("linear",))
    finally:
        mp.undo()
    path = tmp_path_factory.mktemp("gen") / "dbm_perturbed.py"
    path.write_text(text, encoding="utf-8")
    name = "sideslip.observers.filters._dbm_perturbed"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    yield mod
    del sys.modules[name]


def _reference(p):
    """ẋ of the changed description (SymPy → NumPy) at (x, u) with the parameters p."""
    f, _, inter = _perturbed_model("linear")
    f = [sp.sympify(e).subs({a: d for a, d in reversed(inter)}) for e in f]
    args = [*ds.x_sym, *ds.u_sym, *(ds.p_sym[n] for n in ds.PARAMS)]
    fun = sp.lambdify(args, f, "math")
    params = [getattr(p, n) for n in ds.PARAMS]
    return lambda x, u: np.array(fun(*x, *u, *params), dtype=float)


def _onnx_rows(mod, p, xs: np.ndarray, us: np.ndarray, measurement: bool = False
               ) -> np.ndarray:
    """The rates (or the measurement) of the generated module ``mod`` and their Jacobian as
    the exporter writes them (:mod:`sideslip.export.ekf_graph`: the polynomial form,
    :func:`~sideslip.export.expr_graph.coefficient_matrix` and
    :func:`~sideslip.export.expr_graph.polynomial_rows`), an ONNX graph over rows of (x, u):
    (N, rows, 1 + N_X), each row's value then its gradient."""
    from onnx import TensorProto, helper

    g = GraphBuilder("float64", 17)
    uc = columns(g, "u", N_U)
    n_rows = N_Z if measurement else N_DYN
    weights = (mod.measurement_weights_linear if measurement else mod.rate_weights_linear)(
        None, None, p)
    coef = coefficient_matrix(g, on_graph(mod.coefficient_atoms_linear)(None, uc, None),
                              mod.COEFFICIENT_EXPONENTS_LINEAR, weights,
                              (n_rows, len(mod.MONOMIALS_LINEAR)), uc[0], "coef")
    rows = polynomial_rows(g, coef, mod.MONOMIALS_LINEAR, ["x"], uc[0], "poly")
    g.op("Identity", rows, name="out")
    graph = helper.make_graph(
        g.nodes, "rates",
        [helper.make_tensor_value_info("x", TensorProto.DOUBLE, [None, N_X]),
         helper.make_tensor_value_info("u", TensorProto.DOUBLE, [None, N_U])],
        [helper.make_tensor_value_info("out", TensorProto.DOUBLE, [None, n_rows, 1 + N_X])],
        g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return sess.run(["out"], {"x": xs, "u": us})[0]


def _flat(rows: np.ndarray) -> np.ndarray:
    """(rows, 1 + N_X) as the generated scalar functions return them: values, then the
    Jacobian row-major."""
    return np.concatenate([rows[:, 0], rows[:, 1:].reshape(-1)])


def _points(n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    xs = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.8, 0.8, n),
                          rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 1.5, n)])
    us = np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(5.0, 40.0, n)])
    return xs, us


def test_a_changed_coefficient_reaches_numba_and_onnx_alike(perturbed) -> None:
    p = make_observer("ekf-dbm", get_vehicle("me227-2021"), tire="linear").setup().model
    ref = _reference(p)
    compiled = njit(error_model="numpy")(perturbed.rates_linear)
    xs, us = _points(40)
    from_onnx = _onnx_rows(perturbed, p, xs, us)
    for k, (x, u) in enumerate(zip(xs, us, strict=True)):
        got = np.array(compiled(x, (u[0], u[1]), p))
        # the two backends run the same description (the graph in its polynomial form, in
        # its own order of operations): equal to rounding
        np.testing.assert_allclose(_flat(from_onnx[k]), got, rtol=1e-12, atol=1e-13)
        # the rates are the changed description's
        want = ref(x, u)
        np.testing.assert_allclose(got[:N_DYN], want[list(DYNAMIC_ROWS)], rtol=1e-12,
                                   atol=1e-14)
        # the derived Jacobian against central differences of the changed description
        num = np.column_stack([(ref(x + e, u) - ref(x - e, u)) / (2.0 * e.sum())
                               for e in np.diag(1e-6 * np.maximum(np.abs(x), 1e-2))])
        np.testing.assert_allclose(np.reshape(got[N_DYN:], (N_DYN, N_X)),
                                   num[list(DYNAMIC_ROWS)], rtol=1e-6,
                                   atol=1e-8 * np.abs(num).max())
        # and it did change: the yaw row is SCALE times the committed model's
        base = np.array(dbm_generated.rates_linear(x, (u[0], u[1]), p))
        row = DYNAMIC_ROWS.index(X_YAW_RATE)
        assert got[row] == pytest.approx(SCALE * base[row], rel=1e-12)
        assert np.allclose(got[N_DYN + row * N_X:N_DYN + (row + 1) * N_X],
                           SCALE * base[N_DYN + row * N_X:N_DYN + (row + 1) * N_X],
                           rtol=1e-12)


def test_the_graphs_polynomial_form_is_the_committed_models() -> None:
    """The exporter's form of the committed model (coefficients on the state's monomials)
    gives the compiled rates, measurement and their Jacobians, to rounding."""
    p = make_observer("ekf-dbm", get_vehicle("stadtpilot-a6"), tire="linear").setup().model
    xs, us = _points(200)
    rates = _onnx_rows(dbm_generated, p, xs, us)
    meas = _onnx_rows(dbm_generated, p, xs, us, measurement=True)
    for k, (x, u) in enumerate(zip(xs, us, strict=True)):
        np.testing.assert_allclose(_flat(rates[k]),
                                   dbm_generated.rates_linear(x, (u[0], u[1]), p),
                                   rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(_flat(meas[k]),
                                   dbm_generated.measurement_linear(x, (u[0], u[1]), p),
                                   rtol=1e-12, atol=1e-13)


def test_the_polynomial_form_is_refused_where_the_model_is_no_polynomial_in_the_state() -> None:
    """The Pacejka tire's rates are not polynomials in the state: the generator says so
    rather than writing a wrong form (the graph has the linear tire only)."""
    f, _, inter = ds.model("pacejka")
    with pytest.raises(sp.PolynomialError):
        ds.polynomial([f[i] for i in DYNAMIC_ROWS], inter)


def test_the_coefficients_separate_into_weights_and_atoms() -> None:
    """Σ_j w_j(p)·Π_a atom_a^e_ja gives back every coefficient of the polynomial form."""
    f, h, inter = ds.model("linear")
    _, coefs = ds.polynomial([f[i] for i in DYNAMIC_ROWS] + list(h), inter)
    atoms, exponents, weights = ds.separate(coefs)
    for e, c in enumerate(coefs):
        rebuilt = sum((weights[j][e] * sp.Mul(*(a ** k for a, k in zip(atoms, exponents[j],
                                                                        strict=True)))
                       for j in range(len(exponents))), sp.S.Zero)
        assert sp.simplify(rebuilt - c) == 0
    with pytest.raises(ValueError, match="not a power of an atom"):
        ds.separate([1 / (ds.u_sym[1] + 1)])

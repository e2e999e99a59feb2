"""The dynamic bicycle model (DBM) of ``ekf-dbm``, written once, symbolically (SymPy).

This is the one description of the model's rates ``f`` and measurement ``h``; their
Jacobians are derived here (``sympy.diff``), not written by hand. :func:`generate` prints
them, with common subexpressions shared (``sympy.cse``), into the plain-Python module
:mod:`.dbm_generated` (``math`` only), committed and readable, which both backends run:

* numba compiles it into the filter's loop (:mod:`.models`, :mod:`.kernels`);
* the ONNX exporter builds its graph from the polynomial form written beside them (the
  linear tire's rates and measurement as coefficients on the state's monomials,
  :func:`polynomial`; each coefficient the parameters' weights of powers of the input's
  atoms, :func:`separate`): a few matrix products per sub-step, not a node per scalar
  operation (:mod:`sideslip.export.ekf_graph`).

Why ahead of time and not at import: the runtime (the compiled filter and the exporter, and
the numba cache keyed on its sources) needs no SymPy, the generated code is reviewed in diffs
like any other source, and ``tests/test_ekf_models.py`` checks that the committed module is
what this generator writes. Regenerate after a change here::

    python -m sideslip.observers.filters.dbm_symbolic

After G. Reina, A. Messina, "Vehicle dynamics estimation via augmented extended Kalman
filtering", Measurement 133 (2019) 383-395; linear single-track model (Rajamani, *Vehicle
Dynamics and Control*, 2nd ed., Sec. 2.3, small slip angles). On the filter's scaled state
``x = [β, r, cf, cr]`` (:class:`~.layout.DBMState`, ``Cα = cα·Cα,nom``) and input
``u = [δ, v]``::

    αf = δ − β − lf·r/v                 αr = −β + lr·r/v
    Fyf = Fy(αf; Cf, Df)                Fyr = Fy(αr; Cr, Dr)
    β̇  = (Fyf·cos δ + Fyr)/(m·v) − r     (from v̇y = ay − r·vx with vy = v·β, v̇ ≈ 0)
    ṙ  = (lf·Fyf·cos δ − lr·Fyr)/Iz
    ċf = ċr = 0                          (random walks: driven only by process noise)
    h  = [ay, r],  ay = (Fyf·cos δ + Fyr)/m   (longitudinal forces neglected)

Tires: ``linear`` ``Fy = Cα·α``; ``pacejka`` (simplified Magic Formula, Pacejka, *Tire and
Vehicle Dynamics*, 3rd ed., eq. 4.6 with E = 0) ``Fy = D·sin(C·atan(B·α))``, ``B = Cα/(C·D)``,
so that the slope at α = 0 is ``Cα`` in both.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import sympy as sp
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.pycode import PythonCodePrinter

from .layout import DBMInput, DBMMeasurement, DBMState

#: The tire models, in the order of their codes (``TIRE_CODES`` of :mod:`.models`).
TIRES = ("linear", "pacejka")
#: The model's parameters (fields of :class:`~.models.DBMParams`), as the symbols read them.
PARAMS = ("mass_kg", "yaw_inertia_kgm2", "lf_m", "lr_m", "stiffness_front_nom_npr",
          "stiffness_rear_nom_npr", "peak_front_n", "peak_rear_n", "pacejka_shape")
GENERATED = Path(__file__).with_name("dbm_generated.py")

x_sym = sp.symbols(DBMState._fields, real=True)
u_sym = sp.symbols(DBMInput._fields, real=True)
p_sym = dict(zip(PARAMS, sp.symbols(PARAMS, positive=True), strict=True))


def tire_force(alpha: sp.Expr, c_alpha: sp.Expr, peak: sp.Expr, shape: sp.Expr, tire: str,
               axle: str, inter: list[tuple[sp.Symbol, sp.Expr]]) -> sp.Expr:
    """Axle lateral force ``Fy(α)``, N; the Pacejka tire's normalised slip ``B·α`` is added
    to ``inter`` as the intermediate ``b_alpha_<axle>`` (shared by the force and its
    derivatives)."""
    if tire == "linear":
        return c_alpha * alpha
    b_alpha = sp.Symbol(f"b_alpha_{axle}", real=True)
    inter.append((b_alpha, c_alpha / (shape * peak) * alpha))
    return peak * sp.sin(shape * sp.atan(b_alpha))


#: The slip angles, intermediate symbols of the generated code (shared by f, h and the
#: Jacobians, which reach the state through them by the chain rule).
alpha_sym = sp.symbols("alpha_f alpha_r", real=True)


def model(tire: str) -> tuple[list[sp.Expr], list[sp.Expr], list[tuple[sp.Symbol, sp.Expr]]]:
    """``(f, h, intermediates)``: the rates ``ẋ`` (one per state, :class:`~.layout.DBMState`
    order) and the measurement (:class:`~.layout.DBMMeasurement` order), written in the
    intermediate symbols ``(symbol, definition)`` (the slip angles; the Pacejka tire's
    normalised slips)."""
    beta, r, cf_rel, cr_rel = x_sym
    delta, v = u_sym
    p = p_sym
    m, iz, lf, lr = p["mass_kg"], p["yaw_inertia_kgm2"], p["lf_m"], p["lr_m"]
    c_shape = p["pacejka_shape"]
    alpha_f, alpha_r = alpha_sym
    slips = [(alpha_f, delta - beta - lf * r / v), (alpha_r, -beta + lr * r / v)]
    fyf = tire_force(alpha_f, cf_rel * p["stiffness_front_nom_npr"], p["peak_front_n"],
                     c_shape, tire, "f", slips)
    fyr = tire_force(alpha_r, cr_rel * p["stiffness_rear_nom_npr"], p["peak_rear_n"],
                     c_shape, tire, "r", slips)
    lateral = fyf * sp.cos(delta) + fyr  # Y, N
    f = [lateral / (m * v) - r, (lf * fyf * sp.cos(delta) - lr * fyr) / iz, sp.S.Zero,
         sp.S.Zero]
    h = [lateral / m, r]
    assert len(f) == len(DBMState._fields) and len(h) == len(DBMMeasurement._fields)
    return f, h, slips


def jacobian(exprs: list[sp.Expr], inter: list[tuple[sp.Symbol, sp.Expr]]) -> sp.Matrix:
    """``∂exprs/∂x`` through the intermediates (chain rule: ``De/Dx = ∂e/∂x + Σ ∂e/∂a·Da/Dx``,
    the intermediates in order, each may use the earlier ones)."""
    total: dict[sp.Symbol, list[sp.Expr]] = {}
    for a, e in inter:
        total[a] = [sp.diff(e, xj) + sum((sp.diff(e, b) * total[b][j] for b in total),
                                         sp.S.Zero) for j, xj in enumerate(x_sym)]
    return sp.Matrix([[sp.diff(e, xj) + sum((sp.diff(e, a) * total[a][j] for a in total),
                                            sp.S.Zero) for j, xj in enumerate(x_sym)]
                      for e in exprs])


def dynamic_rows(tire: str = "linear") -> tuple[int, ...]:
    """The states whose rate is not identically zero (the others are random walks)."""
    return tuple(i for i, fi in enumerate(model(tire)[0]) if fi != 0)


class _Printer(PythonCodePrinter):
    """Python source with bare ``cos``/``sin``/``atan`` (the caller's namespace decides what
    they are) and integer powers as products (the same operations in every backend)."""

    def _print_Pow(self, expr: Any, rational: bool = False) -> str:
        base, e = expr.args
        if e.is_Integer and e != 0 and abs(int(e)) <= 4:
            b = self.parenthesize(base, 100)
            prod = "*".join([b] * abs(int(e)))
            if abs(int(e)) > 1 or not b.startswith("("):
                prod = f"({prod})"
            return prod if e > 0 else f"1/{prod}"
        return super()._print_Pow(expr, rational)

    def __init__(self, settings: dict[str, Any], constants: set[sp.Symbol]) -> None:
        super().__init__(settings)
        #: Symbols known to depend on parameters alone.
        self.constants = constants

    def _constant(self, e: sp.Expr) -> bool:
        return bool(e.free_symbols <= self.constants)

    def _print_Mul(self, expr: Any) -> str:
        """A product with the factors of parameters alone first (then numba hoists them out
        of the loop and the exporter folds them into one constant), divisors last."""
        coeff, rest = expr.as_coeff_Mul()
        num: list[sp.Expr] = []
        den: list[sp.Expr] = []
        for a in sp.Mul.make_args(rest):
            if a.is_Pow and a.exp.is_Integer and a.exp < 0:
                den.append(a.base ** (-a.exp))
            else:
                num.append(a)

        def order(a: sp.Expr) -> tuple[bool, Any]:
            return (not self._constant(a), sp.default_sort_key(a))

        num.sort(key=order)
        den.sort(key=order)
        prec = PRECEDENCE["Mul"]
        text = "*".join(self.parenthesize(a, prec) for a in num) if num else "1.0"
        if den:
            d = "*".join(self.parenthesize(a, prec) for a in den)
            text += f"/{d}" if len(den) == 1 and not d.startswith("(") and "*" not in d \
                else f"/({d})" if not (len(den) == 1 and d.startswith("(")) else f"/{d}"
        if coeff == 1:
            return text
        if coeff == -1:
            return f"-{text}"
        return f"{self._print(coeff)}*{text}"

    def _print_Integer(self, expr: Any) -> str:
        return f"{int(expr)}.0"  # a float: every entry of a returned tuple is one type

    def _print_known_func(self, expr: Any) -> str:
        name = expr.func.__name__
        return f"{name}({', '.join(self._print(a) for a in expr.args)})"


def _function(name: str, doc: str, outputs: list[sp.Expr],
              inter: list[tuple[sp.Symbol, sp.Expr]], per_line: int = 1) -> list[str]:
    """The source lines of one generated function ``name(x, u, p) -> tuple`` (its outputs
    ``per_line`` to a line: a table's rows)."""
    used = set().union(*(e.free_symbols for e in outputs), *(e.free_symbols for _, e in inter))
    subs, reduced = sp.cse(outputs, symbols=sp.numbered_symbols("t"), optimizations="basic")
    constants = set(p_sym.values())
    for sym, expr in subs:
        if expr.free_symbols <= constants:
            constants.add(sym)
    printer = _Printer({"fully_qualified_modules": False, "standard": "python3"}, constants)
    lines = [f"def {name}(x: Any, u: Any, p: Any) -> tuple[Any, ...]:", f'    """{doc}"""']
    names = [(s, f"x[X_{c}]") for s, c in zip(x_sym, _X_CONST, strict=True)]
    names += [(s, f"u[U_{c}]") for s, c in zip(u_sym, _U_CONST, strict=True)]
    names += [(p_sym[n], f"p.{n}") for n in PARAMS]
    for sym, src in names:
        if sym in used:
            lines.append(f"    {sym.name} = {src}")
    for sym, expr in inter:
        lines.append(f"    {sym.name} = {printer.doprint(expr)}")
    for sym, expr in subs:
        lines.append(f"    {sym.name} = {printer.doprint(expr)}")
    lines.append("    return (")
    texts = [printer.doprint(e) for e in reduced]
    lines += ["        " + " ".join(f"{t}," for t in texts[k:k + per_line])
              for k in range(0, len(texts), per_line)]
    lines.append("    )")
    return lines


def polynomial(exprs: list[sp.Expr], inter: list[tuple[sp.Symbol, sp.Expr]]
               ) -> tuple[tuple[tuple[int, ...], ...], list[sp.Expr]]:
    """``exprs`` (written in the intermediates ``inter``) as polynomials in the state:
    ``exprs[i] = Σ_k C[i][k]·x^monomials[k]`` (exponents in :class:`~.layout.DBMState`
    order), the coefficients functions of the input and the parameters alone. Returns the
    monomials of ``exprs`` (by degree, then exponents) and ``C`` row-major. Raises
    ``sympy.PolynomialError`` where an expression is not a polynomial in the state (the
    Pacejka tire)."""
    polys = []
    for e in exprs:
        for a, d in reversed(inter):
            e = e.subs(a, d)
        polys.append(sp.Poly(sp.expand(e), *x_sym))
    found = {m for q in polys for m in q.monoms()}
    monomials = tuple(sorted(found, key=lambda m: (sum(m), tuple(-k for k in m))))
    coefs = [sp.factor_terms(q.coeff_monomial(m)) for q in polys for m in monomials]
    return monomials, coefs


def separate(coefs: list[sp.Expr]
             ) -> tuple[tuple[sp.Expr, ...], tuple[tuple[int, ...], ...], list[list[sp.Expr]]]:
    """The coefficients (functions of the input and the parameters) as sums of the
    parameters' weights times products of powers of the input's atoms: ``coefs[e] =
    Σ_j weights[j][e]·Π_a atoms[a]^exponents[j][a]``. Raises ``ValueError`` where a term is
    not such a product (a sum or a non-integer power of the input)."""
    params = set(p_sym.values())
    table: dict[tuple[tuple[sp.Expr, int], ...], dict[int, sp.Expr]] = {}
    found: list[sp.Expr] = []
    for e, c in enumerate(coefs):
        for t in sp.Add.make_args(sp.expand(c)):
            weight: sp.Expr = sp.S.One
            powers: dict[sp.Expr, int] = {}
            for fac in sp.Mul.make_args(t):
                if fac.free_symbols <= params:
                    weight *= fac
                    continue
                base, k = fac.as_base_exp()
                if not (k.is_Integer and base.free_symbols and not base.is_Add):
                    raise ValueError(f"coefficient {c}: factor {fac} is not a power of an atom")
                if base not in found:
                    found.append(base)
                powers[base] = powers.get(base, 0) + int(k)
            key = tuple(sorted(powers.items(), key=lambda kv: sp.default_sort_key(kv[0])))
            cell = table.setdefault(key, {})
            cell[e] = cell.get(e, sp.S.Zero) + weight
    atoms = tuple(sorted(found, key=sp.default_sort_key))
    exponents: list[tuple[int, ...]] = []
    weights: list[list[sp.Expr]] = []
    for key, cell in table.items():
        of = dict(key)
        exponents.append(tuple(int(of.get(a, 0)) for a in atoms))
        weights.append([sp.factor_terms(cell.get(e, sp.S.Zero)) for e in range(len(coefs))])
    order = sorted(range(len(exponents)), key=lambda j: exponents[j])
    return atoms, tuple(exponents[j] for j in order), [weights[j] for j in order]


_X_CONST = ("BETA", "YAW_RATE", "STIFF_FRONT", "STIFF_REAR")
_U_CONST = ("DELTA", "SPEED")


def source(tires: tuple[str, ...] = TIRES) -> str:
    """The text of :mod:`.dbm_generated` (with the functions of ``tires``)."""
    rows = dynamic_rows()
    n_x = len(x_sym)
    out = ['"""The DBM of ``ekf-dbm``: its rates, measurement and their Jacobians.',
           "",
           "GENERATED by ``python -m sideslip.observers.filters.dbm_symbolic`` from the one",
           "description of the model (:mod:`.dbm_symbolic`); do not edit by hand.",
           "",
           "Every function takes the state ``x`` (:class:`~.layout.DBMState`, scaled stiffnesses),",
           "the input ``u`` (:class:`~.layout.DBMInput`) and the parameters ``p`` (fields of",
           ":class:`~.models.DBMParams`) and returns a flat tuple. Plain Python on ``+ − · /``",
           "and ``cos``/``sin``/``atan``: numba compiles the scalar functions; the ONNX exporter",
           "builds its graph from the polynomial form at the end (with its own ``cos`` in the",
           'namespace)."""',
           "",
           "# ruff: noqa: E501  (generated expressions are not wrapped)",
           "from __future__ import annotations",
           "",
           "from math import atan, cos, sin  # noqa: F401  (each function uses some)",
           "from typing import Any",
           "",
           "from .layout import (  # noqa: F401  (each function uses some)",
           "    U_DELTA,", "    U_SPEED,", "    X_BETA,", "    X_STIFF_FRONT,", "    X_STIFF_REAR,",
           "    X_YAW_RATE,", ")",
           "",
           "#: The states with a non-zero rate (the others are random walks: unit rows of F).",
           f"DYNAMIC_ROWS = {rows!r}",
           "#: The tire models, in the order of their codes.",
           f"TIRES = {TIRES!r}"]
    for tire in tires:
        f, h, inter = model(tire)
        jf = jacobian(f, inter)
        jh = jacobian(h, inter)
        rates = [f[i] for i in rows] + [jf[i, j] for i in rows for j in range(n_x)]
        meas = list(h) + [jh[i, j] for i in range(len(h)) for j in range(n_x)]
        out += ["", ""] + _function(
            f"rates_{tire}",
            f"{tire} tire: ``ẋ[i]`` for i in DYNAMIC_ROWS, then ``∂ẋ[i]/∂x[j]`` (row-major).",
            rates, inter)
        out += ["", ""] + _function(
            f"measurement_{tire}",
            f"{tire} tire: ``h[i]`` for each measurement, then ``∂h[i]/∂x[j]`` (row-major).",
            meas, inter)
    f, h, inter = model("linear")
    monomials, coefs = polynomial([f[i] for i in rows] + list(h), inter)
    atoms, exponents, weights = separate(coefs)
    n_w = len(rows) * len(monomials)
    out += ["", "",
            "#: The linear tire's rates (DYNAMIC_ROWS, then the measurement) as polynomials in",
            "#: the state, the form the ONNX graph steps in (a few matrix products in place of the",
            "#: scalar operations of :func:`rates_linear`): row i is Σ_k C[i, k]·x^MONOMIALS_LINEAR[k]",
            "#: (exponents of x), and each coefficient C[i, k] = Σ_j w_j(p)·φ_j(u) with",
            "#: φ_j = Π_a atom_a^COEFFICIENT_EXPONENTS_LINEAR[j][a] (:func:`coefficient_atoms_linear`)",
            "#: and the weights of :func:`rate_weights_linear` / :func:`measurement_weights_linear`",
            "#: (j-major: row j holds C's entries row-major).",
            f"MONOMIALS_LINEAR = {monomials!r}",
            f"COEFFICIENT_EXPONENTS_LINEAR = {exponents!r}"]
    out += ["", ""] + _function(
        "coefficient_atoms_linear",
        "linear tire: the input's atoms of the coefficients (COEFFICIENT_EXPONENTS_LINEAR).",
        list(atoms), [])
    out += ["", ""] + _function(
        "rate_weights_linear",
        "linear tire: w_j of the rates' coefficients (j-major, then row-major over "
        "DYNAMIC_ROWS × MONOMIALS_LINEAR).", [w for row in weights for w in row[:n_w]], [], n_w)
    out += ["", ""] + _function(
        "measurement_weights_linear",
        "linear tire: w_j of the measurement's coefficients (j-major, then row-major over "
        "the measurements × MONOMIALS_LINEAR).", [w for row in weights for w in row[n_w:]], [],
        len(weights[0]) - n_w)
    return "\n".join(out) + "\n"


def generate(path: Path = GENERATED) -> None:
    """Write :mod:`.dbm_generated`."""
    path.write_text(source(), encoding="utf-8")


if __name__ == "__main__":
    generate(Path(sys.argv[1]) if len(sys.argv) > 1 else GENERATED)

"""Write ``twip_fmu/model/_dop853.py``: the DOP853 step and dense output, unrolled, from its
tableau.

DOP853 is Dormand & Prince's explicit Runge-Kutta method of order 8 with error estimators of
orders 5 and 3 and a dense output of order 7 (E. Hairer, S. P. Norsett, G. Wanner, "Solving
Ordinary Differential Equations I", 2nd ed., Springer 1993, sec. II.10). The coefficients are read
from scipy's copy of that tableau (``scipy.integrate._ivp.dop853_coefficients``) at generation
time only; the generated module is plain Python with float literals, so the FMU needs no scipy.

Why generated, not a loop over the tableau: in CPython a comprehension with the terms written out
costs less than half as much as a generic sum over coefficient rows, and this is the FMU's hot
path. ``python -m twip_fmu.build.codegen_dop853`` rewrites the file; a test checks that it is
current.

The module also holds ``step4``: the classical 4th-order Runge-Kutta step with an embedded
3rd-order estimate from its FSAL stage ``f(y_new)`` (weights ``(1/6, 1/3, 1/3, 0, 1/6)``, so the
estimate is ``h (k4 - k5) / 6``), unrolled over the plant's ``STATES`` components. It serves a
communication step whose inputs just changed: there no step may run past the end, so a 1 ms
interval gets a 1 ms step, and at that size five evaluations meet the tolerance where DOP853's
thirteen are accurate to far below it. Unrolled over the components (no ``zip``, no list per
stage) it costs about a sixth of a DOP853 step in CPython.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

TARGET = Path(__file__).resolve().parents[1] / "model" / "_dop853.py"


def _combination(base: str | None, terms: list[tuple[float, int]]) -> str:
    """A comprehension over the states: ``base + sum(c_j * k_j)``, the ``c_j`` set just before."""
    names = [f"p{j}" for _, j in terms]
    coeffs = " + ".join(f"c{j} * p{j}" for _, j in terms)
    columns = ", ".join(f"k{j}" for _, j in terms)
    if base is None:
        return f"[{coeffs} for {', '.join(names)} in zip({columns})]"
    return f"[v + {coeffs} for v, {', '.join(names)} in zip({base}, {columns})]"


def _scaled(terms: list[tuple[float, int]], scale: str) -> list[str]:
    return [f"    c{j} = {scale} * {value!r}" for value, j in terms]


_HORNER = "a + x * (f0 + z * (f1 + x * (f2 + z * (f3 + x * (f4 + z * (f5 + x * f6))))))"


def _names(prefix: str, n: int) -> str:
    """``prefix0, prefix1, ...``: ``n`` unrolled names."""
    return ", ".join(f"{prefix}{i}" for i in range(n))


def _unrolled_terms(terms: list[tuple[float, int]], i: int) -> str:
    """``c_j * k{j}_i + ...``: a combination of the stages' component ``i``."""
    return " + ".join(f"c{j} * k{j}_{i}" for _, j in terms)


def _stage_args(base: str, increment: Any, n: int, ignored: frozenset[int]) -> str:
    """The unrolled arguments of one stage: ``base_i + increment(i)``, or ``base_i`` alone for
    a component in ``ignored`` (one the right-hand side does not read)."""
    return ", ".join(
        f"{base}{i}" if i in ignored else f"{base}{i} + {increment(i)}" for i in range(n)
    )


def _dense_used(tab: Any, n_stages: int, nonzero: Any) -> list[int]:
    """The step's stages that the extra stages and D read (the rest are computed by ``dense``)."""
    return sorted(
        {
            j
            for r in range(n_stages + 1, tab.N_STAGES_EXTENDED)
            for _, j in nonzero(tab.A[r], n_stages + 1)
        }
        | {j for row in tab.D for _, j in nonzero(row, n_stages + 1)}
        | {0, n_stages}
    )


def _unrolled_dense(
    tab: Any, n_stages: int, n: int, nonzero: Any, ignored: frozenset[int]
) -> list[str]:
    """The body of ``dense`` over ``n`` named components, in the arithmetic of ``_dense_any``
    (the same order, so the same floats); a component in ``ignored`` enters the extra stages
    as ``y0_i``."""
    used = _dense_used(tab, n_stages, nonzero)
    out = [f"    {_names('a', n)} = y0", f"    {_names('b', n)} = y1"]
    out += [f"    {_names(f'k{j}_', n)} = stages[{j}]" for j in used]
    for s in range(n_stages + 1, tab.N_STAGES_EXTENDED):
        terms = nonzero(tab.A[s], s)
        out += _scaled(terms, "h")
        args = _stage_args("a", lambda i, t=terms: _unrolled_terms(t, i), n, ignored)
        out.append(f"    {_names(f'k{s}_', n)} = f(({args}))")
    for r, row in enumerate(tab.D):
        terms = nonzero(row, tab.N_STAGES_EXTENDED)
        out += _scaled(terms, "h")
        out += [f"    d{r}_{i} = {_unrolled_terms(terms, i)}" for i in range(n)]
    d_rows = range(len(tab.D))
    for i in range(n):
        out.append(f"    dy = b{i} - a{i}")
        out.append(
            f"    r{i} = (a{i}, dy, h * k0_{i} - dy, 2.0 * dy - h * (k{n_stages}_{i} + k0_{i}), "
            + ", ".join(f"d{r}_{i}" for r in d_rows)
            + ")"
        )
    out.append(f"    return ({_names('r', n)})")
    return out


def _rk4_stage(
    out: list[str], dst: str, src: str, scale: str, n: int, ignored: frozenset[int]
) -> None:
    """``dst0, ..., = f((y0 + scale * src0, ...))``: one stage, unrolled; a component ``f``
    does not read (in ``ignored``) is passed as ``y_i``, unchanged."""
    args = _stage_args("y", lambda i: f"{scale} * {src}{i}", n, ignored)
    out.append(f"    {_names(dst, n)} = f(({args}))")


def _unrolled_step(
    tab: Any, n_stages: int, n: int, nonzero: Any, ignored: frozenset[int]
) -> list[str]:
    """The body of ``step`` over ``n`` named components: no list, no ``zip`` per stage; a
    component in ``ignored`` enters every stage as ``y_i``."""
    out = [f"    {_names('y', n)} = y", f"    {_names('k0_', n)} = k0"]
    for s in range(1, n_stages):
        terms = nonzero(tab.A[s], s)
        out += _scaled(terms, "h")
        args = _stage_args("y", lambda i, t=terms: _unrolled_terms(t, i), n, ignored)
        out.append(f"    k{s} = f(({args}))")
        out.append(f"    {_names(f'k{s}_', n)} = k{s}")
    b_terms = nonzero(tab.B, n_stages)
    out += _scaled(b_terms, "h")
    for i in range(n):
        out.append(f"    u{i} = y{i} + {_unrolled_terms(b_terms, i)}")
    out.append(f"    y_new = ({_names('u', n)})")
    out.append(f"    k{n_stages} = f(y_new)")
    for name, row in (("e5_", tab.E5), ("e3_", tab.E3)):
        terms = nonzero(row, n_stages + 1)
        out += _scaled(terms, "1.0")
        for i in range(n):
            out.append(f"    {name}{i} = {_unrolled_terms(terms, i)}")
    out.append("    n5 = n3 = 0.0")
    for i in range(n):
        out += [
            f"    a, b = abs(y{i}), abs(u{i})",
            "    scale = atol + rtol * (a if a > b else b)",
            f"    n5 += (e5_{i} / scale) ** 2",
            f"    n3 += (e3_{i} / scale) ** 2",
        ]
    out += [
        "    if n5 == 0.0:",
        "        norm = 0.0",
        "    else:",
        f"        norm = abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * {n})",
        "    stages = (" + ", ".join(f"k{j}" for j in range(n_stages + 1)) + ")",
        "    return y_new, norm, stages",
    ]
    return out


def _generate_step4(name: str, n: int, ignored: frozenset[int], doc: list[str]) -> list[str]:
    out = [
        "",
        "",
        f"def {name}(f, y, a, h, atol, rtol):",
        *doc,
        f"    {', '.join(f'y{i}' for i in range(n))} = y",
        f"    {', '.join(f'a{i}' for i in range(n))} = a",
        "    c = 0.5 * h",
    ]
    _rk4_stage(out, "b", "a", "c", n, ignored)
    _rk4_stage(out, "c", "b", "c", n, ignored)
    _rk4_stage(out, "d", "c", "h", n, ignored)
    out += [
        "    p = h / 6.0",
        "    q = h / 3.0",
    ]
    out += [f"    w{i} = y{i} + p * (a{i} + d{i}) + q * (b{i} + c{i})" for i in range(n)]
    out += [
        f"    y_new = ({', '.join(f'w{i}' for i in range(n))})",
        "    e = f(y_new)",
        f"    {', '.join(f'e{i}' for i in range(n))} = e",
    ]
    # The error norm unrolled too (no zip, no loop, no abs() call: a comparison costs less in
    # CPython 3.11, and gives the same float; a square as a product, not ``** 2``, which calls
    # pow()): the terms summed in the same order from the first, as a loop accumulating from 0.
    for i in range(n):
        out.append(f"    u = y{i} if y{i} >= 0.0 else -y{i}")
        out.append(f"    v = w{i} if w{i} >= 0.0 else -w{i}")
        out.append(f"    s{i} = (d{i} - e{i}) / (atol + rtol * (u if u > v else v))")
    squares = " + ".join(f"s{i} * s{i}" for i in range(n))
    out.append(f"    return y_new, (p if p >= 0.0 else -p) * math.sqrt(({squares}) / {n}), e")
    return out


_STEP4_DOC = [
    '    """One classical Runge-Kutta step of size ``h`` from ``y`` (``STATES`` components)',
    "    with ``a = f(y)``. Returns ``(y_new, error_norm, f(y_new))``; the norm measures the",
    "    embedded 3rd-order solution's distance, ``h (k4 - f(y_new)) / 6``, in the mixed",
    '    tolerance ``atol + rtol max(|y|, |y_new|)`` (RMS, as ``step``); <= 1 accepts."""',
]


def _step4_ignoring_doc(ignored: list[str]) -> list[str]:
    return [
        f'    """``step4`` for a right-hand side that does not read {", ".join(ignored)}',
        "    (``physics.IGNORED_BY_RHS``, an ignorable coordinate and the position): their stage",
        "    values are not computed, which changes no bit of the result (the stages pass",
        '    ``y``\'s own there) and saves 18 of the step\'s 100 or so float operations."""',
    ]


def generate() -> str:
    from scipy.integrate._ivp import dop853_coefficients as tab

    from twip_fmu.model.physics import IGNORED_BY_RHS, STATE_NAMES

    n_stages = tab.N_STAGES  # 12 stages per step; stage 12 is f(y_new), reused by the next step
    n = len(STATE_NAMES)
    ignored = frozenset(STATE_NAMES.index(name) for name in IGNORED_BY_RHS)

    def nonzero(row: Sequence[float], upto: int) -> list[tuple[float, int]]:
        return [(float(row[j]), j) for j in range(upto) if row[j] != 0.0]

    out = [
        '"""DOP853 step and dense output, and the RK4(3) landing step, unrolled. Generated by',
        "twip_fmu/build/codegen_dop853.py: do not edit; run",
        '``python -m twip_fmu.build.codegen_dop853`` instead."""',
        "",
        "# ruff: noqa: E501, RUF059",
        "from __future__ import annotations",
        "",
        "import math",
        "",
        "#: The number of states ``step4`` and the unrolled ``evaluate`` are written for.",
        f"STATES = {n}",
        "#: The components whose stage values the ``_ignoring`` variants do not compute.",
        f"IGNORED = {tuple(sorted(ignored))!r}",
        "",
        "",
        "def step(f, y, k0, h, atol, rtol):",
        '    """One step of size ``h`` from ``y`` with ``k0 = f(y)``.',
        "",
        "    Returns ``(y_new, error_norm, stages)``; ``stages[12]`` is ``f(y_new)`` and all 13",
        "    stages go to ``dense`` if the step is kept. The error norm combines the 5th- and",
        "    3rd-order estimators as Hairer's DOP853 does; <= 1 means the step is accepted.",
        "    Unrolled over ``STATES`` components (the same arithmetic as ``_step_any``, in the",
        '    same order, so the same floats); any other length goes to ``_step_any``."""',
        "    if len(y) != STATES:",
        "        return _step_any(f, y, k0, h, atol, rtol)",
    ]
    out += _unrolled_step(tab, n_stages, n, nonzero, frozenset())
    out += [
        "",
        "",
        "def step_ignoring(f, y, k0, h, atol, rtol):",
        '    """``step`` for ``STATES`` components and a right-hand side that does not read the',
        "    components ``IGNORED``: their stage values are not computed (the stages pass",
        '    ``y``\'s own there), which changes no bit of the result."""',
    ]
    out += _unrolled_step(tab, n_stages, n, nonzero, ignored)
    out += [
        "",
        "",
        "def _step_any(f, y, k0, h, atol, rtol):",
        '    """``step`` for any number of states, over lists."""',
    ]
    for s in range(1, n_stages):
        terms = nonzero(tab.A[s], s)
        out += _scaled(terms, "h")
        out.append(f"    k{s} = f({_combination('y', terms)})")
    b_terms = nonzero(tab.B, n_stages)
    out += _scaled(b_terms, "h")
    out.append(f"    y_new = tuple({_combination('y', b_terms)})")
    out.append(f"    k{n_stages} = f(y_new)")
    for name, row in (("e5", tab.E5), ("e3", tab.E3)):
        terms = nonzero(row, n_stages + 1)
        out += _scaled(terms, "1.0")
        out.append(f"    {name} = {_combination(None, terms)}")
    out += [
        "    n5 = n3 = 0.0",
        "    for a, b, u, v in zip(y, y_new, e5, e3):",
        "        a, b = abs(a), abs(b)",
        "        scale = atol + rtol * (a if a > b else b)",
        "        n5 += (u / scale) ** 2",
        "        n3 += (v / scale) ** 2",
        # n5 = 0 means the 5th-order estimate vanishes; 0.01 n3 may underflow to 0 beside it.
        "    if n5 == 0.0:",
        "        norm = 0.0",
        "    else:",
        "        norm = abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * len(y))",
        "    stages = (" + ", ".join(f"k{j}" for j in range(n_stages + 1)) + ")",
        "    return y_new, norm, stages",
        "",
        "",
        "def dense(f, y0, y1, stages, h):",
        '    """Coefficients of the order-7 interpolant over the step ``y0 -> y1`` of size ``h``:',
        "    one row ``(y0, F0, ..., F6)`` per state, for ``evaluate``. Costs three more",
        "    evaluations of ``f``. Unrolled over ``STATES`` components (the arithmetic of",
        "    ``_dense_any``, in the same order, so the same floats: a third of its cost in",
        '    CPython 3.11); any other length goes to ``_dense_any``."""',
        "    if len(y0) != STATES:",
        "        return _dense_any(f, y0, y1, stages, h)",
    ]
    out += _unrolled_dense(tab, n_stages, n, nonzero, frozenset())
    out += [
        "",
        "",
        "def dense_ignoring(f, y0, y1, stages, h):",
        '    """``dense`` for ``STATES`` components and a right-hand side that does not read the',
        '    components ``IGNORED`` (as ``step_ignoring``)."""',
    ]
    out += _unrolled_dense(tab, n_stages, n, nonzero, ignored)
    out += [
        "",
        "",
        "def _dense_any(f, y0, y1, stages, h):",
        '    """``dense`` for any number of states, over lists."""',
    ]
    used = _dense_used(tab, n_stages, nonzero)
    out.append(
        "    " + ", ".join(f"k{j}" for j in used) + " = " + ", ".join(f"stages[{j}]" for j in used)
    )
    for s in range(n_stages + 1, tab.N_STAGES_EXTENDED):
        terms = nonzero(tab.A[s], s)
        out += _scaled(terms, "h")
        out.append(f"    k{s} = f({_combination('y0', terms)})")
    d_names = []
    for i, row in enumerate(tab.D):
        terms = nonzero(row, tab.N_STAGES_EXTENDED)
        out += _scaled(terms, "h")
        out.append(f"    d{i} = {_combination(None, terms)}")
        d_names.append(f"d{i}")
    row_names = [f"r{i}" for i in range(len(d_names))]
    out += [
        "    rows = []",
        f"    for a, b, p, q, {', '.join(row_names)} in zip(y0, y1, k0, k{n_stages}, "
        f"{', '.join(d_names)}):",
        "        dy = b - a",
        f"        rows.append((a, dy, h * p - dy, 2.0 * dy - h * (q + p), {', '.join(row_names)}))",
        "    return tuple(rows)",
        "",
        "",
        "def evaluate(rows, x):",
        '    """The interpolant at ``x = (t - t0) / h`` in [0, 1], unrolled for ``STATES``."""',
        "    z = 1.0 - x",
        "    if len(rows) != STATES:",
        "        return tuple(",
        "            [",
        f"                {_HORNER}",
        "                for a, f0, f1, f2, f3, f4, f5, f6 in rows",
        "            ]",
        "        )",
    ]
    out.append(f"    {', '.join(f'r{i}' for i in range(n))} = rows")
    for i in range(n):
        out.append(f"    a, f0, f1, f2, f3, f4, f5, f6 = r{i}")
        out.append(f"    v{i} = {_HORNER}")
    out.append(f"    return ({', '.join(f'v{i}' for i in range(n))})")
    out += [
        "",
        "",
        "def evaluate_some(rows, x, indices, offset):",
        '    """Components ``i - offset`` for ``i`` in ``indices`` of ``evaluate(rows, x)``, to',
        "    the last bit, as a list (``offset`` maps a caller's numbering, e.g. value",
        "    references, to the rows); ``IndexError`` if one is not a row. A loop, not a",
        "    comprehension: in CPython 3.11 each comprehension is a frame of its own, which costs",
        '    more than two appends."""',
        "    z = 1.0 - x",
        "    values = []",
        "    for i in indices:",
        "        j = i - offset",
        "        if j < 0:",
        '            raise IndexError("not a row")  # past the end, rows[j] raises',
        "        a, f0, f1, f2, f3, f4, f5, f6 = rows[j]",
        f"        values.append({_HORNER})",
        "    return values",
    ]
    out += _generate_step4("step4", n, frozenset(), _STEP4_DOC)
    out += _generate_step4(
        "step4_ignoring",
        n,
        ignored,
        _step4_ignoring_doc([f"``{name}``" for name in IGNORED_BY_RHS]),
    )
    out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    del argv
    TARGET.write_text(generate(), encoding="utf-8")
    print(f"wrote {TARGET}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

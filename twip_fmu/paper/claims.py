"""The paper's printed claims as data, and their comparison with ``twip_fmu.analysis.derivation``.

Muhammad, Buyamin, Ahmad, Nawawi, "Dynamic Modeling and Analysis of a Two-Wheeled Inverted
Pendulum Robot", CIMSim 2011, pp. 159-164 (DOI 10.1109/CIMSim.2011.36). The equations are the
transcription in ``shared/paper/README.md`` of a garbled PDF text; a printed equation is a claim to
check, not a fact.

* ``PRINTED_EQUATIONS``: Kane's equations (28)-(30) as printed, left-hand sides of ``... = 0``,
  in the paper's torque symbols ``alpha_3``, ``beta_3``.
* ``AUTONOMOUS``: the zero-torque model (31)-(33) with its printed numbers, kept as the strings
  the paper prints so their precision is part of the data.
* ``REPORTED``: the simulation results of section V.
* ``coefficient_table``: every printed number of (31)-(33) next to the value the derivation gives
  for it, found by solving the derived equations at zero torque and normalising the denominators
  as the paper does (``cos^2(phi) - D``, ``sin^2(phi) + D``); ``term_table``: (28)-(30) against the
  derived generalized equations term by term; ``comparison_markdown`` renders both.

The paper's body has no roll inertia ``I_1``: its (29), (30) are what a body with ``I_1 == I_2``
gives, so the comparisons set ``I_1 = I_2`` (``term_table`` also shows the general coefficient).
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import astuple, dataclass, fields
from decimal import Decimal
from typing import Literal, cast

import numpy as np
import sympy as sp

from twip_fmu.analysis import derivation as dv
from twip_fmu.model.physics import TABLE1, Parameters

alpha_3, beta_3 = sp.symbols("alpha_3 beta_3", real=True)

_s, _c = sp.sin(dv.phi), sp.cos(dv.phi)

#: Eqs. (28)-(30) as printed (left-hand sides of ``= 0``), README transcription.
PRINTED_EQUATIONS: Mapping[int, sp.Expr] = {
    28: (alpha_3 + beta_3) / dv.R
    - (3 * dv.m_W + dv.m_B) * dv.x_ddot
    - dv.m_B * dv.d * _c * dv.phi_ddot
    + dv.m_B * dv.d * _s * (dv.psi_dot**2 + dv.phi_dot**2),
    29: dv.L / dv.R * (alpha_3 - beta_3)
    - (dv.m_W * (3 * dv.L**2 + dv.R**2 / 2) + dv.m_B * dv.d**2 * _s**2 + dv.I_2) * dv.psi_ddot
    - 2 * dv.m_B * dv.d**2 * _s * _c * dv.psi_dot * dv.phi_dot,
    30: dv.m_B * dv.g * dv.d * _s
    - (alpha_3 + beta_3)
    - dv.m_B * dv.d * _c * dv.x_ddot
    - (dv.m_B * dv.d**2 + dv.I_3) * dv.phi_ddot
    + dv.m_B * dv.d**2 * _s * _c * dv.psi_dot**2,
}

#: The paper's torque symbols in ours. The transcription's torque signs are a guess and the paper
#: does not say which wheel is which; this is the one reading under which the printed torque terms
#: are the derived ones (``alpha_3`` drives the right wheel), so it is an assumption, not a result.
TORQUE_READING: Mapping[sp.Symbol, sp.Symbol] = {alpha_3: dv.tau_R, beta_3: dv.tau_L}

#: Exponents of ``(sin(phi), cos(phi), x_dot, psi_dot, phi_dot)`` in one term of (31)-(33).
Monomial = tuple[int, int, int, int, int]
_MONOMIAL_FACTORS = ("sin(phi)", "cos(phi)", "x_dot", "psi_dot", "phi_dot")


@dataclass(frozen=True)
class AutonomousEquation:
    """One of (31)-(33): ``rate = numerator / (trig(phi)^2 + denominator_constant)``.

    Numbers are the printed strings; the grouping and signs are the README's reconstruction.
    """

    number: int
    rate: str
    denominator_trig: Literal["cos", "sin"]
    denominator_constant: str
    numerator: tuple[tuple[Monomial, str], ...]


def _autonomous(number: int, printed: str) -> AutonomousEquation:
    """One of (31)-(33) from its printed form ``rate = (terms) / (trig(phi)^2 + D)`` (or ``- D``):
    each term a number, signed and 1 where omitted, times factors of ``_MONOMIAL_FACTORS`` with
    powers ``^k``, one term a monomial (the inverse of ``_term_label``)."""
    shape = r"(\w+) = \((.+)\) / \((cos|sin)\(phi\)\^2 ([+-]) (\d+(?:\.\d+)?)\)"
    match = re.fullmatch(shape, printed)
    if match is None:
        raise ValueError(
            f"({number}) {printed!r}: valid: 'rate = (terms) / (cos(phi)^2 +- D)', or sin(phi)"
        )
    rate, terms, trig, sign, constant = match.groups()
    numerator: list[tuple[Monomial, str]] = []
    for term in re.split(r" (?=[+-] )", terms):  # before each " + " or " - " between terms
        words = term.split()
        negative = words[0] == "-"
        if words[0] in ("+", "-"):
            words.pop(0)
        coefficient = words.pop(0) if re.fullmatch(r"-?\d+(\.\d+)?", words[0]) else "1"
        powers = dict.fromkeys(_MONOMIAL_FACTORS, 0)
        for word in words:
            name, _, power = word.partition("^")
            if name not in powers:
                raise ValueError(
                    f"({number}) term {term!r}: no factor {name!r}; valid: {_MONOMIAL_FACTORS}"
                )
            powers[name] += int(power or 1)
        mono = cast(Monomial, tuple(powers.values()))
        numerator.append((mono, f"-{coefficient}" if negative else coefficient))
    return AutonomousEquation(
        number,
        rate,
        "cos" if trig == "cos" else "sin",
        f"-{constant}" if sign == "-" else constant,
        tuple(numerator),
    )


#: (31)-(33) as the README transcribes them, each product of the reconstructed grouping
#: multiplied out into its monomials.
AUTONOMOUS: tuple[AutonomousEquation, ...] = tuple(
    _autonomous(number, printed)
    for number, printed in {
        31: "x_ddot = (-0.564 sin(phi) phi_dot^2 + 0.212 sin(phi) cos(phi)^2 psi_dot^2"
        " - 0.564 sin(phi) psi_dot^2 + 9.81 sin(phi) cos(phi)) / (cos(phi)^2 - 2.885)",
        32: "psi_ddot = (-2 sin(phi) cos(phi) psi_dot phi_dot) / (sin(phi)^2 + 0.987)",
        33: "phi_ddot = (-50.154 sin(phi) - 0.084 sin(phi) cos(phi) psi_dot^2"
        " + sin(phi) cos(phi) phi_dot^2) / (cos(phi)^2 - 2.885)",
    }.items()
)


@dataclass(frozen=True)
class ReportedResult:
    """A result of section V (Simulink, zero torques), as the text states it ("about")."""

    model: Literal["Kane", "Lagrange"]
    initial_tilt: float  # [rad]
    fall_time: float  # [s]
    distance: float  # [m], magnitude travelled before the fall
    direction: Literal[-1, 1] | None  # sign of the travel; None where the text does not say
    source: str


REPORTED: tuple[ReportedResult, ...] = (
    ReportedResult("Kane", 1e-4, 2.1, 0.4, -1, "sec. V, Figs. 4, 5"),
    ReportedResult("Kane", -1e-4, 2.1, 0.4, 1, "sec. V, Figs. 6, 7"),
    ReportedResult("Lagrange", 1e-4, 2.4, 0.05, None, "sec. V, Figs. 9, 10"),
)

#: Decimals to which Table 1 prints each parameter (the values themselves are physics.TABLE1).
TABLE1_DECIMALS: Mapping[str, int] = {
    "m_B": 0,
    "m_W": 2,
    "L": 2,
    "R": 3,
    "I_2": 2,
    "I_3": 2,
    "g": 2,
    "d": 3,
}


def autonomous_expression(eq: AutonomousEquation) -> sp.Expr:
    """The printed right-hand side of (31), (32) or (33), numbers exact as printed."""
    factors = (_s, _c, dv.x_dot, dv.psi_dot, dv.phi_dot)
    num = sum(
        sp.Rational(value) * sp.Mul(*(f**k for f, k in zip(factors, mono, strict=True)))
        for mono, value in eq.numerator
    )
    trig = _c if eq.denominator_trig == "cos" else _s
    return num / (trig**2 + sp.Rational(eq.denominator_constant))


@functools.lru_cache(maxsize=1)
def _autonomous_numeric() -> Callable[..., list[float]]:
    exprs = [autonomous_expression(eq) for eq in AUTONOMOUS]
    return sp.lambdify((dv.phi, *dv.SPEEDS), exprs, modules="math")


def autonomous_accelerations(
    phi: float, speeds: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``(x_ddot, psi_ddot, phi_ddot)`` of the printed autonomous model (31)-(33)."""
    x_dd, psi_dd, phi_dd = _autonomous_numeric()(phi, *speeds)
    return float(x_dd), float(psi_dd), float(phi_dd)


@functools.lru_cache(maxsize=1)
def _printed_numeric() -> Callable[..., np.ndarray]:
    eqs = sp.Matrix([PRINTED_EQUATIONS[n].xreplace(TORQUE_READING) for n in (28, 29, 30)])
    mass = -eqs.jacobian(dv.ACCELERATIONS)
    forcing = eqs.xreplace(dict.fromkeys(dv.ACCELERATIONS, 0))
    args = (*dv.PARAMETER_SYMBOLS, dv.phi, *dv.SPEEDS, dv.tau_L, dv.tau_R)
    return sp.lambdify(args, mass.LUsolve(forcing), modules="numpy", cse=True)


def printed_accelerations(
    p: Parameters,
    phi: float,
    speeds: tuple[float, float, float],
    torques: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float, float]:
    """``(x_ddot, psi_ddot, phi_ddot)`` of the printed (28)-(30) (with ``TORQUE_READING``)."""
    out = _printed_numeric()(*astuple(p), phi, *speeds, *torques)
    return float(out[0, 0]), float(out[1, 0]), float(out[2, 0])


# ---------------------------------------------------------------------------------------------
# Printed coefficients of (31)-(33) against the derivation

_S, _C = sp.symbols("S C")  # stand-ins for sin(phi), cos(phi) while reading off coefficients
_PAPER_BODY = {dv.I_1: dv.I_2}


def _trig_terms(expr: sp.Expr, keep: Literal["sin", "cos"]) -> dict[Monomial, sp.Expr]:
    """Coefficients of ``expr`` as a polynomial in (sin, cos, speeds), in the basis the paper
    uses: ``keep`` is the function whose even powers stay (``cos`` for (31), (33): numerators
    linear in ``sin``; ``sin`` for (32)), the other is reduced with ``sin^2 + cos^2 = 1``."""
    e = sp.expand(sp.expand_trig(expr)).xreplace({_s: _S, _c: _C})
    odd, even = (_S, _C) if keep == "cos" else (_C, _S)
    e = sp.expand(
        e.replace(
            lambda x: x.is_Pow and x.base == odd and x.exp.is_Integer and x.exp >= 2,
            lambda x: odd ** (x.exp % 2) * (1 - even**2) ** (x.exp // 2),
        )
    )
    poly = sp.Poly(e, _S, _C, *dv.SPEEDS)
    return {m: poly.coeff_monomial(m) for m in poly.monoms()}


@dataclass(frozen=True)
class DerivedAutonomous:
    """A derived acceleration at zero torque, normalised like the paper's (31)-(33)."""

    denominator_constant: sp.Expr
    numerator: Mapping[Monomial, sp.Expr]


@functools.lru_cache(maxsize=1)
def derived_autonomous() -> Mapping[int, DerivedAutonomous]:
    """(31)-(33) from the derivation: ``u_dot = M^-1 f`` at zero torque and ``I_1 = I_2``, each
    fraction divided through by its denominator's ``trig^2`` coefficient."""
    acc = dv.accelerations().xreplace({dv.tau_L: 0, dv.tau_R: 0, **_PAPER_BODY})
    out: dict[int, DerivedAutonomous] = {}
    for eq, expr in zip(AUTONOMOUS, acc, strict=True):
        num, den = sp.fraction(sp.together(expr))
        den_terms = _trig_terms(den, eq.denominator_trig)
        square: Monomial = (2, 0, 0, 0, 0) if eq.denominator_trig == "sin" else (0, 2, 0, 0, 0)
        constant: Monomial = (0, 0, 0, 0, 0)
        if set(den_terms) != {square, constant}:
            raise AssertionError(f"({eq.number}): denominator is not {eq.denominator_trig}^2 + D")
        lead = den_terms[square]
        out[eq.number] = DerivedAutonomous(
            denominator_constant=sp.factor(sp.cancel(den_terms[constant] / lead)),
            numerator={
                m: sp.factor(sp.cancel(c / lead))
                for m, c in _trig_terms(num, eq.denominator_trig).items()
            },
        )
    return out


Verdict = Literal["agrees", "differs", "missing in paper", "not in derivation"]


def _printed_tolerance(printed: str) -> float:
    """Half a unit of the last printed digit; integers printed without a point are exact."""
    exponent = Decimal(printed).as_tuple().exponent
    if not isinstance(exponent, int) or exponent >= 0:
        return 0.0
    return 0.5 * 10.0**exponent


@dataclass(frozen=True)
class CoefficientRow:
    """One printed number of (31)-(33) (or a derived term the paper lacks)."""

    equation: int
    term: str
    printed: str | None  # as printed; None where the paper has no such term
    closed_form: sp.Expr  # derived, I_1 = I_2; 0 where the derivation has no such term
    derived: float  # closed_form at the parameters of the table

    @property
    def printed_value(self) -> float:
        return 0.0 if self.printed is None else float(self.printed)

    @property
    def relative_difference(self) -> float:
        """``(printed - derived) / |derived|``; ``inf`` if the derivation has no such term, and
        ``-1`` or ``+1`` for a derived term the paper lacks."""
        if self.derived == 0.0:
            return math.inf
        return (self.printed_value - self.derived) / abs(self.derived)

    @property
    def verdict(self) -> Verdict:
        if self.printed is None:
            return "missing in paper"
        if self.closed_form == 0:
            return "not in derivation"
        # Exact printed integers are compared to rounding error, printed decimals to half a unit
        # of their last digit.
        tolerance = max(_printed_tolerance(self.printed), 1e-12 * abs(self.derived))
        return "agrees" if abs(self.printed_value - self.derived) <= tolerance else "differs"


def _term_label(mono: Monomial) -> str:
    parts = [
        name if k == 1 else f"{name}^{k}"
        for name, k in zip(_MONOMIAL_FACTORS, mono, strict=True)
        if k
    ]
    return " ".join(parts) if parts else "1"


def _evaluate(expr: sp.Expr, p: Parameters) -> float:
    values = dict(zip(dv.PARAMETER_SYMBOLS, astuple(p), strict=True))
    return float(sp.sympify(expr).xreplace(values))


def coefficient_table(p: Parameters = TABLE1) -> tuple[CoefficientRow, ...]:
    """Every printed number of (31)-(33) with the derived value at ``p`` (Table 1 by default),
    followed by any derived term the paper does not print."""
    derived = derived_autonomous()
    rows: list[CoefficientRow] = []
    for eq in AUTONOMOUS:
        d = derived[eq.number]
        trig = f"{eq.denominator_trig}(phi)^2"
        rows.append(
            CoefficientRow(
                eq.number,
                f"denominator constant D in {trig} + D",
                eq.denominator_constant,
                d.denominator_constant,
                _evaluate(d.denominator_constant, p),
            )
        )
        printed = dict(eq.numerator)
        for mono, value in eq.numerator:
            closed = d.numerator.get(mono, sp.S.Zero)
            rows.append(
                CoefficientRow(eq.number, _term_label(mono), value, closed, _evaluate(closed, p))
            )
        for mono, closed in d.numerator.items():
            if mono not in printed:
                rows.append(
                    CoefficientRow(eq.number, _term_label(mono), None, closed, _evaluate(closed, p))
                )
    return tuple(rows)


@dataclass(frozen=True)
class Reading:
    """A way the paper might have arrived at a printed number, evaluated from the derivation."""

    description: str
    coefficient: float  # the printed number's value under this reading
    #: The printed number is ``coefficient`` rounded to its printed digits.
    reproduces: bool
    #: Every parameter the reading uses still rounds to its Table-1 print.
    parameters_as_printed: bool
    #: Other printed numbers of (31)-(33) that agree under the derivation but would not under this
    #: reading.
    breaks: tuple[str, ...] = ()

    @property
    def consistent(self) -> bool:
        return self.reproduces and self.parameters_as_printed and not self.breaks


def _row_key(row: CoefficientRow) -> str:
    # Equal prints within one equation (the two 0.564 of (31)) share a closed form, so they
    # agree or break together and may share a key.
    return f"({row.equation}) {row.printed}"


def _agreeing_elsewhere(p: Parameters, exclude: CoefficientRow) -> set[str]:
    return {
        _row_key(r)
        for r in coefficient_table(p)
        if r.verdict == "agrees" and (r.equation, r.term) != (exclude.equation, exclude.term)
    }


def _reproduces(row: CoefficientRow, value: float) -> bool:
    printed = row.printed or "0"
    tolerance = max(_printed_tolerance(printed), 1e-12 * abs(value))
    return abs(float(printed) - value) <= tolerance


def single_parameter_readings(row: CoefficientRow) -> tuple[Reading, ...]:
    """For each Table-1 parameter in ``row``'s closed form: the value that makes the derivation
    give the printed number exactly, whether Table 1's print of that parameter rounds from it, and
    which other printed numbers that value would break."""
    if row.printed is None:
        return ()
    base = _agreeing_elsewhere(TABLE1, row)
    readings: list[Reading] = []
    for sym in sorted(row.closed_form.free_symbols, key=lambda s: s.name):
        table_value = getattr(TABLE1, sym.name)
        others = {s: getattr(TABLE1, s.name) for s in dv.PARAMETER_SYMBOLS if s != sym}
        equation = sp.Eq(row.closed_form.xreplace(others), sp.Rational(row.printed))
        roots = [complex(r) for r in sp.solve(equation, sym)]
        real = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
        if not real:
            continue
        value = min(real, key=lambda v: abs(v - table_value))
        decimals = TABLE1_DECIMALS[sym.name]
        changed = TABLE1.replace(**{sym.name: value})
        readings.append(
            Reading(
                description=f"{sym.name} = {value:.6g} instead of {table_value:g}",
                coefficient=_evaluate(row.closed_form, changed),
                reproduces=_reproduces(row, _evaluate(row.closed_form, changed)),
                parameters_as_printed=round(value, decimals) == round(table_value, decimals),
                breaks=tuple(sorted(base - _agreeing_elsewhere(changed, row))),
            )
        )
    return tuple(readings)


def yaw_inertia_readings() -> tuple[Reading, ...]:
    """The (32) denominator constant ``J_0 / (m_B d^2)`` with the upright yaw inertia ``J_0`` built
    from subsets of the derived kinetic energy: which contributions would give the print?"""
    row = next(r for r in coefficient_table() if r.equation == 32 and r.term.startswith("denom"))
    parts = dict(dv.kane().kinetic_energy_parts)
    upright = {dv.phi: 0, **_PAPER_BODY}

    def yaw_inertia(names: tuple[str, ...]) -> sp.Expr:
        energy = sp.expand(sum(parts[n] for n in names).xreplace(upright))
        return sp.expand(2 * sp.Poly(energy, *dv.SPEEDS).coeff_monomial(dv.psi_dot**2))

    normaliser = (dv.m_B * dv.d**2 + dv.I_1 - dv.I_2).xreplace(_PAPER_BODY)
    variants = {
        "all contributions (the derivation; = printed (29))": tuple(parts),
        "without the wheels' spin about the axle": tuple(
            n for n in parts if n != "wheel spin (axial inertia)"
        ),
        "without the wheels' diametral inertia": tuple(
            n for n in parts if n != "wheel tilt (diametral inertia)"
        ),
    }
    readings = []
    for description, names in variants.items():
        j0 = yaw_inertia(names)
        value = _evaluate(j0 / normaliser, TABLE1)
        readings.append(
            Reading(
                description=f"{description}: J_0 = {sp.sstr(sp.factor(j0))}",
                coefficient=value,
                reproduces=_reproduces(row, value),
                parameters_as_printed=True,
            )
        )
    return tuple(readings)


# ---------------------------------------------------------------------------------------------
# Eqs. (28)-(30) against the derived generalized equations, term by term

_TERM_GENERATORS = (*dv.ACCELERATIONS, *dv.SPEEDS, dv.tau_L, dv.tau_R)


def _terms(expr: sp.Expr) -> dict[sp.Expr, sp.Expr]:
    poly = sp.Poly(sp.expand(expr), *_TERM_GENERATORS)
    return {
        sp.Mul(*(x**k for x, k in zip(_TERM_GENERATORS, m, strict=True))): dv.trig_canonical(
            poly.coeff_monomial(m)
        )
        for m in poly.monoms()
    }


@dataclass(frozen=True)
class TermRow:
    """One term of (28), (29) or (30): its coefficient as printed and as derived."""

    equation: int
    term: sp.Expr  # product of accelerations, speeds and torques (1: the gravity term)
    printed: sp.Expr  # 0 where the paper has no such term
    derived: sp.Expr  # I_1 = I_2, the paper's body
    derived_general: sp.Expr  # any I_1

    @property
    def verdict(self) -> Verdict:
        if self.printed == 0:
            return "missing in paper"
        if self.derived == 0:
            return "not in derivation"
        return "agrees" if dv.trig_canonical(self.printed - self.derived) == 0 else "differs"


@functools.lru_cache(maxsize=1)
def term_table() -> tuple[TermRow, ...]:
    """(28)-(30) (torques per ``TORQUE_READING``) against Kane's ``F_r + F_r*``, r = 1, 2, 3."""
    rows: list[TermRow] = []
    for number, derived in zip((28, 29, 30), dv.kane().generalized, strict=True):
        printed = _terms(PRINTED_EQUATIONS[number].xreplace(TORQUE_READING))
        general = _terms(derived)
        body = _terms(derived.xreplace(_PAPER_BODY))
        for term in sorted(set(printed) | set(general), key=sp.default_sort_key):
            rows.append(
                TermRow(
                    number,
                    term,
                    printed.get(term, sp.S.Zero),
                    body.get(term, sp.S.Zero),
                    general.get(term, sp.S.Zero),
                )
            )
    return tuple(rows)


# ---------------------------------------------------------------------------------------------
# README rendering


def _code(expr: object) -> str:
    return f"`{sp.sstr(expr)}`"


def _judge(reading: Reading) -> str:
    if not reading.reproduces:
        return "does not round to the print"
    if reading.consistent:
        return "keeps every other agreeing printed number, and Table 1 rounds from it"
    problems = [] if reading.parameters_as_printed else ["Table 1 does not round from it"]
    if reading.breaks:
        problems.append("breaks " + ", ".join(reading.breaks))
    return "reproduces it, but " + "; ".join(problems)


def comparison_markdown() -> str:
    """Both comparison tables, with the readings tried for each printed number that differs."""
    lines = [
        "### Eqs. (28)-(30), term by term",
        "",
        "Printed (torques read as `alpha_3 = tau_R`, `beta_3 = tau_L`) against the derived "
        "Kane's equations `F_r + F_r* = 0` for a body with `I_1 = I_2`, as the paper's is.",
        "",
        "| eq. | term | printed coefficient | derived coefficient | verdict | derived, any `I_1` |",
        "|---|---|---|---|---|---|",
    ]
    for t in term_table():
        general = (
            ""
            if dv.trig_canonical(t.derived_general - t.derived) == 0
            else _code(t.derived_general)
        )
        lines.append(
            f"| ({t.equation}) | {_code(t.term)} | {_code(t.printed)} | {_code(t.derived)} "
            f"| {t.verdict} | {general} |"
        )
    lines += [
        "",
        "### Printed numbers of the autonomous model (31)-(33)",
        "",
        "Derived: our equations at zero torque and `I_1 = I_2`, denominators normalised to "
        "`cos(phi)^2 + D` or `sin(phi)^2 + D` as printed, evaluated at Table 1. "
        "A printed decimal agrees if it is the derived value rounded to its printed digits.",
        "",
        "| eq. | term | printed | derived | closed form | relative difference | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    differing: list[CoefficientRow] = []
    for r in coefficient_table():
        rel = "-" if r.printed is None else f"{r.relative_difference:+.2e}"
        lines.append(
            f"| ({r.equation}) | {r.term} | {r.printed if r.printed is not None else '-'} "
            f"| {r.derived:.6g} | {_code(r.closed_form)} | {rel} | {r.verdict} |"
        )
        if r.verdict == "differs":
            differing.append(r)
    for r in differing:
        lines += ["", f"Readings tried for ({r.equation}) {r.term} = {r.printed}:", ""]
        readings = list(single_parameter_readings(r))
        if r.equation == 32:
            readings += yaw_inertia_readings()
        for reading in readings:
            lines.append(f"- {reading.description}: {reading.coefficient:.6g}, {_judge(reading)}")
    return "\n".join(lines) + "\n"


if set(TABLE1_DECIMALS) | {"I_1"} != {f.name for f in fields(Parameters)}:
    raise ImportError("TABLE1_DECIMALS must cover every Table-1 parameter (all but I_1)")

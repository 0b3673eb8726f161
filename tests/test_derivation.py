"""The symbolic derivation against itself, against ``physics`` and against the paper.

* Kane's method (``derivation.kane``) and Lagrange's equations with multipliers
  (``derivation.lagrange``) give the same accelerations;
* ``physics.accelerations`` and ``physics.energy`` are the derived ones;
* the derived equations conserve energy (motor power aside), the printed (28)-(30) do not;
* every printed number of (31)-(33) is checked against the value the derivation gives.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import astuple
from decimal import Decimal

import numpy as np
import pytest
import sympy as sp
from kane_form import assert_kane_form
from scipy.integrate import solve_ivp
from scipy.integrate._ivp.ivp import OdeResult

from twip_fmu.analysis import derivation as dv
from twip_fmu.model import physics
from twip_fmu.model.physics import TABLE1, Parameters
from twip_fmu.paper import claims as paper

Speeds = tuple[float, float, float]
AccelerationFn = Callable[[float, Speeds], tuple[float, float, float]]

N_RANDOM = 60


_PAPER_BODY = {dv.I_1: dv.I_2}


def _random_parameters(rng: np.random.Generator) -> Parameters:
    """Table 1 with every value scaled independently by 0.5..2 (so ``I_1 != I_2``)."""
    scaled = {s.name: getattr(TABLE1, s.name) * rng.uniform(0.5, 2.0) for s in dv.PARAMETER_SYMBOLS}
    return TABLE1.replace(**scaled)


def _half_unit(printed: str) -> float:
    """Half a unit in the last printed digit: how far a correctly rounded print can be off."""
    exponent = Decimal(printed).as_tuple().exponent
    assert isinstance(exponent, int)
    return 0.5 * 10.0**exponent


def _random_cases(
    seed: int,
) -> Iterator[tuple[Parameters, float, float, Speeds, tuple[float, float]]]:
    rng = np.random.default_rng(seed)
    for _ in range(N_RANDOM):
        p = _random_parameters(rng)
        assert p.I_1 != p.I_2
        psi = rng.uniform(-math.pi, math.pi)
        phi = rng.uniform(-1.4, 1.4)
        speeds = (rng.normal(0, 1.0), rng.normal(0, 2.0), rng.normal(0, 2.0))
        torques = (rng.normal(0, 3.0), rng.normal(0, 3.0))
        yield p, psi, phi, speeds, torques


def _assert_close(actual: tuple[float, ...], expected: tuple[float, ...], rtol: float) -> None:
    """Relative to the size of the whole vector, so a component near zero is not over-judged."""
    a, e = np.asarray(actual), np.asarray(expected)
    scale = max(float(np.max(np.abs(e))), 1e-300)
    assert float(np.max(np.abs(a - e))) <= rtol * scale, (actual, expected)


def _motor_power() -> sp.Expr:
    """Power of the motors: each torque times its wheel's rate relative to the body."""
    theta_L_dot = (dv.x_dot - dv.L * dv.psi_dot) / dv.R
    theta_R_dot = (dv.x_dot + dv.L * dv.psi_dot) / dv.R
    return dv.tau_L * (theta_L_dot - dv.phi_dot) + dv.tau_R * (theta_R_dot - dv.phi_dot)


def _energy_rate(mass: sp.Matrix, forcing: sp.Matrix, paper_body: bool = False) -> sp.Expr:
    """``dE/dt`` along ``mass * u_dot = forcing`` for the derived ``E = u^T M u / 2 + V(phi)``.

    With ``dE/du = M u`` (checked separately, also for the printed ``mass``),
    ``dE/dt = dE/dphi phi_dot + u^T forcing``. ``paper_body``: the energy of a body with
    ``I_1 = I_2``, as the paper's.
    """
    u = sp.Matrix(dv.SPEEDS)
    energy = dv.kane().energy.xreplace(_PAPER_BODY if paper_body else {})
    return dv.trig_canonical(sp.diff(energy, dv.phi) * dv.phi_dot + (u.T * forcing)[0])


def _printed_form() -> tuple[sp.Matrix, sp.Matrix]:
    eqs = sp.Matrix(
        [paper.PRINTED_EQUATIONS[n].xreplace(paper.TORQUE_READING) for n in (28, 29, 30)]
    )
    mass = (-eqs.jacobian(dv.ACCELERATIONS)).applyfunc(dv.trig_canonical)
    forcing = eqs.xreplace(dict.fromkeys(dv.ACCELERATIONS, 0)).applyfunc(dv.trig_canonical)
    return mass, forcing


# --- the derivation is self-consistent ------------------------------------------------------


def test_kane_equations_are_in_the_stated_form() -> None:
    eom = dv.kane()
    allowed = {*dv.PARAMETER_SYMBOLS, dv.tau_L, dv.tau_R, dv.phi, *dv.SPEEDS, *dv.ACCELERATIONS}
    assert_kane_form(eom, allowed, {*dv.PARAMETER_SYMBOLS, dv.phi})
    assert (eom.mass_matrix - eom.mass_matrix.T).applyfunc(dv.trig_canonical) == sp.zeros(3, 3)


def test_energy_is_the_quadratic_form_of_the_mass_matrix() -> None:
    eom = dv.kane()
    gradient = sp.Matrix([sp.diff(eom.energy, u) for u in dv.SPEEDS])
    expected = eom.mass_matrix * sp.Matrix(dv.SPEEDS)
    assert (gradient - expected).applyfunc(dv.trig_canonical) == sp.zeros(3, 1)
    kinetic = sum(v for _, v in eom.kinetic_energy_parts)
    assert (
        dv.trig_canonical(eom.energy.xreplace(dict.fromkeys(dv.SPEEDS, 0)) - (eom.energy - kinetic))
        == 0
    )


def test_derived_equations_conserve_energy_up_to_motor_power() -> None:
    eom = dv.kane()
    rate = _energy_rate(sp.Matrix(eom.mass_matrix), sp.Matrix(eom.forcing))
    assert dv.trig_canonical(rate - _motor_power()) == 0


def test_kane_matches_lagrange_with_multipliers() -> None:
    for p, psi, phi, speeds, torques in _random_cases(seed=1):
        kane = dv.kane_accelerations(p, phi, speeds, torques)
        lagrange = dv.lagrange_accelerations(p, psi, phi, speeds, torques)
        _assert_close(lagrange, kane, rtol=1e-12)


# --- physics.py is the derived model ----------------------------------------------------------


def test_physics_accelerations_are_the_derived_ones() -> None:
    for p, _, phi, speeds, torques in _random_cases(seed=2):
        k = physics.Coefficients.of(p)
        numeric = physics.accelerations(k, phi, *speeds, *torques)
        _assert_close(numeric, dv.kane_accelerations(p, phi, speeds, torques), rtol=1e-12)


def test_physics_energy_is_the_derived_energy() -> None:
    for p, psi, phi, speeds, _ in _random_cases(seed=3):
        y = (0.3, psi, phi, *speeds, 1.0, -2.0)
        numeric = physics.energy(physics.Coefficients.of(p), y)
        derived = dv.derived_energy(p, phi, speeds)
        assert numeric == pytest.approx(derived, rel=1e-12, abs=1e-12)


# --- eqs. (28)-(30) term by term --------------------------------------------------------------


def test_printed_generalized_equations_miss_exactly_one_term() -> None:
    rows = paper.term_table()
    findings = {(r.equation, r.term, r.verdict) for r in rows if r.verdict != "agrees"}
    assert findings == {(29, dv.x_dot * dv.psi_dot, "missing in paper")}
    # With the missing term added, the printed equations are the derived ones (for I_1 = I_2).
    for number, derived in zip((28, 29, 30), dv.kane().generalized, strict=True):
        missing = sum(
            r.derived * r.term for r in rows if r.equation == number and r.verdict != "agrees"
        )
        printed = paper.PRINTED_EQUATIONS[number].xreplace(paper.TORQUE_READING)
        body = derived.xreplace(_PAPER_BODY)
        assert dv.trig_canonical(printed + missing - body) == 0


def test_printed_equations_have_the_derived_mass_matrix() -> None:
    mass, _ = _printed_form()
    derived = dv.kane().mass_matrix.xreplace(_PAPER_BODY)
    assert (mass - derived).applyfunc(dv.trig_canonical) == sp.zeros(3, 3)


def test_printed_equations_create_energy_when_moving_turning_and_tilted() -> None:
    """The printed (29) lacks a gyroscopic term, so its energy rate is that term's power."""
    mass, forcing = _printed_form()
    rate = dv.trig_canonical(_energy_rate(mass, forcing, paper_body=True) - _motor_power())
    missing = [r for r in paper.term_table() if r.verdict == "missing in paper"]
    # The psi equation's missing force, times psi_dot, is the power the printed model creates.
    expected = -sum(r.derived * r.term * dv.psi_dot for r in missing if r.equation == 29)
    assert dv.trig_canonical(rate - expected) == 0
    assert rate != 0


def _run(
    accelerations: AccelerationFn,
    phi0: float,
    speeds: Speeds,
    t_end: float,
    power: Callable[[float, Speeds], float] | None = None,
    events: Callable[[float, np.ndarray], float] | None = None,
) -> OdeResult:
    """Integrate ``(x, psi, phi, x_dot, psi_dot, phi_dot)`` (plus, given ``power``, the work it
    does as a seventh state) with DOP853 at ``rtol = 1e-12``."""

    def rhs(_: float, y: np.ndarray) -> list[float]:
        phi, u = float(y[2]), (float(y[3]), float(y[4]), float(y[5]))
        out = [u[0], u[1], u[2], *accelerations(phi, u)]
        return [*out, power(phi, u)] if power is not None else out

    y0 = [0.0, 0.0, phi0, *speeds] + ([0.0] if power is not None else [])
    return solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-12, atol=1e-12, events=events)


def test_energy_drift_ours_vs_printed_on_a_moving_turning_tilted_run() -> None:
    k = physics.Coefficients.of(TABLE1)
    phi0, speeds = 0.3, (0.2, 1.0, -0.5)

    def energies(sol: OdeResult) -> np.ndarray:
        return np.array([physics.energy(k, (*y[:6], 0.0, 0.0)) for y in sol.y.T])

    mass, forcing = _printed_form()
    created_power = dv.trig_canonical(_energy_rate(mass, forcing, True) - _motor_power())
    created = sp.lambdify((*dv.PARAMETER_SYMBOLS, dv.phi, *dv.SPEEDS), created_power, "math")
    params = astuple(TABLE1)

    ours = _run(lambda phi, u: dv.kane_accelerations(TABLE1, phi, u), phi0, speeds, 2.0)
    printed = _run(
        lambda phi, u: paper.printed_accelerations(TABLE1, phi, u),
        phi0,
        speeds,
        2.0,
        power=lambda phi, u: float(created(*params, phi, *u)),
    )
    assert ours.success and printed.success
    # The run does move, turn and tilt throughout (else it would test nothing).
    assert np.all(np.abs(ours.y[4]) > 0.3) and np.ptp(ours.y[2]) > 1.0 and ours.y[0, -1] > 0.1

    e_ours, e_printed = energies(ours), energies(printed)
    e0 = abs(e_ours[0])
    assert float(np.max(np.abs(e_ours - e_ours[0]))) <= 1e-9 * e0
    assert float(np.max(np.abs(e_printed - e_printed[0]))) >= 1e-3 * e0
    # The printed model's energy change is exactly the work of the term it misses.
    assert float(np.max(np.abs(e_printed - e_printed[0] - printed.y[6]))) <= 1e-9 * e0


# --- printed numbers of (31)-(33) -------------------------------------------------------------


def _row(rows: tuple[paper.CoefficientRow, ...], equation: int, term: str) -> paper.CoefficientRow:
    return next(r for r in rows if r.equation == equation and r.term.startswith(term))


def test_every_printed_number_is_in_the_table() -> None:
    printed = sorted(
        value
        for eq in paper.AUTONOMOUS
        for value in (eq.denominator_constant, *(v for _, v in eq.numerator))
    )
    table = sorted(r.printed for r in paper.coefficient_table() if r.printed is not None)
    assert table == printed


def test_the_table_is_the_derived_model() -> None:
    """Rebuilt from the table's derived closed forms, (31)-(33) are the Kane accelerations."""
    rng = np.random.default_rng(4)
    derived = paper.derived_autonomous()
    for _ in range(20):
        p = _random_parameters(rng)
        p = p.replace(I_1=p.I_2)
        values = dict(zip(dv.PARAMETER_SYMBOLS, astuple(p), strict=True))
        phi = rng.uniform(-1.4, 1.4)
        speeds = (rng.normal(), rng.normal(), rng.normal())
        rebuilt = []
        for eq in paper.AUTONOMOUS:
            d = derived[eq.number]
            factors = (math.sin(phi), math.cos(phi), *speeds)
            num = sum(
                float(c.xreplace(values)) * math.prod(f**n for f, n in zip(factors, m, strict=True))
                for m, c in d.numerator.items()
            )
            trig = math.cos(phi) if eq.denominator_trig == "cos" else math.sin(phi)
            rebuilt.append(num / (trig**2 + float(d.denominator_constant.xreplace(values))))
        _assert_close(tuple(rebuilt), dv.kane_accelerations(p, phi, speeds), rtol=1e-12)


def test_printed_numbers_agree_or_differ_as_documented() -> None:
    rows = paper.coefficient_table()
    not_agreeing = {
        (r.equation, r.term.split(" in ")[0], r.verdict) for r in rows if r.verdict != "agrees"
    }
    assert not_agreeing == {
        (32, "denominator constant D", "differs"),
        (33, "sin(phi)", "differs"),
        (32, "sin(phi) x_dot psi_dot", "missing in paper"),
    }
    for r in rows:
        if r.printed is None:
            assert r.closed_form != 0
            continue
        error = abs(float(r.printed) - r.derived)
        if r.verdict == "agrees":
            # A printed decimal is the derived value correctly rounded; a printed integer is exact.
            assert error <= (_half_unit(r.printed) if "." in r.printed else 1e-12)
        else:
            assert error > _half_unit(r.printed)


def test_differing_numbers_are_the_physics_groups() -> None:
    """The two printed numbers that differ, computed a second way (physics.Coefficients)."""
    k = physics.Coefficients.of(TABLE1)
    rows = paper.coefficient_table()
    yaw = _row(rows, 32, "denominator")
    gravity = _row(rows, 33, "sin(phi)")
    assert yaw.derived == pytest.approx(k.J_0 / k.K, rel=1e-12)
    assert gravity.derived == pytest.approx(-k.m_t * k.m_gd / k.m_d**2, rel=1e-12)
    missing = _row(rows, 32, "sin(phi) x_dot psi_dot")
    assert missing.derived == pytest.approx(-k.m_d / k.K, rel=1e-12)
    # Neither print is the derived value rounded to its digits.
    for row in (yaw, gravity):
        assert row.printed is not None
        assert abs(float(row.printed) - row.derived) > _half_unit(row.printed)


def test_readings_of_the_yaw_constant() -> None:
    """No reading reproduces 0.987: not the derivation's 3 L^2 (= printed (29)), not 2 L^2."""
    readings = paper.yaw_inertia_readings()
    assert readings[0].description.startswith("all contributions")
    assert readings[0].coefficient == pytest.approx(
        _row(paper.coefficient_table(), 32, "denom").derived
    )
    assert not any(r.reproduces for r in readings)
    row = _row(paper.coefficient_table(), 32, "denominator")
    assert not any(r.consistent for r in paper.single_parameter_readings(row))


def test_readings_of_the_gravity_coefficient() -> None:
    """50.154 follows from the derivation with g or m_W nudged within Table 1's rounding."""
    row = _row(paper.coefficient_table(), 33, "sin(phi)")
    readings = paper.single_parameter_readings(row)
    assert all(r.reproduces for r in readings)
    consistent = {r.description.split(" = ")[0] for r in readings if r.consistent}
    assert consistent == {"g", "m_W"}


def test_comparison_markdown_renders_both_tables() -> None:
    text = paper.comparison_markdown()
    assert text.count("| eq. |") == 2
    rows = [line for line in text.splitlines() if line.startswith("| (")]
    assert len(rows) == len(paper.term_table()) + len(paper.coefficient_table())
    assert "missing in paper" in text and "differs" in text


# --- the reported simulation ------------------------------------------------------------------


@pytest.mark.parametrize("reported", [r for r in paper.REPORTED if r.model == "Kane"])
def test_reported_fall(reported: paper.ReportedResult) -> None:
    """From rest at +/-1e-4 rad the derived model falls in about the reported 2.1 s, the robot
    moving opposite to the fall, but only about half the reported 0.4 m: with zero torque and
    no yaw, (28) conserves m_t x_dot + m_B d cos(phi) phi_dot, so |x| <= m_B d / m_t."""

    def horizontal(_: float, y: np.ndarray) -> float:
        return abs(float(y[2])) - math.pi / 2

    horizontal.terminal = True  # type: ignore[attr-defined]
    sol = _run(
        lambda phi, u: dv.kane_accelerations(TABLE1, phi, u),
        reported.initial_tilt,
        (0.0, 0.0, 0.0),
        5.0,
        events=horizontal,
    )
    fall_time = float(sol.t_events[0][0])
    x = float(sol.y_events[0][0][0])
    assert fall_time == pytest.approx(reported.fall_time, abs=0.1)
    assert math.copysign(1.0, x) == reported.direction
    k = physics.Coefficients.of(TABLE1)
    bound = k.m_d / k.m_t * (1.0 - math.sin(abs(reported.initial_tilt)))
    assert abs(x) == pytest.approx(bound, rel=1e-9)
    assert abs(x) < 0.6 * reported.distance

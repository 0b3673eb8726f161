"""Physics invariants of the pure model: the upright linearisation and the solver on its own."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from twip_fmu.analysis import derivation as dv
from twip_fmu.analysis.reference import initial_state, simulate_reference
from twip_fmu.model.integrator import Dop853
from twip_fmu.model.physics import STATE_NAMES, TABLE1, Coefficients, derivatives


def numeric_jacobian(p: object = TABLE1, h: float = 1e-6) -> np.ndarray:
    k = Coefficients.of(p)  # type: ignore[arg-type]
    n = len(STATE_NAMES)
    jac = np.zeros((n, n))
    for j in range(n):
        e = [0.0] * n
        e[j] = h
        plus = derivatives(k, tuple(e), 0.0, 0.0)  # type: ignore[arg-type]
        e[j] = -h
        minus = derivatives(k, tuple(e), 0.0, 0.0)  # type: ignore[arg-type]
        jac[:, j] = (np.array(plus) - np.array(minus)) / (2 * h)
    return jac


def test_upright_linearisation_has_one_unstable_eigenvalue() -> None:
    """Finite differences of physics.derivatives against the derivation's d(phi_ddot)/d(phi)."""
    acc = dv.accelerations()
    at_rest = {dv.phi: 0, **dict.fromkeys(dv.SPEEDS, 0), dv.tau_L: 0, dv.tau_R: 0}
    # Upright, phi_ddot depends on phi only through d(phi_ddot)/d(phi) (x and psi are cyclic).
    lam_squared = sp.diff(acc[2], dv.phi).subs(at_rest)
    values = {s: getattr(TABLE1, s.name) for s in dv.PARAMETER_SYMBOLS}
    lam = math.sqrt(float(lam_squared.subs(values)))
    k = Coefficients.of(TABLE1)
    assert lam**2 == pytest.approx(k.m_gd * k.m_t / (k.m_t * k.J_3 - k.m_d**2), rel=1e-12)
    eigenvalues = np.linalg.eigvals(numeric_jacobian())
    real = np.sort(eigenvalues.real)
    assert real[-1] == pytest.approx(lam, rel=1e-6)  # the fall's growth rate, ~5.16 1/s
    assert real[0] == pytest.approx(-lam, rel=1e-6)
    assert np.allclose(real[1:-1], 0.0, atol=1e-6)  # x, psi, their rates, X, Y: marginal
    assert np.allclose(eigenvalues.imag, 0.0, atol=1e-6)


def test_small_tilt_grows_at_the_unstable_rate() -> None:
    """phi(t) ~ phi0 cosh(lambda t) while small: the reference follows the linearisation."""
    k = Coefficients.of(TABLE1)
    lam = math.sqrt(k.m_gd * k.m_t / (k.m_t * k.J_3 - k.m_d**2))
    ref = simulate_reference(initial_state(phi=1e-6), 1.0)
    assert ref.state(1.0)["phi"] == pytest.approx(1e-6 * math.cosh(lam), rel=1e-6)


def test_solver_restarts_when_inputs_change() -> None:
    """The integrator alone: a torque change mid-run restarts from the communicated state."""
    k = Coefficients.of(TABLE1)
    y0 = initial_state(phi=0.05)
    solver = Dop853(1e-11, 1e-11)
    solver.start(0.0, y0)
    f0 = lambda y: derivatives(k, y, 0.0, 0.0)  # noqa: E731
    f1 = lambda y: derivatives(k, y, 0.3, 0.3)  # noqa: E731
    for i in range(30):
        y = solver.advance(f0, i * 0.01, (i + 1) * 0.01)
    for i in range(30, 60):
        y = solver.advance(f1, i * 0.01, (i + 1) * 0.01)
    ref = simulate_reference(y0, 0.6, torques=lambda t: (0.0, 0.0) if t < 0.3 else (0.3, 0.3))
    assert ref.t_fall is None and solver.event_time is None
    for name, value in zip(STATE_NAMES, y, strict=True):
        assert value == pytest.approx(ref.state(0.6)[name], abs=1e-9)

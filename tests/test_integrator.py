"""The generated DOP853 module: current, and step for step the method scipy implements."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import DOP853

from twip_fmu.build.codegen_dop853 import TARGET, generate
from twip_fmu.model import _dop853
from twip_fmu.model.integrator import MIN_TOLERANCE, Dop853
from twip_fmu.model.physics import TABLE1, Coefficients, derivatives


def test_generated_module_is_current() -> None:
    assert TARGET.read_text(encoding="utf-8") == generate(), (
        "run: python -m twip_fmu.build.codegen_dop853"
    )


@pytest.mark.parametrize("h", [1e-3, 0.05, 0.2])
def test_one_step_and_dense_output_equal_scipys_dop853(h: float) -> None:
    k = Coefficients.of(TABLE1)

    def f(y: tuple[float, ...]) -> tuple[float, ...]:
        return derivatives(k, y, 0.3, -0.2)  # type: ignore[arg-type]

    y0 = (0.1, 0.2, 0.3, 0.4, 0.5, -0.6, 0.7, 0.8)
    # Huge tolerances make scipy accept its first step, of exactly h.
    theirs = DOP853(
        lambda _t, y: np.array(f(tuple(y))),
        0.0,
        np.array(y0),
        1.0,
        first_step=h,
        max_step=h,
        rtol=1e3,
        atol=1e3,
    )
    theirs.step()
    assert theirs.t == h
    y1, _, stages = _dop853.step(f, y0, f(y0), h, 1e3, 1e3)
    np.testing.assert_allclose(y1, theirs.y, rtol=0, atol=1e-14)
    rows = _dop853.dense(f, y0, y1, stages, h)
    interpolant = theirs.dense_output()
    for x in (0.0, 0.25, 0.5, 0.9, 1.0):
        np.testing.assert_allclose(
            _dop853.evaluate(rows, x), interpolant(x * h), rtol=0, atol=1e-14
        )


def test_eighth_order_convergence() -> None:
    """Halving a fixed step divides the global error by about 2^8."""
    k = Coefficients.of(TABLE1)

    def f(y: tuple[float, ...]) -> tuple[float, ...]:
        return derivatives(k, y, 0.0, 0.0)  # type: ignore[arg-type]

    y0 = (0.0, 0.0, 0.8, 0.0, 0.5, 1.0, 0.0, 0.0)
    exact = Dop853(MIN_TOLERANCE, MIN_TOLERANCE)
    exact.start(0.0, y0)
    target = exact.advance(f, 0.0, 0.2)
    errors = []
    for h in (0.1, 0.05):
        y: tuple[float, ...] = y0
        for _ in range(round(0.2 / h)):
            y = _dop853.step(f, y, f(y), h, 1.0, 1.0)[0]
        errors.append(max(abs(a - b) for a, b in zip(y, target, strict=True)))
    assert math.log2(errors[0] / errors[1]) > 7.0


@pytest.mark.parametrize("landing", [False, True])
def test_a_state_decaying_to_rest_becomes_zero_not_subnormal(landing: bool) -> None:
    # y' = -40 y from 1: after 20 s the exact solution is e^-800 (1e-348), below the smallest
    # subnormal double. Each accepted step zeroes components below the smallest normal double,
    # so every node the solver steps from is 0 or normal, and it ends at exactly 0. ``landing``
    # changes the right-hand side at every 1 ms request (the RK4(3) landing step under a
    # controller); otherwise the solver steps on and answers from its dense output (its step
    # capped at 1 ms: longer steps on this stiff-ish problem hover at the absolute tolerance).
    def make() -> object:
        return lambda y: tuple(-40.0 * c for c in y)

    solver = Dop853(1e-10, 1e-10, h_max=1e-3)
    solver.start(0.0, (1.0, -0.5, 0.0))
    f = make()
    seen_small = False
    for k in range(20_000):
        if landing:
            f = make()
        y = solver.advance(f, k * 1e-3, (k + 1) * 1e-3)  # type: ignore[arg-type]
        for c in solver.y:  # the node the next step starts from
            assert c == 0.0 or abs(c) >= 2.2250738585072014e-308, (k, c)
        seen_small = seen_small or 0.0 < abs(y[0]) < 1e-250
    assert seen_small  # the run did pass through tiny normal values on its way to 0
    assert solver.y == (0.0, 0.0, 0.0) and y == (0.0, 0.0, 0.0)

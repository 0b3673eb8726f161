"""A plant driven like a controller drives it (torques changing every communication step):
accurate to the FMU's contract, and at a cost of a few evaluations per 1 ms step."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from harness import VR, Harness, time_limit
from hypothesis import given, settings
from hypothesis import strategies as st

from twip_fmu.analysis.reference import initial_state, simulate_reference
from twip_fmu.model.integrator import DEFAULT_TOLERANCE, Dop853
from twip_fmu.model.physics import (
    STATE_NAMES,
    TABLE1,
    Coefficients,
    State,
    derivatives,
    held_derivatives,
)

STATE_VRS = [VR[n] for n in STATE_NAMES]


def torques(k: int, step: float) -> tuple[float, float]:
    """A sine on each wheel, held over step ``k``; small enough that the body does not fall."""
    t = k * step
    return 0.05 * math.sin(7.0 * t), 0.08 * math.sin(5.0 * t + 1.0)


def held_reference(
    y0: State, step: float, n: int, torque_of: Callable[[int, float], tuple[float, float]]
) -> np.ndarray:
    """States at the communication points of a zero-order-hold run, one tight scipy DOP853
    integration per interval (the torques jump between intervals, never inside one)."""
    rows = [np.array(y0)]
    y = y0
    for k in range(n):
        y = tuple(float(v) for v in simulate_reference(y, step, torques=torque_of(k, step))(step))  # type: ignore[assignment]
        rows.append(np.array(y))
    return np.array(rows)


def assert_within_contract(got: np.ndarray, ref: np.ndarray) -> None:
    bound = 1e-8 * (1.0 + np.abs(ref))
    worst = np.max(np.abs(got - ref) / bound)
    assert worst <= 1.0, f"worst error is {worst:.3g} times the bound 1e-8 (1 + |reference|)"


@pytest.mark.parametrize("step", [1e-3, 0.02])
def test_driven_run_matches_a_zero_order_hold_reference(unzipped: Path, step: float) -> None:
    """Through the built FMU: every state within 1e-8 (1 + |reference|) at every point."""
    y0 = initial_state(phi=0.05, x_dot=0.3, psi_dot=0.4, phi_dot=-0.2)
    n = round(0.6 / step)
    ref = held_reference(y0, step, n, torques)
    with time_limit(60):
        fmu = Harness(unzipped, "driven")
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        fmu.fmu.setReal(STATE_VRS, list(y0))
        fmu.fmu.exitInitializationMode()
        got = [fmu.fmu.getReal(STATE_VRS)]
        for k in range(n):
            fmu.fmu.setReal([VR["tau_L"], VR["tau_R"]], list(torques(k, step)))
            fmu.fmu.doStep(k * step, step)  # fmpy raises if the status is not OK
            got.append(fmu.fmu.getReal(STATE_VRS))
        fmu.fmu.terminate()
        fmu.fmu.freeInstance()
    assert_within_contract(np.array(got), ref)


def _counting(f: Callable[[State], State], counter: list[int]) -> Callable[[State], State]:
    def counted(y: State) -> State:
        counter[0] += 1
        return f(y)

    return counted


state_values = st.tuples(
    st.floats(-1.0, 1.0),
    st.floats(-3.0, 3.0),
    st.floats(-0.4, 0.4),  # x, psi, phi
    st.floats(-1.0, 1.0),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),  # speeds
)


@settings(max_examples=8, deadline=None)
@given(start=state_values, amplitude=st.floats(0.0, 3.0), seed=st.integers(0, 2**16))
def test_solver_driven_at_1_ms_is_accurate_and_takes_five_evaluations_per_step(
    start: tuple[float, ...], amplitude: float, seed: int
) -> None:
    """A new right-hand side every 1 ms (what the slave makes when the torques change): after
    the first interval (DOP853's, which sets the step-size scale), one RK4(3) step of five
    evaluations per interval (DOP853 took thirteen), within the contract. A jump of the torques
    large enough for the RK4(3) estimate to shrink the proposed step below 1 ms hands the next
    interval to DOP853 (hypothesis found one at 2.5 N m: 58 of 59 intervals took five)."""
    rng = np.random.default_rng(seed)
    held = [tuple(amplitude * rng.uniform(-1.0, 1.0, 2)) for _ in range(60)]
    step = 1e-3
    y0: State = (*start, 0.0, 0.0)  # type: ignore[assignment]
    k = Coefficients.of(TABLE1)
    calls = [0]
    solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
    solver.start(0.0, y0)
    got = [y0]
    per_interval = []
    with time_limit(30):
        for i, (tau_L, tau_R) in enumerate(held):
            calls[0] = 0
            f = _counting(lambda y, a=tau_L, b=tau_R: derivatives(k, y, a, b), calls)
            got.append(solver.advance(f, i * step, (i + 1) * step))  # type: ignore[arg-type]
            per_interval.append(calls[0])
        ref = held_reference(y0, step, len(held), lambda i, _h: held[i])  # type: ignore[return-value]
    assert_within_contract(np.array(got), ref)
    after_first = per_interval[1:]
    five = sum(count == 5 for count in after_first)
    assert five >= 0.9 * len(after_first), f"evaluations per 1 ms interval: {after_first}"
    assert sum(after_first) <= 6.0 * len(after_first), f"per interval: {after_first}"


def test_fall_inside_a_driven_step_is_located_as_with_dop853() -> None:
    """The fall inside a low-order step hands the step to DOP853, which finds the instant."""
    step, tau = 1e-3, (0.4, 0.4)
    y0 = initial_state(phi=0.3)
    ref = simulate_reference(y0, 5.0, torques=tau)
    assert ref.t_fall is not None
    k = Coefficients.of(TABLE1)
    solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
    solver.start(0.0, y0)

    def fall(y: State) -> float:
        return abs(y[2]) - 0.5 * math.pi

    with time_limit(30):
        for i in range(round(5.0 / step)):
            # Equal torques, but a new object each step: the solver lands as if they changed.
            solver.advance(
                held_derivatives(k, *tau),
                i * step,
                (i + 1) * step,  # type: ignore[arg-type]
                fall,
            )  # type: ignore[arg-type]
            if solver.event_time is not None:
                break
    assert solver.event_time is not None
    assert abs(solver.event_time - ref.t_fall) <= 1e-9


def test_a_yaw_too_fast_for_the_low_order_estimate_is_still_integrated_accurately() -> None:
    """Upright at constant speeds, ``X`` and ``Y`` depend only on ``psi`` and ``x_dot``, which
    RK4 integrates exactly: its estimate is blind to their error. At 1e4 rad/s (10 rad per 1 ms
    step) DOP853 sets the scale, and the low-order step is not tried."""
    k = Coefficients.of(TABLE1)
    rate, speed, step = 1e4, 1.0, 1e-3
    solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
    solver.start(0.0, initial_state(psi_dot=rate, x_dot=speed))
    with time_limit(60):
        for i in range(5):
            y = solver.advance(
                held_derivatives(k, 0.0, 0.0),
                i * step,  # type: ignore[arg-type]
                (i + 1) * step,
            )
    t = 5 * step
    exact = (speed / rate * math.sin(rate * t), speed / rate * (1.0 - math.cos(rate * t)))
    for got, want in zip(y[6:], exact, strict=True):
        assert abs(got - want) <= 1e-8 * (1.0 + abs(want))

"""The plant FMU's speed-ups change no bit: its outputs are the solver's own numbers.

The FMU answers ``getReal`` of states from the dense output lazily (``_dop853.evaluate_some``
on the components asked for), hands its log queue to pythonfmu without a Python frame, and runs
an unrolled RK4(3) landing step. Each of these must give exactly what the plain computation
gives: a tilt run (through the fall) and a driven run (torques changing every step) of the
built FMU against the same solver driven step by step in this process through its public API
(``Dop853.advance``, which evaluates every component with ``_dop853.evaluate``), and the
generated functions against plain loops written here.
"""

from __future__ import annotations

import math
import random
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from harness import VR, Harness, time_limit

from twip_fmu.fmu import plant
from twip_fmu.model import _dop853
from twip_fmu.model.integrator import DEFAULT_TOLERANCE, Dop853
from twip_fmu.model.physics import (
    IGNORED_BY_RHS,
    STATE_NAMES,
    Coefficients,
    Parameters,
    State,
    held_derivatives,
)

STEP = 1e-3
STATE_VRS = [VR[n] for n in STATE_NAMES]
RECORDED = [VR["x"], VR["phi"]]
PHI = STATE_NAMES.index("phi")
Torques = Callable[[int], tuple[float, float]]


def replay(y0: State, steps: int, torques: Torques) -> list[State]:
    """The plant's step contract computed directly: a new right-hand side whenever the held
    torques change, ``advance`` over each communication step, the body at rest on the ground
    from the fall on."""
    k = Coefficients.of(Parameters())
    solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
    solver.start(0.0, y0)
    held: tuple[float, float] | None = None
    rhs = held_derivatives(k, 0.0, 0.0)
    y, fallen, states = y0, False, []
    for n in range(steps):
        t = n * STEP
        if not fallen:
            if torques(n) != held:
                held = torques(n)
                rhs = held_derivatives(k, *held)
            y = solver.advance(rhs, t, t + STEP, lambda v: abs(v[PHI]) - 0.5 * math.pi)  # type: ignore[arg-type,assignment]
            if solver.event_time is not None and solver.event_time <= t + STEP:
                fallen = True
                x, psi, phi, _, _, _, px, py = y
                y = (x, psi, math.copysign(0.5 * math.pi, phi), 0.0, 0.0, 0.0, px, py)
        states.append(y)
    return states


def fmu_run(
    unzipped: Path, phi0: float, steps: int, torques: Torques
) -> tuple[list[list[float]], list[list[float]]]:
    """The recorded pair ``x, phi`` after every step (the lazy path), and all eight states
    after every 97th step (a second read in the same step; every 89th step also reads ``E``
    first, which publishes every output)."""
    h = Harness(unzipped, logging=False)
    fmu = h.fmu
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([VR["phi"]], [phi0])
    fmu.exitInitializationMode()
    pairs, full = [], []
    for n in range(steps):
        fmu.setReal([VR["tau_L"], VR["tau_R"]], list(torques(n)))
        fmu.doStep(n * STEP, STEP)
        if n % 89 == 0:
            fmu.getReal([VR["E"]])
        pairs.append(fmu.getReal(RECORDED))
        if n % 97 == 0:
            full.append(fmu.getReal(STATE_VRS))
    fmu.terminate()
    fmu.freeInstance()
    return pairs, full


def assert_bit_for_bit(unzipped: Path, phi0: float, steps: int, torques: Torques) -> list[State]:
    """Compare the FMU's run with the replay; the replay's states."""
    with time_limit(120):
        pairs, full = fmu_run(unzipped, phi0, steps, torques)
        y0 = tuple(phi0 if i == PHI else 0.0 for i in range(len(STATE_NAMES)))
        states = replay(y0, steps, torques)  # type: ignore[arg-type]
    expected = [[y[0], y[PHI]] for y in states]
    first = next((n for n, (a, b) in enumerate(zip(pairs, expected)) if a != b), None)
    assert first is None, f"step {first}: FMU {pairs[first]!r}, solver {expected[first]!r}"
    assert full == [list(states[n]) for n in range(0, steps, 97)]
    return states


def test_a_tilt_run_through_the_fall_gives_the_solvers_numbers_bit_for_bit(
    unzipped: Path,
) -> None:
    states = assert_bit_for_bit(unzipped, 1e-4, 2300, lambda n: (0.0, 0.0))
    # The body fell within the run (at about 2.05 s): the rest on the ground was compared too.
    assert states[-1][PHI] == 0.5 * math.pi and states[1000][PHI] < 0.5


def test_a_driven_run_gives_the_solvers_numbers_bit_for_bit(unzipped: Path) -> None:
    def torques(n: int) -> tuple[float, float]:
        t = n * STEP
        return 0.2 * math.sin(7.0 * t) + 0.0005 * math.sin(5.0 * t), -0.2 * math.sin(7.0 * t)

    assert_bit_for_bit(unzipped, 0.0, 1500, torques)


def test_a_run_holding_torques_for_a_while_gives_the_solvers_numbers_bit_for_bit(
    unzipped: Path,
) -> None:
    """Held for 40 steps at a time: the dense output and the landing steps alternate."""
    assert_bit_for_bit(unzipped, 1e-3, 1200, lambda n: (0.01 * (n // 40 % 3), -0.005))


def plain_step4(
    f: Callable[[State], State], y: State, a: State, h: float, atol: float, rtol: float
) -> tuple[tuple[float, ...], float, State]:
    """The classical RK4 step and its embedded 3rd-order error norm, as loops."""
    b = f(tuple(v + 0.5 * h * d for v, d in zip(y, a, strict=True)))  # type: ignore[arg-type]
    c = f(tuple(v + 0.5 * h * d for v, d in zip(y, b, strict=True)))  # type: ignore[arg-type]
    d = f(tuple(v + h * g for v, g in zip(y, c, strict=True)))  # type: ignore[arg-type]
    p, q = h / 6.0, h / 3.0
    y_new = tuple(
        v + p * (a_ + d_) + q * (b_ + c_) for v, a_, b_, c_, d_ in zip(y, a, b, c, d, strict=True)
    )
    e = f(y_new)  # type: ignore[arg-type]
    n = 0.0
    for u, v, w, z in zip(y, y_new, d, e, strict=True):
        scale = atol + rtol * max(abs(u), abs(v))
        n += ((w - z) / scale) ** 2
    return y_new, abs(p) * math.sqrt(n / len(y)), e


@pytest.mark.parametrize("seed", range(5))
def test_the_unrolled_landing_step_equals_plain_loops(seed: int) -> None:
    rng = random.Random(seed)
    k = Coefficients.of(Parameters())
    f = held_derivatives(k, rng.uniform(-1, 1), rng.uniform(-1, 1))
    for _ in range(40):
        y: State = tuple(rng.uniform(-2, 2) for _ in STATE_NAMES)  # type: ignore[assignment]
        y = (*y[:PHI], rng.choice([0.0, -0.0, y[PHI]]), *y[PHI + 1 :])  # type: ignore[assignment]
        h = rng.choice([1e-3, 0.02, 0.1]) * rng.uniform(0.5, 1.0)
        tol = rng.choice([1e-10, 1e-6])
        assert _dop853.step4(f, y, f(y), h, tol, tol) == plain_step4(f, y, f(y), h, tol, tol)


def test_evaluate_some_equals_the_full_evaluation_for_any_components() -> None:
    rng = random.Random(7)
    for _ in range(200):
        rows = tuple(tuple(rng.uniform(-5, 5) for _ in range(8)) for _ in range(8))
        x = rng.random()
        offset = rng.randrange(20)
        picks = [offset + rng.randrange(8) for _ in range(rng.randrange(1, 10))]
        full = _dop853.evaluate(rows, x)
        assert _dop853.evaluate_some(rows, x, picks, offset) == [full[i - offset] for i in picks]


def test_the_log_queue_reaches_the_host_after_the_speed_up(unzipped: Path) -> None:
    """pythonfmu's binary drains ``_get_log_queue()`` after each call: a message logged while
    stepping still arrives, once."""
    h = Harness(unzipped)
    h.initialize()
    h.step_status(0.0, STEP)
    assert h.step_status(5.0, STEP) != 0  # a communication point that is not where it ended
    h.step_status(STEP, STEP)
    wrong = [m for m in h.errors() if "currentCommunicationPoint = 5.0" in m]
    assert len(wrong) == 1, h.messages


def test_the_right_hand_side_reads_none_of_the_ignored_states() -> None:
    """``physics.IGNORED_BY_RHS``: whatever those states hold, the derivatives are the same,
    bit for bit, so the landing step may leave their stage values uncomputed."""
    rng = random.Random(11)
    k = Coefficients.of(Parameters())
    ignored = [STATE_NAMES.index(name) for name in IGNORED_BY_RHS]
    assert tuple(ignored) == _dop853.IGNORED
    for _ in range(200):
        f = held_derivatives(k, rng.uniform(-2, 2), rng.uniform(-2, 2))
        y = [rng.uniform(-3, 3) for _ in STATE_NAMES]
        moved = list(y)
        for i in ignored:
            moved[i] = rng.choice([0.0, -1e300, 1e300, rng.uniform(-1e6, 1e6)])
        assert f(tuple(moved)) == f(tuple(y))  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", range(3))
def test_the_landing_step_that_skips_them_equals_the_full_one(seed: int) -> None:
    rng = random.Random(seed)
    k = Coefficients.of(Parameters())
    for _ in range(100):
        f = held_derivatives(k, rng.uniform(-1, 1), rng.uniform(-1, 1))
        y: State = tuple(rng.uniform(-2, 2) for _ in STATE_NAMES)  # type: ignore[assignment]
        h, tol = rng.choice([1e-3, 0.05]), rng.choice([1e-10, 1e-6])
        full = _dop853.step4(f, y, f(y), h, tol, tol)
        assert _dop853.step4_ignoring(f, y, f(y), h, tol, tol) == full


EXTREME_PARAMETERS = [
    {},
    {"m_B": 1e300},
    {"m_B": 1e-300, "m_W": 1e-300},
    {"R": 1e-300},
    {"R": 1e300},
    {"L": 1e308},
    {"d": 1e150},
    {"I_1": 1e300, "I_2": 1e-300},
    {"I_3": 1e307, "m_W": 1e300, "L": 1e10},
    {"g": 1e200, "d": 1e100},
]


@pytest.mark.parametrize("changes", EXTREME_PARAMETERS, ids=str)
def test_a_state_within_the_lazy_bound_gives_finite_outputs(changes: dict[str, float]) -> None:
    """A step publishes lazily only within ``plant._lazy_bound`` (and ``X``, ``Y`` within
    ``_XY_BOUND``): every state there, corners of the box included, must pass the check the
    eager publication makes (``plant._derived``), whatever the parameters."""
    p = Parameters().replace(**changes)
    k = Coefficients.of(p)
    b = plant._lazy_bound(p, k)
    assert b >= 0.0 and math.isfinite(b)
    if not changes:
        assert b > 1e100  # Table 1: every state a run can reach is published lazily
    if b == 0.0:  # no room (R^2 or m_B g d too large): the strict bounds let no state through
        return
    edge = b * (1.0 - 1e-15)
    xy = plant._XY_BOUND * (1.0 - 1e-15)
    rng = random.Random(3)
    for _ in range(300):
        x, psi, x_dot, psi_dot, phi_dot = (rng.choice([edge, -edge, 0.5 * edge]) for _ in range(5))
        phi = rng.choice([0.0, 0.3, -1.2, 0.5 * math.pi])
        p_x, p_y = (rng.choice([xy, -xy, 0.0]) for _ in range(2))
        y: State = (x, psi, phi, x_dot, psi_dot, phi_dot, p_x, p_y)
        assert plant._derived(p, k, y) is not None, (changes, y)


def test_evaluate_some_refuses_an_index_outside_the_rows() -> None:
    rows = tuple(tuple(float(i + j) for j in range(8)) for i in range(8))
    for picks in ([19], [20, 28], [27, 100], [20, 19]):
        with pytest.raises(IndexError):
            _dop853.evaluate_some(rows, 0.5, picks, 20)
    assert _dop853.evaluate_some(rows, 0.0, [27, 20], 20) == [7.0, 0.0]


@pytest.mark.parametrize("driven", [False, True], ids=["held", "driven"])
def test_a_read_mixing_states_and_other_variables_after_a_lazy_step(
    unzipped: Path, driven: bool
) -> None:
    """A lazy step (from the dense output, or the state the step reached) read with other
    variables among the states, or a value reference that is no variable: the same values as
    separate reads, in the order asked, and an unknown reference logged as an error."""
    names = ["phi", "E", "x", "theta_L", "psi_dot"]
    results = []
    for mixed in (True, False):
        h = Harness(unzipped)
        fmu = h.fmu
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([VR["phi"], VR["psi_dot"]], [0.05, 0.3])
        fmu.exitInitializationMode()
        got = []
        for n in range(30):
            if driven:
                fmu.setReal([VR["tau_L"], VR["tau_R"]], [0.01 * n, -0.02])
            fmu.doStep(n * STEP, STEP)
            if mixed:
                got.append(fmu.getReal([VR[name] for name in names]))
            else:
                got.append([fmu.getReal([VR[name]])[0] for name in names])
        results.append(got)
        if mixed:
            fmu.doStep(30 * STEP, STEP)
            values = fmu.getReal([VR["x"], 10_000])
            assert values[1] == 0.0 and "10000" in h.messages[-1][1], h.messages[-1:]
        fmu.terminate()
        fmu.freeInstance()
    assert results[0] == results[1]


def test_a_step_whose_outputs_overflow_is_refused_at_once_not_at_the_next_read() -> None:
    """X and Y at opposite ends of the doubles sum to 0, but the wheel angles added to X first
    overflow: the step must fail when it is taken, as a step published at once does, and leave
    the last step's outputs (found by an adversarial review: a bound on X + Y let it publish
    lazily, and the first read of a derived output failed later, with stale values)."""
    big = sys.float_info.max
    s = plant.TWIP(instance_name="overflow", resources=None, visible=False)
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.set_real([VR["R"], VR["x_dot"], VR["X"], VR["Y"]], [1e-148, 8e143, big, -big])
    s.exit_initialization_mode()
    taken = [s.do_step(0.25 * i, 0.25) for i in range(3)]
    assert taken == [True, True, False]
    assert s._failure is not None and "the outputs overflow at t = 0.75" in s._failure
    x = s.get_real([VR["x"]])[0]
    assert x == s.get_real([VR["x"], VR["E"]])[0] == pytest.approx(4e143)

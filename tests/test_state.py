"""FMU state: get/set/serialize with the solver's internals, bit-identical after a rollback."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from harness import FMI2_DISCARD, VR, Harness

OUTPUTS = [
    VR[n]
    for n in ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y", "theta_L", "theta_R", "E")
]
STEP = 1e-3


@pytest.fixture
def pair(unzipped: Path) -> Iterator[tuple[Harness, Harness]]:
    a, b = Harness(unzipped, "a"), Harness(unzipped, "b")
    yield a, b
    a.fmu.freeInstance()
    b.fmu.freeInstance()


def start(h: Harness, **values: float) -> None:
    h.fmu.setReal([VR[n] for n in values], list(values.values()))
    h.initialize()


def run(h: Harness, t0: float, n: int, torque: bool) -> list[list[float]]:
    """n steps from t0, with torques that change every step (the solver lands each step) or
    constant ones (it steps ahead and interpolates), recording every output."""
    rows = []
    for i in range(n):
        if torque:
            h.fmu.setReal([VR["tau_L"], VR["tau_R"]], [0.2 * ((i % 3) - 1), 0.1])
        h.fmu.doStep(t0 + i * STEP, STEP)
        rows.append(h.fmu.getReal(OUTPUTS))
    return rows


@pytest.mark.parametrize("torque", [False, True])
def test_step_save_step_restore_step_is_bit_identical(
    pair: tuple[Harness, Harness], torque: bool
) -> None:
    a, _ = pair
    start(a, phi=0.1, psi_dot=0.5)
    run(a, 0.0, 37, torque)
    saved = a.fmu.getFMUstate()
    first = run(a, 37 * STEP, 60, torque)
    a.fmu.setFMUstate(saved)
    again = run(a, 37 * STEP, 60, torque)
    a.fmu.freeFMUstate(saved)
    assert again == first  # exact float equality: the solver's step history came back too
    assert first[0] != first[-1]


def test_serialized_state_moves_to_a_second_instance(pair: tuple[Harness, Harness]) -> None:
    a, b = pair
    start(a, phi=-0.05, x_dot=0.3)
    run(a, 0.0, 250, torque=False)
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    expected = run(a, 250 * STEP, 80, torque=True)
    state = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(state)
    b.fmu.freeFMUstate(state)
    assert run(b, 250 * STEP, 80, torque=True) == expected
    assert b.errors() == []


def test_state_taken_before_the_fall_rolls_the_fall_back(pair: tuple[Harness, Harness]) -> None:
    a, _ = pair
    start(a, phi=0.3)
    run(a, 0.0, 100, torque=False)
    saved = a.fmu.getFMUstate()
    t = 100 * STEP
    while not a.fmu.getBoolean([VR["fallen"]])[0]:
        a.fmu.doStep(t, STEP)
        t += STEP
    a.fmu.setFMUstate(saved)
    assert a.fmu.getBoolean([VR["fallen"]]) == [False]
    assert abs(a.get("phi")) < 1.5


def test_garbage_bytes_are_refused_and_change_nothing(pair: tuple[Harness, Harness]) -> None:
    a, _ = pair
    start(a, phi=0.1)
    run(a, 0.0, 10, torque=False)
    before = a.fmu.getReal(OUTPUTS)
    state = a.fmu.deSerializeFMUstate(b"\x00 not json")
    a.fmu.setFMUstate(state)
    assert a.fmu.getReal(OUTPUTS) == before
    assert "setFMUstate rejected" in a.errors()[-1]
    assert a.step_status(10 * STEP, STEP) == FMI2_DISCARD


def test_state_of_another_layout_is_refused(pair: tuple[Harness, Harness]) -> None:
    a, _ = pair
    start(a)
    state = a.fmu.deSerializeFMUstate(b'{"format": "something-else", "values": []}')
    a.fmu.setFMUstate(state)
    assert "expected 'twip-fmu-state-1'" in a.errors()[-1]

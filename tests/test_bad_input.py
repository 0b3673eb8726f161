"""Bad input never crashes the host: it is rejected, logged with the variable and valid range.

pythonfmu maps every Python exception to fmi2Fatal, so the slave reports a rejected value by an
fmi2Error log message and refuses the next doStep with fmi2Discard (see twip_fmu/fmu/plant.py).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from harness import FMI2_DISCARD, VR, Harness

from twip_fmu.model.physics import TABLE1


@pytest.fixture
def harness(unzipped: Path) -> Iterator[Harness]:
    h = Harness(unzipped)
    yield h
    h.fmu.freeInstance()


POSITIVE = ["m_B", "m_W", "L", "R", "I_1", "I_2", "I_3", "d"]


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_bad_parameter_is_rejected_and_named(harness: Harness, name: str, value: float) -> None:
    harness.fmu.setReal([VR[name]], [value])
    assert harness.get(name) == getattr(TABLE1, name)  # nothing applied
    (message,) = harness.errors()
    assert name in message and f"0 < {name}" in message
    harness.initialize()
    assert harness.step_status(0.0, 1e-3) == FMI2_DISCARD
    assert name in harness.errors()[-1]


@pytest.mark.parametrize("value", [-9.81, math.nan, -math.inf])
def test_bad_gravity_is_rejected(harness: Harness, value: float) -> None:
    harness.fmu.setReal([VR["g"]], [value])
    assert harness.get("g") == TABLE1.g
    assert "0 <= g" in harness.errors()[0]


def test_zero_gravity_is_valid(harness: Harness) -> None:
    harness.fmu.setReal([VR["g"], VR["phi"]], [0.0, 0.2])
    harness.initialize()
    assert harness.step_status(0.0, 0.1) == 0
    assert harness.get("phi") == pytest.approx(0.2)  # no gravity, no fall
    assert harness.errors() == []


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", ["tau_L", "tau_R"])
def test_non_finite_torque_is_rejected(harness: Harness, name: str, value: float) -> None:
    harness.initialize()
    harness.fmu.setReal([VR[name]], [1.0])
    assert harness.step_status(0.0, 1e-3) == 0
    harness.fmu.setReal([VR[name]], [value])
    assert harness.get(name) == 1.0
    assert name in harness.errors()[0] and "not a finite number" in harness.errors()[0]
    assert harness.step_status(1e-3, 1e-3) == FMI2_DISCARD


def test_non_finite_initial_state_is_rejected(harness: Harness) -> None:
    harness.fmu.setReal([VR["phi_dot"]], [math.nan])
    assert harness.get("phi_dot") == 0.0
    assert "phi_dot" in harness.errors()[0]


def test_tilt_beyond_the_ground_is_rejected(harness: Harness) -> None:
    harness.fmu.setReal([VR["phi"]], [2.0])
    assert "phi" in harness.errors()[0] and "1.5708" in harness.errors()[0]


@pytest.mark.parametrize("step", [0.0, -1e-3, math.nan, math.inf, 1e300])
def test_non_positive_step_is_refused_and_changes_nothing(harness: Harness, step: float) -> None:
    harness.fmu.setReal([VR["phi"]], [0.1])
    harness.initialize()
    assert harness.step_status(0.0, step) == FMI2_DISCARD
    assert "communicationStepSize" in harness.errors()[-1]
    assert "0 < step size <= 10000 s" in harness.errors()[-1]
    assert harness.get("phi") == 0.1
    assert harness.step_status(0.0, 1e-3) == 0  # a valid step still works afterwards
    assert harness.get("phi") > 0.1


def test_step_before_initialization_is_refused(harness: Harness) -> None:
    assert harness.step_status(0.0, 1e-3) == FMI2_DISCARD
    assert "exitInitializationMode" in harness.errors()[-1]


def test_fixed_parameter_after_initialization_is_rejected(harness: Harness) -> None:
    harness.initialize()
    harness.fmu.setReal([VR["m_B"]], [20.0])
    assert harness.get("m_B") == TABLE1.m_B
    assert "m_B" in harness.errors()[-1] and "fixed parameter" in harness.errors()[-1]


def test_calculated_output_cannot_be_set(harness: Harness) -> None:
    harness.fmu.setReal([VR["E"]], [1.0])
    assert "E is a calculated output" in harness.errors()[-1]


def test_wrong_communication_point_is_refused(harness: Harness) -> None:
    harness.initialize()
    assert harness.step_status(0.5, 1e-3) == FMI2_DISCARD
    assert "last step ended at 0.0" in harness.errors()[-1]


def test_reset_clears_a_failure(harness: Harness) -> None:
    harness.fmu.setReal([VR["m_B"]], [-1.0])
    harness.initialize()
    assert harness.step_status(0.0, 1e-3) == FMI2_DISCARD
    harness.fmu.reset()
    harness.fmu.setReal([VR["phi"]], [0.05])
    harness.initialize()
    assert harness.step_status(0.0, 1e-3) == 0
    assert harness.get("m_B") == TABLE1.m_B

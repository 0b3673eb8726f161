"""Property-based abuse of the FMU through fmpy's FMU2Slave (hypothesis).

A small model of the FMI 2.0 co-simulation state machine says, for every call, whether it is
legal; the properties: the host never crashes (the test process survives), every illegal call or
value is refused with a logged error, legal values are applied, after fmi2Reset the instance
behaves as a new one, and valid zero-torque runs conserve energy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from fmpy.fmi1 import FMICallException
from harness import (
    FMI2_ERROR,
    FMI2_OK,
    VALID_STARTS,
    VR,
    Harness,
    assert_zero_torque_energy_holds,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twip_fmu.model.variables import BY_NAME, VARIABLES

SPECIAL = [0.0, -0.0, -1.0, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf]
REAL_NAMES = [v.name for v in VARIABLES if v.type == "Real"]
#: One call on the FMU: its kind ("set", "step", "setup", ...) and its arguments.
Operation = tuple[Any, ...]


def _examples(count: int) -> settings:
    """Hypothesis settings for ``count`` examples, untimed (a run builds an instance)."""
    return settings(max_examples=count, deadline=None, suppress_health_check=list(HealthCheck))


values = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(min_value=1e-3, max_value=1e3),
    st.floats(min_value=-2.0, max_value=2.0),
)
steps = st.one_of(
    st.sampled_from([0.0, -1e-3, math.nan, math.inf, 1e5, 1e-9]),
    st.floats(min_value=1e-6, max_value=0.2),
)
operations = st.lists(
    st.one_of(
        st.tuples(st.just("set"), st.sampled_from(REAL_NAMES), values),
        st.tuples(st.just("step"), steps),
        st.sampled_from([("setup",), ("enter",), ("exit",), ("terminate",), ("reset",), ("get",)]),
    ),
    max_size=25,
)


@dataclass
class Model:
    """What the FMU should do, by the FMI 2.0 state machine and the variable table."""

    phase: str = "instantiated"
    failed: bool = False
    time: float = 0.0
    values: dict[str, float] = field(
        default_factory=lambda: {v.name: float(v.start) for v in VARIABLES if v.type == "Real"}
    )

    def settable(self, name: str) -> bool:
        var = BY_NAME[name]
        if var.causality == "input":
            return self.phase != "terminated"
        if var.causality == "parameter" or var.initial == "exact":
            return self.phase in ("instantiated", "initializing")
        return False


def apply(h: Harness, model: Model, op: Operation, native: bool = False) -> None:
    """Perform ``op`` on the FMU and check it against the model.

    The native FMU returns fmi2Error from the refused call itself; the pythonfmu FMU can only
    log the error and refuse the next step (see twip_fmu/fmu/plant.py).
    """
    errors_before = len(h.errors())
    kind = op[0]
    if kind == "set":
        _, name, value = op
        legal = model.settable(name) and BY_NAME[name].check(value) is None
        status = h.status(h.fmu.setReal, [VR[name]], [value])
        if legal:
            model.values[name] = value
            assert status == FMI2_OK
            assert len(h.errors()) == errors_before, h.errors()[errors_before:]
        else:
            model.failed = True
            assert status == (FMI2_ERROR if native else FMI2_OK)
            assert len(h.errors()) == errors_before + 1
            assert name in h.errors()[-1] or "calculated output" in h.errors()[-1]
        if BY_NAME[name].causality != "output" or BY_NAME[name].initial == "exact":
            got = h.get(name)
            if model.phase in ("instantiated", "initializing"):
                assert got == model.values[name] or (
                    math.isnan(got) and math.isnan(model.values[name])
                )
    elif kind == "step":
        h_step = op[1]
        status = h.step_status(model.time, h_step)
        legal = model.phase == "stepping" and not model.failed and 0.0 < h_step <= 1e4
        if legal:
            if status == FMI2_OK:
                model.time += h_step
            else:  # a legal step may still fail on its own (a solver failure): said and latched
                assert len(h.errors()) > errors_before
                model.failed = True
        else:
            assert status != FMI2_OK
            assert len(h.errors()) > errors_before
    elif kind == "setup":
        status = h.status(h.fmu.setupExperiment, None, model.time)
        if model.phase != "instantiated":
            model.failed = True
            assert len(h.errors()) > errors_before
            # pythonfmu's setupExperiment cannot return an error; the native FMU's does.
            assert status == (FMI2_ERROR if native else FMI2_OK)
        else:
            assert status == FMI2_OK
    elif kind in ("enter", "exit"):
        call = h.fmu.enterInitializationMode if kind == "enter" else h.fmu.exitInitializationMode
        before, after = (
            ("instantiated", "initializing") if kind == "enter" else ("initializing", "stepping")
        )
        status = h.status(call)
        if model.phase == before:
            model.phase = after
        else:
            model.failed = True
            assert len(h.errors()) > errors_before
            assert status == (FMI2_ERROR if native else FMI2_OK)
    elif kind == "terminate":
        h.status(h.fmu.terminate)
        model.phase = "terminated"
    elif kind == "reset":
        assert h.status(h.fmu.reset) == FMI2_OK
        model.__init__()  # type: ignore[misc]
    elif kind == "get":
        try:
            got = h.fmu.getReal([VR[n] for n in REAL_NAMES])
        except FMICallException:
            # The native FMU refuses a read whose value would not be finite (an accepted but
            # extreme start value: E of x_dot = 1e300), with a message; never a silent inf.
            assert native and len(h.errors()) > errors_before
            assert "not finite" in h.errors()[-1], h.errors()[-1]
            return
        assert len(got) == len(REAL_NAMES)
        assert all(math.isfinite(v) for v in got), got


@dataclass(frozen=True)
class Target:
    """The FMU under test: its unzipped folder, and whether it is the native one."""

    unzipped: Path
    native: bool

    def abuse(self, h: Harness, ops: list[Operation]) -> None:
        """Every call of ``ops`` on ``h``, each checked against the state machine's model."""
        model = Model()
        for op in ops:
            apply(h, model, op, self.native)


@pytest.fixture(params=["pythonfmu", "native"])
def target(request: pytest.FixtureRequest) -> Target:
    native = request.param == "native"
    return Target(request.getfixturevalue("native_unzipped" if native else "unzipped"), native)


def fuzzed(examples: int) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """A slow property test over ``examples`` random call sequences, given as ``ops``."""

    def decorate(test: Callable[..., None]) -> Callable[..., None]:
        return pytest.mark.slow(_examples(examples)(given(ops=operations)(test)))

    return decorate


@fuzzed(400)
def test_random_call_sequences_follow_the_state_machine(
    target: Target, ops: list[Operation]
) -> None:
    with Harness(target.unzipped, "fuzz") as h:
        target.abuse(h, ops)


def reference_run(h: Harness) -> list[list[float]]:
    h.fmu.setReal([VR["phi"], VR["psi_dot"]], [0.1, 0.4])
    h.initialize()
    rows = []
    for i in range(60):
        h.fmu.setReal([VR["tau_L"]], [0.05 * (i % 2)])
        h.fmu.doStep(i * 1e-3, 1e-3)
        rows.append(h.fmu.getReal([VR[n] for n in REAL_NAMES]))
    return rows


@fuzzed(100)
def test_after_reset_the_fmu_behaves_as_new(target: Target, ops: list[Operation]) -> None:
    with Harness(target.unzipped, "fresh") as fresh:
        expected = reference_run(fresh)
    with Harness(target.unzipped, "abused") as h:
        target.abuse(h, ops)
        h.fmu.reset()
        assert reference_run(h) == expected


@_examples(100)
@given(**VALID_STARTS)
def test_valid_zero_torque_runs_conserve_energy(unzipped: Path, **starts: float) -> None:
    with Harness(unzipped, "energy") as h:
        assert_zero_torque_energy_holds(h, starts)

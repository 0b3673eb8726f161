"""An importer calling the FMU out of order gets an error status or a logged reason, no crash.

Each sequence drives fmpy's low-level ``FMU2Slave`` the way a careless importer would. It runs in
a child process (this file run as a script), so that a crash of the host would show as a bad
exit code instead of taking pytest down; the child prints what it saw as one JSON line and the
test asserts on that.

The FMU's contract (README "Bad input", twip_fmu/fmu/plant.py): a rejected call is logged as
``fmi2Error`` and the next ``doStep`` returns ``fmi2Discard`` with the reason; pythonfmu turns a
Python exception into ``fmi2Fatal``, so the slave must never raise.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.slow

OK, DISCARD, ERROR, FATAL = 0, 2, 3, 4
VR_M_B, VR_TAU_L, VR_PHI = 0, 9, 13
H = 1e-3


class Host:
    """Instances of one unzipped FMU; every call is recorded with its status and new log lines."""

    def __init__(self, unzipped: str) -> None:
        from fmpy import read_model_description
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        self.unzipped = unzipped
        self.guid = read_model_description(unzipped).guid
        self.log: list[tuple[int, str]] = []
        self.calls: list[dict[str, Any]] = []
        self.values: dict[str, Any] = {}

        def logger(_env: object, _name: bytes, status: int, _cat: bytes, message: bytes) -> None:
            self.log.append((status, message.decode()))

        self._logger = fmi2CallbackLoggerTYPE(logger)  # C keeps a pointer: keep it alive
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger

    def new(self, name: str = "twip") -> Any:
        from fmpy.fmi2 import FMU2Slave

        fmu = FMU2Slave(
            guid=self.guid, unzipDirectory=self.unzipped, modelIdentifier="TWIP", instanceName=name
        )
        fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        return fmu

    def call(self, label: str, fmu: Any, method: str, *args: Any) -> int:
        """Call ``fmu.method(*args)``; record and return its FMI status."""
        from fmpy.fmi1 import FMICallException

        seen = len(self.log)
        try:
            getattr(fmu, method)(*args)
            status = OK
        except FMICallException as error:
            status = int(error.status)
        self.calls.append(
            {
                "label": label,
                "status": status,
                "log": [m for _, m in self.log[seen:]],
                "log_status": [s for s, _ in self.log[seen:]],
            }
        )
        return status

    def new_in_initialization_mode(self, name: str = "twip") -> Any:
        """A new instance, its experiment set up, in initialization mode."""
        fmu = self.new(name)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        return fmu

    def initialize(self, fmu: Any, phi: float = 0.1) -> None:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([VR_PHI], [phi])
        fmu.exitInitializationMode()

    def reset_and_step(self, fmu: Any) -> None:
        """``fmi2Reset``, initialization again, and a step ("step after reset")."""
        self.call("reset", fmu, "reset")
        self.initialize(fmu)
        self.call("step after reset", fmu, "doStep", 0.0, H)

    def run_steps(self, fmu: Any, start: int, count: int) -> None:
        for k in range(start, start + count):
            fmu.doStep(k * H, H)

    def phi(self, fmu: Any) -> float:
        return float(fmu.getReal([VR_PHI])[0])


# -- the sequences (run in the child) ----------------------------------------------------------


def step_before_initialization(host: Host) -> None:
    fmu = host.new()
    host.call("early step", fmu, "doStep", 0.0, H)
    host.initialize(fmu)
    host.call("step after initialization", fmu, "doStep", 0.0, H)
    fmu.freeInstance()


def step_in_initialization_mode(host: Host) -> None:
    fmu = host.new_in_initialization_mode()
    host.call("step in initialization mode", fmu, "doStep", 0.0, H)
    fmu.exitInitializationMode()
    host.call("step after initialization", fmu, "doStep", 0.0, H)
    fmu.freeInstance()


def fixed_parameter_after_initialization(host: Host) -> None:
    fmu = host.new()
    host.initialize(fmu)
    host.call("set m_B in step mode", fmu, "setReal", [VR_M_B], [20.0])
    host.values["m_B"] = float(fmu.getReal([VR_M_B])[0])
    host.call("next step", fmu, "doStep", 0.0, H)
    host.call("step after that", fmu, "doStep", 0.0, H)
    fmu.freeInstance()


def negative_step(host: Host) -> None:
    fmu = host.new()
    host.initialize(fmu)
    host.call("negative step", fmu, "doStep", 0.0, -H)
    host.values["phi after refused step"] = host.phi(fmu)
    host.call("valid step", fmu, "doStep", 0.0, H)
    host.values["phi after valid step"] = host.phi(fmu)
    fmu.freeInstance()


def free_instance_mid_run(host: Host) -> None:
    """Free one instance mid-run: its sibling runs on, and new instances still work."""
    a, b = host.new("a"), host.new("b")
    host.initialize(a)
    host.initialize(b)
    host.run_steps(a, 0, 10)
    host.run_steps(b, 0, 10)
    host.call("free a mid-run", a, "freeInstance")
    host.run_steps(b, 10, 10)
    host.values["b"] = host.phi(b)
    c = host.new("c")
    host.initialize(c)
    host.run_steps(c, 0, 20)
    host.values["c"] = host.phi(c)
    # Fifty more instances freed mid-run, in every phase, each after its sibling was created.
    for i in range(50):
        d = host.new(f"d{i}")
        if i % 3:
            host.initialize(d)
            host.run_steps(d, 0, i % 5)
        d.freeInstance()
    host.run_steps(b, 20, 10)
    host.values["b after 50 more"] = host.phi(b)
    host.call("b steps on", b, "doStep", 30 * H, H)
    b.freeInstance()
    c.freeInstance()


def free_instance_before_initialization(host: Host) -> None:
    fmu = host.new()
    host.call("free right after instantiate", fmu, "freeInstance")
    fmu = host.new_in_initialization_mode()
    host.call("free in initialization mode", fmu, "freeInstance")
    fmu = host.new()
    host.initialize(fmu)
    host.call("a new instance steps", fmu, "doStep", 0.0, H)
    host.values["phi"] = host.phi(fmu)
    fmu.freeInstance()


def terminate_then_step(host: Host) -> None:
    fmu = host.new()
    host.initialize(fmu)
    host.run_steps(fmu, 0, 3)
    host.call("terminate", fmu, "terminate")
    host.call("step after terminate", fmu, "doStep", 3 * H, H)
    host.call("set input after terminate", fmu, "setReal", [VR_TAU_L], [1.0])
    host.call("terminate again", fmu, "terminate")
    host.reset_and_step(fmu)
    fmu.freeInstance()


def double_initialization(host: Host) -> None:
    fmu = host.new_in_initialization_mode()
    host.call("enter initialization twice", fmu, "enterInitializationMode")
    fmu.exitInitializationMode()
    host.call("exit initialization twice", fmu, "exitInitializationMode")
    host.call("setup experiment in step mode", fmu, "setupExperiment", None, 0.0)
    host.call("step", fmu, "doStep", 0.0, H)
    host.reset_and_step(fmu)
    fmu.freeInstance()


def restore_a_state(host: Host) -> None:
    """Save a state mid-run, run on, restore it: in the same instance and in a fresh one."""
    fmu = host.new()
    host.initialize(fmu)
    host.run_steps(fmu, 0, 2)
    state = fmu.getFMUstate()
    host.values["phi at save"] = host.phi(fmu)
    host.run_steps(fmu, 2, 2)
    host.values["phi first time"] = host.phi(fmu)
    host.call("setFMUstate", fmu, "setFMUstate", state)
    host.values["phi after restore"] = host.phi(fmu)
    host.call("step after restore", fmu, "doStep", 2 * H, H)
    host.run_steps(fmu, 3, 1)
    host.values["phi second time"] = host.phi(fmu)
    # An importer may restore into an instance it never initialized (FMI 2.0 allows it).
    other = host.new("other")
    host.call("setFMUstate into a fresh instance", other, "setFMUstate", state)
    host.run_steps(other, 2, 2)
    host.values["phi in the fresh instance"] = host.phi(other)
    fmu.freeFMUstate(state)
    host.call("step after freeing the state", fmu, "doStep", 4 * H, H)
    other.freeInstance()
    fmu.freeInstance()


def unsupported_functions(host: Host) -> None:
    fmu = host.new()
    host.initialize(fmu)
    host.call("setRealInputDerivatives", fmu, "setRealInputDerivatives", [VR_TAU_L], [1], [0.5])
    host.call("cancelStep", fmu, "cancelStep")
    host.call("getStatus", fmu, "getStatus", 0)
    host.call("step", fmu, "doStep", 0.0, H)
    fmu.freeInstance()


def nan_communication_point(host: Host) -> None:
    fmu = host.new()
    host.initialize(fmu)
    host.call("NaN time, first step", fmu, "doStep", math.nan, H)
    host.run_steps(fmu, 0, 5)
    host.call("NaN time, later step", fmu, "doStep", math.nan, H)
    host.values["phi"] = host.phi(fmu)
    fmu.freeInstance()


SEQUENCES: dict[str, Callable[[Host], None]] = {
    f.__name__: f
    for f in (
        step_before_initialization,
        step_in_initialization_mode,
        fixed_parameter_after_initialization,
        negative_step,
        free_instance_mid_run,
        free_instance_before_initialization,
        terminate_then_step,
        double_initialization,
        restore_a_state,
        unsupported_functions,
        nan_communication_point,
    )
}


def _child(name: str, unzipped: str) -> None:
    host = Host(unzipped)
    SEQUENCES[name](host)
    print(json.dumps({"calls": host.calls, "values": host.values}), flush=True)
    # The child then exits normally, through the interpreter's shutdown and the C exit handlers,
    # where pythonfmu 0.7.0's own teardown used to corrupt the heap (twip_fmu/fmu/exit_guard.py):
    # its exit code covers that too.


# -- the tests (in pytest) --------------------------------------------------------------------


def run_sequence(unzipped: Path, name: str) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    done = subprocess.run(
        [sys.executable, __file__, name, str(unzipped)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, f"the host process died ({done.returncode}):\n{done.stderr}"
    record = json.loads(done.stdout.strip().splitlines()[-1])
    return {c["label"]: c for c in record["calls"]}, record["values"]


def test_step_before_initialization(unzipped: Path) -> None:
    calls, _ = run_sequence(unzipped, "step_before_initialization")
    early = calls["early step"]
    assert early["status"] == DISCARD
    assert "instantiated" in early["log"][0] and "exitInitializationMode" in early["log"][0]
    assert calls["step after initialization"]["status"] == OK  # nothing was spoiled


def test_step_in_initialization_mode(unzipped: Path) -> None:
    calls, _ = run_sequence(unzipped, "step_in_initialization_mode")
    assert calls["step in initialization mode"]["status"] == DISCARD
    assert "initialization mode" in calls["step in initialization mode"]["log"][0]
    assert calls["step after initialization"]["status"] == OK


def test_fixed_parameter_after_initialization(unzipped: Path) -> None:
    calls, values = run_sequence(unzipped, "fixed_parameter_after_initialization")
    setting = calls["set m_B in step mode"]
    # pythonfmu cannot return fmi2Error safely (see README): the value is refused and logged ...
    assert setting["status"] == OK and setting["log_status"] == [ERROR]
    assert "m_B" in setting["log"][0] and "fixed parameter" in setting["log"][0]
    assert values["m_B"] == 15.0
    # ... and every later step is discarded, naming the reason.
    for label in ("next step", "step after that"):
        assert calls[label]["status"] == DISCARD
        assert "m_B" in calls[label]["log"][0]


def test_negative_step(unzipped: Path) -> None:
    calls, values = run_sequence(unzipped, "negative_step")
    assert calls["negative step"]["status"] == DISCARD
    assert "communicationStepSize = -0.001" in calls["negative step"]["log"][0]
    assert values["phi after refused step"] == 0.1  # nothing moved
    assert calls["valid step"]["status"] == OK
    assert values["phi after valid step"] > 0.1


def test_free_instance_mid_run(unzipped: Path) -> None:
    calls, values = run_sequence(unzipped, "free_instance_mid_run")
    assert calls["free a mid-run"]["status"] == OK
    # b ran on undisturbed: it equals c, a fresh instance run through the same 20 steps.
    assert values["b"] == values["c"] > 0.1
    assert values["b after 50 more"] > values["b"]
    assert calls["b steps on"]["status"] == OK


def test_free_instance_before_initialization(unzipped: Path) -> None:
    calls, values = run_sequence(unzipped, "free_instance_before_initialization")
    assert calls["free right after instantiate"]["status"] == OK
    assert calls["free in initialization mode"]["status"] == OK
    assert calls["a new instance steps"]["status"] == OK and values["phi"] > 0.1


def test_terminate_then_step(unzipped: Path) -> None:
    calls, _ = run_sequence(unzipped, "terminate_then_step")
    assert calls["terminate"]["status"] == OK
    after = calls["step after terminate"]
    assert after["status"] == DISCARD and "terminated" in after["log"][0]
    setting = calls["set input after terminate"]
    assert setting["log_status"] == [ERROR] and "terminated" in setting["log"][0]
    assert calls["terminate again"]["status"] == OK
    assert calls["step after reset"]["status"] == OK


def test_double_initialization(unzipped: Path) -> None:
    calls, _ = run_sequence(unzipped, "double_initialization")
    for label, phase in (
        ("enter initialization twice", "initialization mode"),
        ("exit initialization twice", "step mode"),
        ("setup experiment in step mode", "step mode"),
    ):
        assert calls[label]["log_status"] == [ERROR], label
        assert phase in calls[label]["log"][0], label
    step = calls["step"]
    # The step names the first refused call: the cause of the failure.
    assert step["status"] == DISCARD
    assert "enterInitializationMode called in initialization mode" in step["log"][0]
    assert calls["step after reset"]["status"] == OK


def test_restoring_a_state_repeats_the_run_exactly(unzipped: Path) -> None:
    calls, values = run_sequence(unzipped, "restore_a_state")
    for label in (
        "setFMUstate",
        "step after restore",
        "setFMUstate into a fresh instance",
        "step after freeing the state",
    ):
        assert calls[label]["status"] == OK and ERROR not in calls[label]["log_status"], label
    assert values["phi after restore"] == values["phi at save"]
    assert values["phi second time"] == values["phi first time"]
    assert values["phi in the fresh instance"] == values["phi first time"]


def test_unsupported_functions_return_an_error(unzipped: Path) -> None:
    calls, _ = run_sequence(unzipped, "unsupported_functions")
    for label in ("setRealInputDerivatives", "cancelStep", "getStatus"):
        assert calls[label]["status"] == ERROR, label
        assert "not supported" in calls[label]["log"][0], label
    assert calls["step"]["status"] == OK


def test_nan_communication_point_is_discarded(unzipped: Path) -> None:
    calls, values = run_sequence(unzipped, "nan_communication_point")
    for label in ("NaN time, first step", "NaN time, later step"):
        assert calls[label]["status"] == DISCARD, calls[label]
        assert "currentCommunicationPoint" in calls[label]["log"][0]
    assert math.isfinite(values["phi"])


if __name__ == "__main__":
    _child(sys.argv[1], sys.argv[2])

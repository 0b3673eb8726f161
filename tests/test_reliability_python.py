"""Issue 12, the Python FMUs: no call hangs, crafted states are refused, no output turns NaN.

Every FMU call runs in a child process (this file run as a script, a JSON line per call) under a
per-call time limit, so a hang fails the test instead of stalling CI and a crash of the host
shows as a dead child instead of taking pytest down.
"""

from __future__ import annotations

import base64
import json
import math
import os
import select
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twip_fmu.model.controller_variables import CONTROLLER_VALUE_REFERENCE as CVR
from twip_fmu.model.integrator import DEFAULT_TOLERANCE, MIN_TOLERANCE, Dop853
from twip_fmu.model.variables import VALUE_REFERENCE as VR
from twip_fmu.model.variables import VARIABLES

pytestmark = pytest.mark.slow

OK, DISCARD, ERROR, FATAL = 0, 2, 3, 4
#: Far more than any call here needs (the slowest takes well under a second), far less than a hang.
CALL_LIMIT = 20.0
PLANT_OUT = [VR[v.name] for v in VARIABLES if v.type == "Real" and v.causality == "output"]


# -- the child: executes calls on fmpy FMU2Slave instances ----------------------------------------


def _child() -> None:
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # anything an FMU prints goes to stderr, not into the protocol
    sys.path.insert(0, str(Path(__file__).parent))
    from fmpy.fmi1 import FMICallException
    from harness import Harness

    objects: dict[int, Any] = {}
    for line in sys.stdin:
        request = json.loads(line)
        if request["op"] == "new":
            h = Harness(Path(request["fmu"]), "child")
            objects[id(h)] = h
            out.write(json.dumps({"id": id(h)}) + "\n")
            out.flush()
            continue
        h = objects[request["id"]]
        args = [
            objects[a["handle"]]
            if isinstance(a, dict) and "handle" in a
            else base64.b64decode(a["bytes"])
            if isinstance(a, dict)
            else a
            for a in request["args"]
        ]
        seen = len(h.messages)
        result: Any = None
        try:
            value = getattr(h.fmu, request["method"])(*args)
            status = OK
        except FMICallException as error:
            status, value = int(error.status), None
        if request["method"] in ("getFMUstate", "deSerializeFMUstate") and value is not None:
            objects[id(value)] = value
            result = {"handle": id(value)}
        elif isinstance(value, (bytes, bytearray)):
            result = {"bytes": base64.b64encode(bytes(value)).decode()}
        elif isinstance(value, (int, float, list, str, type(None))):
            result = value
        else:
            result = list(value)
        if request["method"] == "freeInstance":
            del objects[request["id"]]
        out.write(json.dumps({"status": status, "result": result, "log": h.messages[seen:]}) + "\n")
        out.flush()


# -- the parent side ------------------------------------------------------------------------------


class Remote:
    """A child process hosting FMU instances; every call is limited to ``CALL_LIMIT`` seconds."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def _ask(self, request: dict[str, Any]) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], CALL_LIMIT)
        if not ready:
            self.proc.kill()
            raise AssertionError(f"{request} did not return within {CALL_LIMIT} s (a hang)")
        line = self.proc.stdout.readline()
        assert line, f"the host died during {request} (exit code {self.proc.wait()})"
        return json.loads(line)  # type: ignore[no-any-return]

    def new(self, fmu: Path) -> Instance:
        return Instance(self, self._ask({"op": "new", "fmu": str(fmu)})["id"])

    def close(self) -> None:
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            self.proc.wait(timeout=30)


class Instance:
    def __init__(self, remote: Remote, ident: int) -> None:
        self.remote, self.id = remote, ident
        self.log: list[tuple[int, str]] = []

    def call(self, method: str, *args: Any) -> tuple[int, Any]:
        answer = self.remote._ask(
            {"op": "call", "id": self.id, "method": method, "args": list(args)}
        )
        self.log += [tuple(m) for m in answer["log"]]  # type: ignore[misc]
        return answer["status"], answer["result"]

    def errors(self) -> list[str]:
        return [m for s, m in self.log if s == ERROR]

    def start(self, tolerance: float | None = None, **values: float) -> None:
        self.call("setupExperiment", tolerance, 0.0)
        self.call("enterInitializationMode")
        if values:
            table = CVR if any(n in CVR and n not in VR for n in values) else VR
            self.call("setReal", [table[n] for n in values], list(values.values()))
        self.call("exitInitializationMode")

    def real(self, vrs: list[int]) -> list[float]:
        return self.call("getReal", vrs)[1]  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def remote() -> Iterator[Remote]:
    r = Remote()
    yield r
    r.close()


def _fresh(remote: Remote, fmu: Path) -> Instance:
    if remote.proc.poll() is not None:  # a failed test killed it: start another
        remote.__init__()  # type: ignore[misc]
    return remote.new(fmu)


def _all_finite(values: list[float]) -> bool:
    return all(math.isfinite(v) for v in values)


# -- hangs: huge but finite values, tiny tolerances ------------------------------------------------


@pytest.mark.parametrize(
    ("values", "culprit"),
    [
        ({"m_B": 1e200, "phi": 0.1}, "m_B"),
        ({"d": 1e200, "phi": 0.1}, "d"),
        ({"psi_dot": 1e150, "phi": 0.1}, "psi_dot"),
        ({"phi_dot": 1e308}, "phi_dot"),
        ({"tau_L": 1e308, "phi": 0.1}, "tau_L"),
        ({"R": 1e-300, "tau_L": 1.0}, "R"),
    ],
)
def test_overflowing_values_fail_the_step_naming_the_variable(
    remote: Remote, unzipped: Path, values: dict[str, float], culprit: str
) -> None:
    fmu = _fresh(remote, unzipped)
    fmu.start(**values)
    before = fmu.real(PLANT_OUT)
    status, _ = fmu.call("doStep", 0.0, 0.1)
    assert status == DISCARD
    message = fmu.errors()[-1]
    assert f"{culprit} = " in message and "t = " in message, message
    assert "math domain error" not in message.split("(")[0]
    after = fmu.real(PLANT_OUT)
    assert _all_finite(after) and after == before
    fmu.call("freeInstance")


def test_a_division_by_zero_where_the_fall_is_located_fails_the_step(
    remote: Remote, unzipped: Path
) -> None:
    """With I_2 far above I_1 + m_B d^2, the yaw inertia J_0 + K sin^2(phi) rounds to 0 near
    the ground: locating the fall divides by zero there. The step fails naming the cause (it
    escaped as ZeroDivisionError, which pythonfmu turns into fmi2Fatal, until the solver
    caught it there too)."""
    fmu = _fresh(remote, unzipped)
    fmu.start(I_2=1e17, phi=0.3)
    before = fmu.real(PLANT_OUT)
    status, _ = fmu.call("doStep", 0.0, 10.0)
    assert status == DISCARD
    message = fmu.errors()[-1]
    assert "division by zero" in message and "I_2 = 1e+17" in message, message
    assert fmu.real(PLANT_OUT) == before
    fmu.call("freeInstance")


@pytest.mark.parametrize("tolerance", [1e-30, 1e-200, 5e-324])
def test_a_tiny_tolerance_is_raised_to_the_minimum(
    remote: Remote, unzipped: Path, tolerance: float
) -> None:
    fmu = _fresh(remote, unzipped)
    fmu.start(tolerance=tolerance, phi=0.1, psi_dot=0.5)
    warnings = [m for s, m in fmu.log if s == 1]
    assert any(repr(tolerance) in m and f"{MIN_TOLERANCE:g}" in m for m in warnings), fmu.log
    assert fmu.call("doStep", 0.0, 0.5)[0] == OK
    assert _all_finite(fmu.real(PLANT_OUT))
    fmu.call("freeInstance")


def test_a_hopeless_step_size_fails_quickly_naming_the_step(remote: Remote, unzipped: Path) -> None:
    # Legal values, but a yaw of 1e10 rad/s with a forward speed needs ~1e11 steps for 1 s.
    fmu = _fresh(remote, unzipped)
    fmu.start(psi_dot=1e10, x_dot=1.0)
    status, _ = fmu.call("doStep", 0.0, 1.0)
    assert status == DISCARD
    assert "budget" in fmu.errors()[-1] and "psi_dot = 1" in fmu.errors()[-1]
    assert _all_finite(fmu.real(PLANT_OUT))
    fmu.call("freeInstance")


# -- crafted plant states --------------------------------------------------------------------------


def _plant_state(remote: Remote, unzipped: Path) -> tuple[Instance, dict[str, Any]]:
    fmu = _fresh(remote, unzipped)
    fmu.start(phi=0.1, psi_dot=0.4)
    for i in range(5):
        fmu.call("doStep", i * 0.01, 0.01)
    _, handle = fmu.call("getFMUstate")
    _, blob = fmu.call("serializeFMUstate", handle)
    return fmu, json.loads(base64.b64decode(blob["bytes"]))


def _restore_bytes(fmu: Instance, data: bytes) -> None:
    _, handle = fmu.call("deSerializeFMUstate", {"bytes": base64.b64encode(data).decode()})
    fmu.call("setFMUstate", handle)


def _deep(n: int) -> str:
    return "[" * n + "]" * n


CRAFTED: dict[str, Any] = {
    "phase 7": ("phase", lambda s: s.update(phase=7)),
    "a string torque": ("tau_L", lambda s: s["values"].__setitem__(VR["tau_L"], "1.0")),
    "negative body mass": ("m_B", lambda s: s["values"].__setitem__(VR["m_B"], -15.0)),
    "solver h NaN": ("solver.h", lambda s: s["solver"].update(h=math.nan)),
    "solver h zero": ("solver.h", lambda s: s["solver"].update(h=0.0)),
    "solver y short": ("solver.", lambda s: s["solver"].update(y=[0.0])),
    "deep nesting": ("does not decode", lambda s: s.update(y=json.loads(_deep(50)))),
    "tolerance 1e-30": ("tolerance", lambda s: s.update(tolerance=1e-30)),
    "an extra field": ("unknown fields", lambda s: s.update(do_step=None)),
    "the controller's tag": ("format", lambda s: s.update(format="twip-fmu-lqr-state-1")),
    "time NaN": ("time", lambda s: s.update(time=math.nan)),
    "state y differs": ("y", lambda s: s["y"].__setitem__(0, 5.0)),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_a_crafted_plant_state_is_refused_and_changes_nothing(
    remote: Remote, unzipped: Path, case: str
) -> None:
    field, change = CRAFTED[case]
    fmu, state = _plant_state(remote, unzipped)
    before = fmu.real(PLANT_OUT)
    change(state)
    data = json.dumps(state).encode()
    if case == "deep nesting":
        data = data.replace(b"[[", b"[" * 100_000, 1).replace(b"]]", b"]" * 100_000, 1)
    _restore_bytes(fmu, data)
    assert fmu.errors() and "setFMUstate rejected" in fmu.errors()[-1]
    assert field in fmu.errors()[-1], fmu.errors()[-1]
    assert fmu.real(PLANT_OUT) == before
    assert fmu.call("doStep", 0.05, 0.01)[0] == DISCARD  # refused like a rejected value
    fmu.call("freeInstance")


# -- the controller: its own FMU state, overflowing gains ------------------------------------------

MEASURED = [CVR[n] for n in ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")]
COMMANDS = [CVR["tau_L"], CVR["tau_R"]]


def _drive(fmu: Instance, t0: float, n: int) -> list[list[float]]:
    rows = []
    for i in range(n):
        fmu.call("setReal", MEASURED, [0.01 * i, 0.0, 0.05 - 0.002 * i, 0.1, 0.02, -0.1])
        fmu.call("doStep", t0 + i * 0.01, 0.01)
        rows.append(fmu.real(COMMANDS))
    return rows


@pytest.fixture(scope="module")
def controller_unzipped(controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fmpy import extract

    return Path(extract(str(controller_fmu), str(tmp_path_factory.mktemp("controller"))))


def test_controller_state_round_trips_in_step_mode(
    remote: Remote, controller_unzipped: Path, unzipped: Path
) -> None:
    a, b = _fresh(remote, controller_unzipped), _fresh(remote, controller_unzipped)
    a.start()
    _drive(a, 0.0, 7)
    _, handle = a.call("getFMUstate")
    first = _drive(a, 0.07, 9)
    assert a.call("setFMUstate", handle)[0] == OK
    assert _drive(a, 0.07, 9) == first  # the time came back: the steps at 0.07 are accepted
    _, blob = a.call("serializeFMUstate", handle)
    _, copy = b.call("deSerializeFMUstate", blob)
    b.call("setFMUstate", copy)
    assert _drive(b, 0.07, 9) == first
    assert a.errors() == [] and b.errors() == []
    # A plant's state and crafted bytes are refused, naming why; the outputs stay.
    plant, plant_state = _plant_state(remote, unzipped)
    before = b.real(COMMANDS)
    for data, reason in (
        (json.dumps(plant_state).encode(), "format"),
        (b'{"_phase": 99}', "format"),
        (b'{"do_step": null}', "format"),
        (b"\xff\xfe", "does not decode"),
        (blob["bytes"][:10].encode(), "does not decode"),
        (_deep(100_000).encode(), "does not decode"),
    ):
        _restore_bytes(b, data)
        assert reason in b.errors()[-1], (data[:40], b.errors()[-1])
        assert b.real(COMMANDS) == before
    plant.call("freeInstance")
    a.call("freeInstance")
    b.call("freeInstance")


def test_overflowing_gains_fail_the_step_naming_them(
    remote: Remote, controller_unzipped: Path
) -> None:
    fmu = _fresh(remote, controller_unzipped)
    fmu.start(K_phi=1.7e308, K_phi_dot=-1.7e308)
    fmu.call("setReal", [CVR["phi"], CVR["phi_dot"]], [1.5, 1.5])
    status, _ = fmu.call("doStep", 0.0, 0.01)
    assert status == DISCARD
    assert "K_phi * phi" in fmu.errors()[-1] and "t = 0.0" in fmu.errors()[-1]
    assert _all_finite(fmu.real(COMMANDS))
    fmu.call("freeInstance")


def test_last_successful_time_after_a_failed_step(remote: Remote, unzipped: Path) -> None:
    """pythonfmu answers it without the slave: t + h after success, t after a discard."""
    fmu = _fresh(remote, unzipped)
    fmu.start(phi=0.1)
    fmu.call("doStep", 0.0, 0.1)
    assert fmu.call("getRealStatus", 2)[1] == 0.1
    fmu.call("setReal", [VR["m_B"]], [20.0])  # refused in step mode: the instance fails
    assert fmu.call("doStep", 0.1, 0.1)[0] == DISCARD
    assert fmu.call("getRealStatus", 2)[1] == 0.1
    fmu.call("freeInstance")


# -- property tests: crafted states field by field, huge values, tiny tolerances ---------------

huge = st.one_of(st.floats(1e100, 1.7e308), st.floats(-1.7e308, -1e100), st.floats(5e-324, 1e-100))
junk = st.one_of(huge, st.sampled_from([math.nan, math.inf, "1.0", None, True, [], {}, -1, 7]))
FIELDS = ["phase", "failure", "time", "tolerance", "y", "rhs_inputs", "values"]
#: Every field of the solver's snapshot (the state's "solver"), as the solver writes them.
SOLVER_FIELDS = list(Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE).snapshot())


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(where=st.sampled_from(["top", "solver", "values"]), data=st.data())
def test_any_field_of_a_plant_state_with_junk_is_refused_or_harmless(
    remote: Remote, unzipped: Path, where: str, data: st.DataObject
) -> None:
    fmu, state = _plant_state(remote, unzipped)
    value = data.draw(junk)
    if where == "values":
        state["values"][data.draw(st.integers(0, len(VARIABLES) - 1))] = value
    elif where == "solver":
        state["solver"][data.draw(st.sampled_from(SOLVER_FIELDS))] = value
    else:
        state[data.draw(st.sampled_from(FIELDS))] = value
    _restore_bytes(fmu, json.dumps(state).encode())
    status, _ = fmu.call("doStep", 0.05, 0.01)
    outputs = fmu.real(PLANT_OUT)
    assert _all_finite(outputs)
    if status == OK:  # accepted: then it must be a state the FMU can run from
        assert not any("setFMUstate rejected" in m for m in fmu.errors())
    else:
        assert "setFMUstate rejected" in fmu.errors()[0] or "doStep" in fmu.errors()[-1]
    fmu.call("freeInstance")


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    name=st.sampled_from(
        [v.name for v in VARIABLES if v.type == "Real" and v.initial != "calculated"]
    ),
    value=huge,
    tolerance=st.one_of(st.none(), st.floats(5e-324, 1e-10)),
)
def test_huge_values_and_tiny_tolerances_never_hang_or_give_nan(
    remote: Remote, unzipped: Path, name: str, value: float, tolerance: float | None
) -> None:
    fmu = _fresh(remote, unzipped)
    fmu.start(tolerance=tolerance, **{"phi": 0.1, "psi_dot": 0.3, "x_dot": 0.2, name: value})
    for i in range(3):
        status, _ = fmu.call("doStep", i * 0.05, 0.05)
        assert _all_finite(fmu.real(PLANT_OUT))
        if status != OK:
            assert fmu.errors(), "a failed step must say why"
            break
    fmu.call("freeInstance")


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    gains=st.lists(st.one_of(huge, st.floats(-1e3, 1e3)), min_size=6, max_size=6),
    phi=st.floats(-1.5, 1.5),
    rate=st.floats(-1e3, 1e3),
)
def test_controller_outputs_are_finite_or_the_step_fails(
    remote: Remote, controller_unzipped: Path, gains: list[float], phi: float, rate: float
) -> None:
    fmu = _fresh(remote, controller_unzipped)
    names = ("K_x", "K_phi", "K_x_dot", "K_phi_dot", "K_psi", "K_psi_dot")
    fmu.start(**dict(zip(names, gains, strict=True)))
    fmu.call("setReal", [CVR["phi"], CVR["phi_dot"], CVR["psi_dot"]], [phi, rate, rate])
    status, _ = fmu.call("doStep", 0.0, 0.01)
    assert _all_finite(fmu.real(COMMANDS))
    assert status == OK or "overflows" in fmu.errors()[-1]
    fmu.call("freeInstance")


if __name__ == "__main__":
    _child()

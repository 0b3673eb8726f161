"""Property-based abuse of the motor FMUs (hypothesis): the Python ``TWIP_motor``, the native
``TWIP_motor_native`` and the voltage controller ``TWIP_motor_LQR``.

The project's rule: an FMU never crashes, hangs or silently returns NaN to its host, whatever the
values, tolerances, step sizes or FMU-state bytes it is given. The properties:

* random extreme and plausible values for a random subset of the parameters, start values and
  inputs, a random tolerance in setupExperiment and random communication steps: every call
  returns a status (never fmi2Fatal); an invalid value is refused, with fmi2Error (native) or a
  logged error and the next doStep refused (pythonfmu cannot return one from setReal), and the
  message names the variable; a valid one is taken silently; under fmi2OK every output is finite;
* random bytes, truncations and mutations of a valid serialized FMU state (for the native FMU
  also mutations with the checksum made valid again, which reach the field checks) given to
  deSerializeFMUstate and setFMUstate: refused with a logged error, or accepted with finite
  outputs; either way the instance steps on from its own saved state exactly as before.

The FMUs run in a child process that this file starts (``Worker``): a crash kills the child, not
the test process, and the test reports the example that did it; a call that does not return
within ``TRIAL_LIMIT`` seconds fails the example as a hang (the project has no pytest-timeout, and
an alarm cannot interrupt native code); the child also times every call against ``CALL_LIMIT``.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import shutil
import struct
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import pytest
from fmpy import extract
from fmpy.fmi1 import FMICallException
from harness import FMI2_DISCARD, FMI2_ERROR, FMI2_OK, Logged, fnv1a
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twip_fmu.model.motor_controller_variables import MOTOR_CONTROLLER_VARIABLES
from twip_fmu.model.robot_variables import ROBOT_VARIABLES
from twip_fmu.model.variables import Variable

FMI2_WARNING, FMI2_FATAL = 1, 4
#: The bound on one call of an FMU [s]: the longest legal step (1e4 s) included.
CALL_LIMIT = 30.0
#: The bound on one example's whole call sequence, after which the child counts as hung [s].
TRIAL_LIMIT = 60.0
#: The longest communication step the FMUs accept (table_slave.MAX_STEP_SIZE, the native's too).
MAX_STEP = 1e4
#: The native FMU's serialized state: magic (8), GUID (40), size (8), checksum (8), then the
#: state's bytes (``state_header`` in build/native/c/twip_fmi2_common.h).
NATIVE_HEADER, NATIVE_CHECKSUM = 64, slice(56, 64)

QUICK = 40
#: How many examples each property runs: a quick pass always, a long one with the slow tests.
at_both_lengths = pytest.mark.parametrize(
    "examples",
    [pytest.param(QUICK, id="quick"), pytest.param(400, id="at_length", marks=pytest.mark.slow)],
)


def _explore(examples: int, strategy: st.SearchStrategy[Any], trial: Callable[[Any], None]) -> None:
    """``trial`` on ``examples`` values that hypothesis draws from ``strategy``."""
    untimed = settings(
        max_examples=examples, deadline=None, suppress_health_check=list(HealthCheck)
    )
    untimed(given(strategy)(trial))()


TABLES = {
    "motor": ROBOT_VARIABLES,
    "native": ROBOT_VARIABLES,
    "controller": MOTOR_CONTROLLER_VARIABLES,
}

# -- what hypothesis draws ------------------------------------------------------------------

REAL_SPECIALS = [
    0.0, -0.0, 5e-324, -5e-324, 1e-310, 1e-300, -1e-300, 1e300, -1e300,
    1.7976931348623157e308, -1.7976931348623157e308, math.inf, -math.inf, math.nan,
    1.0, -1.0, math.pi / 2, -math.pi / 2, 1.5707963267948968, 1e4, -1e4,
]  # fmt: skip
INTEGER_SPECIALS = [0, -1, 1, 2, 360, 2**30, 2**30 + 1, 2**31 - 1, -(2**31)]

reals = st.one_of(
    st.sampled_from(REAL_SPECIALS),
    st.floats(min_value=-2.0, max_value=2.0),
    st.floats(min_value=1e-3, max_value=1e3),
)
integers = st.one_of(st.sampled_from(INTEGER_SPECIALS), st.integers(-5000, 5000))
tolerances = st.one_of(
    st.none(),
    st.sampled_from([0.0, -0.0, -1.0, 5e-324, 1e-300, 1e-20, 1e-14, 1e-3, 1.0, 2.0, 1e300,
                     math.inf, -math.inf, math.nan]),
    st.floats(min_value=1e-12, max_value=1e-1),
)  # fmt: skip
#: Legal and illegal communication steps. A legal step of MAX_STEP costs the Python motor FMU
#: 3.4 s from rest (10 s on a loaded machine): only the long pass draws it.
_STEP_SPECIALS = [0.0, -0.0, -1e-3, 5e-324, 1e-12, 1.0, 1.0001e4, 1e300, math.nan, math.inf,
                  -math.inf]  # fmt: skip


def step_sizes(longest: bool) -> st.SearchStrategy[float]:
    specials = [*_STEP_SPECIALS, MAX_STEP] if longest else _STEP_SPECIALS
    return st.one_of(st.sampled_from(specials), st.floats(min_value=1e-6, max_value=0.2))


def _value(var: Variable) -> st.SearchStrategy[float] | st.SearchStrategy[int]:
    return integers if var.type == "Integer" else reals


@st.composite
def value_programs(
    draw: st.DrawFn, table: Sequence[Variable], longest: bool = False
) -> list[tuple[Any, ...]]:
    """setupExperiment, values for a random subset of what takes a start value, initialization,
    then up to 12 steps, each after new values for some inputs, each followed by a read of
    every variable; terminate."""
    settable = [v for v in table if v.takes_start and v.type in ("Real", "Integer")]
    inputs = [v for v in settable if v.causality == "input"]
    # Half the programs give valid values only, extreme ones among them (1e300 kg, 5e-324 Ohm):
    # they reach the steps, where an overflow would turn into NaN.
    valid = draw(st.booleans())

    def value(var: Variable) -> float | int:
        values = _value(var)
        return draw(values.filter(lambda x: var.check(x) is None) if valid else values)

    program: list[tuple[Any, ...]] = [("setup", draw(tolerances)), ("enter",)]
    for var in draw(st.lists(st.sampled_from(settable), max_size=6, unique_by=lambda v: v.name)):
        program.append(("set", var.name, value(var)))
    program += [("exit",), ("read",)]
    for _ in range(draw(st.integers(1, 12))):
        for var in draw(st.lists(st.sampled_from(inputs), max_size=2, unique_by=lambda v: v.name)):
            program.append(("set", var.name, value(var)))
        program += [("step", draw(step_sizes(longest))), ("read",)]
    program.append(("terminate",))
    return program


#: A mutation of a serialized state, as positions relative to its length (the worker applies it
#: to the bytes it serialized): ("random", bytes) replaces them; ("truncate", at); ("append",
#: bytes); ("overwrite", [(at, byte), ...], fix) with ``fix`` making the native checksum valid
#: again; ("slot", at, double, fix) writes a double into an 8-byte slot of the native state;
#: ("json", at, value) replaces one value of the Python state's JSON (a field or an entry of
#: ``values``).
fractions = st.floats(min_value=0.0, max_value=1.0, exclude_max=True)
JSON_VALUES = [None, True, False, "x", [], {}, -1, 0, 3, 10**400, 1e308, math.nan, math.inf,
               -math.inf, [1.0] * 3, {"format": 1}, "twip-fmu-motor-state-1"]  # fmt: skip
mutations = st.one_of(
    st.tuples(st.just("random"), st.binary(max_size=200)),
    st.tuples(st.just("random"), st.sampled_from([b"", b"[" * 100_000, b"{}", b"null", b"\xff"])),
    st.tuples(st.just("truncate"), fractions),
    st.tuples(st.just("append"), st.binary(min_size=1, max_size=16)),
    st.tuples(
        st.just("overwrite"),
        st.lists(st.tuples(fractions, st.integers(0, 255)), min_size=1, max_size=8),
        st.booleans(),
    ),
    st.tuples(st.just("slot"), fractions, st.sampled_from(REAL_SPECIALS), st.booleans()),
    st.tuples(st.just("json"), fractions, st.sampled_from(JSON_VALUES)),
)

# -- the child process: it runs the FMUs ----------------------------------------------------


def _timed(
    records: list[dict[str, Any]],
    m: Logged,
    op: tuple[Any, ...],
    call: Callable[..., Any],
    *args: Any,
    **kwargs: Any,
) -> Any:
    """``call(*args, **kwargs)``, its record appended (the op, status, messages it logged,
    duration, and what it read: a list, else None); returns its value (None unless fmi2OK)."""
    before = len(m.messages)
    start = time.monotonic()
    value = None
    try:
        value = call(*args, **kwargs)
        status = FMI2_OK
    except FMICallException as error:
        status = int(error.status)
    records.append(
        {"op": op, "status": status, "messages": m.messages[before:],
         "seconds": time.monotonic() - start,
         "value": list(value) if isinstance(value, Sequence) else None}
    )  # fmt: skip
    return value


def run_values(
    unzipped: str, table_key: str, program: list[tuple[Any, ...]]
) -> list[dict[str, Any]]:
    """Run ``program`` (from ``value_programs``) on a new instance; a record per operation."""
    table = TABLES[table_key]
    by_name = {v.name: (vr, v) for vr, v in enumerate(table)}
    by_type = {
        kind: [vr for vr, v in enumerate(table) if v.type == kind]
        for kind in ("Real", "Integer", "Boolean")
    }
    m = Logged(Path(unzipped), "fuzz")
    records: list[dict[str, Any]] = []
    t = 0.0
    try:
        for op in program:
            kind = op[0]
            if kind == "setup":
                _timed(records, m, op, m.fmu.setupExperiment, tolerance=op[1], startTime=0.0)
            elif kind == "enter":
                _timed(records, m, op, m.fmu.enterInitializationMode)
            elif kind == "exit":
                _timed(records, m, op, m.fmu.exitInitializationMode)
            elif kind == "terminate":
                _timed(records, m, op, m.fmu.terminate)
            elif kind == "set":
                vr, var = by_name[op[1]]
                if var.type == "Integer":
                    _timed(records, m, op, m.fmu.setInteger, [vr], [int(op[2])])
                else:
                    _timed(records, m, op, m.fmu.setReal, [vr], [op[2]])
            elif kind == "step":
                before = len(records)
                _timed(records, m, op, m.fmu.doStep, t, op[1])
                if records[before]["status"] == FMI2_OK:
                    t += op[1]
            elif kind == "read":
                _timed(records, m, ("getReal",), m.fmu.getReal, by_type["Real"])
                if by_type["Integer"]:
                    _timed(
                        records,
                        m,
                        ("getInteger",),
                        m.fmu.getInteger,
                        by_type["Integer"],
                    )
                _timed(records, m, ("getBoolean",), m.fmu.getBoolean, by_type["Boolean"])
    finally:
        m.fmu.freeInstance()
    return records


def _mutate(data: bytes, mutation: tuple[Any, ...], native: bool) -> bytes:
    kind = mutation[0]
    raw = bytearray(data)
    if kind == "random":
        return bytes(mutation[1])
    if kind == "truncate":
        return data[: int(mutation[1] * len(data))]
    if kind == "append":
        return data + mutation[1]
    if kind == "json":
        if native:  # the native state is no JSON: overwrite a byte instead
            raw[int(mutation[1] * len(raw))] ^= 0x55
            return bytes(raw)
        state = json.loads(data)
        entries = [("field", k) for k in state] + [
            ("value", i) for i in range(len(state["values"]))
        ]
        where, key = entries[int(mutation[1] * len(entries))]
        if where == "field":
            state[key] = mutation[2]
        else:
            state["values"][key] = mutation[2]
        return json.dumps(state).encode()
    fix = mutation[-1] and native
    if kind == "overwrite":
        for at, byte in mutation[1]:
            raw[int(at * len(raw))] = byte
    elif kind == "slot":
        slots = (len(raw) - NATIVE_HEADER) // 8 if native else len(raw) // 8
        offset = (NATIVE_HEADER if native else 0) + 8 * int(mutation[1] * slots)
        raw[offset : offset + 8] = struct.pack("<d", mutation[2])
    if fix:
        raw[NATIVE_CHECKSUM] = struct.pack("<Q", fnv1a(bytes(raw[NATIVE_HEADER:])))
    return bytes(raw)


def _rows(records: list[dict[str, Any]], m: Logged, t0: float, n: int) -> list[Any]:
    """``n`` steps of 10 ms from ``t0``, the voltages changing; per step its status and every
    Real variable (None unless fmi2OK)."""
    rows = []
    for i in range(n):
        t = t0 + i * 0.01
        m.fmu.setReal([_VR["v_L"], _VR["v_R"]], [math.sin(30 * t), 0.5])
        _timed(records, m, ("step", 0.01), m.fmu.doStep, t, 0.01)
        rows.append(
            (
                records[-1]["status"],
                _timed(records, m, ("getReal",), m.fmu.getReal, _REAL_VRS),
            )
        )
    return rows


_VR = {v.name: vr for vr, v in enumerate(ROBOT_VARIABLES)}
_REAL_VRS = [vr for vr, v in enumerate(ROBOT_VARIABLES) if v.type == "Real"]


def run_state(unzipped: str, native: bool, mutation: tuple[Any, ...]) -> dict[str, Any]:
    """A noisy driven run saved at t = 0.03 and its next three steps; the saved state restored;
    the mutated bytes deserialized and, if accepted, set; what the instance does then; the saved
    state restored again and its three steps."""
    m = Logged(Path(unzipped), "state")
    records: list[dict[str, Any]] = []
    result: dict[str, Any] = {"records": records}
    try:
        m.fmu.setReal([_VR["phi"], _VR["gyro_noise"], _VR["acc_noise"]], [0.05, 0.02, 0.5])
        m.fmu.setInteger([_VR["seed"]], [9])
        m.initialize()
        _rows(records, m, 0.0, 3)
        saved = m.fmu.getFMUstate()
        serialized = m.fmu.serializeFMUstate(saved)
        result["reference"] = _rows(records, m, 0.03, 3)
        m.fmu.setFMUstate(saved)
        mutated = _mutate(serialized, mutation, native)
        result["mutated"] = mutated if len(mutated) <= 400 else mutated[:400] + b"..."
        result["identical"] = mutated == serialized
        before = len(m.messages)
        state = _timed(records, m, ("deSerializeFMUstate",), m.fmu.deSerializeFMUstate, mutated)
        result["deserialize"] = records[-1]["status"]
        result["set"] = None
        if state is not None:
            _timed(records, m, ("setFMUstate",), m.fmu.setFMUstate, state)
            result["set"] = records[-1]["status"]
            m.fmu.freeFMUstate(state)
        result["errors"] = [text for s, text in m.messages[before:] if s == FMI2_ERROR]
        _timed(records, m, ("getReal",), m.fmu.getReal, _REAL_VRS)
        result["read"] = (records[-1]["status"], records[-1]["value"])
        if result["errors"]:
            # Refused: the native instance is unchanged; the Python one is marked failed (its
            # setFMUstate cannot return an error) and refuses the next step.
            result["after_refusal"] = _rows(records, m, 0.03, 3 if native else 1)
        _timed(records, m, ("setFMUstate",), m.fmu.setFMUstate, saved)
        result["restore"] = records[-1]["status"]
        result["continued"] = _rows(records, m, 0.03, 3)
    finally:
        m.fmu.freeInstance()
    return result


def _die(how: str) -> None:
    """What a crashing or hanging FMU would do to the child (for the test of ``Worker``)."""
    if how == "crash":
        os.abort()
    time.sleep(3600)


def _echo(value: Any) -> Any:
    return value


TRIALS: dict[str, Callable[..., Any]] = {
    "values": run_values,
    "state": run_state,
    "die": _die,
    "echo": _echo,
}


def _serve(conn: Connection) -> None:
    while True:
        try:
            request = conn.recv()
        except EOFError:
            return
        name, args = request
        try:
            conn.send(("ok", TRIALS[name](*args)))
        except Exception:
            conn.send(("exception", traceback.format_exc()))


class Worker:
    """A child process that runs trials; started again after it died or hung."""

    def __init__(self) -> None:
        self._context = multiprocessing.get_context("spawn")  # a clean process: no FMU loaded
        self._process: Any = None
        self._conn: Connection | None = None

    def _start(self) -> Connection:
        if self._conn is None:
            parent, child = self._context.Pipe()
            self._process = self._context.Process(target=_serve, args=(child,), daemon=True)
            self._process.start()
            child.close()
            self._conn = parent
        return self._conn

    def stop(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._process.kill()
            self._process.join(10)
            self._conn = None

    def run(self, name: str, *args: Any, limit: float = TRIAL_LIMIT) -> Any:
        conn = self._start()
        conn.send((name, args))
        if not conn.poll(limit):
            self.stop()
            raise AssertionError(f"hang: {name}{args[1:]!r} did not return in {limit} s")
        try:
            kind, reply = conn.recv()
        except EOFError:
            self._process.join(10)
            code = self._process.exitcode
            self._conn = None
            raise AssertionError(
                f"crash: the FMU killed the process (exit code {code}) in {name}{args[1:]!r}"
            ) from None
        if kind == "exception":
            raise AssertionError(f"the host raised in {name}{args[1:]!r}:\n{reply}")
        return reply


# -- fixtures --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def worker() -> Iterator[Worker]:
    w = Worker()
    yield w
    w.stop()


def _unzip(fmu: Path, folder: Path) -> Iterator[str]:
    unzipped = extract(str(fmu), str(folder))
    yield unzipped
    shutil.rmtree(unzipped, ignore_errors=True)


@pytest.fixture(scope="module")
def controller_fmu_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The voltage controller FMU with its default design."""
    from twip_fmu.build.motor_controller import build_motor_controller_fmu

    return build_motor_controller_fmu(tmp_path_factory.mktemp("motor_lqr") / "TWIP_motor_LQR.fmu")


@pytest.fixture(scope="module", params=["motor", "native", "controller"])
def any_fmu(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[str, str]]:
    """(table key, unzipped folder) of each of the three FMUs."""
    fixture = {
        "motor": "motor_fmu",
        "native": "native_motor_fmu",
        "controller": "controller_fmu_path",
    }
    fmu = request.getfixturevalue(fixture[request.param])
    for unzipped in _unzip(fmu, tmp_path_factory.mktemp(f"fuzz_{request.param}")):
        yield request.param, unzipped


@pytest.fixture(scope="module", params=["motor", "native"])
def plant_fmu(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[str, str]]:
    fmu = request.getfixturevalue("motor_fmu" if request.param == "motor" else "native_motor_fmu")
    for unzipped in _unzip(fmu, tmp_path_factory.mktemp(f"state_{request.param}")):
        yield request.param, unzipped


# -- the properties ----------------------------------------------------------------------------


def _errors(record: dict[str, Any]) -> list[str]:
    return [text for status, text in record["messages"] if status == FMI2_ERROR]


def check_values(key: str, program: list[tuple[Any, ...]], records: list[dict[str, Any]]) -> None:
    """The records of ``run_values`` against the rules of the module docstring."""
    native = key == "native"
    by_name = {v.name: v for v in TABLES[key]}
    failed = False  # a value was refused, or initialization or a step failed: latched
    for record in records:
        op, status, errors = record["op"], record["status"], _errors(record)
        where = f"{op!r} in {program!r}"
        assert status in (FMI2_OK, FMI2_WARNING, FMI2_DISCARD, FMI2_ERROR), (
            f"status {status}: {where}"
        )
        assert record["seconds"] < CALL_LIMIT, f"{record['seconds']:.1f} s: {where}"
        if status != FMI2_OK:
            assert errors, f"status {status} without an error message: {where}"
        kind = op[0]
        if kind == "set":
            var = by_name[op[1]]
            if var.check(op[2]) is None:
                assert status == FMI2_OK and not errors, f"{errors}: {where}"
            else:
                failed = True
                assert status == (FMI2_ERROR if native else FMI2_OK), where
                assert any(var.name in e for e in errors), f"{errors}: {where}"
        elif kind in ("exit", "setup"):
            failed = failed or bool(errors)
        elif kind == "step":
            h = op[1]
            if failed or not 0.0 < h <= MAX_STEP:
                assert status != FMI2_OK, where
            elif status != FMI2_OK:  # a legal step may fail on its own (overflow): said, latched
                failed = True
        elif kind == "getReal" and status == FMI2_OK:
            assert all(math.isfinite(v) for v in record["value"]), f"{record['value']}: {where}"


def _values_trial(
    worker: Worker, key: str, unzipped: str, data: st.DataObject, longest: bool
) -> None:
    program = data.draw(value_programs(TABLES[key], longest))
    check_values(key, program, worker.run("values", unzipped, key, program))


@at_both_lengths
def test_values_tolerances_and_steps_never_crash_hang_or_give_nan(
    worker: Worker, any_fmu: tuple[str, str], examples: int
) -> None:
    _explore(
        examples, st.data(), lambda data: _values_trial(worker, *any_fmu, data, examples > QUICK)
    )


def check_state(key: str, mutation: tuple[Any, ...], result: dict[str, Any]) -> None:
    native = key == "native"
    where = f"{mutation!r}: {result['mutated']!r}"
    for record in result["records"]:
        assert record["status"] != FMI2_FATAL, f"{record['op']}: {where}"
        assert record["seconds"] < CALL_LIMIT, f"{record['op']} {record['seconds']:.1f} s: {where}"
    reference = result["reference"]
    assert all(status == FMI2_OK for status, _ in reference)
    refused = bool(result["errors"])
    if result["identical"]:
        assert not refused, where
    if refused:
        if native:
            assert FMI2_ERROR in (result["deserialize"], result["set"]), where
            assert result["after_refusal"] == reference, f"the instance changed: {where}"
        else:
            assert "setFMUstate rejected" in result["errors"][-1], (result["errors"], where)
            assert result["after_refusal"][0][0] == FMI2_DISCARD, where
    else:
        assert result["deserialize"] == FMI2_OK and result["set"] == FMI2_OK, where
    status, values = result["read"]
    if status == FMI2_OK:
        assert all(math.isfinite(v) for v in values), f"{values}: {where}"
    assert result["restore"] == FMI2_OK, where
    assert result["continued"] == reference, f"its own state no longer continues: {where}"


def _state_trial(worker: Worker, key: str, unzipped: str, mutation: tuple[Any, ...]) -> None:
    check_state(key, mutation, worker.run("state", unzipped, key == "native", mutation))


@at_both_lengths
def test_damaged_states_are_refused_and_the_instance_steps_on(
    worker: Worker, plant_fmu: tuple[str, str], examples: int
) -> None:
    _explore(examples, mutations, lambda mutation: _state_trial(worker, *plant_fmu, mutation))


def test_the_worker_reports_a_crash_and_a_hang_and_starts_again(worker: Worker) -> None:
    with pytest.raises(AssertionError, match=r"crash: the FMU killed the process \(exit code -6\)"):
        worker.run("die", "crash")
    with pytest.raises(AssertionError, match="hang: die"):
        worker.run("die", "hang", limit=1.0)
    assert worker.run("echo", "alive") == "alive"

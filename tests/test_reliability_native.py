"""The native FMU under values that overflow, tiny tolerances and crafted FMU states (issue 12).

Every call that could hang or crash runs in a forked child with a time limit (``in_child``): a
hang or a crash fails the test instead of stalling the run. The properties: no call fails to
return; a step that cannot be computed returns fmi2Error with a message naming the cause (the
variable or the tolerance) and the time; no output is NaN or inf under an OK status; a crafted
FMU state is refused, field by field, with a logged reason and the instance left as it was.

``test_native.test_sanitizers`` runs this module again on an ASan + UBSan build.
"""

from __future__ import annotations

import ctypes
import math
import multiprocessing
import re
import traceback
from collections.abc import Callable
from ctypes import c_double
from functools import cache
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, TypeVar

import pytest
from harness import fnv1a
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_native import FMI2_ERROR, FMI2_OK, FMI2_WARNING, REAL_OUTPUTS, Native, status

from twip_fmu.model.integrator import MIN_TOLERANCE
from twip_fmu.model.physics import STATE_NAMES
from twip_fmu.model.variables import BY_NAME, VALUE_REFERENCE
from twip_fmu.model.variables import PARAMETERS as PHYSICAL

pytestmark = pytest.mark.slow

VR = VALUE_REFERENCE
T = TypeVar("T")
#: Per call: the worst doStep (the budget of step attempts) takes about 1 s natively, a few under
#: the sanitizers.
TIME_LIMIT = 30.0
FMI2_LAST_SUCCESSFUL_TIME = 2
OUTPUT_VRS = [VR[n] for n in REAL_OUTPUTS]
#: The physical parameters (not the initial state's offsets x_0 ... Y_0, which take any value
#: a state takes).
PARAMETERS = [v.name for v in PHYSICAL]
#: Huge or tiny but finite: accepted by fmi2SetReal (no upper bounds), meaningless for the model.
EXTREME = [1e200, -1e200, 1e150, 1e308, -1.7976931348623157e308, 5e-324, 1e-300]


# -- a child process per call --------------------------------------------------------------


def _child(conn: Connection, target: Callable[..., Any], args: tuple[Any, ...]) -> None:
    try:
        conn.send((True, target(*args)))
    except BaseException:  # whatever the child raises, the parent reports it
        conn.send((False, traceback.format_exc()))
    conn.close()


def in_child(target: Callable[..., T], *args: Any, timeout: float = TIME_LIMIT) -> T:
    """``target(*args)`` in a forked child: its result, or the test fails on a hang, a crash or
    an exception in the child."""
    context = multiprocessing.get_context("fork")
    receive, send = context.Pipe(duplex=False)
    child = context.Process(target=_child, args=(send, target, args))
    child.start()
    send.close()
    try:
        if not receive.poll(timeout):
            child.kill()
            pytest.fail(f"{target.__name__}{args!r} did not return within {timeout} s (a hang)")
        try:
            ok, value = receive.recv()
        except EOFError:
            child.join(timeout)
            pytest.fail(f"{target.__name__}{args!r} crashed the host (exit code {child.exitcode})")
    finally:
        child.join(timeout)
        receive.close()
    if not ok:
        pytest.fail(f"{target.__name__}{args!r} raised in the child:\n{value}")
    return value  # type: ignore[no-any-return]


# -- what a child does -----------------------------------------------------------------------


def _last_successful_time(n: Native) -> float:
    value = c_double()
    n.fmu.dll.fmi2GetRealStatus(n.fmu.component, FMI2_LAST_SUCCESSFUL_TIME, ctypes.byref(value))
    return value.value


def _outputs(n: Native) -> tuple[int, list[float]]:
    values = (c_double * len(OUTPUT_VRS))()
    vrs = (ctypes.c_uint * len(OUTPUT_VRS))(*OUTPUT_VRS)
    # The C function itself: fmpy raises on fmi2Error and the values would be lost.
    code = n.fmu.dll.fmi2GetReal(n.fmu.component, vrs, len(OUTPUT_VRS), values)
    return int(code), list(values)


def run_steps(
    unzipped: Path,
    starts: dict[str, float],
    tolerance: float | None,
    steps: list[tuple[float, dict[str, float]]],
) -> dict[str, Any]:
    """Set starts, initialize, then doStep each (size, inputs set before it) until one fails."""
    n = Native(unzipped, logging=False)
    try:
        n.set(**starts)
        setup = status(n.fmu.setupExperiment, tolerance, 0.0)
        n.fmu.enterInitializationMode()
        n.fmu.exitInitializationMode()
        t, codes = 0.0, []
        for size, inputs in steps:
            if inputs:
                n.set(**inputs)
            codes.append(status(n.fmu.doStep, t, size))
            if codes[-1] != FMI2_OK:
                break
            t += size
        read, outputs = _outputs(n)
        return {
            "setup": setup,
            "codes": codes,
            "t": t,
            "messages": n.messages,
            "last_successful": _last_successful_time(n),
            "read": read,
            "outputs": outputs,
        }
    finally:
        n.fmu.freeInstance()


def _assert_failed_with(result: dict[str, Any], *names: str) -> str:
    """The last step failed with fmi2Error; its message names the time and each of names; no
    output read with an OK status is NaN or inf; LastSuccessfulTime is the failed step's start."""
    assert result["codes"][-1] == FMI2_ERROR, result
    errors = [m for s, m in result["messages"] if s == FMI2_ERROR and m.startswith("doStep")]
    assert errors, f"a failed step logs why: {result['messages']}"
    message = errors[-1]
    assert message.startswith(f"doStep failed at t = {result['t']!r}:"), message
    for name in names:
        assert re.search(rf"\b{re.escape(name)}\b", message), (name, message)
    if result["read"] == FMI2_OK:
        assert all(math.isfinite(v) for v in result["outputs"]), result["outputs"]
    assert result["last_successful"] == result["t"]
    return message


# -- values accepted as valid that overflow the equations ---------------------------------------


OVERFLOWS = {
    "m_B=1e200, phi=0.1": ({"m_B": 1e200, "phi": 0.1}, "m_B"),
    "d=1e200, phi=0.1": ({"d": 1e200, "phi": 0.1}, "d"),
    "psi_dot=1e150": ({"psi_dot": 1e150}, "psi_dot"),
    "psi_dot=1e160": ({"psi_dot": 1e160}, "psi_dot"),
    "phi_dot=1e308": ({"phi_dot": 1e308}, "phi_dot"),
    "x_dot=-1e300": ({"x_dot": -1e300}, "x_dot"),
}


@pytest.mark.parametrize("case", OVERFLOWS.values(), ids=OVERFLOWS.keys())
def test_bad_overflowing_value_fails_the_step_naming_it(
    native_unzipped: Path, case: tuple[dict[str, float], str]
) -> None:
    starts, name = case
    result = in_child(run_steps, native_unzipped, starts, None, [(1e-3, {})] * 3)
    _assert_failed_with(result, name)


def test_bad_torque_that_overflows_fails_mid_run(native_unzipped: Path) -> None:
    """Steps that succeed, then a finite torque of 1e300: the step fails naming tau_L, and
    LastSuccessfulTime is the end of the last good step, not the failed one's."""
    steps = [(1e-3, {})] * 5 + [(1e-3, {"tau_L": 1e300})]
    result = in_child(run_steps, native_unzipped, {"phi": 0.05}, None, steps)
    assert result["codes"][:5] == [FMI2_OK] * 5
    _assert_failed_with(result, "tau_L")
    assert result["last_successful"] == pytest.approx(5e-3, abs=1e-15)


def test_bad_budget_of_step_attempts_ends_a_long_step(native_unzipped: Path) -> None:
    """1e4 s of a fast spin (g = 0, so it never falls): more steps than the budget allows; the
    call returns within about a second with the step size and the tolerance."""
    starts = {"g": 0.0, "x_dot": 1.0, "psi_dot": 1e4}
    message = _assert_failed_with(in_child(run_steps, native_unzipped, starts, None, [(1e4, {})]))
    assert "step attempts" in message and "tolerance 1e-10" in message


@pytest.mark.parametrize("tolerance", [1e-15, 1e-30, 1e-200, 5e-324])
def test_bad_tiny_tolerance_is_raised_to_the_minimum(
    native_unzipped: Path, tolerance: float
) -> None:
    """A warning naming the tolerance and the minimum; then exactly the run at the minimum."""
    steps = [(0.05, {})] * 20
    tiny = in_child(run_steps, native_unzipped, {"phi": 0.1}, tolerance, steps)
    floor = in_child(run_steps, native_unzipped, {"phi": 0.1}, MIN_TOLERANCE, steps)
    assert tiny["setup"] == FMI2_WARNING and floor["setup"] == FMI2_OK
    assert [m for s, m in tiny["messages"] if s == FMI2_WARNING] == [
        f"setupExperiment: tolerance = {tolerance!r} is below {MIN_TOLERANCE:g}, the smallest "
        f"DOP853 can honour in double precision; using {MIN_TOLERANCE:g}"
    ]
    assert tiny["codes"] == floor["codes"] and set(tiny["codes"]) == {FMI2_OK}
    assert tiny["outputs"] == floor["outputs"]


def _read_calculated(unzipped: Path, starts: dict[str, float]) -> tuple[int, list[str]]:
    n = Native(unzipped, logging=False)
    try:
        n.set(**starts)
        code = status(n.fmu.getReal, [VR["E"]])
        return code, n.errors()
    finally:
        n.fmu.freeInstance()


def test_bad_calculated_output_that_overflows_is_an_error(native_unzipped: Path) -> None:
    """E at a yaw rate of 1e160 (its square overflows): fmi2Error naming E and psi_dot."""
    code, errors = in_child(_read_calculated, native_unzipped, {"psi_dot": 1e160})
    assert code == FMI2_ERROR
    assert re.match(r"getReal: E = (inf|nan) is not finite at t = 0.0", errors[-1]), errors
    assert "psi_dot = 1e+160 [rad/s]" in errors[-1]


# -- Model Exchange ----------------------------------------------------------------------------


def run_me(unzipped: Path, parameters: dict[str, float], states: list[float]) -> dict[str, Any]:
    """Model Exchange: set parameters, states, then read derivatives and the indicator."""
    n = Native(unzipped, "ME", logging=False)
    try:
        n.set(**parameters)
        n.initialize()
        n.fmu.enterContinuousTimeMode()
        x = (c_double * len(states))(*states)
        set_code = status(n.fmu.setContinuousStates, x, len(states))
        dx = (c_double * len(STATE_NAMES))()
        z = (c_double * 1)()
        der_code = status(n.fmu.getDerivatives, dx, len(dx))
        ind_code = status(n.fmu.getEventIndicators, z, 1)
        read, outputs = _outputs(n)
        return {
            "set": set_code,
            "der": der_code,
            "ind": ind_code,
            "dx": list(dx),
            "z": z[0],
            "read": read,
            "outputs": outputs,
            "errors": n.errors(),
        }
    finally:
        n.fmu.freeInstance()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("index", [0, 2, 4])
def test_me_non_finite_continuous_state_is_refused(
    native_unzipped: Path, bad: float, index: int
) -> None:
    states = [0.0, 0.1, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    states[index] = bad
    result = in_child(run_me, native_unzipped, {}, states)
    assert result["set"] == FMI2_ERROR
    assert result["errors"][0] == (
        f"setContinuousStates rejected: {STATE_NAMES[index]} = {bad!r} is not a finite number; "
        f"valid: any finite value [{BY_NAME[STATE_NAMES[index]].unit}]"
    )
    # Refused, not applied: the instance is failed, as after any rejected value.
    assert result["der"] == FMI2_ERROR and result["ind"] == FMI2_ERROR


finite_state = st.one_of(
    st.sampled_from(EXTREME), st.floats(-3.0, 3.0), st.floats(allow_nan=False, allow_infinity=False)
)


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    states=st.lists(finite_state, min_size=8, max_size=8),
    parameter=st.sampled_from(PARAMETERS),
    value=st.sampled_from([1.0, *EXTREME[2:]]),
)
def test_me_derivatives_are_finite_or_an_error(
    native_unzipped: Path, states: list[float], parameter: str, value: float
) -> None:
    """Any finite states, any parameter huge or tiny: OK with finite derivatives, indicator and
    outputs, or fmi2Error with a message naming the derivative that is not finite."""
    # abs: keep the parameter legal (g >= 0, the others > 0), only its magnitude extreme.
    result = in_child(run_me, native_unzipped, {parameter: abs(value)}, states)
    assert result["set"] == FMI2_OK
    if result["der"] == FMI2_OK:
        assert all(math.isfinite(v) for v in result["dx"])
    else:
        assert result["der"] == FMI2_ERROR
        assert any(
            re.match(
                r"getDerivatives: der\(\w+\) = -?(nan|inf) is not finite at "
                r"t = 0.0; ",
                m,
            )
            for m in result["errors"]
        ), result["errors"]
    assert result["ind"] == FMI2_OK and math.isfinite(result["z"])
    if result["read"] == FMI2_OK:
        assert all(math.isfinite(v) for v in result["outputs"])


# -- a fuzz of calls with extreme values and tiny tolerances ----------------------------------


#: Positive, so that every parameter takes it; legal, so that fmi2SetReal does.
extreme_value = st.one_of(
    st.sampled_from([abs(v) for v in EXTREME]),
    st.floats(min_value=1e100, max_value=1.7976931348623157e308),
    st.floats(min_value=5e-324, max_value=1e-100),
)
tolerance = st.one_of(
    st.none(),
    st.sampled_from([1e-14, 1e-15, 1e-30, 1e-200, 5e-324]),
    st.floats(min_value=1e-16, max_value=1e-6),
)
step_size = st.sampled_from([1e-3, 0.1, 1.0])


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    starts=st.dictionaries(
        st.sampled_from(
            ["m_B", "m_W", "L", "R", "I_1", "I_2", "I_3", "d", "x_dot", "psi_dot", "phi_dot", "X"]
        ),
        extreme_value,
        max_size=3,
    ),
    phi=st.floats(-1.5, 1.5),
    tol=tolerance,
    steps=st.lists(
        st.tuples(
            step_size,
            st.one_of(
                st.just({}),
                st.fixed_dictionaries({"tau_L": st.one_of(extreme_value, st.floats(-2.0, 2.0))}),
            ),
        ),
        min_size=1,
        max_size=4,
    ),
)
def test_bad_fuzz_extreme_values_and_tolerances_never_hang(
    native_unzipped: Path,
    starts: dict[str, float],
    phi: float,
    tol: float | None,
    steps: list[tuple[float, dict[str, float]]],
) -> None:
    """Huge-but-finite parameters, start values and torques, tiny tolerances: every call returns
    in time; each step is OK or fmi2Error with a 'doStep failed at t = ...' message; no NaN or
    inf under an OK status; LastSuccessfulTime is where the last good step ended."""
    result = in_child(run_steps, native_unzipped, {**starts, "phi": phi}, tol, steps)
    assert result["setup"] in (FMI2_OK, FMI2_WARNING)
    assert set(result["codes"][:-1]) <= {FMI2_OK}
    if result["codes"][-1] != FMI2_OK:
        _assert_failed_with(result)
    elif result["read"] == FMI2_OK:
        assert all(math.isfinite(v) for v in result["outputs"])
    assert result["last_successful"] == result["t"]


# -- crafted FMU states ------------------------------------------------------------------------


@cache
def _defines(unzipped: Path) -> dict[str, int]:
    text = "".join(
        (unzipped / "sources" / name).read_text() for name in ("twip_model.h", "twip_dop853.h")
    )
    return {k: int(v) for k, v in re.findall(r"#define (TWIP_\w+) (\d+)\b", text)}


def state_layout(unzipped: Path) -> type[ctypes.Structure]:
    """model_state of twip_fmi2.c as ctypes, sized from the generated headers (the test of the
    serialized size below catches a drift)."""
    d = _defines(unzipped)
    n, rows = d["TWIP_N_STATES"], d["TWIP_DOP853_ROWS"]

    class Solver(ctypes.Structure):
        _fields_ = (
            [(f, c_double) for f in ("rtol", "atol", "h_max", "h", "t")]
            + [
                ("y", c_double * n),
                ("err_prev", c_double),
                ("event_time", c_double),
                ("k", c_double * n),
                ("segment_t0", c_double),
                ("segment_h", c_double),
                ("rows", c_double * (n * rows)),
                ("key", c_double),
                ("steps", c_double),
                ("rejected", c_double),
            ]
            + [
                (f, c_double)
                for f in ("has_h", "has_event", "has_k", "has_segment", "has_key", "just_rejected")
            ]
        )

    class State(ctypes.Structure):
        _fields_ = [
            ("values", c_double * d["TWIP_N_VARIABLES"]),
            ("y", c_double * n),
            ("k", c_double * d["TWIP_N_COEFFICIENTS"]),
            ("time", c_double),
            ("time_slack", c_double),
            ("tolerance", c_double),
            ("rhs_inputs", c_double * d["TWIP_N_INPUTS"]),
            ("rhs_id", c_double),
            ("solver", Solver),
            ("phase", ctypes.c_int),
            ("fallen", ctypes.c_int),
            ("failed", ctypes.c_int),
            ("type", ctypes.c_int),
            ("guid", ctypes.c_char * 40),
            ("failure", ctypes.c_char * d["TWIP_MESSAGE_SIZE"]),
        ]

    return State


HEADER = 64  # magic[8], guid[40], size, checksum (unsigned long long each)


def reseal(serialized: bytes) -> bytes:
    """The bytes with the header's checksum made to match the (tampered) state again."""
    body = serialized[HEADER:]
    return serialized[:56] + fnv1a(body).to_bytes(8, "little") + body


#: Field edits that make a state invalid: (path, value). A path is "field", "field[i]" or
#: "solver.field[i]"; every one must be refused.
def _bad_edits() -> list[tuple[str, Any]]:
    edits: list[tuple[str, Any]] = []
    for name in PARAMETERS:
        var = BY_NAME[name]
        edits += [(f"values[{VR[name]}]", v) for v in (math.nan, math.inf, -15.0)]
        if var.min_exclusive:
            edits.append((f"values[{VR[name]}]", 0.0))
    edits += [(f"values[{VR[n]}]", v) for n in ("tau_L", "tau_R") for v in (math.nan, -math.inf)]
    edits += [(f"values[{VR[n]}]", 1.0) for n in ("x", "E", "fallen")]
    edits += [(f"y[{i}]", v) for i in range(len(STATE_NAMES)) for v in (math.nan, math.inf)]
    edits += [("k[0]", math.nan), ("k[3]", "double"), ("k[7]", math.inf)]
    edits += [
        ("time", math.nan),
        ("time", math.inf),
        ("time_slack", 0.5),
        ("tolerance", 0.0),
        ("tolerance", 1e-200),
        ("tolerance", math.nan),
        ("tolerance", 2.0),
        ("rhs_inputs[0]", math.inf),
        ("rhs_inputs[1]", math.nan),
        ("rhs_id", -1.0),
        ("rhs_id", 0.5),
        ("rhs_id", math.nan),
    ]
    edits += [(f"solver.{f}", v) for f in ("rtol", "atol") for v in (math.nan, 0.0, 1e-200, 2.0)]
    edits += [("solver.h_max", 1.0), ("solver.h_max", math.nan)]
    edits += [("solver.h", v) for v in (0.0, math.nan, -1e-3, 1.0, math.inf)]
    edits += [
        ("solver.t", math.nan),
        ("solver.y[2]", math.nan),
        ("solver.y[5]", math.inf),
        ("solver.err_prev", math.nan),
        ("solver.err_prev", 0.0),
        ("solver.err_prev", 2.0),
        ("solver.k[1]", math.nan),
        ("solver.segment_t0", math.nan),
        ("solver.segment_t0", 1e9),
        ("solver.segment_h", 0.0),
        ("solver.segment_h", math.nan),
        ("solver.segment_h", 1.0),
        ("solver.rows[17]", math.nan),
        ("solver.rows[0]", math.inf),
        ("solver.key", "plus one"),
        ("solver.steps", -1.0),
        ("solver.steps", 0.5),
        ("solver.rejected", math.nan),
    ]
    edits += [
        (f"solver.{f}", v)
        for f in ("has_h", "has_event", "has_k", "has_segment", "has_key", "just_rejected")
        for v in (0.5, 2.0, math.nan)
    ]
    edits += [("phase", v) for v in (7, -1, 99, 3, 4)]  # 3, 4: Model Exchange phases
    edits += [
        ("fallen", 2),
        ("fallen", 1),
        ("failed", 2),
        ("failed", 1),
        ("type", 0),
        ("type", 5),
        ("guid", b"00000000-0000-0000-0000-000000000000"),
        ("failure", b"A" * 511 + b"\x01"),
        ("failure", b"\x07bell"),
    ]
    return edits


BAD_EDITS = _bad_edits()


def _edit(state: ctypes.Structure, path: str, value: Any) -> None:
    match = re.fullmatch(r"(?:(solver)\.)?(\w+)(?:\[(\d+)\])?", path)
    assert match is not None, path
    owner = state.solver if match[1] else state
    field, index = match[2], match[3]
    if index is None:
        if value == "plus one":
            value = getattr(owner, field) + 1.0
        setattr(owner, field, value)
        return
    array = getattr(owner, field)
    if value == "double":
        value = 2.0 * array[int(index)] + 1.0
    array[int(index)] = value


def _running_state(n: Native) -> None:
    """An instance with every solver field in use: held inputs, a few steps ahead."""
    n.set(phi=0.2, tau_L=0.1)
    n.initialize()
    for i in range(5):
        n.fmu.doStep(i * 1e-3, 1e-3)


def craft(unzipped: Path, edits: list[tuple[str, Any]], through: str) -> dict[str, Any]:
    """A running instance's state with edits, given back through fmi2SetFMUstate or
    fmi2DeSerializeFMUstate: the status, the log and whether the instance changed."""
    n = Native(unzipped, logging=False)
    try:
        _running_state(n)
        layout = state_layout(unzipped)
        saved = n.fmu.getFMUstate()
        serialized = bytes(n.fmu.serializeFMUstate(saved))
        assert len(serialized) == HEADER + ctypes.sizeof(layout), "the layout drifted"
        state = layout.from_buffer_copy(serialized[HEADER:])
        for path, value in edits:
            _edit(state, path, value)
        if through == "set":
            ctypes.memmove(saved, ctypes.addressof(state), ctypes.sizeof(state))
            code = status(n.fmu.setFMUstate, saved)
        else:
            crafted = reseal(serialized[:HEADER] + bytes(state))
            code = status(n.fmu.deSerializeFMUstate, crafted)
            if code == FMI2_OK:  # a state accepted as bytes must also be one to set
                code = status(n.fmu.setFMUstate, n.fmu.deSerializeFMUstate(crafted))
        after = bytes(n.fmu.serializeFMUstate(n.fmu.getFMUstate()))
        step = status(n.fmu.doStep, 5e-3, 1e-3)
        read, outputs = _outputs(n)
        return {
            "code": code,
            "errors": n.errors(),
            "unchanged": after == serialized,
            "step": step,
            "read": read,
            "outputs": outputs,
        }
    finally:
        n.fmu.freeInstance()


def _assert_refused(result: dict[str, Any], caller: str) -> None:
    assert result["code"] == FMI2_ERROR
    assert result["errors"] and result["errors"][0].startswith(f"{caller} rejected: ")
    assert result["errors"][0].endswith("; the instance is unchanged"), result["errors"]
    assert result["unchanged"]
    assert result["step"] == FMI2_OK and result["read"] == FMI2_OK


@pytest.mark.parametrize("through", ["set", "deserialize"])
def test_state_untouched_round_trip_is_accepted(native_unzipped: Path, through: str) -> None:
    """The layout above is the FMU's: without edits the state goes back in and is the same."""
    result = in_child(craft, native_unzipped, [], through)
    assert result["code"] == FMI2_OK and result["unchanged"] and result["errors"] == []


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(edit=st.sampled_from(BAD_EDITS), through=st.sampled_from(["set", "deserialize"]))
def test_state_crafted_field_is_refused(
    native_unzipped: Path, edit: tuple[str, Any], through: str
) -> None:
    """Any field made invalid (NaN, inf, out of range, inconsistent with the rest, another
    FMU's): refused with a reason, the instance as it was and still stepping."""
    result = in_child(craft, native_unzipped, [edit], through)
    _assert_refused(result, "setFMUstate" if through == "set" else "deSerializeFMUstate")


@pytest.mark.parametrize(
    "edit",
    [
        ("values[0]", -15.0),
        ("solver.h", 0.0),
        ("solver.h", math.nan),
        ("solver.segment_h", 0.0),
        ("k[0]", math.nan),
        ("phase", 7),
    ],
    ids=["m_B=-15", "h=0", "h=nan", "segment_h=0", "k=nan", "phase=7"],
)
def test_state_issue_examples_are_refused_naming_the_field(
    native_unzipped: Path, edit: tuple[str, Any]
) -> None:
    result = in_child(craft, native_unzipped, [edit], "deserialize")
    _assert_refused(result, "deSerializeFMUstate")
    word = {
        "values[0]": "m_B = -15.0 [kg] is out of range",
        "solver.h": "solver step size h",
        "solver.segment_h": "segment_h",
        "k[0]": "coefficients",
        "phase": "phase (7)",
    }
    assert word[edit[0]] in result["errors"][0]


def _deserialize(unzipped: Path, tamper: str) -> dict[str, Any]:
    n = Native(unzipped, logging=False)
    try:
        _running_state(n)
        good = bytes(n.fmu.serializeFMUstate(n.fmu.getFMUstate()))
        bad = {
            "truncated": good[:-1],
            "extended": good + b"\0",
            "empty": b"",
            "bit flip": good[:200] + bytes([good[200] ^ 0x10]) + good[201:],
            "header guid": reseal(good[:8] + b"0" * 36 + good[44:]),
            "magic": good[:4] + b"XXXX" + good[8:],
            "zeros": bytes(len(good)),
        }[tamper]
        code = status(n.fmu.deSerializeFMUstate, bad)
        after = bytes(n.fmu.serializeFMUstate(n.fmu.getFMUstate()))
        return {
            "code": code,
            "errors": n.errors(),
            "unchanged": after == good,
            "step": status(n.fmu.doStep, 5e-3, 1e-3),
        }
    finally:
        n.fmu.freeInstance()


@pytest.mark.parametrize(
    "tamper", ["truncated", "extended", "empty", "bit flip", "header guid", "magic", "zeros"]
)
def test_state_bad_bytes_are_refused_with_the_reason(native_unzipped: Path, tamper: str) -> None:
    result = in_child(_deserialize, native_unzipped, tamper)
    assert result["code"] == FMI2_ERROR and result["unchanged"] and result["step"] == FMI2_OK
    reason = {
        "truncated": "wrong size",
        "extended": "wrong size",
        "empty": "wrong size",
        "bit flip": "checksum",
        "header guid": "another FMU",
        "magic": "another FMU",
        "zeros": "another FMU",
    }[tamper]
    assert reason in result["errors"][-1]


def test_state_legal_edit_is_applied(native_unzipped: Path) -> None:
    """Strict is not rigid: another finite x and a torque in range make a valid state."""
    result = in_child(craft, native_unzipped, [("y[0]", 12.5), ("values[9]", 0.5)], "deserialize")
    assert result["code"] == FMI2_OK and not result["unchanged"]
    assert result["step"] == FMI2_OK and result["errors"] == []

"""The FMI 3.0 native FMU (twip_fmu.build.native.fmi3): validated, the FMI 2.0 FMU's numbers in
fmpy and in a C host without Python, the fall as an event, its state, bad input, sanitizers.

The FMI 2.0 native FMU (the session fixture ``native_fmu``) is the reference: the FMI 3.0 one
runs the same C through a thin adapter, so in Co-Simulation they agree to round-off at the same
tolerance; Model Exchange through fmpy's CVode is held to 1e-9 of scipy's reference
(tests/test_native.py's cases and checks). ``test_sanitizers`` reruns this module's ``test_cs_``,
``test_me_``, ``test_state_`` and ``test_bad_`` tests against an AddressSanitizer and
UndefinedBehaviorSanitizer build (TWIP_FMI3_FMU points the fixture at it) and runs the C host
built with the sanitizers; ``test_valgrind_host`` runs the C host under memcheck.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from ctypes import c_double
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu
from harness import (
    SANITIZER_FLAGS,
    compile_c_host,
    compile_from_sources_with_fmpy,
    fnv1a,
    host_final,
    memcheck,
    run_c_host,
    run_sanitized_pytest,
    zip_fmu,
)
from test_native import (
    AGREEMENT,
    CASES,
    Case,
    PiecewiseReference,
    assert_agrees,
    run_cs,
    run_me,
)

from twip_fmu.analysis.reference import simulate_reference
from twip_fmu.build.native.build import compile_binary
from twip_fmu.build.native.fmi3 import (
    C_FILES,
    FALL_INDICATOR_VR,
    LINUX64_FMI3,
    MODEL_IDENTIFIER,
    TIME_VR,
    build_fmi3_fmu,
)
from twip_fmu.build.native.model_description import DERIVATIVE_VR
from twip_fmu.model.physics import TABLE1
from twip_fmu.model.variables import INPUTS, STATES, VALUE_REFERENCE, VARIABLES

VR = VALUE_REFERENCE
SANITIZED = os.environ.get("TWIP_FMI3_FMU")
REAL_OUTPUTS = [v.name for v in VARIABLES if v.causality == "output" and v.type == "Real"]
HOST = Path(__file__).with_name("host_fmi3.c")
SCHEMA = Path(sys.modules["fmpy"].__file__).parent / "schema" / "fmi3"  # type: ignore[arg-type]
#: Serialized state: the header (magic, GUID, size, checksum), then model_state, whose first
#: fields are values[] (one double per variable of the C table) and y[] (the states).
HEADER_SIZE = 8 + 40 + 8 + 8
N_TABLE = len(DERIVATIVE_VR) + len(VARIABLES)


@pytest.fixture(scope="session")
def fmi3_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if SANITIZED:
        return Path(SANITIZED)
    return build_fmi3_fmu(tmp_path_factory.mktemp("fmi3") / f"{MODEL_IDENTIFIER}.fmu", win64=False)


@pytest.fixture(scope="session")
def fmi3_unzipped(fmi3_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return Path(extract(str(fmi3_fmu), str(tmp_path_factory.mktemp("fmi3_unzipped"))))


def _library(unzipped: Path) -> Path:
    return unzipped / "binaries" / LINUX64_FMI3.platform / f"{MODEL_IDENTIFIER}.so"


def _token(unzipped: Path) -> str:
    return str(read_model_description(str(unzipped)).instantiationToken)


# -- the FMU as a file -------------------------------------------------------------------------


def test_validate_fmu_reports_no_problems(fmi3_fmu: Path) -> None:
    assert validate_fmu(str(fmi3_fmu)) == []


def test_terminals_validate_and_name_the_inputs_and_states(fmi3_unzipped: Path) -> None:
    from lxml import etree

    path = fmi3_unzipped / "terminalsAndIcons" / "terminalsAndIcons.xml"
    schema = etree.XMLSchema(etree.parse(str(SCHEMA / "fmi3TerminalsAndIcons.xsd")))
    document = etree.parse(str(path))
    assert schema.validate(document), schema.error_log
    members = {
        t.get("name"): [m.get("variableName") for m in t]
        for t in ET.parse(path).getroot().iter("Terminal")
    }
    assert members == {
        "wheel_torques": [v.name for v in INPUTS],
        "states": [v.name for v in STATES],
    }


def test_same_variables_as_the_fmi2_fmu(fmi3_fmu: Path, native_fmu: Path) -> None:
    md3, md2 = read_model_description(str(fmi3_fmu)), read_model_description(str(native_fmu))
    assert md3.fmiVersion == "3.0" and md3.coSimulation and md3.modelExchange
    two = {v.valueReference: v for v in md2.modelVariables}
    three = {v.valueReference: v for v in md3.modelVariables}
    assert set(three) == set(two) | {FALL_INDICATOR_VR, TIME_VR}
    for vr, v in two.items():
        w = three[vr]
        assert (w.name, w.causality, w.variability, w.unit, w.start, w.min, w.max) == (
            v.name,
            v.causality,
            v.variability,
            v.unit,
            v.start,
            v.min,
            v.max,
        ), v.name
        if v.derivative is not None:
            assert w.derivative.valueReference == v.derivative.valueReference
    assert three[TIME_VR].causality == "independent"
    assert [e.variable.valueReference for e in md3.eventIndicators] == [FALL_INDICATOR_VR]
    assert md3.coSimulation.hasEventMode and md3.coSimulation.mightReturnEarlyFromDoStep
    units = {u.name for u in md3.unitDefinitions}
    assert {v.unit for v in md3.modelVariables if v.unit} <= units


def test_binary_exports_fmi3_only(fmi3_unzipped: Path) -> None:
    """twip_fmi2.c is compiled in, its functions renamed and hidden: a host that looks for
    FMI 2.0 symbols finds none."""
    nm = subprocess.run(
        ["nm", "-D", "--defined-only", str(_library(fmi3_unzipped))],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    names = [line.split()[-1] for line in nm.splitlines() if line.strip()]
    assert names and all(n.startswith("fmi3") for n in names), names
    assert len(names) == 75


@pytest.mark.slow
def test_compiles_from_sources_with_fmpy(fmi3_fmu: Path, tmp_path: Path) -> None:
    """`fmpy compile` (CMake, all warnings as errors) builds the binary from
    sources/buildDescription.xml alone; it computes the same numbers as the binary built here."""
    source_only = compile_from_sources_with_fmpy(fmi3_fmu, tmp_path)
    case = CASES["drive_and_turn"]
    compiled, prebuilt = run_cs(source_only, case), run_cs(fmi3_fmu, case)
    for name in REAL_OUTPUTS:
        np.testing.assert_array_equal(compiled[name], prebuilt[name], err_msg=name)


# -- Co-Simulation and Model Exchange through fmpy ---------------------------------------------


@pytest.mark.parametrize("case", CASES.values(), ids=CASES)
def test_cs_equals_the_fmi2_fmu(fmi3_fmu: Path, native_fmu: Path, case: Case) -> None:
    """The same steps at the same tolerance: the FMI 2.0 FMU's numbers, bit for bit."""
    three, two = run_cs(fmi3_fmu, case), run_cs(native_fmu, case)
    np.testing.assert_array_equal(three["time"], two["time"])
    for name in (*REAL_OUTPUTS, "fallen"):
        np.testing.assert_array_equal(three[name], two[name], err_msg=name)


def test_cs_tolerance_reaches_the_solver(fmi3_fmu: Path, native_fmu: Path) -> None:
    case = CASES["tilt"]
    three = run_cs(fmi3_fmu, case, 1e-12)
    np.testing.assert_array_equal(three["phi"], run_cs(native_fmu, case, 1e-12)["phi"])
    assert not np.array_equal(three["phi"], run_cs(fmi3_fmu, case)["phi"])
    assert_agrees(three, PiecewiseReference(case), AGREEMENT)


@pytest.mark.parametrize("event_mode", [False, True], ids=["early return", "and event mode"])
def test_cs_early_return_at_the_fall(fmi3_fmu: Path, native_fmu: Path, event_mode: bool) -> None:
    """With earlyReturnAllowed the step stops where the fall is located: at the reference's
    fall time, the body on the ground; before and after, the FMI 2.0 FMU's outputs."""
    case = CASES["tilt"]
    early = run_cs(fmi3_fmu, case, early_return_allowed=True, use_event_mode=event_mode)
    plain = run_cs(native_fmu, case)
    t_fall = simulate_reference((0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0, 0.0), 2.5, TABLE1).t_fall
    assert t_fall is not None
    off_grid = np.flatnonzero(np.abs(early["time"] * 1e3 - np.round(early["time"] * 1e3)) > 1e-6)
    assert len(off_grid) == (2 if event_mode else 1)  # fmpy records the event instant twice
    at = early[off_grid[0]]
    assert abs(at["time"] - t_fall) < 1e-9
    assert at["fallen"] and abs(at["phi"]) == math.pi / 2 and at["x_dot"] == 0.0
    on_grid = np.delete(early, off_grid)
    np.testing.assert_array_equal(on_grid["time"], plain["time"])
    for name in REAL_OUTPUTS:
        np.testing.assert_array_equal(on_grid[name], plain[name], err_msg=name)


@pytest.mark.parametrize("case", CASES.values(), ids=CASES)
def test_me_cvode_agrees_with_the_reference(fmi3_fmu: Path, case: Case) -> None:
    assert_agrees(run_me(fmi3_fmu, case), PiecewiseReference(case), AGREEMENT)


def test_me_event_indicator_and_fall(fmi3_unzipped: Path) -> None:
    """The event indicator is the variable fall_indicator; at its zero, updateDiscreteStates
    puts the body on the ground."""
    fmu = _model(fmi3_unzipped)
    try:
        fmu.setFloat64([VR["phi"]], [1.5])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.updateDiscreteStates()
        fmu.enterContinuousTimeMode()
        indicator = (c_double * 1)()
        fmu.getEventIndicators(indicator, 1)
        (as_variable,) = fmu.getFloat64([FALL_INDICATOR_VR])
        assert indicator[0] == as_variable == math.pi / 2 - 1.5
        x = (c_double * len(STATES))()
        fmu.getContinuousStates(x, len(x))
        x[[v.name for v in STATES].index("phi")] = 1.6
        fmu.setContinuousStates(x, len(x))
        fmu.enterEventMode()
        _, _, _, changed, _, _ = fmu.updateDiscreteStates()
        assert changed
        phi, fallen = fmu.getFloat64([VR["phi"]])[0], fmu.getBoolean([VR["fallen"]])[0]
        assert phi == math.pi / 2 and fallen
        assert fmu.getFloat64([FALL_INDICATOR_VR]) == [1.0]
        assert fmu.getFloat64([TIME_VR]) == [0.0]
    finally:
        fmu.terminate()
        fmu.freeInstance()


# -- FMU state ---------------------------------------------------------------------------------


def _slave(unzipped: Path, log: list[str] | None = None, **options: bool) -> FMU3Slave:
    fmu = FMU3Slave(
        guid=_token(unzipped),
        unzipDirectory=str(unzipped),
        modelIdentifier=MODEL_IDENTIFIER,
        instanceName="test",
    )
    fmu.instantiate(logMessage=_collect(log), **options)
    return fmu


@contextmanager
def _logged_slave(unzipped: Path, **options: bool) -> Iterator[tuple[FMU3Slave, list[str]]]:
    """A Co-Simulation instance (``_slave``) and its log, freed after the block."""
    log: list[str] = []
    fmu = _slave(unzipped, log, **options)
    try:
        yield fmu, log
    finally:
        fmu.freeInstance()


def _model(unzipped: Path, log: list[str] | None = None) -> FMU3Model:
    fmu = FMU3Model(
        guid=_token(unzipped),
        unzipDirectory=str(unzipped),
        modelIdentifier=MODEL_IDENTIFIER,
        instanceName="test",
    )
    fmu.instantiate(logMessage=_collect(log))
    return fmu


def _collect(log: list[str] | None):  # type: ignore[no-untyped-def]
    def logger(environment: object, status: int, category: bytes, message: bytes) -> None:
        if log is not None:
            log.append(message.decode())

    return logger


def _outputs(fmu: FMU3Slave) -> list[float]:
    return list(fmu.getFloat64([VR[n] for n in REAL_OUTPUTS]))


def _start(fmu: FMU3Slave, phi: float = 0.1) -> None:
    fmu.setFloat64([VR["phi"]], [phi])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def _serialize(fmu: FMU3Slave) -> bytes:
    state = fmu.getFMUState()
    data = bytes(fmu.serializeFMUState(state))
    fmu.freeFMUState(state)
    return data


def _refused(
    log: list[str], call: Callable[[], object], reason: str, match: str | None = None
) -> None:
    """``call`` fails (fmpy raises, its message matching ``match``) and logs a message that
    contains ``reason``."""
    log.clear()
    with pytest.raises(FMICallException, match=match):
        call()
    assert any(reason in m for m in log), (reason, log)


def _restore(fmu: FMU3Slave, data: bytes) -> None:
    state = fmu.deserializeFMUState(data)
    fmu.setFMUState(state)
    fmu.freeFMUState(state)


def test_state_serialize_round_trip_is_bit_identical(fmi3_unzipped: Path) -> None:
    with _logged_slave(fmi3_unzipped) as (fmu, _log):
        _start(fmu)
        for i in range(50):
            fmu.doStep(i * 1e-3, 1e-3)
        data = _serialize(fmu)
        for i in range(50, 400):
            fmu.doStep(i * 1e-3, 1e-3)
        first = _outputs(fmu)
        _restore(fmu, data)
        for i in range(50, 400):
            fmu.doStep(i * 1e-3, 1e-3)
        assert _outputs(fmu) == first


def test_state_keeps_the_event_mode(fmi3_unzipped: Path) -> None:
    """A state saved in Co-Simulation event mode restores into event mode."""
    with _logged_slave(fmi3_unzipped, eventModeUsed=True) as (fmu, _log):
        _start(fmu)
        data = _serialize(fmu)  # event mode: eventModeUsed starts there
        fmu.enterStepMode()
        fmu.doStep(0.0, 1e-3)
        _restore(fmu, data)
        with pytest.raises(FMICallException):
            fmu.doStep(0.0, 1e-3)
        fmu.enterStepMode()
        fmu.doStep(0.0, 1e-3)


def _resealed(data: bytes, offset: int, replacement: bytes) -> bytes:
    """The state with bytes at offset (into the state, after the header) replaced and the
    checksum recomputed: a crafted state the checksum does not catch."""
    body = bytearray(data[HEADER_SIZE:])
    body[offset : offset + len(replacement)] = replacement
    header = bytearray(data[:HEADER_SIZE])
    header[56:64] = fnv1a(bytes(body)).to_bytes(8, sys.byteorder)
    return bytes(header + body)


def test_state_bad_bytes_are_refused(fmi3_unzipped: Path) -> None:
    with _logged_slave(fmi3_unzipped) as (fmu, log):
        _start(fmu)
        fmu.doStep(0.0, 1e-3)
        data = _serialize(fmu)
        before = _outputs(fmu)
        nan = np.float64("nan").tobytes()
        crafted = {
            "damaged": data[:100] + bytes([data[100] ^ 1]) + data[101:],
            "short": data[:-1],
            "x is nan": _resealed(data, 8 * N_TABLE, nan),
            "m_B is negative": _resealed(data, 8 * VR["m_B"], np.float64(-1.0).tobytes()),
            "event mode flag": _resealed(
                data, len(data) - HEADER_SIZE - 8, (7).to_bytes(4, sys.byteorder)
            ),
        }
        reasons = {
            "damaged": "checksum",
            "short": "wrong size",
            "x is nan": "x = nan",
            "m_B is negative": "m_B = -1.0",
            "event mode flag": "event mode flag = 7",
        }
        for name, bad in crafted.items():
            _refused(log, lambda bad=bad: _restore(fmu, bad), reasons[name])
            assert _outputs(fmu) == before, name
        fmu.doStep(1e-3, 1e-3)  # the instance is unchanged and healthy


# -- bad input ---------------------------------------------------------------------------------


def test_bad_value_is_an_error_with_the_fmi2_reason(fmi3_unzipped: Path) -> None:
    with _logged_slave(fmi3_unzipped) as (fmu, log):
        _start(fmu)
        for vr, value, reason in (
            (VR["tau_L"], math.nan, "tau_L = nan is not a finite number"),
            (VR["m_B"], 2.0, "m_B can only be set before"),
            (FALL_INDICATOR_VR, 0.0, "fall_indicator is a calculated"),
            (TIME_VR, 1.0, "time is the independent variable"),
        ):
            _refused(log, lambda vr=vr, value=value: fmu.setFloat64([vr], [value]), reason)
        _refused(
            log,
            lambda: fmu.doStep(0.0, 1e-3),
            "doStep refused: an earlier call failed: setReal rejected: tau_L = nan",
        )
        fmu.reset()
        _start(fmu)
        fmu.doStep(0.0, 1e-3)


def test_bad_calls_are_refused(fmi3_unzipped: Path) -> None:
    with _logged_slave(fmi3_unzipped) as (fmu, log):
        _refused(
            log,
            lambda: fmu.getFloat64([VR["phi"]], nValues=2),
            "nValues = 2, but nValueReferences = 1",
        )
        for call, reason in (
            (fmu.enterStepMode, "enterStepMode: Co-Simulation event mode"),
            (lambda: fmu.getInt32([VR["phi"]]), "this FMU has no Int32"),
        ):
            _refused(log, call, reason)
        _start(fmu)
        for t, h, reason in (
            (0.5, 1e-3, "but the last step ended at 0.0"),
            (0.0, -1.0, "communicationStepSize = -1.0"),
            (0.0, math.inf, "communicationStepSize = inf"),
        ):
            # A discard (status 2), as FMI 2.0's.
            _refused(log, lambda t=t, h=h: fmu.doStep(t, h), reason, match="status 2")
        with pytest.raises(FMICallException):
            fmu.enterEventMode()  # no eventModeUsed
        fmu.doStep(0.0, 1e-3)
    bad = FMU3Slave(
        guid="{not-this-one}",
        unzipDirectory=str(fmi3_unzipped),
        modelIdentifier=MODEL_IDENTIFIER,
        instanceName="bad",
    )
    with pytest.raises(Exception, match="instantiate"):
        bad.instantiate()


# -- a C host without Python -------------------------------------------------------------------


def _host(tmp_path: Path, sanitize: bool = False) -> Path:
    exe = tmp_path / ("host_fmi3_asan" if sanitize else "host_fmi3")
    flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g"] if sanitize else []
    return compile_c_host(HOST, exe, *flags)


def _host_command(exe: Path, library: Path, token: str, mode: str, starts: str) -> list[str]:
    outputs = ",".join(str(VR[n]) for n in REAL_OUTPUTS)
    return [str(exe), str(library), token, mode, "2500", "0.001", starts, outputs]


def _final(stdout: str) -> dict[str, float]:
    by_vr = {int(k): float(v) for k, v in host_final(stdout).items()}
    return {v.name: by_vr[vr] for vr, v in enumerate(VARIABLES) if vr in by_vr}


@pytest.mark.parametrize("mode", ["cs", "cs-early"])
def test_c_host_computes_what_fmpy_does(
    fmi3_unzipped: Path, native_fmu: Path, tmp_path: Path, mode: str
) -> None:
    stdout = run_c_host(
        _host_command(
            _host(tmp_path),
            _library(fmi3_unzipped),
            _token(fmi3_unzipped),
            mode,
            f"{VR['phi']}=0.0001",
        )
    )
    assert "state ok" in stdout
    assert f"events {int(mode == 'cs-early')}" in stdout
    fmpy = run_cs(native_fmu, Case("tilt", 2.5, {"phi": 1e-4}))
    final = _final(stdout)
    for name in REAL_OUTPUTS:
        assert final[name] == fmpy[name][-1], name


def test_c_host_model_exchange_is_fmpys_euler(fmi3_unzipped: Path, tmp_path: Path) -> None:
    """Explicit Euler at 1 ms in the C host and in fmpy (its Euler solver) through the fall."""
    stdout = run_c_host(
        _host_command(
            _host(tmp_path),
            _library(fmi3_unzipped),
            _token(fmi3_unzipped),
            "me",
            f"{VR['phi']}=0.0001",
        )
    )
    assert "events 1" in stdout
    final = _final(stdout)
    assert final["phi"] == math.pi / 2
    fmpy = simulate_fmu(
        str(fmi3_unzipped),
        fmi_type="ModelExchange",
        solver="Euler",
        step_size=1e-3,
        output_interval=1e-3,
        stop_time=2.5,
        start_values={"phi": 1e-4},
    )
    for name in REAL_OUTPUTS:
        assert final[name] == pytest.approx(fmpy[name][-1], rel=1e-12, abs=1e-12), name


#: Start values whose first step fails on an overflow: the diagnosis runs under the checkers.
OVERFLOWING = {
    "m_B=1e200": f"{VR['m_B']}=1e200,{VR['phi']}=0.1",
    "phi_dot=1e308": f"{VR['phi_dot']}=1e308",
}
HOST_RUNS = [
    ("cs", f"{VR['phi']}=0.0001"),
    ("cs-early", f"{VR['phi']}=0.0001"),
    ("me", f"{VR['phi']}=0.0001"),
    *(("cs", s) for s in OVERFLOWING.values()),
]
HOST_IDS = ["cs", "cs-early", "me", *OVERFLOWING]


def _check_host_run(done: subprocess.CompletedProcess[str], starts: str) -> None:
    if starts in OVERFLOWING.values():
        assert done.returncode == 1, done.stderr  # the host's own failure
        assert "doStep failed at t = 0.0" in done.stderr
    else:
        assert done.returncode == 0, done.stderr
        assert _final(done.stdout)["phi"] == math.pi / 2


@pytest.mark.parametrize(("mode", "starts"), HOST_RUNS, ids=HOST_IDS)
def test_valgrind_host(fmi3_unzipped: Path, tmp_path: Path, mode: str, starts: str) -> None:
    """memcheck on the whole life of an instance: no invalid access, no undefined value used,
    nothing leaked, through the fall, an early return, events and failing steps."""
    done = memcheck(
        _host_command(_host(tmp_path), _library(fmi3_unzipped), _token(fmi3_unzipped), mode, starts)
    )
    _check_host_run(done, starts)
    assert "==" not in done.stderr, done.stderr


def _sanitized_fmu(fmu: Path, tmp_path: Path) -> tuple[Path, Path]:
    unzipped = Path(extract(str(fmu), str(tmp_path / "fmu")))
    compile_binary(
        unzipped / "sources",
        _library(unzipped),
        LINUX64_FMI3,
        extra_flags=SANITIZER_FLAGS,
        files=C_FILES,
    )
    return zip_fmu(unzipped, tmp_path / "sanitized.fmu"), unzipped


@pytest.mark.slow
@pytest.mark.skipif(bool(SANITIZED), reason="already the sanitized run")
def test_sanitizers(fmi3_fmu: Path, tmp_path: Path) -> None:
    """ASan + UBSan: the C host (built with them) on every run above, then this module's API
    tests in a child pytest with the runtime preloaded."""
    sanitized, unzipped = _sanitized_fmu(fmi3_fmu, tmp_path)
    env = {
        "ASAN_OPTIONS": "detect_leaks=1:exitcode=86",
        "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1:exitcode=87",
    }
    host = _host(tmp_path, sanitize=True)
    for mode, starts in HOST_RUNS:
        done = subprocess.run(
            _host_command(host, _library(unzipped), _token(unzipped), mode, starts),
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
            check=False,
        )
        assert "Sanitizer" not in done.stderr and "runtime error" not in done.stderr, done.stderr
        _check_host_run(done, starts)
    run_sanitized_pytest(
        "TWIP_FMI3_FMU",
        sanitized,
        [Path(__file__)],
        "(test_cs_ or test_me_ or test_state_ or test_bad_) and not fmi2",
        timeout=600,
    )


@pytest.mark.slow
def test_build_entry_points(tmp_path: Path) -> None:
    """``build_native_fmu(..., fmi_version=3)`` and ``build_fmu.py --native --fmi 3``."""
    from twip_fmu.build.native.build import build_native_fmu, main

    path = build_native_fmu(tmp_path / "a.fmu", fmi_version=3, win64=False)
    assert read_model_description(str(path)).fmiVersion == "3.0"
    assert main(["--fmi", "3", "--no-win64", "-o", str(tmp_path / "b.fmu")]) == 0
    assert read_model_description(str(tmp_path / "b.fmu")).fmiVersion == "3.0"
    with pytest.raises(SystemExit) as exit_:
        main(["--fmi", "4"])
    assert exit_.value.code == 2


# -- other FMI 3.0 importers on this machine ---------------------------------------------------


def test_ecos_runs_the_fmi3_fmu_as_fmpy_runs_the_fmi2_one(fmi3_fmu: Path, native_fmu: Path) -> None:
    """Ecos (ecospy 0.7.2, in this process; it loads FMI 3.0 through fmi4c) on the tilt test
    through the fall. Ecos adds the step up in floating point, so its communication points drift
    from fmpy's k h by round-off: agreement to 1e-10, not bit for bit (its FMI 2.0 runs agree
    to the same band, docs/hosts.md)."""
    from twip_fmu.simulate.importers import Run, run_ecos, run_fmpy

    run = Run(stop_time=2.5, step_size=1e-3, starts={"phi": 1e-4})
    ecos, fmpy = run_ecos(fmi3_fmu, run), run_fmpy(native_fmu, run)
    assert len(ecos["time"]) == len(fmpy["time"]) == 2500
    for name in REAL_OUTPUTS:
        np.testing.assert_allclose(ecos[name], fmpy[name], rtol=0, atol=1e-10, err_msg=name)
    assert ecos["phi"][-1] == math.pi / 2

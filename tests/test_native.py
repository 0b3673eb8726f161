"""The native FMU (twip_fmu.build.native): validated, cross-checked, its state, bad input,
sanitizers.

Cross-checks: Co-Simulation through fmpy and Model Exchange through fmpy's CVode against the
Python FMU (dist/TWIP.fmu, built by the session fixture ``fmu_path``) and against
``twip_fmu.analysis.reference`` (scipy's DOP853 at rtol 1e-12), on the paper's tilt test and on
torque
scenarios, to 1e-9; Co-Simulation also through two hosts without Python: Ecos's command-line
runner and benchmarks/host_loop.c.

``test_sanitizers`` runs the tests named ``test_cs_*``, ``test_me_*``, ``test_state_*`` and
``test_bad_*`` of this module and of ``test_reliability_native.py`` (overflows, tiny tolerances,
crafted states) again, in a child pytest, against a build of the same sources with
AddressSanitizer and UndefinedBehaviorSanitizer (the environment variable TWIP_NATIVE_FMU points
the fixtures at it); ``test_valgrind_host_loop`` runs the C host under valgrind's memcheck,
through the fall and through steps that fail on an overflow.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterator, Mapping
from ctypes import c_double, c_int, c_void_p
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import SANITIZED
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from harness import (
    SANITIZER_FLAGS,
    VALID_STARTS,
    Harness,
    assert_zero_torque_energy_holds,
    compile_c_host,
    compile_from_sources_with_fmpy,
    ecos_simulate,
    memcheck,
    run_sanitized_pytest,
    zip_fmu,
)
from hypothesis import HealthCheck, given, settings

from twip_fmu.analysis.reference import Reference, simulate_reference
from twip_fmu.build.native.build import FLOOR_IDENTIFIER, MODEL_IDENTIFIER, build_native_fmu
from twip_fmu.build.native.model_description import DERIVATIVE_VR, DERIVATIVES
from twip_fmu.model.integrator import DEFAULT_TOLERANCE
from twip_fmu.model.physics import (
    STATE_NAMES,
    TABLE1,
    Coefficients,
    derivatives,
    energy,
    wheel_angles,
)
from twip_fmu.model.variables import VALUE_REFERENCE, VARIABLES
from twip_fmu.simulate.scenario import SCENARIO_DIR, input_schedule, load_scenario

VR = VALUE_REFERENCE
FMI2_OK, FMI2_WARNING, FMI2_DISCARD, FMI2_ERROR = 0, 1, 2, 3
AGREEMENT = 1e-9
#: CVode's tightest relative tolerance that it accepts here; 1e-14 leaves 3.7e-9 on x_dot at the
#: fall of the tilt test, 1e-15 7.4e-10 (BDF of order <= 5 on an unstable system).
CVODE_RTOL = 1e-15
#: Co-Simulation against the reference runs at this setupExperiment tolerance: the default 1e-10
#: is within 1.8e-9 of the reference (README), not 1e-9.
CS_RTOL = 1e-12
REAL_OUTPUTS = [v.name for v in VARIABLES if v.causality == "output" and v.type == "Real"]


# -- cases: start values, held inputs, stop time -----------------------------------------------


@dataclass(frozen=True)
class Case:
    name: str
    stop_time: float
    starts: Mapping[str, float] = field(default_factory=dict)
    #: (time, tau_L, tau_R) rows, each held until the next
    torques: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),)

    def fmpy_input(self) -> np.ndarray | None:
        if self.torques == ((0.0, 0.0, 0.0),):
            return None
        rows: list[tuple[float, float, float]] = []
        for i, row in enumerate(self.torques):
            if i > 0:  # fmpy reads a repeated time as a jump
                rows.append((row[0], *self.torques[i - 1][1:]))
            rows.append(row)
        return np.array(rows, dtype=[("time", float), ("tau_L", float), ("tau_R", float)])


def _scenario_case(name: str) -> Case:
    scenario = load_scenario(SCENARIO_DIR / f"{name}.toml")
    schedule = input_schedule(scenario)
    rows = [(0.0, *schedule.held(0.0))]
    rows += [(t, *schedule.held(t)) for t in sorted(schedule.events)]
    return Case(name, scenario.stop_time, {**scenario.parameters, **scenario.start}, tuple(rows))


CASES = {
    "tilt": Case("tilt", 2.5, {"phi": 1e-4}),
    "drive_forward": _scenario_case("drive_forward"),
    "turn_on_spot": _scenario_case("turn_on_spot"),
    # Driving, turning and tilting at once, until it falls sideways-on.
    "drive_and_turn": Case(
        "drive_and_turn", 1.5, {"phi": 0.3, "x_dot": 0.5, "psi_dot": 0.8}, ((0.0, 1.0, -2.0),)
    ),
}


class PiecewiseReference:
    """The reference over a case: one scipy DOP853 run per interval of constant torques."""

    def __init__(self, case: Case) -> None:
        params = TABLE1.replace(
            **{k: v for k, v in case.starts.items() if k in TABLE1.__dataclass_fields__}
        )
        y = tuple(float(case.starts.get(n, 0.0)) for n in STATE_NAMES)
        self.segments: list[tuple[float, Reference]] = []
        self.t_fall: float | None = None
        ends = [row[0] for row in case.torques[1:]] + [case.stop_time]
        for (t0, tau_L, tau_R), t1 in zip(case.torques, ends, strict=True):
            ref = simulate_reference(y, t1 - t0, params, torques=(tau_L, tau_R))  # type: ignore[arg-type]
            self.segments.append((t0, ref))
            if ref.t_fall is not None:
                self.t_fall = t0 + ref.t_fall
                break
            y = tuple(float(v) for v in ref(t1 - t0))

    def held(self, t: np.ndarray) -> np.ndarray:
        """The states at times t, held after the fall (phi, x, ... where the body landed)."""
        out = np.empty((len(STATE_NAMES), len(t)))
        for i, ti in enumerate(t):
            t0, ref = next((s for s in reversed(self.segments) if s[0] <= ti), self.segments[0])
            out[:, i] = ref.held(ti - t0)
        return out


def assert_agrees(result: np.ndarray, ref: PiecewiseReference, tolerance: float) -> None:
    """Every state within tolerance (1 + |reference|) while upright; the fall in the step the
    reference puts it, the body then resting where the reference lands it."""
    t = result["time"]
    expected = ref.held(t)
    upright = ~result["fallen"].astype(bool)
    if ref.t_fall is None:
        assert upright.all()
    else:
        fall = int(np.flatnonzero(~upright)[0])
        assert t[fall - 1] < ref.t_fall <= t[fall]
        assert abs(result["phi"][fall]) == math.pi / 2
        for name in ("x_dot", "psi_dot", "phi_dot"):
            assert np.all(result[name][~upright] == 0.0), name
    for i, name in enumerate(STATE_NAMES):
        rows = upright if name.endswith("_dot") or name == "phi" else np.ones_like(upright)
        error = np.abs(result[name][rows] - expected[i][rows]) / (1.0 + np.abs(expected[i][rows]))
        assert error.max() <= tolerance, f"{name}: {error.max():.2e}"


def run_cs(fmu: Path, case: Case, tolerance: float | None = None, **options: Any) -> np.ndarray:
    """``case`` in Co-Simulation through fmpy (of either FMI version), recorded every 1 ms;
    ``options`` go to ``simulate_fmu`` (FMI 3.0's early return, event mode)."""
    return simulate_fmu(
        str(fmu),
        fmi_type="CoSimulation",
        start_values=dict(case.starts),
        stop_time=case.stop_time,
        output_interval=1e-3,
        input=case.fmpy_input(),
        relative_tolerance=tolerance,
        **options,
    )


def run_me(fmu: Path, case: Case) -> np.ndarray:
    return simulate_fmu(
        str(fmu),
        fmi_type="ModelExchange",
        solver="CVode",
        relative_tolerance=CVODE_RTOL,
        start_values=dict(case.starts),
        stop_time=case.stop_time,
        output_interval=1e-3,
        input=case.fmpy_input(),
        record_events=False,
    )


# -- the FMU as a file -------------------------------------------------------------------------


def test_validate_fmu_reports_no_problems(native_fmu: Path) -> None:
    assert validate_fmu(str(native_fmu)) == []


def test_fmutool_check_passes(native_fmu: Path) -> None:
    exe = Path(sys.executable).with_name("fmutool")
    done = subprocess.run(
        [str(exe), "-input", str(native_fmu), "-check"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "This FMU seems to be compliant with FMI-2.0." in output
    assert "No semantic error against the FMI-2 standard." in output
    assert "ERROR" not in output and "WARNING" not in output


def test_same_variables_as_the_python_fmu(native_fmu: Path, fmu_path: Path) -> None:
    """Names, value references, causality, units, ranges, starts: those of dist/TWIP.fmu; the
    state derivatives come after them."""
    ours, theirs = read_model_description(str(native_fmu)), read_model_description(str(fmu_path))
    attributes = (
        "name",
        "valueReference",
        "causality",
        "variability",
        "initial",
        "type",
        "unit",
        "start",
        "min",
        "max",
        "description",
    )
    n = len(VARIABLES)
    for a, b in zip(ours.modelVariables[:n], theirs.modelVariables, strict=True):
        assert [getattr(a, k) for k in attributes] == [getattr(b, k) for k in attributes]
    extra = ours.modelVariables[n:]
    assert [v.name for v in extra] == [d.name for d in DERIVATIVES]
    assert [v.valueReference for v in extra] == [DERIVATIVE_VR[d.name] for d in DERIVATIVES]
    assert [v.derivative.name for v in extra] == list(STATE_NAMES)
    assert [u.variable.name for u in ours.derivatives] == [d.name for d in DERIVATIVES]
    assert [u.variable.name for u in ours.outputs] == [u.variable.name for u in theirs.outputs]
    assert ours.numberOfContinuousStates == len(STATE_NAMES)
    assert ours.numberOfEventIndicators == 1
    assert (
        ours.modelExchange.modelIdentifier == ours.coSimulation.modelIdentifier == MODEL_IDENTIFIER
    )
    for interface in (ours.modelExchange, ours.coSimulation):
        assert interface.canGetAndSetFMUstate and interface.canSerializeFMUstate
        assert not interface.needsExecutionTool
    assert float(ours.defaultExperiment.tolerance) == DEFAULT_TOLERANCE
    # The derivatives' dependencies are read off the generated equations: x_ddot does not
    # depend on x_dot, the yaw acceleration does.
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in ours.derivatives}
    assert deps["der(x)"] == {"x_dot"}
    assert deps["der(x_dot)"] == {"phi", "psi_dot", "phi_dot", "tau_L", "tau_R"}
    assert "x_dot" in deps["der(psi_dot)"]


def test_binaries_and_sources_are_inside(native_fmu: Path) -> None:
    with zipfile.ZipFile(native_fmu) as z:
        names = set(z.namelist())
        header = z.read("sources/twip_model.h").decode()
    assert f"binaries/linux64/{MODEL_IDENTIFIER}.so" in names
    for name in (
        "twip_fmi2.c",
        "twip_solver.c",
        "twip_dop853.c",
        "twip_model.c",
        "third_party/fmi2Functions.h",
        "third_party/LICENSE-fmi-standard.txt",
    ):
        assert f"sources/{name}" in names
    assert "do not edit" in header


def test_guid_is_a_hash_of_the_sources() -> None:
    from twip_fmu.build.native.build import generate_sources

    guid, files = generate_sources()
    assert generate_sources() == (guid, files)
    assert generate_sources(starts={"m_B": 20.0})[0] != guid
    assert generate_sources(FLOOR_IDENTIFIER, do_nothing=True)[0] != guid
    assert f'#define TWIP_GUID "{guid}"' in files["twip_model.h"].decode()


def test_win64_dll_is_cross_compiled(native_fmu: Path, tmp_path: Path) -> None:
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if objdump is None or shutil.which("x86_64-w64-mingw32-gcc") is None:
        pytest.fail("gcc-mingw-w64 is not installed: make test installs it")
    with zipfile.ZipFile(native_fmu) as z:
        dll = tmp_path / f"{MODEL_IDENTIFIER}.dll"
        dll.write_bytes(z.read(f"binaries/win64/{MODEL_IDENTIFIER}.dll"))
    dump = subprocess.run(
        [objdump, "-p", str(dll)], capture_output=True, text=True, check=True
    ).stdout
    assert "pei-x86-64" in dump
    for function in (
        "fmi2Instantiate",
        "fmi2DoStep",
        "fmi2GetDerivatives",
        "fmi2SerializeFMUstate",
    ):
        assert function in dump
    # Nothing beyond Windows' own DLLs: no libgcc, no MinGW runtime to ship.
    imported = {line.split()[-1].lower() for line in dump.splitlines() if "DLL Name" in line}
    assert imported <= {"kernel32.dll", "msvcrt.dll"}


@pytest.mark.wine
def test_win64_dll_runs_under_wine(native_fmu: Path, tmp_path: Path) -> None:
    """benchmarks/host_loop.c cross-compiled too, run by Wine: the DLL computes the fall of the
    tilt test as the Linux binary does (the same x; E through Windows' own cos)."""
    wine = shutil.which("wine64") or "/usr/lib/wine/wine64"
    mingw = shutil.which("x86_64-w64-mingw32-gcc")
    if mingw is None or not Path(wine).is_file():
        pytest.fail("gcc-mingw-w64 or wine64 is not installed: make test installs them")
    unzipped = Path(extract(str(native_fmu), str(tmp_path / "fmu")))
    source = Path(__file__).resolve().parents[1] / "benchmarks" / "host_loop.c"
    exe = compile_c_host(source, tmp_path / "host_loop.exe", compiler=mingw, libraries=())
    command = _host_command(exe, unzipped, 2500)
    command[1] = "Z:" + str(unzipped / "binaries" / "win64" / f"{MODEL_IDENTIFIER}.dll")
    env = dict(os.environ, WINEPREFIX=str(tmp_path / "wine"), WINEDEBUG="-all")
    done = subprocess.run(
        [wine, *command], capture_output=True, text=True, env=env, timeout=300, check=False
    )
    assert done.returncode == 0, done.stdout + done.stderr
    windows, ours = _final(done.stdout), _host_loop_final(tmp_path, unzipped, 2500)
    for name in ("x", "psi", "phi", "x_dot", "X", "Y", "theta_L", "theta_R"):
        assert windows[name] == ours[name], name
    assert windows["E"] == pytest.approx(ours["E"], abs=1e-15)


@pytest.mark.slow
def test_compiles_from_sources_with_fmpy(native_fmu: Path, tmp_path: Path) -> None:
    """`fmpy compile` (CMake, all warnings, warnings as errors) builds the binary from sources/;
    it computes the same numbers as the binary built here."""
    source_only = compile_from_sources_with_fmpy(native_fmu, tmp_path)
    with zipfile.ZipFile(source_only) as z:
        assert f"binaries/linux64/{MODEL_IDENTIFIER}.so" in z.namelist()
    case = CASES["drive_and_turn"]
    compiled, prebuilt = run_cs(source_only, case), run_cs(native_fmu, case)
    for name in REAL_OUTPUTS:
        np.testing.assert_array_equal(compiled[name], prebuilt[name], err_msg=name)


# -- the equations -------------------------------------------------------------------------


class Native(Harness):
    """One native instance (Co-Simulation or Model Exchange), read and written by name."""

    def __init__(
        self, unzipped: Path, kind: str = "CS", logging: bool = True, name: str = "native"
    ) -> None:
        super().__init__(unzipped, name, kind, logging)

    def derivatives(self) -> list[float]:
        dx = (c_double * len(STATE_NAMES))()
        self.fmu.getDerivatives(dx, len(dx))
        return list(dx)

    def states(self, values: list[float]) -> None:
        x = (c_double * len(values))(*values)
        self.fmu.setContinuousStates(x, len(values))


def status(call: Callable[..., object], *args: object) -> int:
    """The fmi2Status of a call (fmpy raises on anything worse than fmi2Warning)."""
    try:
        result = call(*args)
    except FMICallException as error:
        return int(error.status)
    # fmpy returns the status of the calls it does not raise for (fmi2OK, fmi2Warning).
    return result if isinstance(result, int) else FMI2_OK


@pytest.fixture
def me(native_unzipped: Path) -> Iterator[Native]:
    n = Native(native_unzipped, "ME")
    yield n
    n.fmu.freeInstance()


def test_me_generated_equations_equal_physics(native_unzipped: Path) -> None:
    """The generated C derivatives and outputs against the closed form in physics.py, at random
    states, torques and parameters (I_1 != I_2 included)."""
    rng = np.random.default_rng(5)
    for trial in range(6):
        params = (
            TABLE1
            if trial == 0
            else TABLE1.replace(
                m_B=rng.uniform(5, 30),
                m_W=rng.uniform(0.1, 2),
                L=rng.uniform(0.1, 0.4),
                R=rng.uniform(0.05, 0.2),
                I_1=rng.uniform(0.2, 1.5),
                I_2=rng.uniform(0.2, 1.5),
                I_3=rng.uniform(0.2, 2),
                g=rng.uniform(0, 20),
                d=rng.uniform(0.05, 0.5),
            )
        )
        n = Native(native_unzipped, "ME")
        try:
            n.set(**{f: getattr(params, f) for f in params.__dataclass_fields__})
            n.initialize()
            n.fmu.enterContinuousTimeMode()
            k = Coefficients.of(params)
            for _ in range(5):
                y = tuple(rng.uniform(-1.5, 1.5, len(STATE_NAMES)))
                tau = tuple(rng.uniform(-2, 2, 2))
                n.set(tau_L=tau[0], tau_R=tau[1])
                n.states(list(y))
                expected = derivatives(k, y, *tau)
                np.testing.assert_allclose(n.derivatives(), expected, rtol=1e-13, atol=1e-13)
                assert (
                    n.fmu.getReal([DERIVATIVE_VR[d.name] for d in DERIVATIVES]) == n.derivatives()
                )
                assert n.get("E") == pytest.approx(energy(k, y), rel=1e-13, abs=1e-13)
                theta = wheel_angles(params, y[0], y[1])
                assert n.get("theta_L") == pytest.approx(theta[0], rel=1e-13, abs=1e-13)
                assert n.get("theta_R") == pytest.approx(theta[1], rel=1e-13, abs=1e-13)
        finally:
            n.fmu.freeInstance()


def test_me_fall_event_rests_the_body(me: Native) -> None:
    me.set(phi=0.1)
    me.initialize()
    info = me.fmu.newDiscreteStates()
    assert not info[3]  # valuesOfContinuousStatesChanged: upright
    me.fmu.enterContinuousTimeMode()
    z = (c_double * 1)()
    me.fmu.getEventIndicators(z, 1)
    assert z[0] == pytest.approx(math.pi / 2 - 0.1)
    me.states([0.1, 0.2, -math.pi / 2 - 1e-12, 0.3, 0.4, -5.0, 0.5, 0.6])  # just past the ground
    me.fmu.getEventIndicators(z, 1)
    assert z[0] < 0.0
    me.fmu.enterEventMode()
    assert me.fmu.newDiscreteStates()[3]  # the states changed
    assert me.fmu.getBoolean([VR["fallen"]]) == [True]
    assert me.fmu.getReal([VR[n] for n in STATE_NAMES]) == [
        0.1,
        0.2,
        -math.pi / 2,
        0.0,
        0.0,
        0.0,
        0.5,
        0.6,
    ]
    me.fmu.enterContinuousTimeMode()
    assert me.derivatives() == [0.0] * len(STATE_NAMES)
    me.fmu.getEventIndicators(z, 1)
    assert z[0] == 1.0  # no further event


# -- cross-checks --------------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_cs_agrees_with_the_python_fmu(native_fmu: Path, fmu_path: Path, case: Case) -> None:
    """The same DOP853, steps and fall location at the same tolerance: equal to round-off."""
    ours, theirs = run_cs(native_fmu, case), run_cs(fmu_path, case)
    np.testing.assert_array_equal(ours["fallen"], theirs["fallen"])
    for name in REAL_OUTPUTS:
        np.testing.assert_allclose(ours[name], theirs[name], rtol=0, atol=AGREEMENT, err_msg=name)


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_cs_agrees_with_the_reference(native_fmu: Path, case: Case) -> None:
    assert_agrees(run_cs(native_fmu, case, CS_RTOL), PiecewiseReference(case), AGREEMENT)


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_me_cvode_agrees_with_the_reference(native_fmu: Path, case: Case) -> None:
    assert_agrees(run_me(native_fmu, case), PiecewiseReference(case), AGREEMENT)


@pytest.mark.parametrize("case", CASES.values(), ids=CASES.keys())
def test_me_cvode_agrees_with_the_python_fmu(native_fmu: Path, fmu_path: Path, case: Case) -> None:
    ours, theirs = run_me(native_fmu, case), run_cs(fmu_path, case, CS_RTOL)
    np.testing.assert_allclose(ours["time"], theirs["time"], rtol=0, atol=1e-12)
    both = ~(ours["fallen"].astype(bool) | theirs["fallen"].astype(bool))
    assert both.sum() > 100
    for name in REAL_OUTPUTS:
        scale = 1.0 + np.abs(theirs[name][both])
        error = np.abs(ours[name][both] - theirs[name][both]) / scale
        assert error.max() <= AGREEMENT, f"{name}: {error.max():.2e}"


def test_cs_tolerance_from_setup_experiment_is_honoured(native_fmu: Path) -> None:
    ref = PiecewiseReference(Case("short", 2.0, {"phi": 1e-4}))
    errors = {}
    for tol in (1e-6, 1e-11):
        result = run_cs(native_fmu, Case("short", 2.0, {"phi": 1e-4}), tol)
        errors[tol] = float(np.max(np.abs(result["phi"] - ref.held(result["time"])[2])))
    assert errors[1e-6] > 100 * errors[1e-11]
    assert errors[1e-6] < 1e-3


def test_cs_momentum_law_at_the_fall(native_fmu: Path) -> None:
    """With zero torque and no yaw the fall ends at x = -(m_B d / m_t)(1 - sin(phi0))."""
    result = run_cs(native_fmu, CASES["tilt"])
    fall = int(np.flatnonzero(result["fallen"])[0])
    k = Coefficients.of(TABLE1)
    assert result["x"][fall] == pytest.approx(-k.m_d / k.m_t * (1 - math.sin(1e-4)), abs=1e-9)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(**VALID_STARTS)
def test_cs_random_valid_runs_conserve_energy(native_unzipped: Path, **starts: float) -> None:
    """Any valid parameters and state: every step succeeds, and with zero torque the energy
    holds until the body reaches the ground."""
    n = Native(native_unzipped)
    try:
        assert_zero_torque_energy_holds(n, starts)
    finally:
        n.fmu.freeInstance()


def test_cs_two_instances_stay_independent(native_unzipped: Path) -> None:
    a, b = Native(native_unzipped, name="a"), Native(native_unzipped, name="b")
    try:
        for n, phi0, m_b in ((a, 0.1, 15.0), (b, -0.2, 30.0)):
            n.set(phi=phi0, m_B=m_b)
            n.initialize()
        for i in range(100):
            a.fmu.doStep(i * 1e-3, 1e-3)
            b.fmu.doStep(i * 1e-3, 1e-3)
        ref_a = PiecewiseReference(Case("a", 0.1, {"phi": 0.1}))
        ref_b = PiecewiseReference(Case("b", 0.1, {"phi": -0.2, "m_B": 30.0}))
        assert a.get("phi") == pytest.approx(ref_a.held(np.array([0.1]))[2][0], abs=1e-9)
        assert b.get("phi") == pytest.approx(ref_b.held(np.array([0.1]))[2][0], abs=1e-9)
    finally:
        a.fmu.freeInstance()
        b.fmu.freeInstance()


# -- Python-free hosts ---------------------------------------------------------------------


def test_ecos_runner_without_python(native_fmu: Path, tmp_path: Path) -> None:
    """Ecos's command-line runner (a C++ program, no Python) simulates the native FMU with no
    libpython preloaded, and prints what fmpy computes (six decimals: the runner's %f)."""
    from twip_fmu.simulate.importers import (
        ImporterError,
        Run,
        ecos_executable,
        printed_like_ecos,
        run_ecos_cli,
        run_fmpy,
    )

    try:
        exe = ecos_executable()
    except ImporterError as error:
        pytest.fail(f"Ecos's runner is not usable: {error}")
    env = {
        k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")
    }
    env["TMPDIR"] = str(tmp_path)
    ecos_simulate(exe, native_fmu, tmp_path, "0.001", "0.0105", "--noCsv", env=env)
    outputs = ("x", "phi", "x_dot", "phi_dot", "psi", "E")
    for run in (
        Run(stop_time=2.5, starts={"phi": 1e-4}),
        Run(stop_time=1.0, starts={"phi": 0.05}, inputs={"tau_L": 0.2, "tau_R": 0.6}),
    ):
        cli, fmpy = run_ecos_cli(native_fmu, run, outputs), run_fmpy(native_fmu, run, outputs)
        for name in outputs:
            np.testing.assert_array_equal(cli[name], printed_like_ecos(fmpy[name]), err_msg=name)


def _host_loop(tmp_path: Path) -> Path:
    source = Path(__file__).resolve().parents[1] / "benchmarks" / "host_loop.c"
    return compile_c_host(source, tmp_path / "host_loop")


def _host_command(exe: Path, unzipped: Path, steps: int) -> list[str]:
    md = read_model_description(str(unzipped))
    library = unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    outputs = ",".join(str(VR[n]) for n in REAL_OUTPUTS)
    return [
        str(exe),
        str(library),
        md.guid,
        (unzipped / "resources").as_uri(),
        str(steps),
        "0.001",
        f"{VR['phi']}=0.0001",
        outputs,
    ]


def _host_loop_final(tmp_path: Path, unzipped: Path, steps: int) -> dict[str, float]:
    """The final outputs of benchmarks/host_loop.c (built here) over ``steps`` steps of 1 ms."""
    done = subprocess.run(
        _host_command(_host_loop(tmp_path), unzipped, steps),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return _final(done.stdout)


def _final(stdout: str) -> dict[str, float]:
    line = next(li for li in stdout.splitlines() if li.startswith("final"))
    by_vr = {int(k): float(v) for k, v in (item.split("=") for item in line.split()[1:])}
    return {v.name: by_vr[vr] for vr, v in enumerate(VARIABLES) if vr in by_vr}


def test_c_host_loop_computes_what_fmpy_does(native_unzipped: Path, tmp_path: Path) -> None:
    final = _host_loop_final(tmp_path, native_unzipped, 2050)
    fmpy = run_cs(native_unzipped, Case("tilt", 2.05, {"phi": 1e-4}))
    for name in REAL_OUTPUTS:
        assert final[name] == fmpy[name][-1], name


#: Start values for the C host whose first step fails: the overflow diagnosis runs under memcheck.
OVERFLOWING_STARTS = {
    "m_B=1e200": f"{VR['m_B']}=1e200,{VR['phi']}=0.1",
    "psi_dot=1e150": f"{VR['psi_dot']}=1e150",
    "phi_dot=1e308": f"{VR['phi_dot']}=1e308",
}


@pytest.mark.parametrize(
    "starts", [None, *OVERFLOWING_STARTS.values()], ids=["through the fall", *OVERFLOWING_STARTS]
)
@pytest.mark.valgrind
def test_valgrind_host_loop(native_unzipped: Path, tmp_path: Path, starts: str | None) -> None:
    """memcheck on the whole life of an instance, through the fall or a step that fails on an
    overflow: no invalid access, no use of an undefined value, nothing leaked."""
    host = _host_command(_host_loop(tmp_path), native_unzipped, 2500)
    if starts is not None:
        host[6] = starts
    done = memcheck(host)
    if starts is None:
        assert done.returncode == 0, done.stderr
        assert _final(done.stdout)["phi"] == math.pi / 2
    else:
        assert done.returncode == 1, done.stderr  # the host's own failure, not memcheck's 9
        assert "doStep failed at t = 0.0" in done.stderr
        assert "==" not in done.stderr, done.stderr  # no memcheck report at all


# -- FMU state -----------------------------------------------------------------------------


def _steps(n: Native, t0: float, count: int) -> list[list[float]]:
    """count steps from t0 with torques that change every step (the solver lands each one)."""
    rows = []
    outputs = [VR[name] for name in REAL_OUTPUTS]
    for i in range(count):
        t = t0 + i * 1e-3
        n.set(tau_L=0.3 * math.sin(40 * t), tau_R=0.2)
        n.fmu.doStep(t, 1e-3)
        rows.append(n.fmu.getReal(outputs))
    return rows


def _held_steps(n: Native, t0: float, count: int) -> list[list[float]]:
    """count steps with the inputs held: the solver steps ahead and answers from dense output."""
    outputs = [VR[name] for name in REAL_OUTPUTS]
    rows = []
    for i in range(count):
        n.fmu.doStep(t0 + i * 1e-3, 1e-3)
        rows.append(n.fmu.getReal(outputs))
    return rows


@pytest.mark.parametrize("steps", [_steps, _held_steps], ids=["changing", "held"])
def test_state_get_set_serialize_round_trip_is_bit_identical(
    native_unzipped: Path, steps: Callable[..., object]
) -> None:
    a, b = Native(native_unzipped, name="a"), Native(native_unzipped, name="b")
    try:
        a.set(phi=0.2)
        a.initialize()
        steps(a, 0.0, 300)
        state = a.fmu.getFMUstate()
        serialized = a.fmu.serializeFMUstate(state)
        first = steps(a, 0.3, 400)  # through the fall
        assert a.fmu.getBoolean([VR["fallen"]]) == [True]
        a.fmu.setFMUstate(state)
        assert a.fmu.serializeFMUstate(a.fmu.getFMUstate()) == serialized
        assert steps(a, 0.3, 400) == first
        # Into another instance, through the bytes.
        b.initialize()
        restored = b.fmu.deSerializeFMUstate(serialized)
        b.fmu.setFMUstate(restored)
        assert steps(b, 0.3, 400) == first
        a.fmu.freeFMUstate(state)
        b.fmu.freeFMUstate(restored)
    finally:
        a.fmu.freeInstance()
        b.fmu.freeInstance()


def test_state_model_exchange_round_trip(me: Native) -> None:
    me.set(phi=0.2, tau_L=0.1)
    me.initialize()
    me.fmu.newDiscreteStates()
    me.fmu.enterContinuousTimeMode()
    me.states([0.0, 0.1, 0.3, 0.2, 0.1, -0.3, 0.0, 0.0])
    saved = me.fmu.serializeFMUstate(me.fmu.getFMUstate())
    before = me.derivatives()
    me.states([1.0] * len(STATE_NAMES))
    me.set(tau_L=-1.0)
    assert me.derivatives() != before
    me.fmu.setFMUstate(me.fmu.deSerializeFMUstate(saved))
    assert me.derivatives() == before


def test_state_restores_a_failed_instance_to_health(native_unzipped: Path) -> None:
    """After fmi2Error the way back is a state saved before (FMI 2.0, 2.1.3)."""
    n = Native(native_unzipped)
    try:
        n.initialize()
        state = n.fmu.getFMUstate()
        assert status(lambda: n.set(tau_L=math.nan)) == FMI2_ERROR
        assert status(n.fmu.doStep, 0.0, 1e-3) == FMI2_ERROR
        n.fmu.setFMUstate(state)
        assert status(n.fmu.doStep, 0.0, 1e-3) == FMI2_OK
    finally:
        n.fmu.freeInstance()


def test_state_bad_bytes_are_refused(native_unzipped: Path) -> None:
    n = Native(native_unzipped)
    try:
        n.initialize()
        good = n.fmu.serializeFMUstate(n.fmu.getFMUstate())
        for bad in (good[:-1], b"x" * len(good), good[:8] + b"0" * 40 + good[48:]):
            assert status(n.fmu.deSerializeFMUstate, bad) == FMI2_ERROR
        assert "deSerializeFMUstate rejected" in n.errors()[-1]
        assert status(n.fmu.doStep, 0.0, 1e-3) == FMI2_OK  # nothing changed
    finally:
        n.fmu.freeInstance()


# -- bad input: fmi2Error at once, the same reasons as the Python FMU -----------------------


# fmpy is untyped: an instance is Any to the type checker.
BadCall = Callable[[Any], None]


def _set(**values: float) -> BadCall:
    return lambda fmu: fmu.setReal([VR[k] for k in values], list(values.values()))


def _init(fmu: Any) -> None:
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()


BAD_VALUES: dict[str, tuple[list[BadCall], BadCall]] = {
    # name: (calls that lead up to it, the rejected call)
    **{
        f"{p}={v!r}": ([], _set(**{p: v}))
        for p in ("m_B", "m_W", "L", "R", "I_1", "I_2", "I_3", "d")
        for v in (0.0, -1.0, math.nan)
    },
    "g=-9.81": ([], _set(g=-9.81)),
    "g=-inf": ([], _set(g=-math.inf)),
    "phi=2": ([], _set(phi=2.0)),
    "phi_dot=nan": ([], _set(phi_dot=math.nan)),
    "tau_L=inf in step mode": ([_init], _set(tau_L=math.inf)),
    "tau_R=nan in step mode": ([_init], _set(tau_R=math.nan)),
    "m_B after initialization": ([_init], _set(m_B=20.0)),
    "x after initialization": ([_init], _set(x=1.0)),
    "E is calculated": ([], _set(E=1.0)),
    "unknown value reference": ([], lambda fmu: fmu.setReal([999], [1.0])),
    "fallen through setReal": ([], lambda fmu: fmu.setReal([VR["fallen"]], [1.0])),
    "setBoolean fallen": ([], lambda fmu: fmu.setBoolean([VR["fallen"]], [True])),
    "setInteger": ([], lambda fmu: fmu.setInteger([0], [1])),
    "setupExperiment twice": ([_init], lambda fmu: fmu.setupExperiment(startTime=0.0)),
    "exitInitializationMode twice": ([_init], lambda fmu: fmu.exitInitializationMode()),
}


@pytest.mark.parametrize("case", BAD_VALUES.values(), ids=BAD_VALUES.keys())
def test_bad_value_is_an_error_with_the_python_fmus_reason(
    native_unzipped: Path, unzipped: Path, case: tuple[list[BadCall], BadCall]
) -> None:
    """fmi2Error at once where pythonfmu can only log; the message is the Python FMU's, word for
    word; the value is not applied and every later step fails with that reason."""
    before, bad = case
    ours, theirs = Native(native_unzipped), Harness(unzipped)
    try:
        for fmu in (ours.fmu, theirs.fmu):
            for call in before:
                call(fmu)
        reals = [VR[n] for n in (*(v.name for v in VARIABLES if v.type == "Real"),)]
        values = ours.fmu.getReal(reals)
        assert status(bad, ours.fmu) == FMI2_ERROR
        assert status(bad, theirs.fmu) == FMI2_OK  # pythonfmu's limit: see the README
        assert ours.errors() == theirs.errors() and len(ours.errors()) == 1
        assert ours.fmu.getReal(reals) == values  # nothing applied
        if not before:
            _init(ours.fmu)
        assert status(ours.fmu.doStep, 0.0, 1e-3) == FMI2_ERROR
        assert ours.errors()[-1] == f"doStep refused: an earlier call failed: {ours.errors()[0]}"
    finally:
        ours.fmu.freeInstance()
        theirs.fmu.freeInstance()


STEP_REFUSALS: dict[str, tuple[list[BadCall], float, float]] = {
    "before initialization": ([], 0.0, 1e-3),
    "step 0": ([_init], 0.0, 0.0),
    "negative step": ([_init], 0.0, -1e-3),
    "NaN step": ([_init], 0.0, math.nan),
    "infinite step": ([_init], 0.0, math.inf),
    "step too long": ([_init], 0.0, 1e5),
    "wrong communication point": ([_init], 0.5, 1e-3),
    "NaN communication point": ([_init], math.nan, 1e-3),
    "after terminate": ([_init, lambda fmu: fmu.terminate()], 0.0, 1e-3),
}


@pytest.mark.parametrize("case", STEP_REFUSALS.values(), ids=STEP_REFUSALS.keys())
def test_bad_step_is_refused_like_the_python_fmu(
    native_unzipped: Path, unzipped: Path, case: tuple[list[BadCall], float, float]
) -> None:
    """fmi2Discard, the same logged reason, nothing changed: a valid step works afterwards."""
    before, t, h = case
    ours, theirs = Native(native_unzipped), Harness(unzipped)
    try:
        for fmu in (ours.fmu, theirs.fmu):
            fmu.setReal([VR["phi"]], [0.1])
            for call in before:
                call(fmu)
        assert status(ours.fmu.doStep, t, h) == status(theirs.fmu.doStep, t, h) == FMI2_DISCARD
        assert ours.errors() == theirs.errors() and len(ours.errors()) == 1
        if before == [_init]:
            assert ours.get("phi") == 0.1
            assert status(ours.fmu.doStep, 0.0, 1e-3) == FMI2_OK
            assert ours.get("phi") > 0.1
    finally:
        ours.fmu.freeInstance()
        theirs.fmu.freeInstance()


def test_bad_tolerance_is_a_warning(native_unzipped: Path, unzipped: Path) -> None:
    ours, theirs = Native(native_unzipped), Harness(unzipped)
    try:
        assert status(ours.fmu.setupExperiment, 2.0, 0.0) == FMI2_WARNING
        theirs.fmu.setupExperiment(tolerance=2.0, startTime=0.0)
        warnings = [[m for s, m in h.messages if s == FMI2_WARNING] for h in (ours, theirs)]
        assert warnings[0] == warnings[1] and len(warnings[0]) == 1
    finally:
        ours.fmu.freeInstance()
        theirs.fmu.freeInstance()


def test_bad_value_is_logged_even_with_logging_off(native_unzipped: Path) -> None:
    """Unlike pythonfmu, errors reach the logger whatever loggingOn says."""
    n = Native(native_unzipped, logging=False)
    try:
        assert status(lambda: n.set(m_B=-1.0)) == FMI2_ERROR
        assert n.errors() == [
            "setReal rejected: m_B = -1.0 [kg] is out of range; valid: 0 < m_B kg"
        ]
    finally:
        n.fmu.freeInstance()


@pytest.mark.parametrize(
    "value",
    [
        -1e-5,
        -0.1,
        -2.5e-7,
        -1e-4,
        -100000.0,
        -123456789.0,
        -9999999999999998.0,
        -1e16,
        -1.5e300,
        -5e-324,
        -1e22,
        -0.30000000000000004,
        -math.inf,
    ],
)
def test_bad_value_numbers_print_as_python_repr(native_unzipped: Path, value: float) -> None:
    n = Native(native_unzipped)
    try:
        assert status(lambda: n.set(m_B=value)) == FMI2_ERROR
        reason = "is not a finite number" if math.isinf(value) else "[kg] is out of range"
        assert n.errors() == [f"setReal rejected: m_B = {value!r} {reason}; valid: 0 < m_B kg"]
    finally:
        n.fmu.freeInstance()


def test_bad_model_exchange_calls(me: Native) -> None:
    assert status(me.fmu.getDerivatives, (c_double * 8)(), 8) == FMI2_ERROR
    assert me.errors()[-1] == "getDerivatives called in instantiated"
    me.initialize()
    assert status(me.fmu.getDerivatives, (c_double * 3)(), 3) == FMI2_ERROR
    assert "needs an array of 8" in me.errors()[-1]
    assert status(me.fmu.setContinuousStates, (c_double * 8)(), 8) == FMI2_ERROR  # event mode
    assert me.errors()[-1] == "setContinuousStates called in event mode"
    do_step = me.fmu.dll.fmi2DoStep  # fmpy's FMU2Model does not offer it
    do_step.argtypes = [c_void_p, c_double, c_double, c_int]
    assert do_step(me.fmu.component, 0.0, 1e-3, 0) == FMI2_ERROR
    assert "instantiated for Model Exchange" in me.errors()[-1]


def test_bad_value_cleared_by_reset(native_unzipped: Path) -> None:
    n = Native(native_unzipped)
    try:
        assert status(lambda: n.set(m_B=-1.0)) == FMI2_ERROR
        n.initialize()
        assert status(n.fmu.doStep, 0.0, 1e-3) == FMI2_ERROR
        n.fmu.reset()
        n.set(phi=0.05)
        n.initialize()
        assert status(n.fmu.doStep, 0.0, 1e-3) == FMI2_OK
        assert n.get("m_B") == TABLE1.m_B
    finally:
        n.fmu.freeInstance()


# -- sanitizers ----------------------------------------------------------------------------


@pytest.mark.skipif(bool(SANITIZED), reason="already the sanitized run")
@pytest.mark.slow
def test_sanitizers(native_fmu: Path, tmp_path: Path) -> None:
    """The API tests of this module, in a child pytest, on an ASan + UBSan build of sources/."""
    from twip_fmu.build.native.build import compile_binary

    unzipped = Path(extract(str(native_fmu), str(tmp_path / "fmu")))
    library = unzipped / "binaries" / "linux64" / f"{MODEL_IDENTIFIER}.so"
    compile_binary(unzipped / "sources", library, extra_flags=SANITIZER_FLAGS)
    sanitized = zip_fmu(unzipped, tmp_path / "sanitized.fmu")
    # With the refusal paths of tests/test_reliability_native.py: overflows, crafted states.
    reliability = Path(__file__).with_name("test_reliability_native.py")
    run_sanitized_pytest(
        "TWIP_NATIVE_FMU",
        sanitized,
        [Path(__file__), reliability],
        "test_cs_ or test_me_ or test_state_ or test_bad_",
        timeout=900,
    )


def test_build_time_parameters_reach_xml_and_c(tmp_path: Path) -> None:
    """`build_fmu.py --native --params FILE.ssv`: the set's values are the XML's start values and
    the C code's defaults, and the physics follows them."""
    from twip_fmu.build.native.build import main
    from twip_fmu.io.ssv import read_ssv

    ssv = Path(__file__).resolve().parents[1] / "scenarios" / "params" / "heavy_payload.ssv"
    path = tmp_path / "heavy.fmu"
    assert main(["-o", str(path), "--params", str(ssv), "--no-win64"]) == 0
    params = read_ssv(ssv)
    md = read_model_description(str(path))
    starts = {
        v.name: float(v.start)
        for v in md.modelVariables
        if v.start is not None and v.type == "Real"
    }
    assert {k: starts[k] for k in params} == params
    n = Native(Path(extract(str(path), str(tmp_path / "heavy"))))
    try:
        assert n.fmu.getReal([VR[k] for k in params]) == list(params.values())
    finally:
        n.fmu.freeInstance()
    result = run_cs(path, Case("tilt", 3.0, {"phi": 1e-4}))
    fall = int(np.flatnonzero(result["fallen"])[0])
    k = Coefficients.of(TABLE1.replace(**params))
    assert result["x"][fall] == pytest.approx(-k.m_d / k.m_t * (1 - math.sin(1e-4)), abs=1e-9)


def test_floor_is_the_same_interface(tmp_path: Path) -> None:
    """The benchmarks' do-nothing floor: same variables, valid, an empty doStep."""
    floor = build_native_fmu(tmp_path / f"{FLOOR_IDENTIFIER}.fmu", do_nothing=True, win64=False)
    assert validate_fmu(str(floor)) == []
    md = read_model_description(str(floor))
    assert md.coSimulation.modelIdentifier == FLOOR_IDENTIFIER
    result = run_cs(floor, Case("tilt", 0.1, {"phi": 1e-4}))
    assert np.all(result["phi"] == 1e-4)

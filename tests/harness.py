"""The tests' harness: one FMU instance through fmpy's low-level API, recording its log messages;
the checks the native FMUs' test files share (building from sources with fmpy, valgrind, the
sanitized builds, the states' FNV-1a checksum); and the repository's paths and small helpers
several test files use (a loader's refusal of a written file, an initialized plain slave).

``Logged`` is the one wrapper the test files share (the plant's ``Harness`` here, the native
FMU's in tests/test_native.py, the controller's in tests/test_cosim.py add their own reads and
writes); the library's own wrapper for masters is ``twip_fmu.simulate.cosim.instantiate``.
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Self

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.simulation import instantiate_fmu
from hypothesis import strategies as st

from twip_fmu.build.native.build import C_DIR
from twip_fmu.build.ssp import COMPONENT, CONTROLLER_COMPONENT
from twip_fmu.model.controller_variables import COMMANDS, MEASURED
from twip_fmu.model.physics import TABLE1
from twip_fmu.model.variables import VALUE_REFERENCE

VR = VALUE_REFERENCE
FMI2_OK, FMI2_DISCARD, FMI2_ERROR = 0, 2, 3
#: The repository's root, and its folder of parameter sets.
ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "scenarios" / "params"
#: The 64-bit FNV-1a offset basis (the native FMUs' state checksum).
FNV64_OFFSET = 14695981039346656037


def fnv1a(data: bytes, basis: int = FNV64_OFFSET) -> int:
    """The 64-bit FNV-1a hash of ``data``, started from ``basis``."""
    h = basis
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def refused(load: Callable[[Path], object], path: Path, text: str, error: type[Exception]) -> str:
    """The message of the ``error`` that ``load`` raises for the file ``path`` written with
    ``text``; fails if it raises none."""
    path.write_text(text)
    with pytest.raises(error) as raised:
        load(path)
    return str(raised.value)


def initialized_slave(unzipped: str, starts: Mapping[int, float]) -> FMU2Slave:
    """A co-simulation instance of the FMU unzipped in ``unzipped`` (fmpy's ``instantiate_fmu``:
    its default callbacks, logging off), out of initialization mode with the Real start values
    ``starts`` (by value reference)."""
    slave = instantiate_fmu(unzipped, read_model_description(unzipped), "CoSimulation")
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal(list(starts), list(starts.values()))
    slave.exitInitializationMode()
    return slave


class Logged:
    """An instance of the FMU unzipped in ``unzipped`` (Co-Simulation, or with ``kind="ME"``
    Model Exchange), its log messages kept in ``messages``."""

    def __init__(
        self, unzipped: Path, name: str = "harness", kind: str = "CS", logging: bool = True
    ) -> None:
        md = read_model_description(str(unzipped))
        self.messages: list[tuple[int, str]] = []

        def log(_env: object, _name: bytes, status: int, _cat: bytes, message: bytes) -> None:
            self.messages.append((status, message.decode()))

        self._logger = fmi2CallbackLoggerTYPE(log)  # kept alive: C holds a pointer to it
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._logger
        # FMI 2.0 makes the memory callbacks mandatory (the native FMU uses them).
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        interface = md.coSimulation if kind == "CS" else md.modelExchange
        cls = FMU2Slave if kind == "CS" else FMU2Model
        self.fmu = cls(
            guid=md.guid,
            unzipDirectory=str(unzipped),
            modelIdentifier=interface.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=logging)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.fmu.freeInstance()

    def initialize(self, tolerance: float | None = None) -> None:
        self.fmu.setupExperiment(tolerance=tolerance, startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def errors(self) -> list[str]:
        return [m for status, m in self.messages if status == FMI2_ERROR]

    def step_status(self, t: float, h: float) -> int:
        return self.status(self.fmu.doStep, t, h)

    @staticmethod
    def status(call: Callable[..., object], *args: object) -> int:
        """The fmi2Status of a call (fmpy raises on anything but fmi2OK)."""
        try:
            call(*args)
        except FMICallException as error:
            return int(error.status)
        return FMI2_OK


class Harness(Logged):
    """A plant instance (the Python or the native FMU), read and written by variable name."""

    def get(self, name: str) -> float:
        return float(self.fmu.getReal([VR[name]])[0])

    def set(self, **values: float) -> None:
        self.fmu.setReal([VR[n] for n in values], list(values.values()))


#: Valid physical parameters and a start state, as hypothesis draws them: wide, but within the
#: table's ranges and clear of the fall's instant.
VALID_STARTS = {
    "m_B": st.floats(1.0, 100.0),
    "m_W": st.floats(0.05, 5.0),
    "L": st.floats(0.05, 1.0),
    "R": st.floats(0.02, 0.5),
    "I_1": st.floats(0.05, 5.0),
    "I_2": st.floats(0.05, 5.0),
    "I_3": st.floats(0.05, 5.0),
    "g": st.floats(0.0, 20.0),
    "d": st.floats(0.02, 1.0),
    "phi": st.floats(-1.0, 1.0),
    "x_dot": st.floats(-2.0, 2.0),
    "psi_dot": st.floats(-2.0, 2.0),
    "phi_dot": st.floats(-2.0, 2.0),
}


def assert_zero_torque_energy_holds(plant: Harness, starts: dict[str, float]) -> None:
    """With ``starts`` and zero torque, 50 steps of 10 ms succeed and the energy ``E`` holds to
    1e-7 of its scale until the body reaches the ground; nothing is logged as an error."""
    plant.set(**starts)
    plant.initialize()
    e0 = plant.get("E")
    p = TABLE1.replace(**{k: v for k, v in starts.items() if k in TABLE1.__dataclass_fields__})
    scale = abs(e0) + p.m_B * p.g * p.d + 1.0  # energies move between kinetic and potential
    for i in range(50):
        assert plant.step_status(i * 0.01, 0.01) == FMI2_OK
        if plant.fmu.getBoolean([VR["fallen"]])[0]:
            break  # the impact with the ground takes energy out, by design
        assert abs(plant.get("E") - e0) <= 1e-7 * scale
    assert plant.errors() == []


def compile_c_host(
    source: Path,
    exe: Path,
    *flags: str,
    compiler: str = "gcc",
    libraries: Sequence[str] = ("-ldl",),
) -> Path:
    """A C host of the tests (it dlopens an FMU's binary; no Python), warnings as errors, the
    FMI headers (c/third_party/) on the include path; ``compiler`` and ``libraries`` for a
    cross-compiled one (MinGW: no libdl)."""
    warnings = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]
    includes = ["-I", str(C_DIR), "-I", str(C_DIR / "third_party")]
    command = [compiler, "-std=c99", "-O2", *warnings, *flags, *includes, "-o", str(exe)]
    subprocess.run([*command, str(source), *libraries], check=True, timeout=120)
    return exe


def run_c_host(command: Sequence[str]) -> str:
    """The standard output of a compiled C host, run with an empty environment (nothing of this
    Python may reach it) and 60 s at most, after checking that it exited with status 0."""
    done = subprocess.run(
        list(command), capture_output=True, text=True, timeout=60, check=False, env={}
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def host_final(stdout: str) -> dict[str, str]:
    """The ``final key=value ...`` line a C host prints at its stop time, as ``{key: value}``."""
    line = next(li for li in stdout.splitlines() if li.startswith("final"))
    return dict(item.split("=") for item in line.split()[1:])


def compile_from_sources_with_fmpy(fmu: Path, tmp_path: Path) -> Path:
    """A copy of ``fmu`` without its binaries, built again by `fmpy compile` (CMake, all
    warnings, warnings as errors) from ``sources/`` alone; asserts that the build succeeds."""
    source_only = tmp_path / "source_only.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(source_only, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item.filename))
    fmpy = Path(sys.executable).with_name("fmpy")
    done = subprocess.run(
        [str(fmpy), "compile", "--all-warnings", "--warning-as-error", str(source_only)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return source_only


def memcheck(host: Sequence[str]) -> subprocess.CompletedProcess[str]:
    """``host`` (a command line) run under valgrind's memcheck: exit code 9 on an invalid access,
    an undefined value used, or a definite or indirect leak."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.fail("valgrind is not installed: make test installs it")
    command = [
        valgrind,
        "--error-exitcode=9",
        "--leak-check=full",
        "--errors-for-leak-kinds=definite,indirect",
        "--quiet",
        *host,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)


#: The compiler flags of the sanitized builds: ASan and UBSan, the first error fatal.
SANITIZER_FLAGS = (
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
    "-fno-omit-frame-pointer",
    "-g",
)


def sanitizer_runtime(name: str = "libasan.so") -> str:
    """The path of gcc's sanitizer runtime ``name``, to preload into Python."""
    path = subprocess.run(
        ["gcc", f"-print-file-name={name}"], capture_output=True, text=True, check=True
    ).stdout.strip()
    if not Path(path).is_file():
        pytest.fail(f"gcc has no {name}: install the compiler's sanitizer runtime")
    return path


def zip_fmu(unzipped: Path, fmu: Path) -> Path:
    """The folder ``unzipped`` packed again as the FMU ``fmu``."""
    shutil.make_archive(str(fmu.with_suffix("")), "zip", unzipped)
    fmu.with_suffix(".zip").replace(fmu)
    return fmu


def run_sanitized_pytest(
    env_var: str, fmu: Path, tests: Sequence[Path], selection: str, timeout: float
) -> None:
    """The tests ``tests`` chosen by ``-k selection``, in a child pytest that loads the
    sanitized ``fmu`` (named by the environment variable ``env_var``) with ASan preloaded;
    asserts that no sanitizer reported and that they passed."""
    env = dict(
        os.environ,
        **{env_var: str(fmu)},
        LD_PRELOAD=sanitizer_runtime(),
        # Python itself is not built for leak checking; valgrind checks leaks instead.
        ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:exitcode=86",
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:exitcode=87",
    )
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-x",
            "-p",
            "no:cacheprovider",
            *(str(t) for t in tests),
            "-k",
            selection,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        check=False,
        cwd=Path(__file__).resolve().parents[1],
    )
    output = done.stdout + done.stderr
    assert "AddressSanitizer" not in output and "runtime error" not in output, output[-5000:]
    assert done.returncode == 0, output[-5000:]
    assert " passed" in output


def ecos_simulate(
    exe: Path,
    model: Path,
    tmp_path: Path,
    step: str,
    stop: str,
    *options: str,
    env: dict[str, str] | None = None,
    bare: bool = False,
    timeout: float = 60,
) -> None:
    """Ecos's runner ``exe`` simulates the FMU or SSP ``model`` in ``tmp_path`` (its working
    folder); ``bare`` runs it with an empty environment (``env -i``: no PYTHONHOME, no
    LD_PRELOAD, no PATH) but ``TMPDIR``, which keeps Ecos's unzipped package in the test's
    folder. Asserts that it succeeds."""
    command = [str(exe), "simulate", "--path", str(model), "--stepSize", step, "--stopTime", stop]
    if bare:
        command = ["env", "-i", f"TMPDIR={tmp_path}", *command]
    done = subprocess.run(
        [*command, *options],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr


#: The namespace of Ecos's CSV configuration files.
_ECOS_CSV_NS = "http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig"


def ecos_closed_loop(
    exe: Path, ssp: Path, tmp_path: Path, step: float, stop: float, timeout: float
) -> dict[str, np.ndarray]:
    """The closed-loop SSP ``ssp`` with its parameter set ``tilt`` run by Ecos's runner with no
    Python in its environment: what it recorded of the plant's measured outputs and the
    controller's commands at each communication point after t = 0, by variable name (as the
    runner prints them: six decimals)."""
    root = ET.Element(f"{{{_ECOS_CSV_NS}}}CsvConfig")
    components = ET.SubElement(root, f"{{{_ECOS_CSV_NS}}}components")
    for component, names in _ECOS_RECORDED:
        element = ET.SubElement(components, f"{{{_ECOS_CSV_NS}}}component", {"name": component})
        for name in names:
            ET.SubElement(element, f"{{{_ECOS_CSV_NS}}}variable", {"name": name})
    ET.ElementTree(root).write(tmp_path / "csv.xml", encoding="UTF-8", xml_declaration=True)
    ecos_simulate(
        exe,
        ssp,
        tmp_path,
        repr(step),
        # Half a step over, so that the runner's own sum of steps reaches stop.
        repr(stop + step / 2),
        "--parameterSet",
        "tilt",
        "--csvConfig",
        str(tmp_path / "csv.xml"),
        "--logLevel",
        "warn",
        bare=True,
        timeout=timeout,
    )
    with (tmp_path / f"{ssp.stem}.csv").open(newline="") as file:
        table = list(csv.reader(file, skipinitialspace=True))
    columns = {name.split("[")[0]: i for i, name in enumerate(table[0])}
    rows = table[2:]  # table[1]: after initialization, t = 0
    return {
        name: np.array([float(row[columns[f"{component}::{name}"]]) for row in rows])
        for component, names in _ECOS_RECORDED
        for name in names
    }


_ECOS_RECORDED = ((COMPONENT, MEASURED), (CONTROLLER_COMPONENT, COMMANDS))


@contextmanager
def time_limit(seconds: int) -> Iterator[None]:
    """Fail (instead of hanging) if the block runs longer than ``seconds``."""

    def expired(_signum: int, _frame: object) -> None:
        raise TimeoutError(f"still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)

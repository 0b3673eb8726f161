"""The tests' harness: one FMU instance through fmpy's low-level API, recording its log messages.

``Logged`` is the one wrapper the test files share (the plant's ``Harness`` here, the native
FMU's in tests/test_native.py, the controller's in tests/test_cosim.py add their own reads and
writes); the library's own wrapper for masters is ``twip_fmu.simulate.cosim.instantiate``.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from twip_fmu.build.native.build import C_DIR
from twip_fmu.model.variables import VALUE_REFERENCE

VR = VALUE_REFERENCE
FMI2_OK, FMI2_DISCARD, FMI2_ERROR = 0, 2, 3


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

    def initialize(self, tolerance: float | None = None) -> None:
        self.fmu.setupExperiment(tolerance=tolerance, startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def errors(self) -> list[str]:
        return [m for status, m in self.messages if status == FMI2_ERROR]

    def step_status(self, t: float, h: float) -> int:
        return self.status(self.fmu.doStep, t, h)

    @staticmethod
    def status(call: object, *args: object) -> int:
        """The fmi2Status of a call (fmpy raises on anything but fmi2OK)."""
        try:
            call(*args)  # type: ignore[operator]
        except FMICallException as error:
            return int(error.status)
        return FMI2_OK


class Harness(Logged):
    """A plant instance, read by variable name."""

    def get(self, name: str) -> float:
        return self.fmu.getReal([VR[name]])[0]


def compile_c_host(source: Path, exe: Path, *flags: str) -> Path:
    """A C host of the tests (it dlopens an FMU's binary; no Python), warnings as errors."""
    warnings = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]
    command = ["gcc", "-std=c99", "-O2", *warnings, *flags, "-I", str(C_DIR), "-o", str(exe)]
    subprocess.run([*command, str(source), "-ldl"], check=True, timeout=120)
    return exe

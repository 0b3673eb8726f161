"""A test harness: one FMU instance through fmpy's low-level API, recording its log messages."""

from __future__ import annotations

from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from twip_fmu.model.variables import VALUE_REFERENCE

VR = VALUE_REFERENCE
FMI2_OK, FMI2_DISCARD, FMI2_ERROR = 0, 2, 3


class Harness:
    """One FMU instance through fmpy's low-level API, recording its log messages."""

    def __init__(self, unzipped: Path, name: str = "harness") -> None:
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
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def initialize(self) -> None:
        self.fmu.setupExperiment(startTime=0.0)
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

    def get(self, name: str) -> float:
        return self.fmu.getReal([VR[name]])[0]

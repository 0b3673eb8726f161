"""What the compatibility-information package holds: the cross-check's limits, the reference
experiments (:data:`TILT`, :data:`CONTROLLER_STEPS`, :data:`VOLTAGE_STEP`,
:data:`RECORDED_SENSORS`) and one :class:`Entry` per FMU folder (:data:`ENTRIES`).

Part of :mod:`twip_fmu.build.compat` (which re-exports these names; its docstring states the
package's layout and the input rule).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twip_fmu.control.voltage_lqr import NXT_SAMPLE_TIME
from twip_fmu.model.controller_variables import MEASURED, REFERENCES
from twip_fmu.model.motor_controller_variables import ESTIMATES, MOTOR_REFERENCES, SENSED, VOLTAGES
from twip_fmu.model.robot_variables import INPUTS as MOTOR_INPUTS

TOOL = "twip-fmu"
#: The cross-check's limit on the reference result's columns besides time.
MAX_REF_VARIABLES = 10
#: The cross-check's size limits (validate_vendor_repo's): an FMU, any other file.
MAX_FMU_BYTES = 10_000_000
MAX_FILE_BYTES = 1_000_000
#: The keys every ``_ref.opt`` holds (the rules' required elements), in this order.
OPT_KEYS = ("StartTime", "StopTime", "StepSize", "RelTol")
#: The plant's six states: the reference result of every torque plant FMU.
PLANT_OUTPUTS = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")
CONTROLLER_OUTPUTS = ("tau_L", "tau_R")
#: Every input of the controller, in its ``_in.csv``: the measured states, then the references.
CONTROLLER_INPUT_NAMES = MEASURED + REFERENCES
#: The controller's input sequence: ``(time, {input: value})`` rows, linearly interpolated
#: between them (fmpy's and the cross-check's reading of an ``_in.csv``); inputs a row leaves
#: out are 0.
_CONTROLLER_SEQUENCE: tuple[tuple[float, Mapping[str, float]], ...] = (
    (0.0, {}),
    (0.25, {"x": 0.05, "phi": 0.02, "x_dot": 0.1}),
    (0.5, {"x": 0.1, "phi": -0.02, "x_dot": 0.2, "phi_dot": -0.1, "psi": 0.05}),
    (0.75, {"x": 0.1, "phi_dot": 0.2, "psi": 0.1, "x_ref": 0.2, "psi_ref": 0.05}),
    (1.0, {"v_ref": 0.1}),
)
CONTROLLER_INPUT_ROWS: tuple[tuple[float, ...], ...] = tuple(
    (t, *(row.get(n, 0.0) for n in CONTROLLER_INPUT_NAMES)) for t, row in _CONTROLLER_SEQUENCE
)
#: Every input of the motor robot, in its ``_in.csv`` (the push and the yaw torque stay 0).
MOTOR_INPUT_NAMES = tuple(v.name for v in MOTOR_INPUTS)
#: The voltage step: both motors at 0 V until ``VOLTAGE_STEP_TIME``, then these voltages. A
#: communication point, so every importer applies it to the same step; unequal, so the robot
#: yaws as well.
VOLTAGE_STEP_TIME = 0.1
VOLTAGE_STEP_VOLTS = {"v_L": 2.0, "v_R": 1.5}
MOTOR_OUTPUTS = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "i_L", "i_R", "acc_x", "enc_L")
#: Every input of the voltage controller: the sensors (recorded from the motor robot), then the
#: references (0).
MOTOR_CONTROLLER_INPUT_NAMES = SENSED + MOTOR_REFERENCES
MOTOR_CONTROLLER_OUTPUTS = VOLTAGES + ESTIMATES


@dataclass(frozen=True)
class Experiment:
    """One reference run: ``starts`` before initialization, ``inputs`` a ``(names, rows)``
    table with time first (empty: no inputs), ``rel_tol`` the ME solver's tolerance."""

    stop_time: float
    step_size: float
    rel_tol: float
    outputs: tuple[str, ...]
    starts: Mapping[str, float] = field(default_factory=dict)
    input_names: tuple[str, ...] = ()
    input_rows: tuple[tuple[float, ...], ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.outputs) <= MAX_REF_VARIABLES:
            raise ValueError(f"a reference needs 1 to {MAX_REF_VARIABLES} outputs: {self.outputs}")
        if not 0 < self.step_size <= self.stop_time:
            raise ValueError(f"need 0 < step_size <= stop_time: {self}")
        width = 1 + len(self.input_names)
        if any(len(row) != width for row in self.input_rows):
            raise ValueError(f"every input row needs time and {self.input_names}: {self}")

    @property
    def steps(self) -> int:
        return round(self.stop_time / self.step_size)

    def input_array(self, types: Mapping[str, str] | None = None) -> np.ndarray | None:
        """The inputs as fmpy's structured array (``None`` without inputs); ``types`` by name
        (``Integer``, ``Boolean``; the rest Real) give the columns their type."""
        if not self.input_names:
            return None
        kinds = {"Integer": np.int32, "Boolean": np.bool_}
        dtype = [("time", np.float64)] + [
            (n, kinds.get((types or {}).get(n, "Real"), np.float64)) for n in self.input_names
        ]
        return np.array([tuple(r) for r in self.input_rows], dtype=dtype)


def input_values(names: Sequence[str], table: np.ndarray, time: float) -> list[float]:
    """The inputs ``names`` of ``table`` (time first, as read from an ``_in.csv``) at ``time``,
    as fmpy 0.3.32's co-simulation loop sets them: linear between rows, at a jump (two rows at
    the same time) the value after it, held before the first row and after the last."""
    t = np.asarray(table["time"], dtype=float)
    after = [i for i in range(len(t)) if t[i] < time or math.isclose(t[i], time)]
    if not after:
        return [float(table[n][0]) for n in names]
    i = after[-1]
    if i == len(t) - 1 or math.isclose(t[i], time):
        return [float(table[n][i]) for n in names]
    w = (time - t[i]) / (t[i + 1] - t[i])
    return [float(table[n][i] + w * (table[n][i + 1] - table[n][i])) for n in names]


TILT = Experiment(
    stop_time=2.5,
    step_size=1e-3,
    rel_tol=1e-8,
    outputs=PLANT_OUTPUTS,
    starts={"phi": 1e-4},
    description=(
        "The paper's tilt test: the body starts 1e-4 rad forward of upright (start value "
        "`phi = 1e-4`), no motor torque (inputs `tau_L`, `tau_R` at their start value 0); it "
        "falls forward while the wheels roll backward."
    ),
)
CONTROLLER_STEPS = Experiment(
    stop_time=1.0,
    step_size=1e-2,
    rel_tol=1e-8,
    outputs=CONTROLLER_OUTPUTS,
    input_names=CONTROLLER_INPUT_NAMES,
    input_rows=CONTROLLER_INPUT_ROWS,
    description=(
        "The LQR controller's wheel torques for a short sequence of measured states "
        "and references (`_in.csv`, linear between its rows) with the default design's gains."
    ),
)
_VOLTAGE_STOP = 1.0
VOLTAGE_STEP = Experiment(
    stop_time=_VOLTAGE_STOP,
    step_size=1e-3,
    rel_tol=1e-8,
    outputs=MOTOR_OUTPUTS,
    input_names=MOTOR_INPUT_NAMES,
    input_rows=tuple(
        (t, *(volts.get(n, 0.0) for n in MOTOR_INPUT_NAMES))
        for t, volts in (
            (0.0, {}),
            (VOLTAGE_STEP_TIME, {}),
            (VOLTAGE_STEP_TIME, VOLTAGE_STEP_VOLTS),
            (_VOLTAGE_STOP, VOLTAGE_STEP_VOLTS),
        )
    ),
    description=(
        "A voltage step, open loop: the robot upright at rest, both motors at 0 V until "
        f"t = {VOLTAGE_STEP_TIME:g} s, then "
        + ", ".join(f"`{n} = {v:g} V`" for n, v in VOLTAGE_STEP_VOLTS.items())
        + " (`_in.csv`; `F_push`, `tau_yaw` stay 0): the wheels drive forward, the body tilts "
        "back and the robot turns; default parameters, no sensor noise."
    ),
)
#: The voltage controller's input rows are recorded (:func:`record_inputs`) from this plant in
#: :data:`VOLTAGE_STEP`, at the controller's sample time.
SENSOR_SOURCE = "TWIP_motor_native"
RECORDED_SENSORS = Experiment(
    stop_time=_VOLTAGE_STOP,
    step_size=NXT_SAMPLE_TIME,
    rel_tol=1e-8,
    outputs=MOTOR_CONTROLLER_OUTPUTS,
    input_names=MOTOR_CONTROLLER_INPUT_NAMES,
    description=(
        "The voltage LQR controller (default design for the motor robot's defaults) reading "
        f"the sensor outputs of {SENSOR_SOURCE}.fmu recorded by fmpy in that FMU's voltage step "
        f"(`_in.csv`, one row per controller sample of {NXT_SAMPLE_TIME:g} s; references "
        "`x_ref`, `psi_ref` 0): its commands and its state estimate."
    ),
)


@dataclass(frozen=True)
class Entry:
    """One folder of the package: an FMU (by its model identifier), an FMI version, an
    interface, a build. ``recorded_from``: the model whose run gives the inputs."""

    model: str
    fmi_version: str  #: "2.0" or "3.0"
    fmi_type: str  #: "cs" or "me"
    build: Callable[[Path], Path]
    experiment: Experiment
    summary: str
    recorded_from: str | None = None

    @property
    def fmpy_type(self) -> str:
        return "CoSimulation" if self.fmi_type == "cs" else "ModelExchange"

    @property
    def label(self) -> str:
        """``TWIP_native (2.0 me)``: unique in :data:`ENTRIES`."""
        return f"{self.model} ({self.fmi_version} {self.fmi_type})"


def _builder(target: str, **options: int) -> Callable[[Path], Path]:
    """The build function ``module:function``, called with a path and ``options``; imported at
    the build, not here: the builders load the code generators and the native toolchain's
    wrappers, which only a package build needs."""

    def build(path: Path) -> Path:
        module, function = target.split(":")
        built: Path = getattr(importlib.import_module(module), function)(path, **options)
        return built

    return build


_python_plant = _builder("twip_fmu.build.fmu:build_fmu")
_native_plant = _builder("twip_fmu.build.native.build:build_native_fmu", fmi_version=2)
_fmi3_plant = _builder("twip_fmu.build.native.fmi3:build_fmi3_fmu")
_python_controller = _builder("twip_fmu.build.controller:build_controller_fmu")
_NATIVE_CONTROLLER = "twip_fmu.build.native.controller:build_native_controller_fmu"
_native_controller = _builder(_NATIVE_CONTROLLER)
_fmi3_controller = _builder(_NATIVE_CONTROLLER, fmi_version=3)
_python_motor = _builder("twip_fmu.build.robot:build_motor_fmu")
_native_motor = _builder("twip_fmu.build.native.motor:build_motor_native_fmu")
_python_motor_controller = _builder("twip_fmu.build.motor_controller:build_motor_controller_fmu")


_PYTHON_NOTE = (
    "it runs in the host's Python, or in a host without one loads a shared libpython 3.11+ "
    "itself (see docs/importing.md)."
)
ENTRIES: tuple[Entry, ...] = (
    Entry(
        "TWIP",
        "2.0",
        "cs",
        _python_plant,
        TILT,
        f"The plant, Python (pythonfmu) FMU: {_PYTHON_NOTE}",
    ),
    Entry("TWIP_native", "2.0", "cs", _native_plant, TILT, "The plant in C, Co-Simulation."),
    Entry("TWIP_native", "2.0", "me", _native_plant, TILT, "The plant in C, Model Exchange."),
    Entry("TWIP_fmi3", "3.0", "cs", _fmi3_plant, TILT, "The plant in C, FMI 3.0 Co-Simulation."),
    Entry("TWIP_fmi3", "3.0", "me", _fmi3_plant, TILT, "The plant in C, FMI 3.0 Model Exchange."),
    Entry(
        "TWIP_LQR",
        "2.0",
        "cs",
        _python_controller,
        CONTROLLER_STEPS,
        f"The LQR balancing controller, Python (pythonfmu) FMU: {_PYTHON_NOTE}",
    ),
    Entry(
        "TWIP_LQR_native",
        "2.0",
        "cs",
        _native_controller,
        CONTROLLER_STEPS,
        "The LQR balancing controller in C.",
    ),
    Entry(
        "TWIP_LQR_fmi3",
        "3.0",
        "cs",
        _fmi3_controller,
        CONTROLLER_STEPS,
        "The LQR balancing controller in C, FMI 3.0 Co-Simulation.",
    ),
    Entry(
        "TWIP_motor",
        "2.0",
        "cs",
        _python_motor,
        VOLTAGE_STEP,
        f"The robot with DC motors and sensors, Python (pythonfmu) FMU: {_PYTHON_NOTE}",
    ),
    Entry(
        "TWIP_motor_native",
        "2.0",
        "cs",
        _native_motor,
        VOLTAGE_STEP,
        "The robot with DC motors and sensors in C, Co-Simulation.",
    ),
    Entry(
        "TWIP_motor_native",
        "2.0",
        "me",
        _native_motor,
        VOLTAGE_STEP,
        "The robot with DC motors and sensors in C, Model Exchange.",
    ),
    Entry(
        "TWIP_motor_LQR",
        "2.0",
        "cs",
        _python_motor_controller,
        RECORDED_SENSORS,
        f"The voltage LQR controller of the motor robot, Python (pythonfmu) FMU: {_PYTHON_NOTE}",
        recorded_from=SENSOR_SOURCE,
    ),
)

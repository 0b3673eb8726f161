"""What a scenario runs on: the torque plant (``TWIP.fmu``) and the motor FMU
(``TWIP_motor.fmu``), their variable tables, default paths and start values, and the shipped
scenario folders (the format: :mod:`twip_fmu.simulate.scenario`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from twip_fmu.analysis.reference import initial_state
from twip_fmu.build.fmu import DEFAULT_OUTPUT as DEFAULT_FMU
from twip_fmu.build.robot import DEFAULT_MOTOR_FMU
from twip_fmu.io.shipped import examples_dir
from twip_fmu.io.ssv import settable
from twip_fmu.model.physics import STATE_NAMES, Parameters
from twip_fmu.model.robot import (
    ROBOT_DEFAULTS,
    ROBOT_STATE_NAMES,
    RobotParameters,
    SensorParameters,
)
from twip_fmu.model.robot_variables import ROBOT_BY_NAME, ROBOT_VARIABLES
from twip_fmu.model.variables import BY_NAME, PARAMETERS, VARIABLES, Variable

#: The shipped scenarios (a source checkout's ``scenarios/``), the paper's tests first.
SCENARIO_DIR = examples_dir()
SHIPPED = ("positive_tilt", "negative_tilt", "drive_forward", "turn_on_spot", "kane_vs_lagrange")
#: The shipped motor scenarios (``scenarios/motor/``), in the order the docs present them.
MOTOR_DIR = SCENARIO_DIR / "motor"
SHIPPED_MOTOR = ("voltage_step", "slope_climb", "slope_across", "push", "sensor_trace")
DEFAULT_OUT = Path("out")


# ---------------------------------------------------------------------------------------------
# What a scenario runs on


@dataclass(frozen=True, eq=False)
class Model:
    """An FMU a scenario runs on: its variable table, its inputs and states, its default path."""

    name: str
    by_name: Mapping[str, Variable]
    #: What a parameter file and ``[start]`` may set (parameters, inputs, states), table order.
    settable: Mapping[str, Variable]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_names: tuple[str, ...]
    default_fmu: Path
    #: The option of ``twip-fmu simulate`` / ``run-all`` that names this FMU.
    option: str
    #: The command that builds the FMU ``{fmu}``.
    build: str
    #: Columns the runner adds to the FMU's outputs (computed from its states), plottable.
    derived: tuple[Variable, ...] = ()

    @property
    def plottable(self) -> tuple[str, ...]:
        return (*self.input_names, *self.output_names, *(v.name for v in self.derived))

    @property
    def variables(self) -> tuple[Variable, ...]:
        return tuple(self.by_name.values())

    @property
    def title_fields(self) -> tuple[str, ...]:
        """The values a title's ``{name}`` fields may show: parameters and states."""
        return tuple(n for n, v in self.settable.items() if v.causality != "input")


def _model(
    name: str,
    variables: Sequence[Variable],
    states: tuple[str, ...],
    fmu: Path,
    option: str,
    build: str,
    derived: tuple[Variable, ...] = (),
) -> Model:
    return Model(
        name,
        {v.name: v for v in variables},
        settable(variables),
        tuple(v.name for v in variables if v.causality == "input"),
        tuple(v.name for v in variables if v.causality == "output"),
        states,
        fmu,
        option,
        build,
        derived,
    )


def _derived(name: str, unit: str, description: str) -> Variable:
    return Variable(name, "output", "continuous", 0.0, description, unit, initial="calculated")


#: The motor scenarios' columns beside the sensors: the exact values the noise, bias and
#: quantization are added to, and what gravity alone gives the accelerometer.
SENSOR_COLUMNS: tuple[Variable, ...] = (
    *(
        _derived(f"{n}_exact", unit, f"{n} without bias and noise (robot.imu)")
        for n, unit in (
            ("gyro_x", "rad/s"),
            ("gyro_y", "rad/s"),
            ("gyro_z", "rad/s"),
            ("acc_x", "m/s2"),
            ("acc_y", "m/s2"),
            ("acc_z", "m/s2"),
        )
    ),
    *(
        _derived(
            f"acc_{a}_gravity",
            "m/s2",
            f"acc_{a} of a motionless IMU at this attitude: the specific force of gravity alone",
        )
        for a in "xyz"
    ),
    _derived("enc_angle_L_exact", "rad", "theta_L - phi: the left encoder's angle unquantized"),
    _derived("enc_angle_R_exact", "rad", "theta_R - phi: the right encoder's angle unquantized"),
)


TORQUE = _model("torque", VARIABLES, STATE_NAMES, DEFAULT_FMU, "--fmu", "`twip-fmu build -o {fmu}`")
MOTOR = _model(
    "motor",
    ROBOT_VARIABLES,
    ROBOT_STATE_NAMES,
    DEFAULT_MOTOR_FMU,
    "--motor-fmu",
    "`twip-fmu build-motor -o {fmu}`",
    SENSOR_COLUMNS,
)
#: ``plant = "..."`` of a scenario file: the torque plant (the default) or the motor FMU.
MODELS: dict[str, Model] = {m.name: m for m in (TORQUE, MOTOR)}
#: Units of every variable of both FMUs (a name they share has one unit).
_UNITS: dict[str, Variable] = {
    **{v.name: v for v in SENSOR_COLUMNS},
    **ROBOT_BY_NAME,
    **BY_NAME,
}


def unit_of(name: str) -> str:
    return _UNITS[name].unit or ""


#: The motor FMU's table defaults: Table 1's body with the assumed motor and sensors off.
_MOTOR_DEFAULTS = {
    **{f.name: float(getattr(ROBOT_DEFAULTS, f.name)) for f in fields(RobotParameters)},
    **{f.name: float(getattr(SensorParameters(), f.name)) for f in fields(SensorParameters)},
}


def _start(md: Any, name: str) -> float:
    variable = next(v for v in md.modelVariables if v.name == name)
    return float(variable.start)


def _initial(md: Any, starts: Mapping[str, float]) -> tuple[Parameters, tuple[float, ...]]:
    """The parameters and initial state the FMU runs with: its own start values (build-time
    overrides included), then ``starts``; each state plus its initial-state parameter
    (``phi_0`` ..., where the FMU has them), the FMU's one rule."""
    offsets = {v.name for v in md.modelVariables if v.causality == "parameter"}

    def value(name: str) -> float:
        return float(starts[name]) if name in starts else _start(md, name)

    def initial(name: str) -> float:
        return value(name) + (value(f"{name}_0") if f"{name}_0" in offsets else 0.0)

    p = Parameters(**{v.name: value(v.name) for v in PARAMETERS})
    y0 = initial_state(**{n: initial(n) for n in STATE_NAMES})
    return p, y0


def _robot_initial(
    md: Any, starts: Mapping[str, float]
) -> tuple[RobotParameters, tuple[float, ...]]:
    """The motor FMU's parameters and initial state (order ``ROBOT_STATE_NAMES``) as it runs:
    its own start values, then ``starts``."""

    def value(name: str) -> float:
        return float(starts[name]) if name in starts else _start(md, name)

    p = RobotParameters(**{f.name: value(f.name) for f in fields(RobotParameters)})
    return p, tuple(value(n) for n in ROBOT_STATE_NAMES)

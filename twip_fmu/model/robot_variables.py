"""The one table of the motor FMU's (``TWIP_motor``) variables.

What it shares with the torque plant (the body's parameters, the states, the wheel angles, the
fall) is the plant's own ``Variable`` from ``variables.VARIABLES``: same names, units, ranges and
sign conventions. The position of a variable in ``ROBOT_VARIABLES`` is its value reference; the
ten states (the plant's eight and the two armature currents) are contiguous.

Bundled inside the FMU: standard library and sibling modules only.
"""

from __future__ import annotations

import math
from dataclasses import fields

from .robot import ROBOT_DEFAULTS, ROBOT_STATE_NAMES, RobotParameters, SensorParameters
from .variables import BY_NAME, SIDES, Variable

#: The FMU's description in its modelDescription.xml.
ROBOT_DESCRIPTION = (
    "Two-wheeled inverted pendulum robot with DC motors (voltage in), IMU and encoders, "
    "ground slope and pushes; derived with Kane's method"
)

_SENSORS = SensorParameters()
#: The body axes a sensor reads along, in the order of their variables.
_AXES = ("x", "y", "z")


def _parameter(
    name: str,
    unit: str | None,
    description: str,
    *,
    low: float | None = None,
    high: float | None = None,
    exclusive: bool = False,
    integer: bool = False,
) -> Variable:
    default = getattr(ROBOT_DEFAULTS, name) if hasattr(ROBOT_DEFAULTS, name) else None
    if default is None:
        default = getattr(_SENSORS, name)
    return Variable.parameter(
        name,
        default,
        unit,
        description,
        type="Integer" if integer else "Real",
        min=low,
        max=high,
        min_exclusive=exclusive,
    )


def _output(name: str, unit: str | None, description: str, *, integer: bool = False) -> Variable:
    return Variable.output(name, unit, description, type="Integer" if integer else "Real")


_BODY = tuple(BY_NAME[f.name] for f in fields(ROBOT_DEFAULTS) if f.name in BY_NAME)

MOTOR_PARAMETERS: tuple[Variable, ...] = (
    _parameter("R_a", "Ohm", "Armature resistance of each motor (> 0)", low=0.0, exclusive=True),
    _parameter(
        "L_a",
        "H",
        "Armature inductance (>= 0); 0: the current follows the voltage at once "
        "(i = (v - k_e n_g w) / R_a) and i_L, i_R are not integrated",
        low=0.0,
    ),
    _parameter("k_t", "N.m/A", "Torque constant of each motor (>= 0)", low=0.0),
    _parameter("k_e", "V.s/rad", "Back-EMF constant of each motor (>= 0)", low=0.0),
    _parameter(
        "n_g",
        None,
        "Gear ratio: rotor turns per wheel turn, both relative to the body (> 0)",
        low=0.0,
        exclusive=True,
    ),
    _parameter(
        "J_m",
        "kg.m2",
        "Rotor inertia about its axis (>= 0); the rotor turns at phi_dot + n_g w",
        low=0.0,
    ),
    _parameter(
        "b_v",
        "N.m.s/rad",
        "Viscous friction between body and wheel, at the wheel (>= 0)",
        low=0.0,
    ),
    _parameter(
        "tau_c", "N.m", "Coulomb friction between body and wheel, at the wheel (>= 0)", low=0.0
    ),
    _parameter(
        "omega_c",
        "rad/s",
        "Smoothing of the Coulomb friction: tau_c tanh(w / omega_c) (> 0)",
        low=0.0,
        exclusive=True,
    ),
    _parameter(
        "V_max", "V", "Supply voltage: commands saturate at +-V_max (> 0)", low=0.0, exclusive=True
    ),
)

ENVIRONMENT_PARAMETERS: tuple[Variable, ...] = (
    _parameter(
        "slope",
        "rad",
        "Inclination of the ground plane (0 <= slope <= pi/2)",
        low=0.0,
        high=0.5 * math.pi,
    ),
    _parameter(
        "slope_dir",
        "rad",
        "Downhill direction on the ground plane, from the initial heading (psi = 0), "
        "> 0 to the left",
    ),
    _parameter("h_push", "m", "Height along the body axis above the axle where F_push acts"),
)

SENSOR_PARAMETERS: tuple[Variable, ...] = (
    _parameter("imu_x", "m", "IMU position along the body's forward axis b_x from the axle centre"),
    _parameter("imu_y", "m", "IMU position along the body's left axis b_y (the axle)"),
    _parameter("imu_z", "m", "IMU position along the body's up axis b_z"),
    *(_parameter(f"gyro_bias_{a}", "rad/s", f"Gyro bias about b_{a}") for a in _AXES),
    _parameter(
        "gyro_noise", "rad/s", "Gyro white noise, standard deviation per sample (>= 0)", low=0.0
    ),
    *(_parameter(f"acc_bias_{a}", "m/s2", f"Accelerometer bias along b_{a}") for a in _AXES),
    _parameter(
        "acc_noise",
        "m/s2",
        "Accelerometer white noise, standard deviation per sample (>= 0)",
        low=0.0,
    ),
    _parameter(
        "enc_cpr",
        None,
        "Encoder counts per wheel revolution relative to the body (>= 1)",
        low=1.0,
        high=2.0**30,
        integer=True,
    ),
    _parameter("enc_bias", "rad", "Added to each encoder's angle before quantization"),
    _parameter(
        "enc_noise",
        "rad",
        "Encoder white noise on the angle before quantization, standard deviation per sample "
        "(>= 0)",
        low=0.0,
    ),
    _parameter(
        "seed",
        None,
        "Seed of the sensor noise: the same seed gives the same noise",
        integer=True,
    ),
)

INPUTS: tuple[Variable, ...] = (
    *(
        Variable.input(
            f"v_{s}",
            "V",
            f"Voltage commanded to the {w} motor, clamped to +-V_max; > 0 drives forward",
        )
        for s, w in SIDES
    ),
    Variable.input(
        "F_push",
        "N",
        "Push on the body at h_push, along the heading and parallel to the ground; > 0 forward",
    ),
    Variable.input(
        "tau_yaw", "N.m", "Yaw torque on the body about the ground's normal; > 0 turns left"
    ),
)


STATES: tuple[Variable, ...] = (
    *(BY_NAME[n] for n in ROBOT_STATE_NAMES[:8]),
    *(
        Variable.output(
            f"i_{s}",
            "A",
            f"Armature current of the {w} motor; a state when L_a > 0 (its start value is the "
            "initial current), else (v_app - back-EMF) / R_a and its start value is ignored",
            initial="exact",
        )
        for s, w in SIDES
    ),
)

OUTPUTS: tuple[Variable, ...] = (
    BY_NAME["theta_L"],
    BY_NAME["theta_R"],
    _output(
        "E",
        "J",
        "Mechanical energy (body, wheels and rotors, gravity on the slope), zero potential with "
        "G at axle height over the origin",
    ),
    BY_NAME["fallen"],
    *(
        _output(f"v_app_{s}", "V", f"Voltage applied to the {w} motor: v_{s} clamped to +-V_max")
        for s, w in SIDES
    ),
    *(
        _output(
            f"tau_{s}",
            "N.m",
            f"{w.capitalize()} motor's torque on its wheel, n_g k_t i_{s} (friction excluded)",
        )
        for s, w in SIDES
    ),
    _output("P_el", "W", "Electrical power into both motors, v_app_L i_L + v_app_R i_R"),
    *(
        _output(
            f"gyro_{a}", "rad/s", f"Gyro about b_{a} ({rate} rate), sampled at communication points"
        )
        for a, rate in zip(_AXES, ("roll", "tilt", "yaw"))
    ),
    *(
        _output(f"acc_{a}", "m/s2", f"Accelerometer along b_{a}: specific force, {reading}")
        for a, reading in zip(
            _AXES, ("gravity included", "gravity included", "reads +g upright at rest")
        )
    ),
    *(
        _output(
            f"enc_{s}",
            None,
            f"{w.capitalize()} encoder: floor((theta_{s} - phi) enc_cpr / (2 pi)), zero at "
            "x = psi = phi = 0",
            integer=True,
        )
        for s, w in SIDES
    ),
    *(
        _output(f"enc_angle_{s}", "rad", f"The angle the {w} encoder's counts represent")
        for s, w in SIDES
    ),
)

ROBOT_VARIABLES: tuple[Variable, ...] = (
    *_BODY,
    *MOTOR_PARAMETERS,
    *ENVIRONMENT_PARAMETERS,
    *SENSOR_PARAMETERS,
    *INPUTS,
    *STATES,
    *OUTPUTS,
)

ROBOT_BY_NAME: dict[str, Variable] = {v.name: v for v in ROBOT_VARIABLES}
ROBOT_VR: dict[str, int] = {v.name: i for i, v in enumerate(ROBOT_VARIABLES)}
ROBOT_INPUT_NAMES = tuple(v.name for v in INPUTS)

if len(ROBOT_BY_NAME) != len(ROBOT_VARIABLES):
    raise ImportError("ROBOT_VARIABLES declares a name twice")
if {f.name for f in fields(RobotParameters)} | {f.name for f in fields(SensorParameters)} != {
    v.name for v in ROBOT_VARIABLES if v.causality == "parameter"
}:
    raise ImportError(
        "the robot's parameters must be those of RobotParameters and SensorParameters"
    )

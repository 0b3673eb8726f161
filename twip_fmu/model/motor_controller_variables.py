"""The one table of the motor controller FMU's variables (``dist/TWIP_motor_LQR.fmu``).

The balancing controller of the voltage-driven robot (``TWIP_motor``): its inputs carry the motor
FMU's sensor outputs of the same names (``gyro_y``, ``gyro_z``, ``acc_x``, ``acc_z``, and the
encoder counts ``enc_L``, ``enc_R`` as FMI Integers), its outputs ``v_L``, ``v_R`` connect to the
motor FMU's inputs of those names: wiring is by equal names. It also outputs its state estimate
(``*_est``), so that a run can draw it beside the plant's exact states.

The gains' start values are placeholders: ``build.motor_controller`` writes a design's
(``control.voltage_lqr``) as the FMU's start values, and a closed-loop run sets the design for
its robot. The position of a variable in the tuple is its value reference.

Bundled inside the FMU: standard library and sibling modules only.
"""

from __future__ import annotations

from .controller_variables import command_outputs, gain_error, gain_unit
from .robot import ROBOT_DEFAULTS, SensorParameters
from .robot_variables import ROBOT_BY_NAME
from .variables import Variable

#: The FMU's description in its modelDescription.xml.
MOTOR_CONTROLLER_DESCRIPTION = (
    "Voltage LQR balancing controller for the motor-driven TWIP (TWIP_motor): gyro, "
    "accelerometer and encoder counts in, state estimate and saturated motor voltages out"
)

#: Gains of ``v_sum = v_L + v_R`` on (x - x_ref, phi, x_dot, phi_dot, the v_sum in flight).
PITCH_GAINS = ("K_x", "K_phi", "K_x_dot", "K_phi_dot", "K_v_sum")
#: Gains of ``v_diff = v_R - v_L`` on (psi - psi_ref, psi_dot, the v_diff in flight).
YAW_GAINS = ("K_psi", "K_psi_dot", "K_v_diff")
MOTOR_GAINS = (*PITCH_GAINS, *YAW_GAINS)
#: The sensor outputs of the motor FMU the estimator reads, in ``estimator.Sample``'s order.
SENSED = ("gyro_y", "gyro_z", "acc_x", "acc_z", "enc_L", "enc_R")
MOTOR_REFERENCES = ("x_ref", "psi_ref")
VOLTAGES = ("v_L", "v_R")
#: The estimator's constants that a scenario may set (``[controller] estimator``).
ESTIMATOR_PARAMETERS = ("enc_cpr", "tilt_time", "speed_time", "yaw_gyro")

#: Defaults of the estimator's time constants [s] (docs/closed-loop.md says why).
DEFAULT_TILT_TIME = 1.0
DEFAULT_SPEED_TIME = 0.02


def _gain(name: str) -> Variable:
    command = "v_sum" if name in PITCH_GAINS else "v_diff"
    if name == f"K_{command}":
        # The gain on the command still in flight: a voltage on a voltage, no unit.
        error, unit = f"{command}_applied", None
    else:
        error, unit = gain_error(name, MOTOR_REFERENCES), gain_unit(name, "V")
    return Variable.parameter(
        name,
        0.0,
        unit,
        f"Gain: the next {command} = -(... + {name} {error} + ...); the default is the "
        "build's voltage LQR design",
    )


def _sensed(name: str) -> Variable:
    plant = ROBOT_BY_NAME[name]
    return Variable.fed_by(plant, f"From the motor FMU's output {name}: {plant.description}")


#: The robot's states the estimator estimates, in ``estimator.Estimate``'s order, and what each is.
_ESTIMATED = {
    "x": "the distance along the heading",
    "psi": "the yaw",
    "phi": "the tilt",
    "x_dot": "the forward speed",
    "psi_dot": "the yaw rate",
    "phi_dot": "the tilt rate",
}


def _estimate(name: str, unit: str | None, what: str) -> Variable:
    return Variable.output(
        name, unit, f"Estimate of {what} from the sensors, at the last sample", discrete=True
    )


MOTOR_CONTROLLER_VARIABLES: tuple[Variable, ...] = (
    Variable.parameter(
        "V_max",
        ROBOT_DEFAULTS.V_max,
        "V",
        "Voltage limit of each command (> 0): |v_sum| first to 2 V_max, then |v_diff| to what "
        "is left, so balance keeps the voltage it needs",
        min=0.0,
        min_exclusive=True,
    ),
    *(_gain(name) for name in MOTOR_GAINS),
    Variable.parameter(
        "R", ROBOT_DEFAULTS.R, "m", "Wheel radius (> 0)", min=0.0, min_exclusive=True
    ),
    Variable.parameter(
        "L",
        ROBOT_DEFAULTS.L,
        "m",
        "Half the distance between the wheels (> 0)",
        min=0.0,
        min_exclusive=True,
    ),
    Variable.parameter(
        "enc_cpr",
        SensorParameters().enc_cpr,
        None,
        "Encoder counts per wheel turn against the body (>= 1), the motor FMU's enc_cpr",
        type="Integer",
        min=1.0,
        max=2.0**30,
    ),
    Variable.parameter(
        "tilt_time",
        DEFAULT_TILT_TIME,
        "s",
        "Time constant of the tilt's complementary filter (> 0): the accelerometer corrects "
        "the integrated gyro, and estimates its bias, over this time",
        min=0.0,
        min_exclusive=True,
    ),
    Variable.parameter(
        "speed_time",
        DEFAULT_SPEED_TIME,
        "s",
        "Time constant of the low-pass on the encoders' rates (>= 0; 0: the raw difference)",
        min=0.0,
    ),
    Variable.parameter(
        "yaw_gyro",
        0.0,
        None,
        "Weight of gyro_z in the yaw rate (0..1); the rest is the encoders' (0: no yaw gyro)",
        min=0.0,
        max=1.0,
    ),
    *(_sensed(name) for name in SENSED),
    Variable.input("x_ref", "m", "Position reference along the heading"),
    Variable.input("psi_ref", "rad", "Yaw reference; > 0 is to the left"),
    *command_outputs(
        "v",
        "V",
        lambda name, motor: (
            f"Voltage command for the {motor} motor (connect to the motor "
            f"FMU's {name}), |value| <= V_max; computed from the sample at t, output from t + h"
        ),
        "V_max",
    ),
    # In ``estimator.Estimate``'s order of the states, then the gyro bias (``ESTIMATES``).
    *(
        _estimate(f"{state}_est", ROBOT_BY_NAME[state].unit, f"{state}, {what}")
        for state, what in _ESTIMATED.items()
    ),
    _estimate("gyro_bias_est", ROBOT_BY_NAME["gyro_bias_y"].unit, "the gyro's bias about b_y"),
)

#: The estimate outputs, in ``estimator.Estimate``'s order of the states, then the gyro bias.
ESTIMATES = tuple(v.name for v in MOTOR_CONTROLLER_VARIABLES if v.name.endswith("_est"))
MOTOR_CONTROLLER_BY_NAME: dict[str, Variable] = {v.name: v for v in MOTOR_CONTROLLER_VARIABLES}
MOTOR_CONTROLLER_VR: dict[str, int] = {v.name: i for i, v in enumerate(MOTOR_CONTROLLER_VARIABLES)}

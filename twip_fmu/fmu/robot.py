"""The motor FMU's slave (``TWIP_motor``): an FMI 2.0 co-simulation adapter around
``twip_fmu.model.robot``.

Step contract
-------------
* ``doStep(t, h)`` integrates the robot from ``t`` to ``t + h`` with the inputs (``v_L``, ``v_R``,
  ``F_push``, ``tau_yaw``) held at the values last set, with the same adaptive DOP853 solver and
  tolerance rules as the torque plant (``setupExperiment``'s tolerance, else
  ``DEFAULT_TOLERANCE``; below ``MIN_TOLERANCE`` raised to it with a warning).
* The states (the plant's eight and the currents ``i_L``, ``i_R``) start from their start values
  (``initial="exact"``); with ``L_a = 0`` the currents are not integrated and their start values
  are ignored.
* Outputs are the values at the communication point with the inputs held over the step that
  ended there: they do not change when an input is set (no direct feedthrough). The sensors
  are sampled there: sample 0 at ``exitInitializationMode``, sample k after the k-th successful
  ``doStep``; the noise of sample k is fixed by ``seed``, k and the channel (``robot.gaussian``),
  so a reset repeats it and a restored FMU state continues it.
* The fall: when ``|phi|`` reaches pi/2 the step locates the instant, the body rests on the
  ground with every speed zero, ``fallen`` is raised and the states stay there until
  ``fmi2Reset``; the sensors keep sampling the body at rest.

Errors are those of the torque plant (``twip_fmu.fmu.plant``'s docstring): a rejected value is
not applied and marks the instance failed with a logged message naming it; values that make the
equations overflow fail initialization or the step, naming the extreme values; no output ever
becomes NaN or inf.

Bundled inside the FMU: standard library, pythonfmu and sibling modules only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import fields
from typing import Any, cast

from ..model import robot_variables
from ..model.integrator import DEFAULT_TOLERANCE, Dop853, Rhs
from ..model.physics import wheel_angles
from ..model.robot import (
    ROBOT_DEFAULTS,
    ROBOT_STATE_NAMES,
    RobotCoefficients,
    RobotInputs,
    RobotParameters,
    RobotState,
    SensorParameters,
    derivatives,
    energy,
    held_derivatives,
    motor_outputs,
    quasi_static,
    read_sensors,
)
from ..model.robot_variables import ROBOT_BY_NAME, ROBOT_INPUT_NAMES, ROBOT_VARIABLES, ROBOT_VR
from . import state_checks
from .plant_slave import EXTREME, PlantSlave, extreme_causes
from .table_slave import INITIALIZING, StateHeader

_STATE_VR = tuple(ROBOT_VR[n] for n in ROBOT_STATE_NAMES)
_FIRST, _LAST = _STATE_VR[0], _STATE_VR[-1]
assert _STATE_VR == tuple(range(_FIRST, _LAST + 1))
_INPUT_VR = tuple(ROBOT_VR[n] for n in ROBOT_INPUT_NAMES)
_ROBOT_FIELDS = tuple(f.name for f in fields(RobotParameters))
_SENSOR_FIELDS = tuple(f.name for f in fields(SensorParameters))
#: The sensors' Integer parameters, given by name in ``_parameters_of``.
_SENSOR_INTEGERS = ("enc_cpr", "seed")
assert all(ROBOT_BY_NAME[n].type == "Integer" for n in _SENSOR_INTEGERS)
_MOTOR_OUT = tuple(ROBOT_VR[n] for n in ("v_app_L", "v_app_R", "i_L", "i_R", "tau_L", "tau_R"))
_SENSOR_OUT = tuple(
    ROBOT_VR[n]
    for n in (
        "gyro_x",
        "gyro_y",
        "gyro_z",
        "acc_x",
        "acc_y",
        "acc_z",
        "enc_L",
        "enc_R",
        "enc_angle_L",
        "enc_angle_R",
    )
)
_THETA_L, _THETA_R = ROBOT_VR["theta_L"], ROBOT_VR["theta_R"]
_E, _P_EL, _FALLEN = ROBOT_VR["E"], ROBOT_VR["P_el"], ROBOT_VR["fallen"]
_PHI = ROBOT_STATE_NAMES.index("phi")
_HALF_PI = 0.5 * math.pi
_STATE_FORMAT = "twip-fmu-motor-state-1"


def _fall_event(y: Sequence[float]) -> float:
    return abs(y[_PHI]) - _HALF_PI


def _robot_state_of(y: Sequence[float]) -> RobotState:
    """``y`` as the 10 states: a ``ValueError`` if it has another length. The solver returns as
    many states as it was started with, and the table types the state slots Real."""
    x, psi, phi, x_dot, psi_dot, phi_dot, p_x, p_y, i_L, i_R = y
    return (x, psi, phi, x_dot, psi_dot, phi_dot, p_x, p_y, i_L, i_R)


def _parameters_of(values: Sequence[float | bool]) -> tuple[RobotParameters, SensorParameters]:
    robot = RobotParameters(**{n: float(values[ROBOT_VR[n]]) for n in _ROBOT_FIELDS})
    # Integer variables hold ints in values (the table's checks), Real ones floats: the
    # conversions change no value, they only type it.
    sensors = SensorParameters(
        **{n: float(values[ROBOT_VR[n]]) for n in _SENSOR_FIELDS if n not in _SENSOR_INTEGERS},
        enc_cpr=int(values[ROBOT_VR["enc_cpr"]]),
        seed=int(values[ROBOT_VR["seed"]]),
    )
    return robot, sensors


def _coefficients(robot: RobotParameters) -> RobotCoefficients | None:
    """The parameter groups, or ``None`` if one overflows or divides by zero (``R = 1e-300``:
    ``R^2`` underflows to 0)."""
    try:
        k = RobotCoefficients.of(robot)
    except ArithmeticError:
        return None
    return k if all(math.isfinite(c) for c in k) else None


def _extreme(values: Sequence[float | bool], y: Sequence[float]) -> str:
    """The parameters, inputs and states with an extreme magnitude, largest first, as text: a
    parameter against its default (when that is not 0)."""
    return extreme_causes(
        (
            (
                var.name,
                var.unit,
                float(y[vr - _FIRST] if _FIRST <= vr <= _LAST else values[vr]),
                abs(float(getattr(ROBOT_DEFAULTS, var.name, 0.0))) or None,
            )
            for vr, var in enumerate(ROBOT_VARIABLES)
            if var.type == "Real" and var.initial != "calculated"
        ),
        f"no parameter, input or state is beyond {EXTREME:g} times its scale",
    )


class TWIP_motor(PlantSlave):  # the class name is the FMU's model identifier
    description = robot_variables.ROBOT_DESCRIPTION
    TABLE = ROBOT_VARIABLES
    STATE_FORMAT = _STATE_FORMAT
    STATE_FIELDS = ("tolerance", "y", "inputs", "sample", "solver")

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._robot, self._sensors = _parameters_of(self._values)
        self._k = RobotCoefficients.of(self._robot)
        self._solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
        self._inputs: RobotInputs = (math.nan, math.nan, math.nan, math.nan)
        self._rhs: Rhs = cast(Rhs, held_derivatives(self._k, (0.0, 0.0, 0.0, 0.0)))
        self._y: RobotState = self._start_state()
        self._sample = 0

    def _start_state(self) -> RobotState:
        return _robot_state_of([float(self._values[vr]) for vr in _STATE_VR])

    def _held(self) -> RobotInputs:
        v = self._values
        return (float(v[_INPUT_VR[0]]), float(v[_INPUT_VR[1]]), float(v[_INPUT_VR[2]]),
                float(v[_INPUT_VR[3]]))  # fmt: skip

    # -- reads in initialization mode ----------------------------------------------------------

    def _preview(self) -> None:
        """Publish what the current start values give (sample 0), so that a host reading
        calculated outputs in initialization mode (libcosim and Ecos do, to pass them to the
        controller before the first step) reads what ``exitInitializationMode`` will publish."""
        if self._phase != INITIALIZING or self._failure is not None:
            return
        self._robot, self._sensors = _parameters_of(self._values)
        k = _coefficients(self._robot)
        if k is None:
            return  # exitInitializationMode names the overflow
        self._k = k
        inputs = self._held()
        try:
            y = quasi_static(k, self._start_state(), inputs)
        except (ArithmeticError, ValueError):
            return
        if abs(y[_PHI]) < _HALF_PI:  # on the ground: exitInitializationMode rests it there
            self._sample = 0
            self._publish(y, inputs)

    def get_real(self, vrs: Iterable[int]) -> list[float]:
        self._preview()
        return super().get_real(vrs)

    def get_integer(self, vrs: Iterable[int]) -> list[int]:
        self._preview()
        return super().get_integer(vrs)

    def get_boolean(self, vrs: Iterable[int]) -> list[bool]:
        self._preview()
        return super().get_boolean(vrs)

    # -- life cycle --------------------------------------------------------------------------

    def _initialize(self) -> None:
        self._robot, self._sensors = _parameters_of(self._values)
        coefficients = _coefficients(self._robot)
        self._solver = Dop853(self._tolerance, self._tolerance)
        self._inputs = (math.nan, math.nan, math.nan, math.nan)
        self._sample = 0
        y = self._start_state()
        inputs = self._held()
        problem = None
        if coefficients is None:
            problem = "the parameter groups (m_B d^2, 1/R, n_g k_t, ...) overflow"
        else:
            self._k = k = coefficients
            try:
                y = quasi_static(k, y, inputs)
                if abs(y[_PHI]) >= _HALF_PI:
                    y = self._rest_on_ground(y)
                if not math.isfinite(sum(derivatives(k, y, inputs))):
                    problem = "the derivatives of the states overflow"
            except (ArithmeticError, ValueError) as error:
                problem = f"the equations overflow ({error})"
        if problem is None:
            self._solver.start(self._time, y)
            if self._publish(y, inputs):
                return
            problem = "the outputs overflow"
        self._reject(
            f"exitInitializationMode: {problem} at t = {self._time!r}, {_extreme(self._values, y)}"
        )

    def _step(self, current_time: float, step_size: float) -> bool:
        values = self._values
        t_end = current_time + step_size
        inputs = self._held()
        y = self._y
        if not values[_FALLEN]:
            if inputs != self._inputs:  # NaN before the first step: never equal
                self._inputs = inputs
                self._rhs = cast(Rhs, held_derivatives(self._k, inputs))
            span = (current_time, step_size)
            taken = self._advance(
                self._solver, self._rhs, span, _fall_event, _robot_state_of, self._rest_on_ground
            )
            if taken is None:
                return False
            y = taken
        self._sample += 1
        if not self._publish(quasi_static(self._k, y, inputs), inputs):
            self._sample -= 1
            self._reject(
                f"doStep({current_time!r}, {step_size!r}) failed: the outputs overflow at "
                f"t = {t_end!r}, {_extreme(values, y)}"
            )
            return False
        return True

    def _extreme(self, y: Sequence[float]) -> str:
        return _extreme(self._values, y)

    def _rest_on_ground(self, y: RobotState) -> RobotState:
        self._values[_FALLEN] = True
        return (y[0], y[1], math.copysign(_HALF_PI, y[2]), 0.0, 0.0, 0.0, y[6], y[7], y[8], y[9])

    def _publish(self, y: RobotState, inputs: RobotInputs) -> bool:
        """Make ``y`` the state, copied into the variables with every derived output and the
        sensors' sample ``self._sample``; ``False`` (nothing changed) if one is not finite."""
        k = self._k
        resting = bool(self._values[_FALLEN])
        try:
            theta = wheel_angles(self._robot, y[0], y[1])
            e = energy(k, y)
            motor = motor_outputs(k, y, inputs)
            # At rest on the ground the body does not accelerate: the IMU reads gravity.
            sensors = read_sensors(k, self._sensors, y, inputs, self._sample, resting=resting)
        except (ArithmeticError, ValueError):  # sin(inf): math domain error
            return False
        if not math.isfinite(sum(y) + sum(theta) + e + sum(motor) + sum(sensors)):
            return False
        values = self._values
        values[_FIRST : _LAST + 1] = y
        values[_THETA_L], values[_THETA_R], values[_E] = theta[0], theta[1], e
        for vr, value in zip(_MOTOR_OUT, motor[:6], strict=True):
            values[vr] = value
        values[_P_EL] = motor.P_el
        for vr, value in zip(_SENSOR_OUT, sensors, strict=True):
            values[vr] = value
        self._y = y
        return True

    # -- FMU state ---------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        values = (
            self._tolerance,
            list(self._y),
            list(self._inputs),
            self._sample,
            self._solver.snapshot(),
        )
        return dict(zip(self.STATE_FIELDS, values, strict=True))

    def _parse_state_extra(self, state: dict[str, Any], header: StateHeader) -> Callable[[], None]:
        values = header.values
        tolerance = state_checks.tolerance_field(state["tolerance"])
        y = _robot_state_of(state_checks.finite_list(state["y"], "y", len(ROBOT_STATE_NAMES)))
        # The value as the state holds it (an int stays one in the message).
        state_checks.check_in_range(ROBOT_BY_NAME["phi"], state["y"][_PHI], "y")
        v_L, v_R, F_push, tau_yaw = state_checks.held_inputs(state["inputs"], "inputs", 4, "inputs")
        inputs = (v_L, v_R, F_push, tau_yaw)
        sample = state["sample"]
        if isinstance(sample, bool) or not isinstance(sample, int) or sample < 0:
            raise ValueError(f"sample = {sample!r:.80}; valid: an integer >= 0")
        robot, sensors = _parameters_of(values)
        k = _coefficients(robot)
        if k is None:
            raise ValueError("values: the parameter groups overflow")
        rhs = cast(Rhs, held_derivatives(k, inputs))
        solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
        solver.restore(state["solver"], rhs)
        if len(solver.y) != len(y):
            raise ValueError(f"solver: {len(solver.y)} states; valid: {len(y)}")
        if header.running:
            state_checks.check_published(values[_FIRST : _LAST + 1], y)
            state_checks.check_solver_tolerance(solver, tolerance)

        def apply() -> None:
            self._tolerance, self._robot, self._sensors, self._k = tolerance, robot, sensors, k
            self._solver, self._inputs, self._rhs, self._y = solver, inputs, rhs, y
            self._sample = sample

        return apply

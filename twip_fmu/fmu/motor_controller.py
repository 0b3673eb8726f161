"""The voltage LQR controller of the motor-driven robot: its law (pure) and its slave
``TWIP_motor_LQR``.

Control law
-----------
On the estimate ``(x, psi, phi, x_dot, psi_dot, phi_dot)`` of ``model.estimator`` from the
sensor inputs, and the command being applied (``v_L``, ``v_R``, the outputs), in the decoupled
inputs ``v_sum = v_L + v_R`` and ``v_diff = v_R - v_L``::

    v_sum  = -(K_x (x - x_ref) + K_phi phi + K_x_dot x_dot + K_phi_dot phi_dot + K_v_sum v_sum_0)
    v_diff = -(K_psi (psi - psi_ref) + K_psi_dot psi_dot + K_v_diff v_diff_0)

(``v_sum_0``, ``v_diff_0``: the command in flight, which the delay-aware design of
``control.voltage_lqr`` feeds back). Saturation as the torque controller's: ``|v_sum|`` to
``2 V_max``, then ``|v_diff|`` to what is left, so both commands stay within ``+-V_max`` and the
yaw yields first; ``saturated`` says when.

Step contract
-------------
A digital controller with one step of computation delay. ``exitInitializationMode`` takes the
sensor inputs set during initialization as the first sample (``estimator.start``) and outputs
``v_L = v_R = 0``: no command has been computed yet. ``doStep(t, h)`` reads the sensor inputs
set before it (the motor FMU's sample at ``t``), updates the estimate with them (``dt`` = ``t``
minus the time of the previous sample: the estimator runs at the communication points, whatever
their spacing; the same point again changes nothing), computes the command and outputs it, with
the estimate, at ``t + h``. No output depends on an input without a step between (no direct
feedthrough), so the order in which a master steps the two FMUs does not matter.

Errors as in the torque controller (``fmu.controller``): a rejected value is not applied, is
logged naming the variable and its range, and every following ``doStep`` is refused until
``fmi2Reset``; a command or estimate that overflows fails the step and names the terms.

FMU state: the table's values, the phase, the failure, the time (``table_slave``), the estimate
and the time of its last sample, tagged ``twip-fmu-motor-lqr-state-1``; restored bit for bit.

Bundled inside the FMU: standard library, pythonfmu and sibling modules only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from ..model.estimator import Estimate, EstimatorConstants, Sample, start, update
from ..model.motor_controller_variables import (
    ESTIMATES,
    MOTOR_CONTROLLER_DESCRIPTION,
    MOTOR_CONTROLLER_VARIABLES,
    MOTOR_CONTROLLER_VR,
    MOTOR_GAINS,
    MOTOR_REFERENCES,
    SENSED,
    VOLTAGES,
)
from .controller import saturate
from .state_checks import check_bounded, finite_list
from .table_slave import StateHeader, TableSlave


class VoltageLaw(NamedTuple):
    """The gains (``MOTOR_GAINS``) and the limit."""

    K_x: float
    K_phi: float
    K_x_dot: float
    K_phi_dot: float
    K_v_sum: float
    K_psi: float
    K_psi_dot: float
    K_v_diff: float
    V_max: float


def wheel_voltages(
    law: VoltageLaw,
    estimate: Sequence[float],
    references: Sequence[float],
    applied: Sequence[float],
) -> tuple[float, float, bool]:
    """``(v_L, v_R, saturated)`` for ``estimate = (x, psi, phi, x_dot, psi_dot, phi_dot)``,
    ``references = (x_ref, psi_ref)`` and the command in flight ``applied = (v_L, v_R)``: the
    law of the module docstring. ``OverflowError`` naming the terms if a sum is not finite."""
    x, psi, phi, x_dot, psi_dot, phi_dot = estimate[:6]
    x_ref, psi_ref = references
    v_sum_0, v_diff_0 = applied[0] + applied[1], applied[1] - applied[0]
    terms_sum = (
        law.K_x * (x - x_ref),
        law.K_phi * phi,
        law.K_x_dot * x_dot,
        law.K_phi_dot * phi_dot,
        law.K_v_sum * v_sum_0,
    )
    terms_diff = (law.K_psi * (psi - psi_ref), law.K_psi_dot * psi_dot, law.K_v_diff * v_diff_0)
    v_sum, v_diff = -sum(terms_sum), -sum(terms_diff)
    if not math.isfinite(v_sum + v_diff):
        named = [
            f"{name} term = {value!r}"
            for name, value in zip(MOTOR_GAINS, (*terms_sum, *terms_diff), strict=True)
            if not math.isfinite(value) or abs(value) > 1e300
        ]
        raise OverflowError(
            "the voltage command overflows: "
            + (", ".join(named) or "the sum of the terms")
            + "; valid: gains whose products with the estimate stay finite"
        )
    return saturate(v_sum, v_diff, law.V_max)


_VR = MOTOR_CONTROLLER_VR
_LAW_VR = tuple(_VR[n] for n in (*MOTOR_GAINS, "V_max"))
_CONSTANT_VR = tuple(_VR[n] for n in EstimatorConstants._fields)
_SENSED_VR = tuple(_VR[n] for n in SENSED)
_REFERENCE_VR = tuple(_VR[n] for n in MOTOR_REFERENCES)
_V_L, _V_R = (_VR[n] for n in VOLTAGES)
_SATURATED = _VR["saturated"]
_ESTIMATE_VR = tuple(_VR[n] for n in ESTIMATES)
_STATE_FORMAT = "twip-fmu-motor-lqr-state-1"


def _law_of(values: Sequence[Any]) -> VoltageLaw:
    return VoltageLaw._make(float(values[vr]) for vr in _LAW_VR)


def _constants_of(values: Sequence[Any]) -> EstimatorConstants:
    R, L, cpr, tilt, speed, yaw = (values[vr] for vr in _CONSTANT_VR)
    return EstimatorConstants(float(R), float(L), int(cpr), float(tilt), float(speed), float(yaw))


class TWIP_motor_LQR(TableSlave):  # the class name is the FMU's model identifier
    description = MOTOR_CONTROLLER_DESCRIPTION
    TABLE = MOTOR_CONTROLLER_VARIABLES
    STATE_FORMAT = _STATE_FORMAT
    STATE_FIELDS = ("estimate", "sample_time")

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._law = _law_of(self._values)
        self._constants = _constants_of(self._values)
        self._estimate: Estimate | None = None
        self._sample_time: float | None = None

    def _sample(self) -> Sample:
        v = self._values
        g_y, g_z, a_x, a_z, e_L, e_R = (v[vr] for vr in _SENSED_VR)
        return Sample(float(g_y), float(g_z), float(a_x), float(a_z), int(e_L), int(e_R))

    def _initialize(self) -> None:
        self._law = _law_of(self._values)
        self._constants = _constants_of(self._values)
        values = self._values
        try:
            estimate = start(self._constants, self._sample())
        except (ArithmeticError, ValueError) as error:
            self._reject(f"exitInitializationMode failed: the first estimate: {error}")
            return
        if not self._publish_estimate(estimate, "exitInitializationMode"):
            return
        values[_V_L] = values[_V_R] = 0.0
        values[_SATURATED] = False

    def _step(self, current_time: float, step_size: float) -> bool:
        caller = f"doStep({current_time!r}, {step_size!r})"
        values = self._values
        previous = self._estimate
        assert previous is not None and self._sample_time is not None  # set at initialization
        try:
            estimate = update(
                self._constants, previous, self._sample(), current_time - self._sample_time
            )
            command = wheel_voltages(
                self._law,
                estimate,
                [float(values[vr]) for vr in _REFERENCE_VR],
                [float(values[_V_L]), float(values[_V_R])],
            )
        except (ArithmeticError, ValueError) as error:
            self._reject(f"{caller} failed at t = {current_time!r}: {error}")
            return False
        if not self._publish_estimate(estimate, caller):
            return False
        self._sample_time = current_time
        values[_V_L], values[_V_R], values[_SATURATED] = command
        return True

    def _publish_estimate(self, estimate: Estimate, caller: str) -> bool:
        if not all(math.isfinite(v) for v in estimate):
            self._reject(
                f"{caller} failed: the estimate is not finite ({estimate!r}); the sensor "
                "inputs or the estimator's constants are extreme"
            )
            return False
        values = self._values
        for vr, value in zip(_ESTIMATE_VR, (*estimate.states, estimate.bias), strict=True):
            values[vr] = value
        self._estimate = estimate
        if self._sample_time is None:
            self._sample_time = self._time
        return True

    # -- FMU state ---------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        return {
            "estimate": None if self._estimate is None else list(self._estimate),
            "sample_time": self._sample_time,
        }

    def _parse_state_extra(self, state: dict[str, Any], header: StateHeader) -> Callable[[], None]:
        values, time = header.values, header.time
        raw, sample_time = state["estimate"], state["sample_time"]
        if raw is None:
            if sample_time is not None or header.running:
                raise ValueError(
                    "estimate = None; valid: None only before exitInitializationMode, with "
                    "sample_time = None"
                )
            estimate = None
        else:
            estimate = Estimate._make(finite_list(raw, "estimate", len(Estimate._fields)))
        if estimate is not None and not (
            type(sample_time) in (int, float) and math.isfinite(sample_time) and sample_time <= time
        ):
            raise ValueError(
                f"sample_time = {sample_time!r:.80}; valid: a finite time <= time = {time!r}"
            )
        law, constants = _law_of(values), _constants_of(values)
        check_bounded(values, MOTOR_CONTROLLER_VARIABLES, (_V_L, _V_R), "V_max", law.V_max)
        restored_time = None if sample_time is None else float(sample_time)

        def apply() -> None:
            self._law, self._constants = law, constants
            self._estimate, self._sample_time = estimate, restored_time

        return apply

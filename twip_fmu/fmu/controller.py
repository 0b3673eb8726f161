"""The LQR balancing controller: its control law (pure) and its pythonfmu slave ``TWIP_LQR``.

Control law
-----------
State feedback on the errors from the references, in the plant's decoupled inputs
``tau_sum = tau_L + tau_R`` (forward and tilt) and ``tau_diff = tau_R - tau_L`` (yaw)::

    tau_sum  = -(K_x (x - x_ref) + K_phi phi + K_x_dot (x_dot - v_ref) + K_phi_dot phi_dot)
    tau_diff = -(K_psi (psi - psi_ref) + K_psi_dot psi_dot)

With ``track_speed`` the position term is dropped (``x``, ``x_ref`` ignored) and the law tracks
``v_ref``. Saturation: ``|tau_sum|`` is limited to ``2 tau_max`` first, then ``|tau_diff|`` to
what is left, ``2 tau_max - |tau_sum|``, so both wheels stay within ``+-tau_max`` and the yaw
command yields before the balance command does. The gains come from ``twip_fmu.control.lqr`` (LQR).

Step contract
-------------
The controller is a sampled state feedback with one communication step of computation delay,
like a digital controller that computes while the last command is applied: ``doStep(t, h)``
reads the inputs set before it (the measurements and references at ``t``), computes the
command, and outputs it at ``t + h``; the outputs change only in ``doStep`` (no direct
feedthrough, as the model description's ``ModelStructure`` declares). At
``exitInitializationMode`` the first command is computed from the inputs set during
initialization, so a master that sets the plant's initial states there starts with the right
torque. The result is the same whatever order a master steps the FMUs in (Jacobi or
Gauss-Seidel).

Errors
------
As in the plant's slave (``twip_fmu.fmu.plant``), nothing raises (pythonfmu would turn it into
``fmi2Fatal``): a rejected value (a non-finite measurement or reference, a tilt beyond +-pi/2, a
``tau_max <= 0``, a parameter set after initialization, an output set) is not applied, an
``fmi2Error`` message naming the variable and its valid range is logged, and every following
``doStep`` returns ``fmi2Discard`` with that message until ``fmi2Reset``: a controller must not
keep commanding torques from a measurement it could not use.

Gains are any finite numbers, but a command whose sum overflows (``K_phi = 1.7e308`` with
``phi = 1.5``) has no meaning, not even its sign: ``wheel_torques`` raises ``OverflowError``
naming the gains and errors of the overflowing sum, and the step (or ``exitInitializationMode``)
fails like a rejected value, the outputs keeping their last finite values. A sum that is merely
large saturates as usual.

FMU state: the table's values, the phase, the failure and the time (``table_slave``), tagged
``twip-fmu-lqr-state-1``; the law is re-read from the restored values. Restoring works in every
phase, step mode included, and a plant's state is refused. pythonfmu answers
``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` itself, as for the plant (``twip_fmu.slave``).

This module is bundled inside the controller FMU and imports only the standard library,
pythonfmu and its sibling modules.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from ..model.controller_variables import (
    COMMANDS,
    CONTROLLER_DESCRIPTION,
    CONTROLLER_VALUE_REFERENCE,
    CONTROLLER_VARIABLES,
    GAINS,
    MEASURED,
    REFERENCES,
    gain_error,
)
from .state_checks import check_bounded
from .table_slave import StateHeader, TableSlave


class Law(NamedTuple):
    """The controller's parameters: gains (names of ``controller_variables.GAINS``), limit, mode."""

    K_x: float
    K_phi: float
    K_x_dot: float
    K_phi_dot: float
    K_psi: float
    K_psi_dot: float
    tau_max: float
    track_speed: bool


def wheel_torques(
    law: Law, measured: Sequence[float], references: Sequence[float]
) -> tuple[float, float, bool]:
    """``(tau_L, tau_R, saturated)`` for ``measured = (x, psi, phi, x_dot, psi_dot, phi_dot)`` and
    ``references = (x_ref, v_ref, psi_ref)``: the law of the module docstring.

    Raises ``OverflowError`` naming the terms when ``tau_sum`` or ``tau_diff`` is not finite."""
    x, psi, phi, x_dot, psi_dot, phi_dot = measured
    x_ref, v_ref, psi_ref = references
    position_error = 0.0 if law.track_speed else x - x_ref
    tau_sum = -(
        law.K_x * position_error
        + law.K_phi * phi
        + law.K_x_dot * (x_dot - v_ref)
        + law.K_phi_dot * phi_dot
    )
    tau_diff = -(law.K_psi * (psi - psi_ref) + law.K_psi_dot * psi_dot)
    if not math.isfinite(tau_sum + tau_diff):
        raise OverflowError(
            _overflow_message(
                law, [position_error, phi, x_dot - v_ref, phi_dot, psi - psi_ref, psi_dot]
            )
        )
    return saturate(tau_sum, tau_diff, law.tau_max)


def saturate(total: float, difference: float, limit: float) -> tuple[float, float, bool]:
    """``(left, right, saturated)`` for the decoupled commands ``total = left + right`` and
    ``difference = right - left``, each wheel's within ``+-limit``: ``|total|`` is limited to
    ``2 limit`` first, then ``|difference|`` to what is left, so the turn yields before the
    balance does (the torque and the voltage controllers alike)."""
    bound = 2.0 * limit
    saturated = False
    if abs(total) > bound:
        total, saturated = math.copysign(bound, total), True
    room = bound - abs(total)
    if abs(difference) > room:
        difference, saturated = math.copysign(room, difference), True
    # The clamp only removes the rounding of the half-sums at the limit.
    left = min(max(0.5 * (total - difference), -limit), limit)
    right = min(max(0.5 * (total + difference), -limit), limit)
    return left, right, saturated


def _overflow_message(law: Law, errors: Sequence[float]) -> str:
    terms = [
        f"{name} * {error_name} = {getattr(law, name)!r} * {error!r}"
        for name, error_name, error in zip(GAINS, _ERROR_NAMES, errors, strict=True)
        if not math.isfinite(getattr(law, name) * error) or abs(getattr(law, name) * error) > 1e300
    ]
    return (
        "the torque command overflows: "
        + (", ".join(terms) or "the sum of the terms")
        + "; valid: gains whose products with the errors stay finite"
    )


_ERROR_NAMES = tuple(gain_error(name, REFERENCES) for name in GAINS)
_VR = CONTROLLER_VALUE_REFERENCE
_LAW_VR = tuple(_VR[n] for n in (*GAINS, "tau_max", "track_speed"))
_MEASURED_VR = tuple(_VR[n] for n in MEASURED)
_REFERENCE_VR = tuple(_VR[n] for n in REFERENCES)
_TAU_L, _TAU_R = (_VR[n] for n in COMMANDS)
_SATURATED = _VR["saturated"]


def _law_of(values: Sequence[Any]) -> Law:
    return Law._make([*(float(values[vr]) for vr in _LAW_VR[:-1]), bool(values[_LAW_VR[-1]])])


# The class name is the FMU's model identifier, hence not CapWords.
class TWIP_LQR(TableSlave):
    description = CONTROLLER_DESCRIPTION
    TABLE = CONTROLLER_VARIABLES

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._law = _law_of(self._values)

    STATE_FORMAT = "twip-fmu-lqr-state-1"

    def _initialize(self) -> None:
        self._law = _law_of(self._values)
        self._command("exitInitializationMode")

    def _step(self, current_time: float, step_size: float) -> bool:
        return self._command(f"doStep({current_time!r}, {step_size!r})")

    def _command(self, caller: str) -> bool:
        """The command from the inputs as they are now, published as the outputs; ``False``
        (outputs unchanged, instance failed) if it overflows."""
        values = self._values
        try:
            tau_L, tau_R, saturated = wheel_torques(
                self._law,
                [values[vr] for vr in _MEASURED_VR],
                [values[vr] for vr in _REFERENCE_VR],
            )
        except OverflowError as error:
            self._reject(f"{caller} failed at t = {self._time!r}: {error}")
            return False
        values[_TAU_L], values[_TAU_R], values[_SATURATED] = tau_L, tau_R, saturated
        return True

    def _parse_state_extra(self, state: dict[str, Any], header: StateHeader) -> Callable[[], None]:
        values = header.values
        law = _law_of(values)
        check_bounded(values, CONTROLLER_VARIABLES, (_TAU_L, _TAU_R), "tau_max", law.tau_max)

        def apply() -> None:
            self._law = law

        return apply

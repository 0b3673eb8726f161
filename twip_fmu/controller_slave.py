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
command yields before the balance command does. The gains come from ``twip_fmu.control`` (LQR).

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
As in the plant's slave (``twip_fmu.slave``), nothing raises (pythonfmu would turn it into
``fmi2Fatal``): a rejected value (a non-finite measurement or reference, a tilt beyond +-pi/2, a
``tau_max <= 0``, a parameter set after initialization, an output set) is not applied, an
``fmi2Error`` message naming the variable and its valid range is logged, and every following
``doStep`` returns ``fmi2Discard`` with that message until ``fmi2Reset``: a controller must not
keep commanding torques from a measurement it could not use.

This module is bundled inside the controller FMU and imports only the standard library,
pythonfmu and its sibling modules.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from .controller_variables import (
    COMMANDS,
    CONTROLLER_VALUE_REFERENCE,
    CONTROLLER_VARIABLES,
    GAINS,
    MEASURED,
    REFERENCES,
)
from .variables import Variable, load_start_values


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
    ``references = (x_ref, v_ref, psi_ref)``: the law of the module docstring."""
    x, psi, phi, x_dot, psi_dot, phi_dot = measured
    x_ref, v_ref, psi_ref = references
    position_error = 0.0 if law.track_speed else x - x_ref
    tau_sum = -(law.K_x * position_error + law.K_phi * phi + law.K_x_dot * (x_dot - v_ref)
                + law.K_phi_dot * phi_dot)
    tau_diff = -(law.K_psi * (psi - psi_ref) + law.K_psi_dot * psi_dot)
    limit = 2.0 * law.tau_max
    saturated = False
    if abs(tau_sum) > limit:
        tau_sum, saturated = math.copysign(limit, tau_sum), True
    room = limit - abs(tau_sum)
    if abs(tau_diff) > room:
        tau_diff, saturated = math.copysign(room, tau_diff), True
    # The clamp only removes the rounding of the half-sums at the limit.
    tau_max = law.tau_max
    tau_L = min(max(0.5 * (tau_sum - tau_diff), -tau_max), tau_max)
    tau_R = min(max(0.5 * (tau_sum + tau_diff), -tau_max), tau_max)
    return tau_L, tau_R, saturated


_VR = CONTROLLER_VALUE_REFERENCE
_LAW_VR = tuple(_VR[n] for n in (*GAINS, "tau_max", "track_speed"))
_MEASURED_VR = tuple(_VR[n] for n in MEASURED)
_REFERENCE_VR = tuple(_VR[n] for n in REFERENCES)
_TAU_L, _TAU_R = (_VR[n] for n in COMMANDS)
_SATURATED = _VR["saturated"]

# FMI 2.0 co-simulation states of an instance (spec section 4.2.4).
_INSTANTIATED, _INITIALIZING, _STEPPING, _TERMINATED = range(4)
_PHASE_NAME = ("instantiated", "initialization mode", "step mode", "terminated")
_INF = math.inf


# The class name is the FMU's model identifier, hence not CapWords.
class TWIP_LQR(Fmi2Slave):
    author = "twip-fmu"
    description = (
        "LQR state-feedback controller for the TWIP plant: balance, position or speed tracking "
        "and yaw; measured states and references in, saturated wheel torques out"
    )

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._values = load_start_values(self.resources, CONTROLLER_VARIABLES)
        self._phase = _INSTANTIATED
        self._failure: str | None = None
        self._set_time(0.0)
        self._law = self._read_law()
        self._real_vrs = frozenset(
            i for i, v in enumerate(CONTROLLER_VARIABLES) if v.type == "Real"
        )
        self._boolean_vrs = frozenset(
            i for i, v in enumerate(CONTROLLER_VARIABLES) if v.type == "Boolean"
        )
        for vr, var in enumerate(CONTROLLER_VARIABLES):
            kind = Real if var.type == "Real" else Boolean
            self.register_variable(
                kind(
                    var.name,
                    causality=Fmi2Causality[var.causality],
                    variability=Fmi2Variability[var.variability],
                    initial=None if var.initial is None else Fmi2Initial[var.initial],
                    description=var.description,
                    getter=lambda vr=vr: self._values[vr],
                    setter=lambda value, vr=vr: self._set(vr, value),
                )
            )

    # -- values ------------------------------------------------------------------------------

    def _read_law(self) -> Law:
        values = self._values
        return Law._make([*(float(values[vr]) for vr in _LAW_VR[:-1]),
                          bool(values[_LAW_VR[-1]])])

    def _reject(self, message: str) -> None:
        self._failure = message
        self.log(message, Fmi2Status.error)

    def _settable(self, var: Variable) -> str | None:
        """Why ``var`` cannot be set in the current phase, or ``None`` if it can."""
        if var.causality == "input":
            return None if self._phase != _TERMINATED else "the instance is terminated"
        if var.causality == "parameter":
            if self._phase in (_INSTANTIATED, _INITIALIZING):
                return None
            return (f"{var.name} can only be set before exitInitializationMode (it is a fixed "
                    f"parameter); the instance is in {_PHASE_NAME[self._phase]}")
        return f"{var.name} is a calculated output and cannot be set"

    def _set(self, vr: int, value: float | bool, function: str = "setReal") -> None:
        var = CONTROLLER_VARIABLES[vr]
        why = self._settable(var)
        if why is None:
            problem = var.check(value)  # type: ignore[arg-type]
            if problem is None:
                self._values[vr] = value
                return
            why = problem
        self._reject(f"{function} rejected: {why}")

    def set_real(self, vrs: Iterable[int], values: Iterable[float]) -> None:
        for vr, value in zip(vrs, values, strict=False):
            if vr in self._real_vrs:
                self._set(vr, value)
            else:
                self._reject(f"setReal rejected: value reference {vr} is not a Real variable")

    def set_boolean(self, vrs: Iterable[int], values: Iterable[bool]) -> None:
        for vr, value in zip(vrs, values, strict=False):
            if vr in self._boolean_vrs:
                self._set(vr, bool(value), "setBoolean")
            else:
                self._reject(f"setBoolean rejected: value reference {vr} is not a Boolean "
                             "variable")

    def set_integer(self, vrs: Iterable[int], values: Iterable[int]) -> None:
        for vr in vrs:
            self._reject(f"setInteger rejected: value reference {vr}: this FMU has no Integer")

    def set_string(self, vrs: Iterable[int], values: Iterable[str]) -> None:
        for vr in vrs:
            self._reject(f"setString rejected: value reference {vr}: this FMU has no String")

    def get_real(self, vrs: Iterable[int]) -> list[float]:
        values = self._values
        try:
            if self._real_vrs.issuperset(vrs):
                return [values[vr] for vr in vrs]  # type: ignore[misc]
        except TypeError:
            pass
        self.log(f"getReal: value references {list(vrs)} include a non-Real variable",
                 Fmi2Status.error)
        return [values[vr] if vr in self._real_vrs else 0.0 for vr in vrs]  # type: ignore[misc]

    def get_boolean(self, vrs: Iterable[int]) -> list[bool]:
        values = self._values
        if not self._boolean_vrs.issuperset(vrs):
            self.log(f"getBoolean: value references {list(vrs)} include a non-Boolean variable",
                     Fmi2Status.error)
        return [bool(values[vr]) if vr in self._boolean_vrs else False for vr in vrs]

    def get_integer(self, vrs: Iterable[int]) -> list[int]:
        self.log(f"getInteger: value references {list(vrs)}: this FMU has no Integer",
                 Fmi2Status.error)
        return [0 for _ in vrs]

    def get_string(self, vrs: Iterable[int]) -> list[str]:
        self.log(f"getString: value references {list(vrs)}: this FMU has no String",
                 Fmi2Status.error)
        return ["" for _ in vrs]

    # -- life cycle --------------------------------------------------------------------------

    def setup_experiment(
        self, start_time: float, stop_time: float | None, tolerance: float | None
    ) -> None:
        if self._phase != _INSTANTIATED:
            self._reject(f"setupExperiment called in {_PHASE_NAME[self._phase]}")
            return
        if not math.isfinite(start_time):
            self._reject(f"setupExperiment: startTime = {start_time!r} is not finite")
            return
        self._set_time(start_time)

    def enter_initialization_mode(self) -> None:
        if self._phase != _INSTANTIATED:
            self._reject(f"enterInitializationMode called in {_PHASE_NAME[self._phase]}")
            return
        self._phase = _INITIALIZING

    def exit_initialization_mode(self) -> None:
        if self._phase != _INITIALIZING:
            self._reject(f"exitInitializationMode called in {_PHASE_NAME[self._phase]}")
            return
        self._law = self._read_law()
        self._phase = _STEPPING
        self._command()

    def terminate(self) -> None:
        self._phase = _TERMINATED

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._phase != _STEPPING:
            self.log(f"doStep rejected: the instance is in {_PHASE_NAME[self._phase]}, not in "
                     "step mode (call exitInitializationMode first)", Fmi2Status.error)
            return False
        if self._failure is not None:
            self.log(f"doStep refused: an earlier call failed: {self._failure}",
                     Fmi2Status.error)
            return False
        if not 0.0 < step_size < _INF:  # NaN fails both comparisons
            self.log(f"doStep rejected: communicationStepSize = {step_size!r}; valid: a finite "
                     "step size > 0", Fmi2Status.error)
            return False
        lag = current_time - self._time
        if lag > self._time_slack or lag < -self._time_slack:
            self.log(f"doStep rejected: currentCommunicationPoint = {current_time!r}, but the "
                     f"last step ended at {self._time!r}", Fmi2Status.error)
            return False
        self._command()
        self._set_time(current_time + step_size)
        return True

    def _set_time(self, t: float) -> None:
        self._time = t
        # Masters compute communication points in their own arithmetic: accept round-off.
        self._time_slack = 1e-9 * (t if t > 1.0 else (-t if t < -1.0 else 1.0))

    def _command(self) -> None:
        """The command from the inputs as they are now, published as the outputs."""
        values = self._values
        tau_L, tau_R, saturated = wheel_torques(
            self._law,
            [values[vr] for vr in _MEASURED_VR],  # type: ignore[misc]
            [values[vr] for vr in _REFERENCE_VR],  # type: ignore[misc]
        )
        values[_TAU_L], values[_TAU_R], values[_SATURATED] = tau_L, tau_R, saturated

"""The pythonfmu slave: an FMI 2.0 co-simulation adapter around ``twip_fmu.model.physics``.

Step contract
-------------
* ``doStep(t, h)`` integrates the plant from ``t`` to ``t + h`` with the torque inputs held at the
  values last set (zero-order hold). Inside the step an adaptive DOP853 solver takes
  its own steps, with the relative and absolute tolerance given to ``setupExperiment`` or, if none
  is given, ``DEFAULT_TOLERANCE``; its step size carries over from one communication step to the
  next.
* The start values of the states (``x``, ``psi``, ``phi``, ``x_dot``, ``psi_dot``, ``phi_dot``,
  ``X``, ``Y``; ``initial="exact"``) are the initial condition; they can be set until
  ``exitInitializationMode``. Parameters are ``fixed``: settable until then as well.
* The fall: when ``|phi|`` reaches pi/2 the body lies on the ground. The step locates that instant,
  sets ``phi`` to +-pi/2 and every speed to zero, and raises ``fallen``; from then on the states
  stay where they are (torques are ignored) until ``fmi2Reset``.

Sign conventions: ``phi > 0`` leans forward (+x); ``psi > 0`` turns left (counter-clockwise seen
from above); positive ``tau_L``/``tau_R`` drive forward; ``tau_R > tau_L`` turns left.

Errors
------
pythonfmu turns any Python exception into ``fmi2Fatal`` and discards the Python object, so this
slave never raises. A rejected value (a parameter out of its range, a non-finite number, a fixed
parameter or a state set after initialization, an unknown value reference) is not applied: the
previous value stays, an ``fmi2Error`` message naming the variable and its valid range is logged
(category ``logStatusError``), and the instance is marked failed, so every following ``doStep``
returns ``fmi2Discard`` with that message until ``fmi2Reset``. A non-positive or non-finite step
size, a step before initialization, or a communication point that is not where the last step
ended fails that ``doStep`` (``fmi2Discard``) with a logged reason and changes nothing. Log
messages reach the host only when it instantiates with logging on (pythonfmu's rule).

This module is bundled inside the FMU and imports only the standard library, pythonfmu and its
sibling modules (relative imports: the build gives the bundled package a private name).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from pythonfmu.enums import Fmi2Status

from ..model.integrator import Dop853
from ..model.physics import (
    STATE_NAMES,
    Coefficients,
    Parameters,
    State,
    derivatives,
    energy,
    wheel_angles,
)
from ..model.variables import VALUE_REFERENCE, VARIABLES
from .table_slave import INSTANTIATED, STEPPING, TableSlave

#: Relative and absolute tolerance of the internal solver when ``setupExperiment`` gives none.
#: Chosen so that the paper's tilt test stays within 1e-8 (1 + |reference|) of a DOP853 reference
#: at communication steps from 1e-4 s to 0.1 s (tests/test_fmu.py measures it).
DEFAULT_TOLERANCE = 1e-10

_STATE_VR = tuple(VALUE_REFERENCE[n] for n in STATE_NAMES)
_FIRST_STATE, _LAST_STATE = _STATE_VR[0], _STATE_VR[-1]
# The states are contiguous in the table, so publishing them is one slice assignment.
assert _STATE_VR == tuple(range(_FIRST_STATE, _LAST_STATE + 1))
_TAU_L, _TAU_R = VALUE_REFERENCE["tau_L"], VALUE_REFERENCE["tau_R"]
_THETA_L, _THETA_R = VALUE_REFERENCE["theta_L"], VALUE_REFERENCE["theta_R"]
_E, _FALLEN = VALUE_REFERENCE["E"], VALUE_REFERENCE["fallen"]
_PHI = STATE_NAMES.index("phi")
_HALF_PI = 0.5 * math.pi
#: Version of the FMU state layout, checked when a state (or serialized bytes) comes back.
_STATE_FORMAT = "twip-fmu-state-1"

def _fall_event(y: Sequence[float]) -> float:
    return abs(y[_PHI]) - _HALF_PI


def _bind(k: Coefficients, tau_L: float, tau_R: float) -> Callable[[State], State]:
    """The right-hand side with the parameters and the held torques bound."""
    return lambda y: derivatives(k, y, tau_L, tau_R)


def _parameters_of(values: Sequence[float | bool]) -> Parameters:
    """The physical parameters among the variables' values (indexed by value reference)."""
    return Parameters(**{v.name: float(values[i]) for i, v in enumerate(VARIABLES)
                         if v.causality == "parameter"})


class TWIP(TableSlave):
    author = "twip-fmu"
    description = (
        "Two-wheeled inverted pendulum robot (Muhammad et al., CIMSim 2011), derived with "
        "Kane's method; wheel torques in, states out"
    )
    TABLE = VARIABLES

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._tolerance = DEFAULT_TOLERANCE
        self._y: State = tuple(self._values[vr] for vr in _STATE_VR)  # type: ignore[assignment]
        self._params = Parameters()
        self._k = Coefficients.of(self._params)
        self._solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
        self._rhs_inputs = (math.nan, math.nan)  # never equal: the first step binds the inputs
        self._rhs = _bind(self._k, 0.0, 0.0)

    # -- values ------------------------------------------------------------------------------

    def set_real(self, vrs: Iterable[int], values: Iterable[float]) -> None:
        inputs_only = self._phase == STEPPING
        for vr, value in zip(vrs, values, strict=False):
            # The hot path of a co-simulation: a finite torque set while stepping.
            if inputs_only and (vr == _TAU_L or vr == _TAU_R) and math.isfinite(value):
                self._values[vr] = value
            elif vr in self._real_vrs:
                self._set(vr, value)
            else:
                self._reject(f"setReal rejected: value reference {vr} is not a Real variable")

    # -- life cycle --------------------------------------------------------------------------

    def setup_experiment(
        self, start_time: float, stop_time: float | None, tolerance: float | None
    ) -> None:
        phase = self._phase
        super().setup_experiment(start_time, stop_time, tolerance)
        if phase != INSTANTIATED or tolerance is None:
            return
        if math.isfinite(tolerance) and 0.0 < tolerance < 1.0:
            self._tolerance = tolerance
        else:
            self.log(
                f"setupExperiment: tolerance = {tolerance!r} ignored (valid: 0 < tolerance "
                f"< 1); using {DEFAULT_TOLERANCE:g}",
                Fmi2Status.warning,
            )

    def _initialize(self) -> None:
        values = self._values
        self._params = _parameters_of(values)
        self._k = Coefficients.of(self._params)
        self._rhs_inputs = (math.nan, math.nan)
        self._solver = Dop853(self._tolerance, self._tolerance)
        y: State = tuple(values[vr] for vr in _STATE_VR)  # type: ignore[assignment]
        if abs(y[_PHI]) >= _HALF_PI:
            y = self._rest_on_ground(y)
        self._solver.start(self._time, y)
        self._y = y
        self._publish()

    def _step(self, current_time: float, step_size: float) -> bool:
        values = self._values
        t_end = current_time + step_size
        if not values[_FALLEN]:
            tau_L, tau_R = values[_TAU_L], values[_TAU_R]
            if tau_L != self._rhs_inputs[0] or tau_R != self._rhs_inputs[1]:
                # A new right-hand side object tells the solver that the inputs changed.
                self._rhs_inputs = (tau_L, tau_R)
                self._rhs = _bind(self._k, tau_L, tau_R)
            solver = self._solver
            try:
                y: State = solver.advance(  # type: ignore[assignment]
                    self._rhs, current_time, t_end, _fall_event
                )
            except (ArithmeticError, ValueError) as error:
                self._reject(f"doStep failed at t = {current_time!r}: {error}")
                return False
            if solver.event_time is not None and solver.event_time <= t_end:
                y = self._rest_on_ground(y)
                self.log(f"the body reached the ground at t = {solver.event_time!r} s; "
                         "the states stay there", Fmi2Status.ok)
            self._y = y
            self._publish()
        return True

    # -- FMU state: fmi2Get/SetFMUstate and their serialization ----------------------------------

    def _get_fmu_state(self) -> dict[str, Any]:
        """A copy of everything a later step depends on, the solver's internals included.

        Plain JSON-able data, so that pythonfmu's serialization (JSON) round-trips it exactly:
        floats are written with repr. pythonfmu hands this object back to ``_set_fmu_state``.
        """
        return {
            "format": _STATE_FORMAT,
            "values": list(self._values),
            "phase": self._phase,
            "failure": self._failure,
            "tolerance": self._tolerance,
            "time": self._time,
            "y": list(self._y),
            "rhs_inputs": list(self._rhs_inputs),
            "solver": self._solver.snapshot(),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        problem = state.get("invalid") if isinstance(state, dict) else "not a state of this FMU"
        if problem is None and state.get("format") != _STATE_FORMAT:
            problem = f"format {state.get('format')!r}, expected {_STATE_FORMAT!r}"
        if problem is not None:
            self._reject(f"setFMUstate rejected: {problem}")
            return
        try:
            values = list(state["values"])
            if len(values) != len(VARIABLES):
                raise ValueError(f"{len(values)} values for {len(VARIABLES)} variables")
            params = _parameters_of(values)
            k = Coefficients.of(params)
            solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
            rhs_inputs = (float(state["rhs_inputs"][0]), float(state["rhs_inputs"][1]))
            rhs = _bind(k, *rhs_inputs)
            solver.restore(state["solver"], rhs)
            y = tuple(float(v) for v in state["y"])
            phase, failure = int(state["phase"]), state["failure"]
            tolerance, time = float(state["tolerance"]), float(state["time"])
        except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError) as error:
            self._reject(f"setFMUstate rejected: a malformed state ({error!r})")
            return
        # Only now that every piece parsed: apply all of it, so a bad state changes nothing.
        self._values, self._params, self._k = values, params, k
        self._solver, self._rhs_inputs, self._rhs = solver, rhs_inputs, rhs
        self._y = y  # type: ignore[assignment]
        self._phase, self._failure, self._tolerance = phase, failure, tolerance
        self._set_time(time)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        # Must not raise (pythonfmu would turn it into fmi2Fatal): bad bytes become a state that
        # _set_fmu_state rejects with the reason.
        try:
            state = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as error:
            return {"invalid": f"the serialized state does not decode ({error})"}
        return state if isinstance(state, dict) else {"invalid": "not a state of this FMU"}

    def _rest_on_ground(self, y: State) -> State:
        self._values[_FALLEN] = True
        x, psi, phi, _, _, _, px, py = y
        return (x, psi, math.copysign(_HALF_PI, phi), 0.0, 0.0, 0.0, px, py)

    def _publish(self) -> None:
        """Copy the state into the variables and compute the derived outputs."""
        y, values, p = self._y, self._values, self._params
        values[_FIRST_STATE : _LAST_STATE + 1] = y
        values[_THETA_L], values[_THETA_R] = wheel_angles(p, y[0], y[1])
        values[_E] = energy(self._k, y)


class TWIPFloor(TWIP):
    """The same interface and bookkeeping with no physics: the benchmarks' do-nothing floor."""

    def _step(self, current_time: float, step_size: float) -> bool:
        return True

"""The pythonfmu slave: an FMI 2.0 co-simulation adapter around ``twip_fmu.physics``.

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

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from .integrator import Dop853
from .physics import (
    STATE_NAMES,
    Coefficients,
    Parameters,
    State,
    derivatives,
    energy,
    wheel_angles,
)
from .variables import VALUE_REFERENCE, VARIABLES, Variable, load_start_values

#: Relative and absolute tolerance of the internal solver when ``setupExperiment`` gives none.
#: Chosen so that the paper's tilt test stays within 1e-8 (1 + |reference|) of a DOP853 reference
#: at communication steps from 1e-4 s to 0.1 s (tests/test_fmu.py measures it).
DEFAULT_TOLERANCE = 1e-10

#: The longest communication step accepted [s]. The solver's own step is at most 0.25 s, so this
#: bounds the work of one doStep (about 40,000 solver steps, a few seconds): an absurd step size
#: gets an error instead of hanging the host.
MAX_STEP_SIZE = 1e4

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

_CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
}
_VARIABILITY = {
    "fixed": Fmi2Variability.fixed,
    "continuous": Fmi2Variability.continuous,
    "discrete": Fmi2Variability.discrete,
}
_INITIAL = {"exact": Fmi2Initial.exact, "calculated": Fmi2Initial.calculated, None: None}

# FMI 2.0 co-simulation states of an instance (spec section 4.2.4).
_INSTANTIATED, _INITIALIZING, _STEPPING, _TERMINATED = range(4)
_PHASE_NAME = ("instantiated", "initialization mode", "step mode", "terminated")


def _fall_event(y: Sequence[float]) -> float:
    return abs(y[_PHI]) - _HALF_PI


def _bind(k: Coefficients, tau_L: float, tau_R: float) -> Callable[[State], State]:
    """The right-hand side with the parameters and the held torques bound."""
    return lambda y: derivatives(k, y, tau_L, tau_R)


def _parameters_of(values: Sequence[float | bool]) -> Parameters:
    """The physical parameters among the variables' values (indexed by value reference)."""
    return Parameters(**{v.name: float(values[i]) for i, v in enumerate(VARIABLES)
                         if v.causality == "parameter"})


class TWIP(Fmi2Slave):
    author = "twip-fmu"
    description = (
        "Two-wheeled inverted pendulum robot (Muhammad et al., CIMSim 2011), derived with "
        "Kane's method; wheel torques in, states out"
    )

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._values = load_start_values(self.resources)
        self._phase = _INSTANTIATED
        self._failure: str | None = None
        self._tolerance = DEFAULT_TOLERANCE
        self._set_time(0.0)
        self._y: State = tuple(self._values[vr] for vr in _STATE_VR)  # type: ignore[assignment]
        self._params = Parameters()
        self._k = Coefficients.of(self._params)
        self._solver = Dop853(DEFAULT_TOLERANCE, DEFAULT_TOLERANCE)
        self._rhs_inputs = (math.nan, math.nan)  # never equal: the first step binds the inputs
        self._rhs = _bind(self._k, 0.0, 0.0)
        self._real_vrs = frozenset(i for i, v in enumerate(VARIABLES) if v.type == "Real")
        self._boolean_vrs = frozenset(i for i, v in enumerate(VARIABLES) if v.type == "Boolean")
        for vr, var in enumerate(VARIABLES):
            kind = Real if var.type == "Real" else Boolean
            self.register_variable(
                kind(
                    var.name,
                    causality=_CAUSALITY[var.causality],
                    variability=_VARIABILITY[var.variability],
                    initial=_INITIAL[var.initial],
                    description=var.description,
                    getter=lambda vr=vr: self._values[vr],
                    setter=lambda value, vr=vr: self._set(vr, value),
                )
            )

    # -- values ------------------------------------------------------------------------------

    def _reject(self, message: str) -> None:
        # The first failure is the cause; later refusals follow from it.
        if self._failure is None:
            self._failure = message
        self.log(message, Fmi2Status.error)

    def log(self, msg: str, status: Fmi2Status = Fmi2Status.ok, category: str | None = None,
            debug: object = None) -> None:
        # FMI 2.0 defines the logger's message as a printf format string, and native hosts
        # (libcosim, Ecos) format it: a "%" from a value or a state would read stray arguments.
        super().log(msg.replace("%", "%%"), status, category)

    def _settable(self, var: Variable) -> str | None:
        """Why ``var`` cannot be set in the current phase, or ``None`` if it can."""
        if var.causality == "input":
            return None if self._phase != _TERMINATED else f"{var.name}: the instance is terminated"
        if var.causality == "parameter" or var.initial == "exact":
            if self._phase in (_INSTANTIATED, _INITIALIZING):
                return None
            return (
                f"{var.name} can only be set before exitInitializationMode "
                f"(it is {'a fixed parameter' if var.causality == 'parameter' else 'a state'}); "
                f"the instance is in {_PHASE_NAME[self._phase]}"
            )
        return f"{var.name} is a calculated output and cannot be set"

    def _set(self, vr: int, value: float | bool) -> None:
        var = VARIABLES[vr]
        why = self._settable(var)
        if why is None:
            problem = var.check(value)  # type: ignore[arg-type]
            if problem is None:
                self._values[vr] = value
                return
            why = problem
        self._reject(f"setReal rejected: {why}")

    def set_real(self, vrs: Iterable[int], values: Iterable[float]) -> None:
        inputs_only = self._phase == _STEPPING
        for vr, value in zip(vrs, values, strict=False):
            # The hot path of a co-simulation: a finite torque set while stepping.
            if inputs_only and (vr == _TAU_L or vr == _TAU_R) and math.isfinite(value):
                self._values[vr] = value
            elif vr in self._real_vrs:
                self._set(vr, value)
            else:
                self._reject(f"setReal rejected: value reference {vr} is not a Real variable")

    def set_boolean(self, vrs: Iterable[int], values: Iterable[bool]) -> None:
        for vr in vrs:
            name = VARIABLES[vr].name if vr in self._boolean_vrs else f"value reference {vr}"
            self._reject(f"setBoolean rejected: {name} is not settable (only outputs are Boolean)")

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
            self.log(f"getBoolean: value references {list(vrs)} include no Boolean variable",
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
        if tolerance is not None:
            if math.isfinite(tolerance) and 0.0 < tolerance < 1.0:
                self._tolerance = tolerance
            else:
                self.log(
                    f"setupExperiment: tolerance = {tolerance!r} ignored (valid: 0 < tolerance "
                    f"< 1); using {DEFAULT_TOLERANCE:g}",
                    Fmi2Status.warning,
                )

    def enter_initialization_mode(self) -> None:
        if self._phase != _INSTANTIATED:
            self._reject(f"enterInitializationMode called in {_PHASE_NAME[self._phase]}")
            return
        self._phase = _INITIALIZING

    def exit_initialization_mode(self) -> None:
        if self._phase != _INITIALIZING:
            self._reject(f"exitInitializationMode called in {_PHASE_NAME[self._phase]}")
            return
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
        self._phase = _STEPPING
        self._publish()

    def terminate(self) -> None:
        self._phase = _TERMINATED

    def do_step(self, current_time: float, step_size: float) -> bool:
        # The checks are written out (no property, no abs/max/isfinite calls): this is the hot
        # path of every co-simulation, and each call costs about as much as a comparison.
        if self._phase != _STEPPING or self._failure is not None:
            return self._refuse_step()
        if not 0.0 < step_size <= MAX_STEP_SIZE:  # NaN fails both comparisons
            self.log(f"doStep rejected: communicationStepSize = {step_size!r}; valid: "
                     f"0 < step size <= {MAX_STEP_SIZE:g} s", Fmi2Status.error)
            return False
        lag = current_time - self._time
        if not -self._time_slack <= lag <= self._time_slack:  # NaN fails too
            self.log(f"doStep rejected: currentCommunicationPoint = {current_time!r}, but the "
                     f"last step ended at {self._time!r}", Fmi2Status.error)
            return False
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
        self._set_time(t_end)
        return True

    def _set_time(self, t: float) -> None:
        self._time = t
        # Masters compute communication points in their own arithmetic: accept round-off.
        self._time_slack = 1e-9 * (t if t > 1.0 else (-t if t < -1.0 else 1.0))

    def _refuse_step(self) -> bool:
        if self._phase == _TERMINATED:
            self.log("doStep rejected: the instance is terminated (fmi2Reset starts it anew)",
                     Fmi2Status.error)
        elif self._phase != _STEPPING:
            self.log(f"doStep rejected: the instance is in {_PHASE_NAME[self._phase]}, "
                     "not in step mode (call exitInitializationMode first)", Fmi2Status.error)
        else:
            self.log(f"doStep refused: an earlier call failed: {self._failure}", Fmi2Status.error)
        return False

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

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._set_time(current_time + step_size)
        return True

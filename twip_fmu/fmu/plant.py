"""The pythonfmu slave: an FMI 2.0 co-simulation adapter around ``twip_fmu.model.physics``.

Step contract
-------------
* ``doStep(t, h)`` integrates the plant from ``t`` to ``t + h`` with the torque inputs held at the
  values last set (zero-order hold). Inside the step an adaptive DOP853 solver takes
  its own steps, with the relative and absolute tolerance given to ``setupExperiment`` or, if none
  is given, ``DEFAULT_TOLERANCE``; its step size carries over from one communication step to the
  next.
* Outputs are published lazily: a step keeps the state it reached (or, when the solver answers
  it from the dense output of a step already taken, the interpolant and the point), ``getReal``
  of states reads or evaluates only the states asked for, and any other read (a derived output,
  ``getFMUstate``) publishes them all first. Before a step publishes lazily, bounds show that
  every output it can give is finite (on the interpolant's coefficients, or on the state
  against ``_lazy_bound`` of the parameters); otherwise the step publishes at once, with the
  same checks as any other.
* The start values of the states (``x``, ``psi``, ``phi``, ``x_dot``, ``psi_dot``, ``phi_dot``,
  ``X``, ``Y``; ``initial="exact"``) are the initial condition; they can be set until
  ``exitInitializationMode``. Parameters are ``fixed``: settable until then as well. For hosts
  that set only parameters, each state has an initial-state parameter (``phi_0``, ...; start 0):
  at ``exitInitializationMode`` the state starts at its start value plus that parameter.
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

Values the table accepts but the model cannot use (finite, yet so large or small that the
equations overflow, e.g. ``m_B = 1e200`` or ``phi_dot = 1e308``) are found at
``exitInitializationMode`` (the coefficients, derivatives and outputs must be finite) or by the
solver during a step (``integrator.IntegrationError``: an overflow, a step-size underflow or the
budget of ``MAX_STEP_ATTEMPTS`` attempts); either fails the instance like a rejected value, with
a message naming the time and the variables whose magnitude is extreme (beyond ``EXTREME`` times
their Table 1 value, or 1 for states and torques). A failed step publishes nothing: no output
ever becomes NaN or inf. A tolerance below ``MIN_TOLERANCE`` is raised to it with a warning.

pythonfmu 0.7.0 answers ``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` in its binary, without
asking the slave: ``t + h`` after a successful ``doStep(t, h)`` and ``t`` after a discarded one
(right whenever ``t`` was where the last step ended: every solver failure or refused step; after
a discarded step at a wrong ``t`` it is that wrong ``t``, and ``setFMUstate`` leaves it as it
was). The Python API offers no hook for it.

This module is bundled inside the FMU and imports only the standard library, pythonfmu and its
sibling modules (relative imports: the build gives the bundled package a private name).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, cast

from ..model import _dop853
from ..model.integrator import DEFAULT_TOLERANCE, Dop853, IntegrationError, Rhs
from ..model.physics import (
    IGNORED_BY_RHS,
    STATE_NAMES,
    TABLE1,
    Coefficients,
    Parameters,
    State,
    derivatives,
    energy,
    torque_holder,
    wheel_angles,
)
from ..model.variables import (
    BY_NAME,
    INITIAL_STATE_PARAMETERS,
    PARAMETERS,
    VALUE_REFERENCE,
    VARIABLES,
)
from . import state_checks
from .plant_slave import EXTREME, PlantSlave, extreme_causes
from .table_slave import STEPPING, StateHeader, TableSlave

_STATE_VR = tuple(VALUE_REFERENCE[n] for n in STATE_NAMES)
#: The initial-state parameter of each state, in the order of _STATE_VR.
_INITIAL_VR = tuple(VALUE_REFERENCE[v.name] for v in INITIAL_STATE_PARAMETERS)
_PARAMETER_VR = tuple((v.name, VALUE_REFERENCE[v.name]) for v in PARAMETERS)
_FIRST_STATE, _LAST_STATE = _STATE_VR[0], _STATE_VR[-1]
# The states are contiguous in the table, so publishing them is one slice assignment.
assert _STATE_VR == tuple(range(_FIRST_STATE, _LAST_STATE + 1))
_TAU_L, _TAU_R = VALUE_REFERENCE["tau_L"], VALUE_REFERENCE["tau_R"]
_INPUTS = frozenset((_TAU_L, _TAU_R))
_THETA_L, _THETA_R = VALUE_REFERENCE["theta_L"], VALUE_REFERENCE["theta_R"]
_E, _FALLEN = VALUE_REFERENCE["E"], VALUE_REFERENCE["fallen"]
_PHI = STATE_NAMES.index("phi")
_HALF_PI = 0.5 * math.pi
#: Version of the FMU state layout, checked when a state (or serialized bytes) comes back.
_STATE_FORMAT = "twip-fmu-state-1"
_IGNORED = tuple(STATE_NAMES.index(name) for name in IGNORED_BY_RHS)


def _new_solver(tolerance: float) -> Dop853:
    """The plant's solver: ``tolerance`` relative and absolute, told which states the
    right-hand side does not read."""
    return Dop853(tolerance, tolerance, ignored=_IGNORED)


_SOLVER_H_MAX = _new_solver(DEFAULT_TOLERANCE).h_max


_evaluate_some = _dop853.evaluate_some  # a global, not a module attribute: the read's hot path


def _fall_event(y: Sequence[float]) -> float:
    return abs(y[_PHI]) - _HALF_PI


def _state_of(y: Sequence[float]) -> State:
    """``y`` as the 8 states: a ``ValueError`` if it has another length. The solver returns as
    many states as it was started with, and the table types the state slots Real."""
    x, psi, phi, x_dot, psi_dot, phi_dot, p_x, p_y = y
    return (x, psi, phi, x_dot, psi_dot, phi_dot, p_x, p_y)


def _holder(
    k: Coefficients, inputs: tuple[float, float]
) -> tuple[Rhs, Callable[[float, float], None]]:
    """``physics.torque_holder(k)`` holding ``inputs``, typed as the solver's ``Rhs`` (the
    solver only passes back the 8-state tuples it was started from)."""
    rhs, hold = torque_holder(k)
    hold(*inputs)
    return cast(Rhs, rhs), hold


#: A step's pending publication: the dense output's rows and the point, or no rows and the state.
_Pending = tuple[tuple[tuple[float, ...], ...], float] | tuple[None, State]


#: The bound on ``X`` and on ``Y`` of a state published lazily (``_lazy_bound`` bounds the rest):
#: each, not their sum, since ``_derived`` adds the wheel angles and the energy to ``X`` first.
_XY_BOUND = 1e307


def _lazy_bound(p: Parameters, k: Coefficients) -> float:
    """A magnitude ``B`` such that a finite state whose ``x``, ``psi`` and speeds lie within
    ``(-B, B)``, and whose ``X`` and ``Y`` lie within ``_XY_BOUND``, passes ``_derived``: every
    product on the way is below 1e292 (a margin of 1e8 for rounding, as ``_vet``), as
    ``B (1 + L) <= 1e292 min(1, R)`` bounds ``x +- L psi`` and the wheel angles, and ``B^2 S
    <= 1e292`` the energy, with ``S`` the sum of the inertia groups' magnitudes. 0 (every step
    publishes at once, fully checked) if the parameters leave no such room."""
    s = k.m_t + 2.0 * abs(k.m_d) + k.J_3 + k.J_0 + abs(k.K)
    if not (math.isfinite(s) and abs(k.m_gd) < 1e291):
        return 0.0
    b = min(1e292 * min(1.0, p.R) / (1.0 + p.L), math.sqrt(1e292 / s) if s > 0.0 else 1e292)
    return b if math.isfinite(b) and b > 0.0 else 0.0


def _derived(p: Parameters, k: Coefficients, y: State) -> tuple[float, float, float] | None:
    """The derived outputs ``(theta_L, theta_R, E)`` of the state ``y``, or ``None`` if an
    output would not be finite (their sum with ``X`` and ``Y``: theta_L + theta_R holds x and
    psi, E the tilt and speeds)."""
    try:
        theta_L, theta_R = wheel_angles(p, y[0], y[1])
        e = energy(k, y)
    except (ArithmeticError, ValueError):  # sin(inf): math domain error
        return None
    if not math.isfinite(theta_L + theta_R + e + y[6] + y[7]):
        return None
    return theta_L, theta_R, e


def _parameters_of(values: Sequence[float | bool]) -> Parameters:
    """The physical parameters among the variables' values (indexed by value reference)."""
    return Parameters(**{name: float(values[vr]) for name, vr in _PARAMETER_VR})


def _extreme(values: Sequence[float | bool], y: Sequence[float]) -> str:
    """The parameters, torques and states with an extreme magnitude, largest first, as text:
    a physical parameter against its Table 1 value (not the initial-state parameters)."""
    return extreme_causes(
        (
            (
                var.name,
                var.unit,
                float(y[_STATE_VR.index(vr)] if vr in _STATE_VR else values[vr]),
                getattr(TABLE1, var.name, None),
            )
            for vr, var in enumerate(VARIABLES)
            if var.type == "Real" and var.initial != "calculated"
        ),
        f"no parameter, torque or state is beyond {EXTREME:g} times its scale (Table 1 for "
        "parameters, 1 in SI units otherwise)",
    )


def _model_problem(k: Coefficients, y: State, tau_L: float, tau_R: float) -> str | None:
    """Why the equations cannot be evaluated at ``y`` (an overflow), or ``None``."""
    if not math.isfinite(sum(k)):
        return "the parameter groups (m_B d^2, 1/R, ...) overflow"
    try:
        if not math.isfinite(sum(derivatives(k, y, tau_L, tau_R))):
            return "the derivatives of the states overflow"
        if not math.isfinite(energy(k, y)):
            return "the energy E overflows"
    except (ArithmeticError, ValueError) as error:
        return f"the equations overflow ({error})"
    return None


class TWIP(PlantSlave):
    description = (
        "Two-wheeled inverted pendulum robot (Muhammad et al., CIMSim 2011), derived with "
        "Kane's method; wheel torques in, states out"
    )
    TABLE = VARIABLES

    __slots__ = (
        "_bound",
        "_hold",
        "_inputs_changed",
        "_k",
        "_params",
        "_pending",
        "_rhs",
        "_rhs_inputs",
        "_solver",
        "_vetted",
        "_y",
    )

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self._y = _state_of([float(self._values[vr]) for vr in _STATE_VR])
        self._params = Parameters()
        self._k = Coefficients.of(self._params)
        self._solver = _new_solver(DEFAULT_TOLERANCE)
        self._rhs_inputs = (math.nan, math.nan)  # never equal: the first step holds the inputs
        self._rhs, self._hold = _holder(self._k, (0.0, 0.0))
        # Whether a torque may differ from ``_rhs_inputs``: set by every setReal (and when the
        # instance starts or takes an FMU state), so that a step with no setReal before it
        # (the tilt test) does not compare the torques.
        self._inputs_changed = True
        # A step publishes lazily: ``(rows, x)`` (answered from the solver's dense output) or
        # ``(None, y)`` (the state it reached) until a read needs the values. ``_vetted`` is the
        # last rows shown to give finite outputs; ``_bound`` the speeds and positions below
        # which every output is finite.
        self._pending: _Pending | None = None
        self._vetted: object = None
        self._bound = _lazy_bound(self._params, self._k)

    # -- lazy publication --------------------------------------------------------------------

    def _materialize(self) -> None:
        """Publish the pending state (every output) if a step left one."""
        pending = self._pending
        if pending is not None:
            self._pending = None
            rows, x = pending
            y = cast(State, x) if rows is None else _dop853.evaluate(rows, x)
            if not self._publish(y):  # excluded by _vet and _bound: defensive
                self._reject(f"the outputs overflow at t = {self._time!r}")

    def _vet(self, rows: tuple[tuple[float, ...], ...]) -> bool:
        """Whether every state the interpolant ``rows`` gives on its step, and the outputs
        derived from it, are finite: bounds from the coefficients (|x|, |1 - x| <= 1), with a
        margin of 1e8 for the rounding of the real computation. Remembers rows that pass."""
        b = [sum([abs(c) for c in row]) for row in rows]
        p, k = self._params, self._k
        theta = (b[0] + p.L * b[1]) / p.R
        e = 0.5 * (
            k.m_t * b[3] * b[3]
            + 2.0 * abs(k.m_d) * b[3] * b[5]
            + k.J_3 * b[5] * b[5]
            + (k.J_0 + abs(k.K)) * b[4] * b[4]
        ) + abs(k.m_gd)
        if theta + e + sum(b) < 1e300:
            self._vetted = rows
            return True
        return False

    def get_real(self, vrs: Iterable[int]) -> list[float]:
        pending = self._pending
        if pending is not None:
            # Only states asked for: evaluate or read just those. A value reference that is
            # not a state raises IndexError on the way (a test in the loop, where
            # ``frozenset.issuperset`` before it cost 1k instructions: it builds a set).
            rows, x = pending
            try:
                if rows is not None:
                    return _evaluate_some(rows, x, vrs, _FIRST_STATE)
                out = []
                for vr in vrs:  # no rows: x is the state (mypy does not pair the two)
                    i = vr - _FIRST_STATE
                    if i < 0:
                        raise IndexError(vr)  # past the last state, x[i] raises
                    out.append(x[i])  # type: ignore[index]
                return out
            except (IndexError, TypeError):
                pass  # not all states, or not a list of ints: the table's get_real says why
            self._materialize()
        return TableSlave.get_real(self, vrs)  # not super(): its object costs 10 % of the call

    def _get_fmu_state(self) -> dict[str, Any]:
        self._materialize()
        return super()._get_fmu_state()

    # -- values ------------------------------------------------------------------------------

    def set_real(self, vrs: Iterable[int], values: Iterable[float]) -> None:
        self._inputs_changed = True
        inputs_only = self._phase == STEPPING
        stored = self._values
        for vr, value in zip(vrs, values):  # no strict=: a keyword costs zip 1.5k instructions
            # The hot path of a co-simulation: a finite torque set while stepping (v - v is 0.0
            # for a finite float, NaN for inf and NaN: no call to math.isfinite).
            if inputs_only and vr in _INPUTS and value - value == 0.0:
                stored[vr] = value
            elif vr in self._real_vrs:
                self._set(vr, value)
            else:
                self._reject(f"setReal rejected: value reference {vr} is not a Real variable")

    # -- life cycle --------------------------------------------------------------------------

    def _initialize(self) -> None:
        values = self._values
        self._params = _parameters_of(values)
        self._k = Coefficients.of(self._params)
        self._rhs, self._hold = _holder(self._k, (0.0, 0.0))
        self._bound = _lazy_bound(self._params, self._k)
        self._rhs_inputs = (math.nan, math.nan)
        self._inputs_changed = True
        self._pending = self._vetted = None
        self._solver = _new_solver(self._tolerance)
        # The one rule of the initial-state parameters: start value + offset (0 by default).
        y = _state_of(
            [values[vr] + values[offset] for vr, offset in zip(_STATE_VR, _INITIAL_VR, strict=True)]
        )
        if abs(y[_PHI]) >= _HALF_PI:
            y = self._rest_on_ground(y)
        self._solver.start(self._time, y)
        problem = _model_problem(self._k, y, values[_TAU_L], values[_TAU_R])
        if problem is not None or not self._publish(y):
            self._reject(
                f"exitInitializationMode: {problem or 'the outputs overflow'} at "
                f"t = {self._time!r}, {_extreme(values, y)}"
            )

    def _step(self, current_time: float, step_size: float) -> bool:
        values = self._values
        if values[_FALLEN]:
            return True
        solver = self._solver
        t_end = current_time + step_size
        rhs = self._rhs
        held = True
        if self._inputs_changed:
            self._inputs_changed = False
            inputs = (values[_TAU_L], values[_TAU_R])
            if inputs != self._rhs_inputs:  # NaN before the first step: never equal
                self._rhs_inputs = inputs
                self._hold(*inputs)  # the right-hand side changes in place: land below
                held = False
        # ``PlantSlave._advance`` written out, with ``Dop853.advance``'s first tests made here
        # (the hot paths of the tilt test and of a plant under a controller: each call they
        # save is about 1 % of a step, callgrind).
        if held and rhs is solver._key:
            segment = solver._segment
            if t_end < solver.t and segment is not None:
                # The step already taken covers t_end: publish when read.
                t0, h, rows = segment
                if rows is self._vetted or self._vet(rows):
                    self._pending = (rows, (t_end - t0) / h)
                    return True
            go = solver.advance
        else:
            go = solver.land  # new inputs
        try:
            # The solver returns the 8-state tuples it was started from (unchecked here: a
            # ``_state_of`` call costs more than the typing is worth on this path).
            y: State = go(rhs, current_time, t_end, _fall_event)  # type: ignore[assignment]
        except IntegrationError as error:
            self._step_failed((current_time, step_size), error)
            self._materialize()  # a failing step leaves the last step's outputs
            return False
        event_time = solver.event_time
        if event_time is not None and event_time <= t_end:
            y = self._on_ground(event_time, _state_of(y), self._rest_on_ground)
        else:
            b = self._bound
            x, psi, _, x_dot, psi_dot, phi_dot, p_x, p_y = y
            if (
                -b < x < b
                and -b < psi < b
                and -b < x_dot < b
                and -b < psi_dot < b
                and -b < phi_dot < b
                and -_XY_BOUND < p_x < _XY_BOUND
                and -_XY_BOUND < p_y < _XY_BOUND
            ):
                self._pending = (None, y)
                return True
        self._materialize()  # a failing step must leave the last step's outputs
        if not self._publish(y):
            self._reject(
                f"doStep({current_time!r}, {step_size!r}) failed: the outputs "
                f"overflow at t = {t_end!r}, {_extreme(values, y)}"
            )
            return False
        return True

    # -- FMU state: fmi2Get/SetFMUstate and their serialization ----------------------------------

    STATE_FORMAT = _STATE_FORMAT
    STATE_FIELDS = ("tolerance", "y", "rhs_inputs", "solver")

    def _state_extra(self) -> dict[str, Any]:
        """The solver's internals too, so that a restored run repeats bit for bit."""
        return {
            "tolerance": self._tolerance,
            "y": list(self._y),
            "rhs_inputs": list(self._rhs_inputs),
            "solver": self._solver.snapshot(),
        }

    def _parse_state_extra(self, state: dict[str, Any], header: StateHeader) -> Callable[[], None]:
        values = header.values
        tolerance = state_checks.tolerance_field(state["tolerance"])
        y = _state_of(state_checks.finite_list(state["y"], "y", len(STATE_NAMES)))
        state_checks.check_in_range(BY_NAME["phi"], y[_PHI], "y")
        tau_L, tau_R = state_checks.held_inputs(state["rhs_inputs"], "rhs_inputs", 2, "torques")
        rhs_inputs = (tau_L, tau_R)
        params = _parameters_of(values)
        k = Coefficients.of(params)
        if not math.isfinite(sum(k)):
            raise ValueError(f"values: the parameter groups overflow, {_extreme(values, y)}")
        rhs, hold = _holder(k, rhs_inputs)
        solver = _new_solver(DEFAULT_TOLERANCE)
        solver.restore(state["solver"], rhs)
        if len(solver.y) != len(STATE_NAMES) or solver.h_max != _SOLVER_H_MAX:
            raise ValueError(
                f"solver: {len(solver.y)} states and h_max = {solver.h_max!r}; "
                f"valid: {len(STATE_NAMES)} states and h_max = {_SOLVER_H_MAX!r}"
            )
        if header.running:
            self._check_running_state(values, y, k, params, tolerance, header.time, solver)

        def apply() -> None:
            self._tolerance, self._params, self._k, self._solver = tolerance, params, k, solver
            self._hold, self._rhs_inputs, self._rhs, self._y = hold, rhs_inputs, rhs, y
            self._bound = _lazy_bound(params, k)
            self._pending = self._vetted = None
            self._inputs_changed = True

        return apply

    @staticmethod
    def _check_running_state(
        values: list[float | bool],
        y: State,
        k: Coefficients,
        params: Parameters,
        tolerance: float,
        time: float,
        solver: Dop853,
    ) -> None:
        """A healthy instance in step mode: its outputs are its states' and its solver is at
        the state's time with the state's tolerance."""
        state_checks.check_published(values[_FIRST_STATE : _LAST_STATE + 1], y)
        derived = _derived(params, k, y)
        if derived is None or (values[_THETA_L], values[_THETA_R], values[_E]) != derived:
            raise ValueError("values: theta_L, theta_R or E is not what the states give")
        state_checks.check_solver_tolerance(solver, tolerance)
        slack = 1e-9 * max(1.0, abs(time))
        if solver.event_time is not None:
            if solver.event_time != solver.t or solver.t > time + slack:
                raise ValueError(
                    f"solver: event_time = {solver.event_time!r} with t = "
                    f"{solver.t!r}; valid: the fall, at t <= time = {time!r}"
                )
            return
        segment = solver._segment
        behind = solver.t < time - slack
        ahead = solver.t > time + slack and (segment is None or segment.t0 > time + slack)
        if behind or ahead:
            raise ValueError(
                f"solver: t = {solver.t!r} with segment "
                f"{None if segment is None else segment[:2]!r}; valid: the solver "
                f"at time = {time!r} or a step past it that covers it"
            )

    def _extreme(self, y: Sequence[float]) -> str:
        return _extreme(self._values, y)

    def _rest_on_ground(self, y: State) -> State:
        self._values[_FALLEN] = True
        x, psi, phi, _, _, _, px, py = y
        return (x, psi, math.copysign(_HALF_PI, phi), 0.0, 0.0, 0.0, px, py)

    def _publish(self, y: State) -> bool:
        """Make ``y`` the state, copied into the variables with the derived outputs; ``False``
        (and nothing changed) if an output would not be finite."""
        derived = _derived(self._params, self._k, y)
        if derived is None:
            return False
        values = self._values
        values[_FIRST_STATE : _LAST_STATE + 1] = y
        values[_THETA_L], values[_THETA_R], values[_E] = derived
        self._y = y
        return True


class TWIPFloor(TWIP):
    """The same interface and bookkeeping with no physics: the benchmarks' do-nothing floor."""

    def _step(self, current_time: float, step_size: float) -> bool:
        return True

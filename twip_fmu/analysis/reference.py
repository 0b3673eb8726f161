"""Reference solutions: ``physics.derivatives`` (the torque plant) and ``robot.held_derivatives``
(the motor-driven robot) integrated by scipy's DOP853 at tight tolerance.

Independent of the FMUs' own solver (``model.integrator``), so their integration can be checked
against it. The robot's inputs are piecewise constant (the FMU holds them over each step):
:func:`simulate_robot` integrates each piece separately, restarting at every change, so that no
step straddles a jump.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from twip_fmu.model import robot
from twip_fmu.model.physics import STATE_NAMES, TABLE1, Coefficients, Parameters, State, derivatives

Torques = Callable[[float], tuple[float, float]]
#: ``(psi, phi, (x_dot, psi_dot, phi_dot), (tau_L, tau_R)) -> (x_ddot, psi_ddot, phi_ddot)``: a
#: model of the accelerations, so that other models (the Lagrange derivation, the paper's printed
#: equations) are integrated the same way as ``physics``.
Accelerations = Callable[
    [float, float, tuple[float, float, float], tuple[float, float]], tuple[float, float, float]
]


@dataclass(frozen=True)
class Reference:
    """A dense reference trajectory, ending at ``t_end`` or at the fall, whichever is first."""

    solution: Callable[[float | np.ndarray], np.ndarray]  # scipy OdeSolution
    t_end: float
    t_fall: float | None
    #: The names of the solution's rows.
    names: tuple[str, ...] = STATE_NAMES

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        if np.max(t) > self.t_end * (1 + 1e-12):
            # Dense output would extrapolate silently past the fall.
            raise ValueError(f"t = {np.max(t)!r} is past the end of the reference, {self.t_end!r}")
        return self.solution(t)

    def held(self, t: float | np.ndarray) -> np.ndarray:
        """The state at ``t``, held at its last value after ``t_end`` (the fall)."""
        return np.asarray(self.solution(np.minimum(t, self.t_end)))

    def state(self, t: float) -> dict[str, float]:
        return dict(zip(self.names, (float(v) for v in self(t)), strict=True))


def _fall(_t: float, y: np.ndarray) -> float:
    """The fall, |phi| = pi/2, as an event of ``solve_ivp`` (phi is the third state of both the
    plant's and the robot's state vectors)."""
    return abs(y[2]) - math.pi / 2


# solve_ivp reads these attributes of an event function: the fall ends the integration.
_fall.terminal = True  # type: ignore[attr-defined]
_fall.direction = 1  # type: ignore[attr-defined]


def _solve(
    rhs: Callable[[float, np.ndarray], Sequence[float]],
    span: tuple[float, float],
    y0: Sequence[float],
    rtol: float,
    atol: float,
) -> Any:
    """``rhs`` integrated by DOP853 over ``span`` with dense output, stopping at the fall; the
    scipy result (``OdeResult``), or ``RuntimeError`` naming where the integration failed."""
    sol = solve_ivp(
        rhs, span, y0, method="DOP853", rtol=rtol, atol=atol, events=_fall, dense_output=True
    )
    if sol.status < 0:
        raise RuntimeError(f"reference integration failed at t = {span[0]!r}: {sol.message}")
    return sol


def _fall_time(sol: Any) -> float | None:
    """When the integration ``sol`` stopped at the fall, or ``None`` if it did not fall."""
    return float(sol.t_events[0][0]) if len(sol.t_events[0]) else None


def initial_state(**values: float) -> State:
    """A state tuple from keyword values, zero for the rest (``initial_state(phi=1e-4)``)."""
    unknown = set(values) - set(STATE_NAMES)
    if unknown:
        raise KeyError(f"unknown state(s) {sorted(unknown)}; valid: {STATE_NAMES}")
    return tuple(float(values.get(n, 0.0)) for n in STATE_NAMES)  # type: ignore[return-value]  # 8 names


def integrate(
    accelerations: Accelerations,
    y0: State | tuple[float, ...],
    t_end: float,
    torques: tuple[float, float] | Torques = (0.0, 0.0),
    rtol: float = 1e-12,
    atol: float = 1e-14,
) -> Reference:
    """Integrate a model of the accelerations from ``y0`` at t = 0 to ``t_end`` or the fall."""
    torque_of: Torques = torques if callable(torques) else (lambda _t: torques)

    def rhs(t: float, y: np.ndarray) -> tuple[float, ...]:
        a = accelerations(y[1], y[2], (y[3], y[4], y[5]), torque_of(t))
        return (y[3], y[4], y[5], *a, y[3] * math.cos(y[1]), y[3] * math.sin(y[1]))

    sol = _solve(rhs, (0.0, t_end), list(y0), rtol, atol)
    return Reference(sol.sol, float(sol.t[-1]), _fall_time(sol))


def physics_accelerations(params: Parameters = TABLE1) -> Accelerations:
    """``physics.derivatives`` as an ``Accelerations`` model."""
    k = Coefficients.of(params)

    def acc(
        psi: float, phi: float, u: tuple[float, float, float], tau: tuple[float, float]
    ) -> tuple[float, float, float]:
        d = derivatives(k, (0.0, psi, phi, *u, 0.0, 0.0), *tau)
        return d[3], d[4], d[5]

    return acc


def simulate_reference(
    y0: State | tuple[float, ...],
    t_end: float,
    params: Parameters = TABLE1,
    torques: tuple[float, float] | Torques = (0.0, 0.0),
    rtol: float = 1e-12,
    atol: float = 1e-14,
) -> Reference:
    """``physics`` integrated from ``y0`` at t = 0 to ``t_end`` or the fall (|phi| = pi/2)."""
    return integrate(physics_accelerations(params), y0, t_end, torques, rtol, atol)


# ---------------------------------------------------------------------------------------------
# The motor-driven robot


class _Pieces:
    """Dense outputs of consecutive pieces as one solution: piece ``i`` covers
    ``[starts[i], starts[i + 1]]`` (a time on a boundary is the later piece's)."""

    def __init__(self, starts: Sequence[float], pieces: Sequence[Callable[..., np.ndarray]]):
        self.starts = np.asarray(starts)
        self.pieces = tuple(pieces)

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        times = np.atleast_1d(np.asarray(t, dtype=float))
        which = np.clip(np.searchsorted(self.starts, times, side="right") - 1, 0, None)
        out = np.empty((self.pieces[0](times[:1]).shape[0], len(times)))
        for i in np.unique(which):
            mask = which == i
            out[:, mask] = self.pieces[i](times[mask])
        return out[:, 0] if np.ndim(t) == 0 else out


def _time_free(
    rhs: Callable[[robot.RobotState], robot.RobotState],
) -> Callable[[float, np.ndarray], robot.RobotState]:
    def f(_t: float, y: np.ndarray) -> robot.RobotState:
        return rhs(tuple(y))

    return f


def simulate_robot(
    y0: Sequence[float],
    t_end: float,
    params: robot.RobotParameters = robot.ROBOT_DEFAULTS,
    inputs: Callable[[float], robot.RobotInputs] | robot.RobotInputs = (0.0, 0.0, 0.0, 0.0),
    changes: Sequence[float] = (),
    rtol: float = 1e-12,
    atol: float = 1e-14,
) -> Reference:
    """``robot.held_derivatives`` integrated from ``y0`` (order ``ROBOT_STATE_NAMES``) at t = 0
    to ``t_end`` or the fall (|phi| = pi/2).

    ``inputs(t)`` gives ``(v_L, v_R, F_push, tau_yaw)`` from ``t`` on; it may change only at the
    times ``changes``, where the integration restarts with the new values. Without an armature
    inductance the current slots are not integrated (their derivative is 0): the currents
    follow from the state and the voltages (``robot.quasi_static``)."""
    k = robot.RobotCoefficients.of(params)
    if callable(inputs):
        input_of = inputs
    else:
        held = inputs

        def input_of(_t: float) -> robot.RobotInputs:
            return held

    bounds = [0.0, *sorted(t for t in set(changes) if 0.0 < t < t_end), t_end]
    y = [float(v) for v in y0]
    if len(y) != len(robot.ROBOT_STATE_NAMES):
        raise ValueError(f"y0 has {len(y)} values; valid: one per state {robot.ROBOT_STATE_NAMES}")
    starts: list[float] = []
    pieces: list[Callable[..., np.ndarray]] = []
    t_fall: float | None = None
    end = 0.0
    for t0, t1 in itertools.pairwise(bounds):
        sol = _solve(_time_free(robot.held_derivatives(k, input_of(t0))), (t0, t1), y, rtol, atol)
        starts.append(t0)
        pieces.append(sol.sol)
        end = float(sol.t[-1])
        if (t_fall := _fall_time(sol)) is not None:
            break
        y = [float(v) for v in sol.y[:, -1]]
    return Reference(_Pieces(starts, pieces), end, t_fall, robot.ROBOT_STATE_NAMES)

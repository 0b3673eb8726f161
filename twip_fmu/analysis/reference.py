"""Reference solutions: ``physics.derivatives`` integrated by scipy's DOP853 at tight tolerance.

Independent of the FMU's own solver, so the FMU's integration can be checked against it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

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

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        if np.max(t) > self.t_end * (1 + 1e-12):
            # Dense output would extrapolate silently past the fall.
            raise ValueError(f"t = {np.max(t)!r} is past the end of the reference, {self.t_end!r}")
        return self.solution(t)

    def held(self, t: float | np.ndarray) -> np.ndarray:
        """The state at ``t``, held at its last value after ``t_end`` (the fall)."""
        return np.asarray(self.solution(np.minimum(t, self.t_end)))

    def state(self, t: float) -> dict[str, float]:
        return dict(zip(STATE_NAMES, (float(v) for v in self(t)), strict=True))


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

    def fall(_t: float, y: np.ndarray) -> float:
        return abs(y[2]) - math.pi / 2

    # solve_ivp reads these attributes of an event function.
    fall.terminal = True  # type: ignore[attr-defined]
    fall.direction = 1  # type: ignore[attr-defined]
    sol = solve_ivp(
        rhs,
        (0.0, t_end),
        list(y0),
        method="DOP853",
        rtol=rtol,
        atol=atol,
        events=fall,
        dense_output=True,
    )
    if sol.status < 0:
        raise RuntimeError(f"reference integration failed: {sol.message}")
    t_fall = float(sol.t_events[0][0]) if len(sol.t_events[0]) else None
    return Reference(sol.sol, float(sol.t[-1]), t_fall)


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

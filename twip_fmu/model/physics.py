"""Equations of motion of the two-wheeled inverted pendulum (TWIP): pure, FMI-free.

Generalized coordinates ``q = (x, psi, phi)`` and speeds ``u = (x_dot, psi_dot, phi_dot)``, as in
the paper (Muhammad et al., CIMSim 2011). Frames: ``a_x`` forward along the heading, ``a_y`` to the
left along the axle, ``a_z`` up.

* ``x`` [m] is the distance the axle centre C has travelled along its heading (arc length);
* ``psi`` [rad] is the yaw, positive counter-clockwise seen from above (a left turn);
* ``phi`` [rad] is the tilt of the body about the axle, positive when the body leans forward (+x).

Both motor torques act about ``+a_y`` on their wheel and, reacting, about ``-a_y`` on the body:
positive torque rolls the wheel forward. With ``s = sin(phi)``, ``c = cos(phi)`` the equations are
``M(phi) u_dot = f(phi, u, tau)`` with

    M = [[m_B + 3 m_W,  0,       m_B d c      ],
         [0,            J(phi),  0            ],
         [m_B d c,      0,       m_B d^2 + I_3]]

    J(phi) = I_2 + m_W (3 L^2 + R^2/2) + (m_B d^2 + I_1 - I_2) s^2

    f_x   = (tau_L + tau_R)/R + m_B d s (phi_dot^2 + psi_dot^2)                      (paper eq. 28)
    f_psi = L (tau_R - tau_L)/R - 2 (m_B d^2 + I_1 - I_2) s c psi_dot phi_dot
            - m_B d s x_dot psi_dot                                                  (paper eq. 29)
    f_phi = m_B g d s - (tau_L + tau_R) + (m_B d^2 + I_1 - I_2) s c psi_dot^2        (paper eq. 30)

The wheels are uniform discs (axial inertia m_W R^2/2, diametral m_W R^2/4) rolling without slip.
``twip_fmu.analysis.derivation`` derives these equations with Kane's method and checks them against
Lagrange's equations with the rolling constraints; the test suite checks this module against both.
The planar position of C obeys ``X_dot = x_dot cos(psi)``, ``Y_dot = x_dot sin(psi)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import NamedTuple, Self

#: Order of the integrated state vector.
STATE_NAMES = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y")

State = tuple[float, float, float, float, float, float, float, float]

#: The states the right-hand side does not read: ``x`` is an ignorable coordinate (the equations
#: hold wherever the robot stands) and the planar position ``X, Y`` feeds nothing back. The
#: solver's landing step skips their stage values (``_dop853.step4_ignoring``); a test checks that
#: changing them changes no bit of the derivatives.
IGNORED_BY_RHS = ("x", "X", "Y")


@dataclass(frozen=True)
class Parameters:
    """Physical parameters; the defaults are the paper's Table 1.

    ``I_1`` (roll inertia of the body about its forward axis through G) is not in Table 1. The
    paper's equations (29) and (30) are what a body with ``I_1 == I_2`` gives, so that is the
    default; any other value adds the ``(I_1 - I_2)`` terms of a general body.
    """

    m_B: float = 15.0  #: mass of the body [kg]
    m_W: float = 0.42  #: mass of each wheel [kg]
    L: float = 0.20  #: half the distance between the wheels [m]
    R: float = 0.106  #: wheel radius [m]
    I_1: float = 0.63  #: body inertia about its forward (roll) axis through G [kg m^2]
    I_2: float = 0.63  #: body inertia about its up (yaw) axis through G [kg m^2]
    I_3: float = 1.12  #: body inertia about the axle (pitch) direction through G [kg m^2]
    g: float = 9.81  #: gravitational acceleration [m/s^2]
    d: float = 0.212  #: distance from the axle centre C to the centre of gravity G [m]

    def replace(self, **changes: float) -> Self:
        """A copy with ``changes`` applied (of this class: a subclass's fields too)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(values)
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; valid: {sorted(values)}")
        values.update(changes)
        return type(self)(**values)

    def with_values(self, values: Mapping[str, float | bool | int]) -> Self:
        """A copy with the entries of ``values`` that name a parameter applied: the one way a
        mapping (a parameter file, an FMU's start values) becomes parameters. Other entries
        (states, inputs, sensors, a subclass's fields on a base instance) are left out."""
        names = {f.name for f in fields(self)}
        return self.replace(**{k: float(v) for k, v in values.items() if k in names})


TABLE1 = Parameters()


class Coefficients(NamedTuple):
    """Parameter groups of the equations, computed once per parameter set (the hot path's input)."""

    m_t: float  # m_B + 3 m_W: translational inertia, wheels' spin included
    m_d: float  # m_B d
    J_3: float  # m_B d^2 + I_3: pitch inertia about the axle
    K: float  # m_B d^2 + I_1 - I_2: the tilt-dependent part of the yaw inertia
    J_0: float  # I_2 + m_W (3 L^2 + R^2/2): yaw inertia when upright
    m_gd: float  # m_B g d
    inv_R: float  # 1/R
    L_R: float  # L/R

    @classmethod
    def of(cls, p: Parameters) -> Coefficients:
        m_d2 = p.m_B * p.d * p.d
        return cls(
            m_t=p.m_B + 3.0 * p.m_W,
            m_d=p.m_B * p.d,
            J_3=m_d2 + p.I_3,
            K=m_d2 + p.I_1 - p.I_2,
            J_0=p.I_2 + p.m_W * (3.0 * p.L * p.L + 0.5 * p.R * p.R),
            m_gd=p.m_B * p.g * p.d,
            inv_R=1.0 / p.R,
            L_R=p.L / p.R,
        )


def held_derivatives(k: Coefficients, tau_L: float, tau_R: float) -> Callable[[State], State]:
    """``y -> dy/dt`` (order ``STATE_NAMES``) with the parameters and the torques held fixed."""
    rhs, hold = torque_holder(k)
    hold(tau_L, tau_R)
    return rhs


def torque_holder(
    k: Coefficients,
) -> tuple[Callable[[State], State], Callable[[float, float], None]]:
    """``(rhs, hold)``: ``rhs(y)`` is ``dy/dt`` for the torques last given to ``hold(tau_L,
    tau_R)`` (0 until then), the coefficients bound once.

    This is the solver's hot path: the 3x3 system ``M u_dot = f`` is solved in closed form (the
    psi row decouples; the x/phi block is 2x2). The coefficients are closure variables
    (cheaper to read in CPython than unpacking ``k`` at every evaluation), and new torques,
    which a plant under a controller gets every communication step, change three of them in
    place: ``hold`` costs 0.7k instructions (callgrind), where a new function per torque pair
    cost 3.3k. A caller that holds new torques must tell its solver that the right-hand side
    changed (``Dop853.land``).
    """
    m_t, m_d, J_3, K, J_0, m_gd, inv_R, L_R = k
    m_tJ_3 = m_t * J_3
    sin, cos = math.sin, math.cos
    tau = f_x_tau = f_psi_tau = 0.0

    def hold(tau_L: float, tau_R: float) -> None:
        nonlocal tau, f_x_tau, f_psi_tau
        tau = tau_L + tau_R
        f_x_tau = tau * inv_R
        f_psi_tau = L_R * (tau_R - tau_L)

    def rhs(y: State) -> State:
        _, psi, phi, x_dot, psi_dot, phi_dot, _, _ = y
        s = sin(phi)
        c = cos(phi)
        ks = K * s
        kc = ks * c  # each product that recurs made once: 35 float operations in all
        ms = m_d * s
        f_x = f_x_tau + ms * (phi_dot * phi_dot + psi_dot * psi_dot)
        f_psi = f_psi_tau - (2.0 * kc * phi_dot + ms * x_dot) * psi_dot
        f_phi = m_gd * s - tau + kc * psi_dot * psi_dot
        m_c = m_d * c
        det = m_tJ_3 - m_c * m_c
        return (
            x_dot,
            psi_dot,
            phi_dot,
            (J_3 * f_x - m_c * f_phi) / det,
            f_psi / (J_0 + ks * s),
            (m_t * f_phi - m_c * f_x) / det,
            x_dot * cos(psi),
            x_dot * sin(psi),
        )

    return rhs, hold


def solve_motion(
    m_t: float, J_3: float, m_c: float, J_psi: float, f_x: float, f_psi: float, f_phi: float
) -> tuple[float, float, float]:
    """``(x_ddot, psi_ddot, phi_ddot)`` from ``M u_dot = f`` in closed form: the psi row
    decouples (``J_psi u_dot_psi = f_psi``), the x/phi block ``[[m_t, m_c], [m_c, J_3]]`` is
    2x2. The motor robot's right-hand side calls it; ``held_derivatives`` keeps the same lines
    inline, as a call would cost its hot path about a sixth of its time."""
    det = m_t * J_3 - m_c * m_c
    return (J_3 * f_x - m_c * f_phi) / det, f_psi / J_psi, (m_t * f_phi - m_c * f_x) / det


def derivatives(k: Coefficients, y: State, tau_L: float, tau_R: float) -> State:
    """Time derivative of the state ``y`` (order ``STATE_NAMES``) with torques held constant:
    ``held_derivatives(k, tau_L, tau_R)(y)``."""
    return held_derivatives(k, tau_L, tau_R)(y)


def accelerations(
    k: Coefficients,
    phi: float,
    x_dot: float,
    psi_dot: float,
    phi_dot: float,
    tau_L: float,
    tau_R: float,
) -> tuple[float, float, float]:
    """``(x_ddot, psi_ddot, phi_ddot)``: the equations of motion solved for ``u_dot``."""
    d = derivatives(k, (0.0, 0.0, phi, x_dot, psi_dot, phi_dot, 0.0, 0.0), tau_L, tau_R)
    return d[3], d[4], d[5]


def energy(k: Coefficients, y: State) -> float:
    """Total mechanical energy [J]: kinetic energy plus gravity, zero potential at axle height."""
    _, _, phi, x_dot, psi_dot, phi_dot, _, _ = y
    m_t, m_d, J_3, K, J_0, m_gd, _, _ = k  # unpacked: a NamedTuple's attributes cost more
    s = math.sin(phi)
    c = math.cos(phi)
    kinetic = 0.5 * (
        m_t * x_dot * x_dot
        + 2.0 * m_d * c * x_dot * phi_dot
        + J_3 * phi_dot * phi_dot
        + (J_0 + K * s * s) * psi_dot * psi_dot
    )
    return kinetic + m_gd * c


def wheel_angles(p: Parameters, x: float, psi: float) -> tuple[float, float]:
    """Rolling angles ``(theta_L, theta_R)`` [rad] for arc length ``x`` and yaw ``psi``.

    Rolling without slip makes ``R theta_dot = x_dot -/+ L psi_dot`` exact, so the angles follow
    from ``x`` and ``psi`` with no state of their own. They are measured from the ground
    (vertical) reference; a motor encoder on the body reads ``theta - phi``.
    """
    return (x - p.L * psi) / p.R, (x + p.L * psi) / p.R

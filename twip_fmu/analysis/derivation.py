"""Symbolic derivation of the TWIP's equations of motion, from kinematics, with Kane's method.

The paper (Muhammad et al., CIMSim 2011) derives its equations (28)-(30) with Kane's method; this
module does the same derivation in code, from the geometry up, so that
``twip_fmu.model.physics`` (and
the paper's printed equations, see ``twip_fmu.paper.claims``) can be checked against it. It is a
development tool and is not bundled in the FMU, so it may import sympy freely.

Model
-----
* Frames: ``N`` ground (``n_z`` up); ``A`` yawed by ``psi`` about ``n_z`` (``a_x`` forward, ``a_y``
  left along the axle, ``a_z`` up); ``B`` the body, ``A`` rotated by ``phi`` about ``a_y`` (so
  ``phi > 0`` leans the body's up axis ``b_z`` toward ``+a_x``); ``W_L``, ``W_R`` the wheels, ``A``
  rotated about ``a_y`` by their own angles ``theta_L``, ``theta_R``.
* Points: axle centre ``C`` at wheel-radius height ``R``; wheel centres ``C +/- L a_y`` (left
  ``+``); body mass centre ``G = C + d b_z``; contact points ``C_L - R a_z``, ``C_R - R a_z``.
* Body: mass ``m_B``, central inertia ``I_1`` about ``b_x`` (roll), ``I_3`` about ``b_y`` (pitch,
  the axle), ``I_2`` about ``b_z`` (yaw). Wheels: uniform discs of mass ``m_W``, axial inertia
  ``m_W R^2/2``, diametral ``m_W R^2/4``.
* Loads: gravity ``-g n_z`` on the body and both wheels; motor torque ``tau_L a_y`` on ``W_L``,
  ``tau_R a_y`` on ``W_R`` and the reaction ``-(tau_L + tau_R) a_y`` on the body.

Coordinates ``q = (X, Y, psi, phi, theta_L, theta_R)``. Generalized speeds: the independent
``u = (x_dot, psi_dot, phi_dot)`` (forward speed of ``C`` along ``a_x``, yaw rate, tilt rate) and
the dependent ``(v_lat, omega_L, omega_R)`` (sideways speed of ``C``, wheel spin rates). Rolling
without slip is imposed as it is in reality: the velocity of each wheel's contact point,
computed from the kinematics, is zero. Its vertical component vanishes identically (``C`` stays at
height ``R``); its two horizontal components give four conditions, of which the two sideways ones
coincide, leaving three independent nonholonomic constraints that fix the dependent speeds.

Kane's equations ``F_r + F_r* = 0`` (r = 1, 2, 3; the paper's eqs. (28), (29), (30)) are then
written as ``M(phi) u_dot = f(phi, u, tau)``. ``lagrange`` repeats the derivation independently
with Lagrange's equations in all six coordinates, the rolling constraints entering through
Lagrange multipliers.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import astuple, dataclass, fields

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from twip_fmu.model.physics import Parameters

# Parameters, named exactly like the fields of ``physics.Parameters`` so a Parameters instance maps
# onto them by name.
m_B, m_W, L, R, I_1, I_2, I_3, g, d = sp.symbols("m_B m_W L R I_1 I_2 I_3 g d", positive=True)
PARAMETER_SYMBOLS: tuple[sp.Symbol, ...] = (m_B, m_W, L, R, I_1, I_2, I_3, g, d)
if tuple(s.name for s in PARAMETER_SYMBOLS) != tuple(f.name for f in fields(Parameters)):
    raise ImportError("PARAMETER_SYMBOLS must follow the field order of physics.Parameters")

tau_L, tau_R = sp.symbols("tau_L tau_R", real=True)

# The results are stated in plain symbols (not functions of time): tilt, the independent speeds
# and their rates.
phi = sp.Symbol("phi", real=True)
x_dot, psi_dot, phi_dot = sp.symbols("x_dot psi_dot phi_dot", real=True)
x_ddot, psi_ddot, phi_ddot = sp.symbols("x_ddot psi_ddot phi_ddot", real=True)
SPEEDS: tuple[sp.Symbol, ...] = (x_dot, psi_dot, phi_dot)
ACCELERATIONS: tuple[sp.Symbol, ...] = (x_ddot, psi_ddot, phi_ddot)

_t = me.dynamicsymbols._t


@dataclass(frozen=True)
class EquationsOfMotion:
    """``M(phi) u_dot = f(phi, u, tau)`` for ``u = (x_dot, psi_dot, phi_dot)``.

    ``generalized[r]`` is Kane's ``F_r + F_r*`` (the left-hand side of ``... = 0``), the form of
    the paper's eqs. (28)-(30); ``generalized == forcing - mass_matrix * u_dot``. The extended
    robot model (``twip_fmu.analysis.robot_derivation``) states its equations in the same form,
    its forcing depending on ``psi`` (the slope) and its loads as well.
    """

    mass_matrix: sp.ImmutableMatrix
    forcing: sp.ImmutableMatrix
    generalized: tuple[sp.Expr, sp.Expr, sp.Expr]
    #: Kinetic plus potential energy, zero potential with the body's mass centre at axle height.
    energy: sp.Expr
    #: The kinetic energy by origin (see ``_Model.kinetic_energy_parts``); they add up to it.
    kinetic_energy_parts: tuple[tuple[str, sp.Expr], ...]


class _Model:
    """Frames, points, bodies and loads of the TWIP, with velocities left in ``q_dot``.

    Built afresh for each method so that the Kane and Lagrange derivations share no objects.
    """

    def __init__(self) -> None:
        self.q = me.dynamicsymbols("X Y psi phi theta_L theta_R")
        X, Y, psi_, phi_, th_L, th_R = self.q
        self.N = me.ReferenceFrame("N")
        self.A = self.N.orientnew("A", "Axis", (psi_, self.N.z))
        self.B = self.A.orientnew("B", "Axis", (phi_, self.A.y))
        self.W_L = self.A.orientnew("W_L", "Axis", (th_L, self.A.y))
        self.W_R = self.A.orientnew("W_R", "Axis", (th_R, self.A.y))

        self.O = me.Point("O")
        self.O.set_vel(self.N, 0)
        self.C = self.O.locatenew("C", X * self.N.x + Y * self.N.y + R * self.N.z)
        self.G = self.C.locatenew("G", d * self.B.z)
        self.C_L = self.C.locatenew("C_L", L * self.A.y)
        self.C_R = self.C.locatenew("C_R", -L * self.A.y)
        self.P_L = self.C_L.locatenew("P_L", -R * self.A.z)
        self.P_R = self.C_R.locatenew("P_R", -R * self.A.z)

        axial, diametral = m_W * R**2 / 2, m_W * R**2 / 4

        def wheel(name: str, centre: me.Point, frame: me.ReferenceFrame) -> me.RigidBody:
            inertia = me.inertia(frame, diametral, axial, diametral)
            return me.RigidBody(name, centre, frame, m_W, (inertia, centre))

        self.body = me.RigidBody(
            "body", self.G, self.B, m_B, (me.inertia(self.B, I_1, I_3, I_2), self.G)
        )
        self.wheel_L = wheel("wheel_L", self.C_L, self.W_L)
        self.wheel_R = wheel("wheel_R", self.C_R, self.W_R)
        self.bodies: tuple[me.RigidBody, ...] = (self.body, self.wheel_L, self.wheel_R)

        down = -g * self.N.z
        self.gravity: tuple[tuple[me.Point, me.Vector], ...] = (
            (self.G, m_B * down),
            (self.C_L, m_W * down),
            (self.C_R, m_W * down),
        )
        self.torques: tuple[tuple[me.ReferenceFrame, me.Vector], ...] = (
            (self.W_L, tau_L * self.A.y),
            (self.W_R, tau_R * self.A.y),
            (self.B, -(tau_L + tau_R) * self.A.y),
        )

    def nonconservative(self) -> list[tuple[me.Point | me.ReferenceFrame, me.Vector]]:
        """The loads other than gravity (Lagrange's forcelist; gravity enters as a potential)."""
        return list(self.torques)

    def loads(self) -> list[tuple[me.Point | me.ReferenceFrame, me.Vector]]:
        """Every load, gravity included (Kane's forcelist)."""
        return [*self.gravity, *self.nonconservative()]

    def set_velocities(self, qdot_map: dict[sp.Expr, sp.Expr]) -> None:
        """Angular velocities from the orientations and point velocities by differentiating
        positions; ``qdot_map`` rewrites ``q_dot`` into generalized speeds (empty: keep ``q_dot``).
        """

        def sub(v: me.Vector) -> me.Vector:
            return v.subs(qdot_map) if qdot_map else v

        self.A.set_ang_vel(self.N, sub(self.A.ang_vel_in(self.N)))
        for frame in (self.B, self.W_L, self.W_R):
            frame.set_ang_vel(self.A, sub(frame.ang_vel_in(self.A)))
        self.C.set_vel(self.N, sub(self.C.pos_from(self.O).dt(self.N)).express(self.A).simplify())
        self.G.v2pt_theory(self.C, self.N, self.B)
        self.C_L.v2pt_theory(self.C, self.N, self.A)
        self.C_R.v2pt_theory(self.C, self.N, self.A)
        # A contact point is a point of its wheel: two-point theorem on the wheel's frame.
        self.P_L.v2pt_theory(self.C_L, self.N, self.W_L)
        self.P_R.v2pt_theory(self.C_R, self.N, self.W_R)

    def rolling_constraints(self, rates: Sequence[sp.Expr]) -> list[sp.Expr]:
        """Independent no-slip conditions, linear in ``rates``, from the contact velocities."""
        candidates: list[sp.Expr] = []
        for contact in (self.P_L, self.P_R):
            v = contact.vel(self.N)
            if sp.simplify(v.dot(self.A.z)) != 0:
                raise AssertionError("the axle centre must stay at wheel-radius height")
            candidates += [sp.simplify(v.dot(self.A.x)), sp.simplify(v.dot(self.A.y))]
        # The two sideways conditions are the same (C may not slide sideways): keep a basis.
        chosen: list[sp.Expr] = []
        for c in candidates:
            trial = sp.Matrix([*chosen, c]).jacobian(list(rates))
            if trial.rank(simplify=True) == len(chosen) + 1:
                chosen.append(c)
        if len(chosen) != 3:
            raise AssertionError(f"expected 3 independent rolling constraints, got {len(chosen)}")
        return chosen

    def kinetic_energy_parts(self) -> dict[str, sp.Expr]:
        """Kinetic energy by origin; the wheels' rotation is split into spin about the axle
        (axial inertia) and the rest (diametral inertia), both wheels summed."""
        parts = self._kinetic_energy_parts()
        total = sum(b.kinetic_energy(self.N) for b in self.bodies)
        if trig_canonical(total - sum(parts.values())) != 0:
            raise AssertionError("the kinetic-energy parts must add up to the total")
        return parts

    def _kinetic_energy_parts(self) -> dict[str, sp.Expr]:
        N = self.N
        parts = {
            "body translation": m_B * self.G.vel(N).dot(self.G.vel(N)) / 2,
            "body rotation": self.B.ang_vel_in(N).dot(
                self.body.central_inertia.dot(self.B.ang_vel_in(N))
            )
            / 2,
            "wheel translation": sp.S.Zero,
            "wheel spin (axial inertia)": sp.S.Zero,
            "wheel tilt (diametral inertia)": sp.S.Zero,
        }
        for wheel in (self.wheel_L, self.wheel_R):
            v, w, W = wheel.masscenter.vel(N), wheel.frame.ang_vel_in(N), wheel.frame
            parts["wheel translation"] += m_W * v.dot(v) / 2
            parts["wheel spin (axial inertia)"] += m_W * R**2 / 2 * w.dot(W.y) ** 2 / 2
            parts["wheel tilt (diametral inertia)"] += (
                m_W * R**2 / 4 * (w.dot(W.x) ** 2 + w.dot(W.z) ** 2) / 2
            )
        return parts

    def potential_energy(self) -> sp.Expr:
        # Heights above the axle: the wheels' centres never move vertically.
        return m_B * g * self.G.pos_from(self.C).dot(self.N.z)


def _plain(dynamic: Sequence[sp.Expr], plain: Sequence[sp.Expr]) -> dict[sp.Expr, sp.Expr]:
    return dict(zip(dynamic, plain, strict=True))


def trig_canonical(expr: sp.Expr) -> sp.Expr:
    """Canonical form of a polynomial in sines and cosines: each cosine at most linear.

    Rewriting ``cos(a)^2 = 1 - sin(a)^2`` is exact and quick, where ``trigsimp`` on these sums
    costs seconds; the result is unique, so equal expressions compare equal structurally. It also
    cancels the wheel angles, which enter only as ``sin^2 + cos^2`` (the discs are axisymmetric).
    """
    e = sp.expand(sp.expand_trig(expr))
    for cos in e.atoms(sp.cos):
        sin = sp.sin(cos.args[0])
        e = sp.expand(
            e.replace(
                lambda x, c=cos: x.is_Pow and x.base == c and x.exp.is_Integer and x.exp >= 2,
                lambda x, c=cos, s=sin: c ** (x.exp % 2) * (1 - s**2) ** (x.exp // 2),
            )
        )
    return e


def _tidy_ratio(expr: sp.Expr) -> sp.Expr:
    num, den = sp.fraction(sp.together(expr))
    return trig_canonical(num) / trig_canonical(den)


@dataclass(frozen=True)
class _KaneReduction:
    """Kane's equations of a ``_Model`` in the independent speeds, in plain symbols."""

    generalized: tuple[sp.Expr, ...]
    mass: sp.Matrix
    forcing: sp.Matrix
    #: Rewrites an expression in the model's coordinates and speeds into plain symbols.
    to_speeds: Callable[[sp.Expr], sp.Expr]


def _kane_reduction(
    model: _Model,
    coordinates: Sequence[sp.Symbol],
    constants: Sequence[sp.Symbol],
) -> _KaneReduction:
    """Kane's equations for ``u = (x_dot, psi_dot, phi_dot)``, the dependent speeds eliminated.

    ``coordinates`` are the plain symbols (named like the model's coordinates) the results may
    depend on; ``constants`` the parameters and loads. Anything else left over is an error.
    """
    X, Y, psi_, phi_, th_L, th_R = model.q
    u = me.dynamicsymbols("u1:7")  # x_dot, psi_dot, phi_dot | v_lat, omega_L, omega_R
    u_ind, u_dep = u[:3], u[3:]
    Xd, Yd = X.diff(_t), Y.diff(_t)
    cpsi, spsi = sp.cos(psi_), sp.sin(psi_)
    kd_eqs = [
        u[0] - (Xd * cpsi + Yd * spsi),  # forward speed of C along a_x
        u[1] - psi_.diff(_t),
        u[2] - phi_.diff(_t),
        u[3] - (-Xd * spsi + Yd * cpsi),  # sideways speed of C along a_y
        u[4] - th_L.diff(_t),
        u[5] - th_R.diff(_t),
    ]
    qdots = [qi.diff(_t) for qi in model.q]
    qdot_map = {k: sp.simplify(v) for k, v in sp.solve(kd_eqs, qdots, dict=True)[0].items()}
    model.set_velocities(qdot_map)
    constraints = model.rolling_constraints(u)

    km = me.KanesMethod(
        model.N,
        q_ind=list(model.q),
        u_ind=list(u_ind),
        kd_eqs=kd_eqs,
        u_dependent=list(u_dep),
        velocity_constraints=constraints,
    )
    fr, frstar = km.kanes_equations(list(model.bodies), model.loads())

    # Eliminate the dependent speeds: u_dep = A u_ind from the constraints, and its derivative
    # (q_dot rewritten into speeds, since A may depend on the configuration).
    dep_sol = sp.solve(constraints, u_dep, dict=True)[0]
    dep_rates = {
        ud.diff(_t): sp.expand(dep_sol[ud].diff(_t).subs(qdot_map)).subs(dep_sol) for ud in u_dep
    }
    by_name = {qi.func.__name__: qi for qi in model.q}
    unknown = [c.name for c in coordinates if c.name not in by_name]
    if unknown:
        raise ValueError(f"no coordinate named {unknown}; the model's are {sorted(by_name)}")
    to_plain = _plain(
        [*[ui.diff(_t) for ui in u_ind], *u_ind, *(by_name[c.name] for c in coordinates)],
        [*ACCELERATIONS, *SPEEDS, *coordinates],
    )

    def reduce(expr: sp.Expr) -> sp.Expr:
        return trig_canonical(expr.xreplace(dep_rates).xreplace(dep_sol).xreplace(to_plain))

    generalized = tuple(reduce(e) for e in fr + frstar)
    leftover = set().union(*(e.free_symbols for e in generalized)) - {
        *constants,
        *coordinates,
        *SPEEDS,
        *ACCELERATIONS,
    }
    if leftover or any(
        e.atoms(sp.Derivative) or e.atoms(sp.core.function.AppliedUndef) for e in generalized
    ):
        raise AssertionError(f"the reduced equations still depend on {leftover}")

    # F_r + F_r* = f - M u_dot: read M and f off the (linear) dependence on the accelerations.
    gen = sp.Matrix(generalized)
    mass = (-gen.jacobian(ACCELERATIONS)).applyfunc(trig_canonical)
    forcing = gen.subs(dict.fromkeys(ACCELERATIONS, 0)).applyfunc(trig_canonical)
    if (mass - mass.T).applyfunc(trig_canonical) != sp.zeros(3, 3):
        raise AssertionError("the mass matrix must be symmetric")

    def to_speeds(expr: sp.Expr) -> sp.Expr:
        return trig_canonical(expr.xreplace(dep_sol).xreplace(to_plain))

    return _KaneReduction(generalized, mass, forcing, to_speeds)


def _equations_of_motion(
    model: _Model, coordinates: Sequence[sp.Symbol], constants: Sequence[sp.Symbol]
) -> EquationsOfMotion:
    """Kane's equations of ``model`` with its energy, see ``_kane_reduction``."""
    reduced = _kane_reduction(model, coordinates, constants)
    to_speeds = reduced.to_speeds
    parts = tuple((k, to_speeds(v)) for k, v in model.kinetic_energy_parts().items())
    energy = trig_canonical(sum(v for _, v in parts) + to_speeds(model.potential_energy()))
    generalized = reduced.generalized
    return EquationsOfMotion(
        mass_matrix=sp.ImmutableMatrix(reduced.mass),
        forcing=sp.ImmutableMatrix(reduced.forcing),
        generalized=(generalized[0], generalized[1], generalized[2]),
        energy=energy,
        kinetic_energy_parts=parts,
    )


@functools.lru_cache(maxsize=1)
def kane() -> EquationsOfMotion:
    """Kane's equations ``F_r + F_r* = 0`` for ``u = (x_dot, psi_dot, phi_dot)``: eqs. (28)-(30).

    ``F_r`` (generalized active forces) and ``F_r*`` (generalized inertia forces) come from
    sympy's ``KanesMethod`` with the three rolling constraints as velocity constraints; the
    dependent speeds and their rates are then eliminated through those constraints.

    For ``I_1 = I_2`` the result is the printed (28)-(30) but for one term: the yaw equation (29)
    has ``-m_B d sin(phi) x_dot psi_dot``, the partner of (28)'s ``m_B d sin(phi) psi_dot^2``
    (together they do no work). ``twip_fmu.paper.claims.term_table`` shows the comparison.
    """
    return _equations_of_motion(_Model(), (phi,), (*PARAMETER_SYMBOLS, tau_L, tau_R))


@functools.lru_cache(maxsize=1)
def accelerations() -> sp.ImmutableMatrix:
    """``u_dot = M(phi)^-1 f`` from ``kane()``, each element one fraction."""
    eom = kane()
    return sp.ImmutableMatrix(eom.mass_matrix.LUsolve(eom.forcing).applyfunc(_tidy_ratio))


@dataclass(frozen=True)
class LagrangeModel:
    """Lagrange's equations with multipliers, in all six coordinates.

    ``system * [q_ddot, lambda] = rhs`` stacks Lagrange's equations (6 rows) and the time
    derivatives of the rolling constraints (3 rows). Everything is in plain symbols: ``q`` and
    ``qd`` stand for the coordinates and their rates.
    """

    q: tuple[sp.Symbol, ...]
    qd: tuple[sp.Symbol, ...]
    system: sp.ImmutableMatrix
    rhs: sp.ImmutableMatrix
    #: ``q_dot`` in terms of ``(psi, x_dot, psi_dot, phi_dot)``: the rolling constraints solved.
    qd_of_speeds: dict[sp.Symbol, sp.Expr]
    #: ``x_ddot``, the rate of the forward speed ``X_dot cos(psi) + Y_dot sin(psi)``.
    x_ddot: sp.Expr
    qdd: tuple[sp.Symbol, ...]


@functools.lru_cache(maxsize=1)
def lagrange() -> LagrangeModel:
    """The independent cross-check of eqs. (28)-(30): ``LagrangesMethod`` with the rolling
    constraints as nonholonomic constraints (multipliers), velocities left in ``q_dot``."""
    return _lagrange_model(_Model())


def _lagrange_model(model: _Model) -> LagrangeModel:
    """Lagrange's equations of ``model`` with multipliers, see ``lagrange``."""
    model.set_velocities({})
    qdots = [qi.diff(_t) for qi in model.q]
    constraints = model.rolling_constraints(qdots)

    # Gravity enters through the potential here (Kane's side applies it as forces); only the
    # other loads are generalized forces. The whole potential sits on the body: the Lagrangian
    # only needs the sum.
    model.body.potential_energy = model.potential_energy()
    lagrangian = me.Lagrangian(model.N, *model.bodies)
    lm = me.LagrangesMethod(
        lagrangian,
        list(model.q),
        forcelist=model.nonconservative(),
        frame=model.N,
        nonhol_coneqs=constraints,
    )
    lm.form_lagranges_equations()
    n = len(model.q)
    # mass_matrix_full = [[I, 0, 0], [0, M, -A^T ...], [0, m_cd, 0]]: the rows past the kinematic
    # identity are the dynamics and the differentiated constraints.
    system = lm.mass_matrix_full[n:, n:]
    rhs = lm.forcing_full[n:, :]

    names = ("X", "Y", "psi", "phi", "theta_L", "theta_R")
    q_s = sp.symbols(" ".join(names), real=True)
    qd_s = sp.symbols(" ".join(f"{k}_d" for k in names), real=True)
    qdd_s = sp.symbols(" ".join(f"{k}_dd" for k in names), real=True)
    to_plain = _plain(
        [*(qi.diff(_t, 2) for qi in model.q), *qdots, *model.q], [*qdd_s, *qd_s, *q_s]
    )

    # Consistent rates for given independent speeds: the constraints plus the definition of the
    # forward speed x_dot and the two free angle rates.
    X_d, Y_d, psi_d, phi_d = qd_s[0], qd_s[1], qd_s[2], qd_s[3]
    psi_s = q_s[2]
    forward = X_d * sp.cos(psi_s) + Y_d * sp.sin(psi_s)
    defining = [
        *(c.xreplace(to_plain) for c in constraints),
        forward - x_dot,
        psi_d - psi_dot,
        phi_d - phi_dot,
    ]
    qd_of_speeds = {
        k: sp.simplify(v) for k, v in sp.solve(defining, list(qd_s), dict=True)[0].items()
    }
    x_ddot_expr = sp.diff(forward.xreplace({**_plain(qd_s, qdots), psi_s: model.q[2]}), _t)
    return LagrangeModel(
        q=q_s,
        qd=qd_s,
        system=sp.ImmutableMatrix(system.xreplace(to_plain)),
        rhs=sp.ImmutableMatrix(rhs.xreplace(to_plain)),
        qd_of_speeds=qd_of_speeds,
        x_ddot=x_ddot_expr.xreplace(to_plain),
        qdd=qdd_s,
    )


Accelerations = tuple[float, float, float]


@functools.lru_cache(maxsize=1)
def _kane_numeric() -> Callable[..., np.ndarray]:
    args = (*PARAMETER_SYMBOLS, phi, *SPEEDS, tau_L, tau_R)
    return sp.lambdify(args, accelerations(), modules="numpy", cse=True)


def kane_accelerations(
    p: Parameters,
    phi_value: float,
    speeds: tuple[float, float, float],
    torques: tuple[float, float] = (0.0, 0.0),
) -> Accelerations:
    """``(x_ddot, psi_ddot, phi_ddot)`` of the Kane-derived equations, numerically.

    ``speeds = (x_dot, psi_dot, phi_dot)``, ``torques = (tau_L, tau_R)``.
    """
    out = _kane_numeric()(*astuple(p), phi_value, *speeds, *torques)
    return float(out[0, 0]), float(out[1, 0]), float(out[2, 0])


@functools.lru_cache(maxsize=1)
def _energy_numeric() -> Callable[..., float]:
    return sp.lambdify((*PARAMETER_SYMBOLS, phi, *SPEEDS), kane().energy, modules="math")


def derived_energy(p: Parameters, phi_value: float, speeds: tuple[float, float, float]) -> float:
    """Total energy [J] from the bodies' kinetic energies and gravity (zero at axle height)."""
    return float(_energy_numeric()(*astuple(p), phi_value, *speeds))


#: ``solve(parameters, psi, phi, (x_dot, psi_dot, phi_dot), inputs) -> (x_ddot, psi_ddot,
#: phi_ddot)``: a Lagrange model solved numerically (:func:`lagrange_solver`).
LagrangeSolver = Callable[
    [Sequence[float], float, float, tuple[float, float, float], Sequence[float]], Accelerations
]


def lagrange_solver(
    lm: LagrangeModel, parameters: Sequence[sp.Symbol], inputs: Sequence[sp.Symbol]
) -> LagrangeSolver:
    """``lm`` compiled with its ``parameters`` and ``inputs`` (torques or loads) as arguments.

    The 9x9 system (six coordinates' accelerations, three multipliers) is solved numerically;
    ``X``, ``Y`` and the wheel angles are set to 0, which the callers show changes nothing."""
    base = (*parameters, *lm.q, *lm.qd, *inputs)
    system = sp.lambdify(base, lm.system, modules="numpy", cse=True)
    rhs = sp.lambdify(base, lm.rhs, modules="numpy", cse=True)
    rates = sp.lambdify(
        (*parameters, lm.q[2], *SPEEDS),
        [lm.qd_of_speeds[k] for k in lm.qd],
        modules="numpy",
    )
    x_dd = sp.lambdify((*lm.q, *lm.qd, *lm.qdd), lm.x_ddot, modules="numpy")

    def solve(
        values: Sequence[float],
        psi_value: float,
        phi_value: float,
        speeds: tuple[float, float, float],
        input_values: Sequence[float],
    ) -> Accelerations:
        q = (0.0, 0.0, psi_value, phi_value, 0.0, 0.0)
        qd = tuple(float(v) for v in rates(*values, psi_value, *speeds))
        a = np.asarray(system(*values, *q, *qd, *input_values), dtype=float)
        b = np.asarray(rhs(*values, *q, *qd, *input_values), dtype=float).ravel()
        qdd = np.linalg.solve(a, b)[:6]
        return float(x_dd(*q, *qd, *qdd)), float(qdd[2]), float(qdd[3])

    return solve


@functools.lru_cache(maxsize=1)
def _lagrange_numeric() -> LagrangeSolver:
    return lagrange_solver(lagrange(), PARAMETER_SYMBOLS, (tau_L, tau_R))


def lagrange_accelerations(
    p: Parameters,
    psi_value: float,
    phi_value: float,
    speeds: tuple[float, float, float],
    torques: tuple[float, float] = (0.0, 0.0),
) -> Accelerations:
    """``(x_ddot, psi_ddot, phi_ddot)`` from Lagrange's equations with multipliers.

    The 9x9 system (six coordinates' accelerations, three multipliers) is solved numerically,
    which keeps this check free of any symbolic manipulation the Kane side also does. ``X``,
    ``Y`` and the wheel angles are set to 0: they enter the equations only through
    ``sin^2 + cos^2`` of the wheel angles, so any value gives the same accelerations.
    """
    return _lagrange_numeric()(astuple(p), psi_value, phi_value, speeds, torques)

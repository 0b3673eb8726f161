"""Symbolic derivation of the extended robot model (issue 17), Kane's method and Lagrange's.

The robot is the torque plant of ``twip_fmu.analysis.derivation`` (same frames, points, bodies,
coordinates, speeds and rolling constraints; that module's ``_Model`` is extended here, not
copied) with what a robot that is built has in addition:

* Per wheel a motor whose stator is fixed in the body and whose rotor, through an ideal gearbox
  of ratio ``n_g``, turns relative to the body by ``n_g (theta - phi)``: a rigid body ``Rot_L``
  (``Rot_R``), ``B`` rotated about ``b_y = a_y`` by that angle, axisymmetric with axial inertia
  ``J_m`` and no mass of its own (the rotor's mass and diametral inertia are counted in the
  body's ``m_B, I_1, I_2``). Its absolute rate about ``a_y`` is ``phi_dot + n_g w`` with the wheel's
  rate relative to the body ``w = theta_dot - phi_dot``. The gear's tooth forces are internal and
  workless under this kinematic coupling, so they never appear.
* Generic loads: ``T_L a_y`` on the left rotor (its electromagnetic torque) with ``-T_L a_y`` on
  the body, ``Q_L a_y`` on the left wheel (friction in the gearbox and bearing) with
  ``-Q_L a_y`` on the body, the same on the right; a push ``F_push a_x`` at the body point
  ``H = C + h_push b_z``; a yaw torque ``tau_yaw a_z`` on the body.
* A slope: the ground plane ``N`` (``n_z`` its normal) inclined by ``slope`` (alpha), downhill at
  ``slope_dir`` (beta) from ``n_x``, so gravity is
  ``g (-cos(alpha) n_z + sin(alpha) (cos(beta) n_x + sin(beta) n_y))`` on the body and wheels.

``robot_kane`` gives ``M(phi) u_dot = f(psi, phi, u, loads)`` for ``u = (x_dot, psi_dot,
phi_dot)``; ``robot_lagrange`` repeats it with ``LagrangesMethod``, the rolling constraints
entering through multipliers, the loads other than gravity as its forcelist and gravity through
the potential. With ``s = sin(phi)``, ``c = cos(phi)``, ``sa = sin(alpha)``, ``ca = cos(alpha)``,
``delta = psi - beta``, ``K = m_B d^2 + I_1 - I_2`` the derived equations are

    M = [[m_B + 3 m_W + 2 J_m n_g^2/R^2,  0,       m_B d c + 2 J_m n_g (1 - n_g)/R],
         [0,                               J(phi),  0                              ],
         [m_B d c + 2 J_m n_g (1 - n_g)/R, 0,       m_B d^2 + I_3 + 2 J_m (1 - n_g)^2]]

    J(phi) = I_2 + m_W (3 L^2 + R^2/2) + 2 J_m n_g^2 L^2/R^2 + K s^2

    f_x   = (n_g (T_L + T_R) + Q_L + Q_R)/R + m_B d s (phi_dot^2 + psi_dot^2) + F_push
            + (m_B + 2 m_W) g sa cos(delta)
    f_psi = L (n_g (T_R - T_L) + Q_R - Q_L)/R - 2 K s c psi_dot phi_dot - m_B d s x_dot psi_dot
            + tau_yaw - m_B g d sa s sin(delta)
    f_phi = m_B g d (ca s + sa c cos(delta)) - n_g (T_L + T_R) - (Q_L + Q_R) + K s c psi_dot^2
            + F_push h_push c

(the test suite checks this statement against ``robot_kane``). The energy is the bodies' and
rotors' kinetic energy plus the potential ``-sum m g_vec . (r - R n_z)`` over body and wheels,
``r`` from the origin ``O`` (``X = Y = 0`` on the ground plane): zero with ``G`` at axle height
above ``O``, as in the plant.

``robot_imu`` gives the IMU's readings at the body point ``P = C + imu_x b_x + imu_y b_y +
imu_z b_z``, from the kinematics alone: the gyro is ``B``'s angular velocity in ``N``, the
accelerometer the specific force ``a_P - g_vec``, both in body axes, ``a_P`` differentiated in
``N``. The numeric front ends take plain mappings (name -> float), so they do not depend on any
parameters dataclass. A development tool, not bundled in the FMUs: it may import sympy.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence

import sympy as sp
from sympy.physics import mechanics as me

from twip_fmu.analysis import derivation as dv
from twip_fmu.analysis.derivation import (
    ACCELERATIONS,
    PARAMETER_SYMBOLS,
    SPEEDS,
    EquationsOfMotion,
    LagrangeModel,
    R,
    g,
    m_B,
    m_W,
    phi,
    trig_canonical,
)

# The additions' parameters, named as in the robot's variable table.
J_m = sp.Symbol("J_m", nonnegative=True)
n_g = sp.Symbol("n_g", positive=True)
h_push, slope, slope_dir = sp.symbols("h_push slope slope_dir", real=True)
ROBOT_PARAMETER_SYMBOLS: tuple[sp.Symbol, ...] = (
    *PARAMETER_SYMBOLS,
    J_m,
    n_g,
    h_push,
    slope,
    slope_dir,
)
ROBOT_PARAMETER_NAMES: tuple[str, ...] = tuple(s.name for s in ROBOT_PARAMETER_SYMBOLS)

T_L, T_R, Q_L, Q_R, F_push, tau_yaw = sp.symbols("T_L T_R Q_L Q_R F_push tau_yaw", real=True)
LOAD_SYMBOLS: tuple[sp.Symbol, ...] = (T_L, T_R, Q_L, Q_R, F_push, tau_yaw)
LOAD_NAMES: tuple[str, ...] = tuple(s.name for s in LOAD_SYMBOLS)

# Plain coordinates besides derivation.phi: the slope makes the forcing depend on the heading,
# and the potential on the position on the ground plane.
X, Y, psi = sp.symbols("X Y psi", real=True)
COORDINATES: tuple[sp.Symbol, ...] = (X, Y, psi, phi)

imu_x, imu_y, imu_z = sp.symbols("imu_x imu_y imu_z", real=True)
IMU_SYMBOLS: tuple[sp.Symbol, ...] = (imu_x, imu_y, imu_z)

_t = me.dynamicsymbols._t


def gravity_vector(N: me.ReferenceFrame) -> me.Vector:
    """Gravity on the inclined ground plane ``N``: ``slope`` down, toward ``slope_dir``."""
    downhill = sp.cos(slope_dir) * N.x + sp.sin(slope_dir) * N.y
    return g * (-sp.cos(slope) * N.z + sp.sin(slope) * downhill)


class _RobotModel(dv._Model):
    """The plant's ``_Model`` with the rotors, the generic loads, the push and the slope."""

    def __init__(self) -> None:
        super().__init__()
        phi_, th_L, th_R = self.q[3], self.q[4], self.q[5]
        self.Rot_L = self.B.orientnew("Rot_L", "Axis", (n_g * (th_L - phi_), self.B.y))
        self.Rot_R = self.B.orientnew("Rot_R", "Axis", (n_g * (th_R - phi_), self.B.y))
        self.H = self.C.locatenew("H", h_push * self.B.z)
        # Massless: only the spin is the rotor's own, the rest is counted in the body. Placed at
        # C, where it sits on the axle (any point would do without mass).
        self.rotor_L = me.RigidBody(
            "rotor_L", self.C, self.Rot_L, 0, (me.inertia(self.Rot_L, 0, J_m, 0), self.C)
        )
        self.rotor_R = me.RigidBody(
            "rotor_R", self.C, self.Rot_R, 0, (me.inertia(self.Rot_R, 0, J_m, 0), self.C)
        )
        self.bodies = (*self.bodies, self.rotor_L, self.rotor_R)

        self.g_vec = gravity_vector(self.N)
        self.gravity = (
            (self.G, m_B * self.g_vec),
            (self.C_L, m_W * self.g_vec),
            (self.C_R, m_W * self.g_vec),
        )
        a_y = self.A.y
        self.torques = (
            (self.Rot_L, T_L * a_y),
            (self.Rot_R, T_R * a_y),
            (self.W_L, Q_L * a_y),
            (self.W_R, Q_R * a_y),
            (self.B, -(T_L + T_R + Q_L + Q_R) * a_y + tau_yaw * self.A.z),
        )
        self.push = ((self.H, F_push * self.A.x),)

    def nonconservative(self) -> list[tuple[me.Point | me.ReferenceFrame, me.Vector]]:
        return [*self.torques, *self.push]

    def set_velocities(self, qdot_map: dict[sp.Expr, sp.Expr]) -> None:
        super().set_velocities(qdot_map)
        for rotor in (self.Rot_L, self.Rot_R):
            w = rotor.ang_vel_in(self.B)
            rotor.set_ang_vel(self.B, w.subs(qdot_map) if qdot_map else w)
        self.H.v2pt_theory(self.C, self.N, self.B)

    def _kinetic_energy_parts(self) -> dict[str, sp.Expr]:
        parts = super()._kinetic_energy_parts()
        parts["rotor spin"] = sum(
            J_m * rotor.ang_vel_in(self.N).dot(rotor.y) ** 2 / 2
            for rotor in (self.Rot_L, self.Rot_R)
        )
        return parts

    def potential_energy(self) -> sp.Expr:
        # Heights measured from the axle's plane above O: the plant's zero, kept on the slope.
        axle = R * self.N.z
        return -sum(
            mass * self.g_vec.dot(point.pos_from(self.O) - axle)
            for point, mass in ((self.G, m_B), (self.C_L, m_W), (self.C_R, m_W))
        )


@functools.lru_cache(maxsize=1)
def robot_kane() -> EquationsOfMotion:
    """Kane's equations ``M(phi) u_dot = f(psi, phi, u, loads)`` of the robot.

    The same reduction as ``derivation.kane`` (``KanesMethod`` with the rolling constraints as
    velocity constraints, the dependent speeds eliminated). ``energy`` depends on ``X, Y, psi,
    phi`` and the speeds; its kinetic parts are the plant's plus ``"rotor spin"``.
    """
    return dv._equations_of_motion(
        _RobotModel(), COORDINATES, (*ROBOT_PARAMETER_SYMBOLS, *LOAD_SYMBOLS)
    )


@functools.lru_cache(maxsize=1)
def robot_accelerations() -> sp.ImmutableMatrix:
    """``u_dot = M(phi)^-1 f`` from ``robot_kane()``, each element one fraction."""
    eom = robot_kane()
    return sp.ImmutableMatrix(eom.mass_matrix.LUsolve(eom.forcing).applyfunc(dv._tidy_ratio))


@functools.lru_cache(maxsize=1)
def robot_lagrange() -> LagrangeModel:
    """The independent cross-check: Lagrange's equations of the robot with multipliers, in all
    six coordinates, velocities left in ``q_dot`` (see ``derivation.lagrange``)."""
    return dv._lagrange_model(_RobotModel())


@functools.lru_cache(maxsize=1)
def robot_imu_expressions() -> tuple[tuple[sp.Expr, ...], tuple[sp.Expr, ...]]:
    """(gyro, specific force) at ``P``, in body axes, in plain symbols.

    Built from frames and points of its own: ``C`` moves at ``x_dot a_x`` (rolling forbids any
    sideways speed), and the acceleration of ``P`` is ``d/dt`` in ``N`` of ``C``'s velocity plus
    the second derivative in ``N`` of ``P - C``, fixed in ``B``.
    """
    psi_, phi_, xd = me.dynamicsymbols("psi phi x_dot")
    N = me.ReferenceFrame("N")
    A = N.orientnew("A", "Axis", (psi_, N.z))
    B = A.orientnew("B", "Axis", (phi_, A.y))
    offset = imu_x * B.x + imu_y * B.y + imu_z * B.z
    acceleration = (xd * A.x).dt(N) + offset.dt(N).dt(N)
    specific = acceleration - gravity_vector(N)
    omega = B.ang_vel_in(N)
    to_plain = dv._plain(
        [xd.diff(_t), psi_.diff(_t, 2), phi_.diff(_t, 2), xd, psi_.diff(_t), phi_.diff(_t)],
        [*ACCELERATIONS, *SPEEDS],
    )
    to_plain.update({psi_: psi, phi_: phi})

    def body_axes(v: me.Vector) -> tuple[sp.Expr, ...]:
        return tuple(trig_canonical(v.dot(b).xreplace(to_plain)) for b in (B.x, B.y, B.z))

    return body_axes(omega), body_axes(specific)


Speeds = tuple[float, float, float]
Accelerations = tuple[float, float, float]
Vector3 = tuple[float, float, float]


def _parameter_values(params: Mapping[str, float]) -> tuple[float, ...]:
    """The robot's parameters in ``ROBOT_PARAMETER_NAMES`` order; other names are ignored, so a
    larger table (the robot's with its electrical and sensor parameters) may be passed."""
    missing = [name for name in ROBOT_PARAMETER_NAMES if name not in params]
    if missing:
        raise KeyError(
            f"robot parameter(s) {missing} missing; needed: {list(ROBOT_PARAMETER_NAMES)}"
        )
    return tuple(float(params[name]) for name in ROBOT_PARAMETER_NAMES)


def _load_values(loads: Mapping[str, float]) -> tuple[float, ...]:
    """The loads in ``LOAD_NAMES`` order; a load not given is zero, an unknown name an error."""
    unknown = sorted(set(loads) - set(LOAD_NAMES))
    if unknown:
        raise KeyError(f"unknown load(s) {unknown}; valid: {list(LOAD_NAMES)}")
    return tuple(float(loads.get(name, 0.0)) for name in LOAD_NAMES)


#: ``(params, psi, phi, speeds, loads) -> (x_ddot, psi_ddot, phi_ddot)``: ``params`` holds
#: ``ROBOT_PARAMETER_NAMES`` (others are ignored), ``loads`` any of ``LOAD_NAMES`` (missing ones
#: are zero), ``speeds = (x_dot, psi_dot, phi_dot)``.
RobotAccelerations = Callable[
    [Mapping[str, float], float, float, Speeds, Mapping[str, float]], Accelerations
]


def _by_name(compiled: Callable[[], dv.LagrangeSolver], doc: str) -> RobotAccelerations:
    """A compiled model of the accelerations, which takes the parameters and loads as values
    in their symbols' order, called instead with them by name (:data:`RobotAccelerations`)."""

    def accelerations(
        params: Mapping[str, float],
        psi_value: float,
        phi_value: float,
        speeds: Speeds,
        loads: Mapping[str, float],
    ) -> Accelerations:
        return compiled()(
            _parameter_values(params), psi_value, phi_value, speeds, _load_values(loads)
        )

    accelerations.__doc__ = doc
    return accelerations


@functools.lru_cache(maxsize=1)
def _kane_numeric() -> dv.LagrangeSolver:
    args = (*ROBOT_PARAMETER_SYMBOLS, psi, phi, *SPEEDS, *LOAD_SYMBOLS)
    solve = sp.lambdify(args, robot_accelerations(), modules="numpy", cse=True)

    def kane(
        values: Sequence[float], angle: float, tilt: float, rates: Speeds, loads: Sequence[float]
    ) -> Accelerations:
        # lambdify returns the 3x1 matrix as an array of one column.
        x_ddot, psi_ddot, phi_ddot = solve(*values, angle, tilt, *rates, *loads)[:, 0]
        return float(x_ddot), float(psi_ddot), float(phi_ddot)

    return kane


@functools.lru_cache(maxsize=1)
def _lagrange_numeric() -> dv.LagrangeSolver:
    return dv.lagrange_solver(robot_lagrange(), ROBOT_PARAMETER_SYMBOLS, LOAD_SYMBOLS)


robot_kane_accelerations = _by_name(
    _kane_numeric,
    """``(x_ddot, psi_ddot, phi_ddot)`` of the Kane-derived robot equations, numerically
    (arguments: :data:`RobotAccelerations`).""",
)
robot_lagrange_accelerations = _by_name(
    _lagrange_numeric,
    """``(x_ddot, psi_ddot, phi_ddot)`` from Lagrange's equations with multipliers.

    The 9x9 system is solved numerically, as ``derivation.lagrange_accelerations`` does; ``X``,
    ``Y`` and the wheel angles are set to 0 (gravity is uniform, the discs and rotors are
    axisymmetric: any value gives the same accelerations). Arguments: :data:`RobotAccelerations`.
    """,
)


@functools.lru_cache(maxsize=1)
def _energy_numeric() -> Callable[..., float]:
    args = (*ROBOT_PARAMETER_SYMBOLS, *COORDINATES, *SPEEDS)
    return sp.lambdify(args, robot_kane().energy, modules="math")


def robot_energy(
    params: Mapping[str, float],
    X_value: float,
    Y_value: float,
    psi_value: float,
    phi_value: float,
    speeds: Speeds,
) -> float:
    """Kinetic (body, wheels, rotors) plus potential energy on the slope [J], see the module."""
    return float(
        _energy_numeric()(
            *_parameter_values(params), X_value, Y_value, psi_value, phi_value, *speeds
        )
    )


@functools.lru_cache(maxsize=1)
def _imu_numeric() -> Callable[..., list[list[float]]]:
    gyro, specific = robot_imu_expressions()
    args = (g, slope, slope_dir, psi, phi, *SPEEDS, *ACCELERATIONS, *IMU_SYMBOLS)
    return sp.lambdify(args, [list(gyro), list(specific)], modules="math")


def robot_imu(
    params: Mapping[str, float],
    phi_value: float,
    speeds: Speeds,
    accelerations: Accelerations,
    psi_value: float = 0.0,
    imu: Vector3 = (0.0, 0.0, 0.0),
) -> tuple[Vector3, Vector3]:
    """(gyro [rad/s], specific force [m/s^2]) in body axes at ``P = C + imu . (b_x, b_y, b_z)``.

    ``accelerations = (x_ddot, psi_ddot, phi_ddot)``, for instance from
    ``robot_kane_accelerations``; ``psi_value`` only matters on a slope (gravity's direction).
    """
    values = _parameter_values(params)
    by_name = dict(zip(ROBOT_PARAMETER_NAMES, values, strict=True))
    gyro, specific = _imu_numeric()(
        by_name["g"],
        by_name["slope"],
        by_name["slope_dir"],
        psi_value,
        phi_value,
        *speeds,
        *accelerations,
        *imu,
    )
    return (
        (float(gyro[0]), float(gyro[1]), float(gyro[2])),
        (float(specific[0]), float(specific[1]), float(specific[2])),
    )

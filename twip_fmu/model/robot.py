"""The robot as it is built: the TWIP driven by DC motors, on a slope, pushed, with sensors.

Pure and FMI-free, like ``physics`` (whose frames, coordinates and sign conventions it keeps), and
bundled into the motor FMU ``TWIP_motor``. ``twip_fmu.analysis.robot_derivation`` derives the same
equations with Kane's method and checks them against Lagrange's; the tests check this module
against both and against ``physics`` with every addition at zero.

Mechanics
---------
Per wheel a DC motor and gearbox, its stator fixed in the body, its output shaft the wheel. With
the wheel's speed relative to the body ``w_L = theta_dot_L - phi_dot`` (``w_R`` likewise), the
rotor turns relative to the body at ``n_g w_L``, so its absolute rate about the axle is
``phi_dot + n_g w_L``; it is axisymmetric with axial inertia ``J_m`` (its mass and diametral
inertia are part of the body's). Its kinetic energy adds constants to the mass matrix of
``physics``:

    M = [[m_t,          0,             m_d cos(phi) + c_0],
         [0,            J_0 + K s^2,   0                 ],
         [m_d c + c_0,  0,             J_3               ]]

    m_t = m_B + 3 m_W + 2 J_m n_g^2 / R^2      c_0 = 2 J_m n_g (1 - n_g) / R
    J_3 = m_B d^2 + I_3 + 2 J_m (1 - n_g)^2    J_0 = I_2 + m_W (3 L^2 + R^2/2) + 2 J_m n_g^2 L^2/R^2

and, with ``tau_L``, ``tau_R`` the net torques body -> wheel (motor ``n_g k_t i`` plus friction
``-(b_v w + tau_c tanh(w / omega_c))``), the slope ``alpha`` with downhill direction ``beta``
(``m_2 = m_B + 2 m_W``, ``gs = g sin(alpha)``, ``gc = g cos(alpha)``, ``p = psi - beta``), the push
``F`` at height ``h`` and the yaw torque ``tau_y``:

    f_x   = (tau_L + tau_R)/R + m_d s (phi_dot^2 + psi_dot^2) + F + m_2 gs cos(p)
    f_psi = L (tau_R - tau_L)/R - (2 K s c phi_dot + m_d s x_dot) psi_dot + tau_y
            - m_d gs s sin(p)
    f_phi = m_d gc s - (tau_L + tau_R) + K s c psi_dot^2 + F h c + m_d gs c cos(p)

Electrics (per motor): the applied voltage is the command clamped to the supply,
``v = clamp(v_cmd, -V_max, V_max)`` (the command is held over a step, so the clamp is exact); the
back-EMF is ``k_e n_g w``; with an inductance ``L_a > 0`` the current is a state,
``L_a i_dot = v - R_a i - k_e n_g w``; with ``L_a = 0`` it is ``(v - k_e n_g w) / R_a`` at every
instant and its state slot only carries that value.

Sensors (``imu``, ``encoders``): functions of the state and the accelerations, sampled by the FMU
at communication points. Noise comes from ``gaussian``, a counter-based generator: the sample
index and the channel determine the number, so a restored FMU state continues the same sequence.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from .physics import Parameters, solve_motion

#: Order of the robot's integrated state vector: the plant's eight, then the armature currents.
ROBOT_STATE_NAMES = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y", "i_L", "i_R")

RobotState = tuple[float, float, float, float, float, float, float, float, float, float]
#: ``(v_L, v_R, F_push, tau_yaw)``: the commanded voltages, the push and the yaw torque.
RobotInputs = tuple[float, float, float, float]


@dataclass(frozen=True)
class RobotParameters(Parameters):
    """The plant's parameters (Table 1 by default) with the motors and the environment.

    The motor defaults are assumed (Table 1 has none): a 24 V geared DC motor per wheel sized
    for a 15 kg robot; ``scenarios/params/table1_motor.ssv`` gives the reasoning and
    ``scenarios/params/nxtway_gs.ssv`` a published robot.
    """

    R_a: float = 0.5  #: armature resistance [ohm]
    L_a: float = 0.0  #: armature inductance [H]; 0: the current follows the voltage at once
    k_t: float = 0.05  #: torque constant [N.m/A]
    k_e: float = 0.05  #: back-EMF constant [V.s/rad]
    n_g: float = 30.0  #: gear ratio: rotor turns per wheel turn, both relative to the body
    J_m: float = 5e-5  #: rotor inertia about its axis [kg.m2]
    b_v: float = 0.02  #: viscous friction between body and wheel, at the wheel [N.m.s/rad]
    tau_c: float = 0.0  #: Coulomb friction between body and wheel, at the wheel [N.m]
    omega_c: float = 0.1  #: speed over which the Coulomb friction is smoothed (tanh) [rad/s]
    V_max: float = 24.0  #: supply voltage: commands saturate at +-V_max [V]
    slope: float = 0.0  #: inclination of the ground plane [rad]
    slope_dir: float = 0.0  #: downhill direction, from the initial heading, to the left [rad]
    h_push: float = 0.3  #: height of the push's point along the body axis above the axle [m]


#: Table 1's body with the assumed motor.
ROBOT_DEFAULTS = RobotParameters()


@dataclass(frozen=True)
class SensorParameters:
    """The IMU's mounting point, the sensors' biases and noise, the encoders' resolution."""

    imu_x: float = 0.0  #: IMU position along b_x from the axle centre [m]
    imu_y: float = 0.0  #: IMU position along b_y [m]
    imu_z: float = 0.2  #: IMU position along b_z [m]
    gyro_bias_x: float = 0.0  #: [rad/s]
    gyro_bias_y: float = 0.0  #: [rad/s]
    gyro_bias_z: float = 0.0  #: [rad/s]
    gyro_noise: float = 0.0  #: standard deviation per sample [rad/s]
    acc_bias_x: float = 0.0  #: [m/s2]
    acc_bias_y: float = 0.0  #: [m/s2]
    acc_bias_z: float = 0.0  #: [m/s2]
    acc_noise: float = 0.0  #: standard deviation per sample [m/s2]
    enc_cpr: int = 4096  #: encoder counts per wheel revolution relative to the body
    enc_bias: float = 0.0  #: added to the encoder angle before quantization [rad]
    enc_noise: float = 0.0  #: standard deviation per sample, before quantization [rad]
    seed: int = 1  #: seed of the noise


class RobotCoefficients(NamedTuple):
    """Parameter groups of the robot's equations, computed once per parameter set."""

    m_t: float  # m_B + 3 m_W + 2 J_m n_g^2 / R^2
    m_d: float  # m_B d
    c_0: float  # 2 J_m n_g (1 - n_g) / R: the rotors' part of the x/phi coupling
    J_3: float  # m_B d^2 + I_3 + 2 J_m (1 - n_g)^2
    K: float  # m_B d^2 + I_1 - I_2
    J_0: float  # I_2 + m_W (3 L^2 + R^2/2) + 2 J_m n_g^2 L^2 / R^2
    inv_R: float
    L: float
    L_R: float  # L / R
    m_2: float  # m_B + 2 m_W: the mass gravity pulls along the slope
    g_c: float  # g cos(slope)
    g_s: float  # g sin(slope)
    beta: float  # slope_dir
    h_push: float
    # The motor: torque per ampere at the wheel, back-EMF per wheel speed, and the rest.
    n_kt: float  # n_g k_t
    n_ke: float  # n_g k_e
    R_a: float
    L_a: float
    b_v: float
    tau_c: float
    omega_c: float
    V_max: float

    @classmethod
    def of(cls, p: RobotParameters) -> RobotCoefficients:
        m_d2 = p.m_B * p.d * p.d
        n = p.n_g
        rotor = 2.0 * p.J_m
        return cls(
            m_t=p.m_B + 3.0 * p.m_W + rotor * n * n / (p.R * p.R),
            m_d=p.m_B * p.d,
            c_0=rotor * n * (1.0 - n) / p.R,
            J_3=m_d2 + p.I_3 + rotor * (1.0 - n) * (1.0 - n),
            K=m_d2 + p.I_1 - p.I_2,
            J_0=p.I_2
            + p.m_W * (3.0 * p.L * p.L + 0.5 * p.R * p.R)
            + rotor * n * n * p.L * p.L / (p.R * p.R),
            inv_R=1.0 / p.R,
            L=p.L,
            L_R=p.L / p.R,
            m_2=p.m_B + 2.0 * p.m_W,
            g_c=p.g * math.cos(p.slope),
            g_s=p.g * math.sin(p.slope),
            beta=p.slope_dir,
            h_push=p.h_push,
            n_kt=n * p.k_t,
            n_ke=n * p.k_e,
            R_a=p.R_a,
            L_a=p.L_a,
            b_v=p.b_v,
            tau_c=p.tau_c,
            omega_c=p.omega_c,
            V_max=p.V_max,
        )


def applied_voltage(k: RobotCoefficients, command: float) -> float:
    """The command clamped to the supply ``+-V_max``."""
    v_max = k.V_max
    return v_max if command > v_max else -v_max if command < -v_max else command


def relative_speeds(k: RobotCoefficients, y: RobotState) -> tuple[float, float]:
    """``(w_L, w_R)``: each wheel's speed relative to the body [rad/s]."""
    x_dot, psi_dot, phi_dot = y[3], y[4], y[5]
    turn = k.L * psi_dot
    return (x_dot - turn) * k.inv_R - phi_dot, (x_dot + turn) * k.inv_R - phi_dot


def friction(k: RobotCoefficients, w: float) -> float:
    """Friction torque on a wheel turning at ``w`` relative to the body (reacting on it)."""
    q = -k.b_v * w
    if k.tau_c != 0.0:
        q -= k.tau_c * math.tanh(w / k.omega_c)
    return q


def currents(k: RobotCoefficients, y: RobotState, v_L: float, v_R: float) -> tuple[float, float]:
    """The armature currents at ``y`` for applied voltages ``v_L``, ``v_R``: the states with an
    inductance, the quasi-static ``(v - back-EMF) / R_a`` without."""
    if k.L_a > 0.0:
        return y[8], y[9]
    w_L, w_R = relative_speeds(k, y)
    return (v_L - k.n_ke * w_L) / k.R_a, (v_R - k.n_ke * w_R) / k.R_a


def held_derivatives(k: RobotCoefficients, u: RobotInputs) -> Callable[[RobotState], RobotState]:
    """``y -> dy/dt`` (order ``ROBOT_STATE_NAMES``) with the parameters and inputs held fixed."""
    v_L, v_R = applied_voltage(k, u[0]), applied_voltage(k, u[1])
    push, tau_yaw = u[2], u[3]
    m_t, m_d, c_0, J_3, K, J_0 = k.m_t, k.m_d, k.c_0, k.J_3, k.K, k.J_0
    inv_R, L, L_R, n_kt, n_ke, R_a, L_a = k.inv_R, k.L, k.L_R, k.n_kt, k.n_ke, k.R_a, k.L_a
    m_2g_s, m_dg_s, m_dg_c, h = k.m_2 * k.g_s, m_d * k.g_s, m_d * k.g_c, k.h_push
    beta = k.beta
    sloped = k.g_s != 0.0
    inductive = L_a > 0.0
    sin, cos = math.sin, math.cos

    def rhs(y: RobotState) -> RobotState:
        _, psi, phi, x_dot, psi_dot, phi_dot, _, _, i_L, i_R = y
        turn = L * psi_dot
        w_L = (x_dot - turn) * inv_R - phi_dot
        w_R = (x_dot + turn) * inv_R - phi_dot
        e_L, e_R = v_L - n_ke * w_L, v_R - n_ke * w_R
        if inductive:
            di_L, di_R = (e_L - R_a * i_L) / L_a, (e_R - R_a * i_R) / L_a
        else:
            i_L, i_R = e_L / R_a, e_R / R_a
            di_L = di_R = 0.0
        tau_L = n_kt * i_L + friction(k, w_L)
        tau_R = n_kt * i_R + friction(k, w_R)
        tau = tau_L + tau_R
        s, c = sin(phi), cos(phi)
        ks = K * s
        f_x = tau * inv_R + m_d * s * (phi_dot * phi_dot + psi_dot * psi_dot) + push
        f_psi = L_R * (tau_R - tau_L) - (2.0 * ks * c * phi_dot + m_d * s * x_dot) * psi_dot
        f_psi += tau_yaw
        f_phi = m_dg_c * s - tau + ks * c * psi_dot * psi_dot + push * h * c
        if sloped:
            p = psi - beta
            cp = cos(p)
            f_x += m_2g_s * cp
            f_psi -= m_dg_s * s * sin(p)
            f_phi += m_dg_s * c * cp
        x_ddot, psi_ddot, phi_ddot = solve_motion(
            m_t, J_3, m_d * c + c_0, J_0 + ks * s, f_x, f_psi, f_phi
        )
        return (
            x_dot,
            psi_dot,
            phi_dot,
            x_ddot,
            psi_ddot,
            phi_ddot,
            x_dot * cos(psi),
            x_dot * sin(psi),
            di_L,
            di_R,
        )

    return rhs


def derivatives(k: RobotCoefficients, y: RobotState, u: RobotInputs) -> RobotState:
    """``held_derivatives(k, u)(y)``."""
    return held_derivatives(k, u)(y)


def quasi_static(k: RobotCoefficients, y: RobotState, u: RobotInputs) -> RobotState:
    """``y`` with the current slots set to the currents (the states themselves with an
    inductance): what the FMU publishes."""
    if k.L_a > 0.0:
        return y
    i_L, i_R = currents(k, y, applied_voltage(k, u[0]), applied_voltage(k, u[1]))
    return (*y[:8], i_L, i_R)


class MotorOutputs(NamedTuple):
    v_app_L: float
    v_app_R: float
    i_L: float
    i_R: float
    tau_L: float  #: n_g k_t i_L: the motor's torque on its wheel (friction not included)
    tau_R: float
    P_el: float  #: electrical power into both motors, v_app i summed [W]


def motor_outputs(k: RobotCoefficients, y: RobotState, u: RobotInputs) -> MotorOutputs:
    v_L, v_R = applied_voltage(k, u[0]), applied_voltage(k, u[1])
    i_L, i_R = currents(k, y, v_L, v_R)
    return MotorOutputs(v_L, v_R, i_L, i_R, k.n_kt * i_L, k.n_kt * i_R, v_L * i_L + v_R * i_R)


def energy(k: RobotCoefficients, y: RobotState) -> float:
    """Mechanical energy [J]: kinetic (body, wheels, rotors) plus gravity on the slope, zero with
    the body's mass centre at axle height over the origin (``physics.energy`` on flat ground
    with ``J_m = 0``). The inductances' magnetic energy is ``magnetic_energy``."""
    _, psi, phi, x_dot, psi_dot, phi_dot, X, Y, _, _ = y
    s, c = math.sin(phi), math.cos(phi)
    kinetic = 0.5 * (
        k.m_t * x_dot * x_dot
        + 2.0 * (k.m_d * c + k.c_0) * x_dot * phi_dot
        + k.J_3 * phi_dot * phi_dot
        + (k.J_0 + k.K * s * s) * psi_dot * psi_dot
    )
    potential = k.m_d * k.g_c * c
    if k.g_s != 0.0:
        b = k.beta
        potential -= k.g_s * (
            k.m_2 * (X * math.cos(b) + Y * math.sin(b)) + k.m_d * s * math.cos(psi - b)
        )
    return kinetic + potential


def magnetic_energy(k: RobotCoefficients, y: RobotState) -> float:
    """``L_a (i_L^2 + i_R^2) / 2`` [J]."""
    return 0.5 * k.L_a * (y[8] * y[8] + y[9] * y[9])


def imu(
    k: RobotCoefficients, s: SensorParameters, y: RobotState, rates: RobotState
) -> tuple[float, float, float, float, float, float]:
    """Exact ``(gyro_x, gyro_y, gyro_z, acc_x, acc_y, acc_z)`` in body axes at the IMU, for the
    state ``y`` and its derivative ``rates`` (``derivatives``): the body's angular velocity, and
    the specific force ``a_P - g`` of the mounting point P (reads ``+g`` along b_z upright at
    rest on flat ground)."""
    psi, phi, x_dot, psi_dot, phi_dot = y[1], y[2], y[3], y[4], y[5]
    x_dd, psi_dd, phi_dd = rates[3], rates[4], rates[5]
    sn, cs = math.sin(phi), math.cos(phi)
    # The mounting point from C, in the yawed frame A (a_x forward, a_y left, a_z up).
    r_x = s.imu_x * cs + s.imu_z * sn
    r_y = s.imu_y
    r_z = -s.imu_x * sn + s.imu_z * cs
    # omega = (0, phi_dot, psi_dot), alpha = (-psi_dot phi_dot, phi_dd, psi_dd) in A.
    w_y, w_z = phi_dot, psi_dot
    al_x, al_y, al_z = -psi_dot * phi_dot, phi_dd, psi_dd
    # omega x r, then omega x (omega x r).
    v_x, v_y, v_z = w_y * r_z - w_z * r_y, w_z * r_x, -w_y * r_x
    cc_x, cc_y, cc_z = w_y * v_z - w_z * v_y, w_z * v_x, -w_y * v_x
    a_x = x_dd + al_y * r_z - al_z * r_y + cc_x
    a_y = x_dot * psi_dot + al_z * r_x - al_x * r_z + cc_y
    a_z = al_x * r_y - al_y * r_x + cc_z
    # Specific force: minus gravity, g (sin(a) cos(p), -sin(a) sin(p), -cos(a)) in A.
    p = psi - k.beta
    f_x = a_x - k.g_s * math.cos(p)
    f_y = a_y + k.g_s * math.sin(p)
    f_z = a_z + k.g_c
    return (
        -psi_dot * sn,
        phi_dot,
        psi_dot * cs,
        cs * f_x - sn * f_z,
        f_y,
        sn * f_x + cs * f_z,
    )


def encoder_angles(k: RobotCoefficients, y: RobotState) -> tuple[float, float]:
    """Exact ``(theta_L - phi, theta_R - phi)``: each wheel's angle relative to the body, zero
    at ``x = psi = phi = 0``."""
    x, psi, phi = y[0], y[1], y[2]
    turn = k.L * psi
    return (x - turn) * k.inv_R - phi, (x + turn) * k.inv_R - phi


def quantize(angle: float, cpr: int) -> int:
    """Encoder counts for ``angle`` [rad]: ``floor(angle cpr / (2 pi))``."""
    return math.floor(angle * cpr / (2.0 * math.pi))


# -- noise ------------------------------------------------------------------------------------

_M64 = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
#: Channels of the noise: one independent sequence each.
NOISE_CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "enc_L", "enc_R")


def _mix64(z: int) -> int:
    """SplitMix64's finalizer (Steele, Lea & Flood, OOPSLA 2014): a bijective 64-bit hash."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def gaussian(seed: int, sample: int, channel: int) -> float:
    """A standard normal number determined by ``(seed, sample, channel)`` alone.

    Counter-based (no hidden generator state): two uniforms in (0, 1] hashed from the counter,
    then Box-Muller. The same integer arithmetic in C gives the same numbers.
    """
    base = _mix64(seed & _M64)
    counter = (base + (sample * len(NOISE_CHANNELS) + channel) * 2 * _GOLDEN) & _M64
    u1 = ((_mix64(counter) >> 11) + 1) * 2.0**-53
    u2 = ((_mix64((counter + _GOLDEN) & _M64) >> 11) + 1) * 2.0**-53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


class SensorReadings(NamedTuple):
    gyro_x: float
    gyro_y: float
    gyro_z: float
    acc_x: float
    acc_y: float
    acc_z: float
    enc_L: int
    enc_R: int
    enc_angle_L: float
    enc_angle_R: float


def read_sensors(
    k: RobotCoefficients,
    s: SensorParameters,
    y: RobotState,
    u: RobotInputs,
    sample: int,
    *,
    resting: bool = False,
) -> SensorReadings:
    """The sensors' outputs at sample ``sample``: exact values plus bias plus noise (the noise of
    a channel whose standard deviation is 0 is not drawn, so noise off is exact). ``resting``:
    the body lies on the ground, unaccelerated."""
    rates = (0.0,) * 10 if resting else derivatives(k, y, u)
    exact = imu(k, s, y, rates)
    bias = (
        s.gyro_bias_x,
        s.gyro_bias_y,
        s.gyro_bias_z,
        s.acc_bias_x,
        s.acc_bias_y,
        s.acc_bias_z,
    )
    sigma = (s.gyro_noise,) * 3 + (s.acc_noise,) * 3
    g_x, g_y, g_z, a_x, a_y, a_z = (
        value + b + (sd * gaussian(s.seed, sample, ch) if sd != 0.0 else 0.0)
        for ch, (value, b, sd) in enumerate(zip(exact, bias, sigma, strict=True))
    )
    angles = encoder_angles(k, y)
    counts = [
        quantize(
            a
            + s.enc_bias
            + (s.enc_noise * gaussian(s.seed, sample, 6 + j) if s.enc_noise != 0.0 else 0.0),
            s.enc_cpr,
        )
        for j, a in enumerate(angles)
    ]
    unit = 2.0 * math.pi / s.enc_cpr
    return SensorReadings(
        g_x, g_y, g_z, a_x, a_y, a_z, counts[0], counts[1], counts[0] * unit, counts[1] * unit
    )

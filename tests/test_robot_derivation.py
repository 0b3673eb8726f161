"""The robot's derivation (issue 17) against itself, against the plant and against closed forms.

* Kane's method (``robot_kane``) and Lagrange's equations with multipliers (``robot_lagrange``)
  give the same accelerations at random states, parameters and loads;
* with every addition at zero the robot is the plant of ``derivation.kane``;
* the energy changes by exactly the loads' power (gravity on the slope in the energy);
* the module's closed-form statement of M and f is the derived one;
* the IMU's readings are the rotation of gravity at rest and the finite-difference kinematics of
  a moving body point.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict

import numpy as np
import pytest
import sympy as sp
from kane_form import assert_kane_form

from twip_fmu.analysis import derivation as dv
from twip_fmu.analysis import robot_derivation as rd
from twip_fmu.model.physics import TABLE1

Speeds = tuple[float, float, float]
Case = tuple[dict[str, float], float, float, Speeds, dict[str, float]]

N_RANDOM = 40


def _random_parameters(rng: np.random.Generator) -> dict[str, float]:
    """Table 1 scaled by 0.5..2 per value, with rotors, a push height and a slope of any kind."""
    params = {k: v * rng.uniform(0.5, 2.0) for k, v in asdict(TABLE1).items()}
    params.update(
        J_m=rng.uniform(1e-6, 1e-3),
        n_g=rng.uniform(1.0, 60.0),
        h_push=rng.uniform(-0.3, 0.8),
        slope=rng.uniform(0.0, 1.2),
        slope_dir=rng.uniform(-math.pi, math.pi),
    )
    return params


def _random_loads(rng: np.random.Generator) -> dict[str, float]:
    return {
        "T_L": rng.normal(0, 0.1),
        "T_R": rng.normal(0, 0.1),
        "Q_L": rng.normal(0, 1.0),
        "Q_R": rng.normal(0, 1.0),
        "F_push": rng.normal(0, 20.0),
        "tau_yaw": rng.normal(0, 2.0),
    }


def _random_cases(seed: int) -> Iterator[Case]:
    rng = np.random.default_rng(seed)
    for _ in range(N_RANDOM):
        params = _random_parameters(rng)
        psi = rng.uniform(-math.pi, math.pi)
        phi = rng.uniform(-1.4, 1.4)
        speeds = (rng.normal(0, 1.0), rng.normal(0, 2.0), rng.normal(0, 2.0))
        yield params, psi, phi, speeds, _random_loads(rng)


def _relative_error(actual: tuple[float, ...], expected: tuple[float, ...]) -> float:
    """Relative to the size of the whole vector, so a component near zero is not over-judged."""
    a, e = np.asarray(actual), np.asarray(expected)
    return float(np.max(np.abs(a - e))) / max(float(np.max(np.abs(e))), 1e-300)


def _zero(expr: sp.Expr) -> bool:
    return bool(dv.trig_canonical(expr) == 0)


# --- Kane against Lagrange ------------------------------------------------------------------


def test_kane_matches_lagrange_with_multipliers() -> None:
    worst = 0.0
    for params, psi, phi, speeds, loads in _random_cases(seed=17):
        kane = rd.robot_kane_accelerations(params, psi, phi, speeds, loads)
        lagrange = rd.robot_lagrange_accelerations(params, psi, phi, speeds, loads)
        worst = max(worst, _relative_error(kane, lagrange))
    assert worst <= 1e-11, worst


def test_kane_equations_are_in_the_stated_form() -> None:
    eom = rd.robot_kane()
    allowed = {
        *rd.ROBOT_PARAMETER_SYMBOLS,
        *rd.LOAD_SYMBOLS,
        rd.psi,
        dv.phi,
        *dv.SPEEDS,
        *dv.ACCELERATIONS,
    }
    assert_kane_form(eom, allowed, {*rd.ROBOT_PARAMETER_SYMBOLS, dv.phi})


# --- the closed-form statement of the module docstring --------------------------------------


def test_mass_matrix_and_forcing_are_the_stated_closed_form() -> None:
    m_B, m_W, L, R, I_1, I_2, I_3, g, d = dv.PARAMETER_SYMBOLS
    J_m, n_g, h, alpha, beta = rd.J_m, rd.n_g, rd.h_push, rd.slope, rd.slope_dir
    T_L, T_R, Q_L, Q_R, F, tau_yaw = rd.LOAD_SYMBOLS
    x_dot, psi_dot, phi_dot = dv.SPEEDS
    s, c, delta = sp.sin(dv.phi), sp.cos(dv.phi), rd.psi - beta
    sa, ca = sp.sin(alpha), sp.cos(alpha)
    K = m_B * d**2 + I_1 - I_2
    coupling = m_B * d * c + 2 * J_m * n_g * (1 - n_g) / R
    J = I_2 + m_W * (3 * L**2 + R**2 / 2) + 2 * J_m * n_g**2 * L**2 / R**2 + K * s**2
    mass = sp.Matrix(
        [
            [m_B + 3 * m_W + 2 * J_m * n_g**2 / R**2, 0, coupling],
            [0, J, 0],
            [coupling, 0, m_B * d**2 + I_3 + 2 * J_m * (1 - n_g) ** 2],
        ]
    )
    forcing = sp.Matrix(
        [
            (n_g * (T_L + T_R) + Q_L + Q_R) / R
            + m_B * d * s * (phi_dot**2 + psi_dot**2)
            + F
            + (m_B + 2 * m_W) * g * sa * sp.cos(delta),
            L * (n_g * (T_R - T_L) + Q_R - Q_L) / R
            - 2 * K * s * c * psi_dot * phi_dot
            - m_B * d * s * x_dot * psi_dot
            + tau_yaw
            - m_B * g * d * sa * s * sp.sin(delta),
            m_B * g * d * (ca * s + sa * c * sp.cos(delta))
            - n_g * (T_L + T_R)
            - (Q_L + Q_R)
            + K * s * c * psi_dot**2
            + F * h * c,
        ]
    )
    eom = rd.robot_kane()
    assert (eom.mass_matrix - mass).applyfunc(dv.trig_canonical) == sp.zeros(3, 3)
    assert (eom.forcing - forcing).applyfunc(dv.trig_canonical) == sp.zeros(3, 1)


def test_energy_is_the_stated_kinetic_and_potential_energy() -> None:
    m_B, m_W, L, R, *_, g, d = dv.PARAMETER_SYMBOLS
    alpha, beta = rd.slope, rd.slope_dir
    x_dot, psi_dot, phi_dot = dv.SPEEDS
    eom = rd.robot_kane()
    parts = dict(eom.kinetic_energy_parts)
    # The spec's rotor rate: Omega = phi_dot + n_g w, w = theta_dot - phi_dot, for each wheel.
    rotor = sum(
        rd.J_m / 2 * (phi_dot + rd.n_g * ((x_dot + sign * L * psi_dot) / R - phi_dot)) ** 2
        for sign in (-1, 1)
    )
    assert _zero(parts["rotor spin"] - rotor)
    potential = m_B * g * sp.cos(alpha) * d * sp.cos(dv.phi) - g * sp.sin(alpha) * (
        (m_B + 2 * m_W) * (rd.X * sp.cos(beta) + rd.Y * sp.sin(beta))
        + m_B * d * sp.sin(dv.phi) * sp.cos(rd.psi - beta)
    )
    assert _zero(eom.energy - sum(parts.values()) - potential)
    # The kinetic energy is the quadratic form of the mass matrix.
    gradient = sp.Matrix([sp.diff(eom.energy, u) for u in dv.SPEEDS])
    expected = eom.mass_matrix * sp.Matrix(dv.SPEEDS)
    assert (gradient - expected).applyfunc(dv.trig_canonical) == sp.zeros(3, 1)


# --- with every addition at zero, the robot is the plant ------------------------------------


_NO_ADDITIONS = {rd.J_m: 0, rd.slope: 0, rd.F_push: 0, rd.tau_yaw: 0}


def test_without_additions_the_equations_are_the_plants() -> None:
    robot, plant = rd.robot_kane(), dv.kane()
    wheel_torques = {
        dv.tau_L: rd.n_g * rd.T_L + rd.Q_L,
        dv.tau_R: rd.n_g * rd.T_R + rd.Q_R,
    }
    reduced_mass = robot.mass_matrix.xreplace(_NO_ADDITIONS)
    reduced_forcing = robot.forcing.xreplace(_NO_ADDITIONS)
    assert (reduced_mass - plant.mass_matrix).applyfunc(dv.trig_canonical) == sp.zeros(3, 3)
    difference = reduced_forcing - plant.forcing.xreplace(wheel_torques)
    assert difference.applyfunc(dv.trig_canonical) == sp.zeros(3, 1)
    assert _zero(robot.energy.xreplace(_NO_ADDITIONS) - plant.energy)


def test_without_additions_the_accelerations_are_the_plants() -> None:
    worst = 0.0
    for params, psi, phi, speeds, loads in _random_cases(seed=18):
        params.update(J_m=0.0, slope=0.0)
        loads.update(F_push=0.0, tau_yaw=0.0)
        n_g = params["n_g"]
        torques = (
            n_g * loads["T_L"] + loads["Q_L"],
            n_g * loads["T_R"] + loads["Q_R"],
        )
        plant = TABLE1.replace(**{k: params[k] for k in asdict(TABLE1)})
        expected = dv.kane_accelerations(plant, phi, speeds, torques)
        worst = max(
            worst,
            _relative_error(rd.robot_kane_accelerations(params, psi, phi, speeds, loads), expected),
        )
    assert worst <= 1e-12, worst


# --- energy balance -------------------------------------------------------------------------


def test_energy_changes_by_the_power_of_the_loads() -> None:
    """``dE/dt`` along the Kane accelerations is the loads' power, gravity on the slope in E."""
    energy = rd.robot_kane().energy
    x_dot, psi_dot, phi_dot = dv.SPEEDS
    # C moves along a_x at the forward speed, so X_dot = x_dot cos(psi), Y_dot = x_dot sin(psi).
    configuration_rate = (
        sp.diff(energy, rd.X) * x_dot * sp.cos(rd.psi)
        + sp.diff(energy, rd.Y) * x_dot * sp.sin(rd.psi)
        + sp.diff(energy, rd.psi) * psi_dot
        + sp.diff(energy, dv.phi) * phi_dot
    )
    args = (*rd.ROBOT_PARAMETER_SYMBOLS, *rd.COORDINATES, *dv.SPEEDS, *dv.ACCELERATIONS)
    rate = sp.lambdify(
        args,
        configuration_rate
        + sum(sp.diff(energy, u) * a for u, a in zip(dv.SPEEDS, dv.ACCELERATIONS, strict=True)),
        modules="math",
    )
    worst = 0.0
    rng = np.random.default_rng(19)
    for params, psi, phi, speeds, loads in _random_cases(seed=19):
        X, Y = rng.normal(0, 5.0, size=2)
        x_d, psi_d, phi_d = speeds
        accelerations = rd.robot_kane_accelerations(params, psi, phi, speeds, loads)
        values = [params[name] for name in rd.ROBOT_PARAMETER_NAMES]
        measured = rate(*values, X, Y, psi, phi, *speeds, *accelerations)
        # Wheel rates relative to the body from rolling; the push point's speed along a_x.
        w_L = (x_d - params["L"] * psi_d) / params["R"] - phi_d
        w_R = (x_d + params["L"] * psi_d) / params["R"] - phi_d
        push_speed = x_d + params["h_push"] * phi_d * math.cos(phi)
        n_g = params["n_g"]
        terms = (
            (n_g * loads["T_L"] + loads["Q_L"]) * w_L,
            (n_g * loads["T_R"] + loads["Q_R"]) * w_R,
            loads["F_push"] * push_speed,
            loads["tau_yaw"] * psi_d,
        )
        scale = max(abs(t) for t in terms) + abs(measured)
        worst = max(worst, abs(measured - sum(terms)) / scale)
    assert worst <= 1e-11, worst


def test_energy_front_end_is_the_symbolic_energy() -> None:
    rng = np.random.default_rng(20)
    params = _random_parameters(rng)
    X, Y, psi, phi = 1.5, -0.7, 0.4, 0.3
    speeds = (0.5, -0.2, 0.8)
    values = {s: params[s.name] for s in rd.ROBOT_PARAMETER_SYMBOLS}
    values.update({rd.X: X, rd.Y: Y, rd.psi: psi, dv.phi: phi})
    values.update(dict(zip(dv.SPEEDS, speeds, strict=True)))
    expected = float(rd.robot_kane().energy.evalf(subs=values))
    assert rd.robot_energy(params, X, Y, psi, phi, speeds) == pytest.approx(expected, rel=1e-12)


# --- IMU ------------------------------------------------------------------------------------


def _rotation(psi: float, phi: float) -> np.ndarray:
    """Columns: b_x, b_y, b_z in N components (yaw about n_z, then tilt about a_y)."""
    cz, sz, cy, sy = math.cos(psi), math.sin(psi), math.cos(phi), math.sin(phi)
    yaw = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    tilt = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return yaw @ tilt


def _gravity(params: dict[str, float]) -> np.ndarray:
    a, b, g = params["slope"], params["slope_dir"], params["g"]
    return g * np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), -math.cos(a)])


def test_accelerometer_reads_g_along_b_z_upright_at_rest_on_flat_ground() -> None:
    params = {**asdict(TABLE1), "J_m": 1e-5, "n_g": 20.0, "h_push": 0.3, "slope": 0.0}
    params["slope_dir"] = 0.0
    for psi, imu in ((0.0, (0.0, 0.0, 0.0)), (1.3, (0.05, -0.02, 0.3))):
        rest = rd.robot_kane_accelerations(params, psi, 0.0, (0.0, 0.0, 0.0), {})
        assert rest == (0.0, 0.0, 0.0)  # upright at rest is an equilibrium on flat ground
        gyro, specific = rd.robot_imu(params, 0.0, (0.0, 0.0, 0.0), rest, psi, imu=imu)
        assert gyro == (0.0, 0.0, 0.0)
        assert specific == pytest.approx((0.0, 0.0, params["g"]), abs=1e-15)


def test_accelerometer_at_rest_reads_gravity_rotated_into_body_axes() -> None:
    rng = np.random.default_rng(21)
    for _ in range(20):
        params = _random_parameters(rng)
        psi, phi = rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4)
        imu = (rng.normal(0, 0.1), rng.normal(0, 0.1), rng.normal(0, 0.3))
        _, specific = rd.robot_imu(params, phi, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), psi, imu=imu)
        expected = _rotation(psi, phi).T @ -_gravity(params)
        assert specific == pytest.approx(tuple(expected), abs=1e-12)
    # Tilted forward on flat ground: -g sin(phi) along b_x, g cos(phi) along b_z.
    flat = {**params, "slope": 0.0}
    _, specific = rd.robot_imu(flat, 0.4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.9)
    g = flat["g"]
    assert specific == pytest.approx((-g * math.sin(0.4), 0.0, g * math.cos(0.4)), abs=1e-12)


def test_gyro_reads_the_body_rates_in_body_axes() -> None:
    rng = np.random.default_rng(22)
    params = _random_parameters(rng)
    for _ in range(20):
        phi = rng.uniform(-1.4, 1.4)
        speeds = (rng.normal(), rng.normal(), rng.normal())
        gyro, _ = rd.robot_imu(params, phi, speeds, (0.0, 0.0, 0.0), 0.0)
        _, psi_dot, phi_dot = speeds
        expected = (-psi_dot * math.sin(phi), phi_dot, psi_dot * math.cos(phi))
        assert gyro == pytest.approx(expected, abs=1e-14)


def test_imu_is_the_finite_difference_kinematics_of_the_mounting_point() -> None:
    """A body driving a circle (constant speed and yaw rate) while pitching sinusoidally: C's
    path is known in closed form, so the mounting point's acceleration and the body's angular
    velocity follow from central differences of positions and rotation matrices."""
    params = {**_random_parameters(np.random.default_rng(23)), "slope": 0.3, "slope_dir": 0.7}
    v, w, amp, freq = 0.8, 0.6, 0.5, 1.7
    imu = np.array([0.04, -0.03, 0.25])

    def pose(t: float) -> tuple[np.ndarray, np.ndarray]:
        psi, phi = w * t, amp * math.sin(freq * t)
        centre = np.array([v / w * math.sin(w * t), v / w * (1 - math.cos(w * t)), 0.0])
        rotation = _rotation(psi, phi)
        return centre + rotation @ imu, rotation

    h = 1e-4
    for t in (0.3, 1.1, 2.9):
        (p_minus, r_minus), (p_0, r_0), (p_plus, r_plus) = (pose(t + k * h) for k in (-1, 0, 1))
        acceleration = (p_plus - 2 * p_0 + p_minus) / h**2
        omega_skew = r_0.T @ (r_plus - r_minus) / (2 * h)
        omega = np.array([omega_skew[2, 1], omega_skew[0, 2], omega_skew[1, 0]])
        phi = amp * math.sin(freq * t)
        speeds = (v, w, amp * freq * math.cos(freq * t))
        accelerations = (0.0, 0.0, -amp * freq**2 * math.sin(freq * t))
        gyro, specific = rd.robot_imu(
            params, phi, speeds, accelerations, w * t, imu=(imu[0], imu[1], imu[2])
        )
        assert gyro == pytest.approx(tuple(omega), abs=1e-7)
        expected = r_0.T @ (acceleration - _gravity(params))
        assert specific == pytest.approx(tuple(expected), abs=1e-5)


# --- the front ends' arguments --------------------------------------------------------------


def test_a_missing_parameter_or_unknown_load_is_named() -> None:
    params = _random_parameters(np.random.default_rng(24))
    del params["n_g"]
    with pytest.raises(KeyError, match="n_g"):
        rd.robot_kane_accelerations(params, 0.0, 0.0, (0.0, 0.0, 0.0), {})
    params["n_g"] = 10.0
    with pytest.raises(KeyError, match=r"T_l.*valid"):
        rd.robot_lagrange_accelerations(params, 0.0, 0.0, (0.0, 0.0, 0.0), {"T_l": 1.0})


# --- the hand-written numeric model ---------------------------------------------------------


def test_the_numeric_robot_model_is_the_derived_one() -> None:
    """``model.robot``'s accelerations, energy and IMU at random states, parameters and inputs,
    its motor loads rebuilt here from the spec: ``T = k_t i`` on the rotor with
    ``i = (v - k_e n_g w) / R_a`` (no inductance) or the current state (inductance), and the
    friction ``Q = -(b_v w + tau_c tanh(w / omega_c))`` on the wheel."""
    from twip_fmu.model import robot

    rng = np.random.default_rng(25)
    worst = {"accelerations": 0.0, "energy": 0.0, "imu": 0.0}
    for case, (params, psi, phi, speeds, _) in enumerate(_random_cases(seed=25)):
        motor = {
            "R_a": rng.uniform(0.2, 5.0),
            "L_a": 0.0 if case % 2 else rng.uniform(1e-4, 1e-2),
            "k_t": rng.uniform(0.01, 0.5),
            "k_e": rng.uniform(0.01, 0.5),
            "b_v": rng.uniform(0.0, 0.1),
            "tau_c": rng.uniform(0.0, 0.2),
            "omega_c": rng.uniform(0.05, 1.0),
            "V_max": rng.uniform(6.0, 24.0),
        }
        p = robot.RobotParameters(**params, **motor)
        k = robot.RobotCoefficients.of(p)
        X, Y = rng.normal(0, 3.0, size=2)
        currents = tuple(rng.normal(0, 2.0, size=2))
        y = (rng.normal(), psi, phi, *speeds, X, Y, *currents)
        u = (rng.normal(0, 15.0), rng.normal(0, 15.0), rng.normal(0, 20.0), rng.normal(0, 2.0))
        rates = robot.derivatives(k, y, u)

        loads = {"F_push": u[2], "tau_yaw": u[3]}
        for side, sign, v, i_state in (("L", -1, u[0], currents[0]), ("R", 1, u[1], currents[1])):
            w = (speeds[0] + sign * p.L * speeds[1]) / p.R - speeds[2]
            v_app = min(max(v, -p.V_max), p.V_max)
            i = i_state if p.L_a > 0 else (v_app - p.k_e * p.n_g * w) / p.R_a
            loads[f"T_{side}"] = p.k_t * i
            loads[f"Q_{side}"] = -(p.b_v * w + p.tau_c * math.tanh(w / p.omega_c))
        full = asdict(p)
        derived = rd.robot_kane_accelerations(full, psi, phi, speeds, loads)
        worst["accelerations"] = max(
            worst["accelerations"], _relative_error(tuple(rates[3:6]), derived)
        )
        e = rd.robot_energy(full, X, Y, psi, phi, speeds)
        worst["energy"] = max(worst["energy"], abs(robot.energy(k, y) - e) / max(abs(e), 1.0))

        mount = tuple(rng.normal(0, 0.2, size=3))
        sensors = robot.SensorParameters(imu_x=mount[0], imu_y=mount[1], imu_z=mount[2])
        hand = robot.imu(k, sensors, y, rates)
        gyro, specific = rd.robot_imu(full, phi, speeds, derived, psi, imu=mount)
        worst["imu"] = max(worst["imu"], _relative_error(hand, (*gyro, *specific)))
    assert max(worst.values()) <= 1e-12, worst

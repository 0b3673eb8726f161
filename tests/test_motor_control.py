"""The voltage LQR of the motor-driven robot, its sensor-based estimator, its controller FMU
``TWIP_motor_LQR`` and the shipped closed loop that balances the NXTway-GS from its sensors."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from harness import initialized_slave, refused

from twip_fmu.analysis.linearize import FULL_STATES
from twip_fmu.control.voltage_lqr import (
    NXT_SAMPLE_TIME,
    delayed,
    design_voltage_lqr,
    linearize_voltage,
    robot_parameters_from,
    zoh,
)
from twip_fmu.fmu.motor_controller import VoltageLaw, wheel_voltages
from twip_fmu.io.ssv import read_parameter_file
from twip_fmu.model.estimator import (
    EstimatorConstants,
    Sample,
    encoder_angle,
    start,
    update,
)
from twip_fmu.model.motor_controller_variables import MOTOR_CONTROLLER_VARIABLES
from twip_fmu.model.robot import (
    ROBOT_DEFAULTS,
    RobotCoefficients,
    RobotParameters,
    SensorParameters,
    derivatives,
    read_sensors,
)
from twip_fmu.model.robot_variables import ROBOT_VARIABLES
from twip_fmu.simulate.closed_loop import (
    CLOSED_LOOP_DIR,
    ClosedLoopScenarioError,
    load_any_closed_loop,
    load_closed_loop,
)
from twip_fmu.simulate.motor_loop import MotorLoopResult, MotorLoopScenario, run_motor_closed_loop

NXT_FILE = CLOSED_LOOP_DIR.parent / "params" / "nxtway_gs.ssv"
NXT_VALUES = dict(read_parameter_file(NXT_FILE, ROBOT_VARIABLES).values)
NXT = robot_parameters_from(NXT_VALUES)
SHIPPED = CLOSED_LOOP_DIR / "nxtway_balance.toml"


# ---------------------------------------------------------------------------------------------
# The linear model and the design


def _finite_differences(p: RobotParameters) -> tuple[np.ndarray, np.ndarray]:
    """A (6x6) and B (6x2) by central differences of ``robot.derivatives`` at upright rest."""
    k = RobotCoefficients.of(p)

    def f(y6: np.ndarray, v: np.ndarray) -> np.ndarray:
        y = (*y6.tolist(), 0.0, 0.0, 0.0, 0.0)
        return np.array(derivatives(k, y, (v[0], v[1], 0.0, 0.0))[:6])

    eps = 1e-6
    y0, v0 = np.zeros(6), np.zeros(2)
    A = np.column_stack(
        [(f(y0 + eps * e, v0) - f(y0 - eps * e, v0)) / (2 * eps) for e in np.eye(6)]
    )
    B = np.column_stack(
        [(f(y0, v0 + eps * e) - f(y0, v0 - eps * e)) / (2 * eps) for e in np.eye(2)]
    )
    return A, B


@pytest.mark.parametrize(
    "params",
    [NXT, ROBOT_DEFAULTS, ROBOT_DEFAULTS.replace(tau_c=0.05, omega_c=0.5, J_m=2e-4, b_v=0.1)],
    ids=["nxtway_gs", "table1_motor", "coulomb_and_rotor"],
)
def test_linearisation_matches_finite_differences_of_the_model(params: RobotParameters) -> None:
    model = linearize_voltage(params)
    A, B = _finite_differences(params)
    scale_A, scale_B = np.max(np.abs(A)), np.max(np.abs(B))
    assert np.max(np.abs(model.full.A - A)) < 1e-7 * scale_A
    assert np.max(np.abs(model.full.B - B)) < 1e-7 * scale_B
    # The back-EMF and friction are in A: the tilt rate damps the wheel against the body.
    assert model.full.A[FULL_STATES.index("x_dot"), FULL_STATES.index("phi_dot")] != 0.0
    assert model.unstable_rate > 0.0


def test_linearisation_refuses_what_it_does_not_cover() -> None:
    with pytest.raises(ValueError, match=r"L_a = 0\.001"):
        linearize_voltage(NXT.replace(L_a=0.001))
    with pytest.raises(ValueError, match=r"slope = 0\.1"):
        linearize_voltage(NXT.replace(slope=0.1))


@pytest.mark.parametrize("params, h", [(NXT, NXT_SAMPLE_TIME), (ROBOT_DEFAULTS, 1e-3)])
def test_design_is_stable_and_the_riccati_gain_is_the_limit_of_the_recursion(
    params: RobotParameters, h: float
) -> None:
    design = design_voltage_lqr(params, sample_time=h)
    assert np.max(np.abs(design.sampled_poles())) < 1.0
    # An independent method for the pitch gain: the Riccati difference equation, iterated.
    w = design.weights
    A, B = delayed(*zoh(design.model.pitch.A, design.model.pitch.B, h))
    Q, r = np.diag([w.x, w.phi, w.x_dot, w.phi_dot, 0.0]), w.v_sum
    P = Q.copy()
    for _ in range(200_000):
        K = np.linalg.solve(r + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        if np.max(np.abs(P_next - P)) <= 1e-12 * np.max(np.abs(P)):
            break
        P = P_next
    assert np.allclose(K.ravel(), design.K_pitch, rtol=1e-6, atol=1e-9)


def test_voltage_law_saturates_and_the_yaw_yields_first() -> None:
    law = VoltageLaw(-1.0, -50.0, -1.0, -1.0, 0.0, 10.0, 0.0, 0.0, 8.0)
    v_L, v_R, saturated = wheel_voltages(law, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0), (0.0, 0.0), (0, 0))
    assert saturated and v_L == v_R == 8.0  # the balance takes all, yaw gets nothing
    v_L, v_R, saturated = wheel_voltages(law, (0, 0.1, 0.01, 0, 0, 0), (0.0, 0.0), (0.0, 0.0))
    # v_sum = 0.5, v_diff = -1: inside the limit, exact.
    assert not saturated and (v_L, v_R) == pytest.approx((0.75, -0.25))


# ---------------------------------------------------------------------------------------------
# The estimator


def test_estimator_converges_to_a_resting_tilt_and_rejects_the_gyro_bias() -> None:
    """A body resting tilted with a biased gyro: the complementary filter's error decays as a
    critically damped second-order system of time constant tilt_time (module docstring), so
    after 15 tilt_time both the tilt and the bias are exact to far below the sensor noise."""
    k = RobotCoefficients.of(NXT)
    sensors = SensorParameters(gyro_bias_y=0.02, enc_cpr=360, imu_z=0.072)
    phi = 0.05
    y = (0.0, 0.0, phi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    c = EstimatorConstants(NXT.R, NXT.L, 360, 1.0, 0.02, 0.0)

    def sample() -> Sample:
        s = read_sensors(k, sensors, y, (0.0, 0.0, 0.0, 0.0), 0, resting=True)
        return Sample(s.gyro_y, s.gyro_z, s.acc_x, s.acc_z, s.enc_L, s.enc_R)

    e = start(c, sample())
    assert e.phi == pytest.approx(phi, abs=1e-12)  # at rest the accelerometer sees gravity only
    for _ in range(int(15.0 / 0.004)):
        e = update(c, e, sample(), 0.004)
    assert e.bias == pytest.approx(0.02, abs=1e-5)
    assert e.phi == pytest.approx(phi, abs=1e-6)
    assert e.phi_dot == pytest.approx(0.0, abs=1e-5)
    # x = R (encoder angle + phi): the wheel has not rolled, so within half a count.
    assert abs(e.x) <= NXT.R * math.pi / 360 + 1e-12
    assert update(c, e, sample(), 0.0) is e  # the same communication point again


def test_encoder_angle_is_the_middle_of_the_count() -> None:
    unit = 2 * math.pi / 360
    assert encoder_angle(0, 360) == pytest.approx(0.5 * unit)
    assert encoder_angle(-1, 360) == pytest.approx(-0.5 * unit)


# ---------------------------------------------------------------------------------------------
# The FMUs


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory, motor_fmu: Path) -> tuple[Path, Path]:
    from twip_fmu.build.motor_controller import build_motor_controller_fmu

    folder = tmp_path_factory.mktemp("motor_loop")
    design = design_voltage_lqr(NXT)
    return (
        motor_fmu,
        build_motor_controller_fmu(folder / "TWIP_motor_LQR.fmu", design, {"enc_cpr": 360}),
    )


def test_controller_fmu_validates(fmus: tuple[Path, Path]) -> None:
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmus[1])) == []
    md = read_model_description(str(fmus[1]))
    assert [v.name for v in md.modelVariables] == [v.name for v in MOTOR_CONTROLLER_VARIABLES]
    types = {v.name: v.type for v in md.modelVariables}
    assert types["enc_L"] == types["enc_R"] == types["enc_cpr"] == "Integer"
    starts = {v.name: v.start for v in md.modelVariables}
    assert float(starts["K_phi"]) == pytest.approx(design_voltage_lqr(NXT).gains["K_phi"])


def test_controller_state_round_trips_bit_for_bit(fmus: tuple[Path, Path], tmp_path: Path) -> None:
    from fmpy import extract, read_model_description

    folder = extract(str(fmus[1]), str(tmp_path / "c"))
    vr = {v.name: v.valueReference for v in read_model_description(folder).modelVariables}
    fmu = initialized_slave(folder, {vr["acc_z"]: 9.81, vr["acc_x"]: -0.3})
    try:
        real_out = [vr[n] for n in ("v_L", "v_R", "phi_est", "x_dot_est", "gyro_bias_est")]
        h = NXT_SAMPLE_TIME

        def steps(first: int, count: int) -> list[list[float]]:
            rows = []
            for k in range(first, first + count):
                t = k * h
                fmu.setReal(
                    [vr["gyro_y"], vr["gyro_z"], vr["acc_x"], vr["acc_z"]],
                    [0.1 * math.sin(7 * t), 0.01, -0.3 + 0.1 * math.cos(3 * t), 9.8],
                )
                fmu.setInteger([vr["enc_L"], vr["enc_R"]], [k // 3, k // 4])
                fmu.doStep(t, h)
                rows.append([*fmu.getReal(real_out), float(fmu.getBoolean([vr["saturated"]])[0])])
            return rows

        steps(0, 25)
        state = fmu.getFMUstate()
        data = fmu.serializeFMUstate(state)
        first = steps(25, 40)
        fmu.setFMUstate(state)
        assert steps(25, 40) == first
        fmu.setFMUstate(fmu.deSerializeFMUstate(data))
        assert steps(25, 40) == first
        fmu.freeFMUstate(state)
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# The shipped closed loop


@pytest.fixture(scope="module")
def shipped(fmus: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> MotorLoopResult:
    scenario = load_any_closed_loop(SHIPPED)
    assert isinstance(scenario, MotorLoopScenario)
    return run_motor_closed_loop(
        scenario, plant=fmus[0], controller=fmus[1], out_dir=tmp_path_factory.mktemp("out")
    )


def test_shipped_closed_loop_balances_the_nxtway_from_noisy_sensors(
    shipped: MotorLoopResult,
) -> None:
    s, r = shipped.scenario, shipped.result
    starts = s.plant_starts()
    # Noise on, a gyro bias, the NXT's 360-count encoders, a tilted start.
    assert starts["gyro_noise"] > 0 and starts["acc_noise"] > 0 and starts["gyro_bias_y"] > 0
    assert starts["enc_cpr"] == 360 and shipped.controller_starts["enc_cpr"] == 360
    assert math.radians(2) < r["phi"][0] < math.radians(6)
    assert np.ptp(r["gyro_y"][-100:] - r["phi_dot"][-100:]) > 0.02  # the noise is there
    assert shipped.fall_time is None
    t_s = shipped.settling_time()
    assert t_s is not None and t_s < 3.0
    after = r["time"] >= t_s
    assert np.max(np.abs(r["phi"][after])) < s.phi_band
    _, peak = shipped.peak_voltage()
    assert abs(peak) <= shipped.design.v_max
    assert abs(peak) < shipped.design.v_max or shipped.saturated_fraction() > 0
    assert abs(shipped.final_errors()["x - x_ref"]) < 0.03
    assert shipped.csv is not None and shipped.csv.is_file()
    assert shipped.png is not None and shipped.png.is_file()
    assert "peak voltage" in shipped.summary()


def test_estimate_stays_near_the_exact_states_on_the_recorded_run(
    shipped: MotorLoopResult,
) -> None:
    errors = shipped.estimate_errors()
    # rad: while the bias estimate converges (about 3 tilt_time) the tilt lags by up to 0.01.
    assert errors["phi"] < 0.015
    r = shipped.result
    late = r["time"][:-1] >= r["time"][-1] - 2.0  # the estimate of row k + 1 is of sample k
    assert np.max(np.abs(r["phi_est"][1:][late] - r["phi"][:-1][late])) < 0.005
    assert errors["x"] < 0.002  # m: a few encoder counts (1 count = 0.7 mm)
    assert errors["x_dot"] < 0.2  # m/s: one count in 4 ms is 0.09 m/s before the low-pass
    assert errors["phi_dot"] < 0.1  # rad/s: gyro noise (0.01 a sample) and the bias estimate
    bias = shipped.scenario.plant_starts()["gyro_bias_y"]
    assert r["gyro_bias_est"][-1] == pytest.approx(bias, rel=0.2)


def test_motor_scenario_is_refused_by_the_torque_loader_and_checked(tmp_path: Path) -> None:
    with pytest.raises(ClosedLoopScenarioError, match="load_any_closed_loop"):
        load_closed_loop(SHIPPED)
    bad = tmp_path / "bad.toml"
    text = refused(
        load_any_closed_loop,
        bad,
        'plant = "motor"\ntitle = "bad"\nstop_time = 1.0\nstep = 0.004\n'
        "[start]\ntau_L = 1.0\nphi = 3.0\n"
        "[controller]\nv_max = -1.0\nestimator = { tilt_time = 0.0 }\n",
        ClosedLoopScenarioError,
    )
    assert "'tau_L'" in text and "phi = 3.0" in text and "V_max = -1.0" in text
    assert "tilt_time = 0.0" in text
    bike = 'plant = "bike"\ntitle = "bad"\nstop_time = 1.0\nstep = 0.004\n'
    assert "'torque', 'motor'" in refused(load_any_closed_loop, bad, bike, ClosedLoopScenarioError)
    assert dataclasses.is_dataclass(load_any_closed_loop(CLOSED_LOOP_DIR / "balance_recovery.toml"))

"""The motor FMU (TWIP_motor, pythonfmu) through fmpy: validation, the torque FMU as its special
case, the sensors and their noise across reset and FMU states, Integer variables, bad values."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, simulate_fmu
from fmpy.validation import validate_fmu
from harness import FMI2_DISCARD, Logged

from twip_fmu.model.robot import ROBOT_DEFAULTS
from twip_fmu.model.robot_variables import ROBOT_VR

VR = ROBOT_VR


@pytest.fixture(scope="module")
def motor_unzipped(motor_fmu: Path, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    folder = Path(extract(str(motor_fmu), str(tmp_path_factory.mktemp("motor_unzipped"))))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


class Motor(Logged):
    def real(self, *names: str) -> list[float]:
        return list(self.fmu.getReal([VR[n] for n in names]))

    def integer(self, *names: str) -> list[int]:
        return list(self.fmu.getInteger([VR[n] for n in names]))

    def set(self, **values: float) -> None:
        self.fmu.setReal([VR[n] for n in values], list(values.values()))

    def run(self, steps: int, h: float = 1e-3, t0: float = 0.0) -> list[list[float]]:
        rows = []
        for i in range(steps):
            self.fmu.doStep(t0 + i * h, h)
            rows.append(self.real("phi", "gyro_y", "acc_x", "acc_z", "enc_angle_L"))
        return rows


def test_validates(motor_fmu: Path) -> None:
    assert validate_fmu(str(motor_fmu)) == []


def test_is_the_torque_fmu_with_every_addition_at_zero(motor_fmu: Path, fmu_path: Path) -> None:
    """No rotor inertia, friction or back-EMF: each motor gives the constant torque
    n_g k_t v / R_a, and the run equals the torque FMU's under that torque."""
    p = ROBOT_DEFAULTS
    v_L, v_R = 2.0, 3.0
    motor = simulate_fmu(
        str(motor_fmu),
        stop_time=1.5,
        output_interval=1e-3,
        start_values={"J_m": 0.0, "b_v": 0.0, "k_e": 0.0, "phi": 0.02, "v_L": v_L, "v_R": v_R},
        output=["x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y", "E", "tau_L"],
    )
    gain = p.n_g * p.k_t / p.R_a
    plant = simulate_fmu(
        str(fmu_path),
        stop_time=1.5,
        output_interval=1e-3,
        start_values={"phi": 0.02, "tau_L": gain * v_L, "tau_R": gain * v_R},
        output=["x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y", "E"],
    )
    assert np.all(motor["tau_L"] == pytest.approx(gain * v_L, rel=1e-15))
    for name in plant.dtype.names:
        ref = plant[name]
        assert np.max(np.abs(motor[name] - ref) / (1.0 + np.abs(ref))) < 1e-8, name


def test_sensors_noise_repeats_after_reset_and_across_fmu_states(motor_unzipped: Path) -> None:
    m = Motor(motor_unzipped)
    m.fmu.setupExperiment(startTime=0.0)
    m.fmu.enterInitializationMode()
    m.set(gyro_noise=0.02, acc_noise=0.1, enc_noise=0.01, phi=0.01, v_L=0.5, v_R=0.5)
    m.fmu.setInteger([VR["seed"], VR["enc_cpr"]], [99, 720])
    m.fmu.exitInitializationMode()
    first = m.run(50)
    state = m.fmu.getFMUstate()
    blob = m.fmu.serializeFMUstate(state)
    after = m.run(50, t0=0.05)
    m.fmu.setFMUstate(state)
    assert m.run(50, t0=0.05) == after
    m.fmu.setFMUstate(m.fmu.deSerializeFMUstate(blob))
    assert m.run(50, t0=0.05) == after
    m.fmu.reset()
    m.fmu.setupExperiment(startTime=0.0)
    m.fmu.enterInitializationMode()
    m.set(gyro_noise=0.02, acc_noise=0.1, enc_noise=0.01, phi=0.01, v_L=0.5, v_R=0.5)
    m.fmu.setInteger([VR["seed"], VR["enc_cpr"]], [99, 720])
    m.fmu.exitInitializationMode()
    assert m.run(50) == first
    assert m.errors() == []
    m.fmu.terminate()
    m.fmu.freeInstance()


def _noisy_run(unzipped: Path, seed: int, noise: float) -> np.ndarray:
    m = Motor(unzipped)
    m.fmu.setupExperiment(startTime=0.0)
    m.fmu.enterInitializationMode()
    m.set(gyro_noise=noise, gyro_bias_y=0.01)
    m.fmu.setInteger([VR["seed"]], [seed])
    m.fmu.exitInitializationMode()
    # Upright at rest with no input is an equilibrium: the gyro shows its bias and noise only.
    rows = [m.real("gyro_y")[0]]
    for i in range(3000):
        m.fmu.doStep(i * 1e-3, 1e-3)
        rows.append(m.real("gyro_y")[0])
    m.fmu.terminate()
    m.fmu.freeInstance()
    return np.array(rows)


def test_noise_statistics_through_the_fmu(motor_unzipped: Path) -> None:
    sigma = 0.003
    a = _noisy_run(motor_unzipped, 5, sigma)
    n = a.size
    assert abs(a.mean() - 0.01) < 4 * sigma / math.sqrt(n)
    assert abs(a.std() - sigma) < 4 * sigma / math.sqrt(2 * n)
    assert np.array_equal(a, _noisy_run(motor_unzipped, 5, sigma))
    assert not np.array_equal(a, _noisy_run(motor_unzipped, 6, sigma))
    assert np.all(_noisy_run(motor_unzipped, 5, 0.0) == 0.01)  # noise off: exact


def test_encoders_are_integers_that_follow_the_wheels(motor_unzipped: Path) -> None:
    m = Motor(motor_unzipped)
    m.initialize()
    m.set(v_L=3.0, v_R=1.0)
    for i in range(300):
        m.fmu.doStep(i * 1e-3, 1e-3)
        enc_L, enc_R = m.integer("enc_L", "enc_R")
        theta_L, theta_R, phi = m.real("theta_L", "theta_R", "phi")
        cpr = 4096
        assert enc_L == math.floor((theta_L - phi) * cpr / (2 * math.pi))
        assert enc_R == math.floor((theta_R - phi) * cpr / (2 * math.pi))
    assert enc_L > enc_R > 0
    m.fmu.terminate()
    m.fmu.freeInstance()


def test_an_encoder_count_beyond_a_c_int_is_an_error_not_a_crash(motor_unzipped: Path) -> None:
    """enc_bias = 1e300 rad is a valid bias, but the counts it gives have no fmi2Integer: the
    read logs an error naming the encoder (pythonfmu gives getInteger no error status) and
    reads 0, as the native FMU refuses it; the instance stays usable (found by
    tests/test_fuzz_motor.py: pythonfmu failed converting the count)."""
    m = Motor(motor_unzipped)
    m.set(enc_bias=1e300)
    m.initialize()
    assert m.integer("enc_L", "enc_R", "enc_cpr") == [0, 0, 4096]
    errors = " ".join(m.errors())
    assert "getInteger: enc_L = " in errors and "is not a 32-bit integer" in errors
    assert "enc_R" in errors
    m.fmu.doStep(0.0, 1e-3)
    assert all(math.isfinite(v) for v in m.real("phi", "theta_L"))
    m.fmu.freeInstance()


def test_bad_values_are_refused_with_the_name_and_range(motor_unzipped: Path) -> None:
    """pythonfmu gives setReal no error status: the value is not applied, the error is logged
    and the instance's next doStep is discarded (the torque FMU's contract)."""
    m = Motor(motor_unzipped)
    m.set(R_a=0.0)
    m.fmu.setInteger([VR["enc_cpr"]], [0])
    m.fmu.setReal([VR["enc_cpr"]], [360.0])
    m.set(slope=2.0)
    assert m.real("R_a", "slope") == [ROBOT_DEFAULTS.R_a, ROBOT_DEFAULTS.slope]
    assert m.integer("enc_cpr") == [4096]
    m.initialize()
    assert m.step_status(0.0, 1e-3) == FMI2_DISCARD
    errors = " ".join(m.errors())
    assert "R_a = 0.0" in errors and "0 < R_a" in errors
    assert "enc_cpr = 0" in errors and "(an integer)" in errors
    assert "not a Real variable" in errors
    assert "slope = 2.0" in errors
    m.fmu.freeInstance()


def test_the_fall_and_the_sensors_at_rest_on_the_ground(motor_unzipped: Path) -> None:
    m = Motor(motor_unzipped)
    m.initialize()
    m.set(v_L=-2.0, v_R=-2.0)  # driving backwards tips the body forward
    t = 0.0
    while not m.fmu.getBoolean([VR["fallen"]])[0] and t < 5.0:
        m.fmu.doStep(t, 1e-2)
        t += 1e-2
    assert m.fmu.getBoolean([VR["fallen"]])[0]
    phi, acc_x, acc_z, phi_dot = m.real("phi", "acc_x", "acc_z", "phi_dot")
    assert abs(phi) == math.pi / 2 and phi_dot == 0.0
    g = ROBOT_DEFAULTS.g
    assert acc_x == pytest.approx(-math.copysign(g, phi), rel=1e-12)
    assert abs(acc_z) < 1e-12
    m.fmu.terminate()
    m.fmu.freeInstance()


def test_the_motor_ssp_runs_in_libcosim_as_in_fmpy(motor_fmu: Path, tmp_path: Path) -> None:
    """The motor FMU's SSP package with the NXTway-GS set bound: libcosim applies the set and
    steps the FMU as fmpy does with the same values, to the solver's tolerance (libcosim sets the
    voltages after initialization, fmpy before: the initial current differs, and with it the
    solver's first step size)."""
    from twip_fmu.build.ssp import build_ssp
    from twip_fmu.io.shipped import examples_dir
    from twip_fmu.io.ssv import read_ssv
    from twip_fmu.model.robot_variables import ROBOT_BY_NAME, ROBOT_VARIABLES
    from twip_fmu.simulate.importers import Run, run_libcosim

    nxt = examples_dir() / "params" / "nxtway_gs.ssv"
    ssp = build_ssp(motor_fmu, tmp_path / "TWIP_motor.ssp", nxt)
    outputs = ("x", "phi", "i_L", "gyro_y", "acc_x")
    run = Run(0.3, starts={"phi": 0.02}, inputs={"v_L": 1.0, "v_R": 1.0}, table=ROBOT_BY_NAME)
    cosim = run_libcosim(ssp, run, outputs, ROBOT_VR)
    values = read_ssv(nxt, ROBOT_VARIABLES)
    ref = simulate_fmu(
        str(motor_fmu),
        stop_time=0.3,
        step_size=1e-3,
        output_interval=1e-3,
        start_values={**values, "phi": 0.02, "v_L": 1.0, "v_R": 1.0},
        output=list(outputs),
    )
    for name in outputs:
        ref_values = ref[name][1:]
        assert np.max(np.abs(cosim[name] - ref_values) / (1 + np.abs(ref_values))) < 1e-8, name
    assert ref["i_L"][1] > 0.0  # the NXT motor draws current: the set and the inputs applied


@pytest.mark.parametrize(
    ("tolerance", "said"), [(1e-20, "is below 1e-14"), (2.0, "ignored"), (1e-6, None)]
)
def test_the_tolerance_rule_is_the_torque_fmus(
    motor_unzipped: Path, tolerance: float, said: str | None
) -> None:
    m = Motor(motor_unzipped)
    m.initialize(tolerance=tolerance)
    m.set(v_L=1.0, v_R=1.0)
    assert m.step_status(0.0, 0.01) == 0
    warnings = [text for status, text in m.messages if status == 1]
    if said is None:
        assert warnings == []
    else:
        assert len(warnings) == 1 and said in warnings[0] and repr(tolerance) in warnings[0]
    m.fmu.terminate()
    m.fmu.freeInstance()


@pytest.mark.parametrize("which", ["motor", "torque"])
def test_an_overflow_beside_a_vanishing_parameter_is_an_error_not_a_crash(
    which: str, motor_unzipped: Path, unzipped: Path
) -> None:
    """d = 1e308 overflows the equations while V_max (or g) = 5e-324 is so small that its ratio
    to its default underflows to 0: naming the extreme values divided by that 0 and pythonfmu
    turned the exception into fmi2Fatal, then crashed the host (found by fuzzing)."""
    from harness import VR as TORQUE_VR

    folder, vr, tiny = (
        (motor_unzipped, VR, "V_max") if which == "motor" else (unzipped, TORQUE_VR, "g")
    )
    m = Logged(folder, which)
    m.fmu.setupExperiment(startTime=0.0)
    m.fmu.enterInitializationMode()
    m.fmu.setReal([vr["d"], vr[tiny]], [1e308, 5e-324])
    # Not fmi2Fatal (4): the instance is marked failed, as for any rejected value.
    assert m.status(m.fmu.exitInitializationMode) == 0
    assert m.step_status(0.0, 1e-3) == FMI2_DISCARD
    errors = " ".join(m.errors())
    assert "d = 1e+308" in errors and f"{tiny} = 5e-324" in errors
    m.fmu.freeInstance()

"""The native motor FMU (TWIP_motor_native): fmpy validation, the noise generator bit for bit with
Python's, Co-Simulation against the pythonfmu TWIP_motor (slope, push, friction, inductance,
sensors with noise), Model Exchange through fmpy against Co-Simulation, Integer variables and bad
values, FMU state get/set/serialize (continuing the noise), a C host with no Python, valgrind."""

from __future__ import annotations

import ctypes
import math
import random
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from harness import FMI2_DISCARD, FMI2_ERROR, FMI2_OK, Logged, compile_c_host, fnv1a

from twip_fmu.build.native.build import C_DIR, CFLAGS
from twip_fmu.model.robot import (
    NOISE_CHANNELS,
    ROBOT_DEFAULTS,
    RobotCoefficients,
    SensorParameters,
    gaussian,
    read_sensors,
)
from twip_fmu.model.robot_variables import ROBOT_BY_NAME, ROBOT_VARIABLES, ROBOT_VR

VR = ROBOT_VR
REAL_OUTPUTS = [v.name for v in ROBOT_VARIABLES if v.causality == "output" and v.type == "Real"]
INTEGER_OUTPUTS = ["enc_L", "enc_R"]
STATES = ["x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y", "i_L", "i_R"]


@pytest.fixture(scope="module")
def native_motor(native_motor_fmu: Path) -> Path:
    return native_motor_fmu


@pytest.fixture(scope="module")
def python_motor(motor_fmu: Path) -> Path:
    return motor_fmu


def _unzip(fmu: Path, tmp: pytest.TempPathFactory, name: str):  # type: ignore[no-untyped-def]
    folder = Path(extract(str(fmu), str(tmp.mktemp(name))))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def native_unzipped(native_motor: Path, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    yield from _unzip(native_motor, tmp_path_factory, "native_motor_unzipped")


@pytest.fixture(scope="module")
def python_unzipped(python_motor: Path, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    yield from _unzip(python_motor, tmp_path_factory, "python_motor_unzipped")


class Motor(Logged):
    def real(self, *names: str) -> list[float]:
        return list(self.fmu.getReal([VR[n] for n in names]))

    def integer(self, *names: str) -> list[int]:
        return list(self.fmu.getInteger([VR[n] for n in names]))

    def starts(self, values: dict[str, float]) -> None:
        for name, value in values.items():
            if ROBOT_BY_NAME[name].type == "Integer":
                self.fmu.setInteger([VR[name]], [int(value)])
            else:
                self.fmu.setReal([VR[name]], [value])


def test_validates(native_motor: Path) -> None:
    assert validate_fmu(str(native_motor)) == []
    md = read_model_description(str(native_motor))
    assert md.coSimulation.modelIdentifier == md.modelExchange.modelIdentifier
    assert md.numberOfEventIndicators == 1
    by_name = {v.name: v for v in md.modelVariables}
    for var in ROBOT_VARIABLES:  # the Python FMU's table, value reference for value reference
        assert by_name[var.name].valueReference == VR[var.name]
        assert by_name[var.name].type == var.type
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in STATES]


# -- the noise, bit for bit ------------------------------------------------------------------


@pytest.fixture(scope="module")
def sensors_library(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    """c/twip_sensors.c alone, compiled as the FMU compiles it, its functions exported."""
    out = tmp_path_factory.mktemp("sensors") / "sensors.so"
    command = ["gcc", *CFLAGS, "-fPIC", "-shared", "-o", str(out), str(C_DIR / "twip_sensors.c")]
    subprocess.run([*command, "-lm"], check=True, timeout=120)
    lib = ctypes.CDLL(str(out))
    lib.twip_gaussian.restype = ctypes.c_double
    lib.twip_gaussian.argtypes = [ctypes.c_int64, ctypes.c_uint64, ctypes.c_uint64]
    return lib


def test_gaussian_is_pythons_bit_for_bit(sensors_library: ctypes.CDLL) -> None:
    rng = random.Random(17)
    seeds = [0, 1, -1, 2**31 - 1, -(2**31), *(rng.randint(-(2**31), 2**31 - 1) for _ in range(20))]
    samples = [0, 1, 2, 10**6, 2**40, *(rng.randrange(2**32) for _ in range(20))]
    count = 0
    for seed in seeds:
        for sample in samples:
            for channel in range(len(NOISE_CHANNELS)):
                c = sensors_library.twip_gaussian(seed, sample, channel)
                assert c == gaussian(seed, sample, channel), (seed, sample, channel)
                count += 1
    assert count == len(seeds) * len(samples) * 8


class _SensorParameters(ctypes.Structure):
    _fields_ = [
        ("bias", ctypes.c_double * 6),
        ("sigma", ctypes.c_double * 6),
        ("enc_bias", ctypes.c_double),
        ("enc_noise", ctypes.c_double),
        ("enc_cpr", ctypes.c_double),
        ("seed", ctypes.c_int64),
    ]


def test_read_sensors_composition_is_pythons(sensors_library: ctypes.CDLL) -> None:
    """Bias, noise and quantization on given exact values: the C composition equals
    robot.read_sensors operation for operation (the exact values come from the same state)."""
    from twip_fmu.model.robot import encoder_angles, imu

    rng = random.Random(3)
    k = RobotCoefficients.of(ROBOT_DEFAULTS)
    for trial in range(200):
        s = SensorParameters(
            gyro_bias_x=rng.uniform(-0.1, 0.1),
            gyro_bias_z=rng.uniform(-0.1, 0.1),
            gyro_noise=rng.choice([0.0, 0.01]),
            acc_bias_y=rng.uniform(-0.5, 0.5),
            acc_noise=rng.choice([0.0, 0.3]),
            enc_cpr=rng.choice([1, 360, 4096]),
            enc_bias=rng.uniform(-0.01, 0.01),
            enc_noise=rng.choice([0.0, 0.002]),
            seed=rng.randint(-(2**31), 2**31 - 1),
        )
        y = tuple(rng.uniform(-1, 1) for _ in range(10))
        sample = rng.randrange(10**6)
        python = read_sensors(k, s, y, (1.0, -2.0, 0.5, 0.1), sample, resting=True)  # type: ignore[arg-type]
        exact = imu(k, s, y, (0.0,) * 10)  # type: ignore[arg-type]
        angles = encoder_angles(k, y)  # type: ignore[arg-type]
        p = _SensorParameters(
            (ctypes.c_double * 6)(s.gyro_bias_x, s.gyro_bias_y, s.gyro_bias_z, s.acc_bias_x,
                                  s.acc_bias_y, s.acc_bias_z),
            (ctypes.c_double * 6)(*([s.gyro_noise] * 3 + [s.acc_noise] * 3)),
            s.enc_bias, s.enc_noise, float(s.enc_cpr), s.seed,
        )  # fmt: skip
        out = (ctypes.c_double * 10)()
        sensors_library.twip_read_sensors(
            ctypes.byref(p),
            (ctypes.c_double * 6)(*exact),
            (ctypes.c_double * 2)(*angles),
            ctypes.c_uint64(sample),
            1,
            out,
        )
        assert list(out) == [float(v) for v in python], trial


# -- Co-Simulation against the Python FMU ----------------------------------------------------

#: Driven runs: start values, and the inputs as functions of the step index.
CS_CASES = {
    "flat, quasi-static": ({"phi": 0.05}, False),
    "slope, push, Coulomb friction": (
        {"phi": 0.02, "slope": 0.1, "slope_dir": 0.7, "tau_c": 0.05, "omega_c": 0.2,
         "h_push": 0.25},
        False,
    ),
    "inductance, slope across": (
        {"phi": -0.03, "L_a": 2e-3, "i_L": 0.5, "slope": 0.05, "slope_dir": 1.5708},
        False,
    ),
    "sensors with noise and bias": (
        {"phi": 0.04, "gyro_noise": 0.01, "acc_noise": 0.2, "enc_noise": 0.003,
         "gyro_bias_y": 0.02, "acc_bias_x": -0.1, "enc_bias": 0.001, "enc_cpr": 720,
         "seed": 12345, "imu_x": 0.02, "imu_z": 0.3},
        False,
    ),
    "voltage saturates, the fall": ({"phi": 0.3, "V_max": 3.0, "L_a": 1e-3}, True),
}  # fmt: skip


def _inputs(i: int, t: float, saturating: bool) -> dict[str, float]:
    scale = 10.0 if saturating else 1.0
    return {
        "v_L": scale * (2.0 * math.sin(7.0 * t) + (0.5 if i % 20 < 10 else -0.5)),
        "v_R": scale * 1.5 * math.cos(5.0 * t),
        "F_push": 4.0 if 30 <= i < 40 else 0.0,
        "tau_yaw": 0.3 if i >= 50 else 0.0,
    }


def _cs_run(unzipped: Path, starts: dict[str, float], saturating: bool, steps: int, h: float):  # type: ignore[no-untyped-def]
    m = Motor(unzipped)
    m.fmu.setupExperiment(tolerance=None, startTime=0.0)
    m.fmu.enterInitializationMode()
    m.starts(starts)
    m.fmu.exitInitializationMode()
    reals = [VR[n] for n in REAL_OUTPUTS]
    ints = [VR[n] for n in INTEGER_OUTPUTS]
    rows = [list(m.fmu.getReal(reals))]
    counts = [list(m.fmu.getInteger(ints))]
    fallen = []
    for i in range(steps):
        t = i * h
        inputs = _inputs(i, t, saturating)
        m.fmu.setReal([VR[n] for n in inputs], list(inputs.values()))
        m.fmu.doStep(t, h)
        rows.append(list(m.fmu.getReal(reals)))
        counts.append(list(m.fmu.getInteger(ints)))
        fallen.append(m.fmu.getBoolean([VR["fallen"]])[0])
    assert m.errors() == []
    return np.array(rows), np.array(counts), fallen


@pytest.mark.parametrize("case", CS_CASES.values(), ids=CS_CASES.keys())
def test_cs_matches_the_python_motor_fmu(
    native_unzipped: Path, python_unzipped: Path, case: tuple[dict[str, float], bool]
) -> None:
    starts, saturating = case
    steps, h = 100, 0.01
    native = _cs_run(native_unzipped, starts, saturating, steps, h)
    python = _cs_run(python_unzipped, starts, saturating, steps, h)
    error = np.abs(native[0] - python[0]) / (1.0 + np.abs(python[0]))
    worst = int(np.argmax(error.max(axis=0)))
    assert error.max() < 1e-8, f"{REAL_OUTPUTS[worst]}: {error.max():.3g}"
    np.testing.assert_array_equal(native[1], python[1])  # encoder counts
    assert native[2] == python[2]  # fallen, step for step
    if saturating:
        assert native[2][-1], "the tilted robot falls"
        v_app = native[0][:, REAL_OUTPUTS.index("v_app_L")]
        assert np.max(np.abs(v_app)) == 3.0  # the clamp is exact


# -- Model Exchange --------------------------------------------------------------------------


@pytest.mark.parametrize("L_a", [0.0, 5e-3], ids=["quasi-static", "inductance"])
def test_model_exchange_matches_co_simulation(native_motor: Path, L_a: float) -> None:
    """fmpy's CVode on the derivatives against the FMU's own DOP853; constant inputs (held
    exactly in both), slope and push on, sensors noise-free (ME draws no noise)."""
    starts = {"phi": 0.05, "v_L": 1.5, "v_R": 1.0, "F_push": 2.0, "tau_yaw": 0.1, "slope": 0.08,
              "slope_dir": 0.4, "L_a": L_a, "tau_c": 0.03, "acc_bias_z": 0.1}  # fmt: skip
    names = [*STATES, "E", "P_el", "gyro_x", "gyro_y", "acc_x", "acc_z", "enc_angle_L"]
    common = {"stop_time": 1.0, "output_interval": 1e-2, "start_values": starts, "output": names}
    cs = simulate_fmu(str(native_motor), fmi_type="CoSimulation", **common)
    me = simulate_fmu(
        str(native_motor), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-12,
        **common,
    )  # fmt: skip
    # fmpy records the event iteration at a time twice: the last row at each output time.
    rows = np.searchsorted(me["time"], cs["time"], side="right") - 1
    assert np.max(np.abs(me["time"][rows] - cs["time"])) < 1e-12
    for name in names:
        ref = cs[name]
        error = np.max(np.abs(me[name][rows] - ref) / (1.0 + np.abs(ref)))
        assert error < 1e-6, (name, error)
    # The currents: quasi-static outputs without an inductance, integrated states with one.
    k = RobotCoefficients.of(ROBOT_DEFAULTS)
    w_L = (cs["x_dot"] - k.L * cs["psi_dot"]) * k.inv_R - cs["phi_dot"]
    quasi = (1.5 - k.n_ke * w_L) / k.R_a
    gap = np.max(np.abs(cs["i_L"][1:] - quasi[1:]))
    assert (gap < 1e-12) if L_a == 0.0 else (gap > 1e-3)


def test_model_exchange_locates_the_fall(native_unzipped: Path) -> None:
    m = Motor(native_unzipped, kind="ME")
    m.fmu.setupExperiment(startTime=0.0)
    m.fmu.enterInitializationMode()
    m.starts({"phi": 1.5})
    m.fmu.exitInitializationMode()
    m.fmu.newDiscreteStates()
    m.fmu.enterContinuousTimeMode()
    buf = (ctypes.c_double * 10)()
    m.fmu.getContinuousStates(buf, 10)
    x = np.array(buf)
    t, h = 0.0, 1e-4
    indicator = (ctypes.c_double * 1)()
    dx = (ctypes.c_double * 10)()
    for _ in range(20000):  # explicit Euler is enough to cross pi/2
        m.fmu.getDerivatives(dx, 10)
        x = x + h * np.array(dx)
        t += h
        m.fmu.setTime(t)
        m.fmu.setContinuousStates((ctypes.c_double * 10)(*x), 10)
        m.fmu.getEventIndicators(indicator, 1)
        if indicator[0] <= 0.0:
            break
    assert indicator[0] <= 0.0
    m.fmu.enterEventMode()
    info = m.fmu.newDiscreteStates()
    assert info[3]  # valuesOfContinuousStatesChanged
    assert m.real("phi")[0] == math.pi / 2 and m.fmu.getBoolean([VR["fallen"]])[0]
    m.fmu.getDerivatives(dx, 10)
    assert list(dx) == [0.0] * 10
    # At rest, lying forward, b_x points down: the specific force +g (up) reads -g along it.
    acc_x, acc_z = m.real("acc_x", "acc_z")
    assert acc_x == pytest.approx(-ROBOT_DEFAULTS.g, rel=1e-12) and abs(acc_z) < 1e-12


# -- Integer variables, bad values -----------------------------------------------------------


def test_integer_variables_and_refusals(native_unzipped: Path) -> None:
    m = Motor(native_unzipped)
    enc_cpr = ROBOT_BY_NAME["enc_cpr"]
    assert m.integer("enc_cpr", "seed") == [4096, 1]
    assert m.status(m.fmu.setInteger, [VR["enc_cpr"]], [0]) == FMI2_ERROR
    assert m.errors()[-1] == f"setInteger rejected: {enc_cpr.check(0)}"
    assert m.integer("enc_cpr") == [4096]  # not applied
    m2 = Motor(native_unzipped, name="b")
    assert m2.status(m2.fmu.setReal, [VR["enc_cpr"]], [100.0]) == FMI2_ERROR
    assert (
        m2.errors()[-1]
        == f"setReal rejected: value reference {VR['enc_cpr']} is not a Real variable"
    )
    m3 = Motor(native_unzipped, name="c")
    assert m3.status(m3.fmu.setReal, [VR["R_a"]], [0.0]) == FMI2_ERROR
    assert m3.errors()[-1] == f"setReal rejected: {ROBOT_BY_NAME['R_a'].check(0.0)}"
    assert m3.status(m3.fmu.setInteger, [VR["enc_L"]], [3]) == FMI2_ERROR
    assert m3.errors()[-1] == "setInteger rejected: enc_L is a calculated output and cannot be set"
    m4 = Motor(native_unzipped, name="d")
    m4.initialize()
    assert m4.status(m4.fmu.setInteger, [VR["seed"]], [7]) == FMI2_ERROR
    assert "seed can only be set before exitInitializationMode" in m4.errors()[-1]
    assert m4.step_status(0.0, 0.01) == FMI2_ERROR  # the instance is failed
    m5 = Motor(native_unzipped, name="e")
    m5.starts({"enc_cpr": 360, "phi": 0.1, "x": 0.05})
    m5.initialize()
    m5.fmu.doStep(0.0, 0.01)
    (count,), (angle,) = m5.integer("enc_L"), m5.real("enc_angle_L")
    x, psi, phi = m5.real("x", "psi", "phi")
    exact = (x - ROBOT_DEFAULTS.L * psi) / ROBOT_DEFAULTS.R - phi
    assert count == math.floor(exact * 360 / (2 * math.pi)) and angle == count * 2 * math.pi / 360
    assert m5.status(m5.fmu.getInteger, [VR["x"]]) == FMI2_ERROR


@pytest.mark.parametrize(
    "starts",
    [{"R_a": 1e-300, "v_L": 1e300}, {"L_a": 1e-300, "i_L": 1e300},
     {"omega_c": 1e-300, "tau_c": 1e300}, {"J_m": 1e300}, {"phi_dot": 1e300},
     {"k_t": 1e300, "v_R": 1.0}],
    ids=["R_a", "L_a", "omega_c", "J_m", "phi_dot", "k_t"],
)  # fmt: skip
def test_no_nan_whatever_the_values(native_unzipped: Path, starts: dict[str, float]) -> None:
    """Extreme values make a step or a read fail with fmi2Error and a message; never NaN under
    fmi2OK, never a crash or a hang."""
    m = Motor(native_unzipped)
    m.starts(starts)
    m.initialize()
    reals = [VR[n] for n in REAL_OUTPUTS]
    for i in range(3):
        status = m.step_status(i * 0.01, 0.01)
        if status != FMI2_OK:
            assert status == FMI2_ERROR and "doStep" in m.errors()[-1]
            break
        try:
            out = m.fmu.getReal(reals)
        except FMICallException:  # fmpy raises on fmi2Error: the FMU said why
            assert "is not finite" in m.errors()[-1]
        else:
            assert all(math.isfinite(v) for v in out)


# -- FMU state -------------------------------------------------------------------------------


def _noisy(unzipped: Path, name: str) -> Motor:
    m = Motor(unzipped, name=name)
    m.starts({"phi": 0.05, "gyro_noise": 0.02, "acc_noise": 0.5, "enc_noise": 0.01, "seed": 9})
    m.initialize()
    return m


def _steps(m: Motor, t0: float, n: int) -> list[list[float]]:
    rows = []
    for i in range(n):
        t = t0 + i * 0.01
        m.fmu.setReal([VR["v_L"], VR["v_R"]], [math.sin(3 * t), 0.5])
        m.fmu.doStep(t, 0.01)
        rows.append(m.real(*REAL_OUTPUTS) + [float(c) for c in m.integer(*INTEGER_OUTPUTS)])
    return rows


def test_state_round_trip_continues_the_noise(native_unzipped: Path) -> None:
    a, b = _noisy(native_unzipped, "a"), _noisy(native_unzipped, "b")
    _steps(a, 0.0, 10)
    saved = a.fmu.getFMUstate()
    serialized = a.fmu.serializeFMUstate(saved)
    reference = _steps(a, 0.1, 20)
    a.fmu.setFMUstate(saved)
    assert _steps(a, 0.1, 20) == reference
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(serialized))
    assert _steps(b, 0.1, 20) == reference
    a.fmu.reset()  # a reset repeats the noise from sample 0
    a.starts({"phi": 0.05, "gyro_noise": 0.02, "acc_noise": 0.5, "enc_noise": 0.01, "seed": 9})
    a.initialize()
    c = _noisy(native_unzipped, "c")
    assert _steps(a, 0.0, 5) == _steps(c, 0.0, 5)


@pytest.mark.parametrize(
    ("vr", "value", "message"),
    [
        (VR["enc_cpr"], 0.5, "enc_cpr = 0.5 is not a 32-bit integer"),
        (VR["seed"], 2.0**40, "seed = 1099511627776.0 is not a 32-bit integer"),
        (VR["R_a"], -1.0, "R_a = -1.0 [Ohm] is out of range"),
        (VR["v_L"], math.inf, "v_L = inf is not a finite number"),
    ],
)
def test_crafted_states_are_refused(
    native_unzipped: Path, vr: int, value: float, message: str
) -> None:
    """A state with a valid checksum but a bad field is refused, naming it; damaged bytes and
    another FMU's bytes too; the instance is left as it was."""
    m = _noisy(native_unzipped, "a")
    _steps(m, 0.0, 3)
    raw = bytearray(m.fmu.serializeFMUstate(m.fmu.getFMUstate()))
    header = 8 + 40 + 8 + 8
    raw[header + 8 * vr : header + 8 * vr + 8] = struct.pack("<d", value)
    damaged = bytes(raw)
    assert m.status(m.fmu.deSerializeFMUstate, damaged) == FMI2_ERROR
    assert "checksum does not match" in m.errors()[-1]
    raw[56:64] = struct.pack("<Q", fnv1a(bytes(raw[header:])))
    assert m.status(m.fmu.deSerializeFMUstate, bytes(raw)) == FMI2_ERROR
    assert message in m.errors()[-1] and "the instance is unchanged" in m.errors()[-1]
    raw[0:8] = b"TWIPsta1"  # the torque plant's magic
    assert m.status(m.fmu.deSerializeFMUstate, bytes(raw)) == FMI2_ERROR
    assert m.step_status(0.03, 0.01) == FMI2_OK


def test_refused_step_changes_nothing(native_unzipped: Path) -> None:
    m = _noisy(native_unzipped, "a")
    before = m.real(*REAL_OUTPUTS)
    assert m.step_status(0.5, 0.01) == FMI2_DISCARD
    assert m.step_status(0.0, -1.0) == FMI2_DISCARD
    assert m.real(*REAL_OUTPUTS) == before


# -- no Python: a C host, valgrind ---------------------------------------------------------


def _host(tmp_path: Path, unzipped: Path, steps: int, starts: str) -> list[str]:
    exe = compile_c_host(
        Path(__file__).resolve().parents[1] / "benchmarks" / "host_loop.c", tmp_path / "host"
    )
    md = read_model_description(str(unzipped))
    outputs = ",".join(str(VR[n]) for n in [*STATES, "E", "gyro_y", "acc_x", "enc_angle_L"])
    library = unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    return [str(exe), str(library), md.guid, (unzipped / "resources").as_uri(), str(steps),
            "0.001", starts, outputs]  # fmt: skip


def _final(stdout: str) -> dict[int, float]:
    line = next(li for li in stdout.splitlines() if li.startswith("final"))
    return {int(k): float(v) for k, v in (item.split("=") for item in line.split()[1:])}


HOST_STARTS = f"{VR['phi']}=0.05,{VR['v_L']}=0.5,{VR['gyro_noise']}=0.01,{VR['slope']}=0.05"


def test_c_host_without_python_computes_what_fmpy_does(
    native_unzipped: Path, tmp_path: Path
) -> None:
    command = _host(tmp_path, native_unzipped, 500, HOST_STARTS)
    done = subprocess.run(
        ["env", "-i", *command], capture_output=True, text=True, timeout=60, check=True
    )
    final = _final(done.stdout)
    m = Motor(native_unzipped)
    m.starts({"phi": 0.05, "v_L": 0.5, "gyro_noise": 0.01, "slope": 0.05})
    m.initialize()
    for i in range(500):
        m.fmu.doStep(i * 1e-3, 1e-3)
    for vr, value in final.items():
        assert value == m.fmu.getReal([vr])[0], vr


@pytest.mark.valgrind
@pytest.mark.parametrize(
    "starts",
    [HOST_STARTS, f"{VR['phi']}=1.2,{VR['L_a']}=0.001", f"{VR['R_a']}=1e-300,{VR['v_L']}=1e300"],
    ids=["driven", "through the fall", "overflow"],
)
def test_valgrind_host_loop(native_unzipped: Path, tmp_path: Path, starts: str) -> None:
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.fail("valgrind is not installed: make test installs it")
    command = [valgrind, "--error-exitcode=9", "--leak-check=full",
               "--errors-for-leak-kinds=definite,indirect", "--quiet",
               *_host(tmp_path, native_unzipped, 1000, starts)]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    assert "==" not in done.stderr, done.stderr  # no memcheck report at all
    if "1e300" in starts:
        assert done.returncode == 1, done.stderr  # the host's own failure, not memcheck's 9
        assert "doStep failed at t = 0.0" in done.stderr and "R_a = 1e-300" in done.stderr
    else:
        assert done.returncode == 0, done.stderr
        final = _final(done.stdout)[VR["phi"]]
        assert final == math.pi / 2 if "1.2" in starts else abs(final) <= math.pi / 2

"""The native LQR controller FMU (twip_fmu/build/native/controller.py, c/twip_lqr_fmi2.c).

Against the pythonfmu controller it twins: the same interface, the same commands bit for bit in
the fmpy master, the same refusals (reported with fmi2Error, the native way). Then the closed
loop of native FMUs only, in Ecos's command-line runner started with an empty environment: no
Python anywhere in the process.
"""

from __future__ import annotations

import struct
import subprocess
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from harness import PARAMS, ecos_closed_loop, fnv1a

from twip_fmu.build.native.controller import MODEL_IDENTIFIER
from twip_fmu.build.ssp import build_closed_loop_ssp
from twip_fmu.io.ssv import read_ssv, write_ssv
from twip_fmu.model.controller_variables import (
    COMMANDS,
    CONTROLLER_VALUE_REFERENCE,
    CONTROLLER_VARIABLES,
    MEASURED,
)
from twip_fmu.simulate.cosim import ClosedLoop, instantiate
from twip_fmu.simulate.importers import (
    Run,
    ecos_executable,
    printed_like_ecos,
    run_ecos_closed_loop,
)

VR = CONTROLLER_VALUE_REFERENCE
PHI0 = 0.1
STOP, STEP = 5.0, 1e-3


@pytest.fixture(scope="module")
def unzipped(native_controller: Path, tmp_path_factory: pytest.TempPathFactory) -> str:
    return str(extract(str(native_controller), str(tmp_path_factory.mktemp("lqr_unzipped"))))


@pytest.fixture(scope="module")
def reference(native_loop: ClosedLoop) -> np.ndarray:
    """The fmpy master's closed loop, rows t = h, ..., STOP."""
    return native_loop.run(stop_time=STOP, step=STEP, plant_starts={"phi": PHI0}).result[1:]


class Slave:
    """An instance of the native controller in fmpy, its log collected."""

    def __init__(self, unzipped: str) -> None:
        self.md = read_model_description(unzipped)
        self.messages: list[tuple[int, str]] = []
        self.fmu = instantiate(
            unzipped, self.md, "lqr", lambda status, text: self.messages.append((status, text))
        )

    def start(self, starts: dict[str, float] | None = None) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in (starts or {}).items():
            self.fmu.setReal([VR[name]], [value])
        self.fmu.exitInitializationMode()

    def refused(self, call: object, *args: object) -> str:
        """The last message after ``call(*args)`` raised fmpy's error for fmi2Error."""
        with pytest.raises(FMICallException):
            call(*args)  # type: ignore[operator]
        return self.messages[-1][1]

    def commands(self) -> list[float]:
        return self.fmu.getReal([VR[n] for n in COMMANDS])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


@pytest.fixture
def slave(unzipped: str) -> Iterator[Slave]:
    instance = Slave(unzipped)
    yield instance
    instance.fmu.freeInstance()


# -- the FMU --------------------------------------------------------------------------------


def test_native_controller_validates(native_controller: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(native_controller)) == []
    with zipfile.ZipFile(native_controller) as fmu:
        names = set(fmu.namelist())
    assert {
        f"binaries/linux64/{MODEL_IDENTIFIER}.so",
        "sources/twip_lqr_fmi2.c",
        "sources/twip_lqr_table.c",
        "documentation/index.html",
    } <= names


def test_same_interface_and_gains_as_the_python_controller(
    native_controller: Path, controller_fmu: Path
) -> None:
    native, python = (read_model_description(str(p)) for p in (native_controller, controller_fmu))

    def variables(md: object) -> list[tuple[object, ...]]:
        return [
            (
                v.name,
                v.valueReference,
                v.causality,
                v.variability,
                v.type,
                v.start,
                v.unit,
                v.min,
                v.max,
            )
            for v in md.modelVariables
        ]  # type: ignore[attr-defined]

    assert variables(native) == variables(python)
    assert [v.name for v in native.modelVariables] == [v.name for v in CONTROLLER_VARIABLES]
    assert (native.defaultExperiment.stopTime, native.defaultExperiment.stepSize) == (
        python.defaultExperiment.stopTime,
        python.defaultExperiment.stepSize,
    )


def test_native_commands_equal_the_python_controllers_bit_for_bit(
    native_fmu: Path, controller_fmu: Path, reference: np.ndarray
) -> None:
    with ClosedLoop(native_fmu, controller_fmu) as loop:
        python = loop.run(stop_time=STOP, step=STEP, plant_starts={"phi": PHI0}).result[1:]
    for name in reference.dtype.names:
        np.testing.assert_array_equal(reference[name], python[name], err_msg=name)
    assert abs(reference["phi"][-1]) < 1e-4  # it balances


def test_saturation_and_speed_mode_as_the_python_law(unzipped: str) -> None:
    from twip_fmu.fmu.controller import Law, wheel_torques

    slave = Slave(unzipped)
    try:
        law_starts = {
            "K_x": -3.0,
            "K_phi": -80.0,
            "K_x_dot": -5.0,
            "K_phi_dot": -9.0,
            "K_psi": 40.0,
            "K_psi_dot": 4.0,
            "tau_max": 2.5,
        }
        slave.fmu.setupExperiment(startTime=0.0)
        slave.fmu.enterInitializationMode()
        slave.fmu.setReal([VR[n] for n in law_starts], list(law_starts.values()))
        slave.fmu.setBoolean([VR["track_speed"]], [True])
        slave.fmu.exitInitializationMode()
        law = Law(
            *(
                law_starts[n]
                for n in ("K_x", "K_phi", "K_x_dot", "K_phi_dot", "K_psi", "K_psi_dot", "tau_max")
            ),
            True,
        )
        rng = np.random.default_rng(7)
        for k in range(200):
            measured = [
                *rng.uniform(-2, 2, 1),
                *rng.uniform(-1, 1, 1),
                *rng.uniform(-1.5, 1.5, 1),
                *rng.uniform(-3, 3, 3),
            ]
            references = list(rng.uniform(-1, 1, 3))
            slave.fmu.setReal(
                [VR[n] for n in (*MEASURED, "x_ref", "v_ref", "psi_ref")], measured + references
            )
            slave.fmu.doStep(k * STEP, STEP)
            tau_L, tau_R, saturated = wheel_torques(law, measured, references)
            assert slave.commands() == [tau_L, tau_R]
            assert slave.fmu.getBoolean([VR["saturated"]]) == [saturated]
    finally:
        slave.close()


# -- refusals ---------------------------------------------------------------------------------


def test_non_finite_and_out_of_range_inputs_are_refused(slave: Slave) -> None:
    slave.start({"phi": 0.05})
    before = slave.commands()
    message = slave.refused(slave.fmu.setReal, [VR["x_dot"]], [float("nan")])
    assert "x_dot = nan is not a finite number" in message
    # Not applied, and the controller stops commanding: every later step fails with the cause.
    assert slave.fmu.getReal([VR["x_dot"]]) == [0.0]
    message = slave.refused(slave.fmu.doStep, 0.0, STEP)
    assert "an earlier call failed" in message and "x_dot = nan" in message
    assert slave.commands() == before
    slave.fmu.reset()
    slave.start()
    assert "phi = 2" in slave.refused(slave.fmu.setReal, [VR["phi"]], [2.0])


def test_parameters_after_initialization_and_outputs_are_refused(slave: Slave) -> None:
    slave.start()
    assert "can only be set before exitInitializationMode" in slave.refused(
        slave.fmu.setReal, [VR["K_phi"]], [1.0]
    )
    slave.fmu.reset()
    assert "calculated output" in slave.refused(slave.fmu.setReal, [VR["tau_L"]], [1.0])
    slave.fmu.reset()
    assert "tau_max = -1" in slave.refused(slave.fmu.setReal, [VR["tau_max"]], [-1.0])


def test_an_overflowing_command_fails_the_step(slave: Slave) -> None:
    slave.start({"K_phi": 1.7e308})
    commands = slave.commands()
    slave.fmu.setReal([VR["phi"]], [1.5])
    message = slave.refused(slave.fmu.doStep, 0.0, STEP)
    assert "overflows" in message and "K_phi * phi" in message
    assert slave.commands() == commands  # the last finite command stays
    assert slave.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.0


def test_bad_step_arguments_are_discarded_and_last_successful_time_kept(slave: Slave) -> None:
    slave.start()
    slave.fmu.doStep(0.0, STEP)
    # fmpy raises on fmi2Discard as on fmi2Error; the log says it was a discard.
    with pytest.raises(FMICallException):
        slave.fmu.doStep(0.5, STEP)
    assert slave.messages[-1][0] == 2 and "last step ended at 0.001" in slave.messages[-1][1]
    assert slave.fmu.getRealStatus(fmi2LastSuccessfulTime) == STEP
    state = slave.fmu.getFMUstate()
    slave.fmu.doStep(STEP, STEP)
    assert slave.fmu.getRealStatus(fmi2LastSuccessfulTime) == 2 * STEP
    slave.fmu.setFMUstate(state)
    assert slave.fmu.getRealStatus(fmi2LastSuccessfulTime) == STEP
    slave.fmu.freeFMUstate(state)


def test_crafted_states_are_refused(slave: Slave) -> None:
    slave.start({"phi": 0.05})
    slave.fmu.doStep(0.0, STEP)
    state = slave.fmu.getFMUstate()
    good = bytes(slave.fmu.serializeFMUstate(state))
    slave.fmu.freeFMUstate(state)
    restored = slave.fmu.deSerializeFMUstate(good)
    slave.fmu.setFMUstate(restored)
    slave.fmu.freeFMUstate(restored)
    # The layout (twip_lqr_fmi2.c, lqr_state): 24 bytes tag, 40 GUID, then the values in
    # value-reference order, ..., the checksum in the last 8 bytes.
    values_at = 64

    def crafted(vr: int, value: float) -> bytes:
        data = bytearray(good)
        data[values_at + 8 * vr : values_at + 8 * vr + 8] = struct.pack("<d", value)
        data[-8:] = struct.pack("<Q", fnv1a(bytes(data[:-8])))
        return bytes(data)

    flipped = bytearray(good)
    flipped[values_at + 8 * VR["K_phi"]] ^= 1
    for data, why in (
        (bytes(flipped), "checksum"),
        (good[:-1], "bytes"),
        (crafted(VR["tau_max"], -1.0), "tau_max = -1"),
        (crafted(VR["phi"], float("inf")), "phi = inf"),
        (crafted(VR["tau_L"], 1e3), "|tau_L|"),
        (crafted(VR["track_speed"], 0.5), "track_speed"),
    ):
        assert why in slave.refused(slave.fmu.deSerializeFMUstate, data), why
    # Nothing of it was applied: the instance steps on.
    slave.fmu.doStep(STEP, STEP)


# -- no Python anywhere: the native closed loop in Ecos's runner ----------------------------


@pytest.fixture(scope="module")
def native_ssp(
    native_fmu: Path, native_controller: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """The closed loop of native FMUs, the plant's bound set Table 1 with the initial tilt (the
    runner sets start values only from a parameter set)."""
    folder = tmp_path_factory.mktemp("native_ssp")
    write_ssv(folder / "tilt.ssv", {**read_ssv(PARAMS / "table1.ssv"), "phi": PHI0}, name="tilt")
    return build_closed_loop_ssp(
        native_fmu, native_controller, folder / "closed_loop.ssp", folder / "tilt.ssv"
    )


def test_native_closed_loop_runs_in_the_ecos_runner_with_no_python(
    native_ssp: Path, reference: np.ndarray, tmp_path: Path
) -> None:
    exe = ecos_executable()
    host = ecos_closed_loop(exe, native_ssp, tmp_path, STEP, STOP, timeout=120)
    maps = subprocess.run(["ldd", str(exe)], capture_output=True, text=True, check=True)
    assert "libpython" not in maps.stdout
    for name in (*MEASURED, *COMMANDS):
        assert len(host[name]) == len(reference), name
        # The runner prints six decimals (%f): the fmpy master's values, printed so.
        np.testing.assert_array_equal(host[name], printed_like_ecos(reference[name]), err_msg=name)


def test_native_closed_loop_in_ecos_equals_the_fmpy_master_to_round_off(
    native_ssp: Path, reference: np.ndarray
) -> None:
    # Ecos in this process gives every digit; the native FMUs use no Python either way.
    host = run_ecos_closed_loop(native_ssp, Run(STOP, STEP))
    for name in (*MEASURED, *COMMANDS):
        np.testing.assert_allclose(host[name], reference[name], rtol=0, atol=1e-13, err_msg=name)

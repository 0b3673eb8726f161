"""The pythonfmu FMUs in hosts with no Python: the C shim of twip_fmu/build/shim.py.

The C host is benchmarks/host_loop.c started with ``env -i`` (no PYTHONHOME, no LD_PRELOAD, no
PATH); the other is Ecos's command-line runner, the closed loop of both Python FMUs without
preloading. Both must give fmpy's numbers. A Python that cannot be used must fail
fmi2Instantiate with a message, not the process.
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2LastSuccessfulTime
from harness import compile_c_host, ecos_closed_loop, initialized_slave

from twip_fmu.build.shim import INNER_SUFFIX
from twip_fmu.build.ssp import build_closed_loop_ssp
from twip_fmu.io.ssv import read_ssv, write_ssv
from twip_fmu.model.controller_variables import COMMANDS, CONTROLLER_VALUE_REFERENCE, MEASURED
from twip_fmu.model.variables import VALUE_REFERENCE
from twip_fmu.simulate.cosim import ClosedLoop
from twip_fmu.simulate.importers import (
    REAL_OUTPUTS,
    Run,
    ecos_executable,
    printed_like_ecos,
    run_fmpy,
)

ROOT = Path(__file__).resolve().parents[1]
STEP = 1e-3


@pytest.fixture(scope="module")
def host_loop(tmp_path_factory: pytest.TempPathFactory) -> Path:
    exe = tmp_path_factory.mktemp("host") / "host_loop"
    return compile_c_host(ROOT / "benchmarks" / "host_loop.c", exe)


def _unzip(fmu: Path, folder: Path) -> tuple[Path, str, str]:
    """``(binary, guid, resource URI)`` of the unzipped ``fmu``."""
    unzipped = Path(extract(str(fmu), str(folder)))
    md = read_model_description(str(unzipped))
    identifier = md.coSimulation.modelIdentifier
    return (
        unzipped / "binaries" / "linux64" / f"{identifier}.so",
        md.guid,
        (unzipped / "resources").as_uri(),
    )


def _host(
    host_loop: Path,
    fmu: Path,
    folder: Path,
    steps: int,
    starts: dict[int, float],
    outputs: list[int],
    env: dict[str, str] | None = None,
) -> subprocess.CompletedProcess[str]:
    binary, guid, resources = _unzip(fmu, folder)
    command = [
        "env",
        "-i",
        *(f"{k}={v}" for k, v in (env or {}).items()),
        str(host_loop),
        str(binary),
        guid,
        resources,
        str(steps),
        repr(STEP),
        ",".join(f"{vr}={value!r}" for vr, value in starts.items()) or "-",
        ",".join(str(vr) for vr in outputs),
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)


def _final(done: subprocess.CompletedProcess[str]) -> dict[int, float]:
    assert done.returncode == 0, done.stdout + done.stderr
    (line,) = [line for line in done.stdout.splitlines() if line.startswith("final")]
    return {int(k): float(v) for k, v in (item.split("=") for item in line.split()[1:])}


def test_the_python_fmus_carry_the_shim_and_validate(fmu_path: Path, controller_fmu: Path) -> None:
    from fmpy.validation import validate_fmu

    for fmu, identifier in ((fmu_path, "TWIP"), (controller_fmu, "TWIP_LQR")):
        assert validate_fmu(str(fmu)) == []
        with zipfile.ZipFile(fmu) as archive:
            names = set(archive.namelist())
            shim = archive.read(f"binaries/linux64/{identifier}.so")
        assert f"binaries/linux64/{identifier}{INNER_SUFFIX}" in names
        assert b"TWIP_FMU_LIBPYTHON" in shim  # the shim, not pythonfmu's binary


def test_plant_in_an_env_i_c_host_gives_fmpys_numbers(
    fmu_path: Path, host_loop: Path, tmp_path: Path
) -> None:
    run = Run(0.4, STEP, starts={"phi": 0.1, "psi_dot": 0.3})
    expected = run_fmpy(fmu_path, run)
    outputs = [VALUE_REFERENCE[n] for n in REAL_OUTPUTS]
    final = _final(
        _host(
            host_loop,
            fmu_path,
            tmp_path,
            run.steps,
            {VALUE_REFERENCE[n]: v for n, v in run.starts.items()},
            outputs,
        )
    )
    assert final == {VALUE_REFERENCE[n]: float(expected[n][-1]) for n in REAL_OUTPUTS}


def test_controller_in_an_env_i_c_host_gives_fmpys_numbers(
    controller_fmu: Path, host_loop: Path, tmp_path: Path
) -> None:
    vr = CONTROLLER_VALUE_REFERENCE
    starts = {vr["phi"]: 0.05, vr["phi_dot"]: -0.2, vr["x"]: 0.3}
    outputs = [vr[n] for n in COMMANDS]
    slave = initialized_slave(extract(str(controller_fmu), str(tmp_path / "fmpy")), starts)
    for k in range(3):
        slave.doStep(k * STEP, STEP)
    expected = dict(zip(outputs, slave.getReal(outputs), strict=True))
    slave.terminate()
    slave.freeInstance()
    final = _final(_host(host_loop, controller_fmu, tmp_path / "c", 3, starts, outputs))
    assert final == expected
    assert abs(final[vr["tau_L"]]) > 0.1  # a real command, not the start value


def test_an_unusable_python_fails_instantiate_with_a_message(
    fmu_path: Path, host_loop: Path, tmp_path: Path
) -> None:
    outputs = [VALUE_REFERENCE["phi"]]
    missing = _host(
        host_loop,
        fmu_path,
        tmp_path / "a",
        1,
        {},
        outputs,
        {"TWIP_FMU_LIBPYTHON": str(tmp_path / "libpython3.11.so.1.0")},
    )
    assert missing.returncode == 1  # host_loop's exit for a NULL instance: no crash
    assert "TWIP_FMU_LIBPYTHON=" in missing.stderr and "cannot be loaded" in missing.stderr
    assert "fmi2Instantiate failed" in missing.stderr
    # A library that is not a Python at all.
    libm = subprocess.run(
        ["gcc", "-print-file-name=libm.so.6"], capture_output=True, text=True, check=True
    ).stdout.strip()
    not_python = _host(
        host_loop, fmu_path, tmp_path / "b", 1, {}, outputs, {"TWIP_FMU_LIBPYTHON": libm}
    )
    assert not_python.returncode == 1
    assert "needs Python >= 3.11" in not_python.stderr


def test_last_successful_time_after_a_discard_and_a_restored_state(
    controller_fmu: Path, tmp_path: Path
) -> None:
    md = read_model_description(str(controller_fmu))
    unzipped = extract(str(controller_fmu), str(tmp_path))
    a, b = (
        FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzipped,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        for name in ("a", "b")
    )
    for slave in (a, b):
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
    try:
        for k in range(3):
            a.doStep(k * STEP, STEP)
        with pytest.raises(FMICallException):
            a.doStep(1.0, STEP)  # a wrong communication point: discarded
        assert a.getRealStatus(fmi2LastSuccessfulTime) == 3 * STEP
        state = a.getFMUstate()
        a.doStep(3 * STEP, STEP)
        assert a.getRealStatus(fmi2LastSuccessfulTime) == 4 * STEP
        a.setFMUstate(state)
        assert a.getRealStatus(fmi2LastSuccessfulTime) == 3 * STEP
        copy = b.deSerializeFMUstate(a.serializeFMUstate(state))
        b.setFMUstate(copy)
        assert b.getRealStatus(fmi2LastSuccessfulTime) == 3 * STEP
        b.doStep(3 * STEP, STEP)  # the restored time is the instance's own
        b.freeFMUstate(copy)
        a.freeFMUstate(state)
    finally:
        for slave in (a, b):
            slave.terminate()
            slave.freeInstance()


def test_ecos_runner_runs_the_python_closed_loop_without_preloading(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:

    stop = 0.5
    write_ssv(
        tmp_path / "tilt.ssv",
        {**read_ssv(ROOT / "scenarios" / "params" / "table1.ssv"), "phi": 0.1},
        name="tilt",
    )
    ssp = build_closed_loop_ssp(
        fmu_path, controller_fmu, tmp_path / "loop.ssp", tmp_path / "tilt.ssv"
    )
    host = ecos_closed_loop(ecos_executable(), ssp, tmp_path, STEP, stop, timeout=300)
    with ClosedLoop(fmu_path, controller_fmu) as loop:
        reference = loop.run(stop_time=stop, step=STEP, plant_starts={"phi": 0.1}).result[1:]
    for name in (*MEASURED, *COMMANDS):
        assert len(host[name]) == len(reference), name
        np.testing.assert_array_equal(host[name], printed_like_ecos(reference[name]), err_msg=name)

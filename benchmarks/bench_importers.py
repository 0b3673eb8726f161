"""Wall time of the paper's tilt test (phi0 = 1e-4 rad, zero torque, 2.5 s, 1 ms step) per importer.

Two figures per host, each the minimum over ``--repeats`` runs, all in one process and one run:

* "recorded": the adapter of ``twip_fmu.simulate.importers`` end to end: load (unzip) the FMU,
  instantiate,
  initialize, 2500 steps reading all 12 Real outputs after every step, free. For the Ecos runner
  it is the child process's whole life plus packing the SSP it runs and reading its CSV.
* "steps only": the same host stepping to 2.5 s without reading anything per step
  (``simulate_until``, ``step_until``, ``--noCsv``): what the host and the FMU cost by themselves.

Run with ``.venv/bin/python benchmarks/bench_importers.py``; it prints a table and asserts nothing.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from twip_fmu.build.fmu import build_fmu
from twip_fmu.build.ssp import COMPONENT, build_ssp
from twip_fmu.io.ssv import write_ssv
from twip_fmu.model.variables import VALUE_REFERENCE
from twip_fmu.simulate.importers import (
    REAL_OUTPUTS,
    Result,
    Run,
    ecos_executable,
    host_python_environment,
    run_ecos,
    run_ecos_cli,
    run_fmpy,
    run_libcosim,
)

TILT = Run(2.5, 1e-3, starts={"phi": 1e-4})


def best(repeats: int, task: Callable[[], object]) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        task()
        times.append(time.perf_counter() - start)
    return min(times)


def fmpy_steps(fmu: Path) -> None:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    with tempfile.TemporaryDirectory() as tmp:
        unzipped = extract(str(fmu), tmp)
        md = read_model_description(unzipped)
        slave = FMU2Slave(
            guid=md.guid, unzipDirectory=unzipped, modelIdentifier="TWIP", instanceName=COMPONENT
        )
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([VALUE_REFERENCE["phi"]], [TILT.starts["phi"]])
        slave.exitInitializationMode()
        for k in range(TILT.steps):
            slave.doStep(k * TILT.step_size, TILT.step_size)
        slave.terminate()
        slave.freeInstance()


def libcosim_steps(fmu: Path) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)  # its default, debug, logs every FMI call
    execution = CosimExecution.from_step_size(step_size=round(TILT.step_size * 1e9))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name=COMPONENT))
    execution.real_initial_value(index, VALUE_REFERENCE["phi"], TILT.starts["phi"])
    execution.simulate_until(round(TILT.stop_time * 1e9))


def ecos_steps(fmu: Path) -> None:
    from ecospy import EcosSimulation, EcosSimulationStructure

    with EcosSimulationStructure() as structure:
        structure.add_model(COMPONENT, str(fmu))
        sim = EcosSimulation(structure=structure, step_size=TILT.step_size)
    with sim:
        sim.set_real(f"{COMPONENT}::phi", TILT.starts["phi"])
        sim.init()
        sim.step(TILT.steps)
        sim.terminate()


def ecos_cli_steps(ssp: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        env = host_python_environment()
        env["TMPDIR"] = tmp
        subprocess.run(
            [
                str(ecos_executable()),
                "simulate",
                "--path",
                str(ssp),
                "--stepSize",
                "0.001",
                "--stopTime",
                "2.5005",
                "--parameterSet",
                "tilt",
                "--noCsv",
                "--logLevel",
                "warn",
            ],
            cwd=tmp,
            env=env,
            check=True,
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        fmu = build_fmu(folder / "TWIP.fmu")
        write_ssv(folder / "tilt.ssv", dict(TILT.starts))
        ssp = build_ssp(fmu, folder / "tilt.ssp", folder / "tilt.ssv")
        hosts: list[tuple[str, Callable[[], Result], Callable[[], None]]] = [
            ("fmpy (FMU2Slave)", lambda: run_fmpy(fmu, TILT), lambda: fmpy_steps(fmu)),
            ("libcosim (libcosimpy)", lambda: run_libcosim(fmu, TILT), lambda: libcosim_steps(fmu)),
            ("Ecos in-process (ecospy)", lambda: run_ecos(fmu, TILT), lambda: ecos_steps(fmu)),
            (
                "Ecos CLI (ecos simulate)",
                lambda: run_ecos_cli(fmu, TILT),
                lambda: ecos_cli_steps(ssp),
            ),
        ]
        reference = run_fmpy(fmu, TILT)
        rows = []
        for name, recorded, steps in hosts:
            result = recorded()  # warm-up: imports, page cache
            steps()
            difference = max(float(np.max(np.abs(result[n] - reference[n]))) for n in REAL_OUTPUTS)
            rows.append((name, best(args.repeats, recorded), best(args.repeats, steps), difference))
    print(
        f"Tilt test, {TILT.stop_time} s at a {TILT.step_size * 1e3:g} ms step "
        f"({TILT.steps} steps), best of {args.repeats}"
    )
    print()
    print("| importer | recorded (s) | steps only (s) | max abs. difference from fmpy |")
    print("|---|---:|---:|---:|")
    for name, recorded_s, steps_s, difference in rows:
        print(f"| {name} | {recorded_s:.3f} | {steps_s:.3f} | {difference:.1e} |")
    print()
    print("The Ecos CLI prints six decimals, hence its difference.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Short soak, instantiate/free cycles and concurrency (``make soak`` runs the long soak)."""

from __future__ import annotations

import multiprocessing
import threading
from pathlib import Path

import pytest
from harness import VR

from twip_fmu.simulate.soak import cycles, exact_yaw, soak

pytestmark = pytest.mark.slow


def test_soak_keeps_memory_flat_and_matches_the_closed_form(unzipped: Path) -> None:
    steps = 20_000
    result = soak(unzipped, steps)
    psi, psi_dot = exact_yaw(steps)
    assert result.rss_peak_growth < 4 * 2**20
    assert abs(result.psi - psi) <= 1e-10 * abs(psi)
    assert abs(result.psi_dot - psi_dot) <= 1e-10 * max(1.0, abs(psi_dot))
    assert result.phi_max == 0.0 and result.x_max == 0.0  # tau_L + tau_R = 0: exactly upright


def test_instantiate_free_cycles_grow_memory_boundedly(unzipped: Path) -> None:
    before, after = cycles(unzipped, 300)
    # Measured: about 0.5 KiB per cycle once the allocator's arenas are warm (fmpy's ctypes
    # objects, pythonfmu's bookkeeping); the bound catches a leaked slave (tens of KiB each).
    assert after - before < 300 * 16 * 1024


def run_case(unzipped: str, phi0: float, n: int = 400) -> list[list[float]]:
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(unzipped)
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=unzipped, modelIdentifier="TWIP", instanceName=f"case{phi0}"
    )
    fmu.instantiate()
    fmu.setReal([VR["phi"]], [phi0])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rows = []
    for i in range(n):
        fmu.setReal([VR["tau_L"], VR["tau_R"]], [0.1 * (i % 5), -0.05])
        fmu.doStep(i * 1e-3, 1e-3)
        rows.append(fmu.getReal([VR[n] for n in ("x", "psi", "phi", "phi_dot", "E")]))
    fmu.terminate()
    fmu.freeInstance()
    return rows


CASES = [0.02, -0.03, 0.05, 0.0]


def test_instances_in_threads_match_sequential_runs(unzipped: Path) -> None:
    sequential = [run_case(str(unzipped), phi0) for phi0 in CASES]
    results: dict[int, list[list[float]]] = {}

    def worker(i: int) -> None:
        results[i] = run_case(str(unzipped), CASES[i])

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(CASES))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [results[i] for i in range(len(CASES))] == sequential


def test_instances_in_processes_match_sequential_runs(unzipped: Path) -> None:
    sequential = [run_case(str(unzipped), phi0) for phi0 in CASES[:2]]
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        parallel = pool.starmap(run_case, [(str(unzipped), phi0) for phi0 in CASES[:2]])
    assert parallel == sequential

"""Soak runs: many communication steps, many instantiations, memory measured as RSS.

``python -m twip_fmu.simulate.soak [--steps N] [--cycles N]`` (``make soak``) runs the long
versions;
tests/test_soak.py runs short ones. The torque-driven run turns the robot on the spot with a
sinusoidal differential torque that changes every step: with ``tau_L + tau_R = 0`` the body stays
exactly upright, and the yaw obeys ``J_0 psi_ddot = (L / R)(tau_R - tau_L)`` with the torque held
over each step, which a two-line recurrence solves exactly. So the drift of the FMU after a
million steps is measured against a closed form, not against another integrator.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from twip_fmu.model.physics import TABLE1, Coefficients
from twip_fmu.model.variables import VALUE_REFERENCE as VR

AMPLITUDE, OMEGA, STEP = 0.3, 2.0, 1e-3


def rss_bytes() -> int:
    """Resident set size of this process, from /proc (Linux)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE")


def torque(i: int) -> float:
    return AMPLITUDE * math.sin(OMEGA * i * STEP)


def exact_yaw(steps: int) -> tuple[float, float]:
    """(psi, psi_dot) after ``steps`` held-torque steps, by the exact per-step recurrence."""
    k = Coefficients.of(TABLE1)
    gain = k.L_R * 2.0 / k.J_0  # tau_R - tau_L = 2 tau
    psi = psi_dot = 0.0
    for i in range(steps):
        a = gain * torque(i)
        psi += psi_dot * STEP + 0.5 * a * STEP * STEP
        psi_dot += a * STEP
    return psi, psi_dot


@dataclass(frozen=True)
class SoakResult:
    steps: int
    seconds: float
    rss_start: int
    rss_end: int
    rss_peak_growth: int
    psi: float
    psi_dot: float
    phi_max: float
    x_max: float


def soak(unzipped: Path, steps: int, samples: int = 20) -> SoakResult:
    """Step the FMU ``steps`` times with the turning torque; RSS sampled along the way."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(unzipped))
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="TWIP", instanceName="soak"
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    torques, outputs = [VR["tau_L"], VR["tau_R"]], [VR["phi"], VR["x"]]
    every = max(1, steps // samples)
    phi_max = x_max = 0.0
    start = time.perf_counter()
    rss_start = rss_bytes()
    peak = 0
    for i in range(steps):
        tau = torque(i)
        fmu.setReal(torques, [-tau, tau])
        fmu.doStep(i * STEP, STEP)
        if i % every == 0:
            phi, x = fmu.getReal(outputs)
            phi_max, x_max = max(phi_max, abs(phi)), max(x_max, abs(x))
            peak = max(peak, rss_bytes() - rss_start)
    seconds = time.perf_counter() - start
    psi, psi_dot = fmu.getReal([VR["psi"], VR["psi_dot"]])
    rss_end = rss_bytes()
    fmu.terminate()
    fmu.freeInstance()
    return SoakResult(
        steps,
        seconds,
        rss_start,
        rss_end,
        max(peak, rss_end - rss_start),
        psi,
        psi_dot,
        phi_max,
        x_max,
    )


def cycles(unzipped: Path, count: int) -> tuple[int, int]:
    """RSS before and after ``count`` instantiate/initialize/step/free cycles."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(unzipped))

    def once(i: int) -> None:
        fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=str(unzipped),
            modelIdentifier="TWIP",
            instanceName=f"cycle{i}",
        )
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1e-3)
        fmu.terminate()
        fmu.freeInstance()

    for i in range(20):  # warm-up: imports, caches, the allocator's first arenas
        once(i)
    before = rss_bytes()
    for i in range(count):
        once(i)
    return before, rss_bytes()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--fmu", type=Path, default=Path("dist/TWIP.fmu"))
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--cycles", type=int, default=1000)
    args = parser.parse_args(argv)
    import tempfile

    from fmpy import extract

    with tempfile.TemporaryDirectory() as tmp:
        unzipped = Path(extract(str(args.fmu), tmp))
        result = soak(unzipped, args.steps)
        psi, psi_dot = exact_yaw(args.steps)
        print(
            f"soak: {result.steps} steps of {STEP} s in {result.seconds:.1f} s "
            f"({result.seconds / result.steps * 1e6:.1f} us/step)"
        )
        print(
            f"  RSS {result.rss_start / 2**20:.1f} MiB -> {result.rss_end / 2**20:.1f} MiB, "
            f"largest growth {result.rss_peak_growth / 2**20:.2f} MiB"
        )
        print(
            f"  yaw {result.psi:.12g} rad vs exact {psi:.12g} rad: relative error "
            f"{abs(result.psi - psi) / abs(psi):.2e}; yaw rate error "
            f"{abs(result.psi_dot - psi_dot):.2e} rad/s"
        )
        print(f"  |phi| <= {result.phi_max:.1e} rad, |x| <= {result.x_max:.1e} m")
        before, after = cycles(unzipped, args.cycles)
        print(
            f"cycles: {args.cycles} instantiate/free, RSS {before / 2**20:.1f} MiB -> "
            f"{after / 2**20:.1f} MiB ({(after - before) / args.cycles:.0f} bytes per cycle)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

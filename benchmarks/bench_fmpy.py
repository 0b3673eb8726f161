"""Cost per 1 ms communication step of dist/TWIP.fmu in fmpy, against a do-nothing floor.

The floor is the same slave (same variables, same getReal path, same outputs recorded) with an
empty doStep, built into a second FMU and run through the same fmpy call in the same process.
Fixed costs (instantiation, initialization) cancel: each figure is the difference between a run to
2.05 s and a run to 0.05 s of the paper's tilt test (phi0 = 1e-4 rad, zero torque, no fall),
divided by the 2000 steps between them; the minimum over interleaved repetitions is reported.
With ``--callgrind`` the same difference is also counted in CPU instructions under valgrind
(repeatable on a shared, noisy machine; slower). Run with `make bench`; it prints figures, it
asserts nothing.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from fmpy import extract, simulate_fmu

from twip_fmu.build.fmu import build_fmu

STEP = 1e-3
LONG, SHORT = 2.05, 0.05


def _run(unzipped: str, stop: float) -> float:
    start = time.perf_counter()
    simulate_fmu(unzipped, start_values={"phi": 1e-4}, stop_time=stop, output_interval=STEP)
    return time.perf_counter() - start


def per_step(unzipped: str, repeats: int) -> float:
    """Seconds per communication step, fixed costs removed."""
    long = min(_run(unzipped, LONG) for _ in range(repeats))
    short = min(_run(unzipped, SHORT) for _ in range(repeats))
    return (long - short) / round((LONG - SHORT) / STEP)


_RUN = (
    "import sys; from fmpy import simulate_fmu; simulate_fmu(sys.argv[1], "
    "start_values={'phi': 1e-4}, stop_time=float(sys.argv[2]), output_interval=1e-3)"
)


def callgrind_instructions(command: Sequence[str]) -> int:
    """CPU instructions of the process ``command`` (a command line) under callgrind."""
    err = subprocess.run(
        ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", *command],
        capture_output=True,
        text=True,
        check=True,
    ).stderr
    match = re.search(r"refs:\s+([\d,]+)", err)
    assert match, err
    return int(match.group(1).replace(",", ""))


def instructions(unzipped: str, stop: float) -> int:
    """CPU instructions of a whole run under callgrind."""
    return callgrind_instructions([sys.executable, "-c", _RUN, unzipped, str(stop)])


def instructions_per_step(unzipped: str, repeats: int = 3) -> float:
    # A process's start-up varies by tens of millions of instructions from run to run (imports,
    # allocation patterns), so each end takes the minimum of a few runs.
    steps = round((LONG - SHORT) / STEP)
    long = min(instructions(unzipped, LONG) for _ in range(repeats))
    short = min(instructions(unzipped, SHORT) for _ in range(repeats))
    return (long - short) / steps


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument(
        "--callgrind", action="store_true", help="also count instructions per step under valgrind"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        plant = extract(str(build_fmu(Path(tmp) / "TWIP.fmu")), str(Path(tmp) / "plant"))
        floor = extract(
            str(build_fmu(Path(tmp) / "floor.fmu", slave_class="TWIPFloor")),
            str(Path(tmp) / "floor"),
        )
        _run(plant, SHORT), _run(floor, SHORT)  # warm up imports and caches
        results: dict[str, list[float]] = {"plant": [], "floor": []}
        for _ in range(3):  # interleave so that machine noise hits both alike
            results["floor"].append(per_step(floor, args.repeats))
            results["plant"].append(per_step(plant, args.repeats))
        counted = None
        if args.callgrind and shutil.which("valgrind"):
            counted = (instructions_per_step(floor), instructions_per_step(plant))
    floor_us = min(results["floor"]) * 1e6
    plant_us = min(results["plant"]) * 1e6
    print("fmpy.simulate_fmu, 1 ms communication step, tilt test (phi0 = 1e-4 rad), all outputs")
    print(f"  do-nothing floor : {floor_us:7.2f} us/step")
    print(f"  TWIP plant       : {plant_us:7.2f} us/step")
    print(f"  ratio plant/floor: {plant_us / floor_us:7.3f}   (target <= 1.5)")
    if counted is not None:
        print("instructions per step (valgrind callgrind, same runs)")
        print(f"  do-nothing floor : {counted[0]:9.0f}")
        print(f"  TWIP plant       : {counted[1]:9.0f}")
        print(f"  ratio plant/floor: {counted[1] / counted[0]:9.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

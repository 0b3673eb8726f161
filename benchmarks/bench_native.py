"""Cost per 1 ms communication step: the native FMU against the Python FMU, in two hosts.

(a) fmpy: ``fmpy.simulate_fmu`` on the paper's tilt test (phi0 = 1e-4 rad, zero torque, no fall
    within the run), every output recorded; the difference between a run to 2.05 s and one to
    0.05 s, over the 2000 steps between them (bench_fmpy.py's method), minimum of repetitions.
(b) A native C host, benchmarks/host_loop.c: dlopen the binary, doStep and getReal of every Real
    output per step, the stepping loop timed alone (instantiation and initialization excluded).
    The Python FMU gets its libpython through LD_PRELOAD and PYTHONHOME, as any host without
    Python must give it.

Each FMU is measured beside its do-nothing floor (same variables, same calls, an empty doStep):
``TWIP_native_floor`` for the native FMU, ``TWIPFloor`` for the Python one. Targets: the native
FMU at most 1 us per step in the C host, and within 1.2x of its floor in fmpy. With
``--callgrind`` the C host's native figures are also counted in CPU instructions (valgrind),
which a shared, noisy machine does not disturb. It prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bench_fmpy import LONG, SHORT, STEP, callgrind_instructions, per_step
from fmpy import extract, read_model_description

from twip_fmu.build.fmu import build_fmu
from twip_fmu.build.native.build import C_DIR, build_native_fmu
from twip_fmu.model.variables import VALUE_REFERENCE, VARIABLES
from twip_fmu.simulate.importers import host_python_environment

HOST_SOURCE = Path(__file__).with_name("host_loop.c")
HOST_STEPS = round(LONG / STEP)
OUTPUTS = ",".join(
    str(VALUE_REFERENCE[v.name]) for v in VARIABLES if v.causality == "output" and v.type == "Real"
)


@dataclass(frozen=True)
class Fmu:
    label: str
    unzipped: Path
    python: bool  #: a pythonfmu FMU: the C host must preload libpython


def compile_host(folder: Path) -> Path:
    exe = folder / "host_loop"
    subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Wpedantic",
            "-Werror",
            "-I",
            str(C_DIR),
            # The FMI headers, which host_loop.c names without their folder.
            "-I",
            str(C_DIR / "third_party"),
            "-o",
            str(exe),
            str(HOST_SOURCE),
            "-ldl",
        ],
        check=True,
    )
    return exe


def host_command(exe: Path, fmu: Fmu, steps: int) -> list[str]:
    md = read_model_description(str(fmu.unzipped))
    identifier = md.coSimulation.modelIdentifier
    library = fmu.unzipped / "binaries" / "linux64" / f"{identifier}.so"
    return [
        str(exe),
        str(library),
        md.guid,
        (fmu.unzipped / "resources").as_uri(),
        str(steps),
        repr(STEP),
        f"{VALUE_REFERENCE['phi']}=0.0001",
        OUTPUTS,
    ]


def host_per_step(exe: Path, fmu: Fmu, repeats: int) -> float:
    """Seconds per step in the C host, the minimum over ``repeats`` processes."""
    env = host_python_environment() if fmu.python else None
    best = float("inf")
    for _ in range(repeats):
        out = subprocess.run(
            host_command(exe, fmu, HOST_STEPS), capture_output=True, text=True, env=env, check=True
        ).stdout
        match = re.search(r"ns_per_step (\S+)", out)
        assert match, out
        best = min(best, float(match.group(1)) * 1e-9)
    return best


def host_instructions_per_step(exe: Path, fmu: Fmu) -> float:
    """CPU instructions per step in the C host under callgrind, fixed costs removed."""

    def count(steps: int) -> int:
        return callgrind_instructions(host_command(exe, fmu, steps))

    short = round(SHORT / STEP)
    return (count(HOST_STEPS) - count(short)) / (HOST_STEPS - short)


def _row(label: str, values: Sequence[float], unit: str = "us") -> str:
    cells = "".join(f"{v * 1e6:12.3f}" if unit == "us" else f"{v:12.0f}" for v in values)
    return f"  {label:<24}{cells}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument(
        "--callgrind",
        action="store_true",
        help="also count the C host's instructions per step under valgrind",
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="twip_bench_native_") as tmp:
        folder = Path(tmp)

        def unzip(path: Path) -> Path:
            return Path(extract(str(path), str(folder / path.stem)))

        fmus = {
            "native": Fmu(
                "native", unzip(build_native_fmu(folder / "TWIP_native.fmu", win64=False)), False
            ),
            "native floor": Fmu(
                "native floor",
                unzip(
                    build_native_fmu(folder / "TWIP_native_floor.fmu", do_nothing=True, win64=False)
                ),
                False,
            ),
            "python": Fmu("python", unzip(build_fmu(folder / "TWIP.fmu")), True),
            "python floor": Fmu(
                "python floor",
                unzip(build_fmu(folder / "TWIP_floor.fmu", slave_class="TWIPFloor")),
                True,
            ),
        }
        exe = compile_host(folder)
        for fmu in fmus.values():  # warm up imports, caches and the page cache
            per_step(str(fmu.unzipped), 1)
        fmpy_cost = {name: float("inf") for name in fmus}
        host_cost = {name: float("inf") for name in fmus}
        for _ in range(3):  # interleaved, so that machine noise hits every FMU alike
            for name, fmu in fmus.items():
                fmpy_cost[name] = min(fmpy_cost[name], per_step(str(fmu.unzipped), args.repeats))
                host_cost[name] = min(host_cost[name], host_per_step(exe, fmu, args.repeats))
        counted = None
        if args.callgrind and shutil.which("valgrind"):
            counted = {
                name: host_instructions_per_step(exe, fmus[name])
                for name in ("native", "native floor")
            }

    print("Cost per 1 ms communication step, tilt test (phi0 = 1e-4 rad), all Real outputs read")
    print(f"  {'':<24}{'fmpy':>12}{'C host':>12}")
    for name in fmus:
        print(_row(f"{name} [us]", (fmpy_cost[name], host_cost[name])))
    print("ratios")
    print(
        f"  {'native / native floor':<24}{fmpy_cost['native'] / fmpy_cost['native floor']:12.3f}"
        f"{host_cost['native'] / host_cost['native floor']:12.3f}   (target in fmpy <= 1.2)"
    )
    print(
        f"  {'python / native':<24}{fmpy_cost['python'] / fmpy_cost['native']:12.1f}"
        f"{host_cost['python'] / host_cost['native']:12.1f}"
    )
    print(
        f"  {'python / python floor':<24}{fmpy_cost['python'] / fmpy_cost['python floor']:12.3f}"
        f"{host_cost['python'] / host_cost['python floor']:12.3f}"
    )
    verdict = "meets" if host_cost["native"] <= 1e-6 else "misses"
    print(
        f"native in the C host: {host_cost['native'] * 1e9:.0f} ns per step, {verdict} the "
        "1 us target"
    )
    if counted is not None:
        print("instructions per step in the C host (valgrind callgrind)")
        for name, value in counted.items():
            print(_row(name, (value,), unit="count"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

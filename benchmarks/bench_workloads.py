"""The real workloads of the plant FMU, each as a ratio measured in one run beside its target.

1. driven: fmpy ``simulate_fmu`` at a 1 ms step with the torques changing every step (a sine on
   each wheel; upright at the start, the body does not fall within the run), ``x`` and ``phi``
   recorded; the Python plant against a minimal do-nothing
   pythonfmu FMU with the plant's inputs and the same outputs (built here from ``_FLOOR``), and
   against the native FMU;
2. tilt: the paper's tilt test (phi0 = 1e-4 rad, zero torque) through the same path, against the
   same minimal floor and against ``TWIPFloor`` (the plant's slave with an empty doStep);
3. closed loop: plant + LQR controller through ``twip_fmu.simulate.cosim.drive`` (the project's
   master), against two do-nothing FMUs with the same interfaces through the same master: the
   Python FMUs, the native plant with the Python controller, the native plant with the native
   controller (``twip_fmu.build.native.controller``), the last through the compiled master
   (``twip_fmu.simulate.cmaster``, what ``drive`` takes for two native FMUs) and, for
   comparison, through the Python master;
4. sweep throughput: closed-loop runs per second per worker, ``sweep.run_case`` on the cases of
   ``scenarios/sweeps/recovery_monte_carlo.toml`` in this process (what one Dask worker does),
   for the same three pairs; native plant + native controller against the Python FMUs;
5. start-up: ``twip-fmu --help`` and ``python -c "import twip_fmu"``, wall time of a process;
6. growth: the cost per step along one long run (an LQR law in the host keeps the robot up and
   a to-and-fro yaw torque on top keeps it moving, so the torques change every step; windows of
   steps timed along the run) and with the number of instances stepped side by side in one
   process.

Per-step figures remove fixed costs (instantiation, initialization): the difference between a
long and a short run over the steps between them; the fmpy runs reuse one instance per FMU
(``fmi2Reset`` between runs, untimed) and its model description, so that the swings of those
fixed costs stay out of the difference (``FmpyWorkload``). Every figure is the best of interleaved
rounds (noise on a shared machine only adds time); the spread says how single rounds varied
(worst round / best round of the ratio). ``--quick`` runs in under a minute. It prints figures
and asserts nothing; `make bench` runs it.

``--callgrind`` also counts CPU instructions (valgrind's callgrind), which the machine's load
does not change: each workload runs in a child process under ``valgrind --tool=callgrind
--collect-atstart=no`` that counts only the measured runs (``regions.c``'s client requests
around them; start-up, imports and warm-up are not counted), per step as in wall time (long run
minus short run); the sweep's runs per second become instructions per run. Each ratio is then
printed twice, wall and instructions, against its target.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description, simulate_fmu

from twip_fmu.build.controller import build_controller_fmu
from twip_fmu.build.fmu import build_fmu
from twip_fmu.build.native.build import build_native_fmu
from twip_fmu.build.native.controller import build_native_controller_fmu
from twip_fmu.control.lqr import design_lqr
from twip_fmu.fmu.controller import Law, wheel_torques
from twip_fmu.simulate.cosim import MasterChoice, Port, drive

STEP = 1e-3
ROOT = Path(__file__).resolve().parent.parent
SWEEP = ROOT / "scenarios" / "sweeps" / "recovery_monte_carlo.toml"

# A do-nothing pythonfmu slave with the given variables: the floor of the pythonfmu + fmpy path.
# Only what pythonfmu itself does per call is left: its getters and setters, an empty doStep.
_FLOOR = """
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for kind, name, causality, variability in {variables!r}:
            setattr(self, name, False if kind == "Boolean" else 0.0)
            cls = Boolean if kind == "Boolean" else Real
            self.register_variable(cls(name, causality=Fmi2Causality[causality],
                                       variability=Fmi2Variability[variability]))

    def do_step(self, current_time, step_size):
        return True
"""


def build_floor(folder: Path, name: str, variables: Sequence[tuple[str, str, str, str]]) -> str:
    """A do-nothing FMU with ``(type, name, causality, variability)`` variables, unzipped."""
    from pythonfmu import FmuBuilder

    script = folder / f"{name}.py"
    script.write_text(_FLOOR.format(name=name, variables=list(variables)), encoding="utf-8")
    fmu = FmuBuilder.build_FMU(script, dest=folder)
    return extract(str(fmu), str(folder / f"{name}_unzipped"))


def interface_of(unzipped: str) -> list[tuple[str, str, str, str]]:
    """The inputs and outputs of an FMU (what a master connects), as ``build_floor`` takes them;
    parameters and states with start values become tunable parameters, so that the same start
    values can be set."""
    md = read_model_description(unzipped)
    out = []
    for v in md.modelVariables:
        if v.causality in ("input", "output"):
            variability = "discrete" if v.type == "Boolean" else "continuous"
            if v.causality == "output" and v.initial == "exact":
                out.append((v.type, v.name, "parameter", "tunable"))
            else:
                out.append((v.type, v.name, v.causality, variability))
        elif v.causality == "parameter":
            out.append((v.type, v.name, "parameter", "tunable"))
    return out


# -- measurements -----------------------------------------------------------------------------

RECORDED = ["x", "phi"]


def driven_input(stop: float) -> np.ndarray:
    t = np.arange(round(stop / STEP) + 1) * STEP
    table = np.zeros(len(t), dtype=[("time", float), ("tau_L", float), ("tau_R", float)])
    table["time"] = t
    # Mostly a turn (opposite torques), with a small common part: the body tilts as in the
    # tilt test and does not fall within the run, so every step integrates.
    table["tau_L"] = 0.2 * np.sin(7.0 * t) + 0.0005 * np.sin(5.0 * t)
    table["tau_R"] = -0.2 * np.sin(7.0 * t) + 0.0005 * np.sin(3.0 * t + 1.0)
    return table


class FmpyWorkload:
    """``fmpy.simulate_fmu`` runs of one FMU on one instance (``fmi2Reset`` between runs, not
    timed), with its model description read once and the driven input tables made once: a
    timed run is fmpy's from ``setupExperiment`` to ``terminate``. Instantiating (for a
    pythonfmu FMU: starting its slave, a few ms) and reading the XML are fixed costs that the
    long-minus-short difference removes anyway, but their swings do not cancel, and at a few
    us a step over 2000 steps they made the tilt figure swing by a third between runs."""

    def __init__(self, unzipped: str, driven: bool, starts: dict[str, float]) -> None:
        self.unzipped, self.driven, self.starts = unzipped, driven, starts
        self.md = read_model_description(unzipped)
        self.fmu = instance(unzipped, self.md)
        self.inputs: dict[float, np.ndarray] = {}
        self.used = False

    def run(self, stop: float) -> float:
        """Wall time of one run to ``stop``."""
        kwargs: dict[str, Any] = {}
        if self.driven:
            kwargs["input"] = self.inputs.setdefault(stop, driven_input(stop))
        if self.used:
            self.fmu.reset()
        self.used = True
        start = time.perf_counter()
        simulate_fmu(
            self.unzipped,
            start_values=self.starts,
            stop_time=stop,
            output_interval=STEP,
            output=RECORDED,
            model_description=self.md,
            fmu_instance=self.fmu,
            **kwargs,
        )
        return time.perf_counter() - start

    def per_step(self, long: float, repeats: int) -> float:
        """Seconds per communication step: (long run - short run) / steps between them, each
        the best of ``repeats``, long and short runs alternating."""
        short = 0.05
        t_long = t_short = math.inf
        for _ in range(repeats):
            t_long = min(t_long, self.run(long))
            t_short = min(t_short, self.run(short))
        return (t_long - t_short) / round((long - short) / STEP)

    def close(self) -> None:
        self.fmu.freeInstance()


def instance(unzipped: str, md: Any) -> Any:
    """An instance through fmpy's ``instantiate_fmu``: fmpy's default callbacks (the native
    FMUs need their memory functions), logging off. Not ``cosim.instantiate``, which turns
    logging on: the sweep needs it for the slaves' messages, but a pythonfmu slave pays for it
    in every call."""
    from fmpy.simulation import instantiate_fmu

    return instantiate_fmu(unzipped, md, fmi_type="CoSimulation")


Pair = tuple[tuple[str, Any], tuple[str, Any]]


def loop_run(
    pair: Pair, stop: float, starts: dict[str, float], master: MasterChoice = "auto"
) -> float:
    """One closed loop through ``cosim.drive`` on fresh instances; wall time of the drive."""
    ports = [Port(instance(u, md), md) for u, md in pair]
    start = time.perf_counter()
    drive(ports[0], ports[1], stop_time=stop, step=STEP, plant_starts=starts, master=master)
    elapsed = time.perf_counter() - start
    for p in ports:
        p.fmu.terminate()
        p.fmu.freeInstance()
    return elapsed


def loop_per_step(
    pair: Pair, starts: dict[str, float], long: float, repeats: int, master: MasterChoice = "auto"
) -> float:
    short = 0.05
    t_long = min(loop_run(pair, long, starts, master) for _ in range(repeats))
    t_short = min(loop_run(pair, short, starts, master) for _ in range(repeats))
    return (t_long - t_short) / round((long - short) / STEP)


def sweep_rate(plant_fmu: Path, controller_fmu: Path, runs: int) -> float | str:
    """Closed-loop runs per second of one worker (``sweep.run_case`` in this process), or why
    the runs failed."""
    from twip_fmu.sweep.execute import make_plan
    from twip_fmu.sweep.runs import run_case
    from twip_fmu.sweep.spec import load_sweep

    sweep = load_sweep(SWEEP)
    plan = make_plan(sweep, plant_fmu, controller=controller_fmu)
    cases = sweep.cases()[: runs + 1]
    run_case(plan, cases[0])  # the worker's first run unzips and instantiates the FMUs
    start = time.perf_counter()
    for case in cases[1:]:
        row = run_case(plan, case)
        if row.error:
            return f"failed: {row.error:.120}"
    return runs / (time.perf_counter() - start)


def startup(command: list[str], repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        best = min(best, time.perf_counter() - start)
    return best


#: The growth runs' extra wheel torque (N m, opposite on the two wheels: the robot turns to and fro
#: while the law holds it up) and its angular frequency (rad/s).
GROWTH_PUSH, GROWTH_RATE = 0.05, 2.0


def _stepper(unzipped: str) -> tuple[Any, Callable[[int], None]]:
    """An instance held up by the LQR law computed in the host, and ``advance(steps)``."""
    from twip_fmu.model.variables import VALUE_REFERENCE as VR

    md = read_model_description(unzipped)
    fmu = instance(unzipped, md)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([VR["phi"]], [0.1])
    fmu.exitInitializationMode()
    design = design_lqr()
    values = design.fmu_start_values()
    law = Law(**{**values, "track_speed": bool(values["track_speed"])})  # type: ignore[arg-type]
    measured = [VR[n] for n in ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")]
    torque = [VR["tau_L"], VR["tau_R"]]
    state = {"k": 0}
    refs = (0.0, 0.0, 0.0)

    def advance(steps: int) -> None:
        first = state["k"]
        for k in range(first, first + steps):
            tau_L, tau_R, _ = wheel_torques(law, fmu.getReal(measured), refs)
            # A load that keeps the robot moving: without it the state decays to exactly 0 and
            # the inputs stop changing (the plant answers from its dense output, a cheaper path).
            push = GROWTH_PUSH * math.sin(k * STEP * GROWTH_RATE)
            fmu.setReal(torque, [tau_L + push, tau_R - push])
            fmu.doStep(k * STEP, STEP)
        state["k"] = first + steps

    return fmu, advance


def along_a_run(unzipped: str, steps: int, windows: int, window: int) -> list[float]:
    """Seconds per step in ``windows`` windows of ``window`` steps spread over ``steps``."""
    fmu, advance = _stepper(unzipped)
    gap = steps // windows - window
    costs = []
    for _ in range(windows):
        start = time.perf_counter()
        advance(window)
        costs.append((time.perf_counter() - start) / window)
        advance(gap)
    fmu.terminate()
    fmu.freeInstance()
    return costs


def with_instances(unzipped: str, count: int, steps: int) -> float:
    """Seconds per step per instance with ``count`` instances stepped in turn."""
    pairs = [_stepper(unzipped) for _ in range(count)]
    for _, advance in pairs:
        advance(50)
    start = time.perf_counter()
    for _ in range(steps // 50):
        for _, advance in pairs:
            advance(50)
    cost = (time.perf_counter() - start) / (count * (steps // 50) * 50)
    for fmu, _ in pairs:
        fmu.terminate()
        fmu.freeInstance()
    return cost


# -- instruction counts (--callgrind) ----------------------------------------------------------

REGIONS_SOURCE = Path(__file__).with_name("regions.c")
REGIONS_FLAGS = ("-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC")
#: The runs counted under callgrind: shorter than the wall-time ones (valgrind runs Python some
#: 50 times slower), the same difference of a long and a short run.
COUNT_LONG, COUNT_SHORT = 0.55, 0.05


def compile_regions(folder: Path) -> Path:
    library = folder / "regions.so"
    subprocess.run(
        ["gcc", *REGIONS_FLAGS, "-o", str(library), str(REGIONS_SOURCE)],
        check=True,
    )
    return library


def count_child(spec: dict[str, Any]) -> None:
    """In the child under callgrind: warm up, then each counted run between the regions'
    client requests (``regions.c``)."""
    regions = ctypes.CDLL(spec["regions"])

    def counted(run: Callable[[], object]) -> None:
        regions.twip_bench_begin()
        run()
        regions.twip_bench_end()

    kind = spec["kind"]
    if kind == "fmpy":
        workload = FmpyWorkload(spec["unzipped"], spec["driven"], spec["starts"])
        workload.run(COUNT_SHORT)
        counted(lambda: workload.run(COUNT_LONG))
        counted(lambda: workload.run(COUNT_SHORT))
    elif kind == "loop":
        first, second = spec["pair"]
        pair: Pair = (
            (first, read_model_description(first)),
            (second, read_model_description(second)),
        )
        starts, master = spec["starts"], spec["master"]
        loop_run(pair, COUNT_SHORT, starts, master)
        counted(lambda: loop_run(pair, COUNT_LONG, starts, master))
        counted(lambda: loop_run(pair, COUNT_SHORT, starts, master))
    elif kind == "sweep":
        from twip_fmu.sweep.execute import make_plan
        from twip_fmu.sweep.runs import _ready, run_case
        from twip_fmu.sweep.spec import load_sweep

        sweep = load_sweep(SWEEP)
        plan = make_plan(sweep, spec["plant"], controller=spec["controller"])
        assert plan.controller is not None
        _ready(plan.fmu), _ready(plan.controller)  # unzipped and instantiated, not counted
        case = sweep.cases()[1]
        counted(lambda: run_case(plan, case))
    else:
        raise ValueError(f"count kind {kind!r}: valid are fmpy, loop, sweep")


def count(spec: dict[str, Any], folder: Path) -> list[int]:
    """The instructions of each counted run of ``count_child(spec)``, in order."""
    out = folder / f"callgrind.{len(list(folder.glob('callgrind.*')))}"
    subprocess.run(
        [
            "valgrind",
            "--tool=callgrind",
            "--collect-atstart=no",
            f"--callgrind-out-file={out}",
            sys.executable,
            __file__,
            "--count-child",
            json.dumps(spec),
        ],
        check=True,
        capture_output=True,
    )
    counts = []
    for part in range(1, 10):
        dump = out.with_name(f"{out.name}.{part}")
        if not dump.is_file():
            break
        match = re.search(r"^summary:\s+(\d+)", dump.read_text(), re.MULTILINE)
        assert match, dump
        counts.append(int(match.group(1)))
    return counts


def count_per_step(spec: dict[str, Any], folder: Path) -> float:
    long, short = count(spec, folder)
    return (long - short) / round((COUNT_LONG - COUNT_SHORT) / STEP)


# -- the table --------------------------------------------------------------------------------


@dataclass
class Ratio:
    """``best``: the ratio of the two best figures; ``rounds``: the ratio in each round;
    ``counted``: the ratio of instruction counts, if counted."""

    label: str
    target: str
    best: float
    rounds: list[float]
    counted: float | None = None

    def line(self) -> str:
        low, high = min(self.rounds), max(self.rounds)
        instructions = f"{self.counted:6.2f}x" if self.counted is not None else "      -"
        return (
            f"  {self.label:<58} {self.best:6.2f}x {instructions}  {self.target:<8} "
            f"(single rounds {low:.2f}-{high:.2f})"
        )


#: The ratios: label, target, numerator and denominator figure.
RATIOS = (
    ("1. driven: Python plant / minimal floor", "<= 2.0", "plant_driven", "min_driven"),
    ("   driven: Python plant / native plant", "(info)", "plant_driven", "native_driven"),
    ("   driven: native plant / minimal floor", "(info)", "native_driven", "min_driven"),
    ("2. tilt: Python plant / minimal floor", "<= 1.3", "plant_tilt", "min_tilt"),
    ("   tilt: Python plant / TWIPFloor (same slave)", "<= 1.5", "plant_tilt", "same_tilt"),
    ("3. closed loop: Python FMUs / do-nothing FMUs", "<= 3.0", "python_loop", "floor_loop"),
    (
        "   closed loop: native plant + Python LQR / do-nothing",
        "(info)",
        "native_loop",
        "floor_loop",
    ),
    (
        "   closed loop: native + native LQR, compiled / do-nothing",
        "(info)",
        "all_native_loop",
        "floor_loop",
    ),
    (
        "   closed loop: native + native LQR, Python master / do-n.",
        "(info)",
        "all_native_python_master",
        "floor_loop",
    ),
    (
        "   closed loop: Python FMUs / native + native LQR, compiled",
        "(info)",
        "python_loop",
        "all_native_loop",
    ),
    (
        "   closed loop: Python master / compiled master (native)",
        "(info)",
        "all_native_python_master",
        "all_native_loop",
    ),
)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="fewer, shorter rounds (< 1 min)")
    parser.add_argument(
        "--callgrind",
        action="store_true",
        help="also count instructions under valgrind (steady on a loaded machine; minutes)",
    )
    parser.add_argument("--count-child", help=argparse.SUPPRESS)  # the counted child's spec
    args = parser.parse_args(argv)
    if args.count_child:
        count_child(json.loads(args.count_child))
        return 0
    if args.callgrind and not shutil.which("valgrind"):
        parser.error("--callgrind needs valgrind on PATH (apt-get install valgrind)")
    quick = args.quick
    rounds, repeats, long = (2, 2, 1.05) if quick else (7, 5, 2.05)
    tilt = {"phi": 1e-4}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        plant_fmu = build_fmu(tmp / "TWIP.fmu")
        native_fmu = build_native_fmu(tmp / "TWIP_native.fmu")
        controller_fmu = build_controller_fmu(tmp / "TWIP_LQR.fmu")
        native_controller_fmu = build_native_controller_fmu(
            tmp / "TWIP_LQR_native.fmu", win64=False
        )
        plant = extract(str(plant_fmu), str(tmp / "plant"))
        native = extract(str(native_fmu), str(tmp / "native"))
        controller = extract(str(controller_fmu), str(tmp / "controller"))
        native_controller = extract(str(native_controller_fmu), str(tmp / "native_controller"))
        same_slave = extract(
            str(build_fmu(tmp / "floor.fmu", slave_class="TWIPFloor")), str(tmp / "same_slave")
        )
        minimal = build_floor(
            tmp,
            "MinimalFloor",
            [
                ("Real", "tau_L", "input", "continuous"),
                ("Real", "tau_R", "input", "continuous"),
                ("Real", "x", "output", "continuous"),
                ("Real", "phi", "output", "continuous"),
            ],
        )
        plant_floor = build_floor(tmp, "PlantFloor", interface_of(plant))
        controller_floor = build_floor(tmp, "ControllerFloor", interface_of(controller))
        mds = {
            u: read_model_description(u)
            for u in (plant, native, controller, native_controller, plant_floor, controller_floor)
        }
        loop_starts = {"phi": 0.1}
        # figure -> (plant, controller) unzipped, master
        loops: dict[str, tuple[tuple[str, str], MasterChoice]] = {
            "floor_loop": ((plant_floor, controller_floor), "auto"),
            "python_loop": ((plant, controller), "auto"),
            "native_loop": ((native, controller), "auto"),
            "all_native_loop": ((native, native_controller), "auto"),
            "all_native_python_master": ((native, native_controller), "python"),
        }
        # figure -> unzipped, driven, start values
        fmpy_runs: dict[str, tuple[str, bool, dict[str, float]]] = {
            "min_driven": (minimal, True, {}),
            "plant_driven": (plant, True, {}),
            "native_driven": (native, True, {}),
            "min_tilt": (minimal, False, {}),
            "same_tilt": (same_slave, False, tilt),
            "plant_tilt": (plant, False, tilt),
        }

        per: dict[str, list[float]] = {}

        def pair_of(units: tuple[str, str]) -> Pair:
            return ((units[0], mds[units[0]]), (units[1], mds[units[1]]))

        workloads = {key: FmpyWorkload(*spec) for key, spec in fmpy_runs.items()}
        for workload in workloads.values():  # warm up imports and caches
            workload.run(0.05)
        for _ in range(rounds):  # interleaved: machine noise hits every figure alike
            for key, workload in workloads.items():
                per.setdefault(key, []).append(workload.per_step(long, repeats))
            for key, (units, master) in loops.items():
                per.setdefault(key, []).append(
                    loop_per_step(pair_of(units), loop_starts, long, repeats, master)
                )

        for workload in workloads.values():
            workload.close()
        counted: dict[str, float] = {}
        sweep_counts: dict[str, float] = {}
        if args.callgrind:
            regions = str(compile_regions(tmp))
            for key, (u, driven, starts) in fmpy_runs.items():
                spec = {"kind": "fmpy", "unzipped": str(u), "driven": driven, "starts": starts}
                counted[key] = count_per_step({**spec, "regions": regions}, tmp)
            for key, (units, master) in loops.items():
                spec = {"kind": "loop", "pair": [str(u) for u in units], "starts": loop_starts}
                counted[key] = count_per_step({**spec, "master": master, "regions": regions}, tmp)
            for key, (p, c) in {
                "python": (plant_fmu, controller_fmu),
                "native": (native_fmu, native_controller_fmu),
            }.items():
                spec = {"kind": "sweep", "plant": str(p), "controller": str(c)}
                (sweep_counts[key],) = count({**spec, "regions": regions}, tmp)

        def ratio(label: str, target: str, a: str, b: str) -> Ratio:
            rounds_ = [x / y for x, y in zip(per[a], per[b], strict=True)]
            instructions = counted[a] / counted[b] if counted else None
            return Ratio(label, target, min(per[a]) / min(per[b]), rounds_, instructions)

        table = [ratio(*r) for r in RATIOS]
        runs = 2 if quick else 5
        rates = {
            "Python plant + Python LQR": sweep_rate(plant_fmu, controller_fmu, runs),
            "native plant + Python LQR": sweep_rate(native_fmu, controller_fmu, runs),
            "native plant + native LQR": sweep_rate(native_fmu, native_controller_fmu, runs),
        }
        twip = shutil.which("twip-fmu", path=str(Path(sys.executable).parent)) or "twip-fmu"
        n_start = 3 if quick else 7
        help_time = startup([twip, "--help"], n_start)
        import_time = startup([sys.executable, "-c", "import twip_fmu"], n_start)
        bare_time = startup([sys.executable, "-c", "pass"], n_start)
        long_steps = 100_000 if quick else 1_000_000
        along = along_a_run(plant, long_steps, 10, 2000)
        one = with_instances(plant, 1, 2000 if quick else 10000)
        many = with_instances(plant, 8, 2000 if quick else 10000)

    us = {k: min(v) * 1e6 for k, v in per.items()}
    print(
        f"Workloads at a {STEP * 1e3:g} ms communication step, best of {rounds} interleaved "
        f"rounds{' (--quick)' if quick else ''}"
    )
    print("  us per step: " + ", ".join(f"{k} {v:.1f}" for k, v in us.items()))
    if counted:
        print("  instructions per step: " + ", ".join(f"{k} {v:,.0f}" for k, v in counted.items()))
    print(f"  {'ratio':<58} {'wall':>7} {'instr':>7}  {'target':<8}")
    for r in table:
        print(r.line())
    print(f"4. sweep (recovery_monte_carlo, closed loop, one worker, this process, {runs} runs):")
    for label, rate in rates.items():
        text = f"{rate:6.2f} runs/s per worker" if isinstance(rate, float) else rate
        print(f"     {label} : {text}")
    python_rate = rates["Python plant + Python LQR"]
    native_rate = rates["native plant + native LQR"]
    if isinstance(python_rate, float) and isinstance(native_rate, float):
        print(
            f"     native plant + native LQR / Python FMUs: {native_rate / python_rate:.2f}x "
            "(target >= 5x)"
        )
    if sweep_counts:
        py, nat = sweep_counts["python"], sweep_counts["native"]
        print(
            f"     instructions per run: Python FMUs {py:,.0f}, native + native LQR {nat:,.0f}: "
            f"{py / nat:.1f}x (target >= 5x)"
        )
    print("5. start-up (wall time of a process, best of", n_start, "):")
    print(f"     python -c pass            : {bare_time * 1e3:7.1f} ms")
    print(f"     python -c 'import twip_fmu': {import_time * 1e3:7.1f} ms")
    print(f"     twip-fmu --help           : {help_time * 1e3:7.1f} ms")
    first, last = along[:3], along[-3:]
    print(f"6. growth: {long_steps} closed-loop steps (LQR in the host), 10 windows of 2000:")
    print("     us/step per window: " + " ".join(f"{c * 1e6:.1f}" for c in along))
    print(
        f"     last 3 / first 3 windows (best): {min(last) / min(first):.2f}x  (target ~1.0, flat)"
    )
    print(
        f"     8 instances / 1 instance, per step per instance: {many / one:.2f}x  "
        f"({one * 1e6:.1f} vs {many * 1e6:.1f} us; target ~1.0, flat)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Parameter sweeps and Monte Carlo runs of a scenario on Dask, one table row per run.

A sweep SPEC is a small TOML file (see ``scenarios/sweeps/*.toml``); top-level keys first, since
TOML puts every key after a ``[table]`` header into that table::

    name = "fall_time_grid"          # output files <out>/<name>.csv, .parquet, .png; default: stem
    title = "Fall time over body mass and CoG height"    # default: the scenario's title
    scenario = "../positive_tilt.toml"   # the scenario every run executes, relative to this file
    stop_time = 6.0                  # optional: override the scenario's stop time [s] ...
    step = 0.005                     # ... and communication step [s] (stop_time = k * step)
    runner = "open_loop"             # optional: how one run executes, a name in RUNNERS
    metrics = ["fall_time", "distance_to_fall", "fallen", "peak_phi_dot"]   # names in METRICS
    runs = 200                       # with [random]: draws per grid point (required)
    seed = 2011                      # with [random]: the seed (required)

    [start]                          # optional: start values for every run, over the scenario's
    phi = 1e-4

    [grid]                           # every combination of these values (the last varies fastest)
    m_B = [5, 10, 15, 20, 25, 30]                   # a list of values [table unit]
    d = { start = 0.1, stop = 0.4, num = 7 }        # or evenly spaced; spacing = "log" for a
                                                    # geometric series
    [random]                         # Monte Carlo: ``runs`` draws (at each grid point, if any)
    I_3 = { distribution = "normal", mean = 1.12, std = 0.05 }
    R = { distribution = "uniform", low = 0.1, high = 0.11 }
    L = { distribution = "lognormal", median = 0.2, sigma = 0.05 }   # sigma of ln(L)

    [plot]                           # optional
    metric = "fall_time"             # default: the first metric

Closed loop: ``runner = "closed_loop"`` takes a closed-loop scenario (``scenarios/closed_loop/``,
``twip_fmu.simulate.cosim``) and runs the plant with the LQR controller FMU (``--controller``,
default
``dist/TWIP_LQR.fmu``) through the same master as ``twip-fmu closed-loop``. ``design =
"nominal"`` (the default) designs the gains once, for the robot of the scenario and the sweep's
``[start]``, and keeps them for every run: how robust is that controller? ``design = "matched"``
designs them for each run's robot: what could a perfectly identified robot achieve? The
controller's torque limit ``tau_max`` [N.m] may be given in ``[start]`` or varied like a
parameter (the gains do not depend on it): which motors does the robot need? Metrics
for the closed loop: ``recovered``, ``settling_time`` (counted from the scenario's
``settle_from``), ``saturation_time``, and any metric whose columns the closed loop records
(``peak_torque`` is then over the applied torque, command plus disturbance).

Swept and ``[start]`` names are the parameters and states of ``twip_fmu.model.variables`` (torques
are
signals of the scenario's ``[inputs]``). Every grid value, every ``[start]`` value and the
centre and bounds of each distribution (normal ``mean``; uniform ``low`` and ``high``; lognormal
``median``) are checked with the variable's ``Variable.check`` when the spec is read; a problem
names the variable, and all problems of a spec are reported together. A distribution may still
draw a value outside the variable's range (a normal mass below zero): the FMU rejects it, that
run fails and its row says why.

Precedence of start values: the FMU's own, the scenario's parameter file, the scenario's
``[start]``, the sweep's ``[start]``, then the run's swept values. Of the scenario the sweep uses
the start values, inputs, stop time and step; its plots, summary, comparisons and hypotheses
belong to ``twip-fmu simulate`` and are not run.

Monte Carlo draws are made before anything runs, on the submitting process, from one NumPy
generator per variable seeded with ``(seed, crc32(name))``: the same spec gives the same cases
whatever the cluster, and adding a variable leaves the draws of the others unchanged. Run ids
count grid points in order, with the ``runs`` draws of a point consecutive.

Execution contract:

* Runs execute on ``dask.distributed`` (:func:`run_sweep`): a ``LocalCluster`` of one worker
  process per core, one thread each, by default (:func:`local_cluster`), or any cluster by its
  scheduler address. Worker processes, not threads: a pythonfmu FMU runs its slave in the
  interpreter of the process that loads it, so threads of one process share one GIL. Workers
  need ``twip_fmu`` (and fmpy) installed; the FMU file itself travels to them with the plan,
  which each worker receives once. Runs go to workers in small batches, one task each.
* Each process extracts an FMU (keyed by the SHA-256 of its bytes) once, and each worker thread
  instantiates it once and calls ``fmi2Reset`` between runs, as fmpy's parameter-variation
  example does (:func:`cache_info` counts this).
* A run that fails (the FMU rejects a value and refuses its ``doStep``, an exception, a worker
  that died) is a row with ``status = "error"`` and the message; it never stops the sweep and is
  never dropped. :func:`run_serial` runs the same cases in this process without Dask.
* Results (:class:`SweepResult`) have one row per run, in run order: ``run``, the swept values,
  the metrics, ``status`` and ``error``; :func:`write_outputs` writes them as CSV (an empty cell
  is no value: a failed run, or a metric that does not apply, such as the fall time of a robot
  that stays up), as Parquet if pyarrow is installed (null for no value, each column's unit and
  description in its metadata) and plots them. The same spec and FMU give the same table.

* A closed-loop sweep sends the controller FMU with the plan too; each worker thread keeps one
  instance of each FMU and resets both between runs. Each instance has its own logger (not
  fmpy's process-wide logger proxy, which would send the plant's messages to the controller's).

Extension points: a runner is any importable function ``(plant, plan, starts) -> RunOutput``
(see :func:`open_loop`, :func:`closed_loop`); add it to ``RUNNERS`` to name it in a spec (and to
``CLOSED_LOOP_RUNNERS`` if it takes a closed-loop scenario), and load a further FMU per worker
with :func:`fmu_instance`. A metric is a :class:`Metric` over :class:`RunOutput` (the result
table and the plant's log); add it to ``METRICS``; a spec may name it where its runner records
the columns it ``needs``.
"""

from __future__ import annotations

import argparse
import asyncio
import atexit
import csv
import difflib
import hashlib
import importlib.util
import itertools
import math
import os
import queue
import shutil
import signal
import sys
import tempfile
import threading
import zlib
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from contextlib import ExitStack
from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from time import perf_counter
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import numpy as np

from twip_fmu.analysis.linearize import parameters_from
from twip_fmu.control.lqr import PHI_SETTLED, design_lqr
from twip_fmu.io.files import (
    OutputError,
    ScenarioError,
    atomic_outputs,
    check_keys,
    check_name,
    check_outputs,
    finite_number,
    problem_report,
    read_toml,
)
from twip_fmu.io.ssv import MAX_REPORTED, SETTABLE, SsvError
from twip_fmu.model.controller_variables import CONTROLLER_BY_NAME
from twip_fmu.model.physics import Parameters
from twip_fmu.model.variables import BY_NAME, INPUTS, OUTPUTS, Variable
from twip_fmu.simulate.closed_loop import (
    ClosedLoopScenario,
    ClosedLoopScenarioError,
    load_closed_loop,
)
from twip_fmu.simulate.cosim import COLUMNS as CLOSED_LOOP_COLUMNS
from twip_fmu.simulate.cosim import DEFAULT_CONTROLLER, Port, built_parameters, drive, instantiate
from twip_fmu.simulate.scenario import (
    DEFAULT_FMU,
    DEFAULT_OUT,
    FALL_LOG,
    SCENARIO_DIR,
    InputSchedule,
    Scenario,
    input_schedule,
    load_scenario,
    result_table,
)
from twip_fmu.simulate.timegrid import grid_steps

if TYPE_CHECKING:
    from distributed import Client, LocalCluster

SWEEP_DIR = SCENARIO_DIR / "sweeps"

#: Variables a sweep may vary or start: the parameters and the states.
SWEEPABLE: dict[str, Variable] = {n: v for n, v in SETTABLE.items() if v.causality != "input"}
#: And in a closed loop, the controller's settings that are not its design: its torque limit.
CONTROLLER_SWEEPABLE: dict[str, Variable] = {"tau_max": CONTROLLER_BY_NAME["tau_max"]}

_INPUT_NAMES = tuple(v.name for v in INPUTS)
_OUTPUT_NAMES = tuple(v.name for v in OUTPUTS)
#: fmi2Discard: the first status that means the FMU did not do what it was asked.
_FMI2_DISCARD, _FMI2_FATAL = 2, 4
#: The plant's log line at the fall (twip_fmu.fmu.plant.TWIP.do_step), with its located instant.


class SweepError(ValueError):
    """A sweep spec (or a value given to the runner) is invalid; nothing has run. ``problems``
    lists every problem of a spec, one per entry (the message shows the first
    ``ssv.MAX_REPORTED`` and counts the rest)."""

    def __init__(self, message: str, problems: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.problems = tuple(problems)

    @classmethod
    def of(cls, path: Path, problems: Sequence[str]) -> SweepError:
        shown = list(problems[:MAX_REPORTED])
        if len(problems) > MAX_REPORTED:
            shown.append(f"... and {len(problems) - MAX_REPORTED} more")
        return cls(problem_report(path, "invalid sweep", shown), problems)


# ---------------------------------------------------------------------------------------------
# What one run gives, and the metrics over it


@dataclass(frozen=True)
class RunOutput:
    """One run: its result table and the plant's log.

    ``result`` has float columns ``time``, the applied inputs (``tau_L``, ``tau_R``) and the
    recorded outputs (``fallen`` as 0.0 / 1.0), one row per communication point, as the CSV of
    ``twip-fmu simulate`` has them. ``log`` is ``(status, message)`` per message the plant logged.
    A closed-loop run (:func:`closed_loop`) has the columns of ``cosim.COLUMNS`` instead, with
    ``tau_L``, ``tau_R`` the torques applied to the plant (the command plus the disturbance);
    ``settle_from`` is its scenario's start of the settling-time count.
    """

    result: np.ndarray
    log: tuple[tuple[int, str], ...] = ()
    settle_from: float = 0.0


@dataclass(frozen=True)
class Metric:
    """A number extracted from each run; NaN where it does not apply (no fall, no fall time)."""

    name: str
    unit: str
    description: str
    function: Callable[[RunOutput], float]
    #: The FMU outputs the function reads; they are recorded in each run.
    needs: tuple[str, ...] = ()


def _first_fallen(run: RunOutput) -> int | None:
    rows = np.flatnonzero(run.result["fallen"])
    return int(rows[0]) if len(rows) else None


def _fall_time(run: RunOutput) -> float:
    # The FMU locates the instant to ~1e-13 s and logs it; the first fallen row only bounds it
    # to a communication step.
    for _status, message in run.log:
        if (match := FALL_LOG.search(message)) is not None:
            return float(match.group(1))
    i = _first_fallen(run)
    return math.nan if i is None else float(run.result["time"][i])


def _distance_to_fall(run: RunOutput) -> float:
    i = _first_fallen(run)
    # The states freeze at the fall, so the first fallen row holds x at the fall itself.
    return math.nan if i is None else float(run.result["x"][i])


def _fallen(run: RunOutput) -> float:
    return float(run.result["fallen"][-1])


def _peak_torque(run: RunOutput) -> float:
    return float(max(np.max(np.abs(run.result[n])) for n in _INPUT_NAMES))


def _peak(name: str, run: RunOutput) -> float:
    return float(np.max(np.abs(run.result[name])))


def _final(name: str, run: RunOutput) -> float:
    return float(run.result[name][-1])


def _settling_time(run: RunOutput) -> float:
    from twip_fmu.control.lqr import settling_time

    t = settling_time(run.result["time"], run.result["phi"], start=run.settle_from)
    return math.nan if t is None else t


def _recovered(run: RunOutput) -> float:
    return float(not np.any(run.result["fallen"]) and not math.isnan(_settling_time(run)))


def _saturation_time(run: RunOutput) -> float:
    # The command of row k is held over [t_k, t_k+1]; the last row's is never applied.
    held = np.diff(run.result["time"])
    return float(np.sum(held[run.result["saturated"][:-1] != 0.0]))


def _registry() -> dict[str, Metric]:
    metrics = [
        Metric("fall_time", "s", "when the body reached the ground (the FMU's located instant); "
               "NaN: no fall before the stop time", _fall_time, ("fallen",)),
        Metric("distance_to_fall", "m", "x at the fall; NaN: no fall", _distance_to_fall,
               ("fallen", "x")),
        Metric("fallen", "", "1 if the body lies on the ground at the stop time, else 0",
               _fallen, ("fallen",)),
        Metric("peak_torque", "N.m", "largest |tau_L| or |tau_R| applied", _peak_torque),
        Metric("settling_time", "s", "time (from the scenario's settle_from) after which "
               f"|phi| < {PHI_SETTLED:g} rad at every later point; NaN: not settled by the "
               "stop time",
               _settling_time, ("phi",)),
        Metric("recovered", "", "1 if the body never fell and is settled upright (|phi| < "
               f"{PHI_SETTLED:g} rad, staying so) at the stop time, else 0", _recovered,
               ("fallen", "phi")),
        Metric("saturation_time", "s", "time the controller's command spent at its torque "
               "limit (closed loop)", _saturation_time, ("saturated",)),
    ]
    # The families follow the variable table, so a variable added there is a metric here.
    for v in (*INPUTS, *OUTPUTS):
        if v.type != "Real":
            continue
        needs = (v.name,) if v.causality == "output" else ()
        metrics.append(Metric(f"peak_{v.name}", v.unit or "", f"largest |{v.name}|",
                              partial(_peak, v.name), needs))
        metrics.append(Metric(f"final_{v.name}", v.unit or "", f"{v.name} at the stop time",
                              partial(_final, v.name), needs))
    return {m.name: m for m in metrics}


#: The metrics a spec can name.
METRICS: dict[str, Metric] = _registry()


# ---------------------------------------------------------------------------------------------
# The FMU in each process: extracted once, instantiated once per thread, reset between runs


@dataclass(frozen=True)
class FmuFile:
    """An FMU's bytes, so that it reaches workers without a shared file system."""

    name: str
    data: bytes = field(repr=False)
    digest: str

    @classmethod
    def read(cls, path: str | Path) -> FmuFile:
        path = Path(path)
        data = path.read_bytes()
        return cls(path.name, data, hashlib.sha256(data).hexdigest())


class FmuError(RuntimeError):
    """The FMU reported an error (fmi2Discard or worse) during a run: its messages."""


class FmuInstance:
    """One instance of an FMU, owned by one thread of one process and reused across runs.

    :meth:`begin` readies it for a run: ``fmi2Reset`` if it has run before, and an empty log.
    It is instantiated with logging on because pythonfmu forwards the slave's messages (the
    rejected value, the located fall) only then.
    """

    def __init__(self, unzipdir: str, model_description: Any) -> None:
        self.unzipdir = unzipdir
        self.model_description = model_description
        self.log: list[tuple[int, str]] = []
        # One logger per instance: a plant and a controller (or several FMUs) share a thread.
        self.fmu = instantiate(unzipdir, model_description,
                               model_description.coSimulation.modelIdentifier, self._logged)
        self.port = Port(self.fmu, model_description)  # for cosim.drive: its variable maps
        self._used = False
        _COUNTS["instantiations"] += 1

    def _logged(self, status: int, message: str) -> None:
        self.log.append((status, message))

    def begin(self) -> None:
        if self._used:
            self.fmu.reset()
            _COUNTS["resets"] += 1
        self._used = True
        self.log.clear()

    def errors(self) -> list[str]:
        return [message for status, message in self.log if status >= _FMI2_DISCARD]

    def kept_errors(self) -> list[str]:
        """The error messages, each once: the slave repeats the first failure in each refusal
        that follows it."""
        errors = self.errors()
        return [m for i, m in enumerate(errors) if not any(m in later for later in errors[i + 1:])]

    def check(self) -> None:
        """Raise :class:`FmuError` with the logged messages if the FMU reported an error."""
        if kept := self.kept_errors():
            raise FmuError(" | ".join(kept))

    def free(self) -> None:
        self.fmu.freeInstance()


_COUNTS = {"extractions": 0, "instantiations": 0, "resets": 0, "runs": 0, "timeouts": 0}
_EXTRACTED: dict[str, tuple[str, Any]] = {}
_EXTRACT_LOCK = threading.Lock()
_THREAD = threading.local()
#: Instances kept per thread; a long-lived worker that sees many rebuilt FMUs frees the oldest.
_MAX_INSTANCES = 4


def _extracted(fmu: FmuFile) -> tuple[str, Any]:
    from fmpy import extract, read_model_description

    with _EXTRACT_LOCK:
        if fmu.digest not in _EXTRACTED:
            folder = tempfile.mkdtemp(prefix=f"twip-sweep-{fmu.digest[:12]}-", dir=_scratch())
            archive = Path(folder) / fmu.name
            archive.write_bytes(fmu.data)
            unzipdir = extract(str(archive), str(Path(folder) / "unzipped"))
            _EXTRACTED[fmu.digest] = (unzipdir, read_model_description(unzipdir))
            _COUNTS["extractions"] += 1
        return _EXTRACTED[fmu.digest]


def _scratch() -> str | None:
    """Where this process may unpack an FMU: a Dask worker's own directory, which Dask removes
    with the worker (even one that was killed, at the next start-up), else the system's
    temporary directory, cleaned when this process exits."""
    from distributed import get_worker

    try:
        return get_worker().local_directory
    except ValueError:  # not in a worker: atexit runs when this process ends normally
        folder = tempfile.mkdtemp(prefix="twip-sweep-")
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        return folder


def fmu_instance(fmu: FmuFile) -> FmuInstance:
    """This thread's instance of ``fmu``, created on first use."""
    instances: OrderedDict[str, FmuInstance] = getattr(_THREAD, "instances", None) or OrderedDict()
    _THREAD.instances = instances
    if fmu.digest in instances:
        instances.move_to_end(fmu.digest)
        return instances[fmu.digest]
    if len(instances) >= _MAX_INSTANCES:
        _, oldest = instances.popitem(last=False)
        oldest.free()
    instances[fmu.digest] = FmuInstance(*_extracted(fmu))
    return instances[fmu.digest]


def _discard_instance(fmu: FmuFile) -> None:
    # After fmi2Fatal, or a reset that fails, the instance must not be called again, not even
    # freed: pythonfmu may already have released its Python side. It is forgotten, not freed.
    instances: OrderedDict[str, FmuInstance] | None = getattr(_THREAD, "instances", None)
    if instances is not None:
        instances.pop(fmu.digest, None)


def cache_info() -> dict[str, int]:
    """This process's counts: FMU extractions, instantiations, resets and runs."""
    return dict(_COUNTS)


# ---------------------------------------------------------------------------------------------
# One run


@dataclass(frozen=True)
class Case:
    """One run of a sweep: its id and the values it sets over the scenario's."""

    run: int
    values: Mapping[str, float]


Status = Literal["ok", "error"]


@dataclass(frozen=True)
class RunRow:
    """One row of the results table."""

    run: int
    values: Mapping[str, float]
    #: Metric name -> value (NaN where it does not apply); empty if the run failed.
    metrics: Mapping[str, float]
    status: Status
    error: str = ""


#: ``(plant, plan, starts) -> RunOutput``: executes one run on a ready (reset) plant instance.
Runner = Callable[["FmuInstance", "RunPlan", Mapping[str, float]], RunOutput]


Design = Literal["nominal", "matched"]
DESIGNS: tuple[Design, ...] = ("nominal", "matched")


@dataclass(frozen=True)
class RunPlan:
    """Everything a worker needs for any run of a sweep; sent to each worker once."""

    fmu: FmuFile
    scenario: Scenario | ClosedLoopScenario
    #: Start values common to every run (scenario's parameter file and [start], sweep's [start]).
    starts: Mapping[str, float]
    outputs: tuple[str, ...]
    metrics: tuple[Metric, ...]
    runner: Runner
    #: Open loop: the scenario's inputs at the communication points, as fmpy takes them.
    schedule: InputSchedule | None = None
    fmpy_input: np.ndarray | None = None
    #: Closed loop: the controller FMU, how its gains are chosen, and for ``"nominal"`` its
    #: start values (mode, limit, gains designed for the plant's parameters in ``starts``).
    controller: FmuFile | None = None
    design: Design = "nominal"
    controller_starts: Mapping[str, float | bool] = field(default_factory=dict)
    #: The plant FMU's own parameter values, under the run's (for ``"matched"``).
    plant_parameters: Parameters | None = None
    #: [s] of wall time a run may take (:func:`run_time_limit`); None: no limit.
    time_limit: float | None = None


def open_loop(plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]) -> RunOutput:
    """The scenario's inputs on the plant alone, applied as ``scenario.run_scenario`` applies
    them: fmpy's ``simulate_fmu`` with the same start values, input table and communication
    points, here on the reused instance."""
    from fmpy import simulate_fmu

    scenario = plan.scenario
    if plan.schedule is None or plan.fmpy_input is None:
        raise SweepError("the open-loop runner needs an open-loop scenario and its inputs")
    raw = simulate_fmu(
        plant.unzipdir,
        model_description=plant.model_description,
        fmu_instance=plant.fmu,
        stop_time=scenario.stop_time,
        output_interval=scenario.step,
        start_values=dict(starts),
        input=plan.fmpy_input,
        output=list(plan.outputs),
    )
    plant.check()
    if not np.array_equal(raw["time"], plan.schedule.points):
        raise RuntimeError("fmpy did not step on the communication points the inputs assume")
    return RunOutput(result_table(raw, plan.schedule), tuple(plant.log))


def closed_loop(plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]) -> RunOutput:
    """The plant with the LQR controller FMU, as ``twip-fmu closed-loop`` runs the scenario
    (``cosim.drive``: the same master and the same steps), on this thread's reused instances
    of both FMUs. ``nominal``: the controller's gains are designed once, for the robot the
    scenario and the sweep's ``[start]`` describe, whatever the run's robot is (how robust is
    that design?); ``matched``: designed for each run's own robot (how good can it be?)."""
    from fmpy.fmi1 import FMICallException

    scenario = plan.scenario
    if not isinstance(scenario, ClosedLoopScenario) or plan.controller is None:
        raise SweepError("the closed-loop runner needs a closed-loop scenario and a controller")
    controller = _ready(plan.controller)
    settings = {n: v for n, v in starts.items() if n in CONTROLLER_SWEEPABLE}
    starts = {n: v for n, v in starts.items() if n not in CONTROLLER_SWEEPABLE}
    gains = plan.controller_starts
    if plan.design == "matched":
        assert plan.plant_parameters is not None
        gains = design_lqr(parameters_from(starts, plan.plant_parameters), mode=scenario.mode,
                           weights=scenario.weights, tau_max=scenario.tau_max) \
            .fmu_start_values()
    gains = {**gains, **settings}  # the LQR gains do not depend on the torque limit
    try:
        table = drive(plant.port, controller.port,
                      stop_time=scenario.stop_time, step=scenario.step, plant_starts=starts,
                      controller_starts=gains, references=scenario.reference_functions(),
                      disturbance=scenario.disturbance_functions())
    except FMICallException as error:
        logged = [f"{who}: {m}" for who, fmu in (("plant", plant), ("controller", controller))
                  for m in fmu.kept_errors()]
        raise FmuError(" | ".join(logged) or str(error)) from None
    plant.check()
    controller.check()
    # What the plant was given: the controller's command plus the disturbance.
    table["tau_L"] += table["d_tau_L"]
    table["tau_R"] += table["d_tau_R"]
    return RunOutput(table, tuple(plant.log), scenario.settle_from)


#: The runners a spec can name.
RUNNERS: dict[str, Runner] = {"open_loop": open_loop, "closed_loop": closed_loop}
#: The runners that take a closed-loop scenario (scenarios/closed_loop/) and the controller FMU.
CLOSED_LOOP_RUNNERS = frozenset({"closed_loop"})
#: The columns each kind of run records, which its metrics may read.
_COLUMNS = {
    False: frozenset({"time", *_INPUT_NAMES, *_OUTPUT_NAMES}),
    True: frozenset({"time", *CLOSED_LOOP_COLUMNS}),
}


def run_case(plan: RunPlan, case: Case) -> RunRow:
    """Execute one case on this thread's plant instance; never raises: a failure is a row."""
    _COUNTS["runs"] += 1
    try:
        plant = _ready(plan.fmu)
    except Exception as error:  # the FMU cannot even be loaded here: still one row per run
        return _error_row(case, f"{type(error).__name__}: {error}")
    try:
        output = plan.runner(plant, plan, {**plan.starts, **case.values})
        values = {m.name: float(m.function(output)) for m in plan.metrics}
    except FmuError as error:
        return _error_row(case, str(error))
    except Exception as error:
        # Whatever the runner raised, the FMU's own messages say most about why.
        if getattr(error, "status", None) == _FMI2_FATAL:
            _discard_instance(plan.fmu)
            if plan.controller is not None:  # which of the two it was, fmpy does not say
                _discard_instance(plan.controller)
        logged = plant.errors()
        message = f"{type(error).__name__}: {error}"
        return _error_row(case, " | ".join([message, *logged]))
    return RunRow(case.run, case.values, values, "ok")


def _ready(fmu: FmuFile) -> FmuInstance:
    """This thread's instance of ``fmu``, reset for a run."""
    instance = fmu_instance(fmu)
    try:
        instance.begin()
    except Exception:
        # A reset that fails leaves the instance unusable: start over with a new one.
        _discard_instance(fmu)
        instance = fmu_instance(fmu)
        instance.begin()
    return instance


class _RunThread:
    """A thread that executes the runs of one task thread, so that the task thread can stop
    waiting for a run that does not end (a hung ``doStep``: no Python code can interrupt a call
    into an FMU). Its FMU instances are its own (thread-local), so an abandoned run keeps them
    and the next runs get fresh ones."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[RunPlan, Case, Future[RunRow]]] = queue.SimpleQueue()
        threading.Thread(target=self._serve, name="twip-sweep-run", daemon=True).start()

    def _serve(self) -> None:
        while True:
            plan, case, done = self._jobs.get()
            try:
                done.set_result(run_case(plan, case))
            except BaseException as error:  # SystemExit from a runner: the task thread's now
                done.set_exception(error)

    def run(self, plan: RunPlan, case: Case) -> RunRow | None:
        """The run's row, or None if it did not end within the plan's time limit."""
        done: Future[RunRow] = Future()
        self._jobs.put((plan, case, done))
        try:
            return done.result(timeout=plan.time_limit)
        except FutureTimeout:
            return None


def _guarded(plan: RunPlan, case: Case) -> RunRow | None:
    """:func:`run_case` on this thread's run thread, within ``plan.time_limit``; None (and the
    run thread abandoned) if it took longer."""
    runner: _RunThread | None = getattr(_THREAD, "runner", None)
    if runner is None:
        runner = _THREAD.runner = _RunThread()
    row = runner.run(plan, case)
    if row is None:
        _THREAD.runner = None
        _COUNTS["timeouts"] += 1
    return row


def _timed_out(case: Case, limit: float) -> RunRow:
    return _error_row(case, f"TimedOut: the run took more than run_timeout = {limit:g} s of wall "
                            "time and was stopped; raise run_timeout in the sweep spec if it "
                            "needs longer")


@dataclass(frozen=True)
class Batch:
    """What one task returns: the rows of its runs, and, if one of them timed out, the runs it
    left (for the client to send again) and the worker whose thread that run still holds (for
    the client to restart)."""

    rows: tuple[RunRow, ...]
    left: tuple[Case, ...] = ()
    hung_worker: str | None = None


def run_cases(plan: RunPlan, cases: Sequence[Case]) -> Batch:
    """:func:`run_case` for each case, each within the plan's time limit: one Dask task. A run
    that takes longer is a failed row and ends the task, since its thread still runs it."""
    rows = []
    for i, case in enumerate(cases):
        row = _guarded(plan, case)
        if row is None:
            rows.append(_timed_out(case, plan.time_limit))
            return Batch(tuple(rows), tuple(cases[i + 1:]), _worker_address())
        rows.append(row)
    return Batch(tuple(rows))


def _worker_address() -> str | None:
    from distributed import get_worker

    try:
        return str(get_worker().address)
    except ValueError:  # not in a worker
        return None


def _error_row(case: Case, message: str) -> RunRow:
    return RunRow(case.run, case.values, {}, "error", message)


# ---------------------------------------------------------------------------------------------
# The spec


@dataclass(frozen=True)
class Normal:
    mean: float
    std: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.normal(self.mean, self.std, n)

    def checked(self) -> tuple[float, ...]:
        return (self.mean,)


@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.low, self.high, n)

    def checked(self) -> tuple[float, ...]:
        return (self.low, self.high)


@dataclass(frozen=True)
class LogNormal:
    """``exp(N(ln(median), sigma^2))``: positive, ``sigma`` is about the relative spread."""

    median: float
    sigma: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.lognormal(math.log(self.median), self.sigma, n)

    def checked(self) -> tuple[float, ...]:
        return (self.median,)


Distribution = Normal | Uniform | LogNormal
DISTRIBUTIONS: dict[str, type[Normal] | type[Uniform] | type[LogNormal]] = {
    "normal": Normal,
    "uniform": Uniform,
    "lognormal": LogNormal,
}


@dataclass(frozen=True)
class Sweep:
    """A validated spec (:func:`load_sweep`): the scenario, with the spec's stop time and step,
    and what varies."""

    name: str
    title: str
    scenario: Scenario | ClosedLoopScenario
    metrics: tuple[str, ...]
    grid: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    random: Mapping[str, Distribution] = field(default_factory=dict)
    #: Monte Carlo draws per grid point (1 without ``random``).
    runs: int = 1
    seed: int | None = None
    start: Mapping[str, float] = field(default_factory=dict)
    runner: str = "open_loop"
    #: Closed loop: the controller's gains, designed for the nominal robot or for each run's.
    design: Design = "nominal"
    plot_metric: str | None = None
    source: Path | None = None
    #: [s] of wall time one run may take (``run_timeout`` in the spec); None: the default of
    #: :func:`run_time_limit`, from the run's length.
    run_timeout: float | None = None

    @property
    def closed_loop(self) -> bool:
        return self.runner in CLOSED_LOOP_RUNNERS

    @property
    def swept(self) -> tuple[str, ...]:
        return (*self.grid, *self.random)

    def cases(self) -> tuple[Case, ...]:
        points = list(itertools.product(*self.grid.values()))
        per_point = self.runs if self.random else 1
        n = len(points) * per_point
        draws = {name: dist.draw(_generator(self.seed, name), n)
                 for name, dist in self.random.items()}
        cases = []
        for run in range(n):
            values = dict(zip(self.grid, points[run // per_point]))
            values.update({name: float(d[run]) for name, d in draws.items()})
            cases.append(Case(run, values))
        return tuple(cases)


def _generator(seed: int | None, name: str) -> np.random.Generator:
    if seed is None:
        raise SweepError("a Monte Carlo sweep needs a seed")
    # crc32, not hash(): the stream of a variable must not change between interpreter runs.
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


_AnyScenario = TypeVar("_AnyScenario", Scenario, ClosedLoopScenario)
_T = TypeVar("_T")

_TOP_KEYS = ("name", "title", "scenario", "stop_time", "step", "runner", "design", "metrics",
             "start", "grid", "random", "runs", "seed", "plot", "run_timeout")

#: The most runs one sweep may have: every case and every row is kept in memory on the
#: submitting process (about 1 KB each), so a larger product of grid sizes and draws is refused
#: when the spec is read, before anything is drawn or run.
MAX_RUNS = 1_000_000


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep spec and its scenario; raises :class:`SweepError` naming every
    problem of the spec at once (a problem in one key never hides those of the others) before
    anything runs."""
    path = Path(path)
    try:
        data = read_toml(path, SweepError, "sweep spec")
    except OSError as error:
        raise SweepError(f"{path}: {error.strerror or error}") from None
    problems: list[str] = []
    try:
        sweep = _parse(data, path, problems)
    except (TypeError, ValueError) as error:  # a check that raises instead of collecting
        problems.append(str(error))
        sweep = None
    if problems or sweep is None:
        raise SweepError.of(path, problems)
    return sweep


def _attempt(problems: list[str], check: Callable[..., _T], *args: Any) -> _T | None:
    """``check(*args)``, or None with its ValueError's message entered as a problem."""
    try:
        return check(*args)
    except (TypeError, ValueError) as error:
        problems.append(str(error))
        return None


def _table(data: Mapping[str, Any], key: str, what: str, problems: list[str]) -> dict[str, Any]:
    value = data.get(key, {})
    if isinstance(value, dict):
        return value
    problems.append(f"[{key}] must be a table of {what}, not {type(value).__name__} {value!r}")
    return {}


def _parse(data: dict[str, Any], path: Path, problems: list[str]) -> Sweep | None:
    _attempt(problems, check_keys, data, _TOP_KEYS, "sweep")
    name = _attempt(problems, check_name, data.get("name", path.stem))
    runner = data.get("runner", "open_loop")
    if not isinstance(runner, str) or runner not in RUNNERS:
        problems.append(f"runner {runner!r} is not one of {', '.join(RUNNERS)}")
        runner = None
    closed = runner in CLOSED_LOOP_RUNNERS
    scenario = _scenario(data, path, runner, problems)
    scenario = _timing(scenario, data, problems)
    run_timeout = _run_timeout(data, problems)

    design = data.get("design", "nominal")
    if "design" in data and runner is not None and not closed:
        runners = ", ".join(sorted(CLOSED_LOOP_RUNNERS))
        problems.append(f"design (the controller's gains) applies to the runners {runners}, "
                        f"not to {runner}")
    elif design not in DESIGNS:
        problems.append(f"design {design!r} is not one of {', '.join(DESIGNS)}")
    metrics = data.get("metrics")
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        problems.append(f"metrics must be a non-empty list of metric names (of "
                        f"{', '.join(METRICS)}), not {metrics!r}")
        metrics = None
    else:
        for metric in metrics:
            if metric not in METRICS:
                problems.append(f"metrics: {_unknown(metric, METRICS, 'metric')}")
            elif runner is not None and (
                    missing := sorted(set(METRICS[metric].needs) - _COLUMNS[closed])):
                problems.append(f"metrics: {metric} needs {', '.join(missing)}, which the "
                                f"{runner} runner does not record")
        if len(set(metrics)) != len(metrics):
            problems.append(f"metrics: each metric once (one column each), not {metrics}")

    sweepable = {**SWEEPABLE, **CONTROLLER_SWEEPABLE} if closed else SWEEPABLE
    start_table = _table(data, "start", "variable = value", problems)
    grid_table = _table(data, "grid", "variable = values", problems)
    random_table = _table(data, "random", "variable = { distribution = ... }", problems)
    start = _values(start_table, "[start]", problems, sweepable)
    grid = _grid(grid_table, problems, sweepable)
    random = _random(random_table, problems, sweepable)
    tables = {"[start]": start_table, "[grid]": grid_table, "[random]": random_table}
    for a, b in itertools.combinations(tables, 2):
        for both in sorted(set(tables[a]) & set(tables[b])):
            problems.append(f"{both} is in both {a} and {b}; give it one value or one range")
    if not grid_table and not random_table:
        problems.append("nothing to vary: give a [grid] or a [random] table")

    monte_carlo = bool(random_table)
    runs = _count(data, "runs", 1, "runs (Monte Carlo draws per grid point)", monte_carlo,
                  problems)
    seed = _count(data, "seed", 0, "seed", monte_carlo,
                  problems)
    if not monte_carlo:
        for key in ("runs", "seed"):
            if key in data:
                problems.append(f"{key} applies to Monte Carlo draws ([random]); a grid runs "
                                "each of its points once")
    if runs is not None or not monte_carlo:
        total = math.prod(len(v) for v in grid.values()) * ((runs or 1) if monte_carlo else 1)
        if total > MAX_RUNS:
            problems.append(f"{total:,} runs (the product of the [grid] sizes, times runs with "
                            f"[random]); at most {MAX_RUNS:,} are allowed in one sweep (each "
                            "run's case and row are kept in memory): split the sweep")

    plot = _table(data, "plot", "metric = name", problems)
    _attempt(problems, check_keys, plot, ("metric",), "[plot]")
    plot_metric = plot.get("metric")
    if plot_metric is not None and metrics is not None and plot_metric not in metrics:
        problems.append(f"[plot] metric {plot_metric!r} is not one of the sweep's metrics "
                        f"{metrics}")
    title = data.get("title", scenario.title if scenario is not None else "")
    if not isinstance(title, str):
        problems.append(f"title must be a string, not {title!r}")
    if problems or name is None or scenario is None or runner is None or metrics is None:
        return None
    return Sweep(
        name=name,
        title=title,
        scenario=scenario,
        metrics=tuple(metrics),
        grid=grid,
        random=random,
        runs=runs or 1 if random else 1,
        seed=seed if random else None,
        start=start,
        runner=runner,
        design=design,
        plot_metric=plot_metric,
        source=path,
        run_timeout=run_timeout,
    )


def _scenario(data: Mapping[str, Any], path: Path, runner: str | None,
              problems: list[str]) -> Scenario | ClosedLoopScenario | None:
    closed = runner in CLOSED_LOOP_RUNNERS
    kind = "closed-loop scenario (scenarios/closed_loop/)" if closed else "scenario"
    if not isinstance(data.get("scenario"), str):
        problems.append(f"scenario must be the path of a {kind} file (.toml), relative to this "
                        f"file, not {data.get('scenario')!r}")
        return None
    if runner is None:  # which kind of scenario to read depends on the runner
        return None
    try:
        return (load_closed_loop if closed else load_scenario)(path.parent / data["scenario"])
    except (ScenarioError, ClosedLoopScenarioError, SsvError) as error:
        problems.append(f"scenario {data['scenario']} (the {runner} runner takes a {kind}): "
                        f"{error}")
    except OSError as error:
        problems.append(f"scenario {data['scenario']}: {error.strerror or error}")
    return None


def _timing(scenario: _AnyScenario | None, data: Mapping[str, Any],
            problems: list[str]) -> _AnyScenario | None:
    """The scenario with the spec's stop time and step; the grid is checked even when the
    scenario could not be read, if the spec gives both."""
    given = {k: _attempt(problems, finite_number, data[k], k)
             for k in ("stop_time", "step") if k in data}
    if any(v is None for v in given.values()):
        return None
    if scenario is None:
        if len(given) == 2:
            _attempt(problems, grid_steps, given["stop_time"], given["step"])
        return None
    stop_time = given.get("stop_time", scenario.stop_time)
    step = given.get("step", scenario.step)
    if _attempt(problems, grid_steps, stop_time, step) is None:
        return None
    return replace(scenario, stop_time=stop_time, step=step)


def _run_timeout(data: Mapping[str, Any], problems: list[str]) -> float | None:
    if "run_timeout" not in data:
        return None
    value = _attempt(problems, finite_number, data["run_timeout"], "run_timeout")
    if value is not None and not value > 0:
        problems.append(f"run_timeout = {value!r} [s] must be > 0 (the wall time one run may "
                        "take before it is stopped and its row fails)")
        return None
    return value


def _count(data: Mapping[str, Any], key: str, low: int, what: str, required: bool,
           problems: list[str]) -> int | None:
    if key not in data:
        if required:
            problems.append(f"{what} must be an integer >= {low}, given with [random]; it is "
                            "missing")
        return None
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        problems.append(f"{what} must be an integer >= {low}, not {value!r}")
        return None
    return value


def _unknown(name: str, valid: Iterable[str], what: str) -> str:
    valid = list(valid)
    close = difflib.get_close_matches(name, valid, n=3)
    if not close:
        # Case-insensitive, so that "mb" finds "m_B".
        lowered = {v.lower(): v for v in valid}
        close = [lowered[m] for m in difflib.get_close_matches(name.lower(), list(lowered), n=3)]
    hint = f"did you mean {' or '.join(close)}?" if close else f"valid: {', '.join(valid)}"
    return f"{name!r} is not a {what}; {hint}"


def _variable(name: str, where: str, problems: list[str],
              sweepable: Mapping[str, Variable]) -> Variable | None:
    variable = sweepable.get(name)
    if variable is not None:
        return variable
    if name in BY_NAME:
        why = ("is an input: torques are signals of the scenario's [inputs]"
               if BY_NAME[name].causality == "input" else "is a calculated output of the FMU")
        problems.append(f"{where}: {name!r} {why}; sweepable: {', '.join(sweepable)}")
    elif name in CONTROLLER_SWEEPABLE:
        runners = ", ".join(sorted(CLOSED_LOOP_RUNNERS))
        problems.append(f"{where}: {name!r} is a setting of the controller: it can vary with the "
                        f"runners {runners}")
    else:
        what = "parameter or state of the FMU" + (
            " or setting of the controller" if CONTROLLER_SWEEPABLE.keys() <= sweepable.keys()
            else "")
        problems.append(f"{where}: {_unknown(name, sweepable, what)}")
    return None


def _checked(variable: Variable, value: float, where: str, problems: list[str]) -> None:
    if (why := variable.check(value)) is not None:
        problems.append(f"{where}: {why}")


def _values(table: Mapping[str, Any], where: str, problems: list[str],
            sweepable: Mapping[str, Variable]) -> dict[str, float]:
    values: dict[str, float] = {}
    for name, value in table.items():
        variable = _variable(name, where, problems, sweepable)
        number = _attempt(problems, finite_number, value, f"{where} {name}")
        if variable is not None and number is not None:
            _checked(variable, number, where, problems)
            values[name] = number
    return values


def _grid(table: Mapping[str, Any], problems: list[str],
          sweepable: Mapping[str, Variable]) -> dict[str, tuple[float, ...]]:
    grid: dict[str, tuple[float, ...]] = {}
    for name, spec in table.items():
        where = f"[grid] {name}"
        variable = _variable(name, "[grid]", problems, sweepable)
        values: tuple[float, ...] | None
        if isinstance(spec, list):
            numbers = [_attempt(problems, finite_number, v, where) for v in spec]
            values = None if None in numbers else tuple(n for n in numbers if n is not None)
        elif isinstance(spec, dict):
            values = _spaced(spec, where, problems)
        else:
            problems.append(f"{where} must be a list of values or {{ start, stop, num }}, not "
                            f"{spec!r}")
            values = None
        if values is None:
            continue
        if not values:
            problems.append(f"{where}: no values")
        if len(set(values)) != len(values):
            problems.append(f"{where}: repeated values {list(values)}")
        if variable is not None:
            for value in values:
                _checked(variable, value, "[grid]", problems)
            grid[name] = values
    return grid


def _spaced(spec: Mapping[str, object], where: str,
            problems: list[str]) -> tuple[float, ...] | None:
    before = len(problems)
    _attempt(problems, check_keys, spec, ("start", "stop", "num", "spacing"), where)
    missing = [k for k in ("start", "stop", "num") if k not in spec]
    if missing:
        problems.append(f"{where}: missing {', '.join(missing)}")
    start = _attempt(problems, finite_number, spec["start"], f"{where} start") \
        if "start" in spec else None
    stop = _attempt(problems, finite_number, spec["stop"], f"{where} stop") \
        if "stop" in spec else None
    num = spec.get("num")
    if "num" in spec and (isinstance(num, bool) or not isinstance(num, int)
                          or not 1 <= num <= MAX_RUNS):
        # Bounded before numpy allocates the values.
        problems.append(f"{where}: num must be an integer from 1 to {MAX_RUNS:,}, not {num!r}")
    spacing = spec.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        problems.append(f"{where}: spacing must be 'linear' or 'log', not {spacing!r}")
    elif spacing == "log" and start is not None and stop is not None and (start <= 0 or stop <= 0):
        problems.append(f"{where}: a log spacing needs start and stop > 0, not {start!r} and "
                        f"{stop!r}")
    if len(problems) > before or start is None or stop is None or not isinstance(num, int):
        return None
    space = np.geomspace if spacing == "log" else np.linspace
    return tuple(float(v) for v in space(start, stop, num))


def _random(table: Mapping[str, Any], problems: list[str],
            sweepable: Mapping[str, Variable]) -> dict[str, Distribution]:
    random: dict[str, Distribution] = {}
    for name, spec in table.items():
        where = f"[random] {name}"
        variable = _variable(name, "[random]", problems, sweepable)
        if not isinstance(spec, dict) or spec.get("distribution") not in DISTRIBUTIONS:
            problems.append(f"{where} must be {{ distribution = ..., ... }} with a distribution "
                            f"of {', '.join(DISTRIBUTIONS)}, not {spec!r}")
            continue
        before = len(problems)
        cls = DISTRIBUTIONS[spec["distribution"]]
        arguments = tuple(f.name for f in fields(cls))
        _attempt(problems, check_keys, spec, ("distribution", *arguments),
                 f"{where} ({spec['distribution']})")
        missing = [a for a in arguments if a not in spec]
        if missing:
            problems.append(f"{where} ({spec['distribution']}): missing {', '.join(missing)}")
        numbers = {a: _attempt(problems, finite_number, spec[a], f"{where} {a}")
                   for a in arguments if a in spec}
        if len(problems) > before:
            continue
        dist = cls(**{a: float(v) for a, v in numbers.items() if v is not None})
        if isinstance(dist, Normal) and not dist.std > 0:
            problems.append(f"{where}: std must be > 0, not {dist.std!r}")
        if isinstance(dist, Uniform) and not dist.low < dist.high:
            problems.append(f"{where}: low must be < high, not {dist.low!r} and {dist.high!r}")
        if isinstance(dist, LogNormal) and not (dist.sigma > 0 and dist.median > 0):
            problems.append(f"{where}: median and sigma must be > 0, not {dist.median!r} and "
                            f"{dist.sigma!r}")
        if variable is not None:
            for value in dist.checked():
                _checked(variable, value, "[random]", problems)
            random[name] = dist
    return random




# ---------------------------------------------------------------------------------------------
# Running a sweep


@dataclass(frozen=True)
class SweepResult:
    """Every run's row, and how the sweep ran."""

    sweep: Sweep
    rows: tuple[RunRow, ...]  # in run order
    elapsed: float  # [s] from the first submission to the last result
    workers: int  # worker processes (1 for run_serial)
    where: str  # "local cluster", the scheduler address, or "this process"
    #: False for the runs that finished before the sweep was interrupted (Ctrl-C).
    complete: bool = True

    @property
    def columns(self) -> tuple[str, ...]:
        return ("run", *self.sweep.swept, *self.sweep.metrics, "status", "error")

    def column(self, name: str) -> np.ndarray:
        """A metric or swept value per run as floats; NaN for a failed run."""
        if name in self.sweep.swept:
            return np.array([r.values[name] for r in self.rows])
        return np.array([r.metrics.get(name, math.nan) for r in self.rows])

    def failed(self) -> tuple[RunRow, ...]:
        return tuple(r for r in self.rows if r.status != "ok")

    def summary(self) -> str:
        return "\n".join(_summary_lines(self))


class SweepInterrupted(KeyboardInterrupt):
    """The sweep was interrupted (Ctrl-C); ``result`` has the rows of the runs that finished
    (``complete`` is False)."""

    def __init__(self, result: SweepResult) -> None:
        super().__init__(f"{len(result.rows)} of {len(result.sweep.cases())} runs finished")
        self.result = result


#: [s] of wall time any run may take, whatever its length: the first run on a worker also
#: extracts and instantiates the FMU (about 0.5 s), and a loaded machine is slower.
RUN_TIMEOUT_BASE = 60.0
#: [s] more per communication step: a step of the closed loop (both FMUs) takes about 0.05 ms
#: here, so a run of the longest grid (1,000,000 steps) may take 40 times what it needs.
RUN_TIMEOUT_PER_STEP = 2e-3


def run_time_limit(sweep: Sweep) -> float:
    """The wall time one run of ``sweep`` may take [s]: the spec's ``run_timeout``, else
    ``RUN_TIMEOUT_BASE + RUN_TIMEOUT_PER_STEP`` times its communication steps."""
    if sweep.run_timeout is not None:
        return sweep.run_timeout
    steps = grid_steps(sweep.scenario.stop_time, sweep.scenario.step)
    return RUN_TIMEOUT_BASE + RUN_TIMEOUT_PER_STEP * steps


def make_plan(sweep: Sweep, fmu: str | Path = DEFAULT_FMU, runner: Runner | None = None,
              controller: str | Path = DEFAULT_CONTROLLER) -> RunPlan:
    """What every run of ``sweep`` shares. ``runner`` overrides the spec's named runner;
    ``controller`` is the controller FMU of a closed-loop sweep."""
    fmu = Path(fmu)
    if not fmu.is_file():
        raise FileNotFoundError(f"{fmu}: no such FMU (build it with `twip-fmu build -o {fmu}`)")
    scenario = sweep.scenario
    metrics = tuple(METRICS[m] for m in sweep.metrics)
    needed = {"fallen", *(n for m in metrics for n in m.needs)}
    common = {
        "fmu": FmuFile.read(fmu),
        "metrics": metrics,
        "outputs": tuple(n for n in _OUTPUT_NAMES if n in needed),
        "runner": runner or RUNNERS[sweep.runner],
        "time_limit": run_time_limit(sweep),
    }
    if isinstance(scenario, Scenario):
        schedule = input_schedule(scenario)
        return RunPlan(scenario=scenario, schedule=schedule, fmpy_input=schedule.fmpy_input(),
                       starts={**scenario.parameters, **scenario.start, **sweep.start},
                       **common)
    controller = Path(controller)
    if not controller.is_file():
        raise FileNotFoundError(f"{controller}: no such controller FMU (build it with "
                                f"`twip-fmu build-controller -o {controller}`)")
    starts = {**scenario.plant_starts(), **sweep.start}
    from fmpy import read_model_description

    own = built_parameters(read_model_description(str(fmu)))
    # The nominal design, as `twip-fmu closed-loop` makes it for the scenario's robot.
    nominal = design_lqr(parameters_from(starts, own), mode=scenario.mode,
                         weights=scenario.weights, tau_max=scenario.tau_max)
    return RunPlan(scenario=scenario, starts=starts, controller=FmuFile.read(controller),
                   design=sweep.design, controller_starts=nominal.fmu_start_values(),
                   plant_parameters=own, **common)


def run_serial(sweep: Sweep, fmu: str | Path = DEFAULT_FMU, *, progress: bool = False,
               runner: Runner | None = None,
               controller: str | Path = DEFAULT_CONTROLLER) -> SweepResult:
    """The same cases one after the other in this process, without Dask. A run that exceeds
    its time limit is a failed row, but its thread (a daemon) cannot be stopped and stays in
    this process: :func:`run_sweep` restarts the worker instead."""
    plan = make_plan(sweep, fmu, runner, controller)
    cases = sweep.cases()
    start = perf_counter()
    rows: list[RunRow] = []
    try:
        with _progress(sweep, len(cases), progress) as bar:
            for case in cases:
                row = _guarded(plan, case)
                rows.append(_timed_out(case, plan.time_limit) if row is None else row)
                bar.update(1)
    except KeyboardInterrupt:
        raise SweepInterrupted(SweepResult(sweep, tuple(rows), perf_counter() - start, 1,
                                           "this process", complete=False)) from None
    return SweepResult(sweep, tuple(rows), perf_counter() - start, 1, "this process")


def dask_setup(worker: Any) -> None:
    """Dask runs this in each worker process of :func:`local_cluster` at start-up (its
    preload). A Ctrl-C in a terminal signals every process of the foreground group; the
    submitting process alone handles it (it cancels the runs left, closes the cluster and
    writes what finished), so a worker ignores it rather than die with a traceback."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def local_cluster(workers: int | None = None) -> LocalCluster:
    """The default cluster: ``workers`` processes (default: one per core) of one thread each."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,  # one interpreter per process: more threads would share its GIL
        processes=True,
        # Any free port: two sweeps, or a sweep beside a notebook's cluster, never collide on
        # 8787. The dashboard is there if bokeh is installed; the progress bar is the display.
        dashboard_address=":0",
        # No retries of a task whose worker died: run_sweep runs its cases again itself, one
        # per task, so that a run that kills its worker is found without killing it four times.
        scheduler_kwargs={"allowed_failures": 0},
        preload=[__name__],  # the imports happen at start-up, not in the first runs
        # The statistical profiler feeds only the dashboard, and it takes the GIL from the runs
        # every 10 ms to walk their stacks (fmpy, ctypes, the slave: deep ones). The event
        # loop's tick (20 ms: it only measures the loop's own latency) and the system monitor
        # (0.5 s: dashboard figures) take it too; slowed down, a plain loop of runs costs the
        # same inside a worker as in a fresh process (medians of 6 rounds: 1.10 before, 1.00
        # after). The memory monitor, which guards the workers, keeps its pace.
        config={
            "distributed.worker.profile.enabled": False,
            "distributed.admin.tick.interval": "1s",
            "distributed.admin.system-monitor.interval": "5s",
        },
    )


def run_sweep(
    sweep: Sweep,
    fmu: str | Path = DEFAULT_FMU,
    *,
    client: Client | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    batch: int | None = None,
    runner: Runner | None = None,
    controller: str | Path = DEFAULT_CONTROLLER,
) -> SweepResult:
    """Run every case of ``sweep`` on Dask: on ``client``, else on the cluster whose scheduler
    is at ``scheduler`` (``tcp://host:port``), else on a new ``LocalCluster`` of ``workers``
    processes (default: one per core) that is closed afterwards. ``batch`` runs go to a worker
    per task (default: see :func:`_batch_size`); ``runner`` (importable on the workers)
    overrides the spec's; ``controller`` is the controller FMU of a closed-loop sweep.

    Ctrl-C (KeyboardInterrupt) cancels what is left and raises :class:`SweepInterrupted` with
    the rows of the runs that finished."""
    from distributed import Client

    if workers is not None and (client is not None or scheduler is not None):
        raise SweepError("workers sizes a local cluster; an existing cluster has its own")
    if workers is not None and workers < 1:
        raise SweepError(f"workers must be >= 1, not {workers}")
    if batch is not None and batch < 1:
        raise SweepError(f"batch must be >= 1, not {batch}")
    plan = make_plan(sweep, fmu, runner, controller)
    cases = sweep.cases()
    rows: dict[int, RunRow] = {}
    start = perf_counter()
    where, count = "local cluster", 0
    try:
        with ExitStack() as stack:
            if client is not None:
                where = str(client.scheduler.address)
            elif scheduler is not None:
                client = stack.enter_context(Client(scheduler))
                where = scheduler
            else:
                cluster = stack.enter_context(local_cluster(workers))
                client = stack.enter_context(Client(cluster))
            # Task slots, not workers: a worker of an existing cluster may run several threads.
            size = batch or _batch_size(len(cases), sum(client.nthreads().values()))
            start = perf_counter()
            with _progress(sweep, len(cases), progress) as bar:
                tasks = _Tasks(client, plan, rows, bar)
                try:
                    _run_all(tasks, [cases[i:i + size] for i in range(0, len(cases), size)])
                finally:
                    tasks.close()
            count = len(client.nthreads())
    except KeyboardInterrupt:
        done = tuple(rows[c.run] for c in cases if c.run in rows)
        raise SweepInterrupted(SweepResult(sweep, done, perf_counter() - start, count, where,
                                           complete=False)) from None
    return SweepResult(sweep, tuple(rows[c.run] for c in cases), perf_counter() - start, count,
                       where)


def _run_all(tasks: _Tasks, batches: Sequence[Sequence[Case]]) -> None:
    """Every batch, then the runs whose task failed without a row (its worker died, its result
    or the plan was lost): a worker that dies takes down every task queued on it and every
    result not yet collected from it, not only the run that killed it. Those runs go again, one
    per task, while that clears some of them; the rest then one at a time, alone on the
    cluster: a run whose own task is killed while it is alone is to blame, and its row says so.
    A run failed by the plan's task instead (Dask fails every task of a dying worker, the plan
    too if a restarted worker was computing it again) is given another chance alone."""
    suspects = tasks.collect(batches)
    while len(suspects) > 1:
        again = tasks.collect([[s.case] for s in suspects])
        if len(again) == len(suspects):
            break
        suspects = again
    for suspect in suspects:
        for _ in range(2):
            alone = tasks.collect([[suspect.case]])
            if not alone or alone[0].own:
                break
        if alone:
            tasks.enter(_error_row(suspect.case, alone[0].error))


@dataclass(frozen=True)
class _Suspect:
    """A run whose task failed without giving rows; ``own``: the task Dask blamed was the
    run's own (not the plan it needs)."""

    case: Case
    error: str
    own: bool


class _Tasks:
    """The client's side of a sweep: the plan shared by the workers, the tasks in flight, the
    rows collected."""

    def __init__(self, client: Client, plan: RunPlan, rows: dict[int, RunRow], bar: Any) -> None:
        self.client = client
        self.plan = plan
        self.rows = rows
        self.bar = bar
        self.shared = self._share()
        self.futures: dict[Any, Sequence[Case]] = {}

    def _share(self) -> Any:
        # The plan (with the FMU's bytes) reaches each worker once, as the result of a task
        # rather than scattered data: if the worker holding it dies, the scheduler computes it
        # again from the task, where scattered data would be lost with every run needing it.
        shared = self.client.submit(_identity, self.plan, pure=False)
        # On every worker before the runs: else the scheduler queues them all on the one worker
        # that holds it, and work stealing has to spread them out again. Not when the plan is
        # shared again after a worker died: there may be no worker yet (replicate refuses), and
        # the few runs retried then need no spreading.
        if not hasattr(self, "shared"):
            self.client.replicate([shared])
        return shared

    def enter(self, row: RunRow) -> None:
        self.rows[row.run] = row
        self.bar.update(1)

    def collect(self, groups: Sequence[Sequence[Case]]) -> list[_Suspect]:
        """Run each group of cases as one task and enter their rows; return the cases whose
        task failed without giving rows, with the error, for the caller to run again."""
        from distributed import KilledWorker, as_completed

        if self.shared.status in ("error", "cancelled", "lost"):
            self.shared.release()
            self.shared = self._share()
        self.futures = {self.client.submit(run_cases, self.shared, group, pure=False): group
                        for group in groups}
        failed: list[_Suspect] = []
        queue_ = as_completed(self.futures)
        for future in queue_:
            group = self.futures.pop(future)
            try:
                batch: Batch = future.result()
            except (Exception, asyncio.CancelledError) as error:
                # run_cases never raises: the task itself failed (a worker died under it, its
                # result was lost with its worker, the plan could not be computed).
                own = isinstance(error, KilledWorker) and error.task == future.key
                failed.extend(_Suspect(case, f"{type(error).__name__}: {error}", own)
                              for case in group)
                continue
            finally:
                future.release()
            for row in batch.rows:
                self.enter(row)
            if batch.hung_worker is not None:
                self._restart(batch.hung_worker)
            if batch.left:
                again = self.client.submit(run_cases, self.shared, batch.left, pure=False)
                self.futures[again] = batch.left
                queue_.add(again)
        return failed

    def _restart(self, worker: str) -> None:
        """Restart the worker whose thread still runs a run that timed out (its nanny starts a
        new process), so that it stops taking a core; its other tasks go elsewhere or wait."""
        try:
            self.client.restart_workers([worker], timeout=60, raise_for_error=False)
        except Exception as error:  # no nanny, or it did not answer: the sweep goes on
            print(f"twip-fmu: warning: could not restart worker {worker} after a run timed "
                  f"out ({type(error).__name__}: {error}); it keeps running that run",
                  file=sys.stderr)

    def close(self) -> None:
        """Cancel what is still in flight (after Ctrl-C) and release the plan."""
        if self.futures:
            self.client.cancel(list(self.futures))
        self.shared.release()


def _identity(plan: RunPlan) -> RunPlan:
    return plan


def _batch_size(runs: int, slots: int) -> int:
    """Runs per task: each task costs the scheduler, the client and the worker a few ms, as
    much as 5 % of a run of the tilt test, so runs travel in batches; about 25 batches per
    task slot keep the workers evenly loaded to the end, and at most 16 runs per batch keep the
    progress bar moving."""
    return max(1, min(16, math.ceil(runs / (25 * max(slots, 1)))))


def _progress(sweep: Sweep, total: int, show: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=sweep.name, unit="run", file=sys.stderr, dynamic_ncols=True,
                disable=not show)


# ---------------------------------------------------------------------------------------------
# Results: table, plot, summary


@dataclass(frozen=True)
class Written:
    files: Mapping[str, Path]  # format -> file: "CSV", "Parquet", "PNG"
    skipped: Mapping[str, str]  # format -> why it was not written

    def describe(self) -> str:
        lines = [f"  wrote {fmt}: {path}" for fmt, path in self.files.items()]
        lines += [f"  no {fmt}: {why}" for fmt, why in self.skipped.items()]
        return "\n".join(lines)


def _described(name: str) -> Metric | Variable | None:
    """What a column is: a metric, a variable of the plant or a setting of the controller."""
    return METRICS.get(name) or BY_NAME.get(name) or CONTROLLER_SWEEPABLE.get(name)


def _unit_of(name: str) -> str:
    described = _described(name)
    return (described.unit or "") if described is not None else ""


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(value)


def write_csv(result: SweepResult, path: Path) -> None:
    """One row per run; an empty cell is no value (a failed run, or NaN: no fall)."""
    sweep = result.sweep
    with path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file)
        writer.writerow(result.columns)
        for r in result.rows:
            writer.writerow([
                r.run,
                *(_cell(r.values[n]) for n in sweep.swept),
                *(_cell(r.metrics.get(m, math.nan)) for m in sweep.metrics),
                r.status,
                r.error,
            ])


def write_parquet(result: SweepResult, path: Path) -> None:
    """The CSV's table with typed columns (null for no value) and each column's unit."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    def floats(values: np.ndarray) -> Any:
        return pa.array([None if math.isnan(v) else float(v) for v in values], pa.float64())

    def meta(name: str) -> dict[str, str]:
        described = _described(name)
        return {"unit": _unit_of(name),
                "description": described.description if described is not None else ""}

    fields_ = [pa.field("run", pa.int64())]
    arrays = [pa.array([r.run for r in result.rows], pa.int64())]
    for name in (*result.sweep.swept, *result.sweep.metrics):
        fields_.append(pa.field(name, pa.float64(), metadata=meta(name)))
        arrays.append(floats(result.column(name)))
    fields_ += [pa.field("status", pa.string()), pa.field("error", pa.string())]
    arrays += [pa.array([r.status for r in result.rows]), pa.array([r.error for r in result.rows])]
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields_)), path)


def output_paths(name: str, out_dir: str | Path = DEFAULT_OUT, *,
                 complete: bool = True) -> dict[str, Path]:
    """Format -> file of the outputs of the sweep ``name``: ``<out_dir>/<name>.csv``,
    ``.parquet`` and ``.png``; ``<name>.partial.*`` for an interrupted sweep, so that its table
    never replaces a complete one."""
    stem = name if complete else f"{name}.partial"
    out_dir = Path(out_dir)
    return {fmt: out_dir / f"{stem}.{ext}"
            for fmt, ext in (("CSV", "csv"), ("Parquet", "parquet"), ("PNG", "png"))}


def check_output_paths(name: str, out_dir: str | Path = DEFAULT_OUT) -> None:
    """Raise ``scenario.OutputError`` naming the folder or file if the outputs of the sweep
    ``name`` (complete or partial) could not be written: checked before anything runs."""
    check_outputs(out_dir, [name, f"{name}.partial"])
    for complete in (True, False):
        for target in output_paths(name, out_dir, complete=complete).values():
            if target.is_dir():
                raise OutputError(f"output file {target} is a folder; remove it or choose "
                                  "another --out")


def write_outputs(result: SweepResult, out_dir: str | Path = DEFAULT_OUT) -> Written:
    """``<out_dir>/<name>.csv``, ``.parquet`` if pyarrow is installed, and ``.png``
    (``<name>.partial.*`` if the sweep was interrupted). Each is written under a temporary name
    and all are renamed together at the end: an error or a Ctrl-C leaves none half-written."""
    paths = output_paths(result.sweep.name, out_dir, complete=result.complete)
    skipped: dict[str, str] = {}
    # Parquet is an optional format, not an optional dependency of the code: it is decided by
    # looking, and the output says which formats were written.
    if importlib.util.find_spec("pyarrow") is None:
        skipped["Parquet"] = "pyarrow is not installed (pip install pyarrow)"
        del paths["Parquet"]
    writers = {"CSV": write_csv, "Parquet": write_parquet, "PNG": plot_sweep}
    with atomic_outputs(*paths.values()) as temporaries:
        for fmt, temporary in zip(paths, temporaries, strict=True):
            writers[fmt](result, temporary)
    return Written(paths, skipped)


def _label(name: str) -> str:
    unit = _unit_of(name)
    return f"{name} [{unit}]" if unit else name


def plot_sweep(result: SweepResult, path: Path, metric: str | None = None) -> None:
    """A line over one grid variable, a heat map over two, else the metric against each swept
    variable (one panel each) and its histogram. Failed runs are marked."""
    from matplotlib.figure import Figure

    sweep = result.sweep
    metric = metric or sweep.plot_metric or sweep.metrics[0]
    values = result.column(metric)
    ok = np.array([r.status == "ok" for r in result.rows])
    if len(sweep.grid) == 1 and not sweep.random:
        fig = Figure(figsize=(7.0, 4.2), layout="constrained")
        _line(fig.subplots(), result, metric, values, ok)
    elif len(sweep.grid) == 2 and not sweep.random:
        fig = Figure(figsize=(8.0, 5.6), layout="constrained")
        _heat_map(fig, result, metric, values, ok)
    else:
        names = sweep.swept
        panels = len(names) + 1
        columns = 2 if panels == 4 else min(panels, 3)
        rows = math.ceil(panels / columns)
        fig = Figure(figsize=(4.2 * columns, 3.4 * rows), layout="constrained")
        axes = fig.subplots(rows, columns, squeeze=False).ravel()
        for ax, name in zip(axes, names):
            _scatter(ax, result, name, metric, values, ok)
        _histogram(axes[len(names)], metric, values, ok)
        for ax in axes[len(names) + 1:]:
            ax.set_visible(False)
    errors = int(np.count_nonzero(~ok))
    note = f", {errors} failed" if errors else ""
    if not result.complete:
        note += f" (interrupted: {len(result.rows)} of {len(sweep.cases())} runs finished)"
    fig.suptitle(f"{sweep.title}\n{len(result.rows)} runs{note}", fontsize="medium")
    # The format is given: the file may be a temporary name without the .png suffix.
    fig.savefig(path, dpi=110, format="png")


def _line(ax: Any, result: SweepResult, metric: str, values: np.ndarray, ok: np.ndarray) -> None:
    (name,) = result.sweep.grid
    x = result.column(name)
    order = np.argsort(x)
    ax.plot(x[order], values[order], "o-", label=metric)
    _mark_failed(ax, x, values, ok)
    ax.set_xlabel(_label(name))
    ax.set_ylabel(_label(metric))
    ax.grid(True, alpha=0.3)


def _mark_failed(ax: Any, x: np.ndarray, values: np.ndarray, ok: np.ndarray) -> None:
    """Runs without a point: failed ones as red crosses on the bottom edge, ok ones whose metric
    does not apply (no fall) as grey ticks on the top edge."""
    edge = ax.get_xaxis_transform()  # x in data, y in axes units
    failed, missing = x[~ok], x[ok & np.isnan(values)]
    if len(failed):
        ax.plot(failed, np.zeros_like(failed), "x", color="tab:red", transform=edge,
                clip_on=False, label=f"failed run ({len(failed)})")
    if len(missing):
        ax.plot(missing, np.ones_like(missing), "|", color="grey", markersize=10,
                transform=edge, clip_on=False, label=f"no value ({len(missing)})")
    if len(failed) or len(missing):
        ax.legend(fontsize="x-small")


def _edges(centres: np.ndarray) -> np.ndarray:
    # Cell edges halfway between grid values, so an uneven grid still tiles the plane.
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    middle = (centres[1:] + centres[:-1]) / 2
    return np.concatenate(([2 * centres[0] - middle[0]], middle, [2 * centres[-1] - middle[-1]]))


def _heat_map(fig: Any, result: SweepResult, metric: str, values: np.ndarray,
              ok: np.ndarray) -> None:
    import matplotlib as mpl

    x_name, y_name = result.sweep.grid
    xs = np.array(sorted(result.sweep.grid[x_name]))
    ys = np.array(sorted(result.sweep.grid[y_name]))
    grid = np.full((len(ys), len(xs)), np.nan)
    failed = np.zeros_like(grid, dtype=bool)
    x_index = {v: i for i, v in enumerate(xs)}
    y_index = {v: i for i, v in enumerate(ys)}
    for row, value, good in zip(result.rows, values, ok):
        i, j = y_index[row.values[y_name]], x_index[row.values[x_name]]
        grid[i, j] = value
        failed[i, j] = not good
    ax = fig.subplots()
    cmap = mpl.colormaps["viridis"].with_extremes(bad="lightgrey")
    mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(grid), cmap=cmap)
    fig.colorbar(mesh, ax=ax, label=_label(metric))
    if grid.size <= 150:
        # Few cells: the numbers themselves, and why a cell has none.
        finite = grid[np.isfinite(grid)]
        middle = (finite.min() + finite.max()) / 2 if len(finite) else 0.0
        for i, j in itertools.product(range(len(ys)), range(len(xs))):
            v = grid[i, j]
            text = "failed" if failed[i, j] else ("-" if math.isnan(v) else f"{v:.3g}")
            dark = not math.isnan(v) and v < middle
            ax.text(xs[j], ys[i], text, ha="center", va="center", fontsize="x-small",
                    color="white" if dark else "black")
    ax.set_xlabel(_label(x_name))
    ax.set_ylabel(_label(y_name))
    if np.any(np.isnan(grid)):
        ax.set_title("grey: no value (failed, or - : not applicable, e.g. no fall)",
                     fontsize="small")


def _scatter(ax: Any, result: SweepResult, name: str, metric: str, values: np.ndarray,
             ok: np.ndarray) -> None:
    x = result.column(name)
    ax.plot(x[ok], values[ok], ".", alpha=0.6, markersize=4)
    _mark_failed(ax, x, values, ok)
    ax.set_xlabel(_label(name))
    ax.set_ylabel(_label(metric))
    ax.grid(True, alpha=0.3)


def _histogram(ax: Any, metric: str, values: np.ndarray, ok: np.ndarray) -> None:
    finite = values[ok & np.isfinite(values)]
    if len(finite):
        ax.hist(finite, bins=min(40, max(5, len(finite) // 10)))
    missing = int(np.count_nonzero(ok & ~np.isfinite(values)))
    ax.set_xlabel(_label(metric))
    ax.set_ylabel("runs")
    if missing:
        ax.set_title(f"{missing} ok runs without a value", fontsize="small")
    ax.grid(True, alpha=0.3)


def _format(name: str, value: float) -> str:
    unit = _unit_of(name)
    return f"{value:.6g}" + (f" {unit}" if unit else "")


def _summary_lines(result: SweepResult) -> list[str]:
    sweep = result.sweep
    n, failed = len(result.rows), result.failed()
    rate = n / result.elapsed if result.elapsed > 0 else math.inf
    workers = f"{result.workers} worker{'s' if result.workers != 1 else ''}"
    lines = [
        f"{sweep.name}: {sweep.title}" + ("" if result.complete else
                                          f" (interrupted: {n} of {len(sweep.cases())} runs)"),
        f"  {n} runs of {sweep.scenario.name} on {workers} ({result.where}) in "
        f"{result.elapsed:.2f} s ({rate:.1f} runs/s): {n - len(failed)} ok, {len(failed)} failed",
    ]
    if isinstance(sweep.scenario, ClosedLoopScenario):
        s = sweep.scenario
        robot = "the nominal robot" if sweep.design == "nominal" else "each run's robot"
        limit = ("tau_max swept" if "tau_max" in sweep.swept else
                 f"tau_max = {sweep.start.get('tau_max', s.tau_max):g} N.m")
        lines.append(f"  controller: LQR ({s.mode} tracking, {limit}), designed for {robot}")

    def at(row: RunRow) -> str:
        return f"run {row.run}: " + ", ".join(f"{k} = {v:.6g}" for k, v in row.values.items())

    ok = np.array([r.status == "ok" for r in result.rows])
    for metric in sweep.metrics:
        values = result.column(metric)
        good = ok & np.isfinite(values)
        if not np.any(good):
            lines.append(f"  {metric}: no value in any of the {np.count_nonzero(ok)} ok runs")
            continue
        masked = np.where(good, values, np.nan)
        low, high = int(np.nanargmin(masked)), int(np.nanargmax(masked))
        none = int(np.count_nonzero(ok & ~np.isfinite(values)))
        # The mean too: of a 0/1 metric (recovered, fallen) it is the share of the runs.
        spread = (f"min {_format(metric, values[low])} ({at(result.rows[low])}), median "
                  f"{_format(metric, float(np.median(values[good])))}, mean "
                  f"{_format(metric, float(np.mean(values[good])))}, max "
                  f"{_format(metric, values[high])} ({at(result.rows[high])})")
        if values[low] == values[high]:
            spread = f"{_format(metric, values[low])} in every run with a value"
        lines.append(f"  {metric}: {spread}" + (f"; no value in {none} ok runs" if none else ""))
    for r in failed[:5]:
        lines.append(f"  failed: {at(r)}: {r.error}")
    if len(failed) > 5:
        lines.append(f"  ... and {len(failed) - 5} more failed runs (status = error in the table)")
    return lines


# ---------------------------------------------------------------------------------------------
# Command line: ``twip-fmu sweep SPEC``


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sweep SPEC [--fmu FMU] [--scheduler tcp://HOST:PORT] [--workers N] [--out DIR]
    [--no-progress]`` (``subparsers`` of ``add_subparsers``); it runs :func:`run`."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "sweep", help="run a parameter sweep or Monte Carlo spec on Dask",
        description="Run every case of a sweep spec (TOML) on Dask: a local cluster of one "
                    "worker process per core, or an existing cluster. Writes <out>/<name>.csv, "
                    ".parquet (with pyarrow) and .png.",
    )
    parser.add_argument("spec", type=Path, metavar="SPEC.toml")
    parser.add_argument("--fmu", type=Path, default=DEFAULT_FMU,
                        help=f"FMU to run (default {DEFAULT_FMU})")
    parser.add_argument("--controller", type=Path, default=DEFAULT_CONTROLLER,
                        help="controller FMU of a closed-loop sweep (default "
                             f"{DEFAULT_CONTROLLER})")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run on this Dask cluster instead of a local one")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="worker processes of the local cluster (default: one per core)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"folder for the table and plot (default {DEFAULT_OUT}/)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """``twip-fmu sweep``: 0 when the sweep ran (failed runs are rows of its table), 2 when the
    spec, the FMU, the options or the output folder are wrong, or the scheduler cannot be
    reached (checked before anything runs), 130 when interrupted (Ctrl-C): the runs that
    finished are written as ``<name>.partial.*``."""
    try:
        sweep = load_sweep(args.spec)
    except SweepError as error:
        return _fail(str(error))
    if not args.fmu.is_file():
        return _fail(f"{args.fmu}: no such FMU; build it first with `twip-fmu build -o {args.fmu}`")
    if sweep.closed_loop and not args.controller.is_file():
        return _fail(f"{args.controller}: no such controller FMU; build it first with "
                     f"`twip-fmu build-controller -o {args.controller}`")
    if args.scheduler is not None and args.workers is not None:
        return _fail("--workers sizes the local cluster; a --scheduler's cluster has its own")
    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers must be >= 1, not {args.workers}")
    try:
        check_output_paths(sweep.name, args.out)
    except OutputError as error:
        return _fail(str(error))
    try:
        result = run_sweep(sweep, args.fmu, scheduler=args.scheduler, workers=args.workers,
                           progress=not args.no_progress, controller=args.controller)
    except SweepInterrupted as interrupted:
        return _interrupted(interrupted.result, args.out)
    except OSError as error:
        if args.scheduler is None:
            raise
        # distributed raises OSError (a TimeoutError) when no scheduler answers.
        return _fail(f"cannot reach the Dask scheduler {args.scheduler}: {error}")
    written = write_outputs(result, args.out)
    print(result.summary())
    print(written.describe(), flush=True)
    return 0


#: The exit status after Ctrl-C (SIGINT), the shell's convention (128 + 2).
INTERRUPTED = 130


def _interrupted(result: SweepResult, out_dir: Path) -> int:
    total = len(result.sweep.cases())
    what = f"{len(result.rows)} of {total} runs finished"
    if not result.rows:
        print(f"twip-fmu: interrupted: {what}; nothing written", file=sys.stderr)
        return INTERRUPTED
    try:
        written = write_outputs(result, out_dir)
    except KeyboardInterrupt:
        print(f"twip-fmu: interrupted: {what}; interrupted again while writing them: nothing "
              "written", file=sys.stderr)
        return INTERRUPTED
    print(f"twip-fmu: interrupted: {what}; partial table: {written.files['CSV']}",
          file=sys.stderr, flush=True)
    return INTERRUPTED


def _fail(message: str) -> int:
    print(f"twip-fmu: error: {message}", file=sys.stderr)
    return 2


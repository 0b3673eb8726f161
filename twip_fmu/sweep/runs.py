"""One run of a sweep: its case, its plan (what every run of a sweep shares), the open-loop and
closed-loop runners, the per-run time limit and batches of runs."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from twip_fmu.analysis.linearize import parameters_from
from twip_fmu.model.physics import Parameters
from twip_fmu.model.variables import INPUT_NAMES, OUTPUT_NAMES
from twip_fmu.simulate.closed_loop import (
    ClosedLoopScenario,
)
from twip_fmu.simulate.cosim import COLUMNS as CLOSED_LOOP_COLUMNS
from twip_fmu.simulate.cosim import drive
from twip_fmu.simulate.scenario import (
    InputSchedule,
    Scenario,
    result_table,
)
from twip_fmu.sweep.base import CONTROLLER_SWEEPABLE, FMI2_FATAL, SweepError
from twip_fmu.sweep.instances import (
    _COUNTS,
    _THREAD,
    FmuError,
    FmuFile,
    FmuInstance,
    _discard_instance,
    fmu_instance,
)
from twip_fmu.sweep.metrics import Metric, RunOutput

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
    (``cosim.drive``: the same master and the same steps; with two native FMUs its compiled
    loop, ``cosim.choose_master``), on this thread's reused instances of both FMUs.
    ``nominal``: the controller's gains are designed once, for the robot the scenario and the
    sweep's ``[start]`` describe, whatever the run's robot is (how robust is that design?);
    ``matched``: designed for each run's own robot (how good can it be?)."""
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
        robot = parameters_from(starts, plan.plant_parameters)
        gains = scenario.lqr_design(robot).fmu_start_values()
    gains = {**gains, **settings}  # the LQR gains do not depend on the torque limit
    try:
        table = drive(
            plant.port,
            controller.port,
            plant_starts=starts,
            controller_starts=gains,
            **scenario.run_arguments(),
        )
    except FMICallException as error:
        logged = [
            f"{who}: {m}"
            for who, fmu in (("plant", plant), ("controller", controller))
            for m in fmu.kept_errors()
        ]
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
    False: frozenset({"time", *INPUT_NAMES, *OUTPUT_NAMES}),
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
        if getattr(error, "status", None) == FMI2_FATAL:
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
    return _error_row(
        case,
        f"TimedOut: the run took more than run_timeout = {limit:g} s of wall "
        "time and was stopped; raise run_timeout in the sweep spec if it "
        "needs longer",
    )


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
            assert plan.time_limit is not None  # a run is stopped only under a time limit
            rows.append(_timed_out(case, plan.time_limit))
            return Batch(tuple(rows), tuple(cases[i + 1 :]), _worker_address())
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

"""What every run of a sweep shares: its :class:`~twip_fmu.sweep.runs.RunPlan`
(:func:`make_plan`) and the wall time one run may take (:func:`run_time_limit`).

Part of :mod:`twip_fmu.sweep.execute` (which re-exports these names).
"""

from __future__ import annotations

from pathlib import Path
from typing import TypedDict

from twip_fmu.analysis.linearize import parameters_from
from twip_fmu.model.variables import OUTPUT_NAMES
from twip_fmu.simulate.cosim import DEFAULT_CONTROLLER, built_parameters
from twip_fmu.simulate.scenario import (
    DEFAULT_FMU,
    Scenario,
    input_schedule,
)
from twip_fmu.simulate.timegrid import grid_steps
from twip_fmu.sweep.instances import FmuFile
from twip_fmu.sweep.metrics import METRICS, Metric
from twip_fmu.sweep.runs import RUNNERS, Runner, RunPlan
from twip_fmu.sweep.spec import Sweep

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


class _Common(TypedDict):
    """The fields of a ``RunPlan`` that open and closed loop share."""

    fmu: FmuFile
    metrics: tuple[Metric, ...]
    outputs: tuple[str, ...]
    runner: Runner
    time_limit: float | None


def make_plan(
    sweep: Sweep,
    fmu: str | Path = DEFAULT_FMU,
    runner: Runner | None = None,
    controller: str | Path = DEFAULT_CONTROLLER,
) -> RunPlan:
    """What every run of ``sweep`` shares. ``runner`` overrides the spec's named runner;
    ``controller`` is the controller FMU of a closed-loop sweep."""
    fmu = Path(fmu)
    if not fmu.is_file():
        raise FileNotFoundError(f"{fmu}: no such FMU (build it with `twip-fmu build -o {fmu}`)")
    scenario = sweep.scenario
    metrics = tuple(METRICS[m] for m in sweep.metrics)
    needed = {"fallen", *(n for m in metrics for n in m.needs)}
    common: _Common = {
        "fmu": FmuFile.read(fmu),
        "metrics": metrics,
        "outputs": tuple(n for n in OUTPUT_NAMES if n in needed),
        "runner": runner or RUNNERS[sweep.runner],
        "time_limit": run_time_limit(sweep),
    }
    if isinstance(scenario, Scenario):
        schedule = input_schedule(scenario)
        return RunPlan(
            scenario=scenario,
            schedule=schedule,
            fmpy_input=schedule.fmpy_input(),
            starts={**scenario.parameters, **scenario.start, **sweep.start},
            **common,
        )
    controller = Path(controller)
    if not controller.is_file():
        raise FileNotFoundError(
            f"{controller}: no such controller FMU (build it with "
            f"`twip-fmu build-controller -o {controller}`)"
        )
    starts = {**scenario.plant_starts(), **sweep.start}
    from fmpy import read_model_description

    own = built_parameters(read_model_description(str(fmu)))
    # The nominal design, as `twip-fmu closed-loop` makes it for the scenario's robot.
    nominal = scenario.lqr_design(parameters_from(starts, own))
    return RunPlan(
        scenario=scenario,
        starts=starts,
        controller=FmuFile.read(controller),
        design=sweep.design,
        controller_starts=nominal.fmu_start_values(),
        plant_parameters=own,
        **common,
    )

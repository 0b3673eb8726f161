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

import itertools
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.io.files import ScenarioError, check_name, finite_number, relative_file
from twip_fmu.io.schema import Key, Schema, load
from twip_fmu.io.ssv import SsvError
from twip_fmu.simulate.closed_loop import (
    ClosedLoopScenario,
    ClosedLoopScenarioError,
    load_closed_loop,
)
from twip_fmu.simulate.scenario import (
    Scenario,
    load_scenario,
)
from twip_fmu.simulate.timegrid import grid_steps
from twip_fmu.sweep.base import CONTROLLER_SWEEPABLE, SWEEPABLE, SweepError
from twip_fmu.sweep.metrics import METRICS
from twip_fmu.sweep.runs import _COLUMNS, CLOSED_LOOP_RUNNERS, DESIGNS, RUNNERS, Case, Design

# The spec and its reading live here; the varied values (distributions, the checks of [start],
# [grid] and [random]) are a module of their own (issue 13: no module over 600 lines),
# re-exported for callers (gym/randomize.py reads [random] tables with _random).
from twip_fmu.sweep.spec_values import (
    DISTRIBUTIONS,
    MAX_RUNS,
    Distribution,
    LogNormal,
    Normal,
    Uniform,
    _attempt,
    _grid,
    _random,
    _unknown,
    _values,
)

#: The module's public names, those of its part included: callers import them from here.
__all__ = [
    "DISTRIBUTIONS",
    "MAX_RUNS",
    "SCHEMA",
    "Distribution",
    "LogNormal",
    "Normal",
    "Sweep",
    "Uniform",
    "load_sweep",
]


# ---------------------------------------------------------------------------------------------
# The spec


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
        draws = {
            name: dist.draw(_generator(self.seed, name), n) for name, dist in self.random.items()
        }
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


#: The spec's tables whose entries ``variable = <value>`` name sweepable variables: what each
#: is, and its value.
_VARIABLE_TABLES = {
    "start": ("start values for every run", "value"),
    "grid": ("every combination of these values", "values"),
    "random": ("Monte Carlo draws", "{ distribution = ... }"),
}


#: The spec's keys (what each names, a variable, a metric, a runner, is checked by :func:`_parse`).
SCHEMA = Schema(
    (
        Key("name", "any", "the output files' name (<name>.csv, .parquet, .png); default: stem"),
        Key("title", "string", "the figure's title; default: the scenario's title"),
        Key("scenario", "any", "the scenario every run executes, relative to this file"),
        Key("stop_time", "number", "[s]: overrides the scenario's stop time"),
        Key("step", "number", "[s]: overrides the scenario's communication step"),
        Key("runner", "any", "how one run executes, a name in RUNNERS; default open_loop"),
        Key("design", "any", "the closed loop's gains: nominal (default) or matched"),
        Key("metrics", "any", "the metrics of each run, names in METRICS"),
        *(
            Key(name, "table", description, default={}, entries=f"variable = {value}")
            for name, (description, value) in _VARIABLE_TABLES.items()
        ),
        Key("runs", "any", "with [random]: draws per grid point"),
        Key("seed", "any", "with [random]: the seed"),
        Key(
            "plot",
            "table",
            "the figure",
            default={},
            keys=Schema((Key("metric", "any", "the metric plotted; default: the first"),)),
            entries="metric = name",
        ),
        Key(
            "run_timeout",
            "number",
            "the wall time one run may take before it is stopped and its row fails",
            above=0.0,
            unit="s",
        ),
    )
)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep spec and its scenario; raises :class:`SweepError` naming every
    problem of the spec at once (a problem in one key never hides those of the others) before
    anything runs."""
    path = Path(path)
    try:
        return load(path, SCHEMA, _parse, SweepError, "sweep spec", "sweep", SweepError.of)
    except OSError as error:
        raise SweepError(f"{path}: {error.strerror or error}") from None


def _parse(data: dict[str, Any], path: Path, problems: list[str]) -> Sweep | None:
    name = _attempt(problems, check_name, data.get("name", path.stem))
    runner = data.get("runner", "open_loop")
    if not isinstance(runner, str) or runner not in RUNNERS:
        problems.append(f"runner {runner!r} is not one of {', '.join(RUNNERS)}")
        runner = None
    closed = runner in CLOSED_LOOP_RUNNERS
    scenario = _scenario(data, path, runner, problems)
    scenario = _timing(scenario, data, problems)
    run_timeout = data.get("run_timeout")

    design = data.get("design", "nominal")
    if "design" in data and runner is not None and not closed:
        runners = ", ".join(sorted(CLOSED_LOOP_RUNNERS))
        problems.append(
            f"design (the controller's gains) applies to the runners {runners}, not to {runner}"
        )
    elif design not in DESIGNS:
        problems.append(f"design {design!r} is not one of {', '.join(DESIGNS)}")
    metrics = _metrics(data.get("metrics"), runner, closed, problems)

    sweepable = {**SWEEPABLE, **CONTROLLER_SWEEPABLE} if closed else SWEEPABLE
    start_table, grid_table, random_table = data["start"], data["grid"], data["random"]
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
    runs = _count(data, "runs", 1, "runs (Monte Carlo draws per grid point)", monte_carlo, problems)
    seed = _count(data, "seed", 0, "seed", monte_carlo, problems)
    if not monte_carlo:
        for key in ("runs", "seed"):
            if key in data:
                problems.append(
                    f"{key} applies to Monte Carlo draws ([random]); a grid runs "
                    "each of its points once"
                )
    if runs is not None or not monte_carlo:
        total = math.prod(len(v) for v in grid.values()) * ((runs or 1) if monte_carlo else 1)
        if total > MAX_RUNS:
            problems.append(
                f"{total:,} runs (the product of the [grid] sizes, times runs with "
                f"[random]); at most {MAX_RUNS:,} are allowed in one sweep (each "
                "run's case and row are kept in memory): split the sweep"
            )

    plot_metric = data["plot"].get("metric")
    if plot_metric is not None and metrics is not None and plot_metric not in metrics:
        problems.append(
            f"[plot] metric {plot_metric!r} is not one of the sweep's metrics {metrics}"
        )
    title = data.get("title", scenario.title if scenario is not None else "")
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


def _metrics(
    metrics: object, runner: str | None, closed: bool, problems: list[str]
) -> list[str] | None:
    """The spec's ``metrics``, each a name in ``METRICS`` that ``runner`` records the columns of,
    once; ``None`` (with the problem) if it is not a list of names."""
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        problems.append(
            f"metrics must be a non-empty list of metric names (of "
            f"{', '.join(METRICS)}), not {metrics!r}"
        )
        return None
    for metric in metrics:
        if metric not in METRICS:
            problems.append(f"metrics: {_unknown(metric, METRICS, 'metric')}")
        elif runner is not None and (
            missing := sorted(set(METRICS[metric].needs) - _COLUMNS[closed])
        ):
            problems.append(
                f"metrics: {metric} needs {', '.join(missing)}, which the "
                f"{runner} runner does not record"
            )
    if len(set(metrics)) != len(metrics):
        problems.append(f"metrics: each metric once (one column each), not {metrics}")
    return metrics


def _scenario(
    data: Mapping[str, Any], path: Path, runner: str | None, problems: list[str]
) -> Scenario | ClosedLoopScenario | None:
    closed = runner in CLOSED_LOOP_RUNNERS
    kind = "closed-loop scenario (scenarios/closed_loop/)" if closed else "scenario"
    if not isinstance(data.get("scenario"), str):
        problems.append(
            f"scenario must be the path of a {kind} file (.toml), relative to this "
            f"file, not {data.get('scenario')!r}"
        )
        return None
    if runner is None:  # which kind of scenario to read depends on the runner
        return None
    try:
        # Relative to this spec, so that a copy finds the scenario beside it or names the path.
        scenario = relative_file(path, data["scenario"], "scenario", f"a {kind} file (.toml)")
    except ValueError as error:
        problems.append(str(error))
        return None
    try:
        return (load_closed_loop if closed else load_scenario)(scenario)
    except (ScenarioError, ClosedLoopScenarioError, SsvError) as error:
        problems.append(
            f"scenario {data['scenario']} (the {runner} runner takes a {kind}): {error}"
        )
    except OSError as error:
        problems.append(f"scenario = {data['scenario']!r}: {scenario}: {error.strerror or error}")
    return None


def _timing(
    scenario: Scenario | ClosedLoopScenario | None, data: Mapping[str, Any], problems: list[str]
) -> Scenario | ClosedLoopScenario | None:
    """The scenario with the spec's stop time and step; the grid is checked even when the
    scenario could not be read, if the spec gives both."""
    checked = {
        k: _attempt(problems, finite_number, data[k], k) for k in ("stop_time", "step") if k in data
    }
    given = {k: v for k, v in checked.items() if v is not None}
    if len(given) < len(checked):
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


def _count(
    data: Mapping[str, Any], key: str, low: int, what: str, required: bool, problems: list[str]
) -> int | None:
    if key not in data:
        if required:
            problems.append(
                f"{what} must be an integer >= {low}, given with [random]; it is missing"
            )
        return None
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        problems.append(f"{what} must be an integer >= {low}, not {value!r}")
        return None
    return value

"""The one runner: :func:`run_scenario` runs a scenario on its FMU with fmpy and writes the
CSV, the figure and the JSON record of what the run used."""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.io.files import (
    ScenarioError,
    ScenarioRunError,
    atomic_outputs,
    check_outputs,
    extreme_values,
    file_notes,
    fmu_identity,
    run_title,
    write_json,
)
from twip_fmu.io.ssv import ParameterFile
from twip_fmu.model.variables import Variable
from twip_fmu.paper.hypotheses import (
    COMPARE_MODELS,
    PaperTest,
    hypothesis_model,
    paper_test,
    robot_differences,
)
from twip_fmu.simulate.scenario.check import _evaluate
from twip_fmu.simulate.scenario.format import Scenario, ScenarioBase
from twip_fmu.simulate.scenario.plants import (
    DEFAULT_OUT,
    MODELS,
    MOTOR,
    TORQUE,
    Model,
    _initial,
    _robot_initial,
    _start,
)
from twip_fmu.simulate.scenario.result import ScenarioResult
from twip_fmu.simulate.scenario.schedule import (
    _with_sensor_columns,
    column_names,
    input_schedule,
    result_table,
)
from twip_fmu.simulate.signals import InputSignal


def run_scenario(
    scenario: Scenario,
    fmu: Path | None = None,
    out_dir: Path = DEFAULT_OUT,
    params: Mapping[str, float] | ParameterFile | None = None,
    show: bool = False,
) -> ScenarioResult:
    """Run ``scenario`` on ``fmu`` with fmpy; write ``<out_dir>/<name>.csv``, ``.png`` and
    ``.json`` (what the run used, :func:`run_record`). ``fmu`` defaults to the scenario's model's
    (``dist/TWIP.fmu``, or ``dist/TWIP_motor.fmu`` for ``plant = "motor"``).

    ``params`` (values, or a ``ssv.ParameterFile`` whose path and warnings are then recorded)
    override start values last. Invalid values raise :class:`ScenarioError` before anything
    runs; a failure inside the FMU raises ``RuntimeError`` with its log.
    """
    from fmpy import read_model_description, simulate_fmu

    kind = scenario.kind
    params_file = params if isinstance(params, ParameterFile) else None
    overrides = dict(params.values if isinstance(params, ParameterFile) else params or {})
    _check_params(kind, overrides)
    fmu = Path(fmu) if fmu is not None else kind.default_fmu
    if not fmu.is_file():
        raise FileNotFoundError(f"{fmu}: no such FMU (build it with {kind.build.format(fmu=fmu)})")
    out_dir = Path(out_dir)
    check_outputs(out_dir, [scenario.name])

    starts = {**scenario.parameters, **scenario.start, **overrides}
    schedule = input_schedule(scenario)
    # The values a failure is most likely due to, named in its message.
    given = {
        **{f"[start] {k}": v for k, v in starts.items()},
        **{f"[inputs] {n}": float(np.max(np.abs(v))) for n, v in schedule.values.items()},
    }
    # The FMU is unzipped here, not by simulate_fmu: fmpy removes its own folder only when the
    # run returns, so an error or a Ctrl-C would leave it in the temporary directory.
    with tempfile.TemporaryDirectory(prefix="twip_scenario_") as unzipped:
        from fmpy import extract

        extract(str(fmu), unzipped)
        md = read_model_description(unzipped)
        _check_model(fmu, md, kind)
        p, y0 = _initial(md, starts) if kind is TORQUE else _robot_initial(md, starts)
        fmu_defaults = {n: _start(md, n) for n in kind.title_fields}
        applied = {**fmu_defaults, **{k: float(v) for k, v in starts.items() if k in fmu_defaults}}
        zero_torque = not any(np.any(v != 0.0) for v in schedule.values.values())
        if "paper_autonomous" in scenario.compare and not zero_torque:
            raise ScenarioError(
                "compare: paper_autonomous is the zero-torque model (31)-(33); "
                "this scenario has torque inputs"
            )
        test = paper_test(scenario.paper, p, applied, zero_torque)
        notes = _notes(scenario, params_file, test)
        compare_names = list(scenario.compare)
        if "paper_autonomous" in compare_names and (robot := robot_differences(p)):
            # (31)-(33) carry Table 1's numbers: for another robot there is nothing to compare.
            compare_names.remove("paper_autonomous")
            names = ", ".join(change.partition(" ")[0] for change in robot)
            notes.append(
                "compare: paper_autonomous not run: (31)-(33) print Table 1's numbers, "
                f"and this robot differs ({names})"
            )
        # Every model is built before the FMU runs: a bad hypothesis must not leave half a result.
        compared = [(name, COMPARE_MODELS[name][1](p)) for name in compare_names]
        changed = [
            (h, hypothesis_model(h, p.replace(**h.params)) if h.changes else None)
            for h in scenario.hypotheses
        ]
        messages: list[tuple[int, str]] = []

        def logger(
            _component: object, _instance: object, status: int, _category: object, message: bytes
        ) -> None:
            messages.append((status, message.decode(errors="replace")))

        from fmpy.fmi1 import FMICallException

        try:
            raw = simulate_fmu(
                unzipped,
                model_description=md,
                stop_time=scenario.stop_time,
                output_interval=scenario.step,
                start_values={
                    # An Integer variable (the motor FMU's enc_cpr, seed) takes an int.
                    k: int(v) if kind.by_name[k].type == "Integer" else v
                    for k, v in starts.items()
                },
                input=schedule.fmpy_input(),
                output=list(scenario.recorded()),
                debug_logging=True,  # pythonfmu forwards log messages only with logging on
                logger=logger,
            )
        except FMICallException as error:
            raise _run_error(fmu, f"{error}", messages, given) from None
        finally:
            release_fmpy_logger()
    errors = [m for status, m in messages if status >= 2]  # fmi2Discard and worse
    if errors:
        raise _run_error(fmu, "", messages, given)
    if not np.array_equal(raw["time"], schedule.points):
        raise RuntimeError("fmpy did not step on the communication points the inputs assume")

    result = result_table(raw, schedule)
    if kind is MOTOR:
        result = _with_sensor_columns(result, schedule, md, starts)
    if not all(np.all(np.isfinite(result[n])) for n in column_names(result)):
        raise _run_error(fmu, "non-finite outputs without an error status", messages, given)
    try:
        outcome = _evaluate(
            scenario,
            result,
            schedule,
            test.reported,
            starts,
            p,
            y0,
            compared,
            changed,
            messages,
            out_dir,
        )
    except ScenarioError:
        raise
    except (ArithmeticError, ValueError) as error:
        # The reference and compared models are plain floating point: an extreme but finite
        # value ends in "math domain error" or an overflow there, which names nothing.
        raise ScenarioRunError(
            f"the reference model could not follow the FMU's run ({error}); the scenario's most "
            f"extreme values: {', '.join(extreme_values(given))}"
        ) from None
    sources = {
        n: "--params"
        if n in overrides
        else "[start]"
        if n in scenario.start
        else "parameters"
        if n in scenario.parameters
        else "FMU"
        for n in applied
    }
    outcome = replace(
        outcome,
        scenario=replace(
            scenario,
            title=run_title(
                scenario.title_template or scenario.title,
                applied,
                {**fmu_defaults, **scenario.parameters, **scenario.start},
                overrides,
            ),
        ),
        json=out_dir / f"{scenario.name}.json",
        applied=applied,
        sources=sources,
        fmu_defaults=fmu_defaults,
        notes=tuple(notes),
    )
    record = run_record(outcome, fmu, md, params_file)
    assert outcome.json is not None
    with atomic_outputs(outcome.csv, outcome.png, outcome.json) as (csv, png, sidecar):
        from fmpy.util import write_csv

        write_csv(csv, result)
        from twip_fmu.simulate.plots import plot_result

        plot_result(outcome, show, png)
        write_json(sidecar, record)
    return outcome


def _check_params(kind: Model, overrides: Mapping[str, float]) -> None:
    """A ScenarioError naming every value of ``overrides`` (``--params``) that the FMU would
    refuse: not one of its parameters, inputs or states, or out of its range."""
    problems = []
    for key, value in overrides.items():
        variable = kind.settable.get(key)
        if variable is None:
            problems.append(
                f"{key!r} is not a parameter, input or state of the {kind.name} FMU; valid: "
                f"{', '.join(kind.settable)}"
            )
        elif (why := variable.check(float(value))) is not None:
            problems.append(why)
    if problems:
        raise ScenarioError("invalid params: " + "; ".join(problems))


def _check_model(fmu: Path, md: Any, kind: Model) -> None:
    """A ScenarioError if ``fmu`` is not an FMU of the scenario's model (its inputs missing)."""
    # By causality: the motor FMU has tau_L and tau_R too, as outputs.
    names = {v.name for v in md.modelVariables if v.causality == "input"}
    missing = [n for n in kind.input_names if n not in names]
    if missing:
        other = next(m for m in MODELS.values() if m is not kind)
        raise ScenarioError(
            f"{fmu} ({md.modelName}) has no input {', '.join(missing)}: this scenario runs on "
            f'the {kind.name} FMU (plant = "{kind.name}"), {kind.default_fmu} by default; '
            f"{fmu} looks like the {other.name} FMU. Give the {kind.name} FMU with "
            f"{kind.option}"
        )


def _notes(scenario: Scenario, params_file: ParameterFile | None, test: PaperTest) -> list[str]:
    """The one-line notes a run's summary starts with."""
    notes = file_notes(
        scenario.name, scenario.source, scenario.parameter_file, scenario.parameter_warnings
    )
    if params_file is not None:
        notes += params_file.warning_lines()
    if test.note is not None:
        notes.append(f"paper: {test.note}")
    return notes


def signal_record(signal: InputSignal) -> dict[str, Any]:
    """A signal as ``<name>.json`` records it: its shape's name and its fields."""
    return {"shape": type(signal).__name__.lower(), **asdict(signal)}


def record_head(
    s: ScenarioBase, source: Path | None, params_file: ParameterFile | None, **identity: Any
) -> dict[str, Any]:
    """The entries every run's ``<name>.json`` starts with, a scenario's or a closed loop's:
    the scenario and its file (``source``), the version, ``identity`` (the FMUs' entries), the
    time grid and the parameter files."""
    from twip_fmu import __version__

    return {
        "scenario": s.name,
        "title": s.title,
        "source": None if source is None else str(source.resolve()),
        "twip_fmu_version": __version__,
        **identity,
        "stop_time": s.stop_time,
        "step": s.step,
        "parameter_files": {
            "parameters": None if s.parameter_file is None else str(s.parameter_file),
            "--params": None if params_file is None else str(params_file.path.resolve()),
        },
    }


def values_record(
    applied: Mapping[str, float],
    sources: Mapping[str, str],
    fmu_defaults: Mapping[str, float],
    by_name: Mapping[str, Variable],
) -> dict[str, dict[str, Any]]:
    """Each value a run gave the plant with its unit (of ``by_name``), where it came from and
    the FMU's own value, as ``<name>.json`` records them."""
    return {
        n: {
            "value": v,
            "unit": by_name[n].unit,
            "source": sources.get(n, "FMU"),
            "fmu_default": fmu_defaults.get(n),
        }
        for n, v in applied.items()
    }


def run_record(
    r: ScenarioResult, fmu: Path, md: Any, params_file: ParameterFile | None
) -> dict[str, Any]:
    """What a run used, as ``<name>.json`` records it beside the CSV (``fmpy.util.read_csv``
    reads no header comment): every parameter and state with its unit, where it came from and
    the FMU's own value; the start values given to the FMU; the inputs; the parameter files and
    their warnings; the FMU's identity; the paper comparison made or why not."""
    s = r.scenario
    return {
        **record_head(s, s.source, params_file, fmu=fmu_identity(fmu, md)),
        "plant": s.plant,
        "values": values_record(r.applied, r.sources, r.fmu_defaults, s.kind.by_name),
        "start_values": {k: float(v) for k, v in r.starts.items()},
        "inputs": {n: signal_record(s.signal(n)) for n in s.kind.input_names},
        "paper": [c.reported.model for c in r.paper],
        "reference_check": None if r.reference_check is None else r.reference_check.record(),
        "notes": list(r.notes),
        "csv": r.csv.name,
        "png": r.png.name,
    }


def _run_error(
    fmu: Path, what: str, messages: Sequence[tuple[int, str]], given: Mapping[str, float]
) -> ScenarioRunError:
    logged = [m for status, m in messages if status >= 2]
    cause = "; ".join(x for x in (what, " | ".join(logged)) if x) or "no message"
    return ScenarioRunError(
        f"{fmu}: the FMU could not compute the run: {cause}; the scenario's most extreme "
        f"values: {', '.join(extreme_values(given)) or 'none'} (use values within the physical "
        "range of the robot)"
    )


_FMPY_LOGGER: list[Any] = []


def release_fmpy_logger() -> None:
    """Point fmpy's native logger proxy back at fmpy's own ``printLogMessage``.

    fmpy's proxy (``fmpy.logging.addLoggerProxy``, which ``simulate_fmu`` calls when given a
    ``logger``) keeps one Python logger per process in a C global: the last one given. After
    the run that logger's callback is freed with its instance, and the next instance on fmpy's
    default callbacks (``simulate_fmu`` without a logger) that logs would call freed memory: a
    segmentation fault, seen in the test suite. Here the global is set again from callbacks
    that live as long as the process.
    """
    from ctypes import byref

    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, printLogMessage
    from fmpy.logging import addLoggerProxy

    if not _FMPY_LOGGER:
        _FMPY_LOGGER.extend((fmi2CallbackLoggerTYPE(printLogMessage), fmi2CallbackFunctions()))
    original, callbacks = _FMPY_LOGGER
    # The proxy replaces the structure's logger with itself: give it the original each time.
    callbacks.logger = original
    addLoggerProxy(byref(callbacks))

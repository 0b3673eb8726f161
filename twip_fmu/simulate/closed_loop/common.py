"""What the two closed-loop formats share: the torque plant's (``format``) and the motor FMU's
(``twip_fmu.simulate.motor_loop``), one file format with two plants.

``LoopScenario`` holds the fields both scenario classes start with; ``loop_keys`` gives the keys
both schemas end with, ``weights_key`` their controllers' weights; the functions parse the
sections whose meaning is the same for either plant: ``[start]``, the parameter file, the title,
``[references]`` and ``[disturbance]`` signals, the ``[[plot]]`` panels, the note. Each takes the
plant's variable table or names, so that a problem is reported in the same words for both.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

from twip_fmu.io.files import (
    check_keys,
    check_name,
    finite_number,
    format_title,
    relative_file,
    title_fields,
)
from twip_fmu.io.schema import Key, Schema
from twip_fmu.model.variables import Variable
from twip_fmu.simulate.scenario import ScenarioBase, panels_key
from twip_fmu.simulate.timegrid import TIME_TOL, grid_steps

PLOT_KEY = panels_key(
    Key("variables", "any", "columns of one unit"),
    Key("title", "any", "the panel's title", default=""),
)
SETTLE_FROM_KEY = Key("settle_from", "number", "settling counted from [s]", default=0.0)


def weights_key(weights: type[Any]) -> Key:
    """The ``[controller]`` key ``weights``: a table of the LQR weights, the fields of the
    dataclass ``weights``."""
    return Key(
        "weights",
        "table",
        "the LQR weights",
        default={},
        keys=Schema(tuple(Key(f.name, "number", "weight") for f in fields(weights))),
    )


def loop_keys(
    references: Sequence[str], disturbed: Sequence[str], *summary: Key
) -> tuple[Key, ...]:
    """The keys of a closed-loop file after its controller's: the signals of the references and
    of the disturbed inputs, the panels, the summary (``settle_from``, then ``summary``)."""
    return (
        Key("references", "table", f"signals of {', '.join(references)}", default={}),
        Key("disturbance", "table", f"signals of {', '.join(disturbed)}", default={}),
        PLOT_KEY,
        Key(
            "summary",
            "table",
            "what the summary computes",
            default={},
            keys=Schema((SETTLE_FROM_KEY, *summary)),
        ),
    )


_Panel = TypeVar("_Panel")


#: The fields a closed-loop scenario of either plant starts with (each plant's class adds its
#: controller's, signals' and panels' after them): those of every scenario.
LoopScenario = ScenarioBase


def start_variables(table: Sequence[Variable]) -> dict[str, Variable]:
    """The variables of ``table`` a scenario's ``[start]`` (and title) may name: the parameters
    and states; the inputs are the loop's to drive."""
    return {v.name: v for v in table if v.takes_start and v.causality != "input"}


def parse_starts(
    entries: Mapping[str, Any], variables: Mapping[str, Variable], owner: str, problems: list[str]
) -> dict[str, float]:
    """The ``[start]`` values, each a finite number within its variable's range; a key not in
    ``variables`` (those of ``start_variables``) or a value out of range is a problem naming
    ``owner`` ("the plant") or the variable."""
    starts: dict[str, float] = {}
    for key, value in entries.items():
        var = variables.get(key)
        if var is None:
            problems.append(f"[start]: {key!r} is not a parameter or state of {owner}")
            continue
        starts[key] = finite_number(value, f"[start] {key}")
        if (why := var.check(starts[key])) is not None:
            problems.append(f"[start]: {why}")
    return starts


def parse_parameter_file(
    data: Mapping[str, Any], path: Path, table: Sequence[Variable]
) -> tuple[Path | None, dict[str, float], tuple[str, ...]]:
    """``(file, values, warnings)`` of the scenario's ``parameters`` key (``None``, ``{}``,
    ``()`` without one), read with the plant's ``table``; raises ``ssv.SsvError``."""
    from twip_fmu.io.ssv import read_parameter_file

    if "parameters" not in data:
        return None, {}, ()
    # Relative to the scenario's file, so that a copy elsewhere finds the set it names (or
    # says so).
    parameter_file = relative_file(path, data["parameters"], "parameters", "a .ssv file")
    read = read_parameter_file(parameter_file, table)
    return parameter_file, dict(read.values), read.warnings


def parse_loop_fields(
    data: Mapping[str, Any], path: Path, table: Sequence[Variable], owner: str, problems: list[str]
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The fields of :class:`LoopScenario` from ``data`` (the schema checked), as keyword
    arguments of either plant's scenario class, and the parameter file's warnings: the name,
    the time grid, ``[start]`` (checked against ``table``, ``owner`` named in a problem), the
    parameter file and the title filled with the run's values."""
    name = check_name(data.get("name", path.stem))
    stop_time, step = data["stop_time"], data["step"]
    grid_steps(stop_time, step)
    variables = start_variables(table)
    starts = parse_starts(data["start"], variables, owner, problems)
    parameter_file, parameters, warnings = parse_parameter_file(data, path, table)
    return {
        "name": name,
        "title": scenario_title(data["title"], variables, {**parameters, **starts}),
        "stop_time": stop_time,
        "step": step,
        "start": starts,
        "parameter_file": parameter_file,
        "parameters": parameters,
    }, warnings


def parse_loop_signals(
    data: Mapping[str, Any],
    references: Sequence[str],
    disturbed: Sequence[str],
    fields: Mapping[str, Any],
    problems: list[str],
) -> dict[str, Any]:
    """The ``references`` and ``disturbance`` fields (keyword arguments, as
    :func:`parse_loop_fields`'): the signals of ``references`` and of the ``disturbed`` inputs,
    on the time grid of ``fields``."""
    stop_time, step = fields["stop_time"], fields["step"]
    return {
        "references": parse_signals(data, "references", references, stop_time, step, problems),
        "disturbance": parse_signals(data, "disturbance", disturbed, stop_time, step, problems),
    }


def scenario_title(
    template: str, variables: Mapping[str, Variable], values: Mapping[str, float]
) -> str:
    """The title with its ``{name}`` fields (names of ``variables``) filled with the run's
    values: ``values`` (the parameter file's under ``[start]``) over the table's start values."""
    title_fields(template, list(variables))
    defaults = {n: float(v.start) for n, v in variables.items()}
    return format_title(template, {**defaults, **values})


def parse_signals(
    data: Mapping[str, Any],
    key: str,
    names: Sequence[str],
    stop_time: float,
    step: float,
    problems: list[str],
) -> dict[str, Any]:
    """The signals of the section ``key`` (``references``, ``disturbance``), one for each of
    ``names`` it sets; a jump between communication points is a problem."""
    from twip_fmu.simulate.signals import parse_signal

    table = data[key]
    check_keys(table, names, f"[{key}]")
    parsed: dict[str, Any] = {}
    for sig_name, spec in table.items():
        where = f"[{key}] {sig_name}"
        signal = parse_signal(spec, where, stop_time)
        for t in signal.events():
            # The master samples signals at the communication points only.
            if abs(round(t / step) * step - t) > TIME_TOL * max(1.0, abs(t)):
                problems.append(
                    f"{where}: the jump at t = {t} is not a communication "
                    f"point (a multiple of step = {step})"
                )
        parsed[sig_name] = signal
    return parsed


def parse_panels(
    specs: Sequence[Mapping[str, Any]],
    plottable: Collection[str],
    columns: Sequence[str],
    unit: Callable[[str], str],
    panel: Callable[[tuple[str, ...], str], _Panel],
) -> tuple[_Panel, ...]:
    """The ``[[plot]]`` panels, made by ``panel(variables, title)``: each names a non-empty list
    of ``plottable`` columns (``columns`` in the message) of one ``unit``; raises
    ``ValueError`` naming the panel."""
    panels = []
    for i, spec in enumerate(specs, start=1):
        variables = spec.get("variables")
        if (
            not isinstance(variables, list)
            or not variables
            or any(v not in plottable for v in variables)
        ):
            raise ValueError(f"[[plot]] {i}: variables must be a list of {', '.join(columns)}")
        if len({unit(v) for v in variables}) > 1:
            raise ValueError(f"[[plot]] {i}: one panel, one unit; {variables} differ")
        panels.append(panel(tuple(variables), str(spec["title"])))
    return tuple(panels)


def note_of(data: Mapping[str, Any]) -> str | None:
    """The ``note``, its white space folded (a TOML multi-line string reads as one paragraph)."""
    note = data.get("note")
    return " ".join(note.split()) if note else None

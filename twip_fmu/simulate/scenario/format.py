"""The scenario file format (documented in :mod:`twip_fmu.simulate.scenario`): the
:class:`Scenario`, its figure panels and :func:`load_scenario`, which checks a file before
anything runs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twip_fmu.io.files import (
    ScenarioError,
    check_keys,
    check_name,
    finite_number,
    format_title,
    names_of,
    relative_file,
    title_fields,
)
from twip_fmu.io.schema import SCENARIO_KEYS, Key, Schema, load
from twip_fmu.io.ssv import read_parameter_file
from twip_fmu.model.variables import INPUT_NAMES, OUTPUT_NAMES
from twip_fmu.paper.claims import REPORTED
from twip_fmu.paper.hypotheses import COMPARE_MODELS, Hypothesis, parse_hypothesis
from twip_fmu.simulate.scenario.plants import (
    _UNITS,
    MODELS,
    MOTOR,
    SCENARIO_DIR,
    SHIPPED,
    SHIPPED_MOTOR,
    TORQUE,
    Model,
)
from twip_fmu.simulate.signals import Constant, InputSignal, parse_signal, parse_table
from twip_fmu.simulate.timegrid import grid_steps

#: The reference check's tolerance of a motor scenario that states none (``reference_tolerance``).
DEFAULT_REFERENCE_TOLERANCE = 1e-6


# ---------------------------------------------------------------------------------------------
# The scenario


@dataclass(frozen=True)
class Panel:
    """A panel of the figure: ``variables`` on the left y axis, ``right`` (of another unit) on
    a second one, against ``x``: ``"time"`` or a variable (a phase plot, ``x`` against ``phi``)."""

    variables: tuple[str, ...]
    title: str = ""
    x: str = "time"
    right: tuple[str, ...] = ()

    @property
    def unit(self) -> str | None:
        return _UNITS[self.variables[0]].unit

    @property
    def right_unit(self) -> str | None:
        return _UNITS[self.right[0]].unit if self.right else None

    @property
    def names(self) -> tuple[str, ...]:
        """Every variable the panel reads: both y axes and a variable x axis."""
        return (*self.variables, *self.right, *(() if self.x == "time" else (self.x,)))


@dataclass(frozen=True)
class ScenarioBase:
    """The fields every scenario starts with, of this format and of the closed loops'
    (``closed_loop.common.LoopScenario``): each format's class adds its own after them."""

    name: str
    title: str
    stop_time: float
    step: float
    start: Mapping[str, float] = field(default_factory=dict)
    parameter_file: Path | None = None
    #: The values read from ``parameter_file`` (table units).
    parameters: Mapping[str, float] = field(default_factory=dict)

    def plant_starts(self) -> dict[str, float]:
        """The plant's start values: the parameter file's, under ``[start]``."""
        return {**self.parameters, **self.start}


@dataclass(frozen=True)
class Scenario(ScenarioBase):
    inputs: Mapping[str, InputSignal] = field(default_factory=dict)
    outputs: tuple[str, ...] = OUTPUT_NAMES
    plots: tuple[Panel, ...] = (Panel(("phi",)), Panel(("x",)))
    peaks: tuple[str, ...] = ()
    final: tuple[str, ...] = ()
    paper: tuple[str, ...] = ()
    compare: tuple[str, ...] = ()
    hypotheses: tuple[Hypothesis, ...] = ()
    note: str | None = None
    source: Path | None = None
    #: The title as written, with its ``{name}`` fields (``title`` has the file's own values).
    title_template: str | None = None
    #: What ``ssv.read_parameter_file`` warned about ``parameter_file``.
    parameter_warnings: tuple[str, ...] = ()
    #: The FMU it runs on (the file's ``plant``): a key of ``MODELS``.
    plant: str = "torque"
    #: The reference check's bound on ``max |FMU - reference| / max(1, max |reference|)`` per
    #: state; ``None``: no check (a torque scenario that states none).
    reference_tolerance: float | None = None

    @property
    def kind(self) -> Model:
        return MODELS[self.plant]

    def signal(self, name: str) -> InputSignal:
        return self.inputs.get(name, Constant(0.0))

    def recorded(self) -> tuple[str, ...]:
        """The FMU outputs to record: the declared ones and every one the plots and summary use,
        in table order."""
        wanted = {*self.outputs, *self.peaks, *self.final, "fallen", "x", "phi"}
        wanted.update(v for panel in self.plots for v in panel.names)
        if self.reference_tolerance is not None:
            wanted.update(self.kind.state_names)
        return tuple(n for n in self.kind.output_names if n in wanted)


def panels_key(*keys: Key) -> Key:
    """The key ``plot``: the figure's panels, an array of tables of ``keys``; the closed-loop
    formats' too (``closed_loop.common``), whose panels have no ``x`` or ``right``."""
    return Key("plot", "tables", "one panel each", default=[], keys=Schema(keys))


#: The scenario file's keys (the semantic checks, against the plant's variables, are
#: :func:`_parse`'s).
SCHEMA = Schema(
    (
        *SCENARIO_KEYS,
        Key(
            "plant",
            "string",
            'the FMU it runs on: "torque" (TWIP.fmu) or "motor"',
            default="torque",
        ),
        Key(
            "reference_tolerance",
            "number",
            "the largest difference from the reference, relative to max(1, |state|), e.g. 1e-6",
            above=0.0,
        ),
        Key("outputs", "any", "the outputs to record; default: every output of the FMU"),
        Key("paper", "any", "the paper's results to compare with (torque plant)"),
        Key("compare", "any", "models integrated on the same test and overlaid (torque plant)"),
        Key("inputs", "table", "input signals, or rows: table = [[time, ...], ...]", default={}),
        panels_key(
            Key("variables", "any", "the left y axis: variables of one unit"),
            Key("title", "string", "the panel's title", default=""),
            Key("x", "string", 'the x axis: "time" or a variable', default="time"),
            Key("right", "any", "a second y axis: variables of one other unit", default=[]),
        ),
        Key(
            "summary",
            "table",
            "what the summary prints",
            default={},
            keys=Schema(
                (
                    Key("peaks", "any", "largest |value| and when", default=[]),
                    Key("final", "any", "value at the stop time", default=[]),
                )
            ),
        ),
        Key("hypothesis", "tables", "changed Kane models, integrated alike (torque plant)"),
    )
)
#: The values a title's ``{name}`` fields may show: parameters and states (not the inputs).
TITLE_FIELDS = TORQUE.title_fields


def scenario_files(folder: Path = SCENARIO_DIR) -> list[Path]:
    """The ``*.toml`` files of ``folder``: those named in ``SHIPPED`` (or ``SHIPPED_MOTOR``) in
    that order, then the rest alphabetically."""
    rank = {name: i for i, name in enumerate((*SHIPPED, *SHIPPED_MOTOR))}
    return sorted(folder.glob("*.toml"), key=lambda f: (rank.get(f.stem, len(rank)), f.name))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` (or ``ssv.SsvError`` for
    its parameter file) naming every problem, before anything runs."""
    return load(path, SCHEMA, _parse, ScenarioError)


def _parse(data: dict[str, Any], path: Path, problems: list[str]) -> Scenario:
    """The scenario of ``data``, the values :data:`SCHEMA` checked."""
    name = check_name(data.get("name", path.stem))
    model = data["plant"]
    if model not in MODELS:
        raise ValueError(
            f"plant = {model!r}: not an FMU the runner knows; valid: "
            + ", ".join(f'"{m}"' for m in MODELS)
            + ' ("torque", the default: the torque-input plant TWIP.fmu; "motor": TWIP_motor.fmu)'
        )
    kind = MODELS[model]
    stop_time, step = data["stop_time"], data["step"]
    grid_steps(stop_time, step)

    start = data["start"]
    starts: dict[str, float] = {}
    input_words = "torques" if kind is TORQUE else f"the inputs {', '.join(kind.input_names)}"
    for key, value in start.items():
        variable = kind.settable.get(key)
        if variable is None or variable.causality == "input":
            problems.append(
                f"[start]: {key!r} takes no start value here ({input_words} go in [inputs]); valid "
                f"for the {model} FMU: "
                f"{', '.join(kind.title_fields)}"
            )
            continue
        number = finite_number(value, f"[start] {key}")
        if (why := variable.check(number)) is not None:
            problems.append(f"[start]: {why}")
        starts[key] = number

    parameter_file: Path | None = None
    parameters: dict[str, float] = {}
    warnings: tuple[str, ...] = ()
    if "parameters" in data:
        parameter_file = relative_file(path, data["parameters"], "parameters", "a .ssv file")
        # SsvError propagates: the file's own report.
        read = read_parameter_file(parameter_file, kind.variables)
        parameters, warnings = dict(read.values), read.warnings

    inputs = _parse_inputs(data["inputs"], stop_time, kind.input_names)
    outputs = names_of(data.get("outputs", list(kind.output_names)), "outputs", kind.output_names)
    plottable = kind.plottable
    plots = tuple(_parse_panel(p, i, plottable) for i, p in enumerate(data["plot"], start=1))
    summary = data["summary"]
    peaks = names_of(summary["peaks"], "[summary] peaks", plottable)
    final = names_of(summary["final"], "[summary] final", plottable)

    # Whether a run is the paper's test is decided when it runs (its values may come from the
    # FMU or --params): here only the names are checked.
    if kind is MOTOR and (asked := [k for k in ("paper", "compare", "hypothesis") if k in data]):
        raise ValueError(
            f"{', '.join(asked)}: the paper's results, the compared models and the hypotheses are "
            'of the torque plant; a motor scenario (plant = "motor") cannot ask for them: remove '
            f'{"them" if len(asked) > 1 else "it"}, or drop plant = "motor" to run the torque '
            "plant"
        )
    reference_tolerance: float | None = data.get(
        "reference_tolerance", DEFAULT_REFERENCE_TOLERANCE if kind is MOTOR else None
    )
    paper_models = names_of(data.get("paper", []), "paper", sorted({r.model for r in REPORTED}))
    compare = names_of(data.get("compare", []), "compare", COMPARE_MODELS)
    hypotheses = tuple(
        parse_hypothesis(h, i) for i, h in enumerate(data.get("hypothesis", []), start=1)
    )
    note = data.get("note")
    title_fields(data["title"], kind.title_fields)
    own = {**{n: float(kind.by_name[n].start) for n in kind.title_fields}, **parameters, **starts}
    return Scenario(
        name=name,
        title=format_title(data["title"], own),
        title_template=data["title"],
        parameter_warnings=warnings,
        stop_time=stop_time,
        step=step,
        start=starts,
        parameter_file=parameter_file,
        parameters=parameters,
        inputs=inputs,
        outputs=outputs,
        plots=plots or Scenario.plots,
        peaks=peaks,
        final=final,
        paper=paper_models,
        compare=compare,
        hypotheses=hypotheses,
        note=note.strip() if note else None,
        source=path,
        plant=model,
        reference_tolerance=reference_tolerance,
    )


def _parse_inputs(
    table: object, stop_time: float, names: Sequence[str] = INPUT_NAMES
) -> dict[str, InputSignal]:
    if not isinstance(table, dict):
        raise ValueError("[inputs] must be a table")
    check_keys(table, (*names, "table"), "[inputs]")
    if "table" in table:
        if set(table) != {"table"}:
            raise ValueError("[inputs]: give either a table of rows or per-input signals, not both")
        return parse_table(table["table"], names)
    return {name: parse_signal(spec, f"[inputs] {name}", stop_time) for name, spec in table.items()}


def _parse_panel(
    spec: object, index: int, plottable: Sequence[str] = (*INPUT_NAMES, *OUTPUT_NAMES)
) -> Panel:
    """The panel of ``spec``, a ``[[plot]]`` table :data:`SCHEMA` checked."""
    where = f"[[plot]] {index}"
    if not isinstance(spec, dict):
        raise ValueError(f"{where} must be a table")
    variables = names_of(spec.get("variables"), f"{where} variables", plottable)
    if not variables:
        raise ValueError(f"{where}: no variables")
    right = names_of(spec["right"], f"{where} right", plottable)
    for side, names in (("variables", variables), ("right", right)):
        if not names:
            continue
        unit = _unit_name(names[0])
        odd = [f"{v} [{_unit_name(v)}]" for v in names if _unit_name(v) != unit]
        if odd:
            other = (
                "" if side == "right" else "; a second unit goes on the right axis: right = [...]"
            )
            raise ValueError(
                f"{where} {side}: one panel, one unit on each axis; {names[0]} is in [{unit}] but "
                f"{', '.join(odd)}{other}"
            )
    both = sorted(set(variables) & set(right))
    if both:
        raise ValueError(f"{where}: {', '.join(both)} on both axes; name each once")
    x = spec["x"]
    if x != "time" and x not in plottable:
        raise ValueError(
            f'{where} x = {x!r}: not a variable; valid: "time" or one of {", ".join(plottable)}'
        )
    return Panel(variables, spec["title"], x, right)


def _unit_name(name: str) -> str:
    return _UNITS[name].unit or "1"

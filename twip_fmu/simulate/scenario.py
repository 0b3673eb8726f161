"""Declarative scenarios and the one runner that executes them against the FMU with fmpy.

A scenario is a small TOML file (see ``scenarios/*.toml``)::

    name = "positive_tilt"              # output files <out>/<name>.csv and <out>/<name>.png
    title = "Tilt test: phi0 = +1e-4 rad, zero torque"
    stop_time = 2.5                     # [s], an integer multiple of step
    step = 0.001                        # [s], the communication step
    parameters = "params/table1.ssv"    # optional SSP parameter set, relative to this file
    outputs = ["x", "phi", "fallen"]    # optional; default: every output of the FMU
    paper = ["Kane"]                    # optional: mark paper.REPORTED for this initial tilt
    compare = ["lagrange"]              # optional: models integrated on the same test and
                                        # overlaid: lagrange, paper_printed, paper_autonomous
    note = "..."                        # optional text printed under the summary

    [start]                             # start values (states, parameters), table units
    phi = 1e-4

    [inputs]                            # optional; a missing input is 0 N.m
    tau_L = 0.5                         # a constant, or a shape:
    tau_R = { shape = "pulse", start = 0.1, duration = 0.5, amplitude = 0.5 }
    # or, instead of per-input entries, rows (time, tau_L, tau_R), each held until the next:
    # table = [[0.0, 0.5, 0.5], [0.2, 0.0, 0.0]]

    [[plot]]                            # one panel each, variables of one unit
    title = "Tilt"
    variables = ["phi"]

    [summary]
    peaks = ["x_dot"]                   # largest |value| and when
    final = ["x"]                       # value at the stop time

    [[hypothesis]]                      # optional: a changed Kane model, integrated alike
    label = "x equation without its coupling term"
    # set the coefficient of a term of Kane's (28), (29) or (30) (twip_fmu.symbolic.derivation.kane());
    # a product of x_ddot, psi_ddot, phi_ddot, the speeds and torques, or "1" for the rest
    change = [{ equation = 28, term = "phi_ddot", coefficient = "0" }]
    params = { m_W = 16.2 }             # and/or changed parameters
    distance = "encoder"                # "x" (default) or "encoder": R (theta - phi)

A file is UTF-8 TOML of at most ``MAX_FILE_BYTES``; ``name`` (default: the file's stem) is a
plain file-name word (letters, digits, ``_ . -``, not starting with a dot). The output folder is
checked before the run, and the CSV and PNG are written under temporary names and renamed when
both are complete; a run the FMU cannot compute raises :class:`ScenarioRunError` naming the
scenario's most extreme values, and writes nothing.

Each hypothesis is integrated until it falls (at most ``HYPOTHESIS_HORIZON``) and its fall time
and distance are checked against every result of ``paper`` to the digits the paper gives.

Signal shapes (times in s, values in N.m; every shape takes ``offset``, default 0):
``step`` (``start``, ``height``), ``pulse`` (``start``, ``duration``, ``amplitude``), ``ramp``
(``start``, ``duration``, ``height``: linear from ``offset`` to ``offset + height``, then held),
``sine`` (``amplitude``, ``frequency`` [Hz], ``phase`` [rad], ``start``; ``offset`` before).

Input contract. The FMU holds its inputs over each communication step (zero-order hold). The
runner steps on the grid ``k * step`` plus every discontinuity of a signal (a step, a pulse edge,
a table row; one within 1e-9 relative of a grid point is moved onto it), and gives fmpy a table
whose value at each communication point is the signal's value there (right-continuous), with a
repeated time at each discontinuity so fmpy applies the value after it. A smooth shape (ramp,
sine) is therefore sampled at the communication points and held. The ``tau_L``, ``tau_R``
columns of the CSV are these applied values: held from that row's time until the next row.

Precedence of start values: the FMU's own start values, then the scenario's parameter file, then
its ``[start]``, then the ``params`` given to :func:`run_scenario` (the command line's
``--params``). The reference model, the compared models and the hypotheses use the same values.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import tempfile
import textwrap
import tomllib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from decimal import Decimal
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twip_fmu.io.ssv import SETTABLE, SsvError, read_ssv
from twip_fmu.model.physics import STATE_NAMES, Coefficients, Parameters, accelerations
from twip_fmu.model.variables import BY_NAME, INPUTS, OUTPUTS, PARAMETERS
from twip_fmu.paper.claims import REPORTED, ReportedResult
from twip_fmu.simulate.reference import (
    Accelerations,
    Reference,
    initial_state,
    integrate,
    physics_accelerations,
    simulate_reference,
)
from twip_fmu.simulate.timegrid import TIME_TOL, grid_steps

#: The shipped scenarios (a source checkout's ``scenarios/``), the paper's tests first.
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
SHIPPED = ("positive_tilt", "negative_tilt", "drive_forward", "turn_on_spot", "kane_vs_lagrange")
DEFAULT_FMU = Path("dist") / "TWIP.fmu"
DEFAULT_OUT = Path("out")

#: Relative closeness under which two times are the same instant; fmpy's ``isclose`` uses it.
_INPUT_NAMES = tuple(v.name for v in INPUTS)
_OUTPUT_NAMES = tuple(v.name for v in OUTPUTS)
FALL_LOG = re.compile(r"reached the ground at t = ([-+0-9.eE]+) s")
#: How long a hypothesis is integrated (inputs held at their last value after the stop time):
#: a changed model may fall later than the scenario runs, and its fall time is the point.
HYPOTHESIS_HORIZON = 60.0


class ScenarioError(ValueError):
    """A scenario file (or a value given to the runner) is invalid; nothing has run."""


class OutputError(ScenarioError):
    """An output folder or file cannot be written; checked before anything runs."""


class ScenarioRunError(RuntimeError):
    """The FMU could not compute a run (it reported an error or refused a call); the message
    has what it logged and names the scenario's values that are the likely cause. Nothing is
    written then."""


# ---------------------------------------------------------------------------------------------
# Files: reading scenario files, checking and writing outputs (shared with twip_fmu.cosim)

#: The largest scenario file read [bytes]. The shipped ones are about 2 KB; a cap keeps a
#: mistaken or hostile file (a huge table, a comment of 100 MB) from exhausting memory.
MAX_FILE_BYTES = 1_000_000
#: Longest ``name``: the output files ``<name>.csv`` and ``<name>.png`` must stay within the
#: 255 bytes most file systems allow, with room for the temporary names used while writing.
MAX_NAME_LENGTH = 100
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


def read_toml(path: Path, error: type[ValueError], what: str = "scenario") -> dict[str, Any]:
    """The TOML file ``path`` as a dict; ``error`` (naming the file and the reason) if it is too
    large, not UTF-8, not TOML or nested too deeply. ``OSError`` if it cannot be read."""
    with path.open("rb") as file:
        data = file.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise error(f"{path}: larger than {MAX_FILE_BYTES:,} bytes, the limit for a {what} file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}); a "
                    f"{what} file must be UTF-8 TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively.
        raise error(f"{path}: arrays or tables nested too deeply to parse; a {what} needs at "
                    "most a few levels") from None


def check_name(name: object) -> str:
    """``name`` if it is a plain file-name word (letters, digits, ``_ . -``, not starting with a
    dot, at most ``MAX_NAME_LENGTH`` characters); else a ValueError saying so."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or len(name) > MAX_NAME_LENGTH:
        raise ValueError(
            f"name {name!r} must be a plain file-name word: letters, digits, _ . - , not "
            f"starting with a dot, at most {MAX_NAME_LENGTH} characters (it names the output "
            "files <name>.csv and <name>.png)"
        )
    return name


def check_outputs(out_dir: Path | str, names: Iterable[str]) -> None:
    """Refuse, with an :class:`OutputError`, an output folder in which ``<name>.csv`` and
    ``<name>.png`` could not be written: checked before a run, so that no work is lost.

    The folder need not exist (it is created when the results are written), but its nearest
    existing ancestor must be a folder in which one can be created; a probe folder is created
    and removed there, since permission bits do not tell (root, read-only mounts, ``/proc``).
    """
    out = Path(out_dir)
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing.exists() and not existing.is_dir():
        raise OutputError(f"output folder {out}: {existing} is a file, not a folder; give "
                          "--out a folder (existing or to be created)")
    try:
        probe = tempfile.mkdtemp(prefix=".twip_probe_", dir=existing)
        os.rmdir(probe)
    except OSError as exc:
        raise OutputError(f"output folder {out}: cannot write in {existing} ({exc.strerror}); "
                          "give --out a folder you can write to") from None
    for name in names:
        for target in (out / f"{name}.csv", out / f"{name}.png"):
            if target.is_dir():
                raise OutputError(f"output file {target} is a folder; remove it or choose "
                                  "another --out")


@contextlib.contextmanager
def atomic_outputs(*targets: Path) -> Iterator[tuple[Path, ...]]:
    """Temporary paths beside ``targets`` (hidden, same folder) to write to; on success every one
    replaces its target, on any exception (Ctrl-C included) every one is removed: a reader never
    sees a half-written file, and a failed run leaves none behind."""
    temporaries: list[Path] = []
    try:
        for target in targets:
            target.parent.mkdir(parents=True, exist_ok=True)
            handle, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part",
                                            dir=target.parent)
            os.close(handle)
            temporaries.append(Path(name))
        yield tuple(temporaries)
        for temporary, target in zip(temporaries, targets, strict=True):
            temporary.replace(target)
    finally:
        for temporary in temporaries:
            temporary.unlink(missing_ok=True)


def extreme_values(values: Mapping[str, float], limit: int = 3) -> list[str]:
    """``name = value`` for the values of ``values`` largest against their variable's scale (its
    table start value, or 1 if that is 0): the likely cause when the FMU cannot compute a run."""
    def ratio(item: tuple[str, float]) -> float:
        variable = BY_NAME.get(item[0].rpartition(" ")[2])
        scale = abs(float(variable.start)) if variable is not None and variable.start else 1.0
        return abs(item[1]) / scale

    ranked = sorted(values.items(), key=ratio, reverse=True)
    return [f"{name} = {value!r}" for name, value in ranked[:limit] if ratio((name, value)) > 0]


# ---------------------------------------------------------------------------------------------
# Signals


def _reached(t: float, t0: float) -> bool:
    """``t >= t0`` up to the time tolerance: an edge on a grid point belongs to that point."""
    return t >= t0 - TIME_TOL * max(1.0, abs(t0))


@dataclass(frozen=True)
class Constant:
    value: float

    def value_at(self, t: float) -> float:
        return self.value

    def events(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class Step:
    start: float
    height: float
    offset: float = 0.0

    def value_at(self, t: float) -> float:
        return self.offset + (self.height if _reached(t, self.start) else 0.0)

    def events(self) -> tuple[float, ...]:
        return (self.start,)


@dataclass(frozen=True)
class Pulse:
    start: float
    duration: float
    amplitude: float
    offset: float = 0.0

    def value_at(self, t: float) -> float:
        on = _reached(t, self.start) and not _reached(t, self.start + self.duration)
        return self.offset + (self.amplitude if on else 0.0)

    def events(self) -> tuple[float, ...]:
        return (self.start, self.start + self.duration)


@dataclass(frozen=True)
class Ramp:
    start: float
    duration: float
    height: float
    offset: float = 0.0

    def value_at(self, t: float) -> float:
        fraction = min(max((t - self.start) / self.duration, 0.0), 1.0)
        return self.offset + self.height * fraction

    def events(self) -> tuple[float, ...]:
        return ()  # continuous: sampled at the communication points


@dataclass(frozen=True)
class Sine:
    amplitude: float
    frequency: float
    phase: float = 0.0
    offset: float = 0.0
    start: float = 0.0

    def value_at(self, t: float) -> float:
        if not _reached(t, self.start):
            return self.offset
        return self.offset + self.amplitude * math.sin(
            2.0 * math.pi * self.frequency * (t - self.start) + self.phase
        )

    def events(self) -> tuple[float, ...]:
        # Switching on with a phase jumps from the offset to amplitude * sin(phase).
        return (self.start,) if math.sin(self.phase) != 0.0 else ()


@dataclass(frozen=True)
class Held:
    """One column of an input table: ``values[i]`` from ``times[i]`` until ``times[i + 1]``."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def value_at(self, t: float) -> float:
        current = self.values[0]
        for time, value in zip(self.times, self.values):
            if not _reached(t, time):
                break
            current = value
        return current

    def events(self) -> tuple[float, ...]:
        return self.times[1:]


#: An input signal: ``value_at(t)`` (right-continuous) and ``events()``, the times it jumps.
InputSignal = Constant | Step | Pulse | Ramp | Sine | Held
SHAPES: dict[str, type[Step | Pulse | Ramp | Sine]] = {
    "step": Step,
    "pulse": Pulse,
    "ramp": Ramp,
    "sine": Sine,
}


# ---------------------------------------------------------------------------------------------
# The scenario


@dataclass(frozen=True)
class Panel:
    variables: tuple[str, ...]
    title: str = ""

    @property
    def unit(self) -> str | None:
        return BY_NAME[self.variables[0]].unit


@dataclass(frozen=True)
class TermChange:
    """Replace the coefficient of ``term`` in Kane's equation (28), (29) or (30)."""

    equation: int
    term: str
    coefficient: str


@dataclass(frozen=True)
class Hypothesis:
    """A changed Kane model: what one error in a derivation or in Table 1 would predict."""

    label: str
    changes: tuple[TermChange, ...] = ()
    params: Mapping[str, float] = field(default_factory=dict)
    distance: Literal["x", "encoder"] = "x"


@dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    stop_time: float
    step: float
    start: Mapping[str, float] = field(default_factory=dict)
    parameter_file: Path | None = None
    #: The values read from ``parameter_file`` (table units).
    parameters: Mapping[str, float] = field(default_factory=dict)
    inputs: Mapping[str, InputSignal] = field(default_factory=dict)
    outputs: tuple[str, ...] = _OUTPUT_NAMES
    plots: tuple[Panel, ...] = (Panel(("phi",)), Panel(("x",)))
    peaks: tuple[str, ...] = ()
    final: tuple[str, ...] = ()
    paper: tuple[str, ...] = ()
    compare: tuple[str, ...] = ()
    hypotheses: tuple[Hypothesis, ...] = ()
    note: str | None = None
    source: Path | None = None

    def signal(self, name: str) -> InputSignal:
        return self.inputs.get(name, Constant(0.0))

    def recorded(self) -> tuple[str, ...]:
        """The FMU outputs to record: the declared ones and every one the plots and summary use,
        in table order."""
        wanted = {*self.outputs, *self.peaks, *self.final, "fallen", "x", "phi"}
        wanted.update(v for panel in self.plots for v in panel.variables)
        return tuple(n for n in _OUTPUT_NAMES if n in wanted)


_TOP_KEYS = {
    "name", "title", "stop_time", "step", "parameters", "outputs", "paper", "compare", "note",
    "start", "inputs", "plot", "summary", "hypothesis",
}


def scenario_files(folder: Path = SCENARIO_DIR) -> list[Path]:
    """The ``*.toml`` files of ``folder``: those named in ``SHIPPED`` in that order, then the
    rest alphabetically."""
    rank = {name: i for i, name in enumerate(SHIPPED)}
    return sorted(folder.glob("*.toml"), key=lambda f: (rank.get(f.stem, len(rank)), f.name))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` (or ``ssv.SsvError`` for
    its parameter file) naming every problem, before anything runs."""
    path = Path(path)
    data = read_toml(path, ScenarioError)
    problems: list[str] = []
    try:
        scenario = _parse(data, path, problems)
    except SsvError:
        raise  # the parameter file's own report
    except (TypeError, ValueError) as error:
        problems.append(str(error))
        scenario = None
    if problems or scenario is None:
        raise ScenarioError(problem_report(path, "invalid scenario", problems))
    return scenario


def problem_report(path: Path, what: str, problems: Sequence[str]) -> str:
    """``path: what: problem`` on one line for one problem, else a list of them."""
    if len(problems) == 1:
        return f"{path}: {what}: {problems[0]}"
    lines = "\n".join(f"  - {p}" for p in problems)
    return f"{path}: {what}:\n{lines}"


def finite_number(value: object, where: str) -> float:
    """``value`` as a float if it is a finite number (not a bool); else a ValueError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where} must be a number, not {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where} = {value!r} is not finite")
    return float(value)


def table_of(data: Mapping[str, Any], key: str) -> dict[str, Any]:
    """``data[key]`` if it is a table (default: empty); else a ValueError naming ``[key]``."""
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"[{key}] must be a table of key = value, not {type(value).__name__}")
    return value


def list_of(data: Mapping[str, Any], key: str) -> list[Any]:
    """``data[key]`` if it is an array (``[[key]]`` tables; default: empty); else a ValueError."""
    value = data.get(key, [])
    if not isinstance(value, list):
        raise ValueError(f"{key} must be an array of tables ([[{key}]] sections), not "
                         f"{type(value).__name__}")
    return value


def _names(value: object, where: str, valid: Iterable[str]) -> tuple[str, ...]:
    valid = tuple(valid)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{where} must be a list of variable names")
    unknown = [v for v in value if v not in valid]
    if unknown:
        raise ValueError(f"{where}: unknown {unknown}; valid: {', '.join(valid)}")
    return tuple(value)


def check_keys(table: Mapping[str, object], valid: Iterable[str], where: str) -> None:
    """Refuse keys of ``table`` outside ``valid``, naming them and the valid ones (the scenario,
    closed-loop scenario and sweep files share this)."""
    unknown = sorted(set(table) - set(valid))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; valid: {', '.join(sorted(valid))}")


def _parse(data: dict[str, Any], path: Path, problems: list[str]) -> Scenario:
    check_keys(data, _TOP_KEYS, "scenario")
    for key in ("title", "stop_time", "step"):
        if key not in data:
            raise ValueError(f"missing required key {key!r}")
    name = check_name(data.get("name", path.stem))
    stop_time = finite_number(data["stop_time"], "stop_time")
    step = finite_number(data["step"], "step")
    grid_steps(stop_time, step)

    start = data.get("start", {})
    if not isinstance(start, dict):
        raise ValueError("[start] must be a table of variable = value")
    starts: dict[str, float] = {}
    for key, value in start.items():
        variable = SETTABLE.get(key)
        if variable is None or variable.causality == "input":
            problems.append(
                f"[start]: {key!r} takes no start value here (torques go in [inputs]); valid: "
                f"{', '.join(n for n, v in SETTABLE.items() if v.causality != 'input')}"
            )
            continue
        number = finite_number(value, f"[start] {key}")
        if (why := variable.check(number)) is not None:
            problems.append(f"[start]: {why}")
        starts[key] = number

    parameter_file: Path | None = None
    parameters: dict[str, float] = {}
    if "parameters" in data:
        if not isinstance(data["parameters"], str):
            raise ValueError("parameters must be the path of a .ssv file")
        parameter_file = (path.parent / data["parameters"]).resolve()
        parameters = read_ssv(parameter_file)  # SsvError propagates: the file's own message

    inputs = _parse_inputs(data.get("inputs", {}), stop_time)
    outputs = _names(data.get("outputs", list(_OUTPUT_NAMES)), "outputs", _OUTPUT_NAMES)
    plots = tuple(_parse_panel(p, i) for i, p in enumerate(list_of(data, "plot"), start=1))
    summary = table_of(data, "summary")
    check_keys(summary, ("peaks", "final"), "[summary]")
    plottable = (*_INPUT_NAMES, *_OUTPUT_NAMES)
    peaks = _names(summary.get("peaks", []), "[summary] peaks", plottable)
    final = _names(summary.get("final", []), "[summary] final", plottable)

    paper_models = _names(data.get("paper", []), "paper", sorted({r.model for r in REPORTED}))
    tilt = starts.get("phi", parameters.get("phi"))
    for model in paper_models:
        if _reported(model, tilt) is None:
            problems.append(
                f"paper: the paper reports no {model} result for an initial tilt of {tilt!r}; "
                f"it reports {[(r.model, r.initial_tilt) for r in REPORTED]}"
            )
    compare = _names(data.get("compare", []), "compare", COMPARE_MODELS)
    hypotheses = tuple(
        _parse_hypothesis(h, i) for i, h in enumerate(list_of(data, "hypothesis"), start=1)
    )
    note = data.get("note")
    if note is not None and not isinstance(note, str):
        raise ValueError("note must be a string")
    if not isinstance(data["title"], str):
        raise ValueError("title must be a string")
    return Scenario(
        name=name,
        title=data["title"],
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
    )


def _parse_inputs(table: object, stop_time: float) -> dict[str, InputSignal]:
    if not isinstance(table, dict):
        raise ValueError("[inputs] must be a table")
    check_keys(table, (*_INPUT_NAMES, "table"), "[inputs]")
    if "table" in table:
        if set(table) != {"table"}:
            raise ValueError("[inputs]: give either a table of rows or per-input signals, not both")
        return _parse_table(table["table"])
    return {name: parse_signal(spec, f"[inputs] {name}", stop_time)
            for name, spec in table.items()}


def parse_signal(spec: object, where: str, stop_time: float) -> InputSignal:
    """A signal from its file form: a number (a constant) or ``{ shape = ..., ... }`` with the
    fields of one of ``SHAPES``; ``where`` names it in errors."""
    if not isinstance(spec, dict):
        return Constant(finite_number(spec, where))
    shape = spec.get("shape")
    if shape not in SHAPES:
        raise ValueError(f"{where}: shape {shape!r} is not one of {', '.join(SHAPES)}")
    cls = SHAPES[shape]
    parameters = {f.name: f for f in fields(cls)}
    check_keys(spec, ("shape", *parameters), f"{where} ({shape})")
    missing = [n for n, f in parameters.items() if f.default is MISSING and n not in spec]
    if missing:
        raise ValueError(f"{where} ({shape}): missing {', '.join(missing)}")
    values = {k: finite_number(v, f"{where} {k}") for k, v in spec.items() if k != "shape"}
    if values.get("duration", 1.0) <= 0 or values.get("frequency", 1.0) <= 0:
        raise ValueError(f"{where}: duration and frequency must be > 0")
    if not 0.0 <= values.get("start", 0.0) <= stop_time:
        raise ValueError(f"{where}: start must lie in [0, stop_time]")
    return cls(**values)


def _parse_table(rows: object) -> dict[str, InputSignal]:
    where = "[inputs] table"
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{where} must be a non-empty list of [time, tau_L, tau_R] rows")
    parsed = []
    for i, row in enumerate(rows, start=1):
        if not isinstance(row, list) or len(row) != 1 + len(_INPUT_NAMES):
            raise ValueError(f"{where} row {i} must be [time, {', '.join(_INPUT_NAMES)}]")
        parsed.append(tuple(finite_number(v, f"{where} row {i}") for v in row))
    times = tuple(r[0] for r in parsed)
    if times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)):
        raise ValueError(f"{where}: times must start at 0 and increase strictly, got {times}")
    return {
        name: Held(times, tuple(r[1 + i] for r in parsed)) for i, name in enumerate(_INPUT_NAMES)
    }


def _parse_panel(spec: object, index: int) -> Panel:
    where = f"[[plot]] {index}"
    if not isinstance(spec, dict):
        raise ValueError(f"{where} must be a table")
    check_keys(spec, ("variables", "title"), where)
    variables = _names(spec.get("variables"), f"{where} variables", (*_INPUT_NAMES, *_OUTPUT_NAMES))
    if not variables:
        raise ValueError(f"{where}: no variables")
    units = {BY_NAME[v].unit for v in variables}
    if len(units) > 1:
        raise ValueError(
            f"{where}: one panel, one unit; {variables} have units {sorted(map(str, units))}"
        )
    title = spec.get("title", "")
    if not isinstance(title, str):
        raise ValueError(f"{where}: title must be a string")
    return Panel(variables, title)


def _parse_hypothesis(spec: object, index: int) -> Hypothesis:
    where = f"[[hypothesis]] {index}"
    if not isinstance(spec, dict) or not isinstance(spec.get("label"), str):
        raise ValueError(f"{where} must be a table with a label")
    check_keys(spec, ("label", "change", "params", "distance"), where)
    changes = []
    for change in spec.get("change", []):
        if not isinstance(change, dict):
            raise ValueError(f"{where}: change must be a list of tables")
        check_keys(change, ("equation", "term", "coefficient"), f"{where} change")
        equation = change.get("equation")
        if equation not in (28, 29, 30):
            raise ValueError(f"{where}: equation must be 28, 29 or 30, not {equation!r}")
        term, coefficient = change.get("term"), change.get("coefficient")
        if not isinstance(term, str) or not isinstance(coefficient, str):
            raise ValueError(f"{where}: term and coefficient must be strings")
        changes.append(TermChange(equation, term, coefficient))
    params = spec.get("params", {})
    if not isinstance(params, dict):
        raise ValueError(f"{where}: params must be a table")
    valid = [v.name for v in PARAMETERS]
    values: dict[str, float] = {}
    for key, value in params.items():
        if key not in valid:
            raise ValueError(f"{where}: {key!r} is not a parameter; valid: {', '.join(valid)}")
        values[key] = finite_number(value, f"{where} params {key}")
        if (why := BY_NAME[key].check(values[key])) is not None:
            raise ValueError(f"{where}: {why}")
    distance = spec.get("distance", "x")
    if distance not in ("x", "encoder"):
        raise ValueError(f"{where}: distance must be 'x' or 'encoder', not {distance!r}")
    return Hypothesis(spec["label"], tuple(changes), values, distance)


def _reported(model: str, tilt: float | None) -> ReportedResult | None:
    if tilt is None:
        return None
    return next(
        (r for r in REPORTED if r.model == model and math.isclose(r.initial_tilt, tilt)), None
    )


# ---------------------------------------------------------------------------------------------
# Inputs as fmpy sees them


@dataclass(frozen=True)
class InputSchedule:
    """The communication points and the input values applied from each of them on."""

    points: np.ndarray
    values: Mapping[str, np.ndarray]
    events: frozenset[float]

    def fmpy_input(self) -> np.ndarray:
        """The structured array for ``simulate_fmu(input=...)``: a time repeated at each
        discontinuity, so that fmpy steps to it and applies the value after it."""
        rows: list[tuple[float, ...]] = []
        for i, t in enumerate(self.points):
            values = tuple(float(self.values[n][i]) for n in _INPUT_NAMES)
            if i > 0 and float(t) in self.events:
                rows.append((float(t), *(float(self.values[n][i - 1]) for n in _INPUT_NAMES)))
            rows.append((float(t), *values))
        dtype = [("time", np.float64)] + [(n, np.float64) for n in _INPUT_NAMES]
        return np.array(rows, dtype=dtype)

    def held(self, t: float) -> tuple[float, float]:
        """The torques the FMU holds at time ``t`` (for the reference models)."""
        i = max(int(np.searchsorted(self.points, t, side="right")) - 1, 0)
        return float(self.values["tau_L"][i]), float(self.values["tau_R"][i])

    def torques(self) -> Callable[[float], tuple[float, float]]:
        """``held`` as a function of time; constant inputs skip the search (a solver's hot path)."""
        if not all(np.all(v == v[0]) for v in self.values.values()):
            return self.held
        constant = self.held(0.0)

        def fixed(_t: float) -> tuple[float, float]:
            return constant

        return fixed


def input_schedule(scenario: Scenario) -> InputSchedule:
    steps = round(scenario.stop_time / scenario.step)
    # The same products fmpy computes (start_time + k * output_interval), bit for bit.
    grid = [k * scenario.step for k in range(steps + 1)]
    stop = grid[-1]
    events: set[float] = set()
    for name in _INPUT_NAMES:
        for t in scenario.signal(name).events():
            k = round(t / scenario.step)
            if abs(k * scenario.step - t) <= TIME_TOL * max(1.0, abs(t)):
                t = k * scenario.step  # onto the grid: no sliver step next to a grid point
            if t > 0.0 and t < stop and not math.isclose(t, stop, rel_tol=TIME_TOL):
                events.add(t)
    points = np.array(sorted(set(grid) | events))
    values = {
        name: np.array([scenario.signal(name).value_at(float(t)) for t in points])
        for name in _INPUT_NAMES
    }
    return InputSchedule(points, values, frozenset(events))


# ---------------------------------------------------------------------------------------------
# Models compared with the FMU, and hypotheses

def _lagrange(p: Parameters) -> Accelerations:
    from twip_fmu.symbolic import derivation

    return lambda psi, phi, u, tau: derivation.lagrange_accelerations(p, psi, phi, u, tau)


def _paper_printed(p: Parameters) -> Accelerations:
    from twip_fmu.paper import claims as paper

    return lambda psi, phi, u, tau: paper.printed_accelerations(p, phi, u, tau)


def _paper_autonomous(p: Parameters) -> Accelerations:
    from twip_fmu.model.physics import TABLE1
    from twip_fmu.paper import claims as paper

    if p != TABLE1:
        raise ScenarioError("paper_autonomous is the paper's (31)-(33), with Table 1's numbers "
                            "printed into it; it cannot take other parameters")

    return lambda psi, phi, u, tau: paper.autonomous_accelerations(phi, u)


#: Models a scenario can ``compare`` with the FMU: label and a factory taking the parameters.
#: ``paper_autonomous`` is the zero-torque model (31)-(33); the runner refuses it torques.
COMPARE_MODELS: dict[str, tuple[str, Callable[[Parameters], Accelerations]]] = {
    "lagrange": ("Lagrange (twip_fmu.symbolic.derivation)", _lagrange),
    "paper_printed": ("paper (28)-(30) as printed", _paper_printed),
    "paper_autonomous": ("paper (31)-(33) as printed", _paper_autonomous),
}

# A coefficient or term is parsed only if it uses these names and arithmetic: sympy's parser
# evaluates Python, so nothing else may reach it.
_EXPRESSION = re.compile(r"[A-Za-z0-9_+\-*/(). ]*")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NUMBER = re.compile(r"(?<![A-Za-z0-9_.])(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _hypothesis_model(h: Hypothesis, p: Parameters) -> Accelerations:
    """Kane's equations (28)-(30) from ``twip_fmu.symbolic.derivation`` with ``h.changes`` applied,
    solved numerically for the accelerations."""
    import sympy as sp

    from twip_fmu.symbolic import derivation as dv

    symbols = {s.name: s for s in (*dv.PARAMETER_SYMBOLS, dv.phi, *dv.SPEEDS,
                                   *dv.ACCELERATIONS, dv.tau_L, dv.tau_R)}
    names: dict[str, Any] = {**symbols, "sin": sp.sin, "cos": sp.cos}
    generators = (*dv.ACCELERATIONS, *dv.SPEEDS, dv.tau_L, dv.tau_R)

    def parse(text: str, what: str) -> sp.Expr:
        unknown = set(_IDENTIFIER.findall(_NUMBER.sub(" ", text))) - set(names)
        if not _EXPRESSION.fullmatch(text) or unknown:
            raise ScenarioError(f"hypothesis {h.label!r}: {what} {text!r} may use only "
                                f"{', '.join(names)}, numbers and + - * / ( )")
        return sp.sympify(text, locals=names)

    equations = list(dv.kane().generalized)
    for change in h.changes:
        r = change.equation - 28
        poly = sp.Poly(sp.expand(equations[r]), *generators)
        term = parse(change.term, "term")
        try:
            monomials = sp.Poly(term, *generators).terms()
        except sp.PolynomialError:
            monomials = []
        if len(monomials) != 1 or monomials[0][1] != 1:
            raise ScenarioError(f"hypothesis {h.label!r}: term {change.term!r} must be a product "
                                f"of {', '.join(map(str, generators))} (or 1)")
        monomial = monomials[0][0]
        if monomial not in poly.monoms():
            present = [sp.sstr(sp.Mul(*(g**k for g, k in zip(generators, m))))
                       for m in poly.monoms()]
            raise ScenarioError(f"hypothesis {h.label!r}: ({change.equation}) has no term "
                                f"{change.term!r}; its terms: {', '.join(present)}")
        old = poly.coeff_monomial(monomial)
        equations[r] = equations[r] + (parse(change.coefficient, "coefficient") - old) * term
    generalized = sp.Matrix(equations)
    mass = -generalized.jacobian(dv.ACCELERATIONS)
    forcing = generalized.xreplace(dict.fromkeys(dv.ACCELERATIONS, 0))
    args = (*dv.PARAMETER_SYMBOLS, dv.phi, *dv.SPEEDS, dv.tau_L, dv.tau_R)
    numeric = sp.lambdify(args, [mass, forcing], modules="numpy", cse=True)
    values = tuple(getattr(p, s.name) for s in dv.PARAMETER_SYMBOLS)

    def acc(psi: float, phi: float, u: tuple[float, float, float],
            tau: tuple[float, float]) -> tuple[float, float, float]:
        m, f = numeric(*values, phi, *u, *tau)
        a = np.linalg.solve(np.asarray(m, dtype=float), np.asarray(f, dtype=float).ravel())
        return float(a[0]), float(a[1]), float(a[2])

    return acc




@dataclass(frozen=True)
class PaperCheck:
    """A fall time and distance against one of the paper's reported results."""

    reported: ReportedResult
    fall_time_agrees: bool
    distance_agrees: bool

    @property
    def reproduces(self) -> bool:
        return self.fall_time_agrees and self.distance_agrees


def _half_unit(reported: float) -> float:
    """Half a unit of the last digit the paper gives ("about 2.1 s" means 2.05 to 2.15)."""
    exponent = Decimal(repr(reported)).as_tuple().exponent
    assert isinstance(exponent, int)
    return 0.5 * 10.0**exponent


def _check_paper(reported: ReportedResult, fall_time: float | None,
                 distance: float | None) -> PaperCheck:
    time_ok = fall_time is not None and (
        abs(fall_time - reported.fall_time) <= _half_unit(reported.fall_time)
    )
    distance_ok = distance is not None and (
        abs(abs(distance) - reported.distance) <= _half_unit(reported.distance)
        and (reported.direction is None or math.copysign(1.0, distance) == reported.direction)
    )
    return PaperCheck(reported, bool(time_ok), bool(distance_ok))


@dataclass(frozen=True)
class ModelRun:
    """A compared model or a hypothesis on the scenario's test."""

    name: str
    label: str
    trajectory: Reference
    distance: float | None  # x (or the encoder reading) at the fall
    paper: tuple[PaperCheck, ...]
    #: Largest |FMU - model| per state over the FMU's rows before its fall (compared models).
    max_difference: Mapping[str, float] = field(default_factory=dict)
    #: Largest |a_FMU - a_model| of the three accelerations at the FMU's states, and the largest
    #: |a_FMU| for scale: the equations compared without any integrator in between.
    max_acceleration_difference: float | None = None
    max_acceleration: float | None = None
    hypothesis: Hypothesis | None = None
    radius: float | None = None  # R of the model, for the encoder reading R (theta - phi)

    def distance_curve(self, t: np.ndarray) -> np.ndarray:
        """x, or the encoder reading x - R phi if the hypothesis reads the distance so."""
        y = self.trajectory.held(t)
        if self.hypothesis is not None and self.hypothesis.distance == "encoder":
            assert self.radius is not None
            return np.asarray(y[0] - self.radius * y[2])
        return np.asarray(y[0])

    @property
    def fall_time(self) -> float | None:
        return self.trajectory.t_fall


# ---------------------------------------------------------------------------------------------
# Running


@dataclass(frozen=True)
class Fall:
    """The fall as the FMU reports it, and as the reference model (DOP853) locates it."""

    index: int  # first row with fallen = True
    step: tuple[float, float]  # the communication step in which it happened
    time: float | None  # the FMU's located event time (from its log)
    reference_time: float | None
    state: Mapping[str, float]  # the recorded outputs at the fall (the states freeze there)


@dataclass(frozen=True)
class ScenarioResult:
    scenario: Scenario
    #: Float columns: ``time``, the applied inputs and the recorded outputs (``fallen`` as 0/1),
    #: exactly what the CSV holds.
    result: np.ndarray
    csv: Path
    png: Path
    starts: Mapping[str, float]  # the start values given to the FMU
    fall: Fall | None
    reference_fall_time: float | None
    peaks: Mapping[str, tuple[float, float]]  # name -> (time, value) of the largest |value|
    final: Mapping[str, float]
    paper: tuple[PaperCheck, ...]
    comparisons: tuple[ModelRun, ...]
    hypotheses: tuple[ModelRun, ...]

    def summary(self) -> str:
        return "\n".join(_summary_lines(self))


def run_scenario(
    scenario: Scenario,
    fmu: Path = DEFAULT_FMU,
    out_dir: Path = DEFAULT_OUT,
    params: Mapping[str, float] | None = None,
    show: bool = False,
) -> ScenarioResult:
    """Run ``scenario`` on ``fmu`` with fmpy; write ``<out_dir>/<name>.csv`` and ``.png``.

    ``params`` (e.g. from ``ssv.read_ssv``) override start values last. Invalid values raise
    :class:`ScenarioError` before anything runs; a failure inside the FMU raises ``RuntimeError``
    with its log.
    """
    from fmpy import read_model_description, simulate_fmu

    overrides = dict(params or {})
    problems = []
    for key, value in overrides.items():
        variable = SETTABLE.get(key)
        if variable is None:
            problems.append(f"{key!r} is not a parameter, input or state of the FMU")
        elif (why := variable.check(float(value))) is not None:
            problems.append(why)
    if problems:
        raise ScenarioError("invalid params: " + "; ".join(problems))
    fmu = Path(fmu)
    if not fmu.is_file():
        raise FileNotFoundError(f"{fmu}: no such FMU (build it with `twip-fmu build -o {fmu}`)")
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
        p, y0 = _initial(md, starts)
        if "paper_autonomous" in scenario.compare and any(
            np.any(v != 0.0) for v in schedule.values.values()
        ):
            raise ScenarioError("compare: paper_autonomous is the zero-torque model (31)-(33); "
                                "this scenario has torque inputs")
        # Every model is built before the FMU runs: a bad hypothesis must not leave half a result.
        compared = [(name, COMPARE_MODELS[name][1](p)) for name in scenario.compare]
        changed = [
            (h, _hypothesis_model(h, p.replace(**h.params)) if h.changes else None)
            for h in scenario.hypotheses
        ]
        messages: list[tuple[int, str]] = []

        def logger(_component: object, _instance: object, status: int, _category: object,
                   message: bytes) -> None:
            messages.append((status, message.decode(errors="replace")))

        from fmpy.fmi1 import FMICallException

        try:
            raw = simulate_fmu(
                unzipped,
                model_description=md,
                stop_time=scenario.stop_time,
                output_interval=scenario.step,
                start_values=starts,
                input=schedule.fmpy_input(),
                output=list(scenario.recorded()),
                debug_logging=True,  # pythonfmu forwards log messages only with logging on
                logger=logger,
            )
        except FMICallException as error:
            raise _run_error(fmu, f"{error}", messages, given) from None
    errors = [m for status, m in messages if status >= 2]  # fmi2Discard and worse
    if errors:
        raise _run_error(fmu, "", messages, given)
    if not np.array_equal(raw["time"], schedule.points):
        raise RuntimeError("fmpy did not step on the communication points the inputs assume")

    result = result_table(raw, schedule)
    if not all(np.all(np.isfinite(result[n])) for n in result.dtype.names):
        raise _run_error(fmu, "non-finite outputs without an error status", messages, given)
    try:
        outcome = _evaluate(scenario, result, schedule, md, starts, p, y0, compared, changed,
                            messages, out_dir)
    except ScenarioError:
        raise
    except (ArithmeticError, ValueError) as error:
        # The reference and compared models are plain floating point: an extreme but finite
        # value ends in "math domain error" or an overflow there, which names nothing.
        raise ScenarioRunError(
            f"the reference model could not follow the FMU's run ({error}); the scenario's most "
            f"extreme values: {', '.join(extreme_values(given))}"
        ) from None
    with atomic_outputs(outcome.csv, outcome.png) as (csv, png):
        from fmpy.util import write_csv

        write_csv(csv, result)
        _plot(outcome, show, png)
    return outcome


def _run_error(fmu: Path, what: str, messages: Sequence[tuple[int, str]],
               given: Mapping[str, float]) -> ScenarioRunError:
    logged = [m for status, m in messages if status >= 2]
    cause = "; ".join(x for x in (what, " | ".join(logged)) if x) or "no message"
    return ScenarioRunError(
        f"{fmu}: the FMU could not compute the run: {cause}; the scenario's most extreme "
        f"values: {', '.join(extreme_values(given)) or 'none'} (use values within the physical "
        "range of the robot)"
    )


def _evaluate(scenario: Scenario, result: np.ndarray, schedule: InputSchedule, md: Any,
              starts: Mapping[str, float], p: Parameters, y0: tuple[float, ...],
              compared: Sequence[tuple[str, Accelerations]],
              changed: Sequence[tuple[Hypothesis, Accelerations | None]],
              messages: Sequence[tuple[int, str]], out_dir: Path) -> ScenarioResult:
    """The summary of a finished FMU run: reference model, comparisons, hypotheses, peaks."""
    torques = schedule.torques()
    reference = simulate_reference(y0, scenario.stop_time, p, torques=torques)
    fall = _fall(result, messages, reference.t_fall)
    fall_time = fall.time if fall and fall.time is not None else reference.t_fall
    tilt = starts.get("phi", _start(md, "phi"))
    reported = tuple(r for m in scenario.paper if (r := _reported(m, tilt)) is not None)
    x_fall = fall.state["x"] if fall else None
    comparisons = tuple(
        _compare(name, acc, p, y0, scenario, torques, result, reported) for name, acc in compared
    )
    hypotheses = tuple(
        _hypothesis(h, acc, p, y0, scenario, torques, reported) for h, acc in changed
    )
    peaks = {}
    for name in scenario.peaks:
        i = int(np.argmax(np.abs(result[name])))
        peaks[name] = (float(result["time"][i]), float(result[name][i]))

    csv = out_dir / f"{scenario.name}.csv"
    png = out_dir / f"{scenario.name}.png"
    return ScenarioResult(
        scenario=scenario,
        result=result,
        csv=csv,
        png=png,
        starts=starts,
        fall=fall,
        reference_fall_time=reference.t_fall,
        peaks=peaks,
        final={name: float(result[name][-1]) for name in scenario.final},
        paper=tuple(_check_paper(r, fall_time, x_fall) for r in reported),
        comparisons=comparisons,
        hypotheses=hypotheses,
    )


def result_table(raw: np.ndarray, schedule: InputSchedule) -> np.ndarray:
    """fmpy's result as float columns in table order, with the applied inputs (fmpy does not
    record inputs)."""
    names = [*_INPUT_NAMES, *(n for n in _OUTPUT_NAMES if n in raw.dtype.names)]
    table = np.zeros(len(raw), dtype=[("time", np.float64)] + [(n, np.float64) for n in names])
    table["time"] = raw["time"]
    for name in names:
        # read_csv reads numbers only: the Boolean becomes 0.0 / 1.0.
        table[name] = schedule.values[name] if name in _INPUT_NAMES else raw[name]
    return table


def _start(md: Any, name: str) -> float:
    variable = next(v for v in md.modelVariables if v.name == name)
    return float(variable.start)


def _initial(md: Any, starts: Mapping[str, float]) -> tuple[Parameters, tuple[float, ...]]:
    """The parameters and initial state the FMU runs with: its own start values (build-time
    overrides included), then ``starts``."""
    def value(name: str) -> float:
        return float(starts[name]) if name in starts else _start(md, name)

    p = Parameters(**{v.name: value(v.name) for v in PARAMETERS})
    y0 = initial_state(**{n: value(n) for n in STATE_NAMES})
    return p, y0


def _fall(result: np.ndarray, messages: Sequence[tuple[int, str]],
          reference_time: float | None) -> Fall | None:
    fallen = np.flatnonzero(result["fallen"])
    if not len(fallen):
        return None
    i = int(fallen[0])
    logged = [float(m.group(1)) for _, text in messages if (m := FALL_LOG.search(text))]
    state = {n: float(result[n][i]) for n in result.dtype.names if n != "time"}
    step = (float(result["time"][max(i - 1, 0)]), float(result["time"][i]))
    return Fall(i, step, logged[0] if logged else None, reference_time, state)


def _distance(trajectory: Reference, p: Parameters, kind: str) -> float | None:
    if trajectory.t_fall is None:
        return None
    y = trajectory.held(trajectory.t_fall)
    # The encoder of a wheel turns by theta - phi; for straight rolling R theta = x.
    return float(y[0] - p.R * y[2]) if kind == "encoder" else float(y[0])


def _compare(name: str, acc: Accelerations, p: Parameters, y0: tuple[float, ...],
             scenario: Scenario, torques: Callable[[float], tuple[float, float]],
             result: np.ndarray, reported: Sequence[ReportedResult]) -> ModelRun:
    label = COMPARE_MODELS[name][0]
    trajectory = integrate(acc, y0, scenario.stop_time, torques)
    upright = result["fallen"] == 0.0
    if trajectory.t_fall is not None:
        upright &= result["time"] < trajectory.t_fall
    times = result["time"][upright]
    states = trajectory.held(times)
    differences = {
        n: float(np.max(np.abs(result[n][upright] - states[i]))) if len(times) else 0.0
        for i, n in enumerate(STATE_NAMES)
    }
    k = Coefficients.of(p)
    worst, largest = 0.0, 0.0
    for row in result[upright]:
        u = (float(row["x_dot"]), float(row["psi_dot"]), float(row["phi_dot"]))
        tau = (float(row["tau_L"]), float(row["tau_R"]))
        ours = accelerations(k, float(row["phi"]), *u, *tau)
        theirs = acc(float(row["psi"]), float(row["phi"]), u, tau)
        worst = max(worst, *(abs(a - b) for a, b in zip(ours, theirs)))
        largest = max(largest, *(abs(a) for a in ours))
    distance = _distance(trajectory, p, "x")
    return ModelRun(
        name, label, trajectory, distance,
        tuple(_check_paper(r, trajectory.t_fall, distance) for r in reported),
        differences, worst, largest,
    )


def _hypothesis(h: Hypothesis, changed_model: Accelerations | None, p: Parameters,
                y0: tuple[float, ...], scenario: Scenario,
                torques: Callable[[float], tuple[float, float]],
                reported: Sequence[ReportedResult]) -> ModelRun:
    changed = p.replace(**h.params)
    horizon = max(scenario.stop_time, HYPOTHESIS_HORIZON)
    if changed_model is not None:
        trajectory = integrate(changed_model, y0, horizon, torques)
    else:
        # Only parameters (or the reading) change: the FMU's own equations, integrated alike.
        trajectory = integrate(physics_accelerations(changed), y0, horizon, torques)
    distance = _distance(trajectory, changed, h.distance)
    return ModelRun(
        "hypothesis", h.label, trajectory, distance,
        tuple(_check_paper(r, trajectory.t_fall, distance) for r in reported),
        hypothesis=h, radius=changed.R,
    )


# ---------------------------------------------------------------------------------------------
# Summary and plot


def _unit(name: str) -> str:
    return BY_NAME[name].unit or ""


def _paper_text(check: PaperCheck, ours_time: float | None, ours_distance: float | None) -> str:
    r = check.reported
    direction = {-1: " negative", 1: " positive", None: ""}[r.direction]
    ours_t = "no fall" if ours_time is None else f"{ours_time:.3f} s"
    ours_d = "-" if ours_distance is None else f"{ours_distance:+.3f} m"
    return (
        f"paper ({r.model}, {r.source}): about {r.fall_time:g} s -> {ours_t} "
        f"({'agrees' if check.fall_time_agrees else 'differs'}); about {r.distance:g} m"
        f"{direction} -> {ours_d} ({'agrees' if check.distance_agrees else 'differs'})"
    )


def _summary_lines(r: ScenarioResult) -> list[str]:
    s = r.scenario
    lines = [f"{s.name}: {s.title}"]
    if r.fall is None:
        ref = "" if r.reference_fall_time is None else \
            f" (but the reference falls at {r.reference_fall_time:.6f} s)"
        lines.append(f"  no fall before t = {s.stop_time:g} s{ref}")
    else:
        f = r.fall
        event = "not logged" if f.time is None else f"{f.time:.6f} s"
        ref = "-" if f.reference_time is None else f"{f.reference_time:.6f} s"
        lines.append(
            f"  fall: {event} (FMU event, in the step {f.step[0]:.6g}-{f.step[1]:.6g} s); "
            f"reference DOP853: {ref}"
        )
        at = ", ".join(f"{n} = {f.state[n]:+.6f} {_unit(n)}" for n in ("x", "psi")
                       if n in f.state)
        lines.append(f"  at the fall: {at}")
    for name, (t, value) in r.peaks.items():
        lines.append(f"  largest |{name}|: {value:+.4g} {_unit(name)} at t = {t:.4g} s")
    if r.final:
        lines.append("  at t = {:g} s: ".format(float(r.result["time"][-1])) + ", ".join(
            f"{n} = {v:+.6g} {_unit(n)}" for n, v in r.final.items()))
    fall_time = r.fall.time if r.fall and r.fall.time is not None else r.reference_fall_time
    x_fall = r.fall.state["x"] if r.fall else None
    for check in r.paper:
        lines.append("  " + _paper_text(check, fall_time, x_fall))
    for c in r.comparisons:
        t = "no fall" if c.fall_time is None else f"falls at {c.fall_time:.6f} s"
        d = "" if c.distance is None else f", x = {c.distance:+.6f} m"
        lines.append(f"  {c.label}: {t}{d}")
        diffs = ", ".join(f"{n} {v:.1e}" for n, v in c.max_difference.items()
                          if n in ("x", "psi", "phi", "x_dot", "phi_dot"))
        lines.append(f"    max |FMU - model| before the fall: {diffs}")
        if c.max_acceleration_difference is not None:
            lines.append(
                f"    equations at the FMU's states: max |a_FMU - a_model| = "
                f"{c.max_acceleration_difference:.1e} (max |a| = {c.max_acceleration:.3g})"
            )
    if r.hypotheses:
        lines.append("  hypotheses (each integrated on the same test):")
    for i, h in enumerate(r.hypotheses, start=1):
        t = f"no fall in {HYPOTHESIS_HORIZON:g} s" if h.fall_time is None \
            else f"falls at {h.fall_time:.3f} s"
        d = "" if h.distance is None else f", distance {h.distance:+.4f} m"
        hits = [c.reported.model for c in h.paper if c.reproduces]
        verdict = f"REPRODUCES the paper's {' and '.join(hits)}" if hits else \
            "reproduces no reported result"
        lines.append(f"    {i:2d}. {h.label}: {t}{d}; {verdict}")
    if s.note:
        lines += textwrap.wrap(" ".join(s.note.split()), width=98, initial_indent="  note: ",
                               subsequent_indent="    ")
    lines.append(f"  wrote {r.csv} and {r.png}")
    return lines


def _plot(r: ScenarioResult, show: bool, target: Path) -> None:
    """Draw the result's figure into the PNG file ``target`` (``r.png`` once it is complete)."""
    from matplotlib.figure import Figure

    s = r.scenario
    panels = list(s.plots)
    n = len(panels) + (1 if r.comparisons else 0)
    size = (8.0, 1.0 + 2.3 * n)
    if show:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=size, layout="constrained")
    else:
        # No pyplot: no window and no global figure registry, whatever the backend.
        fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t = r.result["time"]
    fall_time = r.fall.time if r.fall and r.fall.time is not None else (
        r.fall.step[1] if r.fall else None)
    styles = ("--", ":", "-.")
    # Of the hypotheses, those that reproduce a reported result are drawn: the others are
    # numbers in the summary.
    drawn = [(i, h) for i, h in enumerate(r.hypotheses, start=1)
             if any(c.reproduces for c in h.paper)]
    overlaid = bool(r.comparisons or drawn)
    for ax, panel in zip(axes, panels):
        for name in panel.variables:
            steps = "steps-post" if name in _INPUT_NAMES else "default"
            ax.plot(t, r.result[name], label=f"{name} (FMU)" if overlaid else name,
                    drawstyle=steps)
            if name in STATE_NAMES:
                i = STATE_NAMES.index(name)
                for c, style in zip(r.comparisons, styles):
                    end = c.trajectory.t_fall or c.trajectory.t_end
                    tc = t[t <= end]
                    ax.plot(tc, c.trajectory.held(tc)[i], style, label=f"{name} ({c.label})")
            for number, h in drawn:
                assert h.hypothesis is not None and h.fall_time is not None
                th = np.linspace(0.0, h.fall_time, 400)
                if name == "x":
                    curve, what = h.distance_curve(th), (
                        "x - R phi" if h.hypothesis.distance == "encoder" else "x")
                elif name == "phi" and (h.hypothesis.changes or h.hypothesis.params):
                    curve, what = h.trajectory.held(th)[2], "phi"
                else:
                    continue
                hits = " and ".join(c.reported.model for c in h.paper if c.reproduces)
                color = ("black", "tab:brown", "tab:purple")[drawn.index((number, h)) % 3]
                ax.plot(th, curve, color=color, linewidth=0.9, alpha=0.7,
                        label=f"{what}, hypothesis {number} (reproduces {hits})")
        unit = panel.unit
        ax.set_ylabel(f"{', '.join(panel.variables)}" + (f" [{unit}]" if unit else ""))
        if panel.title:
            ax.set_title(panel.title, fontsize="medium")
        if fall_time is not None:
            ax.axvline(fall_time, color="grey", linestyle=":", linewidth=1)
        _mark_paper(ax, panel, r)
        ax.grid(True, alpha=0.3)
    if r.fall is not None and fall_time is not None:
        axes[0].plot([], [], color="grey", linestyle=":", label=f"fall (FMU), {fall_time:.4f} s")
        for ax, panel in zip(axes, panels):
            if "x" in panel.variables:
                ax.plot([fall_time], [r.fall.state["x"]], "o", color="grey",
                        label=f"x at the fall, {r.fall.state['x']:+.4f} m")
    if r.comparisons:
        ax = axes[-1]
        upright = r.result["fallen"] == 0.0
        names = [v for p in panels for v in p.variables if v in STATE_NAMES]
        for c, style in zip(r.comparisons, styles):
            end = c.trajectory.t_fall or c.trajectory.t_end
            mask = upright & (t <= end)
            states = c.trajectory.held(t[mask])
            for name in dict.fromkeys(names):
                diff = np.abs(r.result[name][mask] - states[STATE_NAMES.index(name)])
                # A log axis cannot show exact zeros; they are drawn at the axis floor.
                ax.semilogy(t[mask], np.maximum(diff, 1e-18), style,
                            label=f"{name} [{_unit(name)}] vs {c.label}")
        ax.set_ylabel("|FMU - model|")
        ax.set_title("Difference from the FMU before the fall", fontsize="medium")
        ax.grid(True, alpha=0.3)
    for ax in axes:
        ax.legend(fontsize="x-small", loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(s.title, fontsize="medium")
    fig.savefig(target, dpi=110, format="png")
    if show:
        import matplotlib.pyplot as plt

        plt.show()


def _mark_paper(ax: Any, panel: Panel, r: ScenarioResult) -> None:
    """The paper's reported fall time and distance as markers where the panel shows them."""
    tilt = r.starts.get("phi")
    sign = math.copysign(1.0, tilt) if tilt else 1.0
    markers = ("X", "P", "D")
    for check, marker in zip(r.paper, markers):
        rep = check.reported
        label = f"paper, {rep.model}: about {rep.fall_time:g} s"
        if "phi" in panel.variables:
            ax.plot([rep.fall_time], [sign * math.pi / 2], marker, markersize=9, color="black",
                    label=f"{label}, phi = {sign * math.pi / 2:+.2f} rad")
        if "x" in panel.variables:
            directions = (rep.direction,) if rep.direction is not None else (-1, 1)
            unstated = "" if rep.direction is not None else " (direction not stated)"
            ax.plot([rep.fall_time] * len(directions), [d * rep.distance for d in directions],
                    marker, markersize=9, color="black",
                    label=f"{label}, about {rep.distance:g} m{unstated}")

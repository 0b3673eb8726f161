"""Declarative schemas of the project's TOML formats (scenarios, closed loops, sweeps) and the one
loader that checks a file against its schema.

A :class:`Schema` is a table of :class:`Key` (name, type, whether required, default, lower
bound, description; a table's or an array of tables' own keys as a nested schema).
:meth:`Schema.check` enters every problem of the file's structure in one list, in the same words
for every format: an unknown key, a missing required key, a value of the wrong type, a number
out of its range; it gives back the values that passed, with the defaults of the keys not given.
:func:`load` reads a file (:func:`twip_fmu.io.files.read_toml`), checks it and hands the values
to the format's own ``parse`` for what a table cannot say (a name in a variable table, a signal's
shape, a parameter file); problems of both are reported together, or the parsed object returned.

Messages name a key as a reader finds it in the file: ``stop_time`` at the top, ``[start]`` for a
table, ``[controller] tau_max`` inside one, ``[[plot]] 2 title`` inside the second ``[[plot]]``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Concatenate, Literal, ParamSpec, TypeVar

from twip_fmu.io.files import check_keys, finite_number, problem_report, read_toml
from twip_fmu.io.ssv import SsvError

#: What a key holds: a finite number, a string, a table (``[key]`` or an inline table), an array
#: of tables (``[[key]]`` sections), or anything the format's parser checks itself.
Kind = Literal["number", "string", "table", "tables", "any"]

T = TypeVar("T")
P = ParamSpec("P")


@dataclass(frozen=True)
class Key:
    """One key of a format: its type, whether it must be given, its default, its range."""

    name: str
    kind: Kind
    description: str
    required: bool = False
    #: The value of a key that is not given (``None``: the key is absent from the values).
    default: Any = None
    #: A number must be greater than this (the description says why, in the message).
    above: float | None = None
    #: A number's unit, shown in its messages.
    unit: str = ""
    #: What a table's entries are, in its message (``variable = value``).
    entries: str = "key = value"
    #: A table's keys, or each table's of an array of tables (``None``: any names, which the
    #: format's parser checks against a variable table).
    keys: Schema | None = None


@dataclass(frozen=True)
class Schema:
    keys: tuple[Key, ...]
    by_name: Mapping[str, Key] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "by_name", {k.name: k for k in self.keys})

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keys if k.required)

    def defaults(self) -> dict[str, Any]:
        """The values of a table given empty: every default, a nested table's own included."""
        return {k.name: _default(k) for k in self.keys if k.default is not None}

    def complete(self, values: Mapping[str, Any]) -> bool:
        """Whether ``values`` (of :meth:`check`) has every required key: a parser needs them."""
        return all(name in values for name in self.required)

    def rows(self, prefix: str = "") -> list[tuple[str, str, str, str]]:
        """``(key, type, default, description)`` of every key, nested ones as ``table.key``:
        the format's reference table for its docs."""
        out = []
        for k in self.keys:
            default = "required" if k.required else "" if k.default is None else repr(k.default)
            kind = k.kind if k.above is None else f"number > {k.above:g}"
            out.append((f"{prefix}{k.name}", kind, default, k.description))
            if k.keys is not None:
                out += k.keys.rows(f"{prefix}{k.name}.")
        return out

    def check(
        self,
        data: Mapping[str, Any],
        problems: list[str],
        where: str = "scenario",
        prefix: str = "",
    ) -> dict[str, Any]:
        """The values of ``data`` that pass, and the defaults of the keys not given (or given
        wrong, so that a parser can go on and find the other problems); every problem is
        appended to ``problems``. ``where`` names the table in the unknown-key message, ``prefix``
        starts the name of each of its keys (``""`` at the top, ``"[controller] "`` in a
        table)."""
        try:
            check_keys(data, self.by_name, where)
        except ValueError as error:
            problems.append(str(error))
        values: dict[str, Any] = {}
        for key in self.keys:
            if key.name not in data:
                if key.required:
                    problems.append(
                        f"missing required key {key.name!r}"
                        if not prefix
                        else f"{where}: missing required key {key.name!r}"
                    )
                elif key.default is not None:
                    values[key.name] = _default(key)
                continue
            checked = _value(key, data[key.name], prefix, problems)
            if checked is not _INVALID:
                values[key.name] = checked
            elif key.default is not None:
                values[key.name] = _default(key)
        return values


_INVALID = object()


def _default(key: Key) -> Any:
    """``key``'s default; a table with a schema gets its keys' defaults."""
    if key.kind == "table" and key.keys is not None:
        return {**key.default, **key.keys.defaults()}
    return copy.deepcopy(key.default)  # a list or table of its own for every file


#: The keys every scenario format has (the scenario, the closed loops of both plants): the run's
#: name, title, time grid, parameter file, start values and note.
SCENARIO_KEYS = (
    Key("name", "any", "the output files' name (<name>.csv, .png, .json); default: the stem"),
    Key("title", "string", "the figure's title; {name} fields show the run's values", True),
    Key("stop_time", "number", "[s], an integer multiple of step", True),
    Key("step", "number", "[s], the communication step", True),
    Key("parameters", "any", "an SSP parameter set (.ssv), relative to this file"),
    Key(
        "start",
        "table",
        "start values (parameters, states) in table units",
        default={},
        entries="variable = value",
    ),
    Key("note", "string", "text printed under the summary"),
)


def _value(key: Key, value: Any, prefix: str, problems: list[str]) -> Any:
    """``value`` checked as ``key`` says, or ``_INVALID`` with the problem appended."""
    name = f"{prefix}{key.name}"
    try:
        if key.kind == "number":
            number = finite_number(value, name)
            if key.above is not None and not number > key.above:
                unit = f" [{key.unit}]" if key.unit else ""
                raise ValueError(
                    f"{name} = {number!r}{unit} must be > {key.above:g} ({key.description})"
                )
            return number
        if key.kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"{name} must be a string, not {value!r}")
            return value
        if key.kind == "table":
            table = f"[{key.name}]" if not prefix else name
            if not isinstance(value, dict):
                raise ValueError(
                    f"{table} must be a table of {key.entries}, not {type(value).__name__}"
                )
            if key.keys is None:
                return value
            return key.keys.check(value, problems, table, f"{table} ")
        if key.kind == "tables":
            if not isinstance(value, list):
                raise ValueError(
                    f"{name} must be an array of tables ([[{key.name}]] sections), not "
                    f"{type(value).__name__}"
                )
            tables = []
            for i, item in enumerate(value, start=1):
                here = f"[[{key.name}]] {i}"
                if not isinstance(item, dict):
                    problems.append(f"{here} must be a table")
                elif key.keys is None:
                    tables.append(item)
                else:
                    tables.append(key.keys.check(item, problems, here, f"{here} "))
            return tables
    except ValueError as error:
        problems.append(str(error))
        return _INVALID
    return value


def parse_checked(
    data: Mapping[str, Any] | None,
    path: Path,
    schema: Schema,
    parse: Callable[[dict[str, Any], Path, list[str]], T | None],
    error: type[ValueError],
    what: str = "scenario",
    where: str = "scenario",
    report: Callable[[Path, Sequence[str]], ValueError] | None = None,
) -> T:
    """``parse`` of ``data`` (a file's TOML) once ``schema`` has checked it; ``error`` naming
    every problem of both (``path: invalid <what>: ...``) if there is one, or what ``report``
    makes of the path and the problems. ``parse`` appends problems that do not stop it and
    raises ``ValueError`` (or ``TypeError``, ``KeyError``) for one that does; a parameter
    file's own error (``ssv.SsvError``) propagates. With ``data`` ``None`` the TOML file
    ``path`` is read first (:func:`~twip_fmu.io.files.read_toml`: size, encoding, syntax;
    ``OSError`` if it cannot be read): what :func:`load` does."""
    if data is None:
        data = read_toml(path, error, what)
    problems: list[str] = []
    values = schema.check(data, problems, where)
    result: T | None = None
    if schema.complete(values):
        try:
            result = parse(values, path, problems)
        except SsvError:
            raise  # the parameter file's own report
        except (TypeError, ValueError, KeyError) as exc:
            problems.append(exc.args[0] if isinstance(exc, KeyError) else str(exc))
    if problems or result is None:
        if report is not None:
            raise report(path, problems)
        raise error(problem_report(path, f"invalid {what}", problems))
    return result


def _from_file(
    check: Callable[Concatenate[Mapping[str, Any] | None, Path, P], T],
) -> Callable[Concatenate[str | Path, P], T]:
    def load(path: str | Path, /, *args: P.args, **kwargs: P.kwargs) -> T:
        """:func:`parse_checked` of the TOML file ``path``, read first; the same arguments
        after the path. ``OSError`` if it cannot be read."""
        return check(None, Path(path), *args, **kwargs)

    return load


#: ``load(path, schema, parse, error, what, where, report)``: :func:`parse_checked` of a file.
load = _from_file(parse_checked)

"""The values a sweep varies: the distributions of ``[random]`` and the checks of ``[start]``,
``[grid]`` and ``[random]`` against the sweepable variables.

Part of :mod:`twip_fmu.sweep.spec` (which re-exports these names; its docstring states the
spec's format and how the values are checked).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any, TypeVar

import numpy as np

from twip_fmu.io.files import check_keys, finite_number
from twip_fmu.model.variables import BY_NAME, Variable
from twip_fmu.sweep.base import CONTROLLER_SWEEPABLE
from twip_fmu.sweep.runs import CLOSED_LOOP_RUNNERS


class _Drawn:
    """What the distributions of ``[random]`` share: ``draw``, by the kind of distribution."""

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` values drawn from ``rng``."""
        match self:
            case Normal(mean, std):
                return rng.normal(mean, std, n)
            case Uniform(low, high):
                return rng.uniform(low, high, n)
            case LogNormal(median, sigma):
                return rng.lognormal(math.log(median), sigma, n)
        raise TypeError(f"{self!r} is not one of {', '.join(DISTRIBUTIONS)}")


@dataclass(frozen=True)
class Normal(_Drawn):
    mean: float
    std: float


@dataclass(frozen=True)
class Uniform(_Drawn):
    low: float
    high: float


@dataclass(frozen=True)
class LogNormal(_Drawn):
    """``exp(N(ln(median), sigma^2))``: positive, ``sigma`` is about the relative spread."""

    median: float
    sigma: float


Distribution = Normal | Uniform | LogNormal
DISTRIBUTIONS: dict[str, type[Normal] | type[Uniform] | type[LogNormal]] = {
    "normal": Normal,
    "uniform": Uniform,
    "lognormal": LogNormal,
}


_T = TypeVar("_T")


#: The most runs one sweep may have: every case and every row is kept in memory on the
#: submitting process (about 1 KB each), so a larger product of grid sizes and draws is refused
#: when the spec is read, before anything is drawn or run.
MAX_RUNS = 1_000_000


def _attempt(problems: list[str], check: Callable[..., _T], *args: Any) -> _T | None:
    """``check(*args)``, or None with its ValueError's message entered as a problem."""
    try:
        return check(*args)
    except (TypeError, ValueError) as error:
        problems.append(str(error))
        return None


def _unknown(name: str, valid: Iterable[str], what: str) -> str:
    valid = list(valid)
    close = difflib.get_close_matches(name, valid, n=3)
    if not close:
        # Case-insensitive, so that "mb" finds "m_B".
        lowered = {v.lower(): v for v in valid}
        close = [lowered[m] for m in difflib.get_close_matches(name.lower(), list(lowered), n=3)]
    hint = f"did you mean {' or '.join(close)}?" if close else f"valid: {', '.join(valid)}"
    return f"{name!r} is not a {what}; {hint}"


def _variable(
    name: str, where: str, problems: list[str], sweepable: Mapping[str, Variable]
) -> Variable | None:
    variable = sweepable.get(name)
    if variable is not None:
        return variable
    if name in BY_NAME:
        why = (
            "is an input: torques are signals of the scenario's [inputs]"
            if BY_NAME[name].causality == "input"
            else "is a calculated output of the FMU"
        )
        problems.append(f"{where}: {name!r} {why}; sweepable: {', '.join(sweepable)}")
    elif name in CONTROLLER_SWEEPABLE:
        runners = ", ".join(sorted(CLOSED_LOOP_RUNNERS))
        problems.append(
            f"{where}: {name!r} is a setting of the controller: it can vary with the "
            f"runners {runners}"
        )
    else:
        what = "parameter or state of the FMU" + (
            " or setting of the controller"
            if CONTROLLER_SWEEPABLE.keys() <= sweepable.keys()
            else ""
        )
        problems.append(f"{where}: {_unknown(name, sweepable, what)}")
    return None


def _admitted(
    variable: Variable | None, values: Iterable[float], where: str, problems: list[str]
) -> bool:
    """Whether ``variable`` is one (not None, its problem already entered), with ``values``
    checked against its range; a value out of range is entered as a problem."""
    if variable is None:
        return False
    for value in values:
        if (why := variable.check(value)) is not None:
            problems.append(f"{where}: {why}")
    return True


def _values(
    table: Mapping[str, Any], where: str, problems: list[str], sweepable: Mapping[str, Variable]
) -> dict[str, float]:
    values: dict[str, float] = {}
    for name, value in table.items():
        variable = _variable(name, where, problems, sweepable)
        number = _attempt(problems, finite_number, value, f"{where} {name}")
        if number is not None and _admitted(variable, (number,), where, problems):
            values[name] = number
    return values


def _grid(
    table: Mapping[str, Any], problems: list[str], sweepable: Mapping[str, Variable]
) -> dict[str, tuple[float, ...]]:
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
            problems.append(
                f"{where} must be a list of values or {{ start, stop, num }}, not {spec!r}"
            )
            values = None
        if values is None:
            continue
        if not values:
            problems.append(f"{where}: no values")
        if len(set(values)) != len(values):
            problems.append(f"{where}: repeated values {list(values)}")
        if _admitted(variable, values, "[grid]", problems):
            grid[name] = values
    return grid


def _spaced(
    spec: Mapping[str, object], where: str, problems: list[str]
) -> tuple[float, ...] | None:
    before = len(problems)
    _attempt(problems, check_keys, spec, ("start", "stop", "num", "spacing"), where)
    missing = [k for k in ("start", "stop", "num") if k not in spec]
    if missing:
        problems.append(f"{where}: missing {', '.join(missing)}")
    start = (
        _attempt(problems, finite_number, spec["start"], f"{where} start")
        if "start" in spec
        else None
    )
    stop = (
        _attempt(problems, finite_number, spec["stop"], f"{where} stop") if "stop" in spec else None
    )
    num = spec.get("num")
    if "num" in spec and (
        isinstance(num, bool) or not isinstance(num, int) or not 1 <= num <= MAX_RUNS
    ):
        # Bounded before numpy allocates the values.
        problems.append(f"{where}: num must be an integer from 1 to {MAX_RUNS:,}, not {num!r}")
    spacing = spec.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        problems.append(f"{where}: spacing must be 'linear' or 'log', not {spacing!r}")
    elif spacing == "log" and start is not None and stop is not None and (start <= 0 or stop <= 0):
        problems.append(
            f"{where}: a log spacing needs start and stop > 0, not {start!r} and {stop!r}"
        )
    if len(problems) > before or start is None or stop is None or not isinstance(num, int):
        return None
    space = np.geomspace if spacing == "log" else np.linspace
    return tuple(float(v) for v in space(start, stop, num))


def _bounded(dist: Distribution) -> tuple[tuple[float, ...], str | None]:
    """The values of ``dist`` that must lie in its variable's range, and why its parameters
    are invalid (or None)."""
    match dist:
        case Normal(mean, std):
            return (mean,), None if std > 0 else f"std must be > 0, not {std!r}"
        case Uniform(low, high):
            return (low, high), (
                None if low < high else f"low must be < high, not {low!r} and {high!r}"
            )
        case LogNormal(median, sigma):
            return (median,), (
                None
                if sigma > 0 and median > 0
                else f"median and sigma must be > 0, not {median!r} and {sigma!r}"
            )


def _random(
    table: Mapping[str, Any], problems: list[str], sweepable: Mapping[str, Variable]
) -> dict[str, Distribution]:
    random: dict[str, Distribution] = {}
    for name, spec in table.items():
        where = f"[random] {name}"
        variable = _variable(name, "[random]", problems, sweepable)
        if not isinstance(spec, dict) or spec.get("distribution") not in DISTRIBUTIONS:
            problems.append(
                f"{where} must be {{ distribution = ..., ... }} with a distribution "
                f"of {', '.join(DISTRIBUTIONS)}, not {spec!r}"
            )
            continue
        before = len(problems)
        cls = DISTRIBUTIONS[spec["distribution"]]
        arguments = tuple(f.name for f in fields(cls))
        _attempt(
            problems,
            check_keys,
            spec,
            ("distribution", *arguments),
            f"{where} ({spec['distribution']})",
        )
        missing = [a for a in arguments if a not in spec]
        if missing:
            problems.append(f"{where} ({spec['distribution']}): missing {', '.join(missing)}")
        numbers = {
            a: _attempt(problems, finite_number, spec[a], f"{where} {a}")
            for a in arguments
            if a in spec
        }
        if len(problems) > before:
            continue
        dist = cls(**{a: float(v) for a, v in numbers.items() if v is not None})
        bounded, why = _bounded(dist)
        if why is not None:
            problems.append(f"{where}: {why}")
        if _admitted(variable, bounded, "[random]", problems):
            random[name] = dist
    return random

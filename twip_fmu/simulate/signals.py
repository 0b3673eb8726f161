"""Input signals of scenarios and closed loops: constants, shapes (step, pulse, ramp, sine) and
tables held between rows, as their files give them. A signal is a number in its input's unit
(N.m for the torque plant's inputs; V, N and N.m for the motor FMU's)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import MISSING, dataclass, fields

from twip_fmu.io.files import check_keys, finite_number
from twip_fmu.model.variables import INPUT_NAMES
from twip_fmu.simulate.timegrid import TIME_TOL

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
class _Window:
    """The time a shape acts over, from ``start`` to ``end``: its first fields."""

    start: float
    duration: float

    @property
    def end(self) -> float:
        return self.start + self.duration


@dataclass(frozen=True)
class Pulse(_Window):
    amplitude: float
    offset: float = 0.0

    def value_at(self, t: float) -> float:
        on = _reached(t, self.start) and not _reached(t, self.end)
        return self.offset + (self.amplitude if on else 0.0)

    def events(self) -> tuple[float, ...]:
        return (self.start, self.end)


@dataclass(frozen=True)
class Ramp(_Window):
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


def parse_table(rows: object, names: Sequence[str] = INPUT_NAMES) -> dict[str, InputSignal]:
    """Rows ``[time, <one value per name>]`` (the torque plant's ``tau_L``, ``tau_R`` by
    default; the motor FMU's ``v_L``, ``v_R``, ``F_push``, ``tau_yaw``), each held until the
    next."""
    where = "[inputs] table"
    columns = ", ".join(names)
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{where} must be a non-empty list of [time, {columns}] rows")
    parsed = []
    for i, row in enumerate(rows, start=1):
        if not isinstance(row, list) or len(row) != 1 + len(names):
            raise ValueError(f"{where} row {i} must be [time, {columns}]")
        parsed.append(tuple(finite_number(v, f"{where} row {i}") for v in row))
    times = tuple(r[0] for r in parsed)
    if times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)):
        raise ValueError(f"{where}: times must start at 0 and increase strictly, got {times}")
    return {name: Held(times, tuple(r[1 + i] for r in parsed)) for i, name in enumerate(names)}

"""The one table of the FMU's variables.

Every interface of the plant is generated from ``VARIABLES``: the pythonfmu slave's registration,
``modelDescription.xml`` (with ``UnitDefinitions``, ``ModelStructure``), the start values the slave
uses internally, parameter-file validation and the README's variable table. The position of a
variable in the tuple is its value reference.

This module is bundled inside the FMU: it imports nothing outside the standard library and
``twip_fmu.model.physics``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from .physics import TABLE1

#: FMI 2.0's fmi2Integer is a C int: 32 bits on every platform FMUs run on.
_INT_MAX = 2**31 - 1

Causality = Literal["parameter", "input", "output"]
Variability = Literal["fixed", "continuous", "discrete"]
VariableType = Literal["Real", "Boolean", "Integer"]


@dataclass(frozen=True)
class Variable:
    name: str
    causality: Causality
    variability: Variability
    start: float | bool | int
    description: str
    unit: str | None = None
    type: VariableType = "Real"
    #: ``"exact"`` for states (their start value is the initial condition), ``"calculated"`` for
    #: outputs computed from the states; ``None`` where FMI 2.0 allows no ``initial`` attribute.
    initial: Literal["exact", "calculated"] | None = None
    min: float | None = None
    max: float | None = None
    #: The lower bound itself is invalid (masses, lengths and inertias must be > 0). FMI 2.0's
    #: ``min`` is inclusive, so the XML carries ``min="0"`` and the description says "> 0".
    min_exclusive: bool = False

    @property
    def takes_start(self) -> bool:
        """Whether a host (or a parameter file, a build) may give it a start value: a
        parameter, an input or a state (``initial="exact"``); calculated outputs take none."""
        return self.causality in ("parameter", "input") or self.initial == "exact"

    def check(self, value: float) -> str | None:
        """``None`` if ``value`` is valid here, else a message naming the variable and the range."""
        if self.type == "Boolean":
            return None
        if not math.isfinite(value):
            return f"{self.name} = {value!r} is not a finite number; valid: {self.valid_range()}"
        if self.type == "Integer" and (value != math.floor(value) or abs(value) > _INT_MAX):
            return f"{self.name} = {value!r} is not a 32-bit integer; valid: {self.valid_range()}"
        low_bad = self.min is not None and (
            value <= self.min if self.min_exclusive else value < self.min
        )
        high_bad = self.max is not None and value > self.max
        if low_bad or high_bad:
            return (
                f"{self.name} = {value!r} [{self.unit}] is out of range; "
                f"valid: {self.valid_range()}"
            )
        return None

    def valid_range(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        integer = self.type == "Integer"
        if self.min is None and self.max is None:
            return "any 32-bit integer" if integer else f"any finite value{unit}"
        low = "" if self.min is None else f"{self.min:g} {'<' if self.min_exclusive else '<='} "
        high = "" if self.max is None else f" <= {self.max:g}"
        return f"{low}{self.name}{high}{unit}{' (an integer)' if integer else ''}"

    # The builders below are how every table declares its rows: the FMI rules that tie the
    # attributes together (a parameter is fixed, an Integer or Boolean is discrete, a start of
    # the type's zero) are written here once instead of in each table.

    @classmethod
    def parameter(
        cls,
        name: str,
        start: float | bool | int,
        unit: str | None,
        description: str,
        *,
        type: VariableType = "Real",
        min: float | None = None,
        max: float | None = None,
        min_exclusive: bool = False,
    ) -> Variable:
        """A fixed parameter."""
        return cls(
            name,
            "parameter",
            "fixed",
            start,
            description,
            unit,
            type=type,
            min=min,
            max=max,
            min_exclusive=min_exclusive,
        )

    @classmethod
    def input(
        cls,
        name: str,
        unit: str | None,
        description: str,
        *,
        type: VariableType = "Real",
        min: float | None = None,
        max: float | None = None,
    ) -> Variable:
        """An input starting at zero; continuous if Real, else discrete."""
        variability: Variability = "continuous" if type == "Real" else "discrete"
        return cls(
            name, "input", variability, _ZERO[type], description, unit, type, min=min, max=max
        )

    @classmethod
    def fed_by(cls, output: Variable, description: str) -> Variable:
        """The input that another FMU's ``output`` feeds: same name, unit, type and range, so
        that connecting the two is by equal names."""
        return cls.input(
            output.name,
            output.unit,
            description,
            type=output.type,
            min=output.min,
            max=output.max,
        )

    @classmethod
    def output(
        cls,
        name: str,
        unit: str | None,
        description: str,
        *,
        type: VariableType = "Real",
        discrete: bool = False,
        initial: Literal["exact", "calculated"] = "calculated",
        min: float | None = None,
        max: float | None = None,
    ) -> Variable:
        """An output starting at zero: a state (``initial="exact"``) or calculated; discrete
        if ``discrete`` (held between samples) or not Real."""
        variability: Variability = "discrete" if discrete or type != "Real" else "continuous"
        return cls(
            name,
            "output",
            variability,
            _ZERO[type],
            description,
            unit,
            type,
            initial=initial,
            min=min,
            max=max,
        )


#: The start value of a zero-started input or output, by FMI type.
_ZERO: dict[str, float | bool | int] = {"Real": 0.0, "Boolean": False, "Integer": 0}


def _parameter(name: str, unit: str, description: str, positive: bool = True) -> Variable:
    return Variable.parameter(
        name, getattr(TABLE1, name), unit, description, min=0.0, min_exclusive=positive
    )


def _state(name: str, unit: str, description: str) -> Variable:
    return Variable.output(name, unit, description, initial="exact")


#: The wheels' suffixes and names: ``tau_L`` is the left wheel's torque.
SIDES = (("L", "left"), ("R", "right"))

#: The suffix of the initial-state parameters: ``phi_0`` sets the initial tilt.
INITIAL_SUFFIX = "_0"


def _initial(state: str, unit: str, bound: float | None = None) -> Variable:
    """The parameter that offsets the initial value of ``state``, for hosts that set only
    parameters and inputs (the FMU Compliance Checker's input files, many tools' dialogs)."""
    return Variable.parameter(
        state + INITIAL_SUFFIX,
        0.0,
        unit,
        f"Initial {state} for hosts that set only parameters: at exitInitializationMode the "
        f"state starts at {state} (its start value) + {state}{INITIAL_SUFFIX}; 0 leaves the "
        f"start value of {state} as it is",
        min=None if bound is None else -bound,
        max=bound,
    )


VARIABLES: tuple[Variable, ...] = (
    _parameter("m_B", "kg", "Mass of the body (> 0), paper Table 1"),
    _parameter("m_W", "kg", "Mass of each wheel, a uniform disc (> 0), paper Table 1"),
    _parameter("L", "m", "Half the distance between the wheels (> 0), paper Table 1"),
    _parameter("R", "m", "Radius of each wheel (> 0), paper Table 1"),
    _parameter(
        "I_1",
        "kg.m2",
        "Body inertia about its forward (roll) axis through G (> 0); "
        "not in Table 1, I_1 = I_2 reproduces the paper's equations",
    ),
    _parameter("I_2", "kg.m2", "Body inertia about its up (yaw) axis through G (> 0), Table 1"),
    _parameter(
        "I_3",
        "kg.m2",
        "Body inertia about the axle (pitch) direction through G (> 0), paper Table 1",
    ),
    _parameter("g", "m/s2", "Gravitational acceleration (>= 0), paper Table 1", positive=False),
    _parameter(
        "d", "m", "Distance from the axle centre C to the centre of gravity G (> 0), paper Table 1"
    ),
    *(
        Variable.input(
            f"tau_{side}",
            "N.m",
            f"Motor torque on the {wheel} wheel, reacting on the body; > 0 drives forward",
        )
        for side, wheel in SIDES
    ),
    _state("x", "m", "Distance travelled by the axle centre along its heading"),
    _state("psi", "rad", "Yaw; > 0 is a left turn (counter-clockwise seen from above)"),
    Variable.output(
        "phi",
        "rad",
        "Tilt of the body from upright; > 0 leans forward (+x); +-pi/2 is on the ground",
        initial="exact",
        min=-math.pi / 2,
        max=math.pi / 2,
    ),
    _state("x_dot", "m/s", "Forward speed of the axle centre"),
    _state("psi_dot", "rad/s", "Yaw rate"),
    _state("phi_dot", "rad/s", "Tilt rate"),
    _state("X", "m", "Ground-plane position of the axle centre, along the initial heading"),
    _state("Y", "m", "Ground-plane position of the axle centre, left of the initial heading"),
    *(
        Variable.output(
            f"theta_{side}",
            "rad",
            f"Rolling angle of the {wheel} wheel, zero at x = psi = 0 (an encoder on the body "
            f"reads theta_{side} - phi)",
        )
        for side, wheel in SIDES
    ),
    Variable.output("E", "J", "Total mechanical energy, zero potential at axle height"),
    Variable.output(
        "fallen",
        None,
        "True once the body has reached the ground (|phi| = pi/2); the motion then stops",
        type="Boolean",
    ),
    # Appended after every other variable, so that no value reference before them changes.
    _initial("x", "m"),
    _initial("psi", "rad"),
    _initial("phi", "rad", math.pi / 2),
    _initial("x_dot", "m/s"),
    _initial("psi_dot", "rad/s"),
    _initial("phi_dot", "rad/s"),
    _initial("X", "m"),
    _initial("Y", "m"),
)

BY_NAME: dict[str, Variable] = {v.name: v for v in VARIABLES}
VALUE_REFERENCE: dict[str, int] = {v.name: i for i, v in enumerate(VARIABLES)}
#: The physical parameters (the fields of ``physics.Parameters``); the initial-state parameters
#: are ``INITIAL_STATE_PARAMETERS``.
PARAMETERS = tuple(v for v in VARIABLES if v.causality == "parameter" and hasattr(TABLE1, v.name))
INPUTS = tuple(v for v in VARIABLES if v.causality == "input")
OUTPUTS = tuple(v for v in VARIABLES if v.causality == "output")
STATES = tuple(v for v in OUTPUTS if v.initial == "exact")
#: The parameter offsetting each state's initial value, in the order of ``STATES``.
INITIAL_STATE_PARAMETERS = tuple(BY_NAME[s.name + INITIAL_SUFFIX] for s in STATES)
INPUT_NAMES = tuple(v.name for v in INPUTS)
OUTPUT_NAMES = tuple(v.name for v in OUTPUTS)

#: SI base-unit exponents of every unit in the table, for ``UnitDefinitions`` and for converting
#: parameter files. Keys are the unit strings used above.
BASE_UNITS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s2": {"m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "rad": {"rad": 1},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "J": {"kg": 1, "m": 2, "s": -2},
    # The motor FMU's electrical and mechanical quantities.
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "A": {"A": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    # The motor controller's gains (voltage per error) and time constants.
    "V/m": {"kg": 1, "m": 1, "s": -3, "A": -1},
    "V/rad": {"kg": 1, "m": 2, "s": -3, "A": -1, "rad": -1},
    "V.s/m": {"kg": 1, "m": 1, "s": -2, "A": -1},
    "s": {"s": 1},
    # The controller FMU's state-feedback gains (torque per error).
    "N.m/m": {"kg": 1, "m": 1, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/m": {"kg": 1, "m": 1, "s": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}


#: Written into an FMU by ``build_fmu.py --params`` (and the controller's build): start values
#: that replace the table's, read by the slave at instantiation.
START_VALUES_FILE = "start_values.json"


def _typed(var: Variable, value: float | bool | int) -> float | bool | int:
    """``value`` in the Python type of ``var``'s FMI type."""
    if var.type == "Boolean":
        return bool(value)
    return int(value) if var.type == "Integer" else float(value)


def load_start_values(
    resources: str | None, variables: Sequence[Variable] = VARIABLES
) -> list[float | bool | int]:
    """Start values by value reference: the table's, with the FMU's build-time overrides."""
    values: list[float | bool | int] = [v.start for v in variables]
    if resources:
        path = os.path.join(resources, START_VALUES_FILE)
        if os.path.exists(path):
            index = {v.name: i for i, v in enumerate(variables)}
            with open(path, encoding="utf-8") as f:
                for name, value in json.load(f).items():
                    vr = index[name]
                    values[vr] = _typed(variables[vr], value)
    return values

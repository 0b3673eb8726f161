"""The one table of the LQR controller FMU's variables (``dist/TWIP_LQR.fmu``).

Like ``variables.VARIABLES`` for the plant, everything about the controller's interface is
generated from ``CONTROLLER_VARIABLES``: the slave's registration (``controller_slave``), the
``modelDescription.xml`` (``build.build_fmu(variables=...)``) and the documentation. The position
of a variable in the tuple is its value reference.

The measured inputs carry the names, units and ranges of the plant's state outputs, so connecting
plant to controller is by equal names: ``x -> x``, ..., and back ``tau_L -> tau_L``,
``tau_R -> tau_R``.

The gains' table start values are placeholders: ``control.build_controller_fmu`` writes the
gains of an LQR design (by default the default design for Table 1) as the FMU's start values,
in the XML and in ``resources/start_values.json``, the same way ``build_fmu.py --params`` writes
plant parameters.

This module is bundled inside the controller FMU: it imports only the standard library and
``variables`` (and, through it, ``physics``).
"""

from __future__ import annotations

from collections.abc import Callable, Collection

from .variables import BY_NAME, SIDES, Variable

#: The plant's states the controller measures, in the plant's order; its inputs of these names.
MEASURED = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")
REFERENCES = ("x_ref", "v_ref", "psi_ref")
#: Gains of ``tau_sum = tau_L + tau_R`` (the first four) and ``tau_diff = tau_R - tau_L``.
GAINS = ("K_x", "K_phi", "K_x_dot", "K_phi_dot", "K_psi", "K_psi_dot")
COMMANDS = ("tau_L", "tau_R")

#: The FMU's description in its modelDescription.xml.
CONTROLLER_DESCRIPTION = (
    "LQR state-feedback controller for the TWIP plant: balance, position or speed tracking "
    "and yaw; measured states and references in, saturated wheel torques out"
)

#: Torque limit of each wheel [N.m] unless a design or the importer sets another.
DEFAULT_TAU_MAX = 15.0

#: The reference a state's error is taken against (the other states are regulated to 0).
_REFERENCE_OF = {"x": "x_ref", "x_dot": "v_ref", "psi": "psi_ref"}


def gain_error(gain: str, references: Collection[str]) -> str:
    """The error the gain ``K_<state>`` multiplies, as its description writes it: ``(x -
    x_ref)`` where the controller has the state's reference among ``references``, else the
    state."""
    state = gain.removeprefix("K_")
    reference = _REFERENCE_OF.get(state)
    return f"({state} - {reference})" if reference in references else state


def gain_unit(gain: str, command_unit: str) -> str:
    """The unit of the gain ``K_<state>`` from the plant's state to a command in
    ``command_unit``: ``N.m/m`` on x, ``N.m.s/rad`` on phi_dot (a rate's gain carries the
    second)."""
    state = BY_NAME[gain.removeprefix("K_")]
    if state.unit is None:
        raise ValueError(f"{gain}: its state {state.name} has no unit; valid: a state with one")
    per, _, rate = state.unit.partition("/")
    return f"{command_unit}.{rate}/{per}" if rate else f"{command_unit}/{per}"


def _gain(name: str) -> Variable:
    # tau_diff = tau_R - tau_L turns: its gains are the yaw's.
    command = "tau_diff" if name.startswith("K_psi") else "tau_sum"
    unit = gain_unit(name, "N.m")
    return Variable.parameter(
        name,
        0.0,
        unit,
        f"State-feedback gain [{unit}]: {command} = -(... + {name} "
        f"{gain_error(name, REFERENCES)} + ...); the default is the build's LQR design",
    )


def command_outputs(
    prefix: str, unit: str, describe: Callable[[str, str], str], limit: str
) -> tuple[Variable, ...]:
    """A controller's outputs: its commands ``prefix_L``, ``prefix_R`` (``describe(name,
    "left")``), held between samples, and ``saturated``, whether the last was cut to ``limit``."""
    return (
        *(
            Variable.output(f"{prefix}_{s}", unit, describe(f"{prefix}_{s}", w), discrete=True)
            for s, w in SIDES
        ),
        Variable.output(
            "saturated", None, f"True when the last command was limited by {limit}", type="Boolean"
        ),
    )


def _measured(name: str) -> Variable:
    plant = BY_NAME[name]
    return Variable.fed_by(
        plant, f"Measured {name}, from the plant output of that name: {plant.description}"
    )


CONTROLLER_VARIABLES: tuple[Variable, ...] = (
    Variable.parameter(
        "tau_max",
        DEFAULT_TAU_MAX,
        "N.m",
        "Torque limit of each wheel (> 0): the commands are saturated to +-tau_max; the yaw "
        "part yields first, so balance keeps the torque it needs",
        min=0.0,
        min_exclusive=True,
    ),
    Variable.parameter(
        "track_speed",
        False,
        None,
        "false: track the position x_ref (with v_ref as its rate, 0 for a set point); "
        "true: track the speed v_ref, x and x_ref are ignored (use a speed design, K_x = 0)",
        type="Boolean",
    ),
    *(_gain(name) for name in GAINS),
    *(_measured(name) for name in MEASURED),
    Variable.input(
        "x_ref", "m", "Position reference along the heading (used when track_speed is false)"
    ),
    Variable.input(
        "v_ref",
        "m/s",
        "Forward speed reference: tracked when track_speed is true, else the rate of x_ref",
    ),
    Variable.input("psi_ref", "rad", "Yaw reference; > 0 is to the left"),
    *command_outputs(
        "tau",
        "N.m",
        lambda name, wheel: (
            f"Torque command for the {wheel} wheel (connect to the plant's "
            f"{name}), |{name}| <= tau_max; held over each communication step"
        ),
        "tau_max",
    ),
)

CONTROLLER_BY_NAME: dict[str, Variable] = {v.name: v for v in CONTROLLER_VARIABLES}
CONTROLLER_VALUE_REFERENCE: dict[str, int] = {v.name: i for i, v in enumerate(CONTROLLER_VARIABLES)}

"""The closed-loop scenario file format (the files of ``scenarios/closed_loop/``):
:class:`ClosedLoopScenario` and its loaders, which check a file before anything runs."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from twip_fmu.control.lqr import MODES, LqrDesign, Mode, Signal, Weights, design_lqr
from twip_fmu.io.files import problem_report, read_toml
from twip_fmu.io.schema import SCENARIO_KEYS, Key, Schema, parse_checked
from twip_fmu.model.controller_variables import CONTROLLER_BY_NAME, DEFAULT_TAU_MAX, REFERENCES
from twip_fmu.model.physics import Parameters
from twip_fmu.simulate.closed_loop import common
from twip_fmu.simulate.cosim import COLUMNS, DISTURBED, column_unit
from twip_fmu.simulate.scenario import SCENARIO_DIR

if TYPE_CHECKING:
    # Only for the annotation: motor_loop imports this package's common module, so this
    # package imports motor_loop only where it runs it.
    from twip_fmu.simulate.motor_loop import MotorLoopScenario

DEFAULT_OUT = Path("out") / "closed_loop"
CLOSED_LOOP_DIR = SCENARIO_DIR / "closed_loop"


# ---------------------------------------------------------------------------------------------
# Scenarios


class ClosedLoopScenarioError(ValueError):
    """A closed-loop scenario file is invalid; nothing has run."""


@dataclass(frozen=True)
class Panel:
    variables: tuple[str, ...]
    title: str = ""


_DEFAULT_PANELS = (
    Panel(("phi",), "Tilt"),
    Panel(("x", "x_ref"), "Position"),
    Panel(("tau_L", "tau_R"), "Wheel torques (controller)"),
    Panel(("psi", "psi_ref"), "Yaw"),
)


class RunArguments(TypedDict):
    """What a scenario gives every run of it, as the keyword arguments of ``cosim.drive``,
    ``ClosedLoop.run`` and ``LqrDesign.predict``: its time grid and its signals."""

    stop_time: float
    step: float
    references: dict[str, Signal]
    disturbance: dict[str, Signal]


@dataclass(frozen=True)
class ClosedLoopScenario(common.LoopScenario):
    mode: Mode = "position"
    tau_max: float = DEFAULT_TAU_MAX
    weights: Weights = field(default_factory=Weights)
    references: Mapping[str, Any] = field(default_factory=dict)
    disturbance: Mapping[str, Any] = field(default_factory=dict)
    plots: tuple[Panel, ...] = _DEFAULT_PANELS
    settle_from: float = 0.0
    note: str | None = None
    source: Path | None = None
    #: The title as written, with its ``{name}`` fields (``title`` has the file's own values).
    title_template: str | None = None
    #: What ``ssv.read_parameter_file`` warned about ``parameter_file``.
    parameter_warnings: tuple[str, ...] = ()

    def lqr_design(self, parameters: Parameters) -> LqrDesign:
        """The LQR design of this scenario's mode, weights and torque limit for ``parameters``
        (the robot of a run)."""
        return design_lqr(parameters, mode=self.mode, weights=self.weights, tau_max=self.tau_max)

    def reference_functions(self) -> dict[str, Signal]:
        return {n: s.value_at for n, s in self.references.items()}

    def disturbance_functions(self) -> dict[str, Signal]:
        return {n: s.value_at for n, s in self.disturbance.items()}

    def run_arguments(self) -> RunArguments:
        """This scenario's part of the keyword arguments of each of its runs."""
        return RunArguments(
            stop_time=self.stop_time,
            step=self.step,
            references=self.reference_functions(),
            disturbance=self.disturbance_functions(),
        )


#: The closed-loop file's keys (the torque plant's; the motor FMU's are ``motor_loop.SCHEMA``).
SCHEMA = Schema(
    (
        *SCENARIO_KEYS,
        Key("plant", "string", 'the plant: "torque" (this format) or "motor"', default="torque"),
        Key(
            "controller",
            "table",
            "the LQR design",
            default={},
            keys=Schema(
                (
                    Key(
                        "mode", "string", f"what it tracks: {', '.join(MODES)}", default="position"
                    ),
                    Key(
                        "tau_max",
                        "number",
                        "torque limit of each wheel [N.m]",
                        default=DEFAULT_TAU_MAX,
                    ),
                    common.weights_key(Weights),
                )
            ),
        ),
        *common.loop_keys(REFERENCES, DISTURBED),
    )
)
WHAT = "closed-loop scenario"


def closed_loop_files(folder: Path = CLOSED_LOOP_DIR) -> list[Path]:
    return sorted(folder.glob("*.toml"))


def load_closed_loop(path: Path | str) -> ClosedLoopScenario:
    """Read and check a closed-loop scenario; raises ``ClosedLoopScenarioError`` naming every
    problem (or ``ssv.SsvError`` for its parameter file)."""
    path = Path(path)
    data = read_toml(path, ClosedLoopScenarioError, WHAT)
    if data.get("plant", "torque") != "torque":
        raise ClosedLoopScenarioError(
            f"{path}: plant = {data.get('plant')!r}: not a closed loop of the torque plant; "
            'load_any_closed_loop reads every plant (valid here: plant = "torque" or none)'
        )
    return parse_checked(data, path, SCHEMA, _parse, ClosedLoopScenarioError, WHAT)


def load_any_closed_loop(path: Path | str) -> ClosedLoopScenario | MotorLoopScenario:
    """A closed-loop scenario of either plant, by its ``plant`` key: ``"torque"`` (the default:
    ``load_closed_loop``) or ``"motor"`` (the motor FMU balanced from its sensors,
    ``twip_fmu.simulate.motor_loop``); raises ``ClosedLoopScenarioError`` naming every problem."""
    from twip_fmu.simulate import motor_loop

    path = Path(path)
    data = read_toml(path, ClosedLoopScenarioError, WHAT)
    plant = data.get("plant", "torque")
    if plant not in motor_loop.PLANTS:
        raise ClosedLoopScenarioError(
            problem_report(
                path,
                f"invalid {WHAT}",
                [f"plant = {plant!r}; valid: {', '.join(repr(p) for p in motor_loop.PLANTS)}"],
            )
        )
    if plant == "torque":
        return load_closed_loop(path)
    return parse_checked(
        data,
        path,
        motor_loop.SCHEMA,
        motor_loop.parse_motor_scenario,
        ClosedLoopScenarioError,
        WHAT,
    )


def _parse(data: dict[str, Any], path: Path, problems: list[str]) -> ClosedLoopScenario:
    """The scenario of ``data``, the values :data:`SCHEMA` checked."""
    from twip_fmu.model.variables import VARIABLES

    loop, warnings = common.parse_loop_fields(data, path, VARIABLES, "the plant", problems)
    controller = data["controller"]
    mode = controller["mode"]
    if mode not in MODES:
        raise ValueError(f"[controller] mode = {mode!r}; valid: {', '.join(MODES)}")
    tau_max = controller["tau_max"]
    if (why := CONTROLLER_BY_NAME["tau_max"].check(tau_max)) is not None:
        problems.append(f"[controller]: {why}")
    weights = Weights(**controller["weights"])

    signals = common.parse_loop_signals(data, REFERENCES, DISTURBED, loop, problems)
    panels = common.parse_panels(data["plot"], ("time", *COLUMNS), COLUMNS, column_unit, Panel)
    return ClosedLoopScenario(
        **loop,
        **signals,
        title_template=data["title"],
        parameter_warnings=warnings,
        mode=mode,
        tau_max=tau_max,
        weights=weights,
        plots=panels or _DEFAULT_PANELS,
        settle_from=data["summary"]["settle_from"],
        note=common.note_of(data),
        source=path,
    )

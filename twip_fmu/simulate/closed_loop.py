"""Closed-loop scenarios: the files of scenarios/closed_loop/, their runs through the co-simulation
master (twip_fmu.simulate.cosim), summaries, figures, and the commands ``twip-fmu closed-loop``
and ``twip-fmu recovery-limit``."""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.control.lqr import (
    MODES,
    PHI_SETTLED,
    LqrDesign,
    Mode,
    Signal,
    Weights,
    design_lqr,
    settling_time,
)
from twip_fmu.model.controller_variables import (
    COMMANDS,
    CONTROLLER_BY_NAME,
    DEFAULT_TAU_MAX,
    MEASURED,
    REFERENCES,
)
from twip_fmu.simulate.cosim import (
    _FMI2_ERROR,
    COLUMNS,
    DEFAULT_CONTROLLER,
    DEFAULT_PLANT,
    DISTURBED,
    ClosedLoop,
    CosimError,
    CosimResult,
    column_unit,
    largest_recoverable_tilt,
)
from twip_fmu.simulate.timegrid import TIME_TOL, grid_steps

DEFAULT_OUT = Path("out") / "closed_loop"
CLOSED_LOOP_DIR = Path(__file__).resolve().parents[2] / "scenarios" / "closed_loop"


#: Columns held over each communication step (drawn as steps).
_HELD = (*REFERENCES, *COMMANDS, "saturated", "d_tau_L", "d_tau_R")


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


@dataclass(frozen=True)
class ClosedLoopScenario:
    name: str
    title: str
    stop_time: float
    step: float
    start: Mapping[str, float] = field(default_factory=dict)
    parameter_file: Path | None = None
    parameters: Mapping[str, float] = field(default_factory=dict)
    mode: Mode = "position"
    tau_max: float = DEFAULT_TAU_MAX
    weights: Weights = field(default_factory=Weights)
    references: Mapping[str, Any] = field(default_factory=dict)
    disturbance: Mapping[str, Any] = field(default_factory=dict)
    plots: tuple[Panel, ...] = _DEFAULT_PANELS
    settle_from: float = 0.0
    note: str | None = None
    source: Path | None = None

    def plant_starts(self) -> dict[str, float]:
        return {**self.parameters, **self.start}

    def reference_functions(self) -> dict[str, Signal]:
        return {n: s.value_at for n, s in self.references.items()}

    def disturbance_functions(self) -> dict[str, Signal]:
        return {n: s.value_at for n, s in self.disturbance.items()}


_TOP_KEYS = {"name", "title", "stop_time", "step", "parameters", "start", "controller",
             "references", "disturbance", "plot", "summary", "note"}


def closed_loop_files(folder: Path = CLOSED_LOOP_DIR) -> list[Path]:
    return sorted(folder.glob("*.toml"))


def load_closed_loop(path: Path | str) -> ClosedLoopScenario:
    """Read and check a closed-loop scenario; raises ``ClosedLoopScenarioError`` naming every
    problem (or ``ssv.SsvError`` for its parameter file)."""
    from twip_fmu.io.files import problem_report, read_toml
    from twip_fmu.io.ssv import SsvError

    path = Path(path)
    data = read_toml(path, ClosedLoopScenarioError, "closed-loop scenario")
    problems: list[str] = []
    try:
        scenario = _parse(data, path, problems)
    except SsvError:
        raise
    except (TypeError, ValueError, KeyError) as error:
        problems.append(error.args[0] if isinstance(error, KeyError) else str(error))
        scenario = None
    if problems or scenario is None:
        raise ClosedLoopScenarioError(problem_report(path, "invalid closed-loop scenario",
                                                     problems))
    return scenario


def _table(data: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"[{key}] must be a table")
    return value


def _parse(data: dict[str, Any], path: Path, problems: list[str]) -> ClosedLoopScenario:
    from twip_fmu.io.files import check_keys, check_name, finite_number, list_of
    from twip_fmu.io.ssv import SETTABLE, read_ssv
    from twip_fmu.simulate.signals import parse_signal

    check_keys(data, sorted(_TOP_KEYS), "scenario")
    for key in ("title", "stop_time", "step"):
        if key not in data:
            raise ValueError(f"missing required key {key!r}")
    name = check_name(data.get("name", path.stem))
    if not isinstance(data["title"], str):
        raise ValueError("title must be a string")
    stop_time = finite_number(data["stop_time"], "stop_time")
    step = finite_number(data["step"], "step")
    grid_steps(stop_time, step)

    starts: dict[str, float] = {}
    for key, value in _table(data, "start").items():
        var = SETTABLE.get(key)
        if var is None or var.causality == "input":
            problems.append(f"[start]: {key!r} is not a parameter or state of the plant")
            continue
        starts[key] = finite_number(value, f"[start] {key}")
        if (why := var.check(starts[key])) is not None:
            problems.append(f"[start]: {why}")

    parameter_file, parameters = None, {}
    if "parameters" in data:
        if not isinstance(data["parameters"], str):
            raise ValueError("parameters must be the path of a .ssv file")
        parameter_file = (path.parent / data["parameters"]).resolve()
        parameters = read_ssv(parameter_file)

    controller = _table(data, "controller")
    check_keys(controller, ("mode", "tau_max", "weights"), "[controller]")
    mode = controller.get("mode", "position")
    if mode not in MODES:
        raise ValueError(f"[controller] mode = {mode!r}; valid: {', '.join(MODES)}")
    tau_max = finite_number(controller.get("tau_max", DEFAULT_TAU_MAX), "[controller] tau_max")
    if (why := CONTROLLER_BY_NAME["tau_max"].check(tau_max)) is not None:
        problems.append(f"[controller]: {why}")
    weight_table = controller.get("weights", {})
    if not isinstance(weight_table, dict):
        raise ValueError("[controller] weights must be a table")
    check_keys(weight_table, [f.name for f in fields(Weights)], "[controller] weights")
    weights = Weights(**{k: finite_number(v, f"[controller] weights {k}")
                         for k, v in weight_table.items()})

    def signals(key: str, names: Sequence[str]) -> dict[str, Any]:
        table = _table(data, key)
        check_keys(table, names, f"[{key}]")
        parsed: dict[str, Any] = {}
        for sig_name, spec in table.items():
            where = f"[{key}] {sig_name}"
            signal = parse_signal(spec, where, stop_time)
            for t in signal.events():
                # The master samples signals at the communication points only.
                if abs(round(t / step) * step - t) > TIME_TOL * max(1.0, abs(t)):
                    problems.append(f"{where}: the jump at t = {t} is not a communication "
                                    f"point (a multiple of step = {step})")
            parsed[sig_name] = signal
        return parsed

    references = signals("references", REFERENCES)
    disturbance = signals("disturbance", DISTURBED)
    plottable = ("time", *COLUMNS)
    panels = []
    for i, spec in enumerate(list_of(data, "plot"), start=1):
        if not isinstance(spec, dict):
            raise ValueError(f"[[plot]] {i} must be a table")
        check_keys(spec, ("variables", "title"), f"[[plot]] {i}")
        variables = spec.get("variables")
        if not isinstance(variables, list) or not variables or \
                any(v not in plottable for v in variables):
            raise ValueError(f"[[plot]] {i}: variables must be a list of {', '.join(COLUMNS)}")
        if len({column_unit(v) for v in variables}) > 1:
            raise ValueError(f"[[plot]] {i}: one panel, one unit; {variables} differ")
        panels.append(Panel(tuple(variables), str(spec.get("title", ""))))
    summary = _table(data, "summary")
    check_keys(summary, ("settle_from",), "[summary]")
    settle_from = finite_number(summary.get("settle_from", 0.0), "[summary] settle_from")
    note = data.get("note")
    if note is not None and not isinstance(note, str):
        raise ValueError("note must be a string")
    return ClosedLoopScenario(
        name=name, title=data["title"], stop_time=stop_time, step=step, start=starts,
        parameter_file=parameter_file, parameters=parameters, mode=mode, tau_max=tau_max,
        weights=weights, references=references, disturbance=disturbance,
        plots=tuple(panels) or _DEFAULT_PANELS, settle_from=settle_from,
        note=" ".join(note.split()) if note else None, source=path,
    )


@dataclass(frozen=True)
class ClosedLoopResult:
    scenario: ClosedLoopScenario
    design: LqrDesign
    run: CosimResult
    #: The design's linear prediction of the same scenario (``LqrDesign.predict``).
    prediction: np.ndarray
    csv: Path
    png: Path

    @property
    def result(self) -> np.ndarray:
        return self.run.result

    def settling_time(self) -> float | None:
        r = self.result
        if np.any(r["fallen"]):
            return None
        return settling_time(r["time"], r["phi"], start=self.scenario.settle_from)

    def predicted_settling_time(self) -> float | None:
        p = self.prediction
        return settling_time(p["time"], p["phi"], start=self.scenario.settle_from)

    def peak(self, name: str) -> tuple[float, float]:
        """``(time, value)`` of the largest ``|name|``."""
        values = self.result[name]
        i = int(np.argmax(np.abs(values)))
        return float(self.result["time"][i]), float(values[i])

    def peak_torque(self) -> tuple[float, float]:
        """``(time, value)`` of the largest controller torque on either wheel."""
        left, right = self.peak("tau_L"), self.peak("tau_R")
        return left if abs(left[1]) >= abs(right[1]) else right

    def final_errors(self) -> dict[str, float]:
        """At the stop time: ``x - x_ref`` (position mode) or ``x`` against the path of
        ``v_ref``, ``x_dot - v_ref`` (speed mode), and ``psi - psi_ref``."""
        r, last = self.result, self.result[-1]
        errors: dict[str, float] = {}
        if self.scenario.mode == "position":
            errors["x - x_ref"] = float(last["x"] - last["x_ref"])
        else:
            # The path a robot that followed v_ref exactly would have taken from x0.
            path = float(r["x"][0] + np.sum(r["v_ref"][:-1]) * self.scenario.step)
            errors["x - (x0 + integral of v_ref)"] = float(last["x"]) - path
            errors["x_dot - v_ref"] = float(last["x_dot"] - last["v_ref"])
        errors["psi - psi_ref"] = float(last["psi"] - last["psi_ref"])
        return errors

    def summary(self) -> str:
        s, d = self.scenario, self.design
        t_s, t_p = self.settling_time(), self.predicted_settling_time()
        since = f" after t = {s.settle_from:g} s" if s.settle_from else ""
        t_tilt, tilt = self.peak("phi")
        t_tau, tau = self.peak_torque()
        fall = self.run.fall_time
        lines = [
            f"{s.name}: {s.title}",
            f"  controller: LQR, {s.mode} tracking, tau_max = {s.tau_max:g} N.m; gains "
            + ", ".join(f"{k} = {v:.4g}" for k, v in d.gains.items()),
            f"  fallen at t = {fall:.3f} s" if fall is not None else "  did not fall",
            f"  settling time (|phi| < {PHI_SETTLED:g} rad){since}: "
            + ("not settled" if t_s is None else f"{t_s:.3f} s")
            + "; linear prediction: " + ("not settled" if t_p is None else f"{t_p:.3f} s"),
            f"  peak tilt: {tilt:+.4f} rad at t = {t_tilt:.3f} s; peak torque: {tau:+.3f} N.m at "
            f"t = {t_tau:.3f} s ({100 * np.mean(self.result['saturated']):.1f} % of the steps "
            "saturated)",
            f"  at t = {float(self.result['time'][-1]):g} s: " + ", ".join(
                f"{k} = {v:+.3e}" for k, v in self.final_errors().items()),
        ]
        if s.note:
            lines.append(f"  note: {s.note}")
        lines.append(f"  wrote {self.csv} and {self.png}")
        return "\n".join(lines)


def run_closed_loop(scenario: ClosedLoopScenario, *, plant: Path | str = DEFAULT_PLANT,
                    controller: Path | str = DEFAULT_CONTROLLER,
                    out_dir: Path | str = DEFAULT_OUT, show: bool = False) -> ClosedLoopResult:
    """Design the LQR for the scenario's plant, co-simulate, predict, write CSV and PNG.

    The output folder is checked before anything runs (``scenario.OutputError``), and the two
    files are written atomically. A run the FMUs cannot compute, or a design or prediction that
    fails on extreme values, raises :class:`CosimError` naming the scenario's most extreme
    values; nothing is written then.
    """
    from fmpy.util import write_csv

    from twip_fmu.io.files import atomic_outputs, check_outputs, extreme_values

    out = Path(out_dir)
    check_outputs(out, [scenario.name])

    def extremes() -> str:
        return ", ".join(extreme_values(_given_values(scenario)))

    with ClosedLoop(plant, controller) as loop:
        try:
            design = design_lqr(loop.plant_parameters(scenario.plant_starts()),
                                mode=scenario.mode, weights=scenario.weights,
                                tau_max=scenario.tau_max)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as error:
            raise CosimError(f"no LQR design for this scenario ({error}); its most extreme "
                             f"values: {extremes()}") from None
        try:
            run = loop.run(
                stop_time=scenario.stop_time, step=scenario.step,
                plant_starts=scenario.plant_starts(),
                controller_starts=design.fmu_start_values(),
                references=scenario.reference_functions(),
                disturbance=scenario.disturbance_functions(),
            )
        except CosimError as error:
            raise CosimError(f"{error}; the scenario's most extreme values: "
                             f"{extremes()}") from None
    errors = [f"{fmu}: {text}" for fmu, status, text in run.messages if status >= _FMI2_ERROR]
    if errors or not all(np.all(np.isfinite(run.result[c])) for c in run.result.dtype.names):
        raise CosimError("the FMUs could not compute the run: "
                         + (" | ".join(errors) or "non-finite results without an error status")
                         + f"; the scenario's most extreme values: "
                         f"{extremes()}")
    initial = {n: float(run.result[n][0]) for n in MEASURED}
    try:
        prediction = design.predict(step=scenario.step, stop_time=scenario.stop_time,
                                    initial=initial, references=scenario.reference_functions(),
                                    disturbance=scenario.disturbance_functions())
    except (ArithmeticError, ValueError) as error:
        raise CosimError(f"the linear prediction failed ({error}); the scenario's most "
                         f"extreme values: {extremes()}") from None
    csv, png = out / f"{scenario.name}.csv", out / f"{scenario.name}.png"
    outcome = ClosedLoopResult(scenario, design, run, prediction, csv, png)
    with atomic_outputs(csv, png) as (csv_part, png_part):
        write_csv(csv_part, run.result)
        _plot(outcome, show, png_part)
    return outcome


def _given_values(scenario: ClosedLoopScenario) -> dict[str, float]:
    """The scenario's start values, torque limit, weights and the peaks of its signals, by the
    name a reader finds in the file."""
    values: dict[str, float] = {f"[start] {k}": v for k, v in scenario.plant_starts().items()}
    values["[controller] tau_max"] = scenario.tau_max
    for f in fields(Weights):
        values[f"[controller] weights {f.name}"] = float(getattr(scenario.weights, f.name))
    grid = np.arange(grid_steps(scenario.stop_time, scenario.step) + 1) * scenario.step
    for key, signals in (("references", scenario.references),
                         ("disturbance", scenario.disturbance)):
        for name, signal in signals.items():
            values[f"[{key}] {name}"] = max(abs(signal.value_at(float(t))) for t in grid)
    return values


def _plot(r: ClosedLoopResult, show: bool, target: Path) -> None:
    """Draw the result's figure into the PNG file ``target`` (``r.png`` once complete)."""
    from matplotlib.figure import Figure

    s = r.scenario
    size = (8.0, 1.0 + 2.2 * len(s.plots))
    if show:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=size, layout="constrained")
    else:
        fig = Figure(figsize=size, layout="constrained")  # no pyplot: no window, no registry
    axes = fig.subplots(len(s.plots), 1, sharex=True, squeeze=False)[:, 0]
    t, tp = r.result["time"], r.prediction["time"]
    t_s = r.settling_time()
    for ax, panel in zip(axes, s.plots, strict=True):
        for name in panel.variables:
            # References and disturbances are the master's own signals, not FMU outputs.
            own = name in (*REFERENCES, "d_tau_L", "d_tau_R")
            ax.plot(t, r.result[name], label=name if own else f"{name} (FMUs)",
                    drawstyle="steps-post" if name in _HELD else "default")
            # The prediction's references and disturbances are the same signals: not drawn.
            if name in (*MEASURED, *COMMANDS, "saturated"):
                ax.plot(tp, r.prediction[name], "--", linewidth=0.9,
                        label=f"{name} (linear prediction)")
        if "phi" in panel.variables:
            for sign in (-1, 1):
                ax.axhline(sign * PHI_SETTLED, color="grey", linewidth=0.6, linestyle=":")
            if t_s is not None:
                ax.axvline(s.settle_from + t_s, color="grey", linestyle="--", linewidth=0.8,
                           label=f"settled, {t_s:.3f} s")
        if any(n in ("tau_L", "tau_R") for n in panel.variables):
            for sign in (-1, 1):
                ax.axhline(sign * s.tau_max, color="tab:red", linewidth=0.6, linestyle=":")
        u = column_unit(panel.variables[0])
        ax.set_ylabel(", ".join(panel.variables) + (f" [{u}]" if u else ""))
        if panel.title:
            ax.set_title(panel.title, fontsize="medium")
        if r.run.fall_time is not None:
            ax.axvline(r.run.fall_time, color="black", linestyle=":", linewidth=1)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(s.title, fontsize="medium")
    fig.savefig(target, dpi=110, format="png")
    if show:
        import matplotlib.pyplot as plt

        plt.show()


# ---------------------------------------------------------------------------------------------
# Command line: ``twip-fmu closed-loop`` and ``twip-fmu recovery-limit``


def add_parser(subparsers: Any) -> None:
    """Register ``closed-loop SCENARIO... [--plant] [--controller] [--out] [--show]`` and
    ``recovery-limit [--plant] [--controller] [--tau-max] [--step] [--horizon]``."""
    closed = subparsers.add_parser(
        "closed-loop", help="co-simulate plant and LQR controller FMUs on scenarios",
        description="Run closed-loop scenario files (or every *.toml of a folder) with the plant "
                    "and controller FMUs; write CSV and PNG, print a summary.",
    )
    closed.add_argument("scenarios", type=Path, nargs="*", metavar="SCENARIO",
                        help=f"scenario files or folders (default {CLOSED_LOOP_DIR})")
    _fmu_options(closed)
    closed.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"folder for the CSV and PNG files (default {DEFAULT_OUT}/)")
    closed.add_argument("--show", action="store_true", help="also open the plots in a window")
    closed.set_defaults(run=run)

    limit = subparsers.add_parser(
        "recovery-limit", help="largest initial tilt the LQR design recovers from",
        description="Bisect, with the co-simulation, the largest initial tilt (at rest) from "
                    "which the default LQR design and its torque limit bring the robot upright.",
    )
    _fmu_options(limit)
    limit.add_argument("--tau-max", type=float, default=DEFAULT_TAU_MAX, metavar="N.m",
                       help=f"torque limit of each wheel (default {DEFAULT_TAU_MAX:g})")
    limit.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    limit.add_argument("--horizon", type=float, default=8.0,
                       help="time allowed to settle [s] (default 8)")
    limit.set_defaults(run=run_recovery_limit)


def _fmu_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plant", type=Path, default=DEFAULT_PLANT,
                        help=f"plant FMU (default {DEFAULT_PLANT})")
    parser.add_argument("--controller", type=Path, default=DEFAULT_CONTROLLER,
                        help=f"controller FMU (default {DEFAULT_CONTROLLER})")


def _fail(message: str) -> int:
    from twip_fmu.io.console import fail

    return fail(message)


def _missing_fmu(args: argparse.Namespace) -> str | None:
    for path, command in ((args.plant, "build"), (args.controller, "build-controller")):
        if not path.is_file():
            return f"{path}: no such FMU; build it first with `twip-fmu {command} -o {path}`"
    return None


def run(args: argparse.Namespace) -> int:
    from twip_fmu.io.ssv import SsvError

    files: list[Path] = []
    for item in args.scenarios or [CLOSED_LOOP_DIR]:
        files += closed_loop_files(item) if item.is_dir() else [item]
    if not files:
        return _fail("no closed-loop scenario files (*.toml)")
    try:
        scenarios = [load_closed_loop(f) for f in files]  # all checked before the first run
    except (ClosedLoopScenarioError, SsvError) as error:
        return _fail(str(error))
    except OSError as error:
        return _fail(f"{error.filename}: {error.strerror}")
    if (why := _missing_fmu(args)) is not None:
        return _fail(why)
    from twip_fmu.io.files import OutputError, check_outputs

    try:
        check_outputs(args.out, [s.name for s in scenarios])
    except OutputError as error:
        return _fail(str(error))
    for scenario in scenarios:
        try:
            result = run_closed_loop(scenario, plant=args.plant, controller=args.controller,
                                     out_dir=args.out, show=args.show)
        except (CosimError, OutputError) as error:
            return _fail(f"{scenario.source}: {error}")
        except OSError as error:
            return _fail(f"{scenario.source}: {error.filename or args.out}: {error.strerror}")
        print(result.summary(), flush=True)
    return 0


def run_recovery_limit(args: argparse.Namespace) -> int:
    if (why := _missing_fmu(args)) is not None:
        return _fail(why)
    try:
        grid_steps(args.horizon, args.step)
    except ValueError as error:
        return _fail(f"--horizon and --step: {error}")
    with ClosedLoop(args.plant, args.controller) as loop:
        try:
            design = design_lqr(loop.plant_parameters(), tau_max=args.tau_max)
        except ValueError as error:
            return _fail(f"--tau-max: {error}")
        try:
            limit = largest_recoverable_tilt(loop, design, step=args.step, horizon=args.horizon)
        except (CosimError, ValueError) as error:
            return _fail(str(error))
    print(f"the default LQR design with tau_max = {args.tau_max:g} N.m recovers from "
          f"phi0 = {limit.recovers:.4f} rad ({math.degrees(limit.recovers):.2f} deg) and not "
          f"from {limit.fails:.4f} rad ({limit.runs} co-simulations, {args.horizon:g} s each)")
    return 0




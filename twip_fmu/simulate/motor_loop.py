"""The motor closed loop: the motor FMU ``TWIP_motor`` balanced by ``TWIP_motor_LQR`` from its
sensors, its scenarios (closed-loop files with ``plant = "motor"``), runs, summaries and figures.

The master connects the two FMUs by name, read from their model descriptions: every controller
input that is a plant output of the same name (the sensors ``gyro_y``, ``gyro_z``, ``acc_x``,
``acc_z``, ``enc_L``, ``enc_R``), every plant input that is a controller output (``v_L``,
``v_R``). At each communication point ``t_k = k h`` it reads both FMUs' outputs, records the row,
sets the plant's voltages to the controller's outputs and its disturbance inputs (``F_push``,
``tau_yaw``) to the scenario's signals at ``t_k``, the controller's sensor inputs to the plant's
sample at ``t_k`` and its references ``x_ref``, ``psi_ref``, and steps both from ``t_k``. The
communication step is the controller's sample time: the scenario's ``step`` (4 ms for the
NXTway-GS) is the one its LQR is designed for (``control.voltage_lqr``).

A motor scenario is a closed-loop file (``twip_fmu.simulate.closed_loop``'s format) with
``plant = "motor"``; its keys mean the same, with the motor FMU's names::

    plant = "motor"
    title = "..."
    stop_time = 6.0
    step = 0.004                              # [s] communication step = sample time
    parameters = "../params/nxtway_gs.ssv"    # read with the motor FMU's table
    [start]                                   # the motor FMU's parameters and states
    phi = 0.06
    gyro_noise = 0.01
    [controller]                              # all optional
    v_max = 8.0                               # [V] (default: the plant's V_max)
    weights = { phi = 25.0 }                  # fields of control.voltage_lqr.VoltageWeights
    estimator = { tilt_time = 1.0 }           # enc_cpr, tilt_time, speed_time, yaw_gyro
    [references]                              # x_ref, psi_ref
    [disturbance]                             # F_push, tau_yaw: the plant's inputs
    [[plot]]
    variables = ["phi", "phi_est"]
    [summary]
    settle_from = 0.0
    phi_band = 0.01                           # [rad] |phi| below this is settled

The controller's ``enc_cpr``, ``R`` and ``L`` are the plant's unless ``estimator`` sets them: the
controller knows its robot's geometry and encoders. The settling band is wider than the torque
loop's 0.002 rad: the 360-count encoders and the sensor noise keep a limit cycle of a few mrad.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.build.motor_controller import (
    DEFAULT_MOTOR_CONTROLLER_FMU as DEFAULT_MOTOR_CONTROLLER,
)
from twip_fmu.build.robot import DEFAULT_MOTOR_FMU as DEFAULT_MOTOR_PLANT
from twip_fmu.control.lqr import Signal
from twip_fmu.control.voltage_lqr import (
    VoltageLqrDesign,
    VoltageWeights,
    design_voltage_lqr,
    robot_parameters_from,
)
from twip_fmu.io.schema import SCENARIO_KEYS, Key, Schema
from twip_fmu.model.motor_controller_variables import (
    ESTIMATES,
    ESTIMATOR_PARAMETERS,
    MOTOR_CONTROLLER_BY_NAME,
    MOTOR_REFERENCES,
    VOLTAGES,
)
from twip_fmu.model.robot_variables import ROBOT_BY_NAME, ROBOT_INPUT_NAMES
from twip_fmu.simulate.closed_loop import common
from twip_fmu.simulate.cosim import fall_time_of, peak_of, settled_time_of
from twip_fmu.simulate.instance import FMI2_ERROR, Port, logged_errors
from twip_fmu.simulate.timegrid import grid_steps

#: The plant's disturbance inputs (its inputs other than the voltages).
MOTOR_DISTURBED = tuple(n for n in ROBOT_INPUT_NAMES if n not in VOLTAGES)
#: |phi| below this is "upright" for the motor loop's settling time, by default [rad].
DEFAULT_PHI_BAND = 0.01
PLANT_RECORDED = (
    "x", "psi", "phi", "x_dot", "psi_dot", "phi_dot", "X", "Y", "i_L", "i_R",
    "v_app_L", "v_app_R", "P_el", "gyro_y", "gyro_z", "acc_x", "acc_z", "enc_L", "enc_R",
    "fallen",
)  # fmt: skip
CONTROLLER_RECORDED = (*VOLTAGES, "saturated", *ESTIMATES)
MOTOR_COLUMNS = (*MOTOR_REFERENCES, *MOTOR_DISTURBED, *CONTROLLER_RECORDED, *PLANT_RECORDED)


class MotorLoopError(RuntimeError):
    """An FMU refused a call or could not compute the run; the message has what it logged."""


def column_unit(name: str) -> str:
    var = MOTOR_CONTROLLER_BY_NAME.get(name) or ROBOT_BY_NAME.get(name)
    return (var.unit if var is not None else None) or ""


# ---------------------------------------------------------------------------------------------
# Scenarios


@dataclass(frozen=True)
class MotorPanel:
    variables: tuple[str, ...]
    title: str = ""


_DEFAULT_PANELS = (
    MotorPanel(("phi", "phi_est"), "Tilt: estimate beside the truth"),
    MotorPanel(("x", "x_est", "x_ref"), "Position"),
    MotorPanel(("v_L", "v_R"), "Voltage commands"),
)


@dataclass(frozen=True)
class MotorLoopScenario(common.LoopScenario):
    v_max: float | None = None
    weights: VoltageWeights = field(default_factory=VoltageWeights)
    estimator: Mapping[str, float] = field(default_factory=dict)
    references: Mapping[str, Any] = field(default_factory=dict)
    disturbance: Mapping[str, Any] = field(default_factory=dict)
    plots: tuple[MotorPanel, ...] = _DEFAULT_PANELS
    settle_from: float = 0.0
    phi_band: float = DEFAULT_PHI_BAND
    note: str | None = None
    source: Path | None = None


#: The keys of a closed-loop file with ``plant = "motor"`` (the rest as the torque plant's
#: closed loop, ``twip_fmu.simulate.closed_loop``).
SCHEMA = Schema(
    (
        *SCENARIO_KEYS,
        Key(
            "plant", "string", '"motor": the motor FMU balanced from its sensors', default="torque"
        ),
        Key(
            "controller",
            "table",
            "the voltage LQR and its estimator",
            default={},
            keys=Schema(
                (
                    Key("v_max", "number", "voltage limit [V]; default: the FMU's V_max"),
                    common.weights_key(VoltageWeights),
                    Key(
                        "estimator",
                        "table",
                        "the state estimator's parameters",
                        default={},
                        keys=Schema(
                            tuple(
                                Key(n, "number", MOTOR_CONTROLLER_BY_NAME[n].description)
                                for n in ESTIMATOR_PARAMETERS
                            )
                        ),
                    ),
                )
            ),
        ),
        *common.loop_keys(
            MOTOR_REFERENCES,
            MOTOR_DISTURBED,
            Key(
                "phi_band",
                "number",
                "a tilt [rad]: settled within +-phi_band",
                default=DEFAULT_PHI_BAND,
                above=0.0,
            ),
        ),
    )
)


def parse_motor_scenario(
    data: Mapping[str, Any], path: Path, problems: list[str]
) -> MotorLoopScenario:
    """The scenario of ``data`` (a closed-loop file with ``plant = "motor"``, the values
    :data:`SCHEMA` checked); problems that do not stop the parse are appended to ``problems``,
    others raise ``ValueError``."""
    from twip_fmu.model.robot_variables import ROBOT_VARIABLES

    loop, _ = common.parse_loop_fields(data, path, ROBOT_VARIABLES, "the motor FMU", problems)

    controller = data["controller"]
    v_max = controller.get("v_max")
    if v_max is not None and (why := MOTOR_CONTROLLER_BY_NAME["V_max"].check(v_max)) is not None:
        problems.append(f"[controller]: {why}")
    weights = VoltageWeights(**controller["weights"])
    estimator: dict[str, float] = dict(controller["estimator"])
    for key, value in estimator.items():
        if (why := MOTOR_CONTROLLER_BY_NAME[key].check(value)) is not None:
            problems.append(f"[controller] estimator: {why}")

    signals = common.parse_loop_signals(data, MOTOR_REFERENCES, MOTOR_DISTURBED, loop, problems)
    panels = common.parse_panels(
        data["plot"], MOTOR_COLUMNS, MOTOR_COLUMNS, column_unit, MotorPanel
    )
    summary = data["summary"]
    return MotorLoopScenario(
        **loop,
        **signals,
        v_max=v_max,
        weights=weights,
        estimator=estimator,
        plots=panels or _DEFAULT_PANELS,
        settle_from=summary["settle_from"],
        phi_band=summary["phi_band"],
        note=common.note_of(data),
        source=path,
    )


# ---------------------------------------------------------------------------------------------
# The master


class _Channel:
    """Values of some variables of one FMU, read and written grouped by type."""

    def __init__(self, port: Any, names: Sequence[str]) -> None:
        self.port, self.names = port, tuple(names)
        self.groups = [
            (kind, [port.vr[n] for n in names if port.types[n] == kind], [i for i, n in
             enumerate(names) if port.types[n] == kind])
            for kind in ("Real", "Integer", "Boolean")
        ]  # fmt: skip

    def read(self) -> list[float]:
        out = [0.0] * len(self.names)
        fmu = self.port.fmu
        getters = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}
        for kind, vrs, slots in self.groups:
            if vrs:
                for slot, value in zip(slots, getters[kind](vrs), strict=True):
                    out[slot] = float(value)
        return out

    def write(self, values: Sequence[float]) -> None:
        fmu = self.port.fmu
        setters = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean}
        casts: dict[str, Callable[[float], Any]] = {"Real": float, "Integer": int, "Boolean": bool}
        for kind, vrs, slots in self.groups:
            if vrs:
                setters[kind](vrs, [casts[kind](values[s]) for s in slots])


def connections(plant: Any, controller: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(sensed, commanded)``: the controller's inputs that are plant outputs, and the plant's
    inputs that are controller outputs, by equal names (model descriptions' order)."""

    def names(port: Any, causality: str) -> list[str]:
        return [v.name for v in port.md.modelVariables if v.causality == causality]

    plant_out, controller_out = set(names(plant, "output")), set(names(controller, "output"))
    sensed = tuple(n for n in names(controller, "input") if n in plant_out)
    commanded = tuple(n for n in names(plant, "input") if n in controller_out)
    return sensed, commanded


def drive_motor(
    plant: Port,
    controller: Port,
    *,
    stop_time: float,
    step: float,
    plant_starts: Mapping[str, float] | None = None,
    controller_starts: Mapping[str, float] | None = None,
    references: Mapping[str, Signal] | None = None,
    disturbance: Mapping[str, Signal] | None = None,
) -> np.ndarray:
    """Initialize two fresh instances (``simulate.instance.Port``s) and co-simulate them as the
    module docstring says; the table has ``time`` and ``MOTOR_COLUMNS``."""
    n = grid_steps(stop_time, step)
    refs = [(references or {}).get(r) for r in MOTOR_REFERENCES]
    dist = [(disturbance or {}).get(d) for d in MOTOR_DISTURBED]
    sensed, commanded = connections(plant, controller)
    out = np.zeros(n + 1, dtype=[("time", np.float64)] + [(c, np.float64) for c in MOTOR_COLUMNS])
    plant.start(plant_starts or {}, tolerance=plant.tolerance)
    plant.fmu.exitInitializationMode()
    controller.start(controller_starts or {})
    plant_out = _Channel(plant, (*PLANT_RECORDED, *sensed))
    plant_in = _Channel(plant, (*commanded, *MOTOR_DISTURBED))
    controller_out = _Channel(controller, (*CONTROLLER_RECORDED, *commanded))
    controller_in = _Channel(controller, (*sensed, *MOTOR_REFERENCES))
    n_rec = len(PLANT_RECORDED)

    def signal(f: Signal | None, t: float) -> float:
        return 0.0 if f is None else f(t)

    y = plant_out.read()
    controller_in.write([*y[n_rec:], *(signal(f, 0.0) for f in refs)])
    controller.fmu.exitInitializationMode()
    for k in range(n + 1):
        t = k * step
        y = plant_out.read()
        c = controller_out.read()
        r = [signal(f, t) for f in refs]
        d = [signal(f, t) for f in dist]
        out[k] = (t, *r, *d, *c[: len(CONTROLLER_RECORDED)], *y[:n_rec])
        if k == n:
            break
        plant_in.write([*c[len(CONTROLLER_RECORDED) :], *d])
        controller_in.write([*y[n_rec:], *r])
        plant.fmu.doStep(t, step)
        controller.fmu.doStep(t, step)
    return out


@dataclass(frozen=True)
class MotorLoopResult:
    scenario: MotorLoopScenario
    design: VoltageLqrDesign
    result: np.ndarray
    messages: tuple[tuple[str, int, str], ...]
    controller_starts: Mapping[str, float] = field(default_factory=dict)
    csv: Path | None = None
    png: Path | None = None

    @property
    def fall_time(self) -> float | None:
        return fall_time_of(self.result)

    def settling_time(self) -> float | None:
        """From ``settle_from``: ``|phi| < phi_band`` from then on (the true tilt)."""
        s = self.scenario
        return settled_time_of(self.result, s.settle_from, s.phi_band)

    def peak(self, name: str) -> tuple[float, float]:
        return peak_of(self.result, name)

    def peak_voltage(self) -> tuple[float, float]:
        """``(time, value)`` of the largest voltage command on either motor."""
        return peak_of(self.result, "v_L", "v_R")

    def saturated_fraction(self) -> float:
        return float(np.mean(self.result["saturated"]))

    def final_errors(self) -> dict[str, float]:
        last = self.result[-1]
        return {
            "x - x_ref": float(last["x"] - last["x_ref"]),
            "psi - psi_ref": float(last["psi"] - last["psi_ref"]),
        }

    def estimate_errors(self) -> dict[str, float]:
        """The largest ``|estimate - truth|`` from the settling time on (over the run if it did
        not settle). The estimate output at ``t_k + h`` is that of the sample at ``t_k``, so
        row ``k + 1``'s estimate is compared with row ``k``'s truth."""
        r = self.result
        t_s = self.settling_time()
        after = r["time"][:-1] >= self.scenario.settle_from + (t_s or 0.0) - 1e-12
        return {
            name: float(np.max(np.abs(r[f"{name}_est"][1:][after] - r[name][:-1][after])))
            for name in ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")
        }

    def summary(self) -> str:
        s = self.scenario
        t_s = self.settling_time()
        t_v, v = self.peak_voltage()
        t_phi, phi = self.peak("phi")
        bias = float(self.result["gyro_bias_est"][-1])
        true_bias = s.plant_starts().get("gyro_bias_y", 0.0)
        lines = [
            f"{s.name}: {s.title}",
            f"  controller: voltage LQR at {s.step:g} s, V_max = {self.design.v_max:g} V; gains "
            + ", ".join(f"{k} = {g:.4g}" for k, g in self.design.gains.items()),
            f"  fallen at t = {self.fall_time:.3f} s"
            if self.fall_time is not None
            else "  did not fall",
            f"  settling time (|phi| < {s.phi_band:g} rad)"
            + (f" after t = {s.settle_from:g} s" if s.settle_from else "")
            + ": "
            + ("not settled" if t_s is None else f"{t_s:.3f} s"),
            f"  peak tilt {phi:+.4f} rad at t = {t_phi:.3f} s; peak voltage {v:+.3f} V at "
            f"t = {t_v:.3f} s ({100 * self.saturated_fraction():.1f} % of the steps saturated)",
            f"  at t = {float(self.result['time'][-1]):g} s: "
            + ", ".join(f"{k} = {e:+.3e}" for k, e in self.final_errors().items()),
            "  largest estimate error after settling: "
            + ", ".join(f"{k} {e:.2e}" for k, e in self.estimate_errors().items()),
            f"  gyro bias: estimated {bias:+.4g} rad/s, true {true_bias:+.4g} rad/s",
        ]
        if s.note:
            lines.append(f"  note: {s.note}")
        if self.csv is not None and self.png is not None:
            lines.append(f"  wrote {self.csv} and {self.png}")
        return "\n".join(lines)


def design_for(scenario: MotorLoopScenario, plant_md: Any) -> VoltageLqrDesign:
    """The voltage LQR for the robot the plant FMU runs: its built start values, then the
    scenario's."""
    built = {
        v.name: float(v.start)
        for v in plant_md.modelVariables
        if v.causality == "parameter" and v.start is not None
    }
    params = robot_parameters_from({**built, **scenario.plant_starts()})
    return design_voltage_lqr(
        params, weights=scenario.weights, v_max=scenario.v_max, sample_time=scenario.step
    )


def controller_starts_for(
    scenario: MotorLoopScenario, design: VoltageLqrDesign, plant_md: Any
) -> dict[str, float]:
    """The design's start values with the plant's ``enc_cpr`` (the scenario's estimator over)."""
    cpr = next(float(v.start) for v in plant_md.modelVariables if v.name == "enc_cpr")
    cpr = float(scenario.plant_starts().get("enc_cpr", cpr))
    return design.fmu_start_values({"enc_cpr": cpr, **scenario.estimator})


def run_motor_loop(
    scenario: MotorLoopScenario,
    *,
    plant: Path | str = DEFAULT_MOTOR_PLANT,
    controller: Path | str = DEFAULT_MOTOR_CONTROLLER,
) -> MotorLoopResult:
    """Design, co-simulate; nothing written. ``MotorLoopError`` if an FMU refuses or the run
    cannot be computed."""
    import shutil
    import tempfile

    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException

    for p in (plant, controller):
        if not Path(p).is_file():
            raise MotorLoopError(
                f"{p}: no such FMU (build it with `twip-fmu build-motor` / "
                "`twip-fmu build-motor-controller`)"
            )
    messages: list[tuple[str, int, str]] = []
    tmp = Path(tempfile.mkdtemp(prefix="twip_motor_loop_"))
    try:
        unzipped = [extract(str(p), str(tmp / n)) for p, n in ((plant, "p"), (controller, "c"))]
        mds = [read_model_description(u) for u in unzipped]
        try:
            design = design_for(scenario, mds[0])
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as error:
            raise MotorLoopError(f"no voltage LQR design for this scenario: {error}") from None
        starts = controller_starts_for(scenario, design, mds[0])
        ports: list[Port] = []
        for label, u, md in zip(("plant", "controller"), unzipped, mds, strict=True):

            def log(status: int, text: str, label: str = label) -> None:
                messages.append((label, status, text))

            ports.append(Port.open(u, md, label, log))
        try:
            out = drive_motor(
                ports[0],
                ports[1],
                stop_time=scenario.stop_time,
                step=scenario.step,
                plant_starts=scenario.plant_starts(),
                controller_starts=starts,
                references={n: s.value_at for n, s in scenario.references.items()},
                disturbance={n: s.value_at for n, s in scenario.disturbance.items()},
            )
        except FMICallException as error:
            logged = logged_errors(messages, FMI2_ERROR)
            raise MotorLoopError(
                f"{error}; the FMUs logged: {' | '.join(logged) or 'nothing'}"
            ) from None
        finally:
            for port in ports:
                port.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    errors = logged_errors(messages, FMI2_ERROR)
    if errors:
        raise MotorLoopError("the FMUs could not compute the run: " + " | ".join(errors))
    return MotorLoopResult(scenario, design, out, tuple(messages), starts)


def run_motor_closed_loop(
    scenario: MotorLoopScenario,
    *,
    plant: Path | str = DEFAULT_MOTOR_PLANT,
    controller: Path | str = DEFAULT_MOTOR_CONTROLLER,
    out_dir: Path | str = Path("out") / "closed_loop",
    show: bool = False,
) -> MotorLoopResult:
    """``run_motor_loop``, then ``<out>/<name>.csv``, ``.png`` and ``.json`` (what it used),
    written atomically."""
    from dataclasses import replace

    from fmpy.util import write_csv

    from twip_fmu.io.files import atomic_outputs, check_outputs, write_json

    out = Path(out_dir)
    check_outputs(out, [scenario.name])
    r = run_motor_loop(scenario, plant=plant, controller=controller)
    csv, png, sidecar = (out / f"{scenario.name}{x}" for x in (".csv", ".png", ".json"))
    r = replace(r, csv=csv, png=png)
    record = {
        "scenario": scenario.name,
        "title": scenario.title,
        "plant": "motor",
        "source": None if scenario.source is None else str(scenario.source.resolve()),
        "parameter_file": None if scenario.parameter_file is None else str(scenario.parameter_file),
        "start": dict(scenario.plant_starts()),
        "design": r.design.to_dict(),
        "controller_start_values": dict(r.controller_starts),
        "references": {n: asdict(s) for n, s in scenario.references.items()},
        "disturbance": {n: asdict(s) for n, s in scenario.disturbance.items()},
        "csv": csv.name,
        "png": png.name,
    }
    with atomic_outputs(csv, png, sidecar) as (csv_part, png_part, json_part):
        write_csv(csv_part, r.result)
        plot_motor_loop(r, png_part, show=show)
        write_json(json_part, record)
    return r


def plot_motor_loop(r: MotorLoopResult, target: Path, *, show: bool = False) -> None:
    from twip_fmu.simulate.closed_loop.plot import (
        label_panel,
        limit_lines,
        new_figure,
        save_figure,
    )

    s = r.scenario
    fig = new_figure((8.0, 1.0 + 2.2 * len(s.plots)), show)
    axes = fig.subplots(len(s.plots), 1, sharex=True, squeeze=False)[:, 0]
    t = r.result["time"]
    held = (*VOLTAGES, "saturated", *MOTOR_REFERENCES, *MOTOR_DISTURBED, "enc_L", "enc_R")
    for ax, panel in zip(axes, s.plots, strict=True):
        for name in panel.variables:
            label = f"{name} (estimate)" if name.endswith("_est") else name
            ax.plot(
                t,
                r.result[name],
                label=label,
                drawstyle="steps-post" if name in held or name.endswith("_est") else "default",
                linewidth=0.9,
            )
        if "phi" in panel.variables:
            limit_lines(ax, s.phi_band, "grey", f"|phi| = {s.phi_band:g} rad (settled)")
        if set(VOLTAGES) & set(panel.variables):
            limit_lines(ax, r.design.v_max, "tab:red", f"V_max = {r.design.v_max:g} V")
        label_panel(ax, panel.variables, panel.title, column_unit(panel.variables[0]))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small", loc="best")
    axes[-1].set_xlabel("time [s]")
    save_figure(fig, s.title, target, show)


def is_motor_scenario(data: Mapping[str, Any]) -> bool:
    """Whether a closed-loop file's data names the motor plant (``plant = "motor"``)."""
    return data.get("plant") == "motor"


#: The values of the ``plant`` key of a closed-loop file.
PLANTS = ("torque", "motor")

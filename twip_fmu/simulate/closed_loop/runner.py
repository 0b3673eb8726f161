"""A closed-loop run through the co-simulation master (:mod:`twip_fmu.simulate.cosim`): the
LQR design, the run, its prediction, the result and its summary, and the JSON record."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.control.lqr import PHI_SETTLED, LqrDesign, Weights, settling_time
from twip_fmu.io.ssv import ParameterFile
from twip_fmu.model.controller_variables import MEASURED
from twip_fmu.simulate.closed_loop.format import (
    DEFAULT_OUT,
    ClosedLoopScenario,
    ClosedLoopScenarioError,
)
from twip_fmu.simulate.closed_loop.plot import _plot
from twip_fmu.simulate.cosim import (
    _FMI2_ERROR,
    DEFAULT_CONTROLLER,
    DEFAULT_PLANT,
    ClosedLoop,
    CosimError,
    CosimResult,
    peak_of,
    settled_time_of,
)
from twip_fmu.simulate.scenario import column_names, record_head, signal_record, values_record
from twip_fmu.simulate.timegrid import grid_steps


@dataclass(frozen=True)
class ClosedLoopResult:
    scenario: ClosedLoopScenario
    design: LqrDesign
    run: CosimResult
    #: The design's linear prediction of the same scenario (``LqrDesign.predict``).
    prediction: np.ndarray
    csv: Path
    png: Path
    #: The sidecar record of what the run used, and the plant values as in ``ScenarioResult``:
    #: every parameter and state, where each came from, the plant FMU's own values; notes.
    json: Path | None = None
    applied: Mapping[str, float] = field(default_factory=dict)
    sources: Mapping[str, str] = field(default_factory=dict)
    fmu_defaults: Mapping[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def result(self) -> np.ndarray:
        return self.run.result

    def settling_time(self) -> float | None:
        return settled_time_of(self.result, self.scenario.settle_from)

    def predicted_settling_time(self) -> float | None:
        p = self.prediction
        return settling_time(p["time"], p["phi"], start=self.scenario.settle_from)

    def peak(self, name: str) -> tuple[float, float]:
        """``(time, value)`` of the largest ``|name|``."""
        return peak_of(self.result, name)

    def peak_torque(self) -> tuple[float, float]:
        """``(time, value)`` of the largest controller torque on either wheel."""
        return peak_of(self.result, "tau_L", "tau_R")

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
        from twip_fmu.io.files import applied_lines

        lines = [
            f"{s.name}: {s.title}",
            *(applied_lines(self.applied, self.fmu_defaults) if self.applied else []),
            *(f"  {n}" for n in self.notes),
            f"  controller: LQR, {s.mode} tracking, tau_max = {s.tau_max:g} N.m; gains "
            + ", ".join(f"{k} = {v:.4g}" for k, v in d.gains.items()),
            f"  fallen at t = {fall:.3f} s" if fall is not None else "  did not fall",
            f"  settling time (|phi| < {PHI_SETTLED:g} rad){since}: "
            + ("not settled" if t_s is None else f"{t_s:.3f} s")
            + "; linear prediction: "
            + ("not settled" if t_p is None else f"{t_p:.3f} s"),
            f"  peak tilt: {tilt:+.4f} rad at t = {t_tilt:.3f} s; peak torque: {tau:+.3f} N.m at "
            f"t = {t_tau:.3f} s ({100 * np.mean(self.result['saturated']):.1f} % of the steps "
            "saturated)",
            f"  at t = {float(self.result['time'][-1]):g} s: "
            + ", ".join(f"{k} = {v:+.3e}" for k, v in self.final_errors().items()),
        ]
        if s.note:
            lines.append(f"  note: {s.note}")
        used = "" if self.json is None else f" (what the run used: {self.json})"
        lines.append(f"  wrote {self.csv} and {self.png}{used}")
        return "\n".join(lines)


def run_closed_loop(
    scenario: ClosedLoopScenario,
    *,
    plant: Path | str = DEFAULT_PLANT,
    controller: Path | str = DEFAULT_CONTROLLER,
    out_dir: Path | str = DEFAULT_OUT,
    show: bool = False,
    params: Mapping[str, float] | ParameterFile | None = None,
) -> ClosedLoopResult:
    """Design the LQR for the scenario's plant, co-simulate, predict, write CSV, PNG and the
    JSON record of what the run used (``<name>.json``).

    ``params`` (values, or a ``ssv.ParameterFile``) override the plant's start values last, as
    ``--params`` does; the LQR is designed for the robot they give. The output folder is checked
    before anything runs (``scenario.OutputError``), and the files are written atomically. A run
    the FMUs cannot compute, or a design or prediction that fails on extreme values, raises
    :class:`CosimError` naming the scenario's most extreme values; nothing is written then.
    """
    from fmpy.util import write_csv

    from twip_fmu.io.files import (
        atomic_outputs,
        check_outputs,
        extreme_values,
        file_notes,
        run_title,
        write_json,
    )
    from twip_fmu.io.ssv import SETTABLE

    params_file = params if isinstance(params, ParameterFile) else None
    overrides = {
        k: float(v)
        for k, v in (params.values if isinstance(params, ParameterFile) else params or {}).items()
    }
    problems = []
    for key, value in overrides.items():
        variable = SETTABLE.get(key)
        if variable is None or variable.causality == "input":
            problems.append(
                f"{key!r} is not a parameter or state of the plant (the controller "
                "sets the torques)"
            )
        elif (why := variable.check(value)) is not None:
            problems.append(why)
    if problems:
        raise ClosedLoopScenarioError("invalid params: " + "; ".join(problems))
    out = Path(out_dir)
    check_outputs(out, [scenario.name])
    own = scenario
    scenario = replace(scenario, start={**scenario.start, **overrides})  # --params last

    def extremes() -> str:
        return ", ".join(extreme_values(_given_values(scenario)))

    with ClosedLoop(plant, controller) as loop:
        names = [n for n, v in SETTABLE.items() if v.causality != "input"]
        fmu_defaults = {
            v.name: float(v.start) for v in loop.plant_md.modelVariables if v.name in names
        }
        identities = _identities(loop)
        try:
            design = scenario.lqr_design(loop.plant_parameters(scenario.plant_starts()))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as error:
            raise CosimError(
                f"no LQR design for this scenario ({error}); its most extreme values: {extremes()}"
            ) from None
        try:
            run = loop.run(
                plant_starts=scenario.plant_starts(),
                controller_starts=design.fmu_start_values(),
                **scenario.run_arguments(),
            )
        except CosimError as error:
            raise CosimError(f"{error}; the scenario's most extreme values: {extremes()}") from None
    errors = [f"{fmu}: {text}" for fmu, status, text in run.messages if status >= _FMI2_ERROR]
    if errors or not all(np.all(np.isfinite(run.result[c])) for c in column_names(run.result)):
        raise CosimError(
            "the FMUs could not compute the run: "
            + (" | ".join(errors) or "non-finite results without an error status")
            + f"; the scenario's most extreme values: "
            f"{extremes()}"
        )
    initial = {n: float(run.result[n][0]) for n in MEASURED}
    try:
        prediction = design.predict(initial=initial, **scenario.run_arguments())
    except (ArithmeticError, ValueError) as error:
        raise CosimError(
            f"the linear prediction failed ({error}); the scenario's most "
            f"extreme values: {extremes()}"
        ) from None
    csv, png = out / f"{scenario.name}.csv", out / f"{scenario.name}.png"
    sidecar = out / f"{scenario.name}.json"
    applied = {
        **fmu_defaults,
        **{k: v for k, v in scenario.plant_starts().items() if k in fmu_defaults},
    }
    sources = {
        n: "--params"
        if n in overrides
        else "[start]"
        if n in own.start
        else "parameters"
        if n in own.parameters
        else "FMU"
        for n in applied
    }
    notes = file_notes(own.name, own.source, own.parameter_file, own.parameter_warnings)
    if params_file is not None:
        notes += params_file.warning_lines()
    title = run_title(
        own.title_template or own.title, applied, {**fmu_defaults, **own.plant_starts()}, overrides
    )
    outcome = ClosedLoopResult(
        replace(scenario, title=title),
        design,
        run,
        prediction,
        csv,
        png,
        sidecar,
        applied,
        sources,
        fmu_defaults,
        tuple(notes),
    )
    record = _record(outcome, identities, params_file)
    with atomic_outputs(csv, png, sidecar) as (csv_part, png_part, json_part):
        write_csv(csv_part, run.result)
        _plot(outcome, show, png_part)
        write_json(json_part, record)
    return outcome


def _identities(loop: ClosedLoop) -> dict[str, Any]:
    from twip_fmu.io.files import fmu_identity

    return {
        "plant": fmu_identity(loop.paths[0], loop.plant_md),
        "controller": fmu_identity(loop.paths[1], loop.controller_md),
    }


def _record(
    r: ClosedLoopResult, fmus: Mapping[str, Any], params_file: ParameterFile | None
) -> dict[str, Any]:
    """What a closed-loop run used, as ``<name>.json`` records it beside the CSV: the plant's
    parameters and start values (unit, source, the FMU's own value), the controller's design and
    start values, the reference and disturbance signals, the parameter files, both FMUs."""
    from twip_fmu.model.variables import BY_NAME

    s = r.scenario
    return {
        **record_head(s, s.source, params_file, fmus=dict(fmus)),
        "values": values_record(r.applied, r.sources, r.fmu_defaults, BY_NAME),
        "controller": {
            "mode": s.mode,
            "tau_max": s.tau_max,
            "weights": asdict(s.weights),
            "gains": {k: float(v) for k, v in r.design.gains.items()},
            "start_values": {
                k: v if isinstance(v, bool) else float(v)
                for k, v in r.design.fmu_start_values().items()
            },
        },
        "references": {n: signal_record(x) for n, x in s.references.items()},
        "disturbance": {n: signal_record(x) for n, x in s.disturbance.items()},
        "notes": list(r.notes),
        "csv": r.csv.name,
        "png": r.png.name,
    }


def _given_values(scenario: ClosedLoopScenario) -> dict[str, float]:
    """The scenario's start values, torque limit, weights and the peaks of its signals, by the
    name a reader finds in the file."""
    values: dict[str, float] = {f"[start] {k}": v for k, v in scenario.plant_starts().items()}
    values["[controller] tau_max"] = scenario.tau_max
    for f in fields(Weights):
        values[f"[controller] weights {f.name}"] = float(getattr(scenario.weights, f.name))
    grid = np.arange(grid_steps(scenario.stop_time, scenario.step) + 1) * scenario.step
    for key, signals in (
        ("references", scenario.references),
        ("disturbance", scenario.disturbance),
    ):
        for name, signal in signals.items():
            values[f"[{key}] {name}"] = max(abs(signal.value_at(float(t))) for t in grid)
    return values

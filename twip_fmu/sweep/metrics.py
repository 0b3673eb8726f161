"""What one run of a sweep gives (RunOutput) and the metrics computed from it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from twip_fmu.control.lqr import PHI_SETTLED
from twip_fmu.model.variables import INPUT_NAMES, INPUTS, OUTPUTS
from twip_fmu.simulate.scenario import (
    FALL_LOG,
)

# ---------------------------------------------------------------------------------------------
# What one run gives, and the metrics over it


@dataclass(frozen=True)
class RunOutput:
    """One run: its result table and the plant's log.

    ``result`` has float columns ``time``, the applied inputs (``tau_L``, ``tau_R``) and the
    recorded outputs (``fallen`` as 0.0 / 1.0), one row per communication point, as the CSV of
    ``twip-fmu simulate`` has them. ``log`` is ``(status, message)`` per message the plant logged.
    A closed-loop run (:func:`closed_loop`) has the columns of ``cosim.COLUMNS`` instead, with
    ``tau_L``, ``tau_R`` the torques applied to the plant (the command plus the disturbance);
    ``settle_from`` is its scenario's start of the settling-time count.
    """

    result: np.ndarray
    log: tuple[tuple[int, str], ...] = ()
    settle_from: float = 0.0


@dataclass(frozen=True)
class Metric:
    """A number extracted from each run; NaN where it does not apply (no fall, no fall time)."""

    name: str
    unit: str
    description: str
    function: Callable[[RunOutput], float]
    #: The FMU outputs the function reads; they are recorded in each run.
    needs: tuple[str, ...] = ()
    #: A yes/no metric (1.0 or 0.0): summarised as a count and a rate, not a spread.
    yes_no: bool = False
    #: What an ok run without a value (NaN) means for this metric, as a reader says it.
    missing: str = "no value"

    def verdict(self, yes: bool) -> str:
        """How a yes or a no of a yes/no metric reads: "recovered", "not recovered"."""
        return self.name if yes else f"not {self.name}"


def _first_fallen(run: RunOutput) -> int | None:
    rows = np.flatnonzero(run.result["fallen"])
    return int(rows[0]) if len(rows) else None


def _fall_time(run: RunOutput) -> float:
    # The FMU locates the instant to ~1e-13 s and logs it; the first fallen row only bounds it
    # to a communication step.
    for _status, message in run.log:
        if (match := FALL_LOG.search(message)) is not None:
            return float(match.group(1))
    i = _first_fallen(run)
    return math.nan if i is None else float(run.result["time"][i])


def _distance_to_fall(run: RunOutput) -> float:
    i = _first_fallen(run)
    # The states freeze at the fall, so the first fallen row holds x at the fall itself.
    return math.nan if i is None else float(run.result["x"][i])


def _fallen(run: RunOutput) -> float:
    return float(run.result["fallen"][-1])


def _peak_torque(run: RunOutput) -> float:
    return float(max(np.max(np.abs(run.result[n])) for n in INPUT_NAMES))


def _peak(name: str, run: RunOutput) -> float:
    return float(np.max(np.abs(run.result[name])))


def _final(name: str, run: RunOutput) -> float:
    return float(run.result[name][-1])


def _settling_time(run: RunOutput) -> float:
    from twip_fmu.control.lqr import settling_time

    t = settling_time(run.result["time"], run.result["phi"], start=run.settle_from)
    return math.nan if t is None else t


def _recovered(run: RunOutput) -> float:
    return float(not np.any(run.result["fallen"]) and not math.isnan(_settling_time(run)))


def _saturation_time(run: RunOutput) -> float:
    # The command of row k is held over [t_k, t_k+1]; the last row's is never applied.
    held = np.diff(run.result["time"])
    return float(np.sum(held[run.result["saturated"][:-1] != 0.0]))


def _registry() -> dict[str, Metric]:
    metrics = [
        Metric(
            "fall_time",
            "s",
            "when the body reached the ground (the FMU's located instant); "
            "NaN: no fall before the stop time",
            _fall_time,
            ("fallen",),
            missing="no fall",
        ),
        Metric(
            "distance_to_fall",
            "m",
            "x at the fall; NaN: no fall",
            _distance_to_fall,
            ("fallen", "x"),
            missing="no fall",
        ),
        Metric(
            "fallen",
            "",
            "1 if the body lies on the ground at the stop time, else 0",
            _fallen,
            ("fallen",),
            yes_no=True,
        ),
        Metric("peak_torque", "N.m", "largest |tau_L| or |tau_R| applied", _peak_torque),
        Metric(
            "settling_time",
            "s",
            "time (from the scenario's settle_from) after which "
            f"|phi| < {PHI_SETTLED:g} rad at every later point; NaN: not settled by the "
            "stop time",
            _settling_time,
            ("phi",),
            missing="did not settle",
        ),
        Metric(
            "recovered",
            "",
            "1 if the body never fell and is settled upright (|phi| < "
            f"{PHI_SETTLED:g} rad, staying so) at the stop time, else 0",
            _recovered,
            ("fallen", "phi"),
            yes_no=True,
        ),
        Metric(
            "saturation_time",
            "s",
            "time the controller's command spent at its torque limit (closed loop)",
            _saturation_time,
            ("saturated",),
        ),
    ]
    # The families follow the variable table, so a variable added there is a metric here.
    for v in (*INPUTS, *OUTPUTS):
        if v.type != "Real":
            continue
        needs = (v.name,) if v.causality == "output" else ()
        metrics.append(
            Metric(
                f"peak_{v.name}", v.unit or "", f"largest |{v.name}|", partial(_peak, v.name), needs
            )
        )
        metrics.append(
            Metric(
                f"final_{v.name}",
                v.unit or "",
                f"{v.name} at the stop time",
                partial(_final, v.name),
                needs,
            )
        )
    return {m.name: m for m in metrics}


#: The metrics a spec can name.
METRICS: dict[str, Metric] = _registry()

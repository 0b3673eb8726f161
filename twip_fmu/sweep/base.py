"""What every part of the sweeps shares: the spec's error, the variables a sweep may vary, the
shipped specs' folder and the FMI statuses the runners read."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from twip_fmu.io.files import problem_report
from twip_fmu.io.ssv import MAX_REPORTED, SETTABLE
from twip_fmu.model.controller_variables import CONTROLLER_BY_NAME
from twip_fmu.model.variables import Variable
from twip_fmu.simulate.scenario import SCENARIO_DIR

SWEEP_DIR = SCENARIO_DIR / "sweeps"

#: Variables a sweep may vary or start: the parameters and the states.
SWEEPABLE: dict[str, Variable] = {n: v for n, v in SETTABLE.items() if v.causality != "input"}
#: And in a closed loop, the controller's settings that are not its design: its torque limit.
CONTROLLER_SWEEPABLE: dict[str, Variable] = {"tau_max": CONTROLLER_BY_NAME["tau_max"]}

#: fmi2Discard: the first status that means the FMU did not do what it was asked.
FMI2_DISCARD, FMI2_FATAL = 2, 4


class SweepError(ValueError):
    """A sweep spec (or a value given to the runner) is invalid; nothing has run. ``problems``
    lists every problem of a spec, one per entry (the message shows the first
    ``ssv.MAX_REPORTED`` and counts the rest)."""

    def __init__(self, message: str, problems: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.problems = tuple(problems)

    @classmethod
    def of(cls, path: Path, problems: Sequence[str]) -> SweepError:
        shown = list(problems[:MAX_REPORTED])
        if len(problems) > MAX_REPORTED:
            shown.append(f"... and {len(problems) - MAX_REPORTED} more")
        return cls(problem_report(path, "invalid sweep", shown), problems)

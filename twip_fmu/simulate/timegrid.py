"""The communication grid ``k * step`` that scenarios, closed loops and sweeps run on.

Shared by the three file formats so that they accept the same grids and refuse the rest in the
same words. The number of steps is capped because every runner keeps its result table in memory
(one row per communication point): a grid of more than ``MAX_STEPS`` points is refused before
anything runs, instead of exhausting the machine's memory.
"""

from __future__ import annotations

import math

#: Relative closeness under which two times are the same grid point (masters sum steps in their
#: own arithmetic).
TIME_TOL = 1e-9

#: The most communication steps one run may take: the result table of one run is then about
#: 200 MB at most (25 columns of float64).
MAX_STEPS = 1_000_000


def grid_steps(stop_time: float, step: float) -> int:
    """The number of steps of ``step`` from 0 to ``stop_time``; a ValueError naming both if
    ``stop_time`` is not a positive integer multiple of ``step`` or the grid is too long."""
    if not (math.isfinite(stop_time) and math.isfinite(step) and stop_time > 0 and step > 0):
        raise ValueError(
            f"stop_time = {stop_time!r} and step = {step!r} must both be finite and > 0"
        )
    ratio = stop_time / step
    if ratio > MAX_STEPS * (1.0 + TIME_TOL):
        raise ValueError(
            f"stop_time / step = {stop_time!r} / {step!r} = {ratio:.6g} communication steps; at "
            f"most {MAX_STEPS:,} are allowed (each run keeps its results in memory): use a "
            "larger step or a shorter stop_time"
        )
    steps = round(ratio)
    if steps < 1 or abs(steps * step - stop_time) > TIME_TOL * stop_time:
        # fmpy steps on k * step; a partial last step would need the grid to end off it.
        raise ValueError(
            f"stop_time = {stop_time} must be a positive integer multiple of step = {step}"
        )
    return steps

"""A runner for the Ctrl-C test of test_sweep_reliability.py, importable by the worker
processes of the `twip-fmu sweep` child it starts: runs 0 and 1 as usual, every later run
sleeps for a minute, so that the interruption lands while runs are in flight."""

from __future__ import annotations

import time
from collections.abc import Mapping

from twip_fmu.sweep.instances import FmuInstance
from twip_fmu.sweep.metrics import RunOutput
from twip_fmu.sweep.runs import RUNNERS, RunPlan, open_loop


def slow_after_two(plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]) -> RunOutput:
    if starts["m_B"] not in (10.0, 20.0):
        time.sleep(60.0)
    return open_loop(plant, plan, starts)


def install() -> None:
    """Make the spec's default runner the slow one, in the process that plans the sweep."""
    RUNNERS["open_loop"] = slow_after_two

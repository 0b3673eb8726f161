"""Closed-loop sweeps with the native controller FMU (``twip_fmu.build.native.controller``), in
this process (``sweep.run_cases``, the task one worker runs, each run under the plan's time
limit; no cluster): its instances are made, reset and refused through the same path as the
Python controller's."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from twip_fmu.sweep.execute import make_plan
from twip_fmu.sweep.runs import Case, RunRow, run_cases
from twip_fmu.sweep.spec import load_sweep

SWEEP = (
    Path(__file__).resolve().parent.parent / "scenarios" / "sweeps" / "recovery_monte_carlo.toml"
)


def _same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    return a.keys() == b.keys() and all(
        (math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k] for k in a
    )


def _rows(plant: Path, controller: Path, cases: list[Case]) -> list[RunRow]:
    plan = make_plan(load_sweep(SWEEP), plant, controller=controller)
    batch = run_cases(plan, cases)  # a run that hangs is a TimedOut row and ends the batch
    assert not batch.left, batch.rows[-1].error
    return list(batch.rows)


def test_native_controller_rows_equal_the_python_controllers(
    native_fmu: Path, controller_fmu: Path, native_controller: Path
) -> None:
    """The native controller computes the Python controller's commands bit for bit, so on the
    same plant every metric of every run is the same; the runs after the first reuse (reset)
    the instances, and a refused torque limit fails its run alone."""
    cases = load_sweep(SWEEP).cases()[:3]
    refused = Case(len(cases), {**cases[0].values, "tau_max": -1.0})
    cases = [cases[0], refused, *cases[1:]]
    python = _rows(native_fmu, controller_fmu, cases)
    native = _rows(native_fmu, native_controller, cases)
    for p, n in zip(python, native, strict=True):
        assert (n.run, n.status) == (p.run, p.status)
        if n.run == refused.run:
            assert n.status == "error"
            assert n.error.startswith("controller:") and "tau_max" in n.error
        else:
            assert n.status == "ok", n.error
            assert _same(n.metrics, p.metrics), (n.metrics, p.metrics)
    # Not all the same run: the drawn robots and leans differ, and so do their metrics.
    ok = [n for n in native if n.status == "ok"]
    assert len({n.metrics["peak_phi"] for n in ok}) == len(ok)


def test_native_sweep_runs_in_the_compiled_master_with_the_python_masters_rows(
    native_fmu: Path, native_controller: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With both FMUs native, the sweep's runs go through the compiled master
    (``twip_fmu.simulate.cmaster``), and give the rows the Python master gives."""
    from twip_fmu.simulate import cmaster

    cases = load_sweep(SWEEP).cases()[:3]
    compiled_runs = []
    run_loop = cmaster.run_loop

    def counted(*args: Any, **kwargs: Any) -> int:
        compiled_runs.append(kwargs["n"])
        return run_loop(*args, **kwargs)

    monkeypatch.setattr(cmaster, "run_loop", counted)
    compiled = _rows(native_fmu, native_controller, cases)
    assert compiled_runs == [5000] * len(cases)  # stop_time 5 s at 1 ms
    monkeypatch.setattr(
        cmaster, "compiled_master", lambda: cmaster.Compiled(None, "refused by the test")
    )
    python = _rows(native_fmu, native_controller, cases)
    assert len(compiled_runs) == len(cases)
    for p, c in zip(python, compiled, strict=True):
        assert (c.run, c.status) == (p.run, "ok"), c.error
        assert _same(c.metrics, p.metrics), (c.metrics, p.metrics)

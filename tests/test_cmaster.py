"""The compiled closed-loop master (``twip_fmu.simulate.cmaster``) against the Python master.

Both make the same FMI calls in the same order with the same arithmetic, so their tables must be
equal bit for bit (compared as bytes: NaN and signed zeros included), whatever the FMUs are;
``master="auto"`` takes the compiled one only for two native FMUs and says why it did not
otherwise; a failing call ends the run with the FMU's message through either master.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from twip_fmu.control.lqr import design_lqr
from twip_fmu.simulate import cmaster
from twip_fmu.simulate.cosim import ClosedLoop, CosimError, CosimResult, MasterChoice

MASTERS: tuple[MasterChoice, ...] = ("python", "compiled")


# Signals with jumps on the communication points, a smooth one, and a disturbance pulse.
REFERENCES = {
    "x_ref": lambda t: 0.2 * math.sin(3.0 * t),
    "psi_ref": lambda t: 1.2 if t >= 0.25 else 0.0,
}
DISTURBANCE = {"tau_R": lambda t: 6.0 if 0.5 <= t < 0.6 else 0.0}


def _both(loop: ClosedLoop, **run: Any) -> tuple[CosimResult, CosimResult]:
    """The run in the Python master and in the compiled one: the same table, to the bit."""
    python = loop.run(master="python", **run)
    compiled = loop.run(master="compiled", **run)
    assert (python.master.kind, compiled.master.kind) == ("python", "compiled")
    assert compiled.result.dtype == python.result.dtype
    assert compiled.result.tobytes() == python.result.tobytes()
    return python, compiled


def _gains(loop: ClosedLoop, **design: Any) -> dict[str, float | bool]:
    """The controller's start values of the LQR designed for the loop's plant."""
    return design_lqr(loop.plant_parameters(), **design).fmu_start_values()


def test_native_fmus_give_the_python_masters_table_bit_for_bit(native_loop: ClosedLoop) -> None:
    python, compiled = _both(
        native_loop,
        stop_time=1.5,
        plant_starts={"phi": 0.3},
        controller_starts=_gains(native_loop),
        references=REFERENCES,
        disturbance=DISTURBANCE,
    )
    assert len(compiled.result) == 1501
    # The run exercises what the table records: the step reference, the pulse, saturation.
    r = compiled.result
    assert r["psi_ref"][-1] == 1.2 and r["d_tau_R"].max() == 6.0 and r["saturated"].any()
    assert python.messages == compiled.messages


def test_a_fall_under_stop_on_fall_ends_both_tables_at_the_same_point(
    native_loop: ClosedLoop,
) -> None:
    python, compiled = _both(
        native_loop,
        stop_time=3.0,
        plant_starts={"phi": 0.1},
        controller_starts=_gains(native_loop, tau_max=0.5),
        stop_on_fall=True,
    )
    assert compiled.fall_time is not None and compiled.fall_time == python.fall_time
    assert len(compiled.result) < 3001 and compiled.result["fallen"][-1] == 1.0


def test_python_fmus_under_the_compiled_master_match_too(loop: ClosedLoop) -> None:
    """``master="compiled"`` drives pythonfmu FMUs as well (auto does not choose it for them)."""
    _both(loop, stop_time=0.2, plant_starts={"phi": 0.2}, references=REFERENCES)
    assert loop.run(stop_time=0.01).master.kind == "python"


def test_auto_takes_the_compiled_master_for_native_fmus_only(
    native_loop: ClosedLoop, native_fmu: Path, controller_fmu: Path
) -> None:
    chosen = native_loop.run(stop_time=0.01).master
    assert chosen.kind == "compiled" and "master-" in chosen.reason
    with ClosedLoop(native_fmu, controller_fmu) as mixed:
        chosen = mixed.run(stop_time=0.01).master
    assert chosen.kind == "python" and "controller pythonfmu" in chosen.reason


def test_without_gcc_the_python_master_runs_and_says_why(
    native_loop: ClosedLoop, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(cmaster.shutil, "which", lambda _name: None)
    monkeypatch.setenv("TWIP_FMU_CACHE", str(tmp_path))
    cmaster.compiled_master.cache_clear()
    try:
        run = native_loop.run(stop_time=0.05, plant_starts={"phi": 0.1})
        assert run.master.kind == "python" and "no gcc" in run.master.reason
        assert len(run.result) == 51
        with pytest.raises(RuntimeError, match="no compiled master: no gcc"):
            native_loop.run(stop_time=0.05, master="compiled")
        invalid: Any = "c"
        with pytest.raises(ValueError, match="valid are 'auto', 'python', 'compiled'"):
            native_loop.run(stop_time=0.05, master=invalid)
    finally:
        cmaster.compiled_master.cache_clear()  # the next test compiles (or loads) it again


def test_the_compiled_master_is_compiled_once_into_the_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("TWIP_FMU_CACHE", str(tmp_path))
    cmaster.compiled_master.cache_clear()
    try:
        first = cmaster.compiled_master()
        assert first.library is not None
        (library,) = tmp_path.glob("master-*.so")
        built = library.stat().st_mtime_ns
        cmaster.compiled_master.cache_clear()  # as a new process would: loads, no compiling
        assert cmaster.compiled_master().library is not None
        assert library.stat().st_mtime_ns == built and list(tmp_path.iterdir()) == [library]
    finally:
        cmaster.compiled_master.cache_clear()


def _same_error_in_both_masters(loop: ClosedLoop, **run: Any) -> str:
    """The message of the ``CosimError`` that ends the run in each master: the same in both."""
    errors = []
    for master in MASTERS:
        with pytest.raises(CosimError) as raised:
            loop.run(master=master, **run)
        errors.append(str(raised.value))
    assert errors[0] == errors[1]
    return errors[1]


def test_a_failing_do_step_ends_the_run_with_the_fmus_message(native_loop: ClosedLoop) -> None:
    """A torque of 1e300 N.m overflows the plant's equations in its doStep at t = 0.5 s."""
    error = _same_error_in_both_masters(
        native_loop, stop_time=1.0, disturbance={"tau_R": lambda t: 1e300 if t >= 0.5 else 0.0}
    )
    assert error.startswith("fmi2DoStep failed with status 3 (error).")
    assert "plant: doStep failed at t = 0.5" in error and "tau_R = 1e+300" in error


def test_a_refused_set_real_in_the_loop_names_the_call(native_loop: ClosedLoop) -> None:
    """A NaN disturbance reaches the plant's setReal, which refuses it (fmi2Error)."""
    error = _same_error_in_both_masters(
        native_loop, stop_time=0.2, disturbance={"tau_L": lambda t: math.nan if t >= 0.1 else 0.0}
    )
    assert error.startswith("fmi2SetReal failed") and "tau_L" in error

"""The controller FMU and the closed loop: plant and controller FMUs co-simulated with fmpy.

The design's prediction for the balance test (stated in twip_fmu/control/lqr.py): the linear plant
under the same sampled controller (``LqrDesign.predict``) settles from phi0 = 0.1 rad at t_lin,
and the sampled loop's modes bound that by ``LqrDesign.settling_envelope``. The nonlinear loop
through the two FMUs must settle within that bound, and within 1 % of t_lin.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.validation import validate_fmu
from harness import Logged, refused

from twip_fmu.build.fmu import bundled_files
from twip_fmu.control.lqr import LqrDesign, design_lqr, settling_time
from twip_fmu.fmu.controller import Law, wheel_torques
from twip_fmu.model.controller_variables import (
    CONTROLLER_VALUE_REFERENCE,
    CONTROLLER_VARIABLES,
    MEASURED,
    REFERENCES,
)
from twip_fmu.model.physics import Coefficients, accelerations
from twip_fmu.simulate.closed_loop import (
    CLOSED_LOOP_DIR,
    ClosedLoopScenarioError,
    closed_loop_files,
    load_closed_loop,
    run_closed_loop,
)
from twip_fmu.simulate.cosim import ClosedLoop, CosimResult, recovered

VR = CONTROLLER_VALUE_REFERENCE
FMI2_DISCARD, FMI2_ERROR = 2, 3
H = 1e-3


@pytest.fixture(scope="module")
def controller_unzipped(controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return Path(extract(str(controller_fmu), str(tmp_path_factory.mktemp("controller_unzipped"))))


# ---------------------------------------------------------------------------------------------
# The controller FMU


def test_validate_controller_fmu_reports_no_problems(controller_fmu: Path) -> None:
    assert validate_fmu(str(controller_fmu)) == []


def test_controller_model_description_comes_from_the_table_and_design(
    controller_fmu: Path, fmu_path: Path
) -> None:
    md = read_model_description(str(controller_fmu))
    assert md.coSimulation.modelIdentifier == "TWIP_LQR"
    assert [v.name for v in md.modelVariables] == [v.name for v in CONTROLLER_VARIABLES]
    assert [v.causality for v in md.modelVariables] == [v.causality for v in CONTROLLER_VARIABLES]
    starts = {v.name: v.start for v in md.modelVariables}
    for name, value in design_lqr().fmu_start_values().items():
        if name == "track_speed":
            assert starts[name] in ("false", False)
        else:
            assert float(starts[name]) == value
    # The plant's state outputs and the controller's measured inputs share names and units.
    plant = {v.name: v for v in read_model_description(str(fmu_path)).modelVariables}
    ours = {v.name: v for v in md.modelVariables}
    for name in MEASURED:
        assert plant[name].causality == "output" and ours[name].causality == "input"
        assert ours[name].unit == plant[name].unit
    for name in ("tau_L", "tau_R"):
        assert plant[name].causality == "input" and ours[name].causality == "output"
    # A sampled controller: its outputs depend on no input within a step.
    assert all(not u.dependencies for u in md.outputs)


def test_bundled_packages_run_on_the_standard_library_only() -> None:
    """What the Python FMUs bundle imports nothing the importing host may lack: the standard
    library, pythonfmu and the bundle itself (relative imports) only."""
    import ast
    import sys

    files = bundled_files()
    assert {f.parent.name for f in files} == {"model", "fmu"}
    for path in files:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                assert top in sys.stdlib_module_names or top in ("__future__", "pythonfmu"), (
                    f"{path.name} imports {name}"
                )


class Harness(Logged):
    """One controller instance, read and written by name."""

    def initialize(self, **inputs: float) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**inputs)
        self.fmu.exitInitializationMode()

    def set(self, **values: float) -> None:
        if values:
            self.fmu.setReal([VR[n] for n in values], list(values.values()))

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([VR[n] for n in names])


@pytest.fixture
def harness(controller_unzipped: Path) -> Iterator[Harness]:
    h = Harness(controller_unzipped)
    yield h
    h.fmu.freeInstance()


def expected(measured: dict[str, float], refs: dict[str, float]) -> tuple[float, float, bool]:
    design = design_lqr()
    law = Law(**design.gains, tau_max=design.tau_max, track_speed=False)
    return wheel_torques(
        law, [measured.get(n, 0.0) for n in MEASURED], [refs.get(n, 0.0) for n in REFERENCES]
    )


def test_command_is_computed_in_the_step_from_the_inputs_before_it(harness: Harness) -> None:
    harness.initialize(phi=0.05, x=0.01)
    first = expected({"phi": 0.05, "x": 0.01}, {})
    assert harness.get("tau_L", "tau_R") == pytest.approx(first[:2], rel=1e-15)
    harness.set(phi=0.02, psi_ref=0.1)
    assert harness.get("tau_L", "tau_R") == pytest.approx(first[:2], rel=1e-15)  # not yet
    assert harness.step_status(0.0, H) == 0
    second = expected({"phi": 0.02, "x": 0.01}, {"psi_ref": 0.1})
    assert harness.get("tau_L", "tau_R") == pytest.approx(second[:2], rel=1e-15)
    assert second[0] != second[1]  # the yaw reference turns
    harness.set(phi=0.5)  # about 119 N.m of tau_sum demanded, 30 N.m allowed
    assert harness.step_status(H, H) == 0
    assert harness.get("tau_L", "tau_R") == [15.0, 15.0]
    assert harness.fmu.getBoolean([VR["saturated"]]) == [True]
    assert harness.errors() == []


@pytest.mark.parametrize("name", [*MEASURED, *REFERENCES])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_rejected_and_named(harness: Harness, name: str, value: float) -> None:
    harness.initialize(phi=0.01)
    command = harness.get("tau_L", "tau_R")
    harness.set(**{name: value})
    assert harness.get(name) == [0.01 if name == "phi" else 0.0]  # not applied
    (message,) = harness.errors()
    assert name in message and "not a finite number" in message and "valid:" in message
    assert harness.step_status(0.0, H) == FMI2_DISCARD
    assert name in harness.errors()[-1]
    assert harness.get("tau_L", "tau_R") == command  # no command from a bad measurement


def test_tilt_beyond_the_ground_is_rejected(harness: Harness) -> None:
    harness.initialize()
    harness.set(phi=2.0)
    assert "valid: -1.5708 <= phi <= 1.5708 rad" in harness.errors()[-1]
    assert harness.step_status(0.0, H) == FMI2_DISCARD


def test_bad_parameters_and_calls_are_rejected(harness: Harness) -> None:
    harness.set(tau_max=0.0)
    assert "0 < tau_max" in harness.errors()[-1]
    assert harness.get("tau_max") == [15.0]
    harness.fmu.reset()
    harness.initialize()
    harness.set(K_phi=1.0)
    assert "K_phi can only be set before exitInitializationMode" in harness.errors()[-1]
    harness.set(tau_L=1.0)
    assert "tau_L is a calculated output" in harness.errors()[-1]
    assert harness.step_status(0.0, H) == FMI2_DISCARD
    harness.fmu.reset()  # clears the failure
    harness.initialize(phi=0.01)
    assert harness.step_status(0.0, H) == 0


def test_track_speed_switches_the_law(harness: Harness) -> None:
    speed = design_lqr(mode="speed")
    harness.fmu.setupExperiment(startTime=0.0)
    harness.fmu.enterInitializationMode()
    harness.fmu.setBoolean([VR["track_speed"]], [True])
    harness.set(**speed.gains, x=3.0, x_ref=-1.0, v_ref=0.4)
    harness.fmu.exitInitializationMode()
    law = Law(**speed.gains, tau_max=15.0, track_speed=True)
    assert harness.get("tau_L", "tau_R") == pytest.approx(
        wheel_torques(law, [0.0] * 6, [0.0, 0.4, 0.0])[:2], rel=1e-15
    )
    harness.fmu.setBoolean([VR["track_speed"]], [False])
    assert "track_speed can only be set before" in harness.errors()[-1]


# ---------------------------------------------------------------------------------------------
# The closed loop through both FMUs


def _from_tilt(
    loop: ClosedLoop, design: LqrDesign, phi0: float, stop_time: float, step: float = H, **run: Any
) -> CosimResult:
    """The closed loop from the tilt ``phi0`` with ``design``'s gains in the controller."""
    return loop.run(
        stop_time=stop_time,
        step=step,
        plant_starts={"phi": phi0},
        controller_starts=design.fmu_start_values(),
        **run,
    )


def test_balance_recovery_settles_within_the_predicted_time(loop: ClosedLoop) -> None:
    design = design_lqr(loop.plant_parameters())
    run = _from_tilt(loop, design, 0.1, stop_time=5.0)
    r = run.result
    t_nl = settling_time(r["time"], r["phi"])
    t_lin = design.predicted_settling_time(0.1, H)
    bound = design.settling_envelope(0.1, H)
    assert t_nl is not None and t_lin is not None and bound is not None
    assert t_nl <= bound
    assert abs(t_nl - t_lin) <= 0.01 * t_lin
    assert np.max(np.abs(r["tau_L"])) <= design.tau_max
    assert np.max(np.abs(r["tau_R"])) <= design.tau_max
    assert not r["saturated"].any() and not r["fallen"].any()
    assert abs(r["x"][-1]) < 1e-4 and abs(r["phi"][-1]) < 1e-4  # back upright, back at x = 0
    predicted = design.predict(step=H, stop_time=5.0, initial={"phi": 0.1})
    assert np.max(np.abs(r["phi"] - predicted["phi"])) < 1e-3  # 1 % of phi0: sin(0.1) vs 0.1
    assert [m for m in run.messages if m[1] >= FMI2_ERROR] == []


def test_ten_millisecond_communication_step(loop: ClosedLoop) -> None:
    step = 1e-2
    design = design_lqr(loop.plant_parameters())
    r = _from_tilt(loop, design, 0.1, stop_time=5.0, step=step).result
    t_lin = design.predicted_settling_time(0.1, step)
    t_nl = settling_time(r["time"], r["phi"])
    assert t_nl is not None and t_lin is not None and abs(t_nl - t_lin) <= 0.02 * t_lin


def test_too_small_a_torque_limit_lets_the_robot_fall(loop: ClosedLoop) -> None:
    """From phi0 = 0.1 rad, stopping the tilt from growing needs 0.55 N.m a wheel (the torque
    that makes phi_ddot = 0 at rest); 0.5 N.m cannot, and the plant's ``fallen`` says so."""
    p = loop.plant_parameters()
    k = Coefficients.of(p)
    free = accelerations(k, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)[2]
    per_newton_metre = accelerations(k, 0.1, 0.0, 0.0, 0.0, 1.0, 1.0)[2] - free
    needed = -free / per_newton_metre
    assert needed == pytest.approx(0.549, abs=1e-3)
    design = design_lqr(p, tau_max=0.5)
    run = _from_tilt(loop, design, 0.1, stop_time=3.0)
    r = run.result
    assert run.fall_time is not None and r["fallen"][-1] == 1.0
    assert r["phi"][-1] == pytest.approx(math.pi / 2)
    assert np.max(np.abs(r[["tau_L", "tau_R"]].tolist())) <= 0.5
    assert any("reached the ground" in text for fmu, _, text in run.messages if fmu == "plant")
    assert not recovered(r)


def test_recovery_limit_of_the_default_design(loop: ClosedLoop) -> None:
    """The bisection's result (``twip-fmu recovery-limit``): 0.834 rad to 1e-4 rad."""
    design = design_lqr(loop.plant_parameters())

    def outcome(phi0: float) -> bool:
        return recovered(_from_tilt(loop, design, phi0, stop_time=8.0, stop_on_fall=True).result)

    assert outcome(0.8339) and not outcome(0.8341)


# ---------------------------------------------------------------------------------------------
# Closed-loop scenarios


@pytest.mark.slow
def test_shipped_scenarios(fmu_path: Path, controller_fmu: Path, tmp_path: Path) -> None:
    # The motor-driven robot's loop (nxtway_balance) has its own tests: tests/test_motor_control.py.
    everything = {f.stem: f for f in closed_loop_files()}
    assert set(everything) == {
        "balance_recovery",
        "drive_and_turn",
        "push_disturbance",
        "nxtway_balance",
    }
    files = {name: f for name, f in everything.items() if name != "nxtway_balance"}
    results = {
        name: run_closed_loop(
            load_closed_loop(f), plant=fmu_path, controller=controller_fmu, out_dir=tmp_path
        )
        for name, f in files.items()
    }
    for name, r in results.items():
        assert r.csv.is_file() and r.png.is_file() and name in r.summary()
        assert not r.result["fallen"].any()
        t_s = r.settling_time()
        assert t_s is not None and r.predicted_settling_time() is not None
        assert np.max(np.abs(r.result[["tau_L", "tau_R"]].tolist())) <= r.scenario.tau_max
        assert abs(r.final_errors()["psi - psi_ref"]) < 1e-6
    balance = results["balance_recovery"]
    assert abs(balance.final_errors()["x - x_ref"]) < 1e-4
    drive = results["drive_and_turn"]
    assert abs(drive.final_errors()["x_dot - v_ref"]) < 1e-4
    assert drive.result["saturated"].any()  # the yaw step: the yaw command yields
    assert drive.result["psi"][-1] == pytest.approx(math.pi / 2, abs=1e-6)
    push = results["push_disturbance"]
    assert abs(push.final_errors()["x - x_ref"]) < 1e-4
    assert push.peak("phi")[0] > push.scenario.settle_from


def test_bad_scenario_is_rejected_before_running(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = refused(
        load_closed_loop,
        bad,
        'title = "bad"\nstop_time = 1.0\nstep = 0.01\n'
        "[start]\nphi = 3.0\n"
        '[controller]\nmode = "speed"\ntau_max = -1.0\n'
        '[references]\nv_ref = { shape = "step", start = 0.105, height = 1.0 }\n',
        ClosedLoopScenarioError,
    )
    assert "phi = 3.0" in text and "tau_max = -1.0" in text and "t = 0.105" in text
    no_mode = 'title = "bad"\nstop_time = 1.0\nstep = 0.01\n[controller]\nmode = "x"\n'
    assert "mode" in refused(load_closed_loop, bad, no_mode, ClosedLoopScenarioError)


def test_closed_loop_command_reports_missing_fmus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse

    from twip_fmu.simulate import closed_loop

    parser = argparse.ArgumentParser()
    closed_loop.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        [
            "closed-loop",
            str(CLOSED_LOOP_DIR),
            "--plant",
            str(tmp_path / "none.fmu"),
            "--out",
            str(tmp_path),
        ]
    )
    assert args.run(args) == 2
    assert "none.fmu: no such FMU" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.csv"))

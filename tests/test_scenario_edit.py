"""Scenario files a user copies and edits: the paper comparison made only for the paper's test,
outputs under the copy's own name, relative paths read from the file's folder, the record of
what a run used (sidecar JSON, summary) and titles built from the run's values."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fmpy.util import read_csv

from twip_fmu.io.files import ScenarioError
from twip_fmu.io.ssv import ParameterFile, read_parameter_file, read_ssv, write_ssv
from twip_fmu.model.physics import TABLE1, Parameters
from twip_fmu.paper.claims import REPORTED
from twip_fmu.paper.hypotheses import paper_test
from twip_fmu.simulate.closed_loop import (
    CLOSED_LOOP_DIR,
    ClosedLoopScenarioError,
    load_closed_loop,
    run_closed_loop,
)
from twip_fmu.simulate.scenario import SCENARIO_DIR, load_scenario, run_scenario
from twip_fmu.sweep.base import SweepError
from twip_fmu.sweep.spec import load_sweep

TILT = SCENARIO_DIR / "positive_tilt.toml"
AT_REST = {"phi": 1e-4}


def copy_tilt(folder: Path, name: str, phi: str | None = None, with_params: bool = True) -> Path:
    """positive_tilt.toml copied into ``folder`` as ``name``.toml, its tilt edited."""
    text = TILT.read_text()
    if phi is not None:
        assert "\nphi = 1e-4\n" in text
        text = text.replace("\nphi = 1e-4\n", f"\nphi = {phi}\n")
    if with_params:
        (folder / "params").mkdir(parents=True, exist_ok=True)
        shutil.copy(SCENARIO_DIR / "params" / "table1.ssv", folder / "params")
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------
# Which runs are the paper's test (no FMU)


def test_the_paper_test_is_its_tilt_at_rest_with_no_torque_and_table1() -> None:
    kane = paper_test(("Kane",), TABLE1, AT_REST, zero_torque=True)
    assert kane.note is None and [r.initial_tilt for r in kane.reported] == [1e-4]
    mirrored = paper_test(("Kane",), TABLE1, {"phi": -1e-4}, zero_torque=True)
    assert [r.initial_tilt for r in mirrored.reported] == [-1e-4]
    assert paper_test((), TABLE1.replace(m_B=1.0), {}, zero_torque=False).note is None


@pytest.mark.parametrize(
    "p, state, zero_torque, named",
    [
        (TABLE1, {"phi": 0.05}, True, "phi0 = +0.05 rad"),
        (TABLE1.replace(m_B=20.0), AT_REST, True, "a robot other than Table 1 (m_B)"),
        (TABLE1, {**AT_REST, "x_dot": 0.1}, True, "x_dot = 0.1"),
        (TABLE1, AT_REST, False, "torque inputs"),
    ],
)
def test_another_test_is_not_compared_and_the_note_says_why(
    p: Parameters,
    state: dict[str, float],
    zero_torque: bool,
    named: str,
) -> None:
    test = paper_test(("Kane",), p, state, zero_torque)
    assert test.reported == ()
    assert test.note is not None and named in test.note and "\n" not in test.note
    assert "not compared" in test.note and "Kane at phi0 = +0.0001, -0.0001 rad" in test.note
    assert "(" + "'Kane'" not in test.note  # no raw tuples


def test_a_model_the_paper_reports_only_for_another_tilt_is_not_compared() -> None:
    lagrange_tilts = [r.initial_tilt for r in REPORTED if r.model == "Lagrange"]
    assert -1e-4 not in lagrange_tilts
    test = paper_test(("Kane", "Lagrange"), TABLE1, {"phi": -1e-4}, zero_torque=True)
    assert test.reported == () and test.note is not None and "phi0 = -0.0001 rad" in test.note


# ---------------------------------------------------------------------------------------------
# Loading a copy (no FMU)


def test_a_copy_of_a_shipped_scenario_with_another_tilt_loads(tmp_path: Path) -> None:
    copy = load_scenario(copy_tilt(tmp_path, "my_tilt", phi="0.05"))
    assert copy.name == "my_tilt" and copy.paper == ("Kane",)
    assert copy.title.startswith("Tilt test: phi0 = +0.05 rad")  # the title follows the value
    assert copy.parameters == read_ssv(SCENARIO_DIR / "params" / "table1.ssv")


def test_no_shipped_file_sets_a_name_so_a_copy_takes_its_own(tmp_path: Path) -> None:
    shipped = [
        *SCENARIO_DIR.glob("*.toml"),
        *CLOSED_LOOP_DIR.glob("*.toml"),
        *(SCENARIO_DIR / "sweeps").glob("*.toml"),
    ]
    assert len(shipped) >= 12
    for path in shipped:
        assert "\nname = " not in "\n" + path.read_text(), path
    closed = tmp_path / "closed"
    closed.mkdir()
    shutil.copy(CLOSED_LOOP_DIR / "balance_recovery.toml", closed / "my_recovery.toml")
    (tmp_path / "params").mkdir()
    shutil.copy(SCENARIO_DIR / "params" / "table1.ssv", tmp_path / "params")
    assert load_closed_loop(closed / "my_recovery.toml").name == "my_recovery"


@pytest.mark.parametrize(
    "loader, error", [(load_scenario, ScenarioError), (load_closed_loop, ClosedLoopScenarioError)]
)
def test_a_copy_without_its_parameter_file_names_the_key_and_the_path(
    tmp_path: Path,
    loader: Callable[[Path], object],
    error: type[Exception],
) -> None:
    source = TILT if loader is load_scenario else CLOSED_LOOP_DIR / "balance_recovery.toml"
    copy = tmp_path / "elsewhere" / "copy.toml"
    copy.parent.mkdir()
    shutil.copy(source, copy)
    with pytest.raises(error) as raised:
        loader(copy)
    message = str(raised.value)
    written = "params/table1.ssv" if loader is load_scenario else "../params/table1.ssv"
    resolved = (copy.parent / written).resolve()
    assert f"parameters = {written!r}" in message and str(resolved) in message
    assert "does not exist" in message and str(copy.parent.resolve()) in message


def test_a_copied_sweep_spec_names_its_scenario_key_and_the_resolved_path(tmp_path: Path) -> None:
    spec = tmp_path / "my_sweep.toml"
    shutil.copy(SCENARIO_DIR / "sweeps" / "tilt_monte_carlo.toml", spec)
    with pytest.raises(SweepError) as raised:
        load_sweep(spec)
    assert "scenario = '../positive_tilt.toml'" in str(raised.value)
    assert str((tmp_path.parent / "positive_tilt.toml").resolve()) in str(raised.value)
    # With the scenario (and its parameter file) beside it, the copy's relative paths resolve.
    copy_tilt(tmp_path.parent, "positive_tilt")
    assert load_sweep(spec).name == "my_sweep"


@pytest.mark.parametrize(
    "title, message",
    [
        ("phi0 = {tilt}", "unknown field(s) ['tilt']"),
        ("phi0 = {phi", "a literal brace is written"),
        ("phi0 = {phi:q}", "cannot format it"),
    ],
)
def test_a_bad_title_field_is_rejected(tmp_path: Path, title: str, message: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(f'title = "{title}"\nstop_time = 1.0\nstep = 0.01\n')
    with pytest.raises(ScenarioError) as raised:
        load_scenario(path)
    assert message in str(raised.value)


# ---------------------------------------------------------------------------------------------
# Runs (the session's FMU)


def test_a_copy_with_another_tilt_runs_under_its_own_name_without_the_paper(
    fmu_path: Path,
    tmp_path: Path,
) -> None:
    out = tmp_path / "out"
    r = run_scenario(
        load_scenario(copy_tilt(tmp_path, "my_tilt", phi="0.05")), fmu=fmu_path, out_dir=out
    )
    assert sorted(p.name for p in out.iterdir()) == ["my_tilt.csv", "my_tilt.json", "my_tilt.png"]
    assert r.paper == () and r.fall is not None  # it falls, and nothing is claimed about it
    lines = r.summary().splitlines()
    assert lines[0].startswith("my_tilt: Tilt test: phi0 = +0.05 rad")
    (note,) = [line for line in lines if line.startswith("  paper: ")]
    assert "not compared" in note and "phi0 = +0.05 rad" in note
    assert "  start: phi = 0.05 rad" in lines and "  robot: Table 1" in lines


def test_params_that_change_the_robot_skip_the_paper_and_show_in_title_and_record(
    fmu_path: Path,
    tmp_path: Path,
) -> None:
    ssv = tmp_path / "heavier.ssv"
    write_ssv(ssv, {"m_B": 20.0})
    params = read_parameter_file(ssv)
    r = run_scenario(load_scenario(TILT), fmu=fmu_path, out_dir=tmp_path / "out", params=params)
    assert r.paper == ()
    assert r.scenario.title.endswith("(--params: m_B = 20 kg)")
    summary = r.summary()
    assert "  robot: m_B = 20 kg (Table 1: 15)" in summary.splitlines()
    assert "a robot other than Table 1 (m_B)" in summary

    assert r.json is not None
    record = json.loads(r.json.read_text())
    assert record["title"] == r.scenario.title
    assert record["values"]["m_B"] == {
        "value": 20.0,
        "unit": "kg",
        "source": "--params",
        "fmu_default": 15.0,
    }
    assert record["values"]["phi"]["source"] == "[start]"
    assert record["values"]["d"]["source"] == "parameters"
    assert record["start_values"] == {k: float(v) for k, v in r.starts.items()}
    assert record["parameter_files"]["--params"] == str(ssv.resolve())
    assert record["inputs"]["tau_L"] == {"shape": "constant", "value": 0.0}
    assert record["fmu"]["sha256"] == hashlib.sha256(fmu_path.read_bytes()).hexdigest()
    assert record["fmu"]["fmi_version"] == "2.0" and record["fmu"]["guid"]
    # The CSV stays what fmpy reads: the record is beside it, not in a header.
    np.testing.assert_array_equal(read_csv(r.csv)["phi"], r.result["phi"])


def test_params_that_change_the_tilt_change_the_title(fmu_path: Path, tmp_path: Path) -> None:
    params = ParameterFile(tmp_path / "tilt.ssv", {"phi": 0.02})
    r = run_scenario(load_scenario(TILT), fmu=fmu_path, out_dir=tmp_path / "out", params=params)
    assert (
        r.scenario.title.startswith("Tilt test: phi0 = +0.02 rad")
        and "1e-4" not in r.scenario.title
        and "--params" not in r.scenario.title
    )  # shown in the title already
    assert r.paper == () and "phi0 = +0.02 rad" in r.summary()


def test_a_name_that_is_not_the_stem_is_shown(fmu_path: Path, tmp_path: Path) -> None:
    path = copy_tilt(tmp_path, "my_copy")
    path.write_text('name = "positive_tilt"\n' + path.read_text())
    scenario = dataclasses.replace(load_scenario(path), stop_time=0.1)
    r = run_scenario(scenario, fmu=fmu_path, out_dir=tmp_path / "out")
    assert r.csv.name == "positive_tilt.csv"
    assert "name = 'positive_tilt' in my_copy.toml: the outputs are positive_tilt.*" in r.summary()


def test_warnings_of_parameter_files_reach_the_summary(fmu_path: Path, tmp_path: Path) -> None:
    copy = copy_tilt(tmp_path, "warned")
    ssv = tmp_path / "params" / "table1.ssv"
    ssv.write_text(ssv.read_text().replace('value="15.0" unit="kg"', 'value="15.0"'))
    scenario = dataclasses.replace(load_scenario(copy), stop_time=0.1)
    given = tmp_path / "input.ssv"
    write_ssv(given, {"tau_L": 1.0})
    r = run_scenario(
        scenario, fmu=fmu_path, out_dir=tmp_path / "out", params=read_parameter_file(given)
    )
    lines = r.summary().splitlines()
    assert (
        f"  warning: {ssv.resolve()}: parameter 'm_B': value 15.0 has no unit; read as "
        '15.0 kg (m_B\'s unit). Add unit="kg" to say so, or give the unit it is in (g)' in lines
    )
    assert any(
        line.startswith(f"  warning: {given}: parameter 'tau_L': tau_L is an input")
        for line in lines
    )
    assert np.all(r.result["tau_L"] == 0.0)  # the scenario's [inputs], as the warning says


def test_a_paper_model_with_table1_numbers_is_skipped_for_another_robot(
    fmu_path: Path,
    tmp_path: Path,
) -> None:
    scenario = dataclasses.replace(
        load_scenario(SCENARIO_DIR / "kane_vs_lagrange.toml"),
        stop_time=0.2,
        hypotheses=(),
        compare=("paper_autonomous", "lagrange"),
    )
    r = run_scenario(scenario, fmu=fmu_path, out_dir=tmp_path / "out", params={"d": 0.3})
    assert [c.name for c in r.comparisons] == ["lagrange"]
    assert "compare: paper_autonomous not run" in r.summary() and "(d)" in r.summary()


def test_a_closed_loop_run_records_what_it_used(
    fmu_path: Path,
    controller_fmu: Path,
    tmp_path: Path,
) -> None:
    scenario = dataclasses.replace(
        load_closed_loop(CLOSED_LOOP_DIR / "balance_recovery.toml"), stop_time=0.5
    )
    r = run_closed_loop(
        scenario,
        plant=fmu_path,
        controller=controller_fmu,
        out_dir=tmp_path / "out",
        params={"phi": 0.05, "m_B": 18.0},
    )
    assert r.scenario.title.startswith("Balance recovery: phi0 = 0.05 rad")
    assert r.scenario.title.endswith("(--params: m_B = 18 kg)")
    assert float(r.result["phi"][0]) == 0.05
    summary = r.summary().splitlines()
    assert "  robot: m_B = 18 kg (Table 1: 15)" in summary and "  start: phi = 0.05 rad" in summary
    assert r.json is not None
    record = json.loads(r.json.read_text())
    assert record["values"]["m_B"]["source"] == "--params"
    assert record["controller"]["gains"] == pytest.approx(r.design.gains)
    assert (
        record["fmus"]["controller"]["sha256"]
        == hashlib.sha256(controller_fmu.read_bytes()).hexdigest()
    )
    with pytest.raises(ClosedLoopScenarioError, match="'tau_L' is not a parameter or state"):
        run_closed_loop(
            scenario,
            plant=fmu_path,
            controller=controller_fmu,
            out_dir=tmp_path / "refused",
            params={"tau_L": 1.0},
        )
    assert not (tmp_path / "refused").exists()

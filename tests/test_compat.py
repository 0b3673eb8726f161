"""The FMI cross-check compatibility package (``twip_fmu.build.compat``): fmpy's validator takes
it with no problem, and a second importer, libcosim, reproduces its FMI 2.0 CS references."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.cross_check.validate_vendor_repo import validate_repo

from twip_fmu.build import compat
from twip_fmu.model.controller_variables import CONTROLLER_VALUE_REFERENCE
from twip_fmu.simulate.importers import Run, run_libcosim

pytestmark = pytest.mark.slow

PLATFORM = "linux64"
#: libcosim and fmpy call the same binary with the same start values, inputs and communication
#: points, so they should agree to rounding: each sample within this fraction of the signal's
#: range over the run (plus an absolute floor for signals that stay at 0).
RELATIVE_TOLERANCE = 1e-9
ABSOLUTE_TOLERANCE = 1e-12
CS_ENTRIES = [e for e in compat.ENTRIES if e.fmi_type == "cs"]


@pytest.fixture(scope="module")
def package(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("compat")
    assert compat.main(["-o", str(root)]) == 0
    return root


def _read(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True, deletechars="")


def test_layout_is_the_cross_checks(package: Path) -> None:
    for entry in compat.ENTRIES:
        folder = compat.model_dir(package, entry, PLATFORM)
        assert folder.relative_to(package).parts[:6] == (
            "fmus",
            "2.0",
            entry.fmi_type,
            PLATFORM,
            compat.TOOL,
            compat.__version__,
        )
        stem = entry.model
        assert (folder / f"{stem}.fmu").is_file()
        assert (folder / "ReadMe.md").read_text().startswith(f"# {stem}.fmu")
        ref = _read(folder / f"{stem}_ref.csv")
        assert ref.dtype.names == ("time", *entry.experiment.outputs)
        assert 0 < len(ref.dtype.names) - 1 <= compat.MAX_REF_VARIABLES
        assert ref["time"][0] == 0.0
        assert ref["time"][-1] == pytest.approx(entry.experiment.stop_time)
        assert all(np.all(np.isfinite(ref[n])) for n in ref.dtype.names)
        assert (folder / f"{stem}_in.csv").is_file() == bool(entry.experiment.input_names)
    assert "TWIP_fmi3" in (package / "ReadMe.md").read_text()


def test_fmpy_validator_finds_no_problem(package: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(package)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 problems found" in proc.stdout
    assert f"Validated {len(compat.ENTRIES)} FMUs" in proc.stdout


def test_fmpy_validator_sees_a_broken_folder(package: Path, tmp_path: Path) -> None:
    """The validator is not vacuous on this layout: a folder without its options fails."""
    broken = tmp_path / "broken"
    shutil.copytree(package, broken)
    entry = compat.ENTRIES[0]
    (compat.model_dir(broken, entry, PLATFORM) / f"{entry.model}_ref.opt").unlink()
    fmu_count, _, problems = validate_repo(str(broken))
    assert fmu_count == len(compat.ENTRIES)
    assert len(problems) == 1
    assert f"{entry.model}_ref.opt" in problems[0]


def _libcosim_controller(fmu: Path, inputs: np.ndarray, e: compat.Experiment) -> np.ndarray:
    """The controller in libcosim: the inputs interpolated at ``k * h`` set (override
    manipulator) before step ``k``, as fmpy's co-simulation loop sets them; the outputs after
    each step, one row per step."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    step_ns = round(e.step_size * 1e9)
    execution = CosimExecution.from_step_size(step_size=step_ns)
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="lqr"))
    assert index >= 0
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    in_vrs = [CONTROLLER_VALUE_REFERENCE[n] for n in e.input_names]
    out_vrs = [CONTROLLER_VALUE_REFERENCE[n] for n in e.outputs]
    rows = []
    for k in range(round(e.stop_time / e.step_size)):
        t = k * e.step_size
        values = [float(np.interp(t, inputs["time"], inputs[n])) for n in e.input_names]
        assert override.slave_real_values(index, in_vrs, values)
        assert execution.step(), execution.status()
        rows.append(observer.last_real_values(index, out_vrs))
    return np.asarray(rows, dtype=float)


@pytest.mark.parametrize("entry", CS_ENTRIES, ids=[e.model for e in CS_ENTRIES])
def test_libcosim_reproduces_the_cs_reference(package: Path, entry: compat.Entry) -> None:
    folder = compat.model_dir(package, entry, PLATFORM)
    fmu = folder / f"{entry.model}.fmu"
    e = entry.experiment
    ref = _read(folder / f"{entry.model}_ref.csv")
    if e.input_names:
        columns = _libcosim_controller(fmu, _read(folder / f"{entry.model}_in.csv"), e)
        got = {n: columns[:, i] for i, n in enumerate(e.outputs)}
    else:
        run = Run(stop_time=e.stop_time, step_size=e.step_size, starts=e.starts)
        got = run_libcosim(fmu, run, e.outputs)
    # fmpy's reference has a row at t = 0 before the first step; libcosim's rows follow steps.
    assert len(ref) == len(got[e.outputs[0]]) + 1
    assert any(np.ptp(ref[n]) > 0 for n in e.outputs), "a reference that never moves"
    for name in e.outputs:
        expected = ref[name][1:]
        span = float(np.ptp(ref[name]))
        error = float(np.max(np.abs(got[name] - expected)))
        assert error <= RELATIVE_TOLERANCE * span + ABSOLUTE_TOLERANCE, (name, error, span)

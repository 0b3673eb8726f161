"""The compatibility-information package that fmi-standard.org asks of exporting tools.

``python -m twip_fmu.build.compat -o DIR`` builds the project's FMUs and writes them, in the
layout of the FMI cross-check repository (the one ``python -m fmpy.cross_check.validate_vendor_repo
DIR`` walks), as::

    DIR/fmus/<fmi-version>/<cs|me>/<platform>/twip-fmu/<version>/<Model>/
        <Model>.fmu        the FMU
        <Model>_ref.csv    the reference result, computed by fmpy on that FMU (at most 10 outputs)
        <Model>_in.csv     the input sequence, for FMUs with inputs that the reference drives
        <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol
        ReadMe.md          what the FMU is and how the reference was computed

The plant's reference is the tilt test (``phi`` starts at 1e-4 rad, zero torque); the
controller's is its response to a short piecewise-linear sequence of measured states.

The FMI 3.0 FMU (``TWIP_fmi3.fmu``) is left out: fmpy 0.3.32's validator takes FMI 1.0 and 2.0
folders only (``validate_repo`` skips every other version), so a 3.0 folder would be shipped
unchecked. :data:`SKIPPED` says so, and the package's ``ReadMe.md`` repeats it.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twip_fmu import __version__
from twip_fmu.model.controller_variables import MEASURED, REFERENCES

TOOL = "twip-fmu"
#: The cross-check's limit on the reference result's columns besides time.
MAX_REF_VARIABLES = 10
#: The plant's six states: the reference result of every plant FMU.
PLANT_OUTPUTS = ("x", "psi", "phi", "x_dot", "psi_dot", "phi_dot")
CONTROLLER_OUTPUTS = ("tau_L", "tau_R")
#: Every input of the controller, in its ``_in.csv``: the measured states, then the references.
CONTROLLER_INPUT_NAMES = MEASURED + REFERENCES
#: The controller's input sequence: ``(time, {input: value})`` rows, linearly interpolated
#: between them (fmpy's and the cross-check's reading of an ``_in.csv``); inputs a row leaves
#: out are 0.
_CONTROLLER_SEQUENCE: tuple[tuple[float, Mapping[str, float]], ...] = (
    (0.0, {}),
    (0.25, {"x": 0.05, "phi": 0.02, "x_dot": 0.1}),
    (0.5, {"x": 0.1, "phi": -0.02, "x_dot": 0.2, "phi_dot": -0.1, "psi": 0.05}),
    (0.75, {"x": 0.1, "phi_dot": 0.2, "psi": 0.1, "x_ref": 0.2, "psi_ref": 0.05}),
    (1.0, {"v_ref": 0.1}),
)
CONTROLLER_INPUT_ROWS: tuple[tuple[float, ...], ...] = tuple(
    (t, *(row.get(n, 0.0) for n in CONTROLLER_INPUT_NAMES)) for t, row in _CONTROLLER_SEQUENCE
)
#: What the package leaves out, and why.
SKIPPED: Mapping[str, str] = {
    "TWIP_fmi3.fmu (FMI 3.0 CS and ME)": (
        "fmpy 0.3.32's validate_vendor_repo checks FMI 1.0 and 2.0 folders only; "
        "a 3.0 folder would go out unchecked"
    ),
}


@dataclass(frozen=True)
class Experiment:
    """One reference run: ``starts`` before initialization, ``inputs`` a ``(names, rows)``
    table with time first (empty: no inputs), ``rel_tol`` the ME solver's tolerance."""

    stop_time: float
    step_size: float
    rel_tol: float
    outputs: tuple[str, ...]
    starts: Mapping[str, float] = field(default_factory=dict)
    input_names: tuple[str, ...] = ()
    input_rows: tuple[tuple[float, ...], ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.outputs) <= MAX_REF_VARIABLES:
            raise ValueError(f"a reference needs 1 to {MAX_REF_VARIABLES} outputs: {self.outputs}")
        if not 0 < self.step_size <= self.stop_time:
            raise ValueError(f"need 0 < step_size <= stop_time: {self}")

    def input_array(self) -> np.ndarray | None:
        """The inputs as fmpy's structured array (``None`` without inputs)."""
        if not self.input_names:
            return None
        dtype = [("time", np.float64)] + [(n, np.float64) for n in self.input_names]
        return np.array([tuple(r) for r in self.input_rows], dtype=dtype)


TILT = Experiment(
    stop_time=2.5,
    step_size=1e-3,
    rel_tol=1e-8,
    outputs=PLANT_OUTPUTS,
    starts={"phi": 1e-4},
    description=(
        "The paper's tilt test: the body starts 1e-4 rad forward of upright (start value "
        "`phi = 1e-4`), no motor torque (inputs `tau_L`, `tau_R` at their start value 0); it "
        "falls forward while the wheels roll backward."
    ),
)
CONTROLLER_STEPS = Experiment(
    stop_time=1.0,
    step_size=1e-2,
    rel_tol=1e-8,
    outputs=CONTROLLER_OUTPUTS,
    input_names=CONTROLLER_INPUT_NAMES,
    input_rows=CONTROLLER_INPUT_ROWS,
    description=(
        "The LQR controller's wheel torques for a short sequence of measured states "
        "and references (`_in.csv`, linear between its rows) with the default design's gains."
    ),
)


@dataclass(frozen=True)
class Entry:
    """One folder of the package: an FMU (by its model identifier), an interface, a build."""

    model: str
    fmi_type: str  #: "cs" or "me"
    build: Callable[[Path], Path]
    experiment: Experiment
    summary: str

    @property
    def fmpy_type(self) -> str:
        return "CoSimulation" if self.fmi_type == "cs" else "ModelExchange"


def _python_plant(path: Path) -> Path:
    from twip_fmu.build.fmu import build_fmu

    return build_fmu(path)


def _native_plant(path: Path) -> Path:
    from twip_fmu.build.native.build import build_native_fmu

    return build_native_fmu(path, fmi_version=2)


def _python_controller(path: Path) -> Path:
    from twip_fmu.build.controller import build_controller_fmu

    return build_controller_fmu(path)


def _native_controller(path: Path) -> Path:
    from twip_fmu.build.native.controller import build_native_controller_fmu

    return build_native_controller_fmu(path)


ENTRIES: tuple[Entry, ...] = (
    Entry(
        "TWIP",
        "cs",
        _python_plant,
        TILT,
        "The plant, Python (pythonfmu) FMU: the host process needs a shared libpython 3.11+.",
    ),
    Entry("TWIP_native", "cs", _native_plant, TILT, "The plant in C, Co-Simulation interface."),
    Entry("TWIP_native", "me", _native_plant, TILT, "The plant in C, Model Exchange interface."),
    Entry(
        "TWIP_LQR",
        "cs",
        _python_controller,
        CONTROLLER_STEPS,
        "The LQR balancing controller, Python (pythonfmu) FMU.",
    ),
    Entry(
        "TWIP_LQR_native",
        "cs",
        _native_controller,
        CONTROLLER_STEPS,
        "The LQR balancing controller in C.",
    ),
)


def model_dir(root: Path, entry: Entry, platform: str) -> Path:
    """``root/fmus/2.0/<cs|me>/<platform>/twip-fmu/<version>/<Model>``."""
    return root / "fmus" / "2.0" / entry.fmi_type / platform / TOOL / __version__ / entry.model


def _write_csv(path: Path, names: Sequence[str], columns: Sequence[np.ndarray]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(names)
        # Time to 12 digits (fmpy's k * h sums carry rounding noise), values in full.
        for t, *values in zip(*columns, strict=True):
            writer.writerow([f"{float(t):.12g}", *(repr(float(v)) for v in values)])


def reference_result(fmu: Path, entry: Entry) -> np.ndarray:
    """fmpy's result of ``entry``'s experiment on ``fmu``: time and the experiment's outputs."""
    from fmpy import simulate_fmu

    e = entry.experiment
    return simulate_fmu(
        str(fmu),
        start_time=0.0,
        stop_time=e.stop_time,
        output_interval=e.step_size,
        step_size=e.step_size if entry.fmi_type == "me" else None,
        relative_tolerance=e.rel_tol if entry.fmi_type == "me" else None,
        fmi_type=entry.fmpy_type,
        start_values=dict(e.starts),
        input=e.input_array(),
        output=list(e.outputs),
        timeout=120.0,
    )


def _readme(entry: Entry, platform: str) -> str:
    import fmpy

    e = entry.experiment
    interface = "Co-Simulation" if entry.fmi_type == "cs" else "Model Exchange"
    starts = ", ".join(f"`{k} = {v!r}`" for k, v in e.starts.items()) or "none"
    inputs = f"`{entry.model}_in.csv`" if e.input_names else "none"
    solver = (
        f"fmpy's CVode, relative tolerance {e.rel_tol:g}, output every {e.step_size:g} s"
        if entry.fmi_type == "me"
        else f"fmpy's co-simulation loop, communication step {e.step_size:g} s"
    )
    return (
        f"# {entry.model}.fmu, FMI 2.0 {interface}, {platform}\n\n"
        f"{entry.summary} Exported by {TOOL} {__version__}.\n\n"
        f"## Reference result\n\n{e.description}\n\n"
        f"- start values set before initialization: {starts}\n"
        f"- inputs: {inputs}\n"
        f"- time 0 to {e.stop_time:g} s; {solver}\n"
        f"- computed by fmpy {fmpy.__version__} on this FMU: `{entry.model}_ref.csv` "
        f"({', '.join(e.outputs)})\n"
    )


def _top_readme(platform: str) -> str:
    lines = [
        f"# {TOOL} {__version__}: FMUs for the FMI cross-check\n",
        f"Folders `fmus/2.0/<cs|me>/{platform}/{TOOL}/{__version__}/<Model>/`, one per FMU and "
        "interface, each with the FMU, its reference result computed by fmpy, its options and "
        "(where it has inputs) its input sequence. Check the layout with "
        "`python -m fmpy.cross_check.validate_vendor_repo .`.\n",
        "Left out:\n",
    ]
    lines += [f"- {what}: {why}." for what, why in SKIPPED.items()]
    return "\n".join(lines) + "\n"


def generate(root: Path | str, platform: str | None = None) -> list[Path]:
    """Build every FMU of :data:`ENTRIES` once and write the package under ``root``; returns
    the model folders written. ``platform``: the folder name (default: fmpy's, e.g. linux64)."""
    import fmpy

    root = Path(root)
    platform = platform or fmpy.platform
    written = []
    with tempfile.TemporaryDirectory(prefix="twip_compat_") as tmp:
        built: dict[str, Path] = {}
        for entry in ENTRIES:
            if entry.model not in built:
                built[entry.model] = entry.build(Path(tmp) / f"{entry.model}.fmu")
            folder = model_dir(root, entry, platform)
            if folder.exists():
                shutil.rmtree(folder)
            folder.mkdir(parents=True)
            fmu = folder / f"{entry.model}.fmu"
            shutil.copyfile(built[entry.model], fmu)
            e = entry.experiment
            result = reference_result(fmu, entry)
            names = ("time", *e.outputs)
            _write_csv(folder / f"{entry.model}_ref.csv", names, [result[n] for n in names])
            if e.input_names:
                rows = np.asarray(e.input_rows, dtype=float)
                _write_csv(
                    folder / f"{entry.model}_in.csv",
                    ("time", *e.input_names),
                    list(rows.T),
                )
            (folder / f"{entry.model}_ref.opt").write_text(
                f"StartTime,0.0\nStopTime,{e.stop_time!r}\n"
                f"StepSize,{e.step_size!r}\nRelTol,{e.rel_tol!r}\n"
            )
            (folder / "ReadMe.md").write_text(_readme(entry, platform))
            written.append(folder)
    (root / "ReadMe.md").write_text(_top_readme(platform))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m twip_fmu.build.compat",
        description="Write the FMI cross-check compatibility package of the project's FMUs.",
    )
    parser.add_argument("-o", "--output", type=Path, required=True, help="the package's folder")
    args = parser.parse_args(argv)
    for folder in generate(args.output):
        print(folder)
    for what, why in SKIPPED.items():
        print(f"skipped {what}: {why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Build ``dist/TWIP.fmu``: pythonfmu packs the slave, then the model description is regenerated.

The runtime modules are bundled under a package name that carries a hash of their source, so an
FMU never picks up another version of this code that a host process has already imported (Python
caches modules by name, and pythonfmu puts ``resources/`` first on ``sys.path``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from twip_fmu import __version__
from twip_fmu.build.model_description import Experiment, build_model_description, to_bytes
from twip_fmu.io.options import add_params_option
from twip_fmu.model.integrator import DEFAULT_TOLERANCE
from twip_fmu.model.variables import START_VALUES_FILE, VARIABLES, Variable

PACKAGE_DIR = Path(__file__).resolve().parents[1]
#: The subpackages every Python FMU of this project runs, bundled whole: the pure model and the
#: pythonfmu slaves. The import-linter contracts in pyproject.toml keep numpy, scipy, sympy,
#: fmpy, dask and matplotlib out of them.
BUNDLED_PACKAGES = ("model", "fmu")
MODEL_NAME = "TWIP"
DEFAULT_OUTPUT = Path("dist") / f"{MODEL_NAME}.fmu"
#: The help of a plant build's ``--params`` (``build_fmu.py``, ``twip-fmu build``).
PARAMS_HELP = "SSP parameter set whose values become the FMU's start values"


# pythonfmu 0.7.0 executes this script again at every fmi2Instantiate, in the module's namespace,
# and then drops one reference to that namespace that it never took (PySlaveInstance.cpp,
# findClass: Py_DECREF on the borrowed PyModule_GetDict). Without a compensating reference the
# namespace is freed after a few instantiations and the next one fails or reads freed memory.
# So each execution adds one reference that nothing owns (Py_IncRef): pythonfmu's decrements
# consume them, and the namespace stays alive (one dict, never freed, per FMU and process).
# Owned references (a list holding the namespace) would not do: at interpreter exit they would be
# released a second time and corrupt the heap.
_ENTRY_SCRIPT = """\
import ctypes

from {package}.{module} import {slave_class}  # noqa: F401

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))
"""


def bundled_files() -> list[Path]:
    """The source files the Python FMUs bundle, in a fixed order."""
    return sorted(f for pkg in BUNDLED_PACKAGES for f in (PACKAGE_DIR / pkg).glob("*.py"))


def runtime_package_name(extra: bytes = b"") -> str:
    digest = hashlib.sha256(extra)
    for path in bundled_files():
        digest.update(path.relative_to(PACKAGE_DIR).as_posix().encode())
        digest.update(path.read_bytes())
    return f"twip_runtime_{digest.hexdigest()[:12]}"


def validated_starts(
    starts: Mapping[str, float], variables: Sequence[Variable]
) -> dict[str, float]:
    by_name = {v.name: v for v in variables}
    problems = []
    for name, value in starts.items():
        var = by_name.get(name)
        if var is None or not var.takes_start:
            problems.append(f"{name}: not a parameter, input or state of the FMU")
        elif (why := var.check(value)) is not None:
            problems.append(why)
    if problems:
        raise ValueError("invalid start values: " + "; ".join(problems))
    return {name: float(value) for name, value in starts.items()}


def _write_documentation(folder: Path, page: str | None) -> None:
    from twip_fmu.build.documentation import documentation_html

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "index.html").write_text(page or documentation_html(), encoding="utf-8")


def build_fmu(
    output: Path | str = DEFAULT_OUTPUT,
    starts: Mapping[str, float] | None = None,
    *,
    slave_class: str = "TWIP",
    experiment: Experiment | None = None,
    variables: Sequence[Variable] = VARIABLES,
    slave_module: str = "fmu.plant",
    documentation: str | None = None,
    shim: bool | None = None,
) -> Path:
    """Write the FMU to ``output``; ``starts`` replace start values in the XML and in the slave.

    By default the plant: ``slave_class`` names a class in ``twip_fmu.fmu.plant`` (the benchmark
    builds a do-nothing twin). Another FMU of this project (the controller) passes its own
    variable table, the modules of ``twip_fmu`` it bundles and the module of its slave class;
    its slave must register ``variables`` in order and read ``start_values.json`` the same way;
    ``documentation`` is the HTML of its ``documentation/index.html`` (default: the plant's).
    ``shim``: put ``twip_fmu.build.shim``'s C shim in front of pythonfmu's Linux binary, so that
    hosts with no Python load the FMU (``None``: when gcc and a shared libpython are here).
    """
    from pythonfmu import FmuBuilder

    from twip_fmu.build.shim import add_shim, shim_problem

    starts = validated_starts(starts or {}, variables)
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    package = runtime_package_name(slave_class.encode())
    with tempfile.TemporaryDirectory(prefix="twip_fmu_build_") as tmp:
        stage = Path(tmp)
        runtime = stage / package
        runtime.mkdir()
        (runtime / "__init__.py").write_text('"""Bundled twip-fmu runtime."""\n')
        for path in bundled_files():
            target = runtime / path.relative_to(PACKAGE_DIR)
            target.parent.mkdir(exist_ok=True)
            shutil.copy2(path, target)
        script = stage / f"{package}_main.py"
        script.write_text(
            _ENTRY_SCRIPT.format(package=package, module=slave_module, slave_class=slave_class)
        )
        project_files: list[Path] = [runtime]
        if starts:
            values = stage / START_VALUES_FILE
            values.write_text(json.dumps(starts, indent=1))
            project_files.append(values)
        docs = stage / "documentation"
        _write_documentation(docs, documentation)
        raw = Path(
            FmuBuilder.build_FMU(
                script,
                dest=stage / "raw.fmu",
                project_files=project_files,
                documentation_folder=docs,
                # The slave implements _get_fmu_state/_set_fmu_state with the solver included.
                canGetAndSetFMUstate=True,
                canSerializeFMUstate=True,
            )
        )
        if shim or (shim is None and shim_problem() is None):
            add_shim(raw, slave_class)
        _rewrite_model_description(raw, output, starts, experiment, variables)
    return output


def _rewrite_model_description(
    raw: Path,
    output: Path,
    starts: Mapping[str, float],
    experiment: Experiment | None,
    variables: Sequence[Variable],
) -> None:
    with zipfile.ZipFile(raw) as src:
        theirs = ET.fromstring(src.read("modelDescription.xml"))
        co_sim = theirs.find("CoSimulation")
        assert co_sim is not None
        categories = {c.get("name", ""): c.get("description", "") for c in theirs.iter("Category")}
        root = build_model_description(
            model_name=co_sim.get("modelIdentifier", MODEL_NAME),
            guid=theirs.get("guid", ""),
            co_simulation=dict(co_sim.attrib),
            log_categories=categories,
            starts=starts,
            experiment=experiment or Experiment(tolerance=DEFAULT_TOLERANCE),
            description=theirs.get("description", ""),
            generation_tool=f"twip-fmu {__version__} with {theirs.get('generationTool')}",
            variables=variables,
        )
        tmp = output.with_name(f".{output.name}.part")
        try:
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
                for item in src.infolist():
                    if item.filename == "modelDescription.xml":
                        dst.writestr("modelDescription.xml", to_bytes(root))
                    else:
                        dst.writestr(item, src.read(item.filename))
            tmp.replace(output)
        finally:
            # An error or a Ctrl-C while writing, or an output that cannot be replaced (a
            # folder): no partial FMU stays behind.
            tmp.unlink(missing_ok=True)


def check_output_file(path: Path, what: str = "FMU") -> str | None:
    """Why ``path`` cannot be written as a file (a folder, a folder that cannot be created or
    written), or ``None``; checked before building, so that nothing is built in vain."""
    if path.is_dir():
        return f"{path}: is a folder; give the path of the {what} file to write"
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        return f"{path}: {folder} is a file, not a folder; give a path in a folder"
    try:
        # Permission bits do not tell (root, read-only mounts, /proc): try it.
        probe = tempfile.mkdtemp(prefix=".twip_probe_", dir=folder)
        Path(probe).rmdir()
    except OSError as error:
        return f"{path}: cannot write in {folder} ({error.strerror}); give a writable path"
    return None


def read_params_file(
    path: Path | None, variables: Sequence[Variable] = VARIABLES
) -> dict[str, float]:
    """The values of ``--params path``, checked against ``variables`` (the FMU's table); none
    without the option. A file that cannot be read or is not a valid parameter set raises
    ``ValueError`` with the one message a command prints."""
    if path is None:
        return {}
    from twip_fmu.io.ssv import SsvError, read_params_option

    try:
        return read_params_option(path, variables)
    except SsvError as error:
        raise ValueError(str(error)) from error
    except IsADirectoryError as error:
        raise ValueError(f"--params {path}: is a folder; give a .ssv file") from error
    except OSError as error:
        raise ValueError(
            f"--params {path}: cannot read it ({error.strerror}); give an existing .ssv file"
        ) from error


def add_out_option(
    parser: argparse.ArgumentParser,
    help: str,
    *,
    default: Path | None = None,
    metavar: str = "FILE.fmu",
) -> None:
    """``-o/--out``: the file a build writes; ``--output`` is a hidden alias of it."""
    parser.add_argument("-o", "--out", type=Path, default=default, metavar=metavar, help=help)
    parser.add_argument("--output", type=Path, dest="out", help=argparse.SUPPRESS)


def add_arguments(parser: argparse.ArgumentParser, default_output: Path = DEFAULT_OUTPUT) -> None:
    """The options of ``build_fmu.py`` (``twip-fmu build`` declares the same ones), and of its
    ``--native`` form, whose FMU is ``default_output`` unless ``--out`` names another."""
    add_out_option(parser, f"FMU to write (default {default_output})")
    add_params_option(parser, PARAMS_HELP)


def main(argv: Sequence[str] | None = None) -> int:
    from twip_fmu.io.console import script_main

    parser = argparse.ArgumentParser(prog="build_fmu.py", description=__doc__)
    add_arguments(parser)
    return script_main(parser, run, argv)


def run(args: argparse.Namespace) -> int:
    """Build the FMU and its SSP package from parsed options (``out``, ``params``); a user
    error prints one message and returns 2 before anything is written."""
    from twip_fmu.io.console import fail

    try:
        starts = read_params_file(args.params)
    except ValueError as error:
        return fail(str(error))
    output = Path(args.out) if args.out is not None else DEFAULT_OUTPUT
    ssp_output = output.with_suffix(".ssp")
    for target, what in ((output, "FMU"), (ssp_output, "SSP package")):
        if (why := check_output_file(target, what)) is not None:
            return fail(f"-o: {why}")
    try:
        path = build_fmu(output, starts)
        print(f"wrote {path}")
        from twip_fmu.build.ssp import build_ssp

        # The SSP package binds the same parameter file (Table 1 when none is given).
        ssp = build_ssp(path, ssp_output, args.params)
    except OSError as error:
        return fail(f"-o {output}: {error.strerror} ({error.filename})")
    print(f"wrote {ssp}")
    return 0

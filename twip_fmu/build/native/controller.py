"""Build ``dist/TWIP_LQR_native.fmu`` (FMI 2.0) and ``dist/TWIP_LQR_fmi3.fmu`` (FMI 3.0): the LQR
controller as C, Co-Simulation, no Python.

The twin of the pythonfmu controller ``dist/TWIP_LQR.fmu`` (``twip_fmu.fmu.controller``): the
same variables, names, value references, units and ranges (generated from
``twip_fmu.model.controller_variables``), the same gains as start values (an ``LqrDesign``, by
default ``design_lqr()``), the same law and step contract (``c/twip_lqr_fmi2.c``, operation for
operation the arithmetic of ``wheel_torques``). With the native plant (``dist/TWIP_native.fmu``)
it makes a closed loop that runs in a host with no Python at all
(``twip_fmu.build.ssp.build_closed_loop_ssp``; Ecos's command-line runner, tests/
test_native_controller.py).

The FMU holds ``binaries/linux64/TWIP_LQR_native.so`` (and ``win64`` with MinGW), ``sources/``
(``SourceFiles``: ``twip_lqr_fmi2.c``, ``twip_lqr_table.c``; link the C math library), the model
description of ``twip_fmu.build.model_description`` and ``documentation/index.html``.

The FMI 3.0 twin (``fmi_version=3``, ``--fmi 3``; model identifier ``TWIP_LQR_fmi3``, with the
plant ``dist/TWIP_fmi3.fmu``) is generated from the same table and gains: ``c/twip_lqr_fmi3.c``
compiles the FMI 2.0 adapter into its own translation unit (its fmi2 functions renamed and
hidden) and maps every FMI 3.0 call onto it, as ``c/twip_fmi3.c`` does for the plant, so the
law, refusals, messages and FMU state are one implementation and the commands are the FMI 2.0
FMU's bit for bit. Its model description is the FMI 2.0 one in FMI 3.0's form
(``twip_fmu.build.native.fmi3``'s converters) plus the independent variable ``time`` (value
reference ``len(CONTROLLER_VARIABLES)``); Co-Simulation only, ``hasEventMode="false"``
(``eventModeUsed`` is refused at instantiation), never an early return; the binary in
``binaries/x86_64-linux``, ``sources/buildDescription.xml`` instead of ``SourceFiles``.

Generated here: ``twip_lqr_table.h`` (value references, the GUID) and ``twip_lqr_table.c`` (the
table with the build's start values). The GUID is a hash of the sources: the same table and
gains give the same GUID.

Refusals differ from the Python controller's only where pythonfmu cannot do better, as for the
native plant (``twip_fmu.build.native``): a rejected value makes the set call return
``fmi2Error``, the step that follows too (Python: ``fmi2OK``, then ``fmi2Discard``); an
overflowing command fails with ``fmi2Error``; a bad FMU state is refused with ``fmi2Error``
and changes nothing.
"""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

from twip_fmu import __version__
from twip_fmu.build.documentation import controller_documentation_html
from twip_fmu.build.model_description import Experiment, build_model_description, to_bytes
from twip_fmu.build.native.build import (
    FMI2_HEADERS,
    LINUX64,
    WIN64,
    hashed_sources,
    package_fmu,
    win64_targets,
)
from twip_fmu.build.native.fmi3 import (
    CO_SIMULATION,
    FMI3_COMMON_FILES,
    FMI3_HEADERS,
    LINUX64_FMI3,
    WIN64_FMI3,
    adopt_fmi2_sections,
    build_description,
    fmi3_structure,
    fmi3_variables,
)
from twip_fmu.build.native.model_description import LOG_CATEGORIES
from twip_fmu.build.native.options import FMI_VERSIONS, add_no_win64_option
from twip_fmu.control.lqr import LqrDesign, design_lqr
from twip_fmu.model.controller_variables import CONTROLLER_VARIABLES
from twip_fmu.model.variables import Variable

MODEL_IDENTIFIER = "TWIP_LQR_native"
DEFAULT_OUTPUT = Path("dist") / f"{MODEL_IDENTIFIER}.fmu"
#: Copied into sources/ as they are. twip_lqr_fmi2.c, the one translation unit of the FMI 2.0
#: adapter (SourceFiles), includes its parts (values, FMU state) and twip_fmi2_optional.c.
STATIC_FILES = (
    "twip_lqr.h",
    "twip_lqr_fmi2.c",
    "twip_lqr_fmi2_values.c",
    "twip_lqr_fmi2_state.c",
    "twip_fmi2_optional.c",
    *FMI2_HEADERS,
)
C_FILES = ("twip_lqr_fmi2.c", "twip_lqr_table.c")
#: The FMI 3.0 controller: its own model identifier, sources and translation units.
MODEL_IDENTIFIER_FMI3 = "TWIP_LQR_fmi3"
DEFAULT_OUTPUT_FMI3 = Path("dist") / f"{MODEL_IDENTIFIER_FMI3}.fmu"
STATIC_FILES_FMI3 = (*STATIC_FILES, "twip_lqr_fmi3.c", *FMI3_COMMON_FILES, *FMI3_HEADERS)
C_FILES_FMI3 = ("twip_lqr_fmi3.c", "twip_lqr_table.c")
#: The FMI versions build_native_controller_fmu writes.
#: FMI 3.0's independent variable, after the table's variables (LQR_VR_TIME in the C).
TIME_VR = len(CONTROLLER_VARIABLES)
#: The pythonfmu controller's default experiment: the 5 s balance test at 1 ms.
EXPERIMENT = Experiment(stop_time=5.0, step_size=1e-3)
_GUID_PLACEHOLDER = "@TWIP_LQR_GUID@"
_CAUSALITY = {"parameter": "LQR_PARAMETER", "input": "LQR_INPUT", "output": "LQR_OUTPUT"}

DESCRIPTION = (
    "LQR state-feedback controller for the TWIP plant: balance, position or speed tracking and "
    "yaw; measured states and references in, saturated wheel torques out. Native C"
)


def _c_double(value: float) -> str:
    # repr round-trips; C reads "15.0" and "1e-05" exactly as Python wrote them.
    return repr(float(value))


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _table_sources(starts: Mapping[str, float | bool], model_identifier: str) -> dict[str, str]:
    header = [
        "/* Generated by twip_fmu/build/native/controller.py from "
        "twip_fmu/model/controller_variables.py. */",
        "#ifndef TWIP_LQR_TABLE_H",
        "#define TWIP_LQR_TABLE_H",
        "",
        f'#define LQR_MODEL_IDENTIFIER "{model_identifier}"',
        f'#define LQR_GUID "{_GUID_PLACEHOLDER}"',
        f"#define LQR_N_VARIABLES {len(CONTROLLER_VARIABLES)}",
        *(f"#define LQR_VR_{v.name} {vr}" for vr, v in enumerate(CONTROLLER_VARIABLES)),
        "",
        "#endif",
        "",
    ]
    rows = []
    for v in CONTROLLER_VARIABLES:
        start = float(starts.get(v.name, v.start))
        rows.append(
            f"    {{{_c_string(v.name)}, {_CAUSALITY[v.causality]}, "
            f"{'LQR_BOOLEAN' if v.type == 'Boolean' else 'LQR_REAL'}, {_c_double(start)}, "
            f"{int(v.min is not None)}, {int(v.min_exclusive)}, {int(v.max is not None)}, "
            f"{_c_double(v.min or 0.0)}, {_c_double(v.max or 0.0)}, {_c_string(v.unit or '')}}},"
        )
    table = [
        "/* Generated by twip_fmu/build/native/controller.py: the controller's variable table "
        "with the build's start values. */",
        '#include "twip_lqr.h"',
        "",
        "const lqr_variable lqr_variables[LQR_N_VARIABLES] = {",
        *rows,
        "};",
        "",
    ]
    return {"twip_lqr_table.h": "\n".join(header), "twip_lqr_table.c": "\n".join(table)}


def generate_sources(
    starts: Mapping[str, float | bool], fmi_version: int = 2
) -> tuple[str, dict[str, bytes]]:
    """``(guid, {file name: content})`` of everything that goes into ``sources/`` of the FMI
    ``fmi_version`` controller (the FMI 3.0 one without ``buildDescription.xml``)."""
    identifier, static = (
        (MODEL_IDENTIFIER, STATIC_FILES)
        if fmi_version == 2
        else (MODEL_IDENTIFIER_FMI3, STATIC_FILES_FMI3)
    )
    return hashed_sources(
        _table_sources(starts, identifier), static, "twip_lqr_table.h", _GUID_PLACEHOLDER
    )


def _checked_starts(design: LqrDesign) -> dict[str, float | bool]:
    by_name: dict[str, Variable] = {v.name: v for v in CONTROLLER_VARIABLES}
    starts = design.fmu_start_values()
    problems = [
        why
        for name, value in starts.items()
        if (why := by_name[name].check(float(value))) is not None
    ]
    if problems:
        raise ValueError("invalid controller start values: " + "; ".join(problems))
    return {
        name: (bool(value) if by_name[name].type == "Boolean" else float(value))
        for name, value in starts.items()
    }


def model_description(guid: str, starts: Mapping[str, float | bool]) -> ET.Element:
    """The controller's model description (the Python controller's variables), with the
    native binary's capabilities and ``SourceFiles``."""
    root = build_model_description(
        model_name="TWIP_LQR",
        guid=guid,
        co_simulation={
            "modelIdentifier": MODEL_IDENTIFIER,
            "needsExecutionTool": "false",
            "canHandleVariableCommunicationStepSize": "true",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canRunAsynchronuously": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canNotUseMemoryManagementFunctions": "false",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
        log_categories=LOG_CATEGORIES,
        starts=starts,
        experiment=EXPERIMENT,
        description=DESCRIPTION,
        generation_tool=f"twip-fmu {__version__} (native C, twip_fmu.build.native.controller)",
        variables=CONTROLLER_VARIABLES,
    )
    co_sim = root.find("CoSimulation")
    assert co_sim is not None
    files = ET.SubElement(co_sim, "SourceFiles")
    for name in C_FILES:
        ET.SubElement(files, "File", {"name": name})
    ET.indent(root)
    return root


# The controller has no events and never returns early: the plant's flags otherwise (a key
# that is overridden keeps its place, so the attribute order is the plant's).
_CO_SIMULATION_FMI3 = {
    "modelIdentifier": MODEL_IDENTIFIER_FMI3,
    **CO_SIMULATION,
    "mightReturnEarlyFromDoStep": "false",
    "hasEventMode": "false",
}


def fmi3_model_description(guid: str, starts: Mapping[str, float | bool]) -> ET.Element:
    """The FMI 3.0 controller's model description, written from the FMI 2.0 one
    (``model_description``) so that both come from one table."""
    fmi2 = model_description(guid, starts)
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "3.0",
            "modelName": fmi2.get("modelName", ""),
            "instantiationToken": guid,
            "description": fmi2.get("description", ""),
            "generationTool": (
                f"twip-fmu {__version__} (native C, FMI 3.0, twip_fmu.build.native.controller)"
            ),
            "generationDateAndTime": fmi2.get("generationDateAndTime", ""),
            "variableNamingConvention": fmi2.get("variableNamingConvention", "flat"),
        },
    )
    ET.SubElement(root, "CoSimulation", _CO_SIMULATION_FMI3)
    adopt_fmi2_sections(fmi2, root)
    vr_of_index = fmi3_variables(fmi2, ET.SubElement(root, "ModelVariables"), TIME_VR)
    fmi3_structure(fmi2, root, vr_of_index)
    ET.indent(root)
    return root


def build_native_controller_fmu(
    output: Path | str | None = None,
    design: LqrDesign | None = None,
    *,
    win64: bool | None = None,
    fmi_version: int = 2,
) -> Path:
    """Write the native controller FMU with ``design``'s gains, limit and mode as start values
    (default ``design_lqr()``); ``fmi_version`` 2 (``TWIP_LQR_native``, default output
    ``DEFAULT_OUTPUT``) or 3 (``TWIP_LQR_fmi3``, ``DEFAULT_OUTPUT_FMI3``); ``win64``: also
    cross-compile the DLL (``None``: if MinGW is installed). Raises ``ValueError`` for a design
    the controller would refuse or another FMI version."""
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(
            f"fmi_version = {fmi_version!r}; valid: {', '.join(map(str, FMI_VERSIONS))}"
        )
    starts = _checked_starts(design or design_lqr())
    guid, files = generate_sources(starts, fmi_version)
    if fmi_version == 2:
        identifier, default, c_files = MODEL_IDENTIFIER, DEFAULT_OUTPUT, C_FILES
        description = model_description(guid, starts)
        targets = win64_targets(win64, LINUX64, WIN64)
    else:
        identifier, default, c_files = MODEL_IDENTIFIER_FMI3, DEFAULT_OUTPUT_FMI3, C_FILES_FMI3
        description = fmi3_model_description(guid, starts)
        files["buildDescription.xml"] = to_bytes(
            build_description(MODEL_IDENTIFIER_FMI3, C_FILES_FMI3)
        )
        targets = win64_targets(win64, LINUX64_FMI3, WIN64_FMI3)
    return package_fmu(
        Path(output) if output is not None else default,
        identifier,
        files,
        c_files,
        targets,
        metadata={"modelDescription.xml": to_bytes(description)},
        documentation=controller_documentation_html(design or design_lqr()),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m twip_fmu.build.native.controller [-o FMU] [--fmi 2|3] [--params FILE.ssv]
    [--mode M] [--tau-max N] [--no-win64]``: user errors exit 2 with one message."""
    from twip_fmu.analysis.linearize import parameters_from
    from twip_fmu.build.controller import add_design_arguments
    from twip_fmu.build.fmu import add_out_option, check_output_file
    from twip_fmu.io.console import fail
    from twip_fmu.io.ssv import SsvError, read_params_option
    from twip_fmu.model.physics import TABLE1

    parser = argparse.ArgumentParser(
        prog="python -m twip_fmu.build.native.controller",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_out_option(
        parser, f"FMU to write (default {DEFAULT_OUTPUT}, with --fmi 3 {DEFAULT_OUTPUT_FMI3})"
    )
    parser.add_argument(
        "--fmi",
        type=int,
        choices=FMI_VERSIONS,
        default=2,
        help="FMI version: 2 (default, TWIP_LQR_native) or 3 (TWIP_LQR_fmi3)",
    )
    add_design_arguments(parser)
    add_no_win64_option(parser)
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = DEFAULT_OUTPUT_FMI3 if args.fmi == 3 else DEFAULT_OUTPUT
    if (why := check_output_file(args.out)) is not None:
        return fail(why)
    try:
        params = parameters_from(read_params_option(args.params)) if args.params else TABLE1
    except SsvError as error:
        return fail(str(error))
    except OSError as error:
        return fail(
            f"--params {args.params}: cannot read it ({error.strerror}); give an existing .ssv file"
        )
    try:
        design = design_lqr(params, mode=args.mode, tau_max=args.tau_max)
        path = build_native_controller_fmu(
            args.out, design, win64=False if args.no_win64 else None, fmi_version=args.fmi
        )
    except (ValueError, ArithmeticError) as error:
        return fail(f"no controller for --tau-max {args.tau_max:g} and this parameter set: {error}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

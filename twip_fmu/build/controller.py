"""The LQR controller FMU (``TWIP_LQR``): its documentation, its variable table as Markdown, its
build from an ``LqrDesign`` and the command ``twip-fmu build-controller``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.build.documentation import controller_documentation_html
from twip_fmu.build.fmu import add_out_option
from twip_fmu.control.lqr import MODES, LqrDesign, design_lqr
from twip_fmu.io.options import add_file_option, add_params_option
from twip_fmu.model.controller_variables import (
    CONTROLLER_VARIABLES,
    DEFAULT_TAU_MAX,
)
from twip_fmu.model.physics import TABLE1

DEFAULT_CONTROLLER_FMU = Path("dist") / "TWIP_LQR.fmu"


# ---------------------------------------------------------------------------------------------
# The controller FMU


def controller_variable_table_markdown(design: LqrDesign | None = None) -> str:
    """The controller's variable table for the README, with the design's start values."""
    design = design or design_lqr()
    starts = design.fmu_start_values()
    lines = [
        "| vr | name | causality | unit | start | range | description |",
        "|---:|---|---|---|---|---|---|",
    ]
    for vr, v in enumerate(CONTROLLER_VARIABLES):
        start = starts.get(v.name, v.start)
        shown = (
            "(calculated)"
            if v.initial == "calculated"
            else str(bool(start)).lower()
            if v.type == "Boolean"
            else f"{start:.6g}"
        )
        rng = v.valid_range() if (v.min is not None or v.max is not None) else ""
        cells = (f"`{v.name}`", v.causality, v.unit or "", shown, rng, v.description)
        lines.append(f"| {vr} | " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def build_controller_fmu(
    output: Path | str = DEFAULT_CONTROLLER_FMU, design: LqrDesign | None = None
) -> Path:
    """Build the controller FMU with ``design``'s gains, limit and mode as its start values
    (default: ``design_lqr()``, position tracking for Table 1)."""
    from twip_fmu.build.fmu import build_fmu
    from twip_fmu.build.model_description import Experiment

    design = design or design_lqr()
    return build_fmu(
        output,
        design.fmu_start_values(),
        slave_class="TWIP_LQR",
        experiment=Experiment(stop_time=5.0, step_size=1e-3),
        variables=CONTROLLER_VARIABLES,
        slave_module="fmu.controller",
        documentation=controller_documentation_html(design),
    )


# ---------------------------------------------------------------------------------------------
# Command line: ``twip-fmu build-controller``


def add_design_arguments(parser: argparse.ArgumentParser) -> None:
    """``--params``, ``--mode`` and ``--tau-max``: the options of the LQR design, which
    ``build-controller`` and the native controller's ``main`` both take."""
    add_params_option(parser, "design for this SSP parameter set (default: Table 1)")
    parser.add_argument(
        "--mode",
        choices=MODES,
        default="position",
        help="track a position (x_ref) or a speed (v_ref); default position",
    )
    parser.add_argument(
        "--tau-max",
        type=float,
        default=DEFAULT_TAU_MAX,
        metavar="N.m",
        help=f"torque limit of each wheel (default {DEFAULT_TAU_MAX:g})",
    )


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``build-controller [-o FMU] [--params FILE.ssv] [--mode M] [--tau-max N]
    [--json FILE]``; the one-line summary is the command line's (``twip_fmu.cli.main``)."""
    parser = subparsers.add_parser(
        "build-controller",
        description="Design the LQR balancing controller for a parameter set, print the design "
        "and build the controller FMU with its gains as start values.",
    )
    add_out_option(
        parser, f"FMU to write (default {DEFAULT_CONTROLLER_FMU})", default=DEFAULT_CONTROLLER_FMU
    )
    add_design_arguments(parser)
    add_file_option(parser, "--json", "also write the design (gains, poles, weights) as JSON")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """``twip-fmu build-controller``: every user error exits 2 with one message, before anything
    is written (outputs are checked first; the FMU is written under a temporary name)."""
    import json

    from twip_fmu.analysis.linearize import parameters_from
    from twip_fmu.build.fmu import check_output_file, read_params_file
    from twip_fmu.io.console import fail

    for target, what in ((args.out, "FMU"), (args.json, "JSON")):
        if target is not None and (why := check_output_file(target, what)) is not None:
            return fail(why)
    try:
        values = read_params_file(args.params) if args.params else None
    except ValueError as error:
        return fail(str(error))
    params = parameters_from(values) if values is not None else TABLE1
    try:
        design = design_lqr(params, mode=args.mode, tau_max=args.tau_max)
        # The FMU's own checks on its start values (the gains' and tau_max's ranges), before
        # anything is printed or written.
        _check_start_values(design)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as error:
        return fail(f"no controller for --tau-max {args.tau_max:g} and this parameter set: {error}")
    print(design.describe())
    try:
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            part = args.json.with_name(f".{args.json.name}.part")
            try:
                part.write_text(json.dumps(design.to_dict(), indent=1) + "\n", encoding="utf-8")
                part.replace(args.json)
            finally:
                part.unlink(missing_ok=True)
            print(f"wrote {args.json}")
        print(f"wrote {build_controller_fmu(args.out, design)}")
    except OSError as error:
        return fail(f"{error.filename}: cannot write it ({error.strerror})")
    return 0


def _check_start_values(design: LqrDesign) -> None:
    """A ValueError naming every start value of ``design`` the controller FMU would refuse."""
    by_name = {v.name: v for v in CONTROLLER_VARIABLES}
    problems = [
        why
        for name, value in design.fmu_start_values().items()
        if (why := by_name[name].check(float(value))) is not None
    ]
    if problems:
        raise ValueError("; ".join(problems))

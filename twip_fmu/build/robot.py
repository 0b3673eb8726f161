"""The motor FMU (``TWIP_motor``): the robot with DC motors, sensors, slope and pushes, built
with pythonfmu from ``twip_fmu.model.robot_variables``, and its SSP package
(``python -m twip_fmu.build.robot``, ``twip-fmu build-motor``)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from twip_fmu.build.fmu import add_out_option, build_fmu, check_output_file, read_params_file
from twip_fmu.build.model_description import Experiment
from twip_fmu.io.options import add_params_option
from twip_fmu.model.integrator import DEFAULT_TOLERANCE
from twip_fmu.model.robot_variables import ROBOT_VARIABLES

MOTOR_MODEL = "TWIP_motor"
DEFAULT_MOTOR_FMU = Path("dist") / f"{MOTOR_MODEL}.fmu"


def build_motor_fmu(
    output: Path | str = DEFAULT_MOTOR_FMU, starts: Mapping[str, float] | None = None
) -> Path:
    """Write the motor FMU to ``output``; ``starts`` (e.g. a parameter set read from an .ssv
    file) replace the table's start values."""
    from twip_fmu.build.documentation import motor_documentation_html

    return build_fmu(
        output,
        starts,
        slave_class=MOTOR_MODEL,
        slave_module="fmu.robot",
        variables=ROBOT_VARIABLES,
        experiment=Experiment(stop_time=5.0, tolerance=DEFAULT_TOLERANCE),
        documentation=motor_documentation_html(),
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_out_option(
        parser,
        f"FMU to write (default {DEFAULT_MOTOR_FMU}); its SSP package goes beside it",
        default=DEFAULT_MOTOR_FMU,
    )
    add_params_option(
        parser,
        "parameter set of the motor FMU (e.g. scenarios/params/nxtway_gs.ssv) whose values "
        "become its start values",
    )


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``build-motor [-o FMU] [--params FILE.ssv]``."""
    parser = subparsers.add_parser(
        "build-motor",
        description="Build the motor FMU (voltages in; states, motor quantities and sensors out) "
        "and its SSP package beside it.",
    )
    add_arguments(parser)
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Build the motor FMU and its SSP package; a user error prints one line and returns 2
    before anything is written."""
    from twip_fmu.build.ssp import build_ssp
    from twip_fmu.io.console import fail

    try:
        starts = read_params_file(args.params, ROBOT_VARIABLES)
    except ValueError as error:
        return fail(str(error))
    output = Path(args.out)
    for target, what in ((output, "FMU"), (output.with_suffix(".ssp"), "SSP package")):
        if (why := check_output_file(target, what)) is not None:
            return fail(f"-o: {why}")
    try:
        path = build_motor_fmu(output, starts)
        print(f"wrote {path}")
        ssp = build_ssp(path, output.with_suffix(".ssp"), args.params)
    except OSError as error:
        return fail(f"-o {output}: {error.strerror} ({error.filename})")
    print(f"wrote {ssp}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from twip_fmu.io.console import script_main

    parser = argparse.ArgumentParser(prog="python -m twip_fmu.build.robot", description=__doc__)
    add_arguments(parser)
    return script_main(parser, run, argv)


if __name__ == "__main__":
    raise SystemExit(main())

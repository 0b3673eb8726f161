"""The motor controller FMU (``TWIP_motor_LQR``): its build from a ``VoltageLqrDesign`` and the
command ``twip-fmu build-motor-controller``."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.build.fmu import add_out_option
from twip_fmu.control.voltage_lqr import (
    NXT_SAMPLE_TIME,
    VoltageLqrDesign,
    design_voltage_lqr,
    robot_parameters_from,
)
from twip_fmu.io.options import add_params_option
from twip_fmu.model.motor_controller_variables import (
    MOTOR_CONTROLLER_BY_NAME,
    MOTOR_CONTROLLER_VARIABLES,
)

MOTOR_CONTROLLER_MODEL = "TWIP_motor_LQR"
DEFAULT_MOTOR_CONTROLLER_FMU = Path("dist") / f"{MOTOR_CONTROLLER_MODEL}.fmu"

_PAGE = """\
# TWIP_motor_LQR: voltage LQR balancing controller for TWIP_motor

FMI 2.0 Co-Simulation FMU (pythonfmu). It estimates the robot's states from the motor FMU's
sensor outputs (gyro, accelerometer, encoder counts; connect them by equal names), and outputs
the motor voltages `v_L`, `v_R` of a discrete-time LQR design that includes its own one step of
delay, saturated at `V_max`. The estimate is output too (`*_est`).

## Design of the start values

```
{design}
```

## Variables

{table}
"""


def check_start_values(starts: Mapping[str, float]) -> None:
    """A ValueError naming every start value the controller FMU would refuse."""
    problems = []
    for name, value in starts.items():
        var = MOTOR_CONTROLLER_BY_NAME.get(name)
        if var is None:
            problems.append(f"{name!r} is not a variable of {MOTOR_CONTROLLER_MODEL}")
        elif (why := var.check(float(value))) is not None:
            problems.append(why)
    if problems:
        raise ValueError("; ".join(problems))


def build_motor_controller_fmu(
    output: Path | str = DEFAULT_MOTOR_CONTROLLER_FMU,
    design: VoltageLqrDesign | None = None,
    estimator: Mapping[str, float] | None = None,
) -> Path:
    """Build the controller FMU with ``design``'s gains, limit and robot (default:
    ``design_voltage_lqr()`` for the motor FMU's defaults) and ``estimator``'s constants as its
    start values."""
    from twip_fmu.build.documentation import render_page, variable_table_markdown
    from twip_fmu.build.fmu import build_fmu
    from twip_fmu.build.model_description import Experiment

    design = design or design_voltage_lqr()
    starts = design.fmu_start_values(estimator)
    check_start_values(starts)
    page = _PAGE.format(
        design=design.describe(), table=variable_table_markdown(MOTOR_CONTROLLER_VARIABLES)
    )
    return build_fmu(
        output,
        starts,
        slave_class=MOTOR_CONTROLLER_MODEL,
        experiment=Experiment(stop_time=5.0, step_size=design.sample_time),
        variables=MOTOR_CONTROLLER_VARIABLES,
        slave_module="fmu.motor_controller",
        documentation=render_page(f"{MOTOR_CONTROLLER_MODEL} FMU", page),
    )


# ---------------------------------------------------------------------------------------------
# Command line: ``twip-fmu build-motor-controller``


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``build-motor-controller [-o FMU] [--params FILE.ssv] [--v-max V] [--step S]``."""
    parser = subparsers.add_parser(
        "build-motor-controller",
        description="Design the voltage LQR for a motor-driven robot (its parameter set read "
        "with the motor FMU's table), print it and build the controller FMU TWIP_motor_LQR "
        "with its gains, the robot's R, L and enc_cpr as start values.",
    )
    add_out_option(
        parser,
        f"FMU to write (default {DEFAULT_MOTOR_CONTROLLER_FMU})",
        default=DEFAULT_MOTOR_CONTROLLER_FMU,
    )
    add_params_option(
        parser,
        "design for this parameter set of the motor FMU (default: its defaults, Table 1 with the "
        "assumed motor)",
    )
    parser.add_argument(
        "--v-max", type=float, metavar="V", help="voltage limit (default: the robot's V_max)"
    )
    parser.add_argument(
        "--step",
        type=float,
        default=NXT_SAMPLE_TIME,
        metavar="S",
        help=f"sample time = communication step [s] (default {NXT_SAMPLE_TIME:g}, the NXTway-GS's)",
    )
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """Every user error exits 2 with one message before anything is written."""
    from twip_fmu.build.fmu import check_output_file, read_params_file
    from twip_fmu.io.console import fail
    from twip_fmu.model.robot_variables import ROBOT_VARIABLES

    if (why := check_output_file(args.out, "FMU")) is not None:
        return fail(why)
    try:
        values = read_params_file(args.params, ROBOT_VARIABLES)
    except ValueError as error:
        return fail(str(error))
    estimator = {"enc_cpr": values["enc_cpr"]} if "enc_cpr" in values else {}
    try:
        design = design_voltage_lqr(
            robot_parameters_from(values), v_max=args.v_max, sample_time=args.step
        )
        check_start_values(design.fmu_start_values(estimator))
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as error:
        return fail(f"no voltage controller for this parameter set and options: {error}")
    print(design.describe())
    try:
        print(f"wrote {build_motor_controller_fmu(args.out, design, estimator)}")
    except OSError as error:
        return fail(f"{error.filename}: cannot write it ({error.strerror})")
    return 0

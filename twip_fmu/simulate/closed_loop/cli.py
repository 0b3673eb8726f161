"""The commands ``twip-fmu closed-loop`` and ``twip-fmu recovery-limit``."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twip_fmu.control.lqr import design_lqr
from twip_fmu.io.options import add_params_option
from twip_fmu.model.controller_variables import DEFAULT_TAU_MAX
from twip_fmu.simulate.closed_loop.format import (
    DEFAULT_OUT,
    ClosedLoopScenario,
    ClosedLoopScenarioError,
    closed_loop_files,
    load_any_closed_loop,
)
from twip_fmu.simulate.closed_loop.runner import run_closed_loop
from twip_fmu.simulate.cosim import (
    ClosedLoop,
    CosimError,
    CosimResult,
    largest_recoverable_tilt,
)
from twip_fmu.simulate.options import add_fmu_options, add_out_folder
from twip_fmu.simulate.timegrid import grid_steps

if TYPE_CHECKING:
    # motor_loop imports this package (its common module): it is imported where it runs.
    from twip_fmu.simulate.motor_loop import MotorLoopScenario


def add_parser(subparsers: Any) -> None:
    """Register ``closed-loop SCENARIO... [--fmu] [--controller] [--params] [--out] [--show]``
    and ``recovery-limit [--fmu] [--controller] [--params] [--tau-max] [--step]
    [--horizon]``; the one-line summaries are the command line's (``twip_fmu.cli.main``)."""
    from twip_fmu.io.shipped import examples_dir
    from twip_fmu.simulate.motor_loop import DEFAULT_MOTOR_CONTROLLER, DEFAULT_MOTOR_PLANT

    closed = subparsers.add_parser(
        "closed-loop",
        description="Run closed-loop scenario files (or every *.toml of a folder; default the "
        "shipped examples' closed_loop/) with the plant and controller FMUs; write "
        "CSV and PNG, print a summary.",
    )
    closed.add_argument(
        "scenarios",
        type=Path,
        nargs="*",
        metavar="SCENARIO",
        help=f"scenario files or folders (default {examples_dir() / 'closed_loop'})",
    )
    _fmu_options(closed)
    add_out_folder(closed, DEFAULT_OUT, "the CSV and PNG files")
    closed.add_argument("--show", action="store_true", help="also open the plots in a window")
    closed.add_argument(
        "--motor-fmu",
        type=Path,
        default=DEFAULT_MOTOR_PLANT,
        help=f'motor FMU of the plant = "motor" scenarios (default {DEFAULT_MOTOR_PLANT})',
    )
    closed.add_argument(
        "--motor-controller",
        type=Path,
        default=DEFAULT_MOTOR_CONTROLLER,
        help=f"their controller FMU (default {DEFAULT_MOTOR_CONTROLLER})",
    )
    closed.set_defaults(run=run)

    limit = subparsers.add_parser(
        "recovery-limit",
        description="Bisect, with the co-simulation, the largest initial tilt (at rest) from "
        "which the default LQR design and its torque limit bring the robot upright.",
    )
    _fmu_options(limit)
    limit.add_argument(
        "--tau-max",
        type=float,
        default=DEFAULT_TAU_MAX,
        metavar="N.m",
        help=f"torque limit of each wheel (default {DEFAULT_TAU_MAX:g})",
    )
    limit.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    limit.add_argument(
        "--horizon", type=float, default=8.0, help="time allowed to settle [s] (default 8)"
    )
    limit.set_defaults(run=run_recovery_limit)


def _fmu_options(parser: argparse.ArgumentParser) -> None:
    add_fmu_options(parser)
    # The option's first name, kept for scripts written before --fmu was every command's.
    parser.add_argument("--plant", type=Path, dest="fmu", help=argparse.SUPPRESS)
    add_params_option(
        parser,
        "SSP parameter set applied to the plant, over the scenario's parameters and start "
        "values; the controller is designed for it",
    )


def _read_params(args: argparse.Namespace) -> dict[str, float] | str:
    """``--params``' values, or the message of why they cannot be read."""
    from twip_fmu.io.ssv import SsvError, read_params_option

    if args.params is None:
        return {}
    try:
        return read_params_option(args.params)
    except SsvError as error:
        return str(error)
    except OSError as error:
        return f"--params {args.params}: cannot read it ({error.strerror}); give a .ssv file"


def _fail(message: str) -> int:
    from twip_fmu.io.console import fail

    return fail(message)


def _missing_fmus(args: argparse.Namespace, torque: bool, motor: bool) -> str | None:
    """Every FMU the scenarios need that is not there, in one message, or ``None``."""
    needed = [(args.fmu, "build"), (args.controller, "build-controller")] if torque else []
    if motor:
        needed += [
            (args.motor_fmu, "build-motor"),
            (args.motor_controller, "build-motor-controller"),
        ]
    missing = [
        f"{path}: no such FMU; build it first with `twip-fmu {command} -o {path}`"
        for path, command in needed
        if not path.is_file()
    ]
    return "; ".join(missing) or None


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from twip_fmu.io.console import display_problem
    from twip_fmu.io.shipped import examples_dir
    from twip_fmu.io.ssv import SsvError

    if args.show and (why := display_problem()) is not None:
        return _fail(f"--show: {why}")
    files: list[Path] = []
    for item in args.scenarios or [examples_dir() / "closed_loop"]:
        files += closed_loop_files(item) if item.is_dir() else [item]
    if not files:
        return _fail("no closed-loop scenario files (*.toml)")
    params = _read_params(args)
    if isinstance(params, str):
        return _fail(params)
    try:
        loaded = [load_any_closed_loop(f) for f in files]  # all checked before the first run
    except (ClosedLoopScenarioError, SsvError) as error:
        return _fail(str(error))
    except OSError as error:
        return _fail(f"{error.filename}: {error.strerror}")
    from twip_fmu.simulate.motor_loop import MotorLoopScenario

    motor = [s for s in loaded if isinstance(s, MotorLoopScenario)]
    scenarios = [s for s in loaded if isinstance(s, ClosedLoopScenario)]
    if motor and params:
        return _fail(
            f"--params applies to the torque plant's closed loops; {motor[0].source} is a "
            'plant = "motor" scenario: set its parameters in the file'
        )
    if params:
        # --params comes last, as in `twip-fmu simulate`: over the file's parameters and start.
        scenarios = [
            dataclasses.replace(
                s,
                parameter_file=args.params,
                parameters={**s.parameters, **params},
                start={k: v for k, v in s.start.items() if k not in params},
            )
            for s in scenarios
        ]
    from twip_fmu.io.files import OutputError, check_outputs

    try:
        check_outputs(args.out, [s.name for s in loaded])
    except OutputError as error:
        return _fail(str(error))
    if (why := _missing_fmus(args, bool(scenarios), bool(motor))) is not None:
        return _fail(why)
    return _run_loaded(args, motor, scenarios)


def _run_loaded(
    args: argparse.Namespace,
    motor: Sequence[MotorLoopScenario],
    scenarios: Sequence[ClosedLoopScenario],
) -> int:
    """Run the checked scenarios, the motor FMU's first, printing each summary; the first that
    fails ends the command with its message."""
    from twip_fmu.io.files import OutputError
    from twip_fmu.simulate.motor_loop import MotorLoopError, run_motor_closed_loop

    motor_run = partial(
        run_motor_closed_loop, plant=args.motor_fmu, controller=args.motor_controller
    )
    torque_run = partial(run_closed_loop, plant=args.fmu, controller=args.controller)
    # Each scenario with the run of its plant and the errors of it that end the command.
    runs: list[tuple[Any, Callable[..., Any], tuple[type[Exception], ...]]] = [
        *((s, motor_run, (MotorLoopError, OutputError)) for s in motor),
        *((s, torque_run, (CosimError, OutputError)) for s in scenarios),
    ]
    for scenario, run_one, errors in runs:
        try:
            result = run_one(scenario, out_dir=args.out, show=args.show)
        except errors as error:
            return _fail(f"{scenario.source}: {error}")
        except OSError as error:
            return _fail(f"{scenario.source}: {error.filename or args.out}: {error.strerror}")
        print(result.summary(), flush=True)
    return 0


def run_recovery_limit(args: argparse.Namespace) -> int:
    if (why := _missing_fmus(args, torque=True, motor=False)) is not None:
        return _fail(why)
    read = _read_params(args)
    if isinstance(read, str):
        return _fail(read)
    params = read  # a dict from here on, also inside the class below

    class WithParameters(ClosedLoop):
        """The loop with --params under every run's plant start values (the bisection sets
        only phi)."""

        def run(self, **options: Any) -> CosimResult:
            options["plant_starts"] = {**params, **(options.get("plant_starts") or {})}
            return super().run(**options)

    try:
        grid_steps(args.horizon, args.step)
    except ValueError as error:
        return _fail(f"--horizon and --step: {error}")
    with WithParameters(args.fmu, args.controller) as loop:
        try:
            design = design_lqr(loop.plant_parameters(params), tau_max=args.tau_max)
        except ValueError as error:
            return _fail(f"--tau-max: {error}")
        try:
            limit = largest_recoverable_tilt(loop, design, step=args.step, horizon=args.horizon)
        except (CosimError, ValueError) as error:
            return _fail(str(error))
    print(
        f"the default LQR design with tau_max = {args.tau_max:g} N.m recovers from "
        f"phi0 = {limit.recovers:.4f} rad ({math.degrees(limit.recovers):.2f} deg) and not "
        f"from {limit.fails:.4f} rad ({limit.runs} co-simulations, {args.horizon:g} s each)"
    )
    return 0

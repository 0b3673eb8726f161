"""The commands whose options the ``twip-fmu`` command line itself declares: ``build``, ``ssp``,
``simulate``, ``run-all``, ``ssv-write``, ``examples``, ``animate`` and ``report``. Each
``add_*`` registers one command on the ``add_subparsers`` object: :func:`_command` makes it from
a function that declares the options and a ``run``, whose docstring is the command's
description; the library modules they call are imported when the command runs.
"""

from __future__ import annotations

import argparse
import functools
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from twip_fmu.build.native.options import add_native_options
from twip_fmu.io.console import display_problem, fail
from twip_fmu.io.options import add_params_option
from twip_fmu.io.shipped import examples_dir

Options = Callable[[argparse.ArgumentParser], None]


def _command(name: str) -> Callable[[Options], Callable[[Any], None]]:
    """``@_command(name)`` on a function that declares a command's options (and its ``run``):
    the function registering ``name`` on an ``add_subparsers`` object, described by the
    decorated function's docstring (argparse re-wraps it, so its line breaks do not matter)."""

    def register(options: Options) -> Callable[[Any], None]:
        @functools.wraps(options)
        def add(subparsers: Any) -> None:
            description = " ".join((options.__doc__ or "").split())
            options(subparsers.add_parser(name, description=description))

        return add

    return register


def report_option(parser: argparse.ArgumentParser) -> None:
    """``--report``: after the run, the HTML page over the output folder."""
    parser.add_argument(
        "--report",
        action="store_true",
        help="after the run, write OUT/index.html over the output folder "
        "(as `twip-fmu report OUT`)",
    )


def write_report(out_dir: Path) -> int:
    """``twip-fmu report out_dir`` after a run: 0, or 2 with the reason."""
    from twip_fmu.report.page import ReportError, build_report

    try:
        report = build_report(out_dir)
    except ReportError as error:
        return fail(f"--report: {error}")
    print(f"wrote {report.path} ({report.results} results)")
    return 0


# ---------------------------------------------------------------------------------------------
# build, ssp


@_command("build")
def add_build(parser: argparse.ArgumentParser) -> None:
    """Build the plant FMU. By default the Python (pythonfmu) FMU dist/TWIP.fmu and beside it
    the SSP package dist/TWIP.ssp; with --native the C FMU dist/TWIP_native.fmu (Co-Simulation
    and Model Exchange, linux64 and, with MinGW, win64 binaries, C sources), which needs no
    Python in the host."""
    from twip_fmu.build.fmu import PARAMS_HELP, add_out_option

    add_out_option(
        parser, "FMU to write (default dist/TWIP.fmu, with --native dist/TWIP_native.fmu)"
    )
    add_params_option(parser, PARAMS_HELP)
    native = parser.add_argument_group("the native FMU")
    native.add_argument("--native", action="store_true", help="build the C FMU instead")
    add_native_options(native)
    parser.set_defaults(run=_run_build)


def _run_build(args: argparse.Namespace) -> int:
    forwarded = [] if args.out is None else ["-o", str(args.out)]
    if args.params is not None:
        forwarded += ["--params", str(args.params)]
    if not args.native:
        for flag, given in (
            ("--no-win64", args.no_win64),
            ("--floor", args.floor),
            ("--fmi", args.fmi != 2),
        ):
            if given:
                return fail(f"{flag} is an option of the native FMU; add --native")
        from twip_fmu.build import fmu

        return fmu.main(forwarded)
    from twip_fmu.build.native import build

    return build.main(
        forwarded
        + ["--no-win64"] * args.no_win64
        + ["--floor"] * args.floor
        + ["--fmi", str(args.fmi)]
    )


@_command("ssp")
def add_ssp(parser: argparse.ArgumentParser) -> None:
    """Write the plant's SSP 1.0 package (the FMU with a parameter set bound), or with
    --controller the closed loop's (plant and LQR controller wired)."""
    from twip_fmu.build.ssp import add_arguments

    add_arguments(parser)


# ---------------------------------------------------------------------------------------------
# simulate, run-all


def _run_options(parser: argparse.ArgumentParser) -> None:
    from twip_fmu.simulate.scenario import DEFAULT_OUT, MOTOR, TORQUE

    parser.add_argument(
        "--fmu",
        type=Path,
        default=None,
        help=f'the torque plant\'s FMU, for the scenarios without plant = "motor" (default '
        f"{TORQUE.default_fmu})",
    )
    parser.add_argument(
        "--motor-fmu",
        type=Path,
        default=None,
        help=f'the motor FMU, for the scenarios with plant = "motor" (default {MOTOR.default_fmu})',
    )
    add_params_option(parser, "SSP parameter set applied as start values, over the scenario's")
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"folder for the CSV and PNG files (default {DEFAULT_OUT}/)",
    )


@_command("simulate")
def add_simulate(parser: argparse.ArgumentParser) -> None:
    """Run one scenario file (TOML: start values, input signals, stop time, plots) on the plant
    FMU (or, with plant = "motor", the motor FMU) with fmpy; write <out>/<name>.csv, .png and
    .json and print a summary. Exit status 1 if the run disagrees with its reference
    integration beyond its reference_tolerance."""
    parser.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    _run_options(parser)
    parser.add_argument("--show", action="store_true", help="also open the plot in a window")
    parser.set_defaults(run=_run_scenarios)


@_command("run-all")
def add_run_all(parser: argparse.ArgumentParser) -> None:
    """Run every scenario file (*.toml) of a folder, by default the examples shipped with the
    package (`twip-fmu examples DIR` copies them out for editing; the motor FMU's are in its
    motor/ folder: --scenarios DIR/motor). Exit status 1 if a run disagrees with its reference
    integration beyond its reference_tolerance."""
    _run_options(parser)
    parser.add_argument(
        "--scenarios",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder of scenario files (default: the shipped examples)",
    )
    parser.set_defaults(run=_run_scenarios)


def _run_scenarios(args: argparse.Namespace) -> int:
    from twip_fmu.io.files import ScenarioError, ScenarioRunError, check_outputs
    from twip_fmu.io.ssv import SsvError, read_parameter_file
    from twip_fmu.simulate.scenario import MODELS, load_scenario, run_scenario, scenario_files

    show = getattr(args, "show", False)
    if show and (why := display_problem()) is not None:
        return fail(f"--show: {why}")
    if args.command == "simulate":
        files = [args.scenario]
    else:
        folder = args.scenarios if args.scenarios is not None else examples_dir()
        if not folder.is_dir():
            return fail(
                f"--scenarios {folder}: not a folder; give a folder of scenario files (*.toml)"
            )
        files = scenario_files(folder)
        if not files:
            return fail(f"no scenario files (*.toml) in {folder}")
    # Everything is read and checked before the first run, so a bad file leaves no output.
    try:
        params = read_parameter_file(args.params) if args.params is not None else None
        scenarios = [load_scenario(f) for f in files]
        check_outputs(args.out, [s.name for s in scenarios])
    except (ScenarioError, SsvError) as error:
        return fail(str(error))
    except OSError as error:
        return fail(os_error(error))
    given = {"torque": args.fmu, "motor": args.motor_fmu}
    fmus = {m: given[m] or MODELS[m].default_fmu for m in MODELS}
    if args.command == "simulate":
        model = scenarios[0].kind
        unused = [MODELS[m].option for m, path in given.items() if path and m != model.name]
        if unused:
            return fail(
                f"{unused[0]} names the FMU of another plant; {args.scenario} runs on the "
                f'{model.name} FMU (plant = "{model.name}"): give it with {model.option}'
            )
    for model in dict.fromkeys(s.kind for s in scenarios):
        if not fmus[model.name].is_file():
            return fail(
                f"{fmus[model.name]}: no such FMU; build it first with "
                f"{model.build.format(fmu=fmus[model.name])}, or name it with {model.option}"
            )
    results = []
    disagree = []
    for scenario in scenarios:
        try:
            result = run_scenario(
                scenario,
                fmu=fmus[scenario.plant],
                out_dir=args.out,
                params=params,
                show=show,
            )
        except (ScenarioError, ScenarioRunError) as error:
            return fail(f"{scenario.source}: {error}")
        except OSError as error:
            return fail(f"{scenario.source}: {os_error(error)}")
        print(result.summary(), flush=True)
        results.append(result)
        if result.reference_check is not None and not result.reference_check.passed:
            disagree.append(scenario.name)
    if len(results) > 1:
        print(f"\n{len(results)} scenarios: plots and CSV files are in {args.out.resolve()}/")
    if disagree:
        # Status 1, not fail's 2: the runs completed and were written; a check failed.
        fail(
            f"{', '.join(disagree)}: the FMU's states differ from the reference integration "
            "beyond the scenario's reference_tolerance (see the summary above)"
        )
        return 1
    return 0


def os_error(error: OSError) -> str:
    """``file: reason`` of an OSError, for a file the user named."""
    what = {IsADirectoryError: "a folder, not a file", FileNotFoundError: "no such file"}
    reason = what.get(type(error), error.strerror or str(error))
    return f"{error.filename}: {reason}" if error.filename else reason


# ---------------------------------------------------------------------------------------------
# ssv-write


_TABLE1_COMMENT = (
    "The paper's Table 1 (Muhammad et al., CIMSim 2011), all parameters in the units of the FMU, "
    "written by twip-fmu ssv-write from the variable table."
)


@_command("ssv-write")
def add_ssv_write(parser: argparse.ArgumentParser) -> None:
    """Write an SSP 1.0 parameter file (.ssv) in the FMU's units: the paper's Table 1,
    overridden by the values of --params BASE.ssv, then by each --set NAME=VALUE. Every value
    is checked against the FMU's variable table before anything is written."""
    parser.add_argument("output", type=Path, metavar="OUT.ssv")
    add_params_option(parser, "start from this parameter file's values instead of Table 1's")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter or initial state in the FMU's unit (repeat it), e.g. "
        "--set m_B=20 --set phi=0.05",
    )
    parser.add_argument("--name", help="name of the parameter set (default: the file's stem)")
    parser.set_defaults(run=_run_ssv_write)


def _run_ssv_write(args: argparse.Namespace) -> int:
    from twip_fmu.io.ssv import SETTABLE, SsvError, read_params_option, write_ssv
    from twip_fmu.model.variables import PARAMETERS

    values = {v.name: float(v.start) for v in PARAMETERS}
    if args.params is not None:
        try:
            values |= read_params_option(args.params)
        except SsvError as error:
            return fail(str(error))
        except OSError as error:
            return fail(f"--params {os_error(error)}")
    problems = []
    for item in args.set:
        name, equals, text = item.partition("=")
        name = name.strip()
        variable = SETTABLE.get(name)
        if not equals or variable is None or variable.causality == "input":
            choices = ", ".join(n for n, v in SETTABLE.items() if v.causality != "input")
            problems.append(f"--set {item!r}: give NAME=VALUE with NAME one of {choices}")
            continue
        try:
            value = float(text)
        except ValueError:
            problems.append(
                f"--set {item!r}: {text.strip()!r} is not a number "
                f"(in {variable.unit or 'no unit'})"
            )
            continue
        if (why := variable.check(value)) is not None:
            problems.append(f"--set {item!r}: {why}")
        values[name] = value
    if problems:
        return fail("; ".join(problems))
    comment = (
        _TABLE1_COMMENT
        if not args.set and args.params is None
        else (
            "Written by twip-fmu ssv-write: Table 1 (Muhammad et al., CIMSim 2011)"
            + (f", then {args.params.name}" if args.params is not None else "")
            + (", then " + ", ".join(args.set) if args.set else "")
            + "; values in the FMU's units."
        )
    )
    name = (
        args.name if args.name is not None else ("table1" if comment is _TABLE1_COMMENT else None)
    )
    try:
        write_ssv(args.output, values, name=name, comment=comment)
    except SsvError as error:
        return fail(str(error))
    except OSError as error:
        return fail(
            f"{args.output}: cannot write it ({error.strerror}); give a file path in a "
            "folder you can write to"
        )
    print(f"wrote {args.output}")
    return 0


# ---------------------------------------------------------------------------------------------
# examples


@_command("examples")
def add_examples(parser: argparse.ArgumentParser) -> None:
    """Copy the scenarios shipped with the package (open-loop *.toml, closed_loop/, sweeps/,
    params/) into a folder, to edit and run them: `twip-fmu simulate DIR/positive_tilt.toml`,
    `twip-fmu sweep DIR/sweeps/fall_time_grid.toml`. Their relative paths stay valid."""
    parser.add_argument(
        "folder", type=Path, metavar="DIR", help="folder to create (or an empty one)"
    )
    parser.set_defaults(run=_run_examples)


def _run_examples(args: argparse.Namespace) -> int:
    target: Path = args.folder
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        return fail(
            f"{target}: exists and is not an empty folder; give a new folder, so that "
            "no file of yours is overwritten"
        )
    source = examples_dir()
    try:
        shutil.copytree(
            source,
            target,
            dirs_exist_ok=True,
            ignore=shutil.ignore_patterns("__pycache__", "__init__.py"),
        )
    except OSError as error:
        return fail(f"{target}: cannot write it ({error.strerror}); give a writable folder")
    count = sum(1 for f in target.rglob("*") if f.is_file())
    print(f"copied {count} files to {target}")
    return 0


# ---------------------------------------------------------------------------------------------
# animate, report


@_command("animate")
def add_animate(parser: argparse.ArgumentParser) -> None:
    """Animate a result CSV (a scenario's or a closed loop's): the robot from the side and its
    path from above, as a GIF, an MP4 (needs ffmpeg) or one PNG frame."""
    from twip_fmu.report import animate

    animate.add_arguments(parser)
    parser.set_defaults(run=animate.run)


@_command("report")
def add_report(parser: argparse.ArgumentParser) -> None:
    """Write one self-contained HTML page over an output folder (results, figures, animations,
    interactive charts, sweeps), by default OUT/index.html."""
    from twip_fmu.report import page

    page.add_arguments(parser)
    parser.set_defaults(run=page.run)

"""``twip-fmu``: build the FMU, run scenarios, write parameter files.

    twip-fmu build [--params FILE.ssv] [-o dist/TWIP.fmu]
    twip-fmu simulate SCENARIO.toml [--fmu dist/TWIP.fmu] [--params FILE.ssv] [--out out/]
    twip-fmu run-all [--fmu dist/TWIP.fmu] [--params FILE.ssv] [--out out/] [--scenarios DIR]
    twip-fmu ssv-write OUT.ssv
    twip-fmu linearize [--params FILE.ssv] [--out FILE.json|FILE.npz]
    twip-fmu build-controller [-o dist/TWIP_LQR.fmu] [--params FILE.ssv] [--mode] [--tau-max]
    twip-fmu closed-loop [SCENARIO.toml|DIR ...] [--plant] [--controller] [--out] [--show]
    twip-fmu recovery-limit [...]
    twip-fmu sweep SPEC.toml [--fmu dist/TWIP.fmu] [--scheduler tcp://HOST:PORT] [--workers N]
                   [--out out/] [--no-progress]

Every subcommand is a thin layer over a library function (``build.main``,
``scenario.run_scenario``, ``ssv.write_ssv``). Exit statuses:

* 0: done.
* 2: a user error (a bad scenario or parameter file, an output that cannot be written, a run the
  FMU cannot compute with the values given), reported in one message that names the cause and
  what would be valid. Files are checked before anything runs, outputs are written under a
  temporary name and renamed when complete, so an error leaves no partial FMU, CSV or PNG.
* 130: interrupted (Ctrl-C, SIGINT): one line on stderr, no traceback; temporary folders (the
  unzipped FMUs) and partial outputs are removed on the way out.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from twip_fmu.build.fmu import DEFAULT_OUTPUT
from twip_fmu.io.console import fail, run_command
from twip_fmu.io.files import ScenarioError
from twip_fmu.simulate.scenario import DEFAULT_FMU, DEFAULT_OUT, SCENARIO_DIR

_TABLE1_COMMENT = (
    "The paper's Table 1 (Muhammad et al., CIMSim 2011), all parameters in the units of the FMU, "
    "written by twip-fmu ssv-write from the variable table."
)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twip-fmu",
        description="Build the TWIP FMU, run scenarios on it with fmpy, write SSP parameter sets.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    build = sub.add_parser("build", help="build the FMU")
    build.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT,
                       help=f"FMU to write (default {DEFAULT_OUTPUT})")
    build.add_argument("--params", type=Path, metavar="FILE.ssv",
                       help="SSP parameter set whose values become the FMU's start values")

    def run_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--fmu", type=Path, default=DEFAULT_FMU,
                       help=f"FMU to run (default {DEFAULT_FMU})")
        p.add_argument("--params", type=Path, metavar="FILE.ssv",
                       help="SSP parameter set applied as start values, over the scenario's")
        p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                       help=f"folder for the CSV and PNG files (default {DEFAULT_OUT}/)")

    simulate = sub.add_parser("simulate", help="run one scenario file")
    simulate.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    run_options(simulate)
    simulate.add_argument("--show", action="store_true", help="also open the plot in a window")

    run_all = sub.add_parser("run-all", help="run every shipped scenario")
    run_options(run_all)
    run_all.add_argument("--scenarios", type=Path, default=SCENARIO_DIR, metavar="DIR",
                         help=f"folder of scenario files (default {SCENARIO_DIR})")

    ssv_write = sub.add_parser("ssv-write", help="write the paper's Table 1 as an SSP .ssv file")
    ssv_write.add_argument("output", type=Path, metavar="OUT.ssv")

    # Subcommands that live with their library code: each registers itself with a `run`.
    from twip_fmu.analysis import linearize
    from twip_fmu.build import controller
    from twip_fmu.simulate import closed_loop
    from twip_fmu.sweep import cli as sweep

    linearize.add_parser(sub)
    controller.add_parser(sub)
    closed_loop.add_parser(sub)
    sweep.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status (module docstring)."""
    return run_command(_main, argv)


def _main(argv: Sequence[str] | None) -> int:
    args = _parser().parse_args(argv)
    if hasattr(args, "run"):
        return int(args.run(args))
    if args.command == "build":
        from twip_fmu.build.fmu import main as build_main

        forwarded = ["-o", str(args.output)]
        if args.params is not None:
            forwarded += ["--params", str(args.params)]
        return build_main(forwarded)
    if args.command == "ssv-write":
        from twip_fmu.io.ssv import write_ssv
        from twip_fmu.model.variables import PARAMETERS

        try:
            write_ssv(args.output, {v.name: float(v.start) for v in PARAMETERS},
                      name="table1", comment=_TABLE1_COMMENT)
        except OSError as error:
            return _fail(f"{args.output}: cannot write it ({error.strerror}); give a file path "
                         "in a folder you can write to")
        print(f"wrote {args.output}")
        return 0
    return _run(args)


def _run(args: argparse.Namespace) -> int:
    from twip_fmu.io.files import ScenarioRunError, check_outputs
    from twip_fmu.io.ssv import SsvError, read_ssv
    from twip_fmu.simulate.scenario import load_scenario, run_scenario, scenario_files

    if args.command == "simulate":
        files = [args.scenario]
    else:
        if not args.scenarios.is_dir():
            return _fail(f"--scenarios {args.scenarios}: not a folder; give a folder of "
                         "scenario files (*.toml)")
        files = scenario_files(args.scenarios)
        if not files:
            return _fail(f"no scenario files (*.toml) in {args.scenarios}")
    # Everything is read and checked before the first run, so a bad file leaves no output.
    try:
        params = read_ssv(args.params) if args.params is not None else None
        scenarios = [load_scenario(f) for f in files]
        check_outputs(args.out, [s.name for s in scenarios])
    except (ScenarioError, SsvError) as error:
        return _fail(str(error))
    except OSError as error:
        return _fail(_os_error(error))
    if not args.fmu.is_file():
        return _fail(f"{args.fmu}: no such FMU; build it first with `twip-fmu build -o {args.fmu}`")
    results = []
    for scenario in scenarios:
        try:
            result = run_scenario(scenario, fmu=args.fmu, out_dir=args.out, params=params,
                                  show=getattr(args, "show", False))
        except (ScenarioError, ScenarioRunError) as error:
            return _fail(f"{scenario.source}: {error}")
        except OSError as error:
            return _fail(f"{scenario.source}: {_os_error(error)}")
        print(result.summary(), flush=True)
        results.append(result)
    if len(results) > 1:
        print(f"\n{len(results)} scenarios: plots and CSV files are in {args.out.resolve()}/")
    return 0


def _fail(message: str) -> int:
    return fail(message)


def _os_error(error: OSError) -> str:
    """``file: reason`` of an OSError, for a file the user named."""
    what = {IsADirectoryError: "a folder, not a file", FileNotFoundError: "no such file"}
    reason = what.get(type(error), error.strerror or str(error))
    return f"{error.filename}: {reason}" if error.filename else reason


if __name__ == "__main__":
    raise SystemExit(main())

"""The command twip-fmu sweep SPEC."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from twip_fmu.io.files import OutputError
from twip_fmu.io.options import add_params_option
from twip_fmu.simulate.options import add_fmu_options, add_out_folder
from twip_fmu.simulate.scenario import DEFAULT_OUT
from twip_fmu.sweep.base import SweepError
from twip_fmu.sweep.execute import SweepInterrupted, run_sweep
from twip_fmu.sweep.outputs import SweepResult, check_output_paths, write_outputs
from twip_fmu.sweep.spec import load_sweep

# ---------------------------------------------------------------------------------------------
# Command line: ``twip-fmu sweep SPEC``


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``sweep SPEC [--fmu FMU] [--controller FMU] [--params FILE.ssv] [--scheduler
    tcp://HOST:PORT] [--workers N] [--out DIR] [--no-progress]`` (``subparsers`` of
    ``add_subparsers``); it runs :func:`run`. The one-line summary is the command line's."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "sweep",
        description="Run every case of a sweep spec (TOML) on Dask: a local cluster of one "
        "worker process per core, or an existing cluster. Writes <out>/<name>.csv, "
        ".parquet (with pyarrow) and .png.",
    )
    parser.add_argument("spec", type=Path, metavar="SPEC.toml")
    add_fmu_options(parser, " of a closed-loop sweep")
    add_params_option(
        parser,
        "SSP parameter set under every run: over the scenario's values, under the spec's "
        "[start] and the swept values",
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run on this Dask cluster instead of a local one",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    add_out_folder(parser, DEFAULT_OUT, "the table and plot")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)
    return parser


def run(args: argparse.Namespace) -> int:
    """``twip-fmu sweep``: 0 when the sweep ran (failed runs are rows of its table), 2 when the
    spec, the FMU, the options or the output folder are wrong, or the scheduler cannot be
    reached (checked before anything runs), 130 when interrupted (Ctrl-C): the runs that
    finished are written as ``<name>.partial.*``."""
    try:
        sweep = load_sweep(args.spec)
    except SweepError as error:
        return _fail(str(error))
    if args.params is not None:
        import dataclasses

        from twip_fmu.io.ssv import SsvError, read_params_option

        try:
            params = read_params_option(args.params)
        except SsvError as error:
            return _fail(str(error))
        except OSError as error:
            return _fail(
                f"--params {args.params}: cannot read it ({error.strerror}); give a .ssv file"
            )
        sweep = dataclasses.replace(sweep, start={**params, **sweep.start})
    if not args.fmu.is_file():
        return _fail(f"{args.fmu}: no such FMU; build it first with `twip-fmu build -o {args.fmu}`")
    if sweep.closed_loop and not args.controller.is_file():
        return _fail(
            f"{args.controller}: no such controller FMU; build it first with "
            f"`twip-fmu build-controller -o {args.controller}`"
        )
    if args.scheduler is not None and args.workers is not None:
        return _fail("--workers sizes the local cluster; a --scheduler's cluster has its own")
    if args.workers is not None and args.workers < 1:
        return _fail(f"--workers must be >= 1, not {args.workers}")
    try:
        check_output_paths(sweep.name, args.out)
    except OutputError as error:
        return _fail(str(error))
    try:
        result = run_sweep(
            sweep,
            args.fmu,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            controller=args.controller,
        )
    except SweepInterrupted as interrupted:
        return _interrupted(interrupted.result, args.out)
    except OSError as error:
        if args.scheduler is None:
            raise
        # distributed raises OSError (a TimeoutError) when no scheduler answers.
        return _fail(f"cannot reach the Dask scheduler {args.scheduler}: {error}")
    written = write_outputs(result, args.out)
    print(result.summary())
    print(written.describe(), flush=True)
    return 0


#: The exit status after Ctrl-C (SIGINT), the shell's convention (128 + 2).
INTERRUPTED = 130


def _interrupted(result: SweepResult, out_dir: Path) -> int:
    total = len(result.sweep.cases())
    what = f"{len(result.rows)} of {total} runs finished"
    if not result.rows:
        print(f"twip-fmu: interrupted: {what}; nothing written", file=sys.stderr)
        return INTERRUPTED
    try:
        written = write_outputs(result, out_dir)
    except KeyboardInterrupt:
        print(
            f"twip-fmu: interrupted: {what}; interrupted again while writing them: nothing written",
            file=sys.stderr,
        )
        return INTERRUPTED
    print(
        f"twip-fmu: interrupted: {what}; partial table: {written.files['CSV']}",
        file=sys.stderr,
        flush=True,
    )
    return INTERRUPTED


def _fail(message: str) -> int:
    print(f"twip-fmu: error: {message}", file=sys.stderr)
    return 2

"""The command-line options of the native builds, in a module of their own: ``twip-fmu build``
declares them for every command line it parses, and the builders themselves import sympy."""

from __future__ import annotations

import argparse

#: The FMI versions the native plant and controller are built for.
FMI_VERSIONS = (2, 3)

Parser = argparse.ArgumentParser | argparse._ArgumentGroup


def add_no_win64_option(parser: Parser) -> None:
    """``--no-win64``, of every command that builds a native FMU."""
    parser.add_argument(
        "--no-win64",
        action="store_true",
        help="do not cross-compile the Windows DLL even if MinGW is installed",
    )


def add_native_options(parser: Parser) -> None:
    """The native plant's options (``--no-win64``, ``--floor``, ``--fmi``) that
    ``build.run`` reads: ``python -m twip_fmu.build.native.build`` and ``twip-fmu build
    --native`` declare them with it."""
    add_no_win64_option(parser)
    parser.add_argument(
        "--floor", action="store_true", help="build the do-nothing floor of the benchmarks instead"
    )
    parser.add_argument(
        "--fmi",
        type=int,
        choices=FMI_VERSIONS,
        default=2,
        help="FMI version: 2 (default, dist/TWIP_native.fmu) or 3 (dist/TWIP_fmi3.fmu)",
    )

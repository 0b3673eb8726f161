"""The options that commands of several layers declare alike: ``--params FILE.ssv`` (an SSP
parameter set, read by :func:`twip_fmu.io.ssv.read_params_option`) and a file that a command
also writes (``--out FILE``, ``--json FILE``). Only argparse: declaring a parser imports no
file format."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_params_option(parser: argparse.ArgumentParser, help: str) -> None:
    """``--params FILE.ssv``, none by default; ``help`` says what the set is for."""
    parser.add_argument("--params", type=Path, metavar="FILE.ssv", help=help)


def add_file_option(parser: argparse.ArgumentParser, flag: str, help: str) -> None:
    """``flag FILE``: a file the command writes besides its own output, none by default."""
    parser.add_argument(flag, type=Path, metavar="FILE", help=help)

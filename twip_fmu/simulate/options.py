"""Command-line options that the commands running FMUs share (``closed-loop``, ``sweep``), so
that each reads and says the same wherever it appears."""

from __future__ import annotations

import argparse
from pathlib import Path

from twip_fmu.build.controller import DEFAULT_CONTROLLER_FMU
from twip_fmu.build.fmu import DEFAULT_OUTPUT as DEFAULT_PLANT_FMU


def add_fmu_options(parser: argparse.ArgumentParser, controller_use: str = "") -> None:
    """``--fmu`` and ``--controller``: the plant's and the controller's FMU, by default where
    ``twip-fmu build`` and ``twip-fmu build-controller`` write them; ``controller_use`` says
    when the controller runs (" of a closed-loop sweep")."""
    for flag, default, what in (
        ("--fmu", DEFAULT_PLANT_FMU, "plant FMU"),
        ("--controller", DEFAULT_CONTROLLER_FMU, f"controller FMU{controller_use}"),
    ):
        parser.add_argument(flag, type=Path, default=default, help=f"{what} (default {default})")


def add_out_folder(parser: argparse.ArgumentParser, default: Path, what: str) -> None:
    """``--out DIR``: the folder the command writes ``what`` ("the CSV and PNG files") to."""
    parser.add_argument(
        "--out", type=Path, default=default, help=f"folder for {what} (default {default}/)"
    )

"""Command-line options that the commands running FMUs share (``closed-loop``, ``sweep``), so
that each reads and says the same wherever it appears."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_out_folder(parser: argparse.ArgumentParser, default: Path, what: str) -> None:
    """``--out DIR``: the folder the command writes ``what`` ("the CSV and PNG files") to."""
    parser.add_argument(
        "--out", type=Path, default=default, help=f"folder for {what} (default {default}/)"
    )

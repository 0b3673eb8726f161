"""What the report layer's commands (``twip-fmu report``, ``twip-fmu animate``) share: a
module's ``add_arguments``/``run`` pair made its ``main``, a user error reported as one line
``PROG: error: ...`` on stderr with exit status 2, the option and the line that name the file
written."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol


class Main(Protocol):
    """A command's ``main``: the exit status of the command on ``argv``."""

    def __call__(self, argv: Sequence[str] | None = None) -> int: ...


def add_out_file(parser: argparse.ArgumentParser, help: str) -> None:
    """``-o/--out FILE``: the file the command writes (``None`` if not given: its default)."""
    parser.add_argument("-o", "--out", type=Path, default=None, metavar="FILE", help=help)


def fail(prog: str, message: object) -> int:
    """Print ``prog: error: message`` on stderr and return the exit status 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def wrote(path: Path, size: int, what: str) -> int:
    """Print ``wrote PATH (what, N KiB)`` and return the exit status 0."""
    print(f"wrote {path} ({what}, {size / 1024:.0f} KiB)")
    return 0


def command_main(
    prog: str,
    doc: str | None,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
) -> Main:
    """The ``main(argv=None)`` of the command ``prog``: ``run`` on ``argv`` parsed by a parser
    of ``add_arguments``, described by the first line of ``doc`` (the module's docstring)."""

    def main(argv: Sequence[str] | None = None) -> int:
        parser = argparse.ArgumentParser(prog=prog, description=(doc or "").split("\n")[0])
        add_arguments(parser)
        return run(parser.parse_args(argv))

    main.__doc__ = f"``{prog}`` on ``argv`` (default: the command line's arguments)."
    return main

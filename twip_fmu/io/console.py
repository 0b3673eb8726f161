"""How the commands end: a user error is one line on stderr and exit status 2, a Ctrl-C is one
line and exit status 130 (the shell's convention for SIGINT), with every temporary file gone.
Shared by the ``twip-fmu`` commands, whichever layer implements them."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Sequence

#: Set by the SIGINT handler of :func:`main`. A Ctrl-C that lands while an FMU's Python code
#: runs reaches the command as that FMU's error, not as KeyboardInterrupt: :func:`fail` then
#: reports the interruption instead of the error it caused.
_interrupted = threading.Event()
INTERRUPTED = 130


def run_command(
    command: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None
) -> int:
    """``command(argv)`` with Ctrl-C turned into one line and exit status 130."""
    _interrupted.clear()

    def on_sigint(_signum: int, _frame: object) -> None:
        _interrupted.set()
        raise KeyboardInterrupt

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        return command(argv)
    except KeyboardInterrupt:
        # Every `with` and `finally` on the way here has run: temporary folders are gone.
        print("twip-fmu: interrupted", file=sys.stderr)
        return INTERRUPTED
    except BaseException:
        if _interrupted.is_set():
            print("twip-fmu: interrupted", file=sys.stderr)
            return INTERRUPTED
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def script_main(
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace], int],
    argv: Sequence[str] | None = None,
) -> int:
    """``run`` of ``parser``'s reading of ``argv``, for a ``python -m`` script's ``main``: 0, or
    the status leaves as ``SystemExit`` (a script's convention, as argparse's own errors)."""
    status = run(parser.parse_args(argv))
    if status != 0:
        raise SystemExit(status)
    return 0


def fail(message: str) -> int:
    """Print ``twip-fmu: error: message`` and return 2; after a Ctrl-C, report that instead
    (the error is then a consequence of the interruption)."""
    if _interrupted.is_set():
        raise KeyboardInterrupt
    print(f"twip-fmu: error: {message}", file=sys.stderr)
    return 2


def display_problem() -> str | None:
    """Why a plot window cannot open here (no display, or a matplotlib backend that draws only
    to files), or ``None``; asked before a ``--show`` run, which would otherwise end with no
    window and no word."""
    import os

    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return (
            "no display (neither DISPLAY nor WAYLAND_DISPLAY is set); drop --show and open "
            "the PNG the run writes"
        )
    import matplotlib
    from matplotlib.backends import BackendFilter, backend_registry

    backend = matplotlib.get_backend()
    interactive = backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    if backend.lower() not in {b.lower() for b in interactive}:
        return (
            f"matplotlib's backend {backend!r} draws only to files; set MPLBACKEND to an "
            "interactive one (TkAgg, QtAgg) or drop --show and open the PNG the run writes"
        )
    return None

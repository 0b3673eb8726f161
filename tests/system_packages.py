"""The Debian packages the test suite needs: find the missing ones, install them as root.

``make test`` runs this before pytest. Each package is detected by what the tests use (a
program on PATH or where Debian puts it, a shared library the loader finds), not by asking dpkg,
so a machine that has the tool from elsewhere passes too. As root, missing packages are
installed with apt-get; as any other user, each missing package is named with the reason the
tests need it and the command that installs it, and the exit status is 1.
"""

from __future__ import annotations

import ctypes.util
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple


class Need(NamedTuple):
    package: str
    why: str
    present: Callable[[], bool]


def _program(*candidates: str) -> Callable[[], bool]:
    def present() -> bool:
        return any(shutil.which(c) or (c.startswith("/") and Path(c).is_file()) for c in candidates)

    return present


def _library(name: str) -> Callable[[], bool]:
    return lambda: ctypes.util.find_library(name) is not None


NEEDS = (
    Need(
        "gcc",
        "the native FMUs, the loader of the Python FMUs and the C hosts are compiled",
        _program("gcc"),
    ),
    Need("libtbb12", "Ecos (the ecospy importer tests) links Intel TBB", _library("tbb")),
    Need(
        "gcc-mingw-w64-x86-64",
        "the native FMU's win64 DLL is cross-compiled",
        _program("x86_64-w64-mingw32-gcc"),
    ),
    # Debian 12 puts the wine64 loader in /usr/lib/wine, off PATH.
    Need("wine64", "the win64 DLL is run under Wine", _program("wine64", "/usr/lib/wine/wine64")),
    Need(
        "valgrind",
        "memcheck runs over the native FMU and the exit-time tests",
        _program("valgrind"),
    ),
    Need("chromium", "the HTML report is loaded in a real browser", _program("chromium")),
)


def missing() -> list[Need]:
    return [need for need in NEEDS if not need.present()]


def main() -> int:
    lacking = missing()
    if not lacking:
        return 0
    names = [n.package for n in lacking]
    if os.geteuid() == 0 and shutil.which("apt-get"):
        print(f"installing Debian packages the tests need: {' '.join(names)}", flush=True)
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
        subprocess.run(["apt-get", "install", "-y", "-qq", *names], check=True, env=env)
        still = [n.package for n in missing()]
        if still:
            print(f"still missing after apt-get: {' '.join(still)}", file=sys.stderr)
            return 1
        return 0
    print("The test suite needs these Debian packages, which are not installed:", file=sys.stderr)
    for need in lacking:
        print(f"  {need.package}: {need.why}", file=sys.stderr)
    print(
        f"Install them as root (sudo apt-get install {' '.join(names)}), then run make test "
        "again. make run needs none of them.",
        file=sys.stderr,
    )
    return 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The Python FMUs in hosts with no Python: a C shim as their Linux binary (``c/pyshim.c``).

pythonfmu 0.7.0's binary calls the Python C API without linking libpython, so a C host (Ecos's
runner, libcosim's, fmusim, the FMI Library) fails to load it: ``undefined symbol:
_Py_NoneStruct``, unless the user preloads libpython and sets ``PYTHONHOME``.
:func:`add_shim` moves pythonfmu's binary to ``binaries/linux64/<id>.pythonfmu.so`` and puts the
shim in its place, compiled for this build's Python. The shim loads a libpython when the process
has none, sets the interpreter's home and hands every call on (``c/pyshim.c`` says in which
order it looks; ``TWIP_FMU_LIBPYTHON`` names a libpython to use instead). Where no usable Python
is found, ``fmi2Instantiate`` logs what to install or set and returns NULL.

What the build records (compiled into the shim): the path of this interpreter's shared
libpython, its soname, its prefix (``sys.base_prefix``, the interpreter's home) and its version;
the oldest version accepted is the project's ``requires-python``.

The shim also answers ``fmi2GetRealStatus(fmi2LastSuccessfulTime)`` correctly: the end of the
last successful ``doStep``, restored with an FMU state.

Needs gcc and a Python built with ``--enable-shared`` at build time (:func:`shim_problem` says
which is missing); the FMU needs nothing of the build machine but a Python >= 3.11.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from twip_fmu.build.native.build import C_DIR, CFLAGS

SHIM_SOURCE = "pyshim.c"
INNER_SUFFIX = ".pythonfmu.so"
#: The environment variable that names the libpython to load (a path).
LIBPYTHON_VARIABLE = "TWIP_FMU_LIBPYTHON"
#: requires-python of pyproject.toml: the bundled code's oldest Python.
MIN_VERSION = (3, 11)


@dataclass(frozen=True)
class PythonRecord:
    """What the shim is compiled with: the build's Python."""

    libpython: Path
    soname: str
    home: str
    version: tuple[int, int]


def this_python() -> PythonRecord | None:
    """This interpreter's shared libpython, or ``None`` if it has none (a static build)."""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    folder = sysconfig.get_config_var("LIBDIR")
    if not soname or ".so" not in str(soname) or not folder:
        return None
    path = Path(folder) / str(soname)
    if not path.is_file():
        return None
    return PythonRecord(path, str(soname), sys.base_prefix, sys.version_info[:2])


def shim_problem() -> str | None:
    """Why the shim cannot be built here, or ``None``."""
    if not sys.platform.startswith("linux"):
        return "the shim is for Linux hosts"
    if shutil.which("gcc") is None:
        return "gcc is not installed"
    if this_python() is None:
        return (
            f"this Python ({sys.executable}) has no shared libpython (build it with "
            "--enable-shared)"
        )
    return None


def _c_string(text: str) -> str:
    if any(c in text for c in '"\\\n'):
        raise ValueError(f"{text!r}: a path the shim cannot hold")
    return f'"{text}"'


def compile_shim(output: Path, python: PythonRecord) -> Path:
    """Compile the shim for ``python`` into ``output``; warnings are errors."""
    output.parent.mkdir(parents=True, exist_ok=True)

    def number(version: tuple[int, int]) -> str:
        return str(100 * version[0] + version[1])

    defines = {
        "SHIM_LIBPYTHON": _c_string(str(python.libpython)),
        "SHIM_SONAME": _c_string(python.soname),
        "SHIM_PYTHONHOME": _c_string(python.home),
        "SHIM_VERSION": number(python.version),
        "SHIM_MIN_VERSION": number(MIN_VERSION),
    }
    command = [
        "gcc",
        *CFLAGS,
        "-fPIC",
        "-fvisibility=hidden",
        "-shared",
        "-I",
        str(C_DIR),
        *(f"-D{name}={value}" for name, value in defines.items()),
        "-o",
        str(output),
        str(C_DIR / SHIM_SOURCE),
        "-ldl",
        "-lm",
    ]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stdout}{done.stderr}")
    return output


def add_shim(fmu: Path, model_identifier: str, python: PythonRecord | None = None) -> None:
    """Rewrite the pythonfmu FMU ``fmu`` in place with the shim as its Linux binary."""
    python = python or this_python()
    if python is None:
        raise RuntimeError(shim_problem() or "no shared libpython")
    binary = f"binaries/linux64/{model_identifier}.so"
    moved = f"binaries/linux64/{model_identifier}{INNER_SUFFIX}"
    with tempfile.TemporaryDirectory(prefix="twip_shim_") as tmp:
        shim = compile_shim(Path(tmp) / f"{model_identifier}.so", python)
        part = Path(tmp) / "shimmed.fmu"
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as dst:
            if binary not in src.namelist():
                raise RuntimeError(f"{fmu}: no {binary} to wrap")
            for item in src.infolist():
                if item.filename == binary:
                    dst.writestr(moved, src.read(item.filename))
                    dst.write(shim, binary)
                else:
                    dst.writestr(item, src.read(item.filename))
        shutil.move(str(part), fmu)

"""Build ``dist/TWIP_native.fmu``: the TWIP plant as C, FMI 2.0 Co-Simulation and Model Exchange.

The C model is generated from the derivation and the variable table (``twip_fmu.build.native.codegen``),
the FMI adapter and the solver driver are hand-written (``twip_fmu/build/native/c/``), the FMI 2.0
headers are the standard's (``modelica/fmi-standard``, tag v2.0.5, BSD 2-clause). The FMU holds:

* ``binaries/linux64/TWIP_native.so``, compiled here with the system C compiler and every warning
  an error; ``binaries/win64/TWIP_native.dll``, cross-compiled with Debian's gcc-mingw-w64 when
  ``x86_64-w64-mingw32-gcc`` is on the PATH;
* ``sources/``: every C file and header, listed in ``SourceFiles``, so that ``fmpy compile`` or
  any FMI tool builds the binary for its own platform (link with the C math library);
* ``modelDescription.xml`` from ``twip_fmu.build.native.model_description``: the plant's variables
  exactly as ``dist/TWIP.fmu`` has them, then the state derivatives.

The GUID is a hash of the generated sources: the same table, start values and code give the same
GUID, any change gives another.
"""

from __future__ import annotations

import argparse
import hashlib
import html
import shutil
import subprocess
import tempfile
import uuid
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from twip_fmu.build.fmu import validated_starts
from twip_fmu.build.model_description import to_bytes
from twip_fmu.fmu.plant import DEFAULT_TOLERANCE
from twip_fmu.model.variables import VARIABLES
from twip_fmu.build.native import codegen
from twip_fmu.build.native.model_description import DERIVATIVE_VR, DERIVATIVES, native_model_description

MODEL_IDENTIFIER = "TWIP_native"
#: The benchmarks' do-nothing twin: the same variables and calls, an empty doStep.
FLOOR_IDENTIFIER = "TWIP_native_floor"
DEFAULT_OUTPUT = Path("dist") / f"{MODEL_IDENTIFIER}.fmu"
C_DIR = Path(__file__).resolve().parent / "c"
#: Copied into sources/ as they are: the hand-written C and the standard's headers.
STATIC_FILES = (
    "twip_fmi2.c", "twip_solver.c", "twip_solver.h",
    "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h", "LICENSE-fmi-standard.txt",
)
#: The translation units, as listed in SourceFiles.
C_FILES = ("twip_fmi2.c", "twip_solver.c", "twip_dop853.c", "twip_model.c")
WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Werror")
#: -ffp-contract=off: no fused multiply-add, so the arithmetic is the Python FMU's, operation
#: for operation, on any processor.
CFLAGS = ("-std=c99", "-O2", *WARNINGS, "-ffp-contract=off")
_GUID_PLACEHOLDER = "@TWIP_GUID@"


@dataclass(frozen=True)
class Target:
    platform: str  #: FMI 2.0 binaries/ folder
    compiler: str
    suffix: str
    flags: tuple[str, ...]
    libraries: tuple[str, ...] = ()


LINUX64 = Target("linux64", "gcc", ".so", ("-fPIC", "-fvisibility=hidden", "-shared"), ("-lm",))
#: The DLL links libgcc statically so that it needs nothing beyond the Windows C runtime.
WIN64 = Target("win64", "x86_64-w64-mingw32-gcc", ".dll", ("-shared", "-static-libgcc"))


def generate_sources(
    model_identifier: str = MODEL_IDENTIFIER,
    starts: Mapping[str, float] | None = None,
    *,
    do_nothing: bool = False,
) -> tuple[str, dict[str, bytes]]:
    """``(guid, {file name: content})`` of everything that goes into ``sources/``."""
    identity = codegen.Identity(model_identifier, _GUID_PLACEHOLDER, do_nothing)
    texts = {**codegen.model_sources(identity, starts), **codegen.dop853_sources()}
    files = {name: text.encode("ascii") for name, text in texts.items()}
    for name in STATIC_FILES:
        files[name] = (C_DIR / name).read_bytes()
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    guid = str(uuid.UUID(bytes=digest.digest()[:16], version=5))
    files["twip_model.h"] = files["twip_model.h"].replace(_GUID_PLACEHOLDER.encode(),
                                                          guid.encode())
    return guid, files


def compile_binary(
    sources: Path,
    output: Path,
    target: Target = LINUX64,
    extra_flags: Sequence[str] = (),
) -> Path:
    """Compile ``sources/`` into the shared library ``output``; warnings are errors."""
    output.parent.mkdir(parents=True, exist_ok=True)
    command = [target.compiler, *CFLAGS, *target.flags, *extra_flags, "-I", str(sources),
               "-o", str(output), *(str(sources / name) for name in C_FILES), *target.libraries]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stdout}{done.stderr}")
    return output


def _documentation(model_identifier: str) -> str:
    rows = "\n".join(
        f"<tr><td>{vr}</td><td>{html.escape(name)}</td><td>{html.escape(causality)}</td>"
        f"<td>{html.escape(unit)}</td><td>{html.escape(text)}</td></tr>"
        for vr, name, causality, unit, text in (
            *((vr, v.name, v.causality, v.unit or "", v.description)
              for vr, v in enumerate(VARIABLES)),
            *((DERIVATIVE_VR[d.name], d.name, "local", d.unit, d.description)
              for d in DERIVATIVES),
        )
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{model_identifier}</title></head>
<body>
<h1>TWIP: two-wheeled inverted pendulum robot, native</h1>
<p>FMI 2.0 Co-Simulation and Model Exchange FMU of a two-wheeled inverted pendulum robot
(Muhammad et al., CIMSim 2011). The C code is generated from the project's derivation with
Kane's method; it needs no Python. Variables, value references, units and sign conventions are
those of the pythonfmu FMU TWIP.fmu; the state derivatives (Model Exchange) come after them.</p>
<p>Co-Simulation integrates with DOP853 (order 8, dense output, PI step control) at the
tolerance given to fmi2SetupExperiment, else the DefaultExperiment's. When |phi| reaches pi/2
the body lies on the ground: phi = +-pi/2, every speed 0, <code>fallen</code> true, the states
frozen until fmi2Reset. In Model Exchange the event indicator pi/2 - |phi| marks that instant.</p>
<p>A value out of range is not applied: fmi2SetReal returns fmi2Error and logs the variable and
its valid range, and every later fmi2DoStep fails until fmi2Reset.</p>
<p>sources/ holds the C code (compile every .c file listed in SourceFiles, link the C math
library) and the FMI 2.0 headers of the Modelica Association (BSD 2-clause, see
sources/LICENSE-fmi-standard.txt).</p>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>vr</th><th>name</th><th>causality</th><th>unit</th><th>description</th></tr>
{rows}
</table>
</body></html>
"""


def build_native_fmu(
    output: Path | str = DEFAULT_OUTPUT,
    starts: Mapping[str, float] | None = None,
    *,
    do_nothing: bool = False,
    win64: bool | None = None,
) -> Path:
    """Write the native FMU to ``output``; ``starts`` replace start values (XML and C).

    ``do_nothing`` builds the benchmarks' floor (model identifier ``TWIP_native_floor``).
    ``win64``: cross-compile the Windows DLL (``None``: if the MinGW compiler is installed).
    """
    starts = validated_starts(starts or {}, VARIABLES)
    identifier = FLOOR_IDENTIFIER if do_nothing else MODEL_IDENTIFIER
    guid, files = generate_sources(identifier, starts, do_nothing=do_nothing)
    if win64 is None:
        win64 = shutil.which(WIN64.compiler) is not None
    plant = codegen.plant_expressions()
    state_vr = {s.name for s in plant.states}
    outputs = {}
    for v in VARIABLES:
        if v.causality != "output":
            continue
        if v.name in state_vr:
            outputs[v.name] = [v.name]
        elif v.name in plant.calculated:
            outputs[v.name] = codegen.dependencies(plant.calculated[v.name], plant)
        else:
            outputs[v.name] = []  # fallen: a discrete variable, changed at events only
    derivative_of = dict(zip((s.name for s in plant.states), plant.derivatives, strict=True))
    derivatives = {d.name: codegen.dependencies(derivative_of[d.state], plant)
                   for d in DERIVATIVES}
    root = native_model_description(
        model_identifier=identifier,
        guid=guid,
        source_files=C_FILES,
        output_dependencies=outputs,
        derivative_dependencies=derivatives,
        starts=starts,
        tolerance=DEFAULT_TOLERANCE,
    )
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="twip_native_") as tmp:
        stage = Path(tmp)
        sources = stage / "sources"
        sources.mkdir()
        for name, content in files.items():
            (sources / name).write_bytes(content)
        binaries = [compile_binary(sources, stage / "binaries" / LINUX64.platform
                                   / f"{identifier}{LINUX64.suffix}")]
        if win64:
            binaries.append(compile_binary(sources, stage / "binaries" / WIN64.platform
                                           / f"{identifier}{WIN64.suffix}", WIN64))
        part = output.with_suffix(".fmu.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.writestr("modelDescription.xml", to_bytes(root))
            for binary in binaries:
                fmu.write(binary, binary.relative_to(stage).as_posix())
            for name in sorted(files):
                fmu.writestr(f"sources/{name}", files[name])
            fmu.writestr("documentation/index.html", _documentation(identifier))
        part.replace(output)
    return output


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="build_fmu.py --native", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT,
                        help=f"FMU to write (default {DEFAULT_OUTPUT})")
    parser.add_argument("--params", type=Path, metavar="FILE.ssv",
                        help="SSP parameter set whose values become the FMU's start values")
    parser.add_argument("--no-win64", action="store_true",
                        help="do not cross-compile the Windows DLL even if MinGW is installed")
    parser.add_argument("--floor", action="store_true",
                        help="build the do-nothing floor of the benchmarks instead")
    args = parser.parse_args(argv)
    starts: dict[str, float] = {}
    if args.params is not None:
        from twip_fmu.io.ssv import SsvError, read_ssv

        try:
            starts = read_ssv(args.params)
        except SsvError as error:
            parser.exit(2, f"error: {error}\n")
    path = build_native_fmu(args.output, starts, do_nothing=args.floor,
                            win64=False if args.no_win64 else None)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

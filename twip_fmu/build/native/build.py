"""Build ``dist/TWIP_native.fmu``: the TWIP plant as C, FMI 2.0 Co-Simulation and Model Exchange.

The C model is generated from the derivation and the variable table
(``twip_fmu.build.native.codegen``),
the FMI adapter and the solver driver are hand-written (``twip_fmu/build/native/c/``), the FMI 2.0
headers are the standard's (``modelica/fmi-standard``, tag v2.0.5, BSD 2-clause), unchanged in
``c/third_party/``. The FMU holds:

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
import shutil
import subprocess
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from twip_fmu.build.documentation import native_documentation_html
from twip_fmu.build.fmu import add_arguments, read_params_file, validated_starts
from twip_fmu.build.model_description import to_bytes
from twip_fmu.build.native import codegen
from twip_fmu.build.native.model_description import (
    DERIVATIVES,
    native_model_description,
)
from twip_fmu.build.native.options import FMI_VERSIONS, add_native_options
from twip_fmu.model.integrator import DEFAULT_TOLERANCE
from twip_fmu.model.variables import VARIABLES

MODEL_IDENTIFIER = "TWIP_native"
#: The benchmarks' do-nothing twin: the same variables and calls, an empty doStep.
FLOOR_IDENTIFIER = "TWIP_native_floor"
DEFAULT_OUTPUT = Path("dist") / f"{MODEL_IDENTIFIER}.fmu"
C_DIR = Path(__file__).resolve().parent / "c"
#: The FMI 2.0 standard's headers and their licence, copied unchanged into ``c/third_party/``:
#: ``sources/`` holds them at the same relative path, so that the adapters' includes
#: (``"third_party/fmi2Functions.h"``) resolve in the tree and in the FMU alike.
FMI2_HEADERS = tuple(
    f"third_party/{name}"
    for name in (
        "fmi2Functions.h",
        "fmi2FunctionTypes.h",
        "fmi2TypesPlatform.h",
        "LICENSE-fmi-standard.txt",
    )
)
#: The FMI 2.0 core of the native plants, shared by the torque and motor adapters: one
#: translation unit with the adapter (its .c files are included, not listed in SourceFiles):
#: twip_fmi2_common.c includes its parts by concern and twip_fmi2_optional.c at its end.
FMI2_COMMON_FILES = (
    "twip_fmi2_common.h",
    "twip_fmi2_common.c",
    "twip_fmi2_messages.c",
    "twip_fmi2_values.c",
    "twip_fmi2_fmu_state.c",
    "twip_fmi2_me_cs.c",
    "twip_fmi2_optional.c",
)
#: Copied into sources/ as they are: the hand-written C and the standard's headers.
STATIC_FILES = (
    "twip_fmi2.c",
    *FMI2_COMMON_FILES,
    "twip_solver.c",
    "twip_solver.h",
    *FMI2_HEADERS,
)
#: The translation units, as listed in SourceFiles.
C_FILES = ("twip_fmi2.c", "twip_solver.c", "twip_dop853.c", "twip_model.c")
WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Werror")
#: -ffp-contract=off: no fused multiply-add, so the arithmetic is the Python FMU's, operation
#: for operation, on any processor.
CFLAGS = ("-std=c99", "-O2", *WARNINGS, "-ffp-contract=off")
_GUID_PLACEHOLDER = "@TWIP_GUID@"
#: The FMI versions build_native_fmu writes: 2 (TWIP_native.fmu), 3 (TWIP_fmi3.fmu).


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
    static_files: Sequence[str] = STATIC_FILES,
    generated: Mapping[str, str] | None = None,
) -> tuple[str, dict[str, bytes]]:
    """``(guid, {file name: content})`` of everything that goes into ``sources/``: the
    generated model and solver, ``generated`` (more generated files, e.g. the FMI 3.0 FMU's
    configuration header) and ``static_files`` from ``c/``; all of them make the GUID."""
    identity = codegen.Identity(model_identifier, _GUID_PLACEHOLDER, do_nothing)
    texts = {
        **codegen.model_sources(identity, starts),
        **codegen.dop853_sources(),
        **(generated or {}),
    }
    return hashed_sources(texts, static_files)


def hashed_sources(
    generated: Mapping[str, str],
    static_files: Sequence[str],
    guid_file: str = "twip_model.h",
    placeholder: str = _GUID_PLACEHOLDER,
) -> tuple[str, dict[str, bytes]]:
    """``(guid, {file name: content})`` of a native FMU's ``sources/``: the ``generated`` texts
    and ``static_files`` from ``c/``. The GUID is a hash of all of them (by name, in sorted
    order), written into ``guid_file`` in place of ``placeholder``: the same sources give the
    same GUID, any change another."""
    files = {name: text.encode("ascii") for name, text in generated.items()}
    for name in static_files:
        files[name] = (C_DIR / name).read_bytes()
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + files[name] + b"\0")
    guid = str(uuid.UUID(bytes=digest.digest()[:16], version=5))
    files[guid_file] = files[guid_file].replace(placeholder.encode(), guid.encode())
    return guid, files


def package_fmu(
    output: Path,
    identifier: str,
    files: Mapping[str, bytes],
    c_files: Sequence[str],
    targets: Sequence[Target],
    *,
    metadata: Mapping[str, bytes],
    documentation: str,
) -> Path:
    """Compile the translation units ``c_files`` of ``files`` (``sources/``) into
    ``binaries/<platform>/<identifier>`` for each of ``targets`` and zip the FMU at ``output``:
    ``metadata`` (``modelDescription.xml`` and the like, in that order), the binaries,
    ``sources/`` and ``documentation/index.html``. The archive is written beside ``output``
    and renamed when complete: an error or Ctrl-C leaves no partial FMU."""
    output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"{identifier}_") as tmp:
        stage = Path(tmp)
        sources = stage / "sources"
        sources.mkdir()
        for name, content in files.items():
            (sources / name).parent.mkdir(parents=True, exist_ok=True)
            (sources / name).write_bytes(content)
        binaries = [
            compile_binary(
                sources,
                stage / "binaries" / target.platform / f"{identifier}{target.suffix}",
                target,
                files=c_files,
            )
            for target in targets
        ]
        part = output.with_name(f".{output.name}.part")
        try:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as fmu:
                for name, content in metadata.items():
                    fmu.writestr(name, content)
                for binary in binaries:
                    fmu.write(binary, binary.relative_to(stage).as_posix())
                for name in sorted(files):
                    fmu.writestr(f"sources/{name}", files[name])
                fmu.writestr("documentation/index.html", documentation)
            part.replace(output)
        finally:
            part.unlink(missing_ok=True)
    return output


def package_fmi2_fmu(
    output: Path,
    identifier: str,
    files: Mapping[str, bytes],
    c_files: Sequence[str],
    model_description: ET.Element,
    win64: bool | None,
    documentation: str,
) -> Path:
    """``package_fmu`` for an FMI 2.0 FMU: the ``linux64`` binary (and ``win64``, see
    ``win64_targets``) and ``model_description`` as ``modelDescription.xml``."""
    return package_fmu(
        output,
        identifier,
        files,
        c_files,
        win64_targets(win64, LINUX64, WIN64),
        metadata={"modelDescription.xml": to_bytes(model_description)},
        documentation=documentation,
    )


def win64_targets(win64: bool | None, linux: Target, windows: Target) -> list[Target]:
    """``[linux]``, and ``windows`` if ``win64`` (``None``: if its compiler is installed)."""
    if win64 is None:
        win64 = shutil.which(windows.compiler) is not None
    return [linux, windows] if win64 else [linux]


def compile_binary(
    sources: Path,
    output: Path,
    target: Target = LINUX64,
    extra_flags: Sequence[str] = (),
    files: Sequence[str] = C_FILES,
) -> Path:
    """Compile the translation units ``files`` of ``sources/`` (the plant's by default) into
    the shared library ``output``; warnings are errors."""
    output.parent.mkdir(parents=True, exist_ok=True)
    command = [
        target.compiler,
        *CFLAGS,
        *target.flags,
        *extra_flags,
        "-I",
        str(sources),
        "-o",
        str(output),
        *(str(sources / name) for name in files),
        *target.libraries,
    ]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{done.stdout}{done.stderr}")
    return output


def structure_dependencies() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """The states and inputs each output and each state derivative depends on, by name, read
    off the generated expressions (``native_model_description``'s ``ModelStructure``)."""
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
    derivatives = {d.name: codegen.dependencies(derivative_of[d.state], plant) for d in DERIVATIVES}
    return outputs, derivatives


def plant_model_description(
    model_identifier: str, guid: str, starts: Mapping[str, float], source_files: Sequence[str]
) -> ET.Element:
    """The FMI 2.0 model description of a native plant FMU whose translation units are
    ``source_files`` (the FMI 3.0 FMU's is written from it)."""
    outputs, derivatives = structure_dependencies()
    return native_model_description(
        model_identifier=model_identifier,
        guid=guid,
        source_files=source_files,
        output_dependencies=outputs,
        derivative_dependencies=derivatives,
        starts=starts,
        tolerance=DEFAULT_TOLERANCE,
    )


def build_native_fmu(
    output: Path | str = DEFAULT_OUTPUT,
    starts: Mapping[str, float] | None = None,
    *,
    do_nothing: bool = False,
    win64: bool | None = None,
    fmi_version: int = 2,
) -> Path:
    """Write the native FMU to ``output``; ``starts`` replace start values (XML and C).

    ``do_nothing`` builds the benchmarks' floor (model identifier ``TWIP_native_floor``).
    ``win64``: cross-compile the Windows DLL (``None``: if the MinGW compiler is installed).
    ``fmi_version=3``: the FMI 3.0 FMU instead (``twip_fmu.build.native.fmi3``, model identifier
    ``TWIP_fmi3``; no floor).
    """
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(
            f"fmi_version = {fmi_version!r}; valid: {', '.join(map(str, FMI_VERSIONS))}"
        )
    if fmi_version == 3:
        if do_nothing:
            raise ValueError("the benchmarks' floor is built for FMI 2.0 only (fmi_version=2)")
        from twip_fmu.build.native.fmi3 import build_fmi3_fmu

        return build_fmi3_fmu(output, starts, win64=win64)
    starts = validated_starts(starts or {}, VARIABLES)
    identifier = FLOOR_IDENTIFIER if do_nothing else MODEL_IDENTIFIER
    guid, files = generate_sources(identifier, starts, do_nothing=do_nothing)
    root = plant_model_description(identifier, guid, starts, C_FILES)
    documentation = native_documentation_html(identifier)
    return package_fmi2_fmu(Path(output), identifier, files, C_FILES, root, win64, documentation)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="build_fmu.py --native",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser, DEFAULT_OUTPUT)
    add_native_options(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Build the native FMU from parsed options (``out``, ``params``, ``no_win64``, ``floor``,
    ``fmi``: ``add_native_options``); a user error returns 2."""
    from twip_fmu.build.fmu import check_output_file
    from twip_fmu.io.console import fail

    try:
        starts = read_params_file(args.params)
    except ValueError as error:
        return fail(str(error))
    fmi_version = getattr(args, "fmi", 2)  # absent where a caller declares no --fmi
    if fmi_version == 3 and args.floor:
        return fail("--floor is built for FMI 2.0 only; drop --fmi 3 or --floor")
    default = DEFAULT_OUTPUT
    if fmi_version == 3:
        from twip_fmu.build.native.fmi3 import DEFAULT_OUTPUT as default
    output = Path(args.out) if args.out is not None else default
    if (why := check_output_file(output)) is not None:
        return fail(f"-o: {why}")
    path = build_native_fmu(
        output,
        starts,
        do_nothing=args.floor,
        win64=False if args.no_win64 else None,
        fmi_version=fmi_version,
    )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

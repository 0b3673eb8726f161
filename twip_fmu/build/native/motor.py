"""Build ``dist/TWIP_motor_native.fmu``: the motor-driven robot as C, FMI 2.0 Co-Simulation and
Model Exchange (``python -m twip_fmu.build.native.motor -o dist/TWIP_motor_native.fmu``).

The native twin of ``dist/TWIP_motor.fmu`` (``twip_fmu.build.robot``): the same variables
(``ROBOT_VARIABLES``: names, value references, units, ranges, start values, Integer variables),
then the ten state derivatives ``der(x)`` ... ``der(i_R)`` for Model Exchange. The model is
generated from the derivation (``motor_codegen``); the solver is the torque plant's
(``c/twip_solver.c`` and the generated DOP853, unchanged); the FMI adapter is
``c/twip_motor_fmi2.c``, the sensors' noise ``c/twip_sensors.c``. The FMU holds
``binaries/linux64`` (and ``win64`` with gcc-mingw-w64), ``sources/`` and the motor FMU's
documentation. The GUID is a hash of the sources.

``ModelStructure`` lists the dependencies of Model Exchange, where an output is a function of
the state and the inputs now (the applied voltages of the commands, the quasi-static currents of
the voltages and speeds). In Co-Simulation the FMU has no direct feedthrough: its outputs are
those of the last communication point, whatever an input is set to since.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path

import sympy as sp

from twip_fmu.analysis import derivation as dv
from twip_fmu.build.fmu import add_out_option, read_params_file, validated_starts
from twip_fmu.build.native import codegen
from twip_fmu.build.native.build import (
    _GUID_PLACEHOLDER,
    FMI2_COMMON_FILES,
    FMI2_HEADERS,
    hashed_sources,
    package_fmi2_fmu,
)
from twip_fmu.build.native.model_description import native_model_description
from twip_fmu.build.native.motor_codegen import MOTOR_DERIVATIVES, motor_expressions
from twip_fmu.build.native.options import add_no_win64_option
from twip_fmu.io.options import add_params_option
from twip_fmu.model.robot_variables import ROBOT_VARIABLES

MOTOR_IDENTIFIER = "TWIP_motor_native"
DEFAULT_MOTOR_OUTPUT = Path("dist") / f"{MOTOR_IDENTIFIER}.fmu"
#: Copied into sources/ as they are.
MOTOR_STATIC_FILES = (
    "twip_motor_fmi2.c",
    *FMI2_COMMON_FILES,
    "twip_solver.c",
    "twip_solver.h",
    "twip_sensors.c",
    "twip_sensors.h",
    *FMI2_HEADERS,
)
#: The translation units, as listed in SourceFiles.
MOTOR_C_FILES = ("twip_motor_fmi2.c", "twip_solver.c", "twip_dop853.c", "twip_model.c",
                 "twip_sensors.c")  # fmt: skip
MOTOR_DESCRIPTION = (
    "Two-wheeled inverted pendulum robot with DC motors (voltage in), IMU and encoders, ground "
    "slope and pushes; derived with Kane's method. Native C, generated from the derivation; "
    "Model Exchange and Co-Simulation"
)


def motor_sources(starts: Mapping[str, float] | None = None) -> tuple[str, dict[str, bytes]]:
    """``(guid, {file name: content})`` of ``sources/``; every file makes the GUID."""
    from twip_fmu.build.native.motor_codegen import motor_model_sources

    identity = codegen.Identity(MOTOR_IDENTIFIER, _GUID_PLACEHOLDER)
    texts = {**motor_model_sources(identity, starts), **codegen.dop853_sources()}
    return hashed_sources(texts, MOTOR_STATIC_FILES)


def motor_dependencies() -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """The states and inputs each output and each derivative depends on (Model Exchange), by
    name: read off the generated expressions, the loads standing for what the electrics read."""
    ex = motor_expressions()
    sym = {s.name: s for s in (*ex.states, *ex.inputs)}
    speeds = {sym["x_dot"], sym["psi_dot"], sym["phi_dot"]}
    T_L, T_R, Q_L, Q_R, F_push, tau_yaw = ex.loads
    # With L_a = 0 a current is the quasi-static (v - back-EMF) / R_a; with L_a > 0 its state:
    # the structure holds for both.
    current = {
        "L": {sym["i_L"], sym["v_L"], *speeds},
        "R": {sym["i_R"], sym["v_R"], *speeds},
    }
    expand = {T_L: current["L"], T_R: current["R"], Q_L: speeds, Q_R: speeds}
    expand |= {F_push: {F_push}, tau_yaw: {tau_yaw}}

    def deps(symbols: set[sp.Basic]) -> set[sp.Basic]:
        out: set[sp.Basic] = set()
        for s in symbols:
            out |= expand.get(s, {s})
        return out

    accelerations = [deps(e.free_symbols) for e in ex.accelerations]
    acc_of = dict(zip(dv.ACCELERATIONS, accelerations, strict=True))

    def imu(e: sp.Expr) -> set[sp.Basic]:
        out: set[sp.Basic] = set()
        for s in e.free_symbols:
            out |= acc_of.get(s, {s})
        return out

    names = {v.name for v in ROBOT_VARIABLES if v.causality == "input" or v.initial == "exact"}

    def ordered(symbols: set[sp.Basic]) -> list[str]:
        found = {getattr(s, "name", "") for s in symbols}
        return [v.name for v in ROBOT_VARIABLES if v.name in found and v.name in names]

    psi, x_dot = sym["psi"], sym["x_dot"]
    side = {"L": sym["v_L"], "R": sym["v_R"]}
    outputs: dict[str, list[str]] = {}
    for v in ROBOT_VARIABLES:
        if v.causality != "output":
            continue
        n = v.name
        if n in ("i_L", "i_R"):
            found = current[n[-1]]
        elif v.initial == "exact":
            found = {sym[n]}
        elif n in ex.calculated:
            found = set(ex.calculated[n].free_symbols)
        elif n.startswith("v_app_"):
            found = {side[n[-1]]}
        elif n.startswith("tau_"):
            found = current[n[-1]]
        elif n == "P_el":
            found = current["L"] | current["R"]
        elif n.startswith(("gyro_", "acc_")):
            found = imu(ex.imu["xyz".index(n[-1]) + (3 if n.startswith("acc_") else 0)])
        elif n.startswith("enc_"):
            found = set(ex.encoder_angles["LR".index(n[-1])].free_symbols)
        else:
            found = set()  # fallen: discrete, changed at events only
        outputs[n] = ordered(found)
    rates = {
        "x": {x_dot},
        "psi": {sym["psi_dot"]},
        "phi": {sym["phi_dot"]},
        "x_dot": accelerations[0],
        "psi_dot": accelerations[1],
        "phi_dot": accelerations[2],
        "X": {x_dot, psi},
        "Y": {x_dot, psi},
        "i_L": current["L"],
        "i_R": current["R"],
    }
    derivatives = {d.name: ordered(rates[d.state]) for d in MOTOR_DERIVATIVES}
    return outputs, derivatives


def build_motor_native_fmu(
    output: Path | str = DEFAULT_MOTOR_OUTPUT,
    starts: Mapping[str, float] | None = None,
    *,
    win64: bool | None = None,
) -> Path:
    """Write the native motor FMU to ``output``; ``starts`` replace start values (XML and C).
    ``win64``: cross-compile the Windows DLL (``None``: if the MinGW compiler is installed)."""
    from twip_fmu.build.documentation import motor_documentation_html
    from twip_fmu.model.integrator import DEFAULT_TOLERANCE

    starts = validated_starts(starts or {}, ROBOT_VARIABLES)
    guid, files = motor_sources(starts)
    outputs, derivatives = motor_dependencies()
    root = native_model_description(
        model_identifier=MOTOR_IDENTIFIER,
        guid=guid,
        source_files=MOTOR_C_FILES,
        output_dependencies=outputs,
        derivative_dependencies=derivatives,
        starts=starts,
        tolerance=DEFAULT_TOLERANCE,
        variables=ROBOT_VARIABLES,
        derivatives=MOTOR_DERIVATIVES,
        model_name="TWIP_motor",
        description=MOTOR_DESCRIPTION,
        stop_time=5.0,
    )
    documentation = motor_documentation_html()
    return package_fmi2_fmu(
        Path(output), MOTOR_IDENTIFIER, files, MOTOR_C_FILES, root, win64, documentation
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m twip_fmu.build.native.motor",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_out_option(
        parser, f"FMU to write (default {DEFAULT_MOTOR_OUTPUT})", default=DEFAULT_MOTOR_OUTPUT
    )
    add_params_option(
        parser,
        "parameter set of the motor FMU (e.g. scenarios/params/nxtway_gs.ssv) whose values "
        "become its start values",
    )
    add_no_win64_option(parser)
    args = parser.parse_args(argv)
    from twip_fmu.build.fmu import check_output_file
    from twip_fmu.io.console import fail

    try:
        starts = read_params_file(args.params, ROBOT_VARIABLES)
    except ValueError as error:
        return fail(str(error))
    if (why := check_output_file(Path(args.out))) is not None:
        return fail(f"-o: {why}")
    path = build_motor_native_fmu(args.out, starts, win64=False if args.no_win64 else None)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

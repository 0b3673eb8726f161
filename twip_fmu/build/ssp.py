"""The plant, alone or balanced by the LQR controller, as SSP 1.0 packages for co-simulation tools
that load SSP: ``dist/TWIP.ssp`` (:func:`build_ssp`) and ``dist/TWIP_closed_loop.ssp``
(:func:`build_closed_loop_ssp`).

Layout of the zip::

    SystemStructure.ssd      one system with one component, ``twip``
    resources/TWIP.fmu       the plant FMU
    resources/<set>.ssv      the parameter set bound to the component (``table1.ssv`` by default)

Contract of :func:`build_ssp`:

* The component's connectors are the FMU's variables, generated from ``twip_fmu.model.variables``:
  parameters as ``kind="parameter"``, torques as ``input``, everything computed as ``output``,
  each with its type, unit and description; ``ssd:Units`` defines every unit used, as SSP
  requires.
* The parameter set is bound with ``ssd:ParameterBinding source="resources/<set>.ssv"``. Without
  an ``ssv`` argument it holds Table 1 (the variable table's start values). A given ``.ssv`` is
  read with :func:`twip_fmu.io.ssv.read_ssv` (validated, whole file rejected on any problem) and
  written back in the FMU's own units: libcosim and Ecos read ``value`` and ignore ``unit``, so
  a file in grams would otherwise reach them as kilograms.
* ``ssd:DefaultExperiment`` carries the FMU's default start and stop time and, as an OSP
  annotation, a fixed-step algorithm at the FMU's default step, so libcosim needs no step size.
* Element names and the ``ssd``/``ssc``/``ssv`` prefixes follow the SSP 1.0 schemas; libcosim
  and Ecos match the prefixes literally, so they are fixed here.

What importers do with it (measured in tests/test_importers.py): libcosim applies the first
parameter set of a component by default, but only to parameters and inputs, so an initial tilt
``phi`` in the set is ignored there with a warning; Ecos applies a set only when asked for it by
name (``--parameterSet table1``, ``init(parameter_set="table1")``), to any variable.

The closed loop (``dist/TWIP_closed_loop.ssp``, :func:`build_closed_loop_ssp`)::

    SystemStructure.ssd      one system, components ``twip`` (plant) and ``lqr`` (controller)
    resources/TWIP.fmu       the plant FMU, with its parameter set bound as above
    resources/TWIP_LQR.fmu   the controller FMU
    resources/lqr/<set>.ssv  only if controller parameters are given: the set bound to ``lqr``

* ``lqr``'s connectors come from ``twip_fmu.model.controller_variables`` as ``twip``'s come from
  ``twip_fmu.model.variables``. ``ssd:Connections`` wire the six measured states
  ``twip.<state> -> lqr.<state>`` and the commands ``lqr.tau_L -> twip.tau_L``,
  ``lqr.tau_R -> twip.tau_R``; the references ``x_ref``, ``v_ref``, ``psi_ref`` stay open
  (their start value, 0, holds the robot upright at the origin).
* The gains, limit and mode are the controller FMU's own start values (the LQR design it was
  built with) unless ``controller_parameters`` are given; those are bound as
  ``resources/lqr/<set>.ssv`` under the plant's set name ``<set>``, so that Ecos, which applies
  sets by name, applies both with one ``init(parameter_set=...)``.
* ``ssd:DefaultExperiment`` is the controller FMU's default experiment (0 to 5 s at 1 ms for the
  balance test), with the same OSP fixed-step annotation.
* The controller delays its command by one communication step (``twip_fmu.fmu.controller``),
  so the loop has no algebraic loop and a Jacobi master (libcosim steps all components in
  parallel, then transfers the connections) computes what ``twip_fmu.simulate.cosim``'s fmpy master
  does.

Measured in tests/test_closed_loop_ssp.py: libcosim (``from_ssp_file``) and Ecos (in-process)
run the package as it is, apply both bound sets (libcosim by default, Ecos by name; the
controller's Boolean ``track_speed`` included) and agree with the fmpy master to 1e-13 in every
state and command at every communication point of the 5 s balance test.
"""

from __future__ import annotations

import argparse
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from pathlib import Path

# The plant's package and the command live here; what the packages share and the closed loop
# are modules of their own (issue 13: no module over 600 lines), re-exported for callers.
from twip_fmu.build import ssp_base
from twip_fmu.build.fmu import add_out_option
from twip_fmu.build.model_description import Experiment
from twip_fmu.build.ssp_base import (
    COMPONENT,
    CONTROLLER_COMPONENT,
    CONTROLLER_RESOURCE,
    DEFAULT_CLOSED_LOOP_OUTPUT,
    DEFAULT_FMU,
    DEFAULT_MOTOR_CLOSED_LOOP_OUTPUT,
    DEFAULT_OUTPUT,
    DEFAULT_PARAMETER_SET,
    FMU_RESOURCE,
    MOTOR_PREFIX,
    OSP_NS,
    SSD_FILE,
    SSD_NS,
    SSP_VERSION,
    Connection,
    controller_table,
    fmu_experiment,
    fmu_parameters,
    plant_table,
)
from twip_fmu.build.ssp_closed_loop import (
    CLOSED_LOOP_CONNECTIONS,
    build_closed_loop_ssp,
    closed_loop_output,
    closed_loop_structure,
    controller_set_resource,
    loop_connections,
    motor_controller_parameters,
)
from twip_fmu.io.options import add_params_option
from twip_fmu.io.ssv import SsvError
from twip_fmu.model.variables import VARIABLES

#: The module's public names, those of its parts included: callers import them from here.
__all__ = [
    "CLOSED_LOOP_CONNECTIONS",
    "COMPONENT",
    "CONTROLLER_COMPONENT",
    "CONTROLLER_RESOURCE",
    "DEFAULT_CLOSED_LOOP_OUTPUT",
    "DEFAULT_FMU",
    "DEFAULT_MOTOR_CLOSED_LOOP_OUTPUT",
    "DEFAULT_OUTPUT",
    "DEFAULT_PARAMETER_SET",
    "FMU_RESOURCE",
    "MOTOR_PREFIX",
    "OSP_NS",
    "SSD_FILE",
    "SSD_NS",
    "SSP_VERSION",
    "Connection",
    "add_arguments",
    "build_closed_loop_ssp",
    "build_ssp",
    "closed_loop_output",
    "closed_loop_structure",
    "controller_set_resource",
    "controller_table",
    "fmu_experiment",
    "fmu_parameters",
    "loop_connections",
    "main",
    "motor_controller_parameters",
    "plant_table",
    "run",
    "system_structure",
]


def system_structure(
    parameter_set: str,
    experiment: Experiment | None = None,
    model_identifier: str = "TWIP",
) -> ET.Element:
    """The ``ssd:SystemStructureDescription`` element, binding ``resources/<parameter_set>.ssv``
    to the plant ``model_identifier`` (the torque plant's ``TWIP`` by default)."""
    variables = plant_table(model_identifier)
    motor = variables is not VARIABLES
    root = ssp_base._root(model_identifier)
    system = ET.SubElement(
        root,
        ssp_base._q(SSD_NS, "System"),
        {
            "name": model_identifier,
            "description": "Two-wheeled inverted pendulum robot: "
            + (
                "motor voltages in, states and sensors out"
                if motor
                else "wheel torques in, states out"
            ),
        },
    )
    elements = ET.SubElement(system, ssp_base._q(SSD_NS, "Elements"))
    source = f"resources/{model_identifier}.fmu" if motor else FMU_RESOURCE
    ssp_base._component(elements, COMPONENT, source, variables, f"resources/{parameter_set}.ssv")
    ssp_base._units_and_experiment(root, variables, experiment or Experiment())
    return root


def build_ssp(fmu: Path, out: Path = DEFAULT_OUTPUT, ssv: Path | None = None) -> Path:
    """Write the SSP package ``out`` around ``fmu``, binding ``ssv`` (default: Table 1).

    Raises :class:`twip_fmu.io.ssv.SsvError` if ``ssv`` is invalid; nothing is written then.
    """
    fmu, out = Path(fmu), Path(out)
    identifier = ssp_base._model_identifier(fmu)
    variables = plant_table(identifier)
    with tempfile.TemporaryDirectory(prefix="twip_ssp_") as tmp:
        name, ssv_file = ssp_base._parameter_set(ssv, Path(tmp), variables)
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(out.name + ".part")
        try:
            with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as package:
                structure = system_structure(name, model_identifier=identifier)
                package.writestr(SSD_FILE, ssp_base._to_bytes(structure))
                source = FMU_RESOURCE if variables is VARIABLES else f"resources/{identifier}.fmu"
                # The FMU is a zip already; deflating it again gains nothing.
                package.write(fmu, source, compress_type=zipfile.ZIP_STORED)
                package.write(ssv_file, f"resources/{ssv_file.name}")
            part.replace(out)
        finally:
            part.unlink(missing_ok=True)  # an error or Ctrl-C leaves no partial package
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``twip-fmu ssp`` (and of ``python -m twip_fmu.build.ssp``)."""
    parser.add_argument(
        "--fmu",
        type=Path,
        default=DEFAULT_FMU,
        help=f"the plant FMU to package (default {DEFAULT_FMU})",
    )
    parser.add_argument(
        "--controller",
        type=Path,
        metavar="FMU",
        help="package the closed loop with this controller FMU: TWIP_LQR (`twip-fmu "
        "build-controller`) for the torque plant, its gains its start values; TWIP_motor_LQR "
        "(`twip-fmu build-motor-controller`) for a motor plant, bound the voltage LQR designed "
        "for the plant's parameter set",
    )
    add_out_option(
        parser,
        f"SSP file to write (default {DEFAULT_OUTPUT}, with --controller "
        f"{DEFAULT_CLOSED_LOOP_OUTPUT}, for a motor plant {DEFAULT_MOTOR_CLOSED_LOOP_OUTPUT} "
        "or, native, dist/TWIP_motor_closed_loop_native.ssp)",
        metavar="FILE.ssp",
    )
    add_params_option(parser, "parameter set to bind to the plant (default: Table 1)")
    parser.set_defaults(run=run)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m twip_fmu.build.ssp",
        description="Write the plant's SSP 1.0 package, or with --controller the closed loop's.",
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Write the SSP package from parsed options; a user error prints one message, returns 2."""
    from twip_fmu.io.console import fail

    for fmu, plant in ((args.fmu, True), (args.controller, False)):
        if fmu is not None and not fmu.is_file():
            motor = Path(fmu).stem.startswith(MOTOR_PREFIX)
            how = "twip-fmu build" + ("-motor" if motor else "") + ("" if plant else "-controller")
            return fail(f"{fmu}: no such FMU; build it first with `{how} -o {fmu}`")
    try:
        if args.controller is None:
            path = build_ssp(args.fmu, args.out or DEFAULT_OUTPUT, args.params)
        else:
            path = build_closed_loop_ssp(
                args.fmu, args.controller, args.out or closed_loop_output(args.fmu), args.params
            )
    except SsvError as error:
        return fail(str(error))
    except ValueError as error:
        return fail(f"--fmu {args.fmu} --controller {args.controller}: {error}")
    except OSError as error:
        return fail(
            f"{error.filename}: {error.strerror}; give readable inputs and a writable output file"
        )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

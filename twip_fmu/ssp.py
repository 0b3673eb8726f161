"""The plant as an SSP 1.0 package (``dist/TWIP.ssp``) for co-simulation tools that load SSP.

Layout of the zip::

    SystemStructure.ssd      one system with one component, ``twip``
    resources/TWIP.fmu       the plant FMU
    resources/<set>.ssv      the parameter set bound to the component (``table1.ssv`` by default)

Contract of :func:`build_ssp`:

* The component's connectors are the FMU's variables, generated from ``twip_fmu.variables``:
  parameters as ``kind="parameter"``, torques as ``input``, everything computed as ``output``,
  each with its type, unit and description; ``ssd:Units`` defines every unit used, as SSP
  requires.
* The parameter set is bound with ``ssd:ParameterBinding source="resources/<set>.ssv"``. Without
  an ``ssv`` argument it holds Table 1 (the variable table's start values). A given ``.ssv`` is
  read with :func:`twip_fmu.ssv.read_ssv` (validated, whole file rejected on any problem) and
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
"""

from __future__ import annotations

import argparse
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from . import __version__
from .model_description import Experiment
from .ssv import SSC_NS, SSV_NS, SsvError, read_ssv, write_ssv
from .variables import BASE_UNITS, PARAMETERS, VARIABLES, Variable

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
SSP_VERSION = "1.0"

#: The component's instance name: variables are ``twip.phi`` in libcosim, ``twip::phi`` in Ecos.
COMPONENT = "twip"
SSD_FILE = "SystemStructure.ssd"
FMU_RESOURCE = "resources/TWIP.fmu"
DEFAULT_PARAMETER_SET = "table1"
DEFAULT_FMU = Path("dist") / "TWIP.fmu"
DEFAULT_OUTPUT = Path("dist") / "TWIP.ssp"

_KIND = {"parameter": "parameter", "input": "input", "output": "output"}


def _q(namespace: str, local: str) -> str:
    return f"{{{namespace}}}{local}"


def _connector(connectors: ET.Element, var: Variable) -> None:
    connector = ET.SubElement(connectors, _q(SSD_NS, "Connector"), {
        "name": var.name,
        "kind": _KIND[var.causality],
        "description": var.description,
    })
    ET.SubElement(connector, _q(SSC_NS, var.type), {"unit": var.unit} if var.unit else {})


def system_structure(parameter_set: str, experiment: Experiment | None = None) -> ET.Element:
    """The ``ssd:SystemStructureDescription`` element, binding ``resources/<parameter_set>.ssv``."""
    experiment = experiment or Experiment()
    root = ET.Element(_q(SSD_NS, "SystemStructureDescription"), {
        "version": SSP_VERSION,
        "name": "TWIP",
        "generationTool": f"twip-fmu {__version__}",
    })
    system = ET.SubElement(root, _q(SSD_NS, "System"), {
        "name": "TWIP",
        "description": "Two-wheeled inverted pendulum robot: wheel torques in, states out",
    })
    elements = ET.SubElement(system, _q(SSD_NS, "Elements"))
    component = ET.SubElement(elements, _q(SSD_NS, "Component"), {
        "name": COMPONENT,
        "type": "application/x-fmu-sharedlibrary",
        "source": FMU_RESOURCE,
        "implementation": "CoSimulation",
    })
    # TElement's sequence: Connectors before ParameterBindings.
    connectors = ET.SubElement(component, _q(SSD_NS, "Connectors"))
    for var in VARIABLES:
        _connector(connectors, var)
    bindings = ET.SubElement(component, _q(SSD_NS, "ParameterBindings"))
    ET.SubElement(bindings, _q(SSD_NS, "ParameterBinding"), {
        "type": "application/x-ssp-parameter-set",
        "source": f"resources/{parameter_set}.ssv",
    })

    units = ET.SubElement(root, _q(SSD_NS, "Units"))
    for name in dict.fromkeys(v.unit for v in VARIABLES if v.unit):
        unit = ET.SubElement(units, _q(SSC_NS, "Unit"), {"name": name})
        ET.SubElement(unit, _q(SSC_NS, "BaseUnit"),
                      {base: str(power) for base, power in BASE_UNITS[name].items()})

    default = ET.SubElement(root, _q(SSD_NS, "DefaultExperiment"), {
        "startTime": repr(experiment.start_time),
        "stopTime": repr(experiment.stop_time),
    })
    annotations = ET.SubElement(default, _q(SSD_NS, "Annotations"))
    annotation = ET.SubElement(annotations, _q(SSC_NS, "Annotation"),
                               {"type": "com.opensimulationplatform"})
    algorithm = ET.SubElement(annotation, _q(OSP_NS, "Algorithm"))
    ET.SubElement(algorithm, _q(OSP_NS, "FixedStepAlgorithm"),
                  {"baseStepSize": repr(experiment.step_size)})
    return root


def _to_bytes(root: ET.Element) -> bytes:
    for prefix, namespace in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS), ("osp", OSP_NS)):
        ET.register_namespace(prefix, namespace)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _parameter_set(ssv: Path | None, folder: Path) -> tuple[str, Path]:
    """Write the bound ``.ssv`` into ``folder`` in the FMU's units: ``(set name, file)``."""
    values: Mapping[str, float]
    if ssv is None:
        name = DEFAULT_PARAMETER_SET
        values = {v.name: float(v.start) for v in PARAMETERS}
        comment = "Table 1 of the paper, bound to the TWIP component by SystemStructure.ssd."
    else:
        name = Path(ssv).stem
        values = read_ssv(ssv)
        comment = (f"{Path(ssv).name} in the FMU's units (libcosim and Ecos ignore unit "
                   "attributes), bound to the TWIP component by SystemStructure.ssd.")
    path = folder / f"{name}.ssv"
    write_ssv(path, values, name=name, comment=comment)
    return name, path


def build_ssp(fmu: Path, out: Path = DEFAULT_OUTPUT, ssv: Path | None = None) -> Path:
    """Write the SSP package ``out`` around ``fmu``, binding ``ssv`` (default: Table 1).

    Raises :class:`twip_fmu.ssv.SsvError` if ``ssv`` is invalid; nothing is written then.
    """
    fmu, out = Path(fmu), Path(out)
    with tempfile.TemporaryDirectory(prefix="twip_ssp_") as tmp:
        name, ssv_file = _parameter_set(ssv, Path(tmp))
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(out.name + ".part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as package:
            package.writestr(SSD_FILE, _to_bytes(system_structure(name)))
            # The FMU is a zip already; deflating it again gains nothing.
            package.write(fmu, FMU_RESOURCE, compress_type=zipfile.ZIP_STORED)
            package.write(ssv_file, f"resources/{ssv_file.name}")
    part.replace(out)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m twip_fmu.ssp",
                                     description="Write the plant's SSP 1.0 package.")
    parser.add_argument("--fmu", type=Path, default=DEFAULT_FMU,
                        help=f"the plant FMU to package (default {DEFAULT_FMU})")
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT,
                        help=f"SSP file to write (default {DEFAULT_OUTPUT})")
    parser.add_argument("--params", type=Path, metavar="FILE.ssv",
                        help="parameter set to bind to the component (default: Table 1)")
    args = parser.parse_args(argv)
    if not args.fmu.is_file():
        parser.exit(2, f"error: {args.fmu} not found (build it with `python build_fmu.py`)\n")
    try:
        path = build_ssp(args.fmu, args.output, args.params)
    except SsvError as error:
        parser.exit(2, f"error: {error}\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

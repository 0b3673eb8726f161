"""Writing SSP parameter files (``.ssv``) that :func:`twip_fmu.io.ssv.read_ssv` reads back exactly.

Part of :mod:`twip_fmu.io.ssv` (which re-exports :func:`write_ssv`).
"""

from __future__ import annotations

import textwrap
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

from twip_fmu.io import ssv_base
from twip_fmu.io.ssv_units import _BASE_NAMES
from twip_fmu.model.variables import BASE_UNITS, VARIABLES, Variable


def write_ssv(
    path: str | Path,
    values: Mapping[str, float],
    name: str | None = None,
    comment: str | None = None,
    variables: Sequence[Variable] = VARIABLES,
) -> None:
    """Write ``values`` (table units) as a ``.ssv`` file that :func:`read_ssv` reads back exactly
    (with the same ``variables``, the torque plant's table by default).

    Entries are written in table order with ``repr`` precision, each in its table unit, and
    ``ssv:Units`` defines every unit used. ``name`` is the parameter set's name (default: the file
    stem); ``comment`` becomes an XML comment at the top, wrapped to 94 columns. Invalid values
    raise :class:`SsvError` and no file is written.
    """
    problems: list[str] = []
    names = ssv_base.settable(variables)
    for key, value in values.items():
        variable = names.get(key)
        if variable is None:
            problems.append(f"parameter {key!r}: {ssv_base._unknown_name(key, variables)}")
        elif (problem := variable.check(float(value))) is not None:
            problems.append(f"parameter {key!r}: {problem}")
    if comment is not None and ("--" in comment or comment.endswith("-")):
        problems.append("the comment must not contain '--' or end in '-' (XML comment syntax)")
    if problems:
        raise ssv_base.SsvError(path, problems)

    path = Path(path)
    root = ET.Element(
        ssv_base.ssv_tag("ParameterSet"),
        {
            "version": ssv_base.SSV_VERSION,
            "name": path.stem if name is None else name,
            "generationTool": "twip-fmu",
        },
    )
    if comment is not None:
        # No breaks at hyphens: the wrapped text then reads back (whitespace-normalized) as is.
        lines = textwrap.wrap(comment, width=94, break_on_hyphens=False, break_long_words=False)
        root.append(ET.Comment("".join(f"\n    {line}" for line in lines) + "\n  "))
    parameters = ET.SubElement(root, ssv_base.ssv_tag("Parameters"))
    used_units: list[str] = []
    for variable in names.values():  # table order: the same values give the same file
        if variable.name not in values:
            continue
        parameter = ET.SubElement(
            parameters, ssv_base.ssv_tag("Parameter"), {"name": variable.name}
        )
        if variable.type == "Integer":
            integer = {"value": str(int(values[variable.name]))}
            ET.SubElement(parameter, ssv_base.ssv_tag("Integer"), integer)
            continue
        attributes = {"value": repr(float(values[variable.name]))}
        if variable.unit is not None:
            attributes["unit"] = variable.unit
            if variable.unit not in used_units:
                used_units.append(variable.unit)
        ET.SubElement(parameter, ssv_base.ssv_tag("Real"), attributes)
    if used_units:
        # SSP requires every unit referenced by a value to be defined in the file.
        units = ET.SubElement(root, ssv_base.ssv_tag("Units"))
        for unit_name in used_units:
            unit = ET.SubElement(units, ssv_base.ssc_tag("Unit"), {"name": unit_name})
            exponents = BASE_UNITS[unit_name]
            ET.SubElement(
                unit,
                ssv_base.ssc_tag("BaseUnit"),
                {b: str(exponents[b]) for b in _BASE_NAMES if exponents.get(b)},
            )
    # The prefixes the standard uses; registering maps only these two URIs, for all writers.
    ET.register_namespace("ssv", ssv_base.SSV_NS)
    ET.register_namespace("ssc", ssv_base.SSC_NS)
    tree = ET.ElementTree(root)
    ET.indent(tree, space="  ")
    # Written under a temporary name and renamed: a failed write leaves no partial file.
    part = path.with_name(f".{path.name}.part")
    try:
        with part.open("wb") as file:
            tree.write(file, encoding="UTF-8", xml_declaration=True)
            file.write(b"\n")
        part.replace(path)
    finally:
        part.unlink(missing_ok=True)

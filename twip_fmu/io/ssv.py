"""Parameter overrides as SSP 1.0 parameter value files (``.ssv``).

A ``.ssv`` file (SSP 1.0, "SystemStructureParameterValues") looks like::

    <ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
                      xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
                      version="1.0" name="heavy_payload">
      <ssv:Parameters>
        <ssv:Parameter name="m_B"><ssv:Real value="25000" unit="g"/></ssv:Parameter>
      </ssv:Parameters>
      <ssv:Units>
        <ssc:Unit name="g"><ssc:BaseUnit kg="1" factor="0.001"/></ssc:Unit>
      </ssv:Units>
    </ssv:ParameterSet>

Contract of :func:`read_ssv`:

* Settable are the variables of ``twip_fmu.model.variables.VARIABLES`` that take a start value:
  parameters, inputs and the states (outputs with ``initial="exact"``, e.g. an initial tilt
  ``phi``). Every settable variable is a Real, so only ``ssv:Real`` is accepted.
* Values are returned in the table's unit. A value in another unit is converted when the unit's
  SI base-unit exponents equal those of the table's unit: ``SI = factor * value + offset``, as in
  SSP and FMI. Unit names resolve first to the file's ``ssv:Units`` (the standard requires that),
  then to :data:`BUILTIN_UNITS`, a small set of common names, so hand-written files may omit the
  definitions. A file-defined unit that contradicts the built-in meaning of its name (``mm``
  without ``factor="0.001"``) is an error rather than a silent factor of 1000. A value without a
  ``unit`` attribute is in the table's unit, as SSP says, and is read so; where the variable has
  a unit, :func:`read_parameter_file` warns, naming the unit assumed (``m_B = 20000`` without a
  unit is 20000 kg, not 20 kg).
* An input (``tau_L``, ``tau_R``) may be set, as SSP allows, but only its start value is: an
  importer that drives the input overrides it from the first step on (``twip-fmu simulate``
  takes the torques from the scenario's ``[inputs]``), so a value other than 0 is warned about.
* Warnings never change what is read; they are returned with the values
  (:class:`ParameterFile`) for the commands to print. :func:`read_ssv` returns the values only.
* The file is parsed with defusedxml and any DTD is rejected, so entity expansion ("billion
  laughs") and external entities (XXE) never happen: the attack is refused at ``<!DOCTYPE``.
* All problems of a file are collected and raised together as one :class:`SsvError`; either every
  value is valid and returned, or nothing is. The message lists the first
  :data:`MAX_REPORTED` problems and says how many more there are (``problems`` has them all).
* A file larger than :data:`MAX_SSV_BYTES` (1 MB; a file setting every variable of the FMU,
  with units and comments, is about 3 KB) is refused before it is parsed.
* A value is a double: a number that overflows double precision (``1e400``) or that rounds to 0
  although it is not 0 (``1e-400``) is refused with that reason, also when the overflow or
  underflow happens in the conversion to the table's unit.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal, localcontext
from pathlib import Path

import defusedxml
import defusedxml.ElementTree as SafeET

# The reader lives here; what writing shares with it, the units and the writer are modules of
# their own (issue 13: no module over 600 lines).
from twip_fmu.io.ssv_base import (
    MAX_REPORTED,
    SETTABLE,
    SSC_NS,
    SSV_NS,
    SSV_VERSION,
    SsvError,
    _unknown_name,
    settable,
    ssc_tag,
    ssv_tag,
)
from twip_fmu.io.ssv_units import _BASE_NAMES, BUILTIN_UNITS, Unit
from twip_fmu.io.ssv_write import write_ssv
from twip_fmu.model.physics import TABLE1, Parameters
from twip_fmu.model.variables import BASE_UNITS, BY_NAME, VARIABLES, Variable

#: The module's public names, those of its parts included: callers import them from here.
__all__ = [
    "BUILTIN_UNITS",
    "MAX_REPORTED",
    "MAX_SSV_BYTES",
    "SETTABLE",
    "SSC_NS",
    "SSV_NS",
    "SSV_VERSION",
    "ParameterFile",
    "SsvError",
    "Unit",
    "parameters_from_values",
    "read_parameter_file",
    "read_params_option",
    "read_ssv",
    "settable",
    "write_ssv",
]

#: The largest parameter file read [bytes].
MAX_SSV_BYTES = 1_000_000
#: The value types of ``ssv:Parameter`` in SSP 1.0.
_VALUE_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
# xs:double's lexical space. Python's float() also takes "1_000", "infinity" and "nan" in any
# case, which other SSP tools would reject; a file should mean the same everywhere.
_XS_DOUBLE = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?|[+-]?INF|NaN")
_XS_INT = re.compile(r"[+-]?\d+")


@dataclass(frozen=True)
class ParameterFile:
    """A read ``.ssv`` file: its values (table units, file order) and what it is warned about
    (one sentence each, naming the parameter; the path is not repeated in them)."""

    path: Path
    values: Mapping[str, float]
    warnings: tuple[str, ...] = ()

    def warning_lines(self) -> list[str]:
        """``warning: <path>: <warning>`` for each warning, as the commands print them."""
        return [f"warning: {self.path}: {w}" for w in self.warnings]


def read_ssv(path: str | Path, variables: Sequence[Variable] = VARIABLES) -> dict[str, float]:
    """Read a ``.ssv`` file: ``{variable name: value in the table's unit}``, in file order.

    Raises :class:`SsvError` listing every problem if anything in the file is invalid (see the
    module docstring); ``OSError`` if the file cannot be read. The file's warnings are dropped:
    a command that reads a file a user gave uses :func:`read_parameter_file` and prints them.
    """
    return dict(read_parameter_file(path, variables).values)


def read_parameter_file(
    path: str | Path, variables: Sequence[Variable] = VARIABLES
) -> ParameterFile:
    """:func:`read_ssv` with the file's warnings (a unit-less value, an input set); the names
    are those of ``variables`` (the torque plant's table by default; the motor FMU's
    ``ROBOT_VARIABLES`` for its parameter sets)."""
    with Path(path).open("rb") as file:
        data = file.read(MAX_SSV_BYTES + 1)
    if len(data) > MAX_SSV_BYTES:
        raise SsvError(
            path,
            [
                f"larger than {MAX_SSV_BYTES:,} bytes, the limit for a parameter file "
                "(one that sets "
                "every variable of the FMU is about 3 KB)"
            ],
        )
    try:
        # forbid_dtd rejects the DOCTYPE itself: no entity is ever declared, let alone expanded,
        # and no external DTD or entity is fetched.
        root = SafeET.fromstring(data, forbid_dtd=True)
    except defusedxml.DTDForbidden as exc:
        raise SsvError(
            path,
            [
                f"a document type declaration (<!DOCTYPE {exc.name} ...>) is not allowed: DTDs "
                "enable entity-expansion and external-entity attacks, and SSP files need none; "
                "remove it"
            ],
        ) from None
    except defusedxml.DefusedXmlException as exc:
        # Defence in depth: without a DTD no entity or external reference can be declared.
        raise SsvError(path, [f"forbidden XML construct: {exc}"]) from None
    except ET.ParseError as exc:
        raise SsvError(path, [f"not well-formed XML: {exc}"]) from None
    reader = _Reader(variables)
    values = reader.parameter_set(root)
    if reader.problems:
        raise SsvError(path, reader.problems)
    return ParameterFile(Path(path), values, tuple(reader.warnings))


class _Reader:
    """Walks a parsed ``ssv:ParameterSet``, collecting problems instead of stopping at the first."""

    def __init__(self, variables: Sequence[Variable]) -> None:
        self.variables = variables
        self.settable = settable(variables)
        self.problems: list[str] = []
        self.warnings: list[str] = []
        #: Entry index of each parameter name's first occurrence, to report duplicates.
        self.seen: dict[str, int] = {}

    def parameter_set(self, root: ET.Element) -> dict[str, float]:
        expected = ssv_tag("ParameterSet")
        if root.tag != expected:
            self.problems.append(
                f"root element is <{_pretty(root.tag)}>, expected <ssv:ParameterSet> in "
                f"namespace {SSV_NS} (SSP 1.0 parameter values)"
            )
            return {}  # nothing below a foreign root can be interpreted
        version = root.get("version")
        if version != SSV_VERSION:
            got = "no version attribute" if version is None else f"version={version!r}"
            self.problems.append(f'ssv:ParameterSet has {got}; valid: version="{SSV_VERSION}"')
        if root.get("name") is None:
            self.problems.append("ssv:ParameterSet has no name attribute (required by SSP)")

        allowed = {ssv_tag(n) for n in ("Parameters", "Enumerations", "Units", "Annotations")}
        for child in root:
            if _is_markup(child):
                continue
            if child.tag not in allowed:
                self.problems.append(
                    f"unexpected element <{_pretty(child.tag)}> in ssv:ParameterSet; allowed: "
                    "ssv:Parameters, ssv:Enumerations, ssv:Units, ssv:Annotations"
                )
        units = self.units(root.findall(ssv_tag("Units")))
        parameter_lists = root.findall(ssv_tag("Parameters"))
        if len(parameter_lists) != 1:
            self.problems.append(
                f"ssv:ParameterSet has {len(parameter_lists)} ssv:Parameters elements; "
                "it needs exactly one"
            )
        values: dict[str, float] = {}
        for parameters in parameter_lists:
            for index, element in enumerate(_elements(parameters), start=1):
                if element.tag != ssv_tag("Parameter"):
                    self.problems.append(
                        f"entry {index}: unexpected element <{_pretty(element.tag)}> in "
                        "ssv:Parameters; only ssv:Parameter is allowed"
                    )
                    continue
                self.parameter(index, element, units, values)
        return values

    def units(self, unit_lists: list[ET.Element]) -> dict[str, Unit]:
        """The file's ``ssv:Units`` on top of :data:`BUILTIN_UNITS`."""
        units = dict(BUILTIN_UNITS)
        defined: set[str] = set()
        for element in (u for unit_list in unit_lists for u in _elements(unit_list)):
            name = element.get("name")
            where = f"ssv:Units: unit {name!r}"
            if element.tag != ssc_tag("Unit") or name is None:
                self.problems.append(
                    f"ssv:Units: unexpected <{_pretty(element.tag)}>; expected <ssc:Unit name=...>"
                )
                continue
            if name in defined:
                self.problems.append(f"{where} is defined more than once")
                continue
            defined.add(name)
            base = element.find(ssc_tag("BaseUnit"))
            if base is None:
                self.problems.append(f"{where} has no ssc:BaseUnit child")
                continue
            unit = self.base_unit(where, base)
            if unit is None:
                continue
            builtin = BUILTIN_UNITS.get(name)
            if builtin is not None and not unit.same_as(builtin):
                self.problems.append(
                    f"{where} is defined as {unit.describe()}, but {name!r} means "
                    f"{builtin.describe()}; correct the definition or use another name"
                )
                continue
            units[name] = unit
        return units

    def base_unit(self, where: str, base: ET.Element) -> Unit | None:
        ok = True
        exponents: dict[str, int] = {}
        numbers: dict[str, str] = {"factor": "1", "offset": "0"}
        for attribute, text in base.attrib.items():
            text = text.strip()
            if attribute in _BASE_NAMES and _XS_INT.fullmatch(text):
                exponents[attribute] = int(text)
            elif attribute in numbers and _is_finite_double(text):
                numbers[attribute] = text
            elif attribute in _BASE_NAMES or attribute in numbers:
                kind = "an integer exponent" if attribute in _BASE_NAMES else "a finite number"
                self.problems.append(f"{where}: {attribute}={text!r} is not {kind}")
                ok = False
            elif not attribute.startswith("{"):  # foreign-namespace attributes are extensions
                self.problems.append(
                    f"{where}: unexpected attribute {attribute!r} on ssc:BaseUnit; allowed: "
                    f"{', '.join((*_BASE_NAMES, 'factor', 'offset'))}"
                )
                ok = False
        if ok and Decimal(numbers["factor"]) == 0:
            self.problems.append(f"{where}: factor must not be 0")
            ok = False
        return Unit.of(exponents, numbers["factor"], numbers["offset"]) if ok else None

    def parameter(
        self, index: int, element: ET.Element, units: Mapping[str, Unit], values: dict[str, float]
    ) -> None:
        name = element.get("name")
        if name is None:
            self.problems.append(f"entry {index}: ssv:Parameter has no name attribute")
            return
        where = f"parameter {name!r}"
        first = self.seen.setdefault(name, index)
        if first != index:
            self.problems.append(
                f"{where}: given more than once (entries {first} and {index}); "
                "each variable may be set once"
            )
            return
        variable = self.settable.get(name)
        if variable is None:
            self.problems.append(f"{where}: {_unknown_name(name, self.variables)}")
            return
        value_tags = {ssv_tag(t) for t in _VALUE_TYPES}
        typed = []
        for child in _elements(element):
            if child.tag in value_tags:
                typed.append(child)
            elif child.tag != ssv_tag("Annotations"):
                self.problems.append(
                    f"{where}: unexpected element <{_pretty(child.tag)}> in ssv:Parameter"
                )
        hint = f'<ssv:{variable.type} value="..." unit="{variable.unit or ""}"/>'
        if len(typed) != 1:
            self.problems.append(
                f"{where}: has {len(typed)} value elements, needs exactly one: {hint}"
            )
            return
        kind = typed[0].tag.rpartition("}")[2]
        if kind != variable.type:
            self.problems.append(
                f"{where}: ssv:{kind} given, but {name} is a {variable.type} variable; use {hint}"
            )
            return
        if kind == "Integer":
            value = self.integer(where, variable, typed[0])
        else:
            value = self.real(where, variable, typed[0], units)
        if value is None:
            return
        values[name] = value
        if variable.causality == "input" and value != 0.0:
            self.warnings.append(
                f"{where}: {name} is an input; the file sets only its start value "
                f"({value:g} {variable.unit or ''}), which a simulation that drives the input "
                "replaces from the first step on (twip-fmu simulate takes the torques from the "
                "scenario's [inputs]; a build makes it the input's start). Set torques in the "
                "scenario instead"
            )

    def integer(self, where: str, variable: Variable, element: ET.Element) -> float | None:
        """An ``ssv:Integer``'s value (SSP: a ``value`` attribute, no unit)."""
        extra = sorted(a for a in element.attrib if a != "value")
        text = (element.get("value") or "").strip()
        if extra:
            self.problems.append(
                f"{where}: unexpected attribute(s) {', '.join(map(repr, extra))} on "
                "ssv:Integer; allowed: value"
            )
        elif not _XS_INT.fullmatch(text):
            self.problems.append(
                f"{where}: value {text!r} is not an integer (xs:int); valid: "
                f"{variable.valid_range()}"
            )
        elif (problem := variable.check(float(int(text)))) is not None:
            self.problems.append(f"{where}: {problem}")
        else:
            return int(text)
        return None

    def real(
        self, where: str, variable: Variable, element: ET.Element, units: Mapping[str, Unit]
    ) -> float | None:
        extra = sorted(a for a in element.attrib if a not in ("value", "unit"))
        if extra:
            # A misspelt "unit" would otherwise read "420" as 420 kg without a word.
            self.problems.append(
                f"{where}: unexpected attribute(s) {', '.join(map(repr, extra))} on ssv:Real; "
                "allowed: value, unit"
            )
            return None
        text = element.get("value")
        if text is None:
            self.problems.append(f"{where}: ssv:Real has no value attribute")
            return None
        text = text.strip()  # xs:double collapses whitespace
        if not _XS_DOUBLE.fullmatch(text):
            self.problems.append(
                f"{where}: value {text!r} is not a number (xs:double, e.g. 0.25 or 2.5e-1); "
                f"valid: {variable.valid_range()}"
            )
            return None
        if not _is_finite_double(text):
            self.problems.append(
                f"{where}: value {text!r} is not a finite number{_beyond_double(text)}; "
                f"valid: {variable.valid_range()}"
            )
            return None
        if float(text) == 0.0 and _nonzero(text):
            self.problems.append(
                f"{where}: value {text!r} underflows to 0 in double precision (the smallest "
                f"positive double is 5e-324); write 0 or a representable value; valid: "
                f"{variable.valid_range()}"
            )
            return None
        target = Unit.of(BASE_UNITS[variable.unit] if variable.unit else {})
        unit_name = element.get("unit")
        if unit_name is None and variable.unit is not None:
            # SSP reads a unit-less value in the variable's unit; a value meant in another one
            # (20000 for 20 kg given in g) would otherwise pass silently if it is in range.
            others = sorted(
                n
                for n, u in BUILTIN_UNITS.items()
                if u.exponents == target.exponents and n != variable.unit
            )
            self.warnings.append(
                f"{where}: value {text} has no unit; read as {text} {variable.unit} "
                f'({variable.name}\'s unit). Add unit="{variable.unit}" to say so, or give the '
                f"unit it is in ({', '.join(others) or 'one defined in ssv:Units'})"
            )
        if unit_name is None or unit_name == variable.unit:
            unit = target
        elif unit_name in units:
            unit = units[unit_name]
        else:
            self.problems.append(
                f"{where}: unit {unit_name!r} is neither defined in the file's ssv:Units nor a "
                f"built-in unit; {_unit_choices(variable, target)}"
            )
            return None
        if unit.exponents != target.exponents:
            self.problems.append(
                f"{where}: unit {unit_name!r} ({unit.dimension()}) cannot be converted to "
                f"{variable.name}'s unit {variable.unit!r} ({target.dimension()}); "
                f"{_unit_choices(variable, target)}"
            )
            return None
        value = _to_table_unit(text, unit)
        if not math.isfinite(value) or (value == 0.0 and _nonzero(text)):
            how = "overflows" if not math.isfinite(value) else "underflows to 0"
            self.problems.append(
                f"{where}: value {text} {unit_name} {how} in double precision when converted to "
                f"{variable.unit!r}; valid: {variable.valid_range()}"
            )
            return None
        problem = variable.check(value)
        if problem is not None:
            given = f" (given as {text} {unit_name})" if unit is not target else ""
            self.problems.append(f"{where}: {problem}{given}")
            return None
        return value


def _to_table_unit(text: str, unit: Unit) -> float:
    if float(text) == 0.0:
        # A zero with an exponent beyond Decimal's range ("0e-99999999999999999999") would be
        # NaN below; a zero needs no exact arithmetic.
        return float(text) * float(unit.factor) + float(unit.offset) if unit.offset else float(text)
    # Exact decimal arithmetic, rounded once: "106 mm" gives the same double as "0.106".
    with localcontext() as context:
        context.prec = 80
        context.traps = dict.fromkeys(context.traps, False)
        value = Decimal(text) * unit.factor
        # Adding a zero offset would turn -0.0 into 0.0; write -> read keeps the sign.
        return float(value + unit.offset if unit.offset else value)


def _is_finite_double(text: str) -> bool:
    return bool(_XS_DOUBLE.fullmatch(text)) and math.isfinite(float(text))


def _nonzero(text: str) -> bool:
    """Whether the xs:double ``text`` denotes a number other than 0 (a digit 1-9 before any
    exponent)."""
    mantissa = re.split(r"[eE]", text, maxsplit=1)[0]
    return any(c in "123456789" for c in mantissa)


def _beyond_double(text: str) -> str:
    """Why a number written with digits is not finite (INF and NaN say it themselves)."""
    if "INF" in text or "NaN" in text:
        return ""
    return " (it overflows double precision: |value| > 1.8e308)"


def _is_markup(element: ET.Element) -> bool:
    """A comment or processing instruction: its tag is the factory function, not a string
    (typeshed types ``tag`` as ``str``, hence the ``object``)."""
    tag: object = element.tag
    return tag is ET.Comment or tag is ET.ProcessingInstruction


def _elements(parent: ET.Element) -> list[ET.Element]:
    return [c for c in parent if not _is_markup(c)]


def _pretty(tag: str) -> str:
    """``{ns}Local`` as ``ssv:Local``/``ssc:Local`` when the namespace is known."""
    prefixes = {SSV_NS: "ssv", SSC_NS: "ssc"}
    if tag.startswith("{"):
        namespace, _, local = tag[1:].partition("}")
        prefix = prefixes.get(namespace)
        return f"{prefix}:{local}" if prefix else f"{local} (namespace {namespace})"
    return f"{tag} (no namespace)"


def _unit_choices(variable: Variable, target: Unit) -> str:
    convertible = sorted(n for n, u in BUILTIN_UNITS.items() if u.exponents == target.exponents)
    return (
        f"give {variable.name} in {variable.unit!r} or a unit of the same dimension "
        f"({', '.join(convertible)}, or one defined in ssv:Units)"
    )


def parameters_from_values(values: Mapping[str, float], base: Parameters = TABLE1) -> Parameters:
    """``base`` (Table 1) with the parameter entries of ``values`` applied.

    Start values of inputs and states (``phi``, ``tau_L`` ...) and the initial state's offsets
    (``phi_0`` ...) are not physical parameters and are left for the caller to pass to the FMU; a
    name the FMU does not have raises ``KeyError``.
    """
    unknown = sorted(set(values) - set(BY_NAME))
    if unknown:
        raise KeyError(f"unknown variable(s) {unknown}; settable: {', '.join(SETTABLE)}")
    return base.with_values(values)


def read_params_option(
    path: str | Path, variables: Sequence[Variable] = VARIABLES
) -> dict[str, float]:
    """The values of a command's ``--params FILE.ssv``, its warnings printed to stderr: the one
    reading of that option for every command that takes it (errors raise :class:`SsvError`)."""
    import sys

    read = read_parameter_file(path, variables)
    for line in read.warning_lines():
        print(line, file=sys.stderr)
    return dict(read.values)

"""What reading and writing SSP parameter files share: namespaces, the error, settable names.

Part of :mod:`twip_fmu.io.ssv` (which re-exports these names).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from pathlib import Path

from twip_fmu.model.variables import VARIABLES, Variable

SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_VERSION = "1.0"
#: The most problems an :class:`SsvError` message lists; the rest are counted.
MAX_REPORTED = 20


def settable(variables: Sequence[Variable]) -> dict[str, Variable]:
    """The variables of a table a parameter file may set (parameters, inputs, states), in
    table order."""
    return {v.name: v for v in variables if v.takes_start}


#: Variables a parameter file for the torque plant may set, in table order.
SETTABLE: dict[str, Variable] = settable(VARIABLES)


def ssv_tag(local: str) -> str:
    """The ElementTree name of ``local`` in the parameter-values namespace (``ssv:``)."""
    return f"{{{SSV_NS}}}{local}"


def ssc_tag(local: str) -> str:
    """The ElementTree name of ``local`` in the common namespace (``ssc:``)."""
    return f"{{{SSC_NS}}}{local}"


class SsvError(ValueError):
    """A parameter file is invalid; ``problems`` lists every problem found, one per entry."""

    def __init__(self, path: str | Path, problems: Iterable[str]) -> None:
        self.path = str(path)
        self.problems = tuple(problems)
        count = f"{len(self.problems)} problem{'s' if len(self.problems) != 1 else ''}"
        lines = "\n".join(f"  - {p}" for p in self.problems[:MAX_REPORTED])
        if len(self.problems) > MAX_REPORTED:
            lines += f"\n  ... and {len(self.problems) - MAX_REPORTED} more"
        super().__init__(f"{self.path}: {count} in SSP parameter file:\n{lines}")


def _unknown_name(name: str, variables: Sequence[Variable] = VARIABLES) -> str:
    names = settable(variables)
    if name in {v.name for v in variables}:
        return (
            f"{name} is a calculated output of the FMU and takes no start value; settable: "
            f"{', '.join(names)}"
        )
    # Case-insensitive, so that "mb" finds "m_B"; "x" and "X" share a key and are both offered.
    lowered: dict[str, list[str]] = {}
    for candidate in names:
        lowered.setdefault(candidate.lower(), []).append(candidate)
    matches = difflib.get_close_matches(name.lower(), list(lowered), n=3)
    close = [n for match in matches for n in lowered[match]]
    if close:
        return f"the FMU has no variable {name!r}; did you mean {' or '.join(close)}?"
    return f"the FMU has no variable {name!r}; settable: {', '.join(names)}"

"""The files the package ships besides its code: the example scenarios and the source of the
FMUs' documentation page.

Both live at the top of the repository (``scenarios/``, ``docs/importing.md``), where a reader
of the checkout finds them. A wheel maps them into the package (pyproject.toml's
``package-dir``: ``twip_fmu.examples`` is ``scenarios/``, ``twip_fmu.manual`` is ``docs/``), so an
installed ``twip-fmu`` reads them from ``site-packages/twip_fmu/``, never from a source tree.
Run from a checkout (``PYTHONPATH`` or an editable install, where the mapping is a path hook and
no folder), the package has no such folder and the checkout's own is used.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: The package's folder on disk. Building an FMU needs real files (pythonfmu copies them), so a
#: package imported from a zip archive is not supported.
_PACKAGE = Path(str(files("twip_fmu")))


def _shipped(installed: str, checkout: str) -> Path:
    inside = _PACKAGE / installed
    return inside if inside.exists() else _PACKAGE.parent / checkout


def examples_dir() -> Path:
    """The folder of the shipped scenarios: the open-loop ``*.toml`` files, ``params/``,
    ``closed_loop/`` and ``sweeps/``."""
    return _shipped("examples", "scenarios")


def fmu_manual() -> Path:
    """The Markdown source of the FMUs' ``documentation/index.html`` (how to import them)."""
    return _shipped("manual/importing.md", "docs/importing.md")

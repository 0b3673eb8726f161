"""Shared fixtures: the FMU is built once per test session from the working tree."""

from __future__ import annotations

from pathlib import Path

import pytest

from twip_fmu.build import build_fmu


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_fmu(tmp_path_factory.mktemp("fmu") / "TWIP.fmu")


@pytest.fixture(scope="session")
def unzipped(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fmpy import extract

    return Path(extract(str(fmu_path), str(tmp_path_factory.mktemp("unzipped"))))

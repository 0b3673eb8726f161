"""Shared fixtures: the FMU is built once per test session from the working tree."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from twip_fmu.build.fmu import build_fmu

#: Set by tests/test_native.py's sanitizer test for the child pytest it starts: the path of an
#: AddressSanitizer build of the native FMU, used instead of building one.
SANITIZED = os.environ.get("TWIP_NATIVE_FMU")


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_fmu(tmp_path_factory.mktemp("fmu") / "TWIP.fmu")


@pytest.fixture(scope="session")
def controller_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The LQR controller FMU with its default design (Table 1, default weights)."""
    from twip_fmu.build.controller import build_controller_fmu

    return build_controller_fmu(tmp_path_factory.mktemp("controller") / "TWIP_LQR.fmu")


@pytest.fixture(scope="session")
def unzipped(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fmpy import extract

    return Path(extract(str(fmu_path), str(tmp_path_factory.mktemp("unzipped"))))


@pytest.fixture(scope="session")
def native_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from twip_fmu.build.native.build import MODEL_IDENTIFIER, build_native_fmu

    if SANITIZED:
        return Path(SANITIZED)
    return build_native_fmu(tmp_path_factory.mktemp("native") / f"{MODEL_IDENTIFIER}.fmu")


@pytest.fixture(scope="session")
def native_unzipped(native_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fmpy import extract

    return Path(extract(str(native_fmu), str(tmp_path_factory.mktemp("native_unzipped"))))

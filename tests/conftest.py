"""Shared fixtures: the FMU is built once per test session from the working tree."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from twip_fmu.build.fmu import build_fmu

if TYPE_CHECKING:
    from twip_fmu.simulate.cosim import ClosedLoop

#: Set by tests/test_native.py's sanitizer test for the child pytest it starts: the path of an
#: AddressSanitizer build of the native FMU, used instead of building one.
SANITIZED = os.environ.get("TWIP_NATIVE_FMU")


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_fmu(tmp_path_factory.mktemp("fmu") / "TWIP.fmu")


@pytest.fixture(scope="session")
def motor_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The Python motor FMU with its default parameters (Table 1's body, the assumed motor)."""
    from twip_fmu.build.robot import build_motor_fmu

    return build_motor_fmu(tmp_path_factory.mktemp("motor") / "TWIP_motor.fmu")


@pytest.fixture(scope="session")
def native_motor_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The native motor FMU (Linux only: no win64 build)."""
    from twip_fmu.build.native.motor import build_motor_native_fmu

    folder = tmp_path_factory.mktemp("native_motor")
    return build_motor_native_fmu(folder / "TWIP_motor_native.fmu", win64=False)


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


@pytest.fixture(scope="session")
def native_controller(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The native LQR controller FMU (Linux only), default design."""
    from twip_fmu.build.native.controller import MODEL_IDENTIFIER, build_native_controller_fmu

    folder = tmp_path_factory.mktemp("native_controller")
    return build_native_controller_fmu(folder / f"{MODEL_IDENTIFIER}.fmu", win64=False)


@pytest.fixture(scope="module")
def loop(fmu_path: Path, controller_fmu: Path) -> Iterator[ClosedLoop]:
    """The Python plant and controller in the fmpy master, one per test module."""
    from twip_fmu.simulate.cosim import ClosedLoop

    with ClosedLoop(fmu_path, controller_fmu) as closed:
        yield closed


@pytest.fixture(scope="module")
def native_loop(native_fmu: Path, native_controller: Path) -> Iterator[ClosedLoop]:
    """The native plant and controller in the fmpy master, one per test module."""
    from twip_fmu.simulate.cosim import ClosedLoop

    with ClosedLoop(native_fmu, native_controller) as closed:
        yield closed

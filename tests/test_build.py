"""``build_fmu.py --params``: the file reaches the XML and the slave; a bad one builds nothing."""

from __future__ import annotations

from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from harness import PARAMS

from twip_fmu.build.fmu import main
from twip_fmu.io.ssv import read_ssv


def test_build_with_parameter_file(tmp_path: Path) -> None:
    out = tmp_path / "heavy.fmu"
    assert main(["--params", str(PARAMS / "heavy_payload.ssv"), "-o", str(out)]) == 0
    overrides = read_ssv(PARAMS / "heavy_payload.ssv")
    md = read_model_description(str(out))
    xml_starts = {v.name: float(v.start) for v in md.modelVariables if v.name in overrides}
    assert xml_starts == overrides
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(out), str(tmp_path / "x")),
        modelIdentifier="TWIP",
        instanceName="heavy",
    )
    fmu.instantiate()
    try:
        vrs = {v.name: v.valueReference for v in md.modelVariables}
        assert fmu.getReal([vrs[n] for n in overrides]) == list(overrides.values())
    finally:
        fmu.freeInstance()


def test_bad_parameter_file_builds_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.ssv"
    bad.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
        ' version="1.0" name="bad"><ssv:Parameters>'
        '<ssv:Parameter name="m_B"><ssv:Real value="-3"/></ssv:Parameter>'
        "</ssv:Parameters></ssv:ParameterSet>\n"
    )
    out = tmp_path / "never.fmu"
    with pytest.raises(SystemExit) as exit_info:
        main(["--params", str(bad), "-o", str(out)])
    assert exit_info.value.code == 2
    assert not out.exists()


def test_a_failed_write_leaves_no_partial_fmu(tmp_path: Path) -> None:
    from twip_fmu.build.fmu import build_fmu

    target = tmp_path / "TWIP.fmu"
    target.mkdir()  # the final rename fails, after the whole archive was written
    with pytest.raises(IsADirectoryError):
        build_fmu(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TWIP.fmu"]

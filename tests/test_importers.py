"""The plant in real third-party importers: libcosim, Ecos (in-process and its CLI), fmutool.

Nothing here is skipped: the test set-up installs the hosts (docs/importing.md, "Set-up").
Two experiments run in every host: the paper's tilt test (phi0 = 1e-4 rad, zero torque, 2.5 s,
1 ms step) and a torque scenario (tau_L = 0.5, tau_R = 1.0 N.m for 0.3 s). Each result is
compared with fmpy at the same communication steps and with the scipy reference model.
"""

from __future__ import annotations

import math
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from harness import PARAMS, ecos_simulate
from lxml import etree

from twip_fmu.analysis.reference import Reference, initial_state, simulate_reference
from twip_fmu.build.ssp import COMPONENT, FMU_RESOURCE, SSD_FILE, SSD_NS, build_ssp
from twip_fmu.io.ssv import SSC_NS, SsvError, parameters_from_values, read_ssv, write_ssv
from twip_fmu.model.integrator import DEFAULT_TOLERANCE
from twip_fmu.model.physics import STATE_NAMES, TABLE1, Coefficients, Parameters
from twip_fmu.model.variables import BASE_UNITS, VARIABLES
from twip_fmu.simulate.importers import (
    REAL_OUTPUTS,
    ImporterError,
    Result,
    Run,
    ecos_executable,
    printed_like_ecos,
    run_ecos,
    run_ecos_cli,
    run_fmpy,
    run_libcosim,
)

pytestmark = pytest.mark.slow

PHI0 = 1e-4
TILT = Run(2.5, 1e-3, starts={"phi": PHI0})
TORQUE = Run(0.3, 1e-3, inputs={"tau_L": 0.5, "tau_R": 1.0})
#: Same communication steps, same FMU, same solver: only the hosts' time arithmetic differs
#: (libcosim counts integer nanoseconds, Ecos sums h in floating point).
SAME_AS_FMPY = 1e-9
#: The FMU's measured accuracy against DOP853 (tests/test_fmu.py): 1e-8 (1 + |reference|).
REFERENCE_TOLERANCE = 1e-8
#: The Ecos runner prints six decimals.
PRINTED = 5e-7


def _schema(name: str) -> etree.XMLSchema:
    import fmpy.ssp

    # fmpy ships the normative SSP 1.0 schemas (Modelica Association).
    return etree.XMLSchema(file=str(Path(fmpy.ssp.__file__).parent / "schema" / name))


def reference_for(run: Run, params: Parameters = TABLE1) -> Reference:
    y0 = initial_state(**{k: v for k, v in run.starts.items() if k in STATE_NAMES})
    torques = (run.inputs.get("tau_L", 0.0), run.inputs.get("tau_R", 0.0))
    return simulate_reference(y0, run.stop_time + 0.1, params, torques)


def error_against(result: Result, ref: Reference) -> float:
    """Largest state error ``|host - reference| / (1 + |reference|)`` before the fall."""
    before = result["time"] < ref.t_end - 1e-12
    expected = ref(result["time"][before])
    return max(
        float(np.max(np.abs(result[name][before] - expected[i]) / (1.0 + np.abs(expected[i]))))
        for i, name in enumerate(STATE_NAMES)
    )


def max_difference(a: Result, b: Result) -> float:
    return max(float(np.max(np.abs(a[name] - b[name]))) for name in REAL_OUTPUTS)


def fall_distance(params: Parameters, phi0: float = PHI0) -> float:
    """Momentum law (README): where a fall from ``phi0`` ends, independent of any integrator."""
    k = Coefficients.of(params)
    return -k.m_d / k.m_t * (1.0 - math.sin(phi0))


@pytest.fixture(scope="module")
def ssp_path(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_ssp(fmu_path, tmp_path_factory.mktemp("ssp") / "TWIP.ssp")


@pytest.fixture(scope="module")
def heavy_ssp(fmu_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_ssp(
        fmu_path, tmp_path_factory.mktemp("heavy") / "heavy.ssp", PARAMS / "heavy_payload.ssv"
    )


Host = Callable[[Path, Run], Result]
HOSTS: dict[str, tuple[Host, str]] = {
    "fmpy": (run_fmpy, "fmu"),
    "libcosim": (run_libcosim, "fmu"),
    "libcosim-ssp": (run_libcosim, "ssp"),
    "ecos": (run_ecos, "fmu"),
    "ecos-ssp": (run_ecos, "ssp"),
    "ecos-cli": (run_ecos_cli, "fmu"),
}


@pytest.fixture(scope="module")
def results(fmu_path: Path, ssp_path: Path) -> dict[tuple[str, str], Result]:
    """Every host on both experiments, run once for the whole module."""
    paths = {"fmu": fmu_path, "ssp": ssp_path}
    return {
        (host, experiment): function(paths[kind], run)
        for host, (function, kind) in HOSTS.items()
        for experiment, run in (("tilt", TILT), ("torque", TORQUE))
    }


# -- the SSP package ------------------------------------------------------------------------


def test_ssp_package_follows_ssp_1_0(ssp_path: Path) -> None:
    with zipfile.ZipFile(ssp_path) as package:
        assert sorted(package.namelist()) == [SSD_FILE, FMU_RESOURCE, "resources/table1.ssv"]
        ssd = etree.fromstring(package.read(SSD_FILE))
        ssv = etree.fromstring(package.read("resources/table1.ssv"))
        assert zipfile.ZipFile(package.open(FMU_RESOURCE)).testzip() is None
    schema = _schema("SystemStructureDescription.xsd")
    assert schema.validate(ssd), schema.error_log
    schema = _schema("SystemStructureParameterValues.xsd")
    assert schema.validate(ssv), schema.error_log

    ns = {"ssd": SSD_NS, "ssc": SSC_NS}
    (component,) = ssd.findall(".//ssd:Component", ns)
    assert component.get("name") == COMPONENT and component.get("source") == FMU_RESOURCE
    connectors = component.findall("ssd:Connectors/ssd:Connector", ns)
    kinds = {"parameter": "parameter", "input": "input", "output": "output"}
    assert [(c.get("name"), c.get("kind")) for c in connectors] == [
        (v.name, kinds[v.causality]) for v in VARIABLES
    ]
    for connector, var in zip(connectors, VARIABLES, strict=True):
        (typed,) = list(connector)
        assert etree.QName(typed).localname == var.type
        assert typed.get("unit") == var.unit
    units = ssd.findall("ssd:Units/ssc:Unit", ns)
    defined = {u.get("name"): u.find("ssc:BaseUnit", ns) for u in units}
    assert set(defined) == {v.unit for v in VARIABLES if v.unit}
    for name, base in defined.items():
        assert {k: int(e) for k, e in base.attrib.items()} == BASE_UNITS[name]
    (binding,) = component.findall("ssd:ParameterBindings/ssd:ParameterBinding", ns)
    assert binding.get("source") == "resources/table1.ssv"


def test_ssp_binds_table1_or_a_given_file_in_the_fmus_units(fmu_path: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(build_ssp(fmu_path, tmp_path / "a.ssp")) as package:
        (tmp_path / "table1.ssv").write_bytes(package.read("resources/table1.ssv"))
    assert read_ssv(tmp_path / "table1.ssv") == {
        v.name: v.start for v in VARIABLES if v.causality == "parameter"
    }
    # A file in g, mm and g.cm2 is bound in kg, m and kg.m2: libcosim and Ecos ignore units.
    with zipfile.ZipFile(
        build_ssp(fmu_path, tmp_path / "b.ssp", PARAMS / "table1_g_mm.ssv")
    ) as package:
        text = package.read("resources/table1_g_mm.ssv")
        (tmp_path / "bound.ssv").write_bytes(text)
    assert b'unit="g"' not in text and b'unit="mm"' not in text
    bound = read_ssv(tmp_path / "bound.ssv")
    for name, value in read_ssv(PARAMS / "table1.ssv").items():
        assert bound[name] == pytest.approx(value, rel=1e-12)


def test_ssp_refuses_an_invalid_parameter_file(fmu_path: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.ssv"
    bad.write_text((PARAMS / "heavy_payload.ssv").read_text().replace('"25.0"', '"-25.0"'))
    with pytest.raises(SsvError, match="m_B"):
        build_ssp(fmu_path, tmp_path / "bad.ssp", bad)
    assert not (tmp_path / "bad.ssp").exists()


# -- every host against fmpy and the reference ---------------------------------------------


@pytest.mark.parametrize("host", [h for h in HOSTS if h not in ("fmpy", "ecos-cli")])
@pytest.mark.parametrize("experiment", ["tilt", "torque"])
def test_host_equals_fmpy_at_the_same_steps(
    results: dict[tuple[str, str], Result], host: str, experiment: str
) -> None:
    ours, theirs = results[host, experiment], results["fmpy", experiment]
    assert (
        len(ours["time"]) == len(theirs["time"]) == (TILT if experiment == "tilt" else TORQUE).steps
    )
    np.testing.assert_allclose(ours["time"], theirs["time"], rtol=0, atol=1e-12)
    assert max_difference(ours, theirs) <= SAME_AS_FMPY


@pytest.mark.parametrize("experiment", ["tilt", "torque"])
def test_ecos_cli_prints_exactly_what_fmpy_computes(
    results: dict[tuple[str, str], Result], experiment: str
) -> None:
    """The runner's CSV has six decimals: fmpy's values printed with %f, digit for digit."""
    cli, fmpy = results["ecos-cli", experiment], results["fmpy", experiment]
    np.testing.assert_allclose(cli["time"], fmpy["time"], rtol=0, atol=1e-12)
    for name in REAL_OUTPUTS:
        np.testing.assert_array_equal(cli[name], printed_like_ecos(fmpy[name]), err_msg=name)


@pytest.mark.parametrize("host", list(HOSTS))
@pytest.mark.parametrize("experiment", ["tilt", "torque"])
def test_host_matches_the_reference_model(
    results: dict[tuple[str, str], Result], host: str, experiment: str
) -> None:
    run = TILT if experiment == "tilt" else TORQUE
    result = results[host, experiment]
    tolerance = REFERENCE_TOLERANCE + (PRINTED if host == "ecos-cli" else 0.0)
    assert error_against(result, reference_for(run)) <= tolerance
    if experiment == "tilt":
        # The body reaches the ground within the run and rests there, where the momentum law says.
        assert result["phi"][-1] == pytest.approx(math.pi / 2, abs=PRINTED)
        assert result["x"][-1] == pytest.approx(
            fall_distance(TABLE1), abs=1e-9 + (PRINTED if host == "ecos-cli" else 0.0)
        )


# -- parameter sets -------------------------------------------------------------------------


def test_heavy_payload_parameter_set_takes_effect_in_every_host(
    fmu_path: Path, heavy_ssp: Path
) -> None:
    heavy = parameters_from_values(read_ssv(PARAMS / "heavy_payload.ssv"))
    assert fall_distance(heavy) < fall_distance(TABLE1) - 0.05  # a clearly different robot
    runs = {
        "libcosim-ssp": run_libcosim(heavy_ssp, TILT, ("x", "phi", "x_dot", "phi_dot")),
        "ecos-ssp": run_ecos(heavy_ssp, TILT, ("x", "phi", "x_dot", "phi_dot")),
        "ecos-cli": run_ecos_cli(fmu_path, TILT, ("x", "phi"), params=PARAMS / "heavy_payload.ssv"),
    }
    fmpy = run_fmpy(
        fmu_path,
        Run(
            TILT.stop_time,
            TILT.step_size,
            starts={**read_ssv(PARAMS / "heavy_payload.ssv"), "phi": PHI0},
        ),
        ("x", "phi", "x_dot", "phi_dot"),
    )
    for host, result in runs.items():
        slack = PRINTED if host == "ecos-cli" else 0.0
        assert result["x"][-1] == pytest.approx(fall_distance(heavy), abs=1e-9 + slack), host
        assert result["phi"][-1] == pytest.approx(math.pi / 2, abs=slack), host
        for name in ("x", "phi"):
            assert np.max(np.abs(result[name] - fmpy[name])) <= SAME_AS_FMPY + slack, host


def test_libcosim_ignores_a_state_in_a_parameter_set_and_ecos_applies_it(
    fmu_path: Path, tmp_path: Path
) -> None:
    """libcosim applies only parameters and inputs from an SSP set; Ecos applies any variable."""
    write_ssv(tmp_path / "tilt.ssv", {"phi": 0.1})
    ssp = build_ssp(fmu_path, tmp_path / "tilt.ssp", tmp_path / "tilt.ssv")
    short = Run(0.05, 1e-3)
    assert np.all(run_libcosim(ssp, short, ("phi",))["phi"] == 0.0)
    assert run_ecos(ssp, short, ("phi",))["phi"][-1] > 0.1


# -- bad input through the hosts ------------------------------------------------------------


def test_a_rejected_value_stops_libcosim_and_freezes_the_plant_in_ecos(fmu_path: Path) -> None:
    bad = Run(0.01, 1e-3, starts={"m_B": -1.0, "phi": 0.1})
    with pytest.raises(ImporterError, match="libcosim failed a step"):
        run_libcosim(fmu_path, bad, ("phi",))
    # Ecos 0.7.2 ignores the status of fmi2DoStep: it steps on, and the FMU, which discards every
    # step after the rejected value, keeps its initial state. The reason is logged only with
    # Ecos's debug logging (ecos simulate --debugLogging -l debug).
    frozen = run_ecos(fmu_path, bad, ("phi",))
    assert np.all(frozen["phi"] == 0.1)


# -- the Ecos runner without a Python of its own --------------------------------------------


def test_ecos_runner_has_no_python_and_the_fmu_brings_its_own(
    fmu_path: Path, tmp_path: Path
) -> None:
    """The runner links no libpython; the FMU's shim (twip_fmu/build/shim.py) loads one, so
    nothing needs to be preloaded (before the shim, the runner died here)."""
    exe = ecos_executable()
    linked = subprocess.run(["ldd", str(exe)], capture_output=True, text=True, check=True)
    assert "libpython" not in linked.stdout
    env = {"PATH": "/usr/bin:/bin", "TMPDIR": str(tmp_path)}
    ecos_simulate(exe, fmu_path, tmp_path, "0.001", "0.0105", "--noCsv", env=env)


# -- fmu-manipulation-toolbox ---------------------------------------------------------------


def _fmutool(*args: str) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).with_name("fmutool")
    return subprocess.run(
        [str(exe), *args], capture_output=True, text=True, timeout=60, check=False
    )


def test_fmutool_check_passes(fmu_path: Path) -> None:
    done = _fmutool("-input", str(fmu_path), "-check")
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "This FMU seems to be compliant with FMI-2.0." in output
    assert "No semantic error against the FMI-2 standard." in output
    assert "ERROR" not in output and "WARNING" not in output


def test_fmutool_summary_and_ports_with_units(fmu_path: Path) -> None:
    done = _fmutool("-input", str(fmu_path), "-summary")
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    counts = {c: sum(v.causality == c for v in VARIABLES) for c in ("parameter", "input", "output")}
    for causality, count in counts.items():
        assert f"|  {causality} : {count}" in output
    for line in (
        "|  - linux64",
        "|  - win64",
        "|  - stepSize = 0.001",
        f"|  - tolerance = {DEFAULT_TOLERANCE!r}",
    ):
        assert line in output
    # -summary counts ports; the toolbox's own descriptor walk lists them with their units.
    from fmu_manipulation_toolbox.operations import FMU, OperationAbstract

    class Ports(OperationAbstract):
        read_only = True

        def __init__(self) -> None:
            self.ports: list[tuple[str, str, str | None, str | None]] = []

        def port_attrs(self, fmu_port) -> int:  # type: ignore[no-untyped-def]
            self.ports.append(
                (
                    fmu_port["name"],
                    fmu_port.get("causality"),
                    fmu_port.fmi_type,
                    fmu_port.get("unit"),
                )
            )
            return 0

    ports = Ports()
    with FMU(str(fmu_path)) as fmu:
        fmu.apply_operation(ports)
    assert ports.ports == [(v.name, v.causality, v.type, v.unit) for v in VARIABLES]

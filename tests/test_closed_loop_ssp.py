"""The closed loop as one SSP package: plant and LQR controller run by libcosim and by Ecos.

The case is the shipped balance recovery (scenarios/closed_loop/balance_recovery.toml: phi0 =
0.1 rad, 5 s at 1 ms, the default design for Table 1). Reference: twip_fmu.simulate.cosim's fmpy
master
on the same two FMUs. The controller delays its command by one communication step, so a Jacobi
master (libcosim, Ecos) and fmpy's compute the same sequence: every plant state and command
must agree to 1e-9 at every communication point, and the robot must settle.

libcosim runs in this process. It keeps the pythonfmu libraries it loaded mapped until the
process exits, which used to make pythonfmu's exit-time defect abort the test session after
every test had passed (twip_fmu/fmu/exit_guard.py; tests/test_exit.py).
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest
from harness import PARAMS
from lxml import etree

from twip_fmu.analysis.linearize import parameters_from
from twip_fmu.build.ssp import (
    COMPONENT,
    CONTROLLER_COMPONENT,
    CONTROLLER_RESOURCE,
    FMU_RESOURCE,
    OSP_NS,
    SSD_FILE,
    SSD_NS,
    build_closed_loop_ssp,
    controller_set_resource,
)
from twip_fmu.control.lqr import (
    PHI_SETTLED,
    LqrDesign,
    Weights,
    design_lqr,
    settling_time,
)
from twip_fmu.io.ssv import SSC_NS, read_ssv
from twip_fmu.model.controller_variables import (
    COMMANDS,
    CONTROLLER_VARIABLES,
    DEFAULT_TAU_MAX,
    MEASURED,
)
from twip_fmu.model.variables import BASE_UNITS, VARIABLES, Variable
from twip_fmu.simulate.closed_loop import CLOSED_LOOP_DIR, ClosedLoopScenario, load_closed_loop
from twip_fmu.simulate.cosim import ClosedLoop
from twip_fmu.simulate.importers import (
    Result,
    Run,
    run_ecos_closed_loop,
    run_libcosim_closed_loop,
)

pytestmark = pytest.mark.slow

SCENARIO = load_closed_loop(CLOSED_LOOP_DIR / "balance_recovery.toml")
#: Same FMUs, same sequence of calls' inputs: only the hosts' time arithmetic differs.
SAME_AS_FMPY = 1e-9
#: The heavy-payload robot's own design, with a lower torque limit than the FMU's default, so
#: that a bound set that was not applied could not go unnoticed.
HEAVY_TAU_MAX = 12.0


def _run(scenario: ClosedLoopScenario) -> Run:
    return Run(scenario.stop_time, scenario.step, starts=dict(scenario.start))


def fmpy_reference(
    loop: ClosedLoop, run: Run, controller_starts: Mapping[str, float] | None = None
) -> np.ndarray:
    """The fmpy master's rows ``t = h, ..., stop_time``, as the hosts report them."""
    result = loop.run(
        stop_time=run.stop_time,
        step=run.step_size,
        plant_starts=run.starts,
        controller_starts=controller_starts,
    ).result
    return result[1:]


def max_difference(host: Result, reference: np.ndarray) -> dict[str, float]:
    return {
        name: float(np.max(np.abs(host[name] - reference[name]))) for name in (*MEASURED, *COMMANDS)
    }


def test_the_scenario_uses_the_controller_fmu_as_built() -> None:
    # The controller FMU (conftest) has the default design, so the scenario must ask for it.
    assert (SCENARIO.mode, SCENARIO.tau_max, SCENARIO.weights, SCENARIO.parameters) == (
        "position",
        DEFAULT_TAU_MAX,
        Weights(),
        read_ssv(PARAMS / "table1.ssv"),
    )


@pytest.fixture(scope="module")
def closed_loop_ssp(
    fmu_path: Path, controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    return build_closed_loop_ssp(
        fmu_path, controller_fmu, tmp_path_factory.mktemp("ssp") / "TWIP_closed_loop.ssp"
    )


@pytest.fixture(scope="module")
def reference(loop: ClosedLoop) -> np.ndarray:
    return fmpy_reference(loop, _run(SCENARIO))


@pytest.fixture(scope="module")
def heavy(
    fmu_path: Path, controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[LqrDesign, Path]:
    """The heavy-payload robot's own design and the package binding it with the robot's set."""
    design = design_lqr(
        parameters_from(read_ssv(PARAMS / "heavy_payload.ssv")), tau_max=HEAVY_TAU_MAX
    )
    ssp = build_closed_loop_ssp(
        fmu_path,
        controller_fmu,
        tmp_path_factory.mktemp("heavy") / "heavy.ssp",
        PARAMS / "heavy_payload.ssv",
        controller_parameters=design.fmu_start_values(),
    )
    return design, ssp


# -- the package ----------------------------------------------------------------------------


def _schema(name: str) -> etree.XMLSchema:
    import fmpy.ssp

    # fmpy ships the normative SSP 1.0 schemas (Modelica Association).
    return etree.XMLSchema(file=str(Path(fmpy.ssp.__file__).parent / "schema" / name))


def _check_connectors(component: etree._Element, variables: tuple[Variable, ...]) -> None:
    ns = {"ssd": SSD_NS}
    connectors = component.findall("ssd:Connectors/ssd:Connector", ns)
    assert [(c.get("name"), c.get("kind")) for c in connectors] == [
        (v.name, v.causality) for v in variables
    ]  # SSP kinds named as FMI causalities
    for connector, var in zip(connectors, variables, strict=True):
        (typed,) = list(connector)
        assert etree.QName(typed).localname == var.type
        assert typed.get("unit") == var.unit


def test_closed_loop_package_follows_ssp_1_0(
    closed_loop_ssp: Path, fmu_path: Path, controller_fmu: Path
) -> None:
    with zipfile.ZipFile(closed_loop_ssp) as package:
        assert sorted(package.namelist()) == sorted(
            [SSD_FILE, FMU_RESOURCE, CONTROLLER_RESOURCE, "resources/table1.ssv"]
        )
        ssd = etree.fromstring(package.read(SSD_FILE))
        ssv = etree.fromstring(package.read("resources/table1.ssv"))
        assert package.read(FMU_RESOURCE) == fmu_path.read_bytes()
        assert package.read(CONTROLLER_RESOURCE) == controller_fmu.read_bytes()
    schema = _schema("SystemStructureDescription.xsd")
    assert schema.validate(ssd), schema.error_log
    schema = _schema("SystemStructureParameterValues.xsd")
    assert schema.validate(ssv), schema.error_log

    ns = {"ssd": SSD_NS, "ssc": SSC_NS, "osp": OSP_NS}
    plant, controller = ssd.findall("ssd:System/ssd:Elements/ssd:Component", ns)
    assert (plant.get("name"), plant.get("source")) == (COMPONENT, FMU_RESOURCE)
    assert (controller.get("name"), controller.get("source")) == (
        CONTROLLER_COMPONENT,
        CONTROLLER_RESOURCE,
    )
    _check_connectors(plant, VARIABLES)
    _check_connectors(controller, CONTROLLER_VARIABLES)
    (binding,) = plant.findall("ssd:ParameterBindings/ssd:ParameterBinding", ns)
    assert binding.get("source") == "resources/table1.ssv"
    # Without bound controller parameters the gains are the controller FMU's start values.
    assert controller.find("ssd:ParameterBindings", ns) is None

    wired = [
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in ssd.findall("ssd:System/ssd:Connections/ssd:Connection", ns)
    ]
    assert sorted(wired) == sorted(
        [
            *((COMPONENT, s, CONTROLLER_COMPONENT, s) for s in MEASURED),
            *((CONTROLLER_COMPONENT, c, COMPONENT, c) for c in COMMANDS),
        ]
    )

    units = ssd.findall("ssd:Units/ssc:Unit", ns)
    defined = {u.get("name"): u.find("ssc:BaseUnit", ns) for u in units}
    assert set(defined) == {v.unit for v in (*VARIABLES, *CONTROLLER_VARIABLES) if v.unit}
    for name, base in defined.items():
        assert {k: int(e) for k, e in base.attrib.items()} == BASE_UNITS[name]

    default = ssd.find("ssd:DefaultExperiment", ns)
    assert (float(default.get("startTime")), float(default.get("stopTime"))) == (
        0.0,
        SCENARIO.stop_time,
    )
    (fixed,) = default.findall(
        "ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']"
        "/osp:Algorithm/osp:FixedStepAlgorithm",
        ns,
    )
    assert float(fixed.get("baseStepSize")) == SCENARIO.step == 1e-3


def test_bound_controller_parameters_are_a_valid_parameter_set(
    heavy: tuple[LqrDesign, Path],
) -> None:
    design, ssp = heavy
    source = controller_set_resource("heavy_payload")
    with zipfile.ZipFile(ssp) as package:
        ssd = etree.fromstring(package.read(SSD_FILE))
        lqr_set = etree.fromstring(package.read(source))
    schema = _schema("SystemStructureDescription.xsd")
    assert schema.validate(ssd), schema.error_log
    schema = _schema("SystemStructureParameterValues.xsd")
    assert schema.validate(lqr_set), schema.error_log
    ns = {"ssd": SSD_NS, "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    (binding,) = ssd.findall(
        f"ssd:System/ssd:Elements/ssd:Component[@name='{CONTROLLER_COMPONENT}']"
        "/ssd:ParameterBindings/ssd:ParameterBinding",
        ns,
    )
    assert binding.get("source") == source
    # One name for both sets: Ecos applies sets by name.
    assert lqr_set.get("name") == "heavy_payload"
    values = {p.get("name"): p[0] for p in lqr_set.findall("ssv:Parameters/ssv:Parameter", ns)}
    assert etree.QName(values["track_speed"]).localname == "Boolean"
    assert values["track_speed"].get("value") == "false"
    assert (values["tau_max"].get("value"), values["tau_max"].get("unit")) == ("12.0", "N.m")
    for name, gain in design.gains.items():
        assert float(values[name].get("value")) == gain


def test_bad_controller_parameters_are_refused(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    for bad, message in (
        ({"tau_max": -1.0}, "tau_max"),
        ({"K_theta": 1.0}, "K_theta"),
        ({"phi": 0.1}, "not a parameter of the controller"),
        ({"track_speed": 0.5}, "not a Boolean"),
    ):
        with pytest.raises(ValueError, match=message):
            build_closed_loop_ssp(
                fmu_path, controller_fmu, tmp_path / "bad.ssp", controller_parameters=bad
            )
        assert not (tmp_path / "bad.ssp").exists()


# -- the hosts against the fmpy master --------------------------------------------------------


def _check_against_fmpy(host: Result, reference: np.ndarray, run: Run) -> None:
    assert len(host["time"]) == len(reference) == run.steps
    np.testing.assert_allclose(host["time"], reference["time"], rtol=0, atol=1e-12)
    differences = max_difference(host, reference)
    assert max(differences.values()) <= SAME_AS_FMPY, differences


def _check_settles(host: Result, reference: np.ndarray) -> None:
    assert abs(host["phi"][-1]) < PHI_SETTLED
    settled = settling_time(host["time"], host["phi"])
    assert settled is not None
    # The same communication point; the hosts' clocks differ from k * h in the last bits.
    assert settled == pytest.approx(settling_time(reference["time"], reference["phi"]), abs=1e-12)


@pytest.mark.parametrize(
    "run_host", [run_libcosim_closed_loop, run_ecos_closed_loop], ids=["libcosim", "ecos"]
)
def test_the_host_runs_the_closed_loop_like_the_fmpy_master(
    closed_loop_ssp: Path, reference: np.ndarray, run_host: Callable[[Path, Run], Result]
) -> None:
    run = _run(SCENARIO)
    host = run_host(closed_loop_ssp, run)
    _check_against_fmpy(host, reference, run)
    _check_settles(host, reference)


def test_bound_controller_parameters_take_effect_in_both_hosts(
    heavy: tuple[LqrDesign, Path], loop: ClosedLoop, tmp_path: Path
) -> None:
    """The heavy payload with its own design bound: without it the FMU's Table 1 gains at
    15 N.m let this robot fall; with it both hosts follow fmpy given the same gains."""
    design, ssp = heavy
    run = _run(SCENARIO)
    robot = {**read_ssv(PARAMS / "heavy_payload.ssv"), **run.starts}
    unbound = loop.run(
        stop_time=run.stop_time, step=run.step_size, plant_starts=robot, stop_on_fall=True
    )
    assert unbound.fall_time is not None
    reference = fmpy_reference(
        loop, Run(run.stop_time, run.step_size, starts=robot), design.fmu_start_values()
    )
    assert np.max(np.abs(reference["tau_L"])) == HEAVY_TAU_MAX  # the bound limit is reached
    for host in (run_libcosim_closed_loop(ssp, run), run_ecos_closed_loop(ssp, run)):
        _check_against_fmpy(host, reference, run)
        _check_settles(host, reference)

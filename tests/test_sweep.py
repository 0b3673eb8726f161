"""Sweeps and Monte Carlo on Dask: the same metrics as one run at a time, reproducible draws,
failed runs reported with the FMU's message, the fall time against the reference model.

One real ``LocalCluster`` of two worker processes serves the module (fixture ``client``). The
specs here run the paper's tilt test at 10 ms communication steps, so each run takes a few ms.
Every sweep on a cluster runs under ``cluster_watchdog.within``: one that hangs fails its test
with the cluster's state.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cluster_watchdog import swept, within
from distributed import Client
from sweep_specs import TILT, write_spec

from twip_fmu.analysis.reference import initial_state, simulate_reference
from twip_fmu.control.lqr import design_lqr
from twip_fmu.io.ssv import read_ssv
from twip_fmu.model.controller_variables import DEFAULT_TAU_MAX
from twip_fmu.model.physics import TABLE1
from twip_fmu.simulate.closed_loop import CLOSED_LOOP_DIR, ClosedLoopScenario
from twip_fmu.simulate.cosim import cosimulate
from twip_fmu.simulate.scenario import SCENARIO_DIR, run_scenario
from twip_fmu.sweep import spec as sweep_spec
from twip_fmu.sweep.base import SWEEP_DIR, SweepError
from twip_fmu.sweep.cli import add_parser
from twip_fmu.sweep.execute import local_cluster, run_serial
from twip_fmu.sweep.instances import FmuFile, FmuInstance, _extracted, cache_info
from twip_fmu.sweep.metrics import METRICS, RunOutput
from twip_fmu.sweep.outputs import SweepResult, write_outputs
from twip_fmu.sweep.runs import RunPlan, open_loop
from twip_fmu.sweep.spec import Normal, Sweep, load_sweep

pytestmark = [pytest.mark.dask, pytest.mark.slow]

PARAMS = SCENARIO_DIR / "params"
STEP = 0.01
METRIC_NAMES = [
    "fall_time",
    "distance_to_fall",
    "fallen",
    "peak_phi_dot",
    "peak_torque",
    "final_x",
    "final_E",
]


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    with local_cluster(2) as cluster, Client(cluster) as c:
        c.wait_for_workers(2, timeout=120)
        yield c


def _worker_config() -> list[object]:
    import dask

    return [
        dask.config.get(k)
        for k in (
            "distributed.worker.profile.enabled",
            "distributed.admin.tick.interval",
            "distributed.admin.system-monitor.interval",
        )
    ]


def test_local_cluster_workers_leave_the_gil_to_the_runs(client: Client) -> None:
    # local_cluster's settings reach the worker processes (what bench_sweep.py measures).
    assert list(client.run(_worker_config).values()) == [[False, "1s", "5s"]] * 2


def spec(
    tmp_path: Path, body: str, name: str = "spec", scenario: str = TILT, stop_time: float = 2.5
) -> Path:
    return write_spec(
        tmp_path,
        body,
        name=name,
        scenario=scenario,
        stop_time=stop_time,
        step=STEP,
        metrics=METRIC_NAMES,
    )


GRID = """
[grid]
m_B = [10.0, 20.0]
d = [0.15, 0.3]
"""

MONTE_CARLO = """
runs = 6
seed = 7

[random]
m_B = { distribution = "normal", mean = 15.0, std = 1.0 }
d = { distribution = "uniform", low = 0.19, high = 0.235 }
R = { distribution = "lognormal", median = 0.106, sigma = 0.02 }
"""

#: A body mass of 1 +- 2 kg: about one draw in three is negative, which the FMU refuses.
NEGATIVE_MASSES = """
runs = 8
seed = 3

[random]
m_B = { distribution = "normal", mean = 1.0, std = 2.0 }
"""


def metrics_of(result: SweepResult) -> list[dict[str, float]]:
    return [dict(r.metrics) for r in result.rows]


def same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    """Equal, bit for bit, with NaN (no value) equal to NaN."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])) for k in a
    )


def test_cluster_sweep_equals_runs_one_by_one(
    client: Client, fmu_path: Path, tmp_path: Path
) -> None:
    sweep = load_sweep(spec(tmp_path, GRID))
    result = swept(sweep, fmu_path, client)
    assert [r.run for r in result.rows] == [0, 1, 2, 3]
    assert [dict(r.values) for r in result.rows] == [
        {"m_B": 10.0, "d": 0.15},
        {"m_B": 10.0, "d": 0.3},
        {"m_B": 20.0, "d": 0.15},
        {"m_B": 20.0, "d": 0.3},
    ]
    assert all(r.status == "ok" for r in result.rows), result.summary()
    assert result.workers == 2
    # One by one: the scenario runner itself, a fresh FMU instance (fmpy's simulate_fmu) each.
    for row in result.rows:
        alone = run_scenario(
            sweep.scenario, fmu=fmu_path, out_dir=tmp_path / "alone", params=row.values
        )
        expected = {name: METRICS[name].function(RunOutput(alone.result)) for name in sweep.metrics}
        # The runner's located fall (from the FMU's log), where there is one.
        expected["fall_time"] = alone.fall.time if alone.fall else math.nan
        assert same(row.metrics, expected)
    # The light, low robot stays up for the 2.5 s: no fall time, no distance to the fall.
    assert math.isnan(result.rows[0].metrics["fall_time"])
    assert result.rows[0].metrics["fallen"] == 0.0
    # The reused instances give bit-identical numbers to the in-process loop too.
    assert all(
        same(a, b) for a, b in zip(metrics_of(run_serial(sweep, fmu_path)), metrics_of(result))
    )
    # Each worker extracted and instantiated the FMU once, and reset it between its runs.
    for counts in client.run(cache_info).values():
        if counts["runs"]:
            assert counts["extractions"] == 1 and counts["instantiations"] == 1
            assert counts["resets"] == counts["runs"] - 1


def test_seeded_monte_carlo_is_reproducible(client: Client, fmu_path: Path, tmp_path: Path) -> None:
    path = spec(tmp_path, MONTE_CARLO)
    sweep = load_sweep(path)
    cases = sweep.cases()
    assert len(cases) == 6 and cases == load_sweep(path).cases()
    m_b, d, r = (np.array([c.values[n] for c in cases]) for n in ("m_B", "d", "R"))
    assert len(set(m_b)) == 6 and np.all((0.19 <= d) & (d <= 0.235)) and np.all(r > 0)
    # Another seed draws other values; one more variable leaves the others' draws alone.
    assert replace(sweep, seed=8).cases()[0].values["m_B"] != cases[0].values["m_B"]
    wider = replace(sweep, random={**sweep.random, "I_3": Normal(1.12, 0.05)})
    assert [{k: c.values[k] for k in ("m_B", "d", "R")} for c in wider.cases()] == [
        dict(c.values) for c in cases
    ]

    first = swept(sweep, fmu_path, client)
    again = swept(load_sweep(path), fmu_path, client, batch=4)
    assert all(row.status == "ok" for row in first.rows)
    assert first.rows == again.rows
    assert metrics_of(run_serial(sweep, fmu_path)) == metrics_of(first)


def test_a_run_the_fmu_rejects_is_a_row_with_its_message(
    client: Client, fmu_path: Path, tmp_path: Path
) -> None:
    sweep = load_sweep(spec(tmp_path, NEGATIVE_MASSES))
    negative = {c.run for c in sweep.cases() if c.values["m_B"] <= 0}
    assert 0 < len(negative) < 8  # the seed draws both kinds
    result = swept(sweep, fmu_path, client)
    assert len(result.rows) == 8  # nothing dropped, and the sweep went on
    for row in result.rows:
        if row.run in negative:
            assert row.status == "error" and row.metrics == {}
            assert f"m_B = {row.values['m_B']!r} [kg] is out of range" in row.error
            assert "0 < m_B kg" in row.error and "doStep refused" in row.error
        else:
            assert row.status == "ok" and row.error == "" and set(row.metrics) == set(METRIC_NAMES)
    assert "failed: run" in result.summary()

    written = write_outputs(result, tmp_path / "out")
    with written.files["CSV"].open(encoding="utf-8") as file:
        table = list(csv.DictReader(file))
    assert [int(r["run"]) for r in table] == list(range(8))
    for r in table:
        assert (r["status"] == "error") == (int(r["run"]) in negative)
        assert (r["fallen"] == "") == (int(r["run"]) in negative)
        assert ("out of range" in r["error"]) == (int(r["run"]) in negative)


def test_an_exception_in_a_run_is_a_row_and_the_sweep_goes_on(
    fmu_path: Path, tmp_path: Path
) -> None:
    def flaky(plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]) -> RunOutput:
        if starts["d"] > 0.2:
            raise RuntimeError("no such robot")
        return open_loop(plant, plan, starts)

    sweep = load_sweep(spec(tmp_path, GRID))
    result = run_serial(sweep, fmu_path, runner=flaky)
    assert [r.status for r in result.rows] == ["ok", "error", "ok", "error"]
    assert result.rows[1].error == "RuntimeError: no such robot"
    # The run after a failed one, on the same (reset) instance, is as if nothing had happened.
    assert same(result.rows[2].metrics, run_serial(sweep, fmu_path).rows[2].metrics)


def dies_for_the_heavy_tall_robot(
    plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]
) -> RunOutput:
    """A runner that takes its worker process down, as a crash inside an FMU would."""
    if starts["m_B"] > 15.0 and starts["d"] > 0.2:
        os._exit(3)
    return open_loop(plant, plan, starts)


def test_a_worker_that_dies_fails_only_the_run_that_killed_it(
    fmu_path: Path, tmp_path: Path
) -> None:
    sweep = load_sweep(spec(tmp_path, GRID))
    # One batch of all four runs on one worker: the death loses the batch, the plan the worker
    # held and the results it had; the split batch runs again on the restarted worker. The
    # worker dies three or four times within seconds: the cluster must not give up on it
    # (it did, on a loaded machine, and the sweep waited forever for a worker).
    with local_cluster(1) as cluster, Client(cluster) as own:
        result = swept(sweep, fmu_path, own, batch=4, runner=dies_for_the_heavy_tall_robot)
    assert [r.status for r in result.rows] == ["ok", "ok", "ok", "error"]
    assert result.rows[3].error.startswith("KilledWorker")
    alone = run_serial(sweep, fmu_path)
    assert all(same(a.metrics, b.metrics) for a, b in zip(result.rows[:3], alone.rows))


def test_fall_time_agrees_with_the_reference_model(fmu_path: Path, tmp_path: Path) -> None:
    sweep = load_sweep(
        spec(
            tmp_path,
            """
[grid]
m_B = [8.0, 15.0, 30.0]
d = [0.15, 0.25]
""",
            stop_time=4.0,
        )
    )
    result = run_serial(sweep, fmu_path)
    for row in result.rows:
        p = TABLE1.replace(**row.values)
        reference = simulate_reference(initial_state(phi=1e-4), 4.0, p)
        assert reference.t_fall is not None
        fall_time = row.metrics["fall_time"]
        assert abs(fall_time - reference.t_fall) <= STEP  # the stated bound ...
        assert fall_time == pytest.approx(reference.t_fall, abs=1e-6)  # ... and what it does
        assert row.metrics["distance_to_fall"] == pytest.approx(
            reference.state(reference.t_fall)["x"], abs=1e-6
        )


def test_torque_and_final_metrics_read_the_applied_inputs(fmu_path: Path, tmp_path: Path) -> None:
    # drive_forward: 0.5 N.m on both wheels for 0.2 s, then nothing.
    sweep = load_sweep(
        spec(
            tmp_path,
            "[grid]\nm_B = [12.0, 15.0]\n",
            scenario=(SCENARIO_DIR / "drive_forward.toml").as_posix(),
            stop_time=1.5,
        )
    )
    result = run_serial(sweep, fmu_path)
    assert list(result.column("peak_torque")) == [0.5, 0.5]
    assert np.all(result.column("fallen") == 1.0)
    assert np.all(result.column("distance_to_fall") == result.column("final_x"))


RECOVERY = (CLOSED_LOOP_DIR / "balance_recovery.toml").as_posix()
CLOSED_METRICS = [
    "recovered",
    "settling_time",
    "peak_phi",
    "peak_torque",
    "saturation_time",
    "fallen",
    "fall_time",
    "final_x",
]


def closed_spec(tmp_path: Path, body: str, name: str = "closed") -> Path:
    """The shipped balance recovery at 5 ms steps for 3 s: about 50 ms a run."""
    return write_spec(
        tmp_path,
        body,
        name=name,
        scenario=RECOVERY,
        runner="closed_loop",
        stop_time=3.0,
        step=0.005,
        metrics=CLOSED_METRICS,
    )


def nominal_gains() -> dict[str, float | bool]:
    """The controller's start values designed for the shipped scenario's robot (Table 1)."""
    return design_lqr(TABLE1.replace(**read_ssv(PARAMS / "table1.ssv"))).fmu_start_values()


def one_by_one(
    sweep: Sweep,
    fmu: Path,
    controller: Path,
    values: Mapping[str, float],
    gains: Mapping[str, float | bool],
) -> dict[str, float]:
    """A run as `twip-fmu closed-loop` makes it: new instances of both FMUs, then the metrics
    over the applied torques."""
    scenario = sweep.scenario
    assert isinstance(scenario, ClosedLoopScenario)
    run = cosimulate(
        fmu,
        controller,
        plant_starts={**scenario.plant_starts(), **values},
        controller_starts=gains,
        **scenario.run_arguments(),
    )
    table = run.result.copy()
    table["tau_L"] += table["d_tau_L"]
    table["tau_R"] += table["d_tau_R"]
    plant_log = tuple((s, m) for who, s, m in run.messages if who == "plant")
    output = RunOutput(table, plant_log, scenario.settle_from)
    return {m: METRICS[m].function(output) for m in sweep.metrics}


def test_closed_loop_sweep_on_the_cluster_equals_cosimulations_one_by_one(
    client: Client, fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    sweep = load_sweep(closed_spec(tmp_path, "[grid]\nphi = [0.1, 0.6, 0.9]\nm_B = [12.0, 18.0]\n"))
    before = client.run(cache_info)
    result = swept(sweep, fmu_path, client, controller=controller_fmu)
    after = client.run(cache_info)
    assert all(r.status == "ok" for r in result.rows), result.summary()
    # The nominal design: the one the scenario's robot gets, the same for every run.
    nominal = nominal_gains()
    for row in result.rows:
        assert same(row.metrics, one_by_one(sweep, fmu_path, controller_fmu, row.values, nominal))
    recovered = {(r.values["phi"], r.values["m_B"]): r.metrics["recovered"] for r in result.rows}
    assert recovered[0.1, 12.0] == recovered[0.1, 18.0] == 1.0  # a small lean: caught
    assert recovered[0.9, 12.0] == recovered[0.9, 18.0] == 0.0  # beyond the 0.834 rad limit
    for row in result.rows:
        m = row.metrics
        assert m["recovered"] == float(m["fallen"] == 0.0 and not math.isnan(m["settling_time"]))
        assert m["peak_torque"] <= DEFAULT_TAU_MAX and 0.0 <= m["saturation_time"] <= 3.0
    assert (
        "controller: LQR (position tracking, tau_max = 15 N.m), designed for the nominal "
        "robot" in result.summary()
    )
    # Each worker made at most one instance of each FMU (the plant's may be left from the
    # module's earlier sweeps) and reset both between its runs.
    delta = {w: {k: after[w][k] - before[w][k] for k in after[w]} for w in after}
    assert sum(d["runs"] for d in delta.values()) == len(result.rows)
    for d in delta.values():
        if d["runs"]:
            assert d["instantiations"] <= 2 and d["resets"] >= 2 * d["runs"] - 2


def test_closed_loop_instances_are_reused_and_reset(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    sweep = load_sweep(closed_spec(tmp_path, "[grid]\nphi = [0.05, 0.1, 0.2, 0.3]\n"))
    before = cache_info()
    first = run_serial(sweep, fmu_path, controller=controller_fmu)
    after = cache_info()
    # Both FMUs at most once each (none if this thread already held them), then resets only.
    assert after["instantiations"] - before["instantiations"] <= 2
    assert after["resets"] - before["resets"] >= 2 * (len(first.rows) - 1)
    again = run_serial(sweep, fmu_path, controller=controller_fmu)
    assert first.rows == again.rows  # reset instances: bit-identical runs
    settling = first.column("settling_time")
    assert np.all(np.diff(settling) > 0)  # a larger lean takes longer to settle


def test_matched_design_redesigns_the_gains_for_each_robot(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    body = "[grid]\nm_B = [8.0, 30.0]\nd = [0.15, 0.3]\n[start]\nphi = 0.3\n"
    nominal = load_sweep(closed_spec(tmp_path, body, "nominal"))
    matched = load_sweep(closed_spec(tmp_path, f'design = "matched"\n{body}', "matched"))
    assert (nominal.design, matched.design) == ("nominal", "matched")
    a = run_serial(nominal, fmu_path, controller=controller_fmu)
    b = run_serial(matched, fmu_path, controller=controller_fmu)
    assert all(r.status == "ok" for r in (*a.rows, *b.rows))
    for row in b.rows:
        robot = TABLE1.replace(**{**read_ssv(PARAMS / "table1.ssv"), **row.values})
        gains = design_lqr(robot).fmu_start_values()
        assert same(
            row.metrics,
            one_by_one(matched, fmu_path, controller_fmu, {**row.values, "phi": 0.3}, gains),
        )
    # Other gains, other responses: for every robot the two designs differ somewhere.
    for x, y in zip(a.rows, b.rows):
        assert x.values == y.values and not same(x.metrics, y.metrics)
    assert "designed for each run's robot" in b.summary()


def test_the_torque_limit_varies_like_a_parameter(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    import pyarrow.parquet as pq

    sweep = load_sweep(closed_spec(tmp_path, "[grid]\ntau_max = [2.0, 15.0]\n[start]\nphi = 0.3\n"))
    result = run_serial(sweep, fmu_path, controller=controller_fmu)
    for row in result.rows:
        alone = one_by_one(
            sweep,
            fmu_path,
            controller_fmu,
            {"phi": 0.3},
            {**nominal_gains(), "tau_max": row.values["tau_max"]},
        )
        assert same(row.metrics, alone)
    weak, strong = result.rows
    assert weak.metrics["peak_torque"] == 2.0 and weak.metrics["fallen"] == 1.0
    assert strong.metrics["recovered"] == 1.0
    assert "tau_max swept" in result.summary()
    table = pq.read_table(write_outputs(result, tmp_path / "out").files["Parquet"])
    assert table.schema.field("tau_max").metadata[b"unit"] == b"N.m"
    # The open loop has no controller to limit.
    open_spec = spec(tmp_path, "[grid]\ntau_max = [2.0]\n", "open")
    with pytest.raises(
        SweepError,
        match="'tau_max' is a setting of the controller: it can vary with the runners closed_loop",
    ):
        load_sweep(open_spec)


def test_a_closed_loop_run_the_plant_rejects_is_a_row(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    # As in the open loop.
    sweep = load_sweep(closed_spec(tmp_path, NEGATIVE_MASSES))
    result = run_serial(sweep, fmu_path, controller=controller_fmu)
    nominal = nominal_gains()
    negative = [r for r in result.rows if r.values["m_B"] <= 0]
    assert 0 < len(negative) < 8
    for row in result.rows:
        if row.values["m_B"] <= 0:
            assert row.status == "error" and row.error.startswith("plant: ")
            assert f"m_B = {row.values['m_B']!r} [kg] is out of range" in row.error
        else:  # runs after a failed one, on the same reset instances, as if alone
            assert row.status == "ok"
            assert same(
                row.metrics, one_by_one(sweep, fmu_path, controller_fmu, row.values, nominal)
            )


def test_each_instance_gets_its_own_messages(fmu_path: Path, controller_fmu: Path) -> None:
    # fmpy's instantiate_fmu logger proxy keeps one logger per process: with it, the plant's
    # messages would reach whichever instance was made last.
    plant = FmuInstance(*_extracted(FmuFile.read(fmu_path)))
    controller = FmuInstance(*_extracted(FmuFile.read(controller_fmu)))
    try:
        vr = {v.name: v.valueReference for v in plant.model_description.modelVariables}
        plant.fmu.setReal([vr["m_B"]], [-1.0])
        assert any("m_B = -1.0 [kg] is out of range" in m for m in plant.errors())
        assert controller.log == []
    finally:
        plant.free()
        controller.free()


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        (
            'runner = "open_loop"\ndesign = "matched"\n[grid]\nm_B = [10.0]\n',
            "design (the controller's gains) applies to the runners closed_loop, not to open_loop",
        ),
        (
            'runner = "open_loop"\nmetrics = ["saturation_time"]\n[grid]\nm_B = [10.0]\n',
            "saturation_time needs saturated, which the open_loop runner does not record",
        ),
        ('runner = "sideways"\n[grid]\nm_B = [10.0]\n', "runner 'sideways' is not one of"),
    ],
)
def test_runner_problems_are_named(tmp_path: Path, body: str, expected: str) -> None:
    path = tmp_path / "bad.toml"
    header = f'scenario = "{TILT}"\nstop_time = 1.0\nstep = 0.01\n'
    if "metrics" not in body:
        header += 'metrics = ["fallen"]\n'
    path.write_text(header + body, encoding="utf-8")
    with pytest.raises(SweepError) as raised:
        load_sweep(path)
    assert expected in str(raised.value)


def test_closed_loop_spec_problems_are_named(tmp_path: Path) -> None:
    path = closed_spec(tmp_path, 'design = "adaptive"\n[grid]\nphi = [0.1]\n')
    path.write_text(path.read_text().replace("'final_x'", "'final_theta_L'"))
    with pytest.raises(SweepError) as raised:
        load_sweep(path)
    assert "design 'adaptive' is not one of nominal, matched" in str(raised.value)
    assert "final_theta_L needs theta_L, which the closed_loop runner does not record" in str(
        raised.value
    )
    # A closed-loop runner on an open-loop scenario: the loader says what it expected.
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(
        f'scenario = "{TILT}"\nrunner = "closed_loop"\nmetrics = ["fallen"]\n[grid]\nphi = [0.1]\n'
    )
    with pytest.raises(SweepError, match="the closed_loop runner takes a closed-loop scenario"):
        load_sweep(wrong)


def test_spec_problems_are_reported_together_with_the_names(tmp_path: Path) -> None:
    path = spec(
        tmp_path,
        """
runs = 5

[start]
d = 0.2
tau_L = 1.0

[grid]
mB = [10.0]
m_W = [-0.1, 0.42]
d = [0.1, 0.2]
phi = { start = 0.0, stop = 2.0, num = 3 }

[plot]
metric = "peak_x"
""",
    )
    path.write_text(
        path.read_text(encoding="utf-8").replace("'fall_time'", "'fall_tim'"), encoding="utf-8"
    )
    with pytest.raises(SweepError) as raised:
        load_sweep(path)
    message = str(raised.value)
    for expected in (
        "'mB' is not a parameter or state of the FMU; did you mean m_B?",
        "m_W = -0.1 [kg] is out of range; valid: 0 < m_W kg",
        "phi = 2.0 [rad] is out of range",
        "'tau_L' is an input",
        "'fall_tim' is not a metric; did you mean fall_time?",
        "d is in both [start] and [grid]",
        "runs applies to Monte Carlo draws",
        "[plot] metric 'peak_x' is not one of the sweep's metrics",
    ):
        assert expected in message


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        (
            "runs = 3\n[random]\nm_B = { distribution = 'normal', mean = 15.0, std = 1.0 }\n",
            "seed must be an integer >= 0",
        ),
        (
            "seed = 1\n[random]\nm_B = { distribution = 'normal', mean = 15.0, std = 1.0 }\n",
            "runs (Monte Carlo draws per grid point) must be an integer >= 1",
        ),
        (
            "runs = 2\nseed = 1\n[random]\n"
            "m_B = { distribution = 'normal', mean = -1.0, std = 1.0 }\n",
            "m_B = -1.0 [kg] is out of range",
        ),
        (
            "runs = 2\nseed = 1\n[random]\n"
            "d = { distribution = 'uniform', low = 0.3, high = 0.2 }\n",
            "low must be < high",
        ),
        (
            "runs = 2\nseed = 1\n[random]\nR = { distribution = 'gamma', shape = 2.0 }\n",
            "distribution of normal, uniform, lognormal",
        ),
        ("[start]\nphi = 0.1\n", "nothing to vary"),
        ("[grid]\nm_B = [15.0, 15.0]\n", "repeated values"),
    ],
)
def test_bad_specs_are_rejected(tmp_path: Path, body: str, expected: str) -> None:
    with pytest.raises(SweepError) as raised:
        load_sweep(spec(tmp_path, body))
    assert expected in str(raised.value)


def test_stop_time_must_be_a_multiple_of_the_step(tmp_path: Path) -> None:
    with pytest.raises(SweepError, match="integer multiple"):
        load_sweep(spec(tmp_path, GRID, stop_time=2.505))


def test_the_shipped_specs_load() -> None:
    grid = load_sweep(SWEEP_DIR / "fall_time_grid.toml")
    assert grid.swept == ("m_B", "d") and len(grid.cases()) == 42
    assert grid.scenario.stop_time == 6.0 and grid.scenario.start == {"phi": 1e-4}
    monte_carlo = load_sweep(SWEEP_DIR / "tilt_monte_carlo.toml")
    assert monte_carlo.swept == ("m_B", "d", "R") and len(monte_carlo.cases()) == 500
    recovery = load_sweep(SWEEP_DIR / "recovery_monte_carlo.toml")
    assert recovery.closed_loop and recovery.design == "nominal"
    assert isinstance(recovery.scenario, ClosedLoopScenario) and len(recovery.cases()) == 200
    assert recovery.swept == ("phi", "m_B", "d", "R", "I_2")
    torque = load_sweep(SWEEP_DIR / "recovery_torque_grid.toml")
    assert torque.swept == ("tau_max", "phi") and len(torque.cases()) == 56
    assert {f.stem for f in SWEEP_DIR.glob("*.toml")} == {
        "fall_time_grid",
        "tilt_monte_carlo",
        "recovery_monte_carlo",
        "recovery_torque_grid",
    }


def test_the_spec_format_in_the_docstring_is_a_valid_spec(tmp_path: Path) -> None:
    assert sweep_spec.__doc__ is not None
    lines = []
    for line in sweep_spec.__doc__.split("::\n\n", 1)[1].splitlines():
        if line and not line.startswith("    "):
            break  # the end of the indented block
        lines.append(line[4:])
    text = "\n".join(lines)
    path = tmp_path / "documented.toml"
    path.write_text(text.replace('"../positive_tilt.toml"', f'"{TILT}"'), encoding="utf-8")
    documented = load_sweep(path)
    assert documented.swept == ("m_B", "d", "I_3", "R", "L")
    assert len(documented.cases()) == 6 * 7 * 200


def test_outputs_table_parquet_and_plots(
    fmu_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pyarrow.parquet as pq  # optional for twip_fmu, required by its tests

    grid = run_serial(load_sweep(spec(tmp_path, GRID)), fmu_path)
    written = write_outputs(grid, tmp_path / "out")
    assert list(written.files) == ["CSV", "Parquet", "PNG"] and not written.skipped
    with written.files["CSV"].open(encoding="utf-8") as file:
        header = next(csv.reader(file))
    assert header == ["run", "m_B", "d", *METRIC_NAMES, "status", "error"]
    table = pq.read_table(written.files["Parquet"])
    assert table.column_names == header and table.num_rows == 4
    assert table.schema.field("fall_time").metadata[b"unit"] == b"s"
    assert table.schema.field("m_B").metadata[b"description"].startswith(b"Mass of the body")
    # Null where the CSV cell is empty: no fall for the light, low robot.
    assert table.column("fall_time").to_pylist() == [
        None if math.isnan(v) else v for v in grid.column("fall_time")
    ]
    assert written.files["PNG"].stat().st_size > 10_000

    # Without pyarrow: CSV and plot, and the output says why there is no Parquet.
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a)
    )
    line = run_serial(
        load_sweep(spec(tmp_path, "[grid]\nd = [0.15, 0.2, 0.3]\n", "line")), fmu_path
    )
    written = write_outputs(line, tmp_path / "out")
    assert list(written.files) == ["CSV", "PNG"]
    assert "no Parquet: pyarrow is not installed" in written.describe()
    scatter = run_serial(load_sweep(spec(tmp_path, MONTE_CARLO, "scatter")), fmu_path)
    assert write_outputs(scatter, tmp_path / "out").files["PNG"].is_file()


def test_command_line_on_an_existing_cluster(
    client: Client, fmu_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog="twip-fmu")
    add_parser(parser.add_subparsers(dest="command", required=True))
    path = spec(tmp_path, GRID, name="cli")
    out = tmp_path / "cli-out"

    def run(*extra: str) -> int:
        args = parser.parse_args(["sweep", str(path), "--fmu", str(fmu_path), *extra])
        return int(args.run(args))  # how twip-fmu's main dispatches a self-registered command

    assert (
        within(
            lambda: run(
                "--scheduler", client.scheduler.address, "--out", str(out), "--no-progress"
            ),
            client,
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "4 runs of positive_tilt on 2 workers" in printed and "4 ok, 0 failed" in printed
    assert f"wrote Parquet: {out / 'cli.parquet'}" in printed
    assert (out / "cli.csv").is_file() and (out / "cli.png").is_file()

    assert run("--scheduler", client.scheduler.address, "--workers", "2") == 2
    assert "--workers sizes the local cluster" in capsys.readouterr().err
    path.write_text("scenario = 3\n", encoding="utf-8")
    assert run() == 2
    assert "scenario must be the path" in capsys.readouterr().err


def test_command_line_closed_loop_sweep(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog="twip-fmu")
    add_parser(parser.add_subparsers(dest="command", required=True))
    path = closed_spec(tmp_path, "[grid]\nphi = [0.1, 0.3]\n", "cli_closed")
    out = tmp_path / "out"

    def run(controller: Path) -> int:
        args = parser.parse_args(
            [
                "sweep",
                str(path),
                "--fmu",
                str(fmu_path),
                "--controller",
                str(controller),
                "--workers",
                "1",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        return int(args.run(args))

    assert run(tmp_path / "missing.fmu") == 2
    assert (
        "missing.fmu: no such controller FMU; build it first with `twip-fmu "
        "build-controller" in capsys.readouterr().err
    )
    assert within(lambda: run(controller_fmu)) == 0
    printed = capsys.readouterr().out
    assert "2 runs of balance_recovery on 1 worker" in printed and "2 ok, 0 failed" in printed
    assert "recovered: 2/2 recovered (100 %)" in printed  # a yes/no metric: counted
    with (out / "cli_closed.csv").open(encoding="utf-8") as file:
        assert next(csv.reader(file)) == ["run", "phi", *CLOSED_METRICS, "status", "error"]


def test_metrics_registry_follows_the_variable_table() -> None:
    from twip_fmu.model.variables import INPUTS, OUTPUTS

    for v in (*INPUTS, *OUTPUTS):
        if v.type == "Real":
            assert METRICS[f"peak_{v.name}"].unit == (v.unit or "")
            assert f"final_{v.name}" in METRICS
    run = RunOutput(
        np.array(
            [(0.0, 0.0, -0.7, 0.0), (1.0, 0.3, 0.2, 1.0)],
            dtype=[("time", float), ("tau_L", float), ("tau_R", float), ("fallen", float)],
        )
    )
    assert METRICS["peak_torque"].function(run) == 0.7
    assert METRICS["fall_time"].function(run) == 1.0  # no log: the first fallen row
    assert math.isnan(METRICS["fall_time"].function(RunOutput(run.result[:1])))

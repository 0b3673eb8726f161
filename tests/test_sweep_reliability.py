"""Sweeps that survive what a user does: every problem of a spec reported at once, grids too
long to hold refused, outputs checked before running and written atomically, Ctrl-C writing a
partial table, a run that hangs stopped by its time limit (issue 12), a cluster that loses its
workers or stops making progress ending the sweep with failed rows rather than a wait forever."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import dask
import pytest
from cluster_watchdog import swept
from distributed import Client
from hypothesis import given, settings
from hypothesis import strategies as st
from sweep_specs import TILT, write_spec

from twip_fmu.simulate.timegrid import MAX_STEPS
from twip_fmu.sweep import execute
from twip_fmu.sweep.base import SweepError
from twip_fmu.sweep.execute import (
    RUN_TIMEOUT_BASE,
    local_cluster,
    run_serial,
    run_time_limit,
)
from twip_fmu.sweep.instances import FmuInstance
from twip_fmu.sweep.metrics import RunOutput
from twip_fmu.sweep.outputs import write_outputs
from twip_fmu.sweep.runs import Batch, Case, RunPlan, open_loop
from twip_fmu.sweep.spec import load_sweep

pytestmark = [pytest.mark.dask, pytest.mark.slow]

HEADER = f'scenario = "{TILT}"\nstop_time = 1.0\nstep = 0.01\nmetrics = ["fallen"]\n'


def problems_of(tmp_path: Path, text: str) -> tuple[str, ...]:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SweepError) as raised:
        load_sweep(path)
    return raised.value.problems


def test_every_problem_of_a_spec_is_reported_at_once(tmp_path: Path) -> None:
    # Before: the first raising check hid the rest (2 reported of these, then 4 more, and runs
    # and seed never).
    problems = problems_of(
        tmp_path,
        f'''
name = ".."
scenario = "{TILT}"
stop_time = "long"
metrics = "fallen"
runs = -3
seed = "x"
colour = "red"
title = 7

[start]
phi = "tilted"

[grid]
m_B = [10.0, "heavy"]
d = {{ start = 0.1, num = 0 }}
R = 0.1

[random]
L = {{ distribution = "gamma" }}
I_3 = {{ distribution = "normal", mean = 1.0, std = -1.0 }}

[plot]
metric = "fallen"
size = 3
''',
    )
    text = "\n".join(problems)
    for expected in (
        "unknown key(s) ['colour']",
        "name '..' must be a plain file-name word",
        "stop_time must be a number, not 'long'",
        "metrics must be a non-empty list of metric names",
        "runs (Monte Carlo draws per grid point) must be an integer >= 1, not -3",
        "seed must be an integer >= 0, not 'x'",
        "title must be a string, not 7",
        "[start] phi must be a number, not 'tilted'",
        "[grid] m_B must be a number, not 'heavy'",
        "[grid] d: missing stop",
        "[grid] d: num must be an integer from 1",
        "[grid] R must be a list of values or { start, stop, num }",
        "[random] L must be { distribution = ..., ... } with a distribution of normal",
        "[random] I_3: std must be > 0, not -1.0",
        "[plot]: unknown key(s) ['size']",
    ):
        assert expected in text, expected
    assert len(problems) >= 15


@given(
    bad=st.sets(
        st.sampled_from(["runs", "seed", "start", "grid", "random", "title", "step"]), min_size=1
    )
)
@settings(max_examples=25, deadline=None)
def test_each_bad_key_is_named_whatever_else_is_wrong(
    tmp_path_factory: pytest.TempPathFactory, bad: set[str]
) -> None:
    """Any combination of broken keys: each is reported, none hides another."""
    lines = [
        f'scenario = "{TILT}"',
        "stop_time = 1.0",
        'metrics = ["fallen"]',
        f"runs = {-3 if 'runs' in bad else 2}",
        f"seed = {chr(34) + 'x' + chr(34) if 'seed' in bad else 1}",
        f"step = {'-0.01' if 'step' in bad else '0.01'}",
    ]
    if "title" in bad:
        lines.append("title = 7")
    lines.append("[start]")
    lines.append(f"phi = {'true' if 'start' in bad else '0.01'}")
    lines.append("[grid]")
    lines.append(f"m_B = {'[]' if 'grid' in bad else '[10.0]'}")
    lines.append("[random]")
    high = 0.2 if "random" in bad else 0.4
    lines.append(f"d = {{ distribution = 'uniform', low = 0.3, high = {high} }}")
    problems = "\n".join(problems_of(tmp_path_factory.mktemp("spec"), "\n".join(lines) + "\n"))
    named = {
        "runs": "runs (Monte Carlo",
        "seed": "seed must be",
        "start": "[start] phi",
        "grid": "[grid] m_B: no values",
        "random": "low must be < high",
        "title": "title must be",
        "step": "step = -0.01",
    }
    for key in bad:
        assert named[key] in problems, (key, problems)
    for key in set(named) - bad:
        assert named[key] not in problems, (key, problems)


def test_a_report_of_many_problems_is_capped(tmp_path: Path) -> None:
    from twip_fmu.io.ssv import MAX_REPORTED

    body = "[grid]\n" + "".join(f"x{i} = [1.0]\n" for i in range(MAX_REPORTED + 7))
    path = tmp_path / "many.toml"
    path.write_text(HEADER + body, encoding="utf-8")
    with pytest.raises(SweepError) as raised:
        load_sweep(path)
    assert len(raised.value.problems) == MAX_REPORTED + 7
    assert str(raised.value).endswith("... and 7 more")


@pytest.mark.parametrize(
    ("timing", "expected"),
    [
        ("stop_time = 1.0\nstep = 1e-300", "communication steps; at most 1,000,000"),
        ("stop_time = 1e7\nstep = 0.01", "communication steps; at most 1,000,000"),
        ("stop_time = 1e7", "communication steps; at most 1,000,000"),  # the scenario's 1 ms step
    ],
)
def test_a_time_grid_too_long_to_hold_is_refused_when_read(
    tmp_path: Path, timing: str, expected: str
) -> None:
    path = tmp_path / "long.toml"
    path.write_text(
        f'scenario = "{TILT}"\n{timing}\nmetrics = ["fallen"]\n[grid]\nm_B = [10.0]\n',
        encoding="utf-8",
    )
    start = time.perf_counter()
    with pytest.raises(SweepError, match=expected):
        load_sweep(path)
    assert time.perf_counter() - start < 5.0  # refused, not built


def test_the_longest_allowed_grid_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "longest.toml"
    path.write_text(
        f'scenario = "{TILT}"\nstop_time = {MAX_STEPS * 0.01}\nstep = 0.01\n'
        'metrics = ["fallen"]\n[grid]\nm_B = [10.0]\n',
        encoding="utf-8",
    )
    sweep = load_sweep(path)
    # The default time limit grows with the run's length.
    assert run_time_limit(sweep) > RUN_TIMEOUT_BASE + 1000.0


def test_too_many_runs_are_refused_before_anything_is_drawn(tmp_path: Path) -> None:
    path = tmp_path / "huge.toml"
    path.write_text(
        HEADER + "runs = 1000000000000\nseed = 1\n[grid]\n"
        "m_B = { start = 10.0, stop = 20.0, num = 3 }\n[random]\n"
        "d = { distribution = 'uniform', low = 0.1, high = 0.3 }\n",
        encoding="utf-8",
    )
    with pytest.raises(SweepError, match="3,000,000,000,000 runs"):
        load_sweep(path)
    path.write_text(
        HEADER + "[grid]\nm_B = { start = 10.0, stop = 20.0, num = 10000000000 }\n",
        encoding="utf-8",
    )
    with pytest.raises(SweepError, match="num must be an integer from 1 to 1,000,000"):
        load_sweep(path)


# ---------------------------------------------------------------------------------------------
# The command: outputs checked before running, Ctrl-C


def spec_file(
    tmp_path: Path,
    body: str = "[grid]\nm_B = [10.0, 20.0]\n",
    name: str = "s",
    stop_time: float = 1.0,
) -> Path:
    return write_spec(
        tmp_path, body, name=name, stop_time=stop_time, step=0.01, metrics=["fallen", "fall_time"]
    )


def twip_fmu(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "twip_fmu.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.mark.parametrize("out", ["/proc/nope", "file"])
def test_an_output_that_cannot_be_written_is_refused_before_running(
    tmp_path: Path, fmu_path: Path, out: str
) -> None:
    target = Path(out) if out.startswith("/") else tmp_path / out
    if not out.startswith("/"):
        target.write_text("mine", encoding="utf-8")
    path = spec_file(tmp_path)
    done = twip_fmu(
        "sweep",
        str(path),
        "--fmu",
        str(fmu_path),
        "--out",
        str(target),
        "--workers",
        "1",
        "--no-progress",
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twip-fmu: error: output folder"), lines
    assert "Traceback" not in done.stderr and "runs of" not in done.stdout
    if not out.startswith("/"):
        assert target.read_text(encoding="utf-8") == "mine"


def test_outputs_are_written_atomically(
    fmu_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    result = run_serial(load_sweep(spec_file(tmp_path)), fmu_path)
    out = tmp_path / "out"
    write_outputs(result, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"s.csv", "s.parquet", "s.png"}

    def broken(*_: object) -> None:
        raise RuntimeError("plot failed")

    monkeypatch.setattr("twip_fmu.sweep.outputs.plot_sweep", broken)
    with pytest.raises(RuntimeError, match="plot failed"):
        write_outputs(result, out)
    # Nothing replaced, nothing half-written or temporary left.
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _wait_for(path: Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(encoding="utf-8", errors="replace"):
            return
        time.sleep(0.1)
    raise AssertionError(
        f"{text!r} not in {path} after {timeout} s: "
        f"{path.read_text(encoding='utf-8', errors='replace')[-2000:]}"
    )


def test_ctrl_c_writes_the_runs_that_finished_and_exits_130(fmu_path: Path, tmp_path: Path) -> None:
    # 2 fast runs, then runs that sleep: Ctrl-C lands while they are in flight.
    path = spec_file(tmp_path, "[grid]\nm_B = [10.0, 20.0, 11.0, 12.0, 13.0, 14.0]\n", name="slow")
    out = tmp_path / "out"
    errors = tmp_path / "stderr.txt"
    env = {**os.environ, "TWIP_TEST_SLOW_RUNS": "1", "PYTHONPATH": str(Path(__file__).parent)}
    code = (
        "import sys, test_sweep_slow_runner as s; s.install(); "
        "from twip_fmu.cli.main import main; "
        "sys.exit(main(sys.argv[1:]))"
    )
    with errors.open("w", encoding="utf-8") as stderr:
        # Its own process group, signalled as a terminal's Ctrl-C signals the foreground group:
        # the command and its worker processes together.
        child = subprocess.Popen(
            [
                sys.executable,
                "-c",
                code,
                "sweep",
                str(path),
                "--fmu",
                str(fmu_path),
                "--out",
                str(out),
                "--workers",
                "1",
            ],
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
            env=env,
            start_new_session=True,
        )
        try:
            # The progress bar at the first run; the second takes a few ms more (tqdm may not
            # print its count), the third sleeps.
            _wait_for(errors, "1/6", timeout=90)
            time.sleep(3.0)
            os.killpg(child.pid, signal.SIGINT)
            stdout, _ = child.communicate(timeout=30)
        finally:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait()
    text = errors.read_text(encoding="utf-8")
    assert child.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    message = [
        line for line in text.replace("\r", "\n").splitlines() if line.startswith("twip-fmu:")
    ]
    assert len(message) == 1 and "interrupted: 2 of 6 runs finished; partial table" in message[0], (
        text
    )
    names = sorted(p.name for p in out.iterdir())
    assert names == ["slow.partial.csv", "slow.partial.parquet", "slow.partial.png"], names
    rows = (out / "slow.partial.csv").read_text(encoding="utf-8").splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "1"]
    assert stdout == ""


# ---------------------------------------------------------------------------------------------
# A run that never ends


def hangs_for_the_heavy_robot(
    plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]
) -> RunOutput:
    """A runner that never returns for one robot, as a doStep that loops forever would."""
    if starts["m_B"] == 20.0:
        while True:
            time.sleep(0.01)
    return open_loop(plant, plan, starts)


def test_a_run_that_hangs_is_a_failed_row_and_its_worker_is_restarted(
    fmu_path: Path, tmp_path: Path
) -> None:
    sweep = load_sweep(
        spec_file(tmp_path, "run_timeout = 3.0\n[grid]\nm_B = [10.0, 20.0, 11.0, 12.0]\n")
    )
    with local_cluster(1) as cluster, Client(cluster) as own:
        before = list(own.nthreads())
        # A guard that fails would hang here: the watchdog fails the test instead.
        done = swept(sweep, fmu_path, own, batch=4, runner=hangs_for_the_heavy_robot, timeout=90)
        after = list(own.nthreads())
    assert [r.status for r in done.rows] == ["ok", "error", "ok", "ok"]
    assert done.rows[1].error.startswith("TimedOut: the run took more than run_timeout = 3 s")
    alone = run_serial(load_sweep(spec_file(tmp_path)), fmu_path)
    assert repr(dict(done.rows[0].metrics)) == repr(dict(alone.rows[0].metrics))  # NaN too
    assert before != after  # the worker whose thread still ran the hung run was replaced


def test_a_run_timeout_must_be_positive(tmp_path: Path) -> None:
    problems = problems_of(tmp_path, HEADER + "run_timeout = -1\n[grid]\nm_B = [10.0]\n")
    assert any("run_timeout = -1.0 [s] must be > 0" in p for p in problems)


# ---------------------------------------------------------------------------------------------
# A cluster that cannot finish the sweep


def dies_for_the_heavy_robot(
    plant: FmuInstance, plan: RunPlan, starts: Mapping[str, float]
) -> RunOutput:
    """A runner that takes its worker process down, as a crash inside an FMU would."""
    if starts["m_B"] == 20.0:
        os._exit(3)
    return open_loop(plant, plan, starts)


def stalls(plan: RunPlan, cases: Sequence[Case]) -> Batch:
    """A task that never ends outside the runs its time limit guards, as a worker stuck in a
    lock or waiting for an input that never arrives would."""
    time.sleep(600.0)
    return Batch(())


@pytest.fixture
def quick_watch(monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweep's watch at a test's pace: a worker may take 3 s to come back."""
    monkeypatch.setattr(execute, "WORKER_START_GRACE", 3.0)
    monkeypatch.setattr(execute, "CHECK_INTERVAL", 0.5)


def test_a_cluster_left_without_workers_fails_the_runs_left(
    fmu_path: Path, tmp_path: Path, quick_watch: None
) -> None:
    # What a loaded machine did: the cluster closed the nanny of a worker that had died twice
    # within its lost-worker-timeout, no worker was left, and the sweep waited forever. Here the
    # cluster gives up on a dead worker at once (run_sweep makes the LocalCluster of its
    # client wait: this client connects by address, so the cluster is not its own).
    sweep = load_sweep(spec_file(tmp_path, "[grid]\nm_B = [10.0, 11.0, 20.0]\n"))
    with (
        dask.config.set({"distributed.deploy.lost-worker-timeout": "0.1s"}),
        local_cluster(1) as cluster,
        Client(cluster.scheduler_address) as own,
    ):
        start = time.perf_counter()
        done = swept(sweep, fmu_path, own, batch=1, runner=dies_for_the_heavy_robot, timeout=90)
        took = time.perf_counter() - start
        assert own.nthreads() == {}  # the cluster did close it
    statuses = {r.run: (r.status, r.error.split(":")[0]) for r in done.rows}
    assert statuses[2] == ("error", "NoWorkers"), done.rows[2]
    assert "the cluster has had no worker for" in done.rows[2].error
    # Runs 0 and 1 ran first; a result not yet collected when the worker died is lost with it.
    assert {statuses[0], statuses[1]} <= {("ok", ""), ("error", "NoWorkers")}
    assert took < 60.0


def test_a_sweep_that_makes_no_progress_ends_with_failed_rows(
    fmu_path: Path, tmp_path: Path, quick_watch: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(execute, "run_cases", stalls)
    sweep = load_sweep(spec_file(tmp_path, "run_timeout = 1.0\n[grid]\nm_B = [10.0, 20.0]\n"))
    with local_cluster(1) as cluster, Client(cluster) as own:
        before = list(own.nthreads())
        start = time.perf_counter()
        done = swept(sweep, fmu_path, own, batch=2, timeout=90)
        took = time.perf_counter() - start
        after = list(own.nthreads())
    limit = 2 * 1.0 + 3.0  # both runs of the one task, and the time a worker may take to start
    assert [r.status for r in done.rows] == ["error", "error"]
    for row in done.rows:
        assert row.error.startswith("Stalled: no task of the sweep finished for"), row.error
        assert f"more than {limit:.0f} s (2 run(s) of run_timeout = 1 s, and 3 s" in row.error
    assert limit < took < 60.0
    assert before != after  # the worker whose thread the task holds was replaced


@dataclass(frozen=True)
class _Future:
    key: str
    status: str = "pending"

    def release(self) -> None:
        pass


class _Forgetful:
    """A client whose scheduler has one worker and knows none of the tasks."""

    def __init__(self) -> None:
        self.scheduler = SimpleNamespace(
            ncores=lambda: {"tcp://worker": 1}, get_task_status=lambda keys: dict.fromkeys(keys)
        )
        self.submitted = 0

    def submit(self, *_: Any, **__: Any) -> _Future:
        self.submitted += 1
        return _Future(f"task-{self.submitted}")

    def replicate(self, futures: Sequence[_Future]) -> None:
        pass

    def sync(self, function: Any, callback_timeout: float, **arguments: Any) -> Any:
        return function(**arguments)


def test_a_task_the_scheduler_forgot_goes_again(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(execute, "CHECK_INTERVAL", 0.0)
    rows: dict[int, Any] = {}
    client: Any = _Forgetful()
    plan: Any = SimpleNamespace(time_limit=None)
    tasks = execute._Tasks(client, plan, rows, SimpleNamespace(update=lambda _: None))
    case = Case(5, {"m_B": 10.0})
    tasks.futures = {_Future("task-9"): [case]}
    # Once unknown: it may have been submitted a moment ago. Twice: forgotten.
    assert tasks._watch(time.monotonic()) == []
    (suspect,) = tasks._watch(time.monotonic())
    assert suspect.case == case and not suspect.own
    assert suspect.error.startswith("Lost: the scheduler forgot the task")
    assert tasks.futures == {} and rows == {}  # its runs go again: no row yet

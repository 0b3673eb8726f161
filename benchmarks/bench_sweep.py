"""Throughput of a 200-run Monte Carlo sweep on Dask with 1 and 2 workers, against a plain loop.

The sweep is ``scenarios/sweeps/tilt_monte_carlo.toml`` cut to 200 runs (the paper's tilt test,
2.5 s at 1 ms communication steps, m_B, d and R drawn). The same 200 cases run five ways:

* a plain loop in a fresh process: one fmpy instance, ``reset`` and ``simulate_fmu`` per case,
  the same metric functions on each result; nothing of the sweep machinery;
* ``twip_fmu.sweep.core.run_sweep`` on a ``LocalCluster`` of 1 worker, and of 2 workers;
* the plain loop as one Dask task on the 1-worker cluster: what running inside a worker process
  costs by itself (its event loop's threads, its larger heap), apart from the sweep's code;
* the machine's own ceiling for two processes: the plain loop split over two fresh processes
  started together (multiprocessing, no Dask). On a shared virtual machine two busy processes
  may get less than two cores; this says how much less, so that the sweep's speed-up can be
  read against what the machine gave at the time.

A sweep's time runs from its first submission to its last result: the plan sent to the
workers, every run, the results collected (and, in the first round, the FMU extracted and
instantiated on each worker, as the plain loops do in each round). The clusters are started once,
before the rounds; their start-up is reported apart. Figures: runs per second of each way, the
2-worker / 1-worker speed-up (target >= 1.8 on this 2-core machine) beside the machine's
ceiling, the share of each sweep's time its workers spent computing runs (Dask's task stream:
what the sweep machinery leaves idle), and the per-run time of the 1-worker sweep over the
plain loop's (target <= 1.1). Rounds interleave the ways and each figure is the best of
``--repeats`` rounds. It prints, it asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import tempfile
import time
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fmpy import extract, instantiate_fmu, read_model_description, simulate_fmu

from twip_fmu.build.fmu import build_fmu
from twip_fmu.simulate.scenario import result_table
from twip_fmu.sweep.base import SWEEP_DIR
from twip_fmu.sweep.execute import local_cluster, make_plan, run_sweep
from twip_fmu.sweep.metrics import RunOutput
from twip_fmu.sweep.runs import Case
from twip_fmu.sweep.spec import Sweep, load_sweep

if TYPE_CHECKING:
    from distributed import Client

RUNS = 200
Metrics = list[dict[str, float]]  # per run: metric name -> value


def plain_loop(
    sweep: Sweep, fmu: Path, cases: Sequence[Case] | None = None, ready: Any = None
) -> tuple[float, Metrics]:
    """Seconds for ``cases`` (default: all) in this process with no sweep machinery, and the
    metrics. ``ready`` (a barrier) is waited on just before the clock starts."""
    plan = make_plan(sweep, fmu)  # the same start values, input table and outputs as the sweep
    cases = sweep.cases() if cases is None else cases
    if ready is not None:
        ready.wait()
    start = time.perf_counter()
    unzipdir = extract(str(fmu))
    md = read_model_description(unzipdir)
    log: list[str] = []
    instance = instantiate_fmu(
        unzipdir,
        md,
        "CoSimulation",
        debug_logging=True,
        logger=lambda *args: log.append(args[-1].decode()),
    )
    metrics = []
    for i, case in enumerate(cases):
        if i:
            instance.reset()
        log.clear()
        raw = simulate_fmu(
            unzipdir,
            model_description=md,
            fmu_instance=instance,
            stop_time=plan.scenario.stop_time,
            output_interval=plan.scenario.step,
            start_values={**plan.starts, **case.values},
            input=plan.fmpy_input,
            output=list(plan.outputs),
        )
        run = RunOutput(result_table(raw, plan.schedule), tuple((0, m) for m in log))
        metrics.append({m.name: m.function(run) for m in plan.metrics})
    instance.freeInstance()
    return time.perf_counter() - start, metrics


def _child(sweep: Sweep, fmu: Path, share: int, processes: int, ready: Any, out: Any) -> None:
    cases = sweep.cases()[share::processes]
    out.put((share, *plain_loop(sweep, fmu, cases, ready)))


def plain_processes(sweep: Sweep, fmu: Path, processes: int) -> tuple[float, Metrics]:
    """Seconds until the last of ``processes`` plain loops, each over its share of the cases and
    all started together in fresh processes, is done; and the metrics in case order. Fresh
    processes: this one hosts the clusters' schedulers, whose threads would take the GIL from a
    loop run here."""
    context = multiprocessing.get_context("spawn")
    ready, out = context.Barrier(processes), context.Queue()
    children = [
        context.Process(target=_child, args=(sweep, fmu, i, processes, ready, out))
        for i in range(processes)
    ]
    for child in children:
        child.start()
    results = sorted(out.get() for _ in children)
    for child in children:
        child.join()
    metrics: Metrics = [{}] * len(sweep.cases())
    for share, _, part in results:
        metrics[share::processes] = part
    return max(seconds for _, seconds, _ in results), metrics


def dask_sweep(sweep: Sweep, fmu: Path, client: Client) -> tuple[float, float, Metrics]:
    """Sweep seconds, the share of that time the workers spent computing, and the metrics."""
    from distributed import get_task_stream

    with get_task_stream(client) as stream:
        result = run_sweep(sweep, fmu, client=client, progress=False)
    failed = result.failed()
    if failed:
        print(f"  ({len(failed)} runs failed, e.g. {failed[0].error})")
    computing = sum(
        s["stop"] - s["start"]
        for task in stream.data
        for s in task["startstops"]
        if s["action"] == "compute"
    )
    busy = computing / (result.elapsed * result.workers)
    return result.elapsed, busy, [dict(r.metrics) for r in result.rows]


def _noop(k: int) -> int:
    return k


#: Tasks of ``scheduler_cost``: enough that start-up and the last result's trip are a small part.
NOOP_TASKS = 2000


def scheduler_cost(client: Client) -> tuple[float, float]:
    """``(seconds per task, seconds of one round trip)``: ``NOOP_TASKS`` do-nothing tasks
    submitted at once and gathered (what the scheduler, the client and a worker spend on each
    task when many are in flight, as in a sweep), and one task submitted and awaited alone."""
    start = time.perf_counter()
    client.gather(client.map(_noop, range(NOOP_TASKS), pure=False))
    per_task = (time.perf_counter() - start) / NOOP_TASKS
    trips = []
    for k in range(20):
        start = time.perf_counter()
        client.submit(_noop, k, pure=False).result()
        trips.append(time.perf_counter() - start)
    return per_task, min(trips)


def _same(a: Metrics, b: Metrics) -> bool:
    return len(a) == len(b) and all(
        x.keys() == y.keys()
        and all(x[k] == y[k] or (math.isnan(x[k]) and math.isnan(y[k])) for k in x)
        for x, y in zip(a, b)
    )


def main(argv: Sequence[str] | None = None) -> int:
    from distributed import Client

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="interleaved rounds; the best of each is reported (default 5)",
    )
    parser.add_argument("--runs", type=int, default=RUNS, help=f"runs per sweep (default {RUNS})")
    args = parser.parse_args(argv)

    best: dict[str, float] = dict.fromkeys(("plain", "task", "split", "1", "2"), math.inf)
    startup: dict[int, float] = {}
    busy: dict[int, float] = {}  # share of the best round's time its workers were computing
    rounds: list[dict[str, float]] = []
    overhead: dict[int, tuple[float, float]] = {}  # workers -> best (per task, round trip)
    agree = True
    with tempfile.TemporaryDirectory() as tmp, ExitStack() as stack:
        fmu = build_fmu(Path(tmp) / "TWIP.fmu")
        sweep = replace(load_sweep(SWEEP_DIR / "tilt_monte_carlo.toml"), runs=args.runs)
        clients = {}
        for workers in (1, 2):
            start = time.perf_counter()
            cluster = stack.enter_context(local_cluster(workers))
            clients[workers] = stack.enter_context(Client(cluster))
            clients[workers].wait_for_workers(workers)
            startup[workers] = time.perf_counter() - start
        n = args.runs
        print(
            f"{n} runs of {sweep.scenario.name} ({sweep.scenario.stop_time:g} s at "
            f"{sweep.scenario.step * 1e3:g} ms steps), runs/s:",
            flush=True,
        )
        ways = {
            "plain": "plain loop",
            "task": "loop as a task",
            "split": "2 processes",
            "1": "sweep, 1 worker",
            "2": "sweep, 2 workers",
        }
        print(" " * 10 + "".join(f"{label:>{len(label) + 3}}" for label in ways.values()))
        # Rounds interleave the ways, so that a slow spell of this shared machine costs each of
        # them alike; the best round of each is its figure. Each round is printed: the spread
        # between rounds is the machine's, and it can be larger than the effects measured.
        for k in range(args.repeats):
            # Each sweep right after the plain run it is compared with.
            seconds: dict[str, float] = {}
            shares: dict[int, float] = {}
            seconds["plain"], reference = plain_processes(sweep, fmu, 1)
            seconds["1"], shares[1], one_worker = dask_sweep(sweep, fmu, clients[1])
            seconds["task"], in_worker = (
                clients[1].submit(plain_loop, sweep, fmu, pure=False).result()
            )
            seconds["split"], split = plain_processes(sweep, fmu, 2)
            seconds["2"], shares[2], two_workers = dask_sweep(sweep, fmu, clients[2])
            agree = agree and all(
                _same(m, reference) for m in (in_worker, split, one_worker, two_workers)
            )
            for workers in (1, 2):
                if seconds[str(workers)] < best[str(workers)]:
                    busy[workers] = shares[workers]
                cost = scheduler_cost(clients[workers])
                known = overhead.get(workers, (math.inf, math.inf))
                overhead[workers] = (min(known[0], cost[0]), min(known[1], cost[1]))
            best = {way: min(best[way], seconds[way]) for way in best}
            rounds.append(seconds)
            print(
                f"  round {k + 1}:"
                + "".join(
                    f"{n / seconds[way]:>{len(label) + 3}.2f}" for way, label in ways.items()
                ),
                flush=True,
            )

    plain, task, split, one, two = (best[w] for w in ("plain", "task", "split", "1", "2"))

    def line(label: str, seconds: float, note: str = "") -> str:
        return f"  {label:<34}: {n / seconds:6.2f} runs/s  ({seconds / n * 1e3:6.1f} ms/run{note})"

    def each(numerator: str, denominator: str) -> str:
        """The ratio in each round: the pairs measured next to each other."""
        return ", ".join(f"{r[numerator] / r[denominator]:.2f}" for r in rounds)

    print(f"best of {args.repeats} interleaved rounds:")
    print(line("plain loop, 1 process", plain))
    print(line("plain loop as a task in a worker", task))
    print(line("plain loop split over 2 processes", split))
    for workers, seconds in ((1, one), (2, two)):
        print(
            line(
                f"sweep, {workers} worker{'s' if workers > 1 else ''}",
                seconds,
                f"; workers computing {busy[workers]:.0%} of it; cluster start "
                f"{startup[workers]:.1f} s",
            )
        )
    print(
        f"  speed-up 2 / 1 workers            : {one / two:6.2f}   (target >= 1.8; "
        f"rounds: {each('1', '2')})"
    )
    print(
        f"  the machine's own, 2 processes    : {plain / split:6.2f}   (the plain loop split; "
        f"rounds: {each('plain', 'split')})"
    )
    print(
        f"  sweep / plain loop, per run       : {one / plain:6.3f}  (target <= 1.1; "
        f"{(one - plain) / n * 1e3:+.2f} ms per run; rounds: {each('1', 'plain')})"
    )
    print(
        f"  of which the worker process itself: {task / plain:6.3f}  (the loop as a task / the "
        f"loop; rounds: {each('task', 'plain')})"
    )
    print(f"  sweep metrics equal the loop's    : {'yes' if agree else 'NO'}")
    print(f"Dask's cost per task ({NOOP_TASKS} do-nothing tasks in flight; one alone):")
    for workers, (per_task, trip) in overhead.items():
        print(
            f"  {workers} worker{'s' if workers > 1 else ' '}                         : "
            f"{per_task * 1e3:6.2f} ms per task, {trip * 1e3:6.2f} ms round trip"
        )
    # On paper, for a cluster: one scheduler hands out about 1 / per_task tasks a second, so
    # it keeps busy about (runs per task x seconds per run) / per_task workers.
    per_task = overhead[2][0]
    run = one / n
    print(
        f"  one scheduler keeps busy about    : {run / per_task:6.0f} workers at 1 run a task, "
        f"{16 * run / per_task:.0f} at 16 (the sweep's largest batch), for runs of "
        f"{run * 1e3:.0f} ms; for 11 ms runs (the native closed loop): "
        f"{0.011 / per_task:.0f} and {16 * 0.011 / per_task:.0f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A watchdog for the tests that run sweeps on Dask clusters: the work runs in a thread, and if
it has not finished in time the test fails with what the cluster was doing (the scheduler's
workers and tasks, the client's futures, every thread's stack) rather than hang the suite."""

from __future__ import annotations

import sys
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import pytest

if TYPE_CHECKING:
    from twip_fmu.sweep.outputs import SweepResult
    from twip_fmu.sweep.spec import Sweep

T = TypeVar("T")

#: [s] a sweep of a few runs may take in a test: about 10 s alone, 40 s on a loaded machine when
#: a run kills its worker (each death costs a worker restart); far less than forever.
SWEEP_TIMEOUT = 180.0
#: [s] the dump of the cluster's state may take before it is left out.
_DUMP_TIMEOUT = 15.0


def within(work: Callable[[], T], client: Any = None, timeout: float = SWEEP_TIMEOUT) -> T:
    """``work()``'s value, or its exception; the test fails with the cluster's state (that of
    ``client``, if given) if it takes longer than ``timeout``."""
    outcome: list[T] = []
    raised: list[BaseException] = []

    def target() -> None:
        try:
            outcome.append(work())
        except BaseException as error:  # re-raised in the test's thread
            raised.append(error)

    # A daemon: a thread that never ends must not keep the test session from exiting.
    thread = threading.Thread(target=target, name="watched-sweep", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        pytest.fail(
            f"the sweep did not finish within {timeout:g} s\n{_state(client)}", pytrace=False
        )
    if raised:
        raise raised[0]
    return outcome[0]


def _scheduler_state(dask_scheduler: Any) -> dict[str, Any]:
    return {
        "workers": {a: str(ws.status) for a, ws in dask_scheduler.workers.items()},
        "tasks": {
            str(k): (ts.state, sorted(str(d.key) for d in ts.dependencies))
            for k, ts in dask_scheduler.tasks.items()
        },
    }


def _state(client: Any) -> str:
    parts = []
    if client is not None:
        scheduler: list[Any] = []
        # In a thread of its own: a scheduler that does not answer must not hang the dump.
        asking = threading.Thread(
            target=lambda: scheduler.append(client.run_on_scheduler(_scheduler_state)), daemon=True
        )
        asking.start()
        asking.join(_DUMP_TIMEOUT)
        parts.append(f"scheduler: {scheduler[0] if scheduler else 'no answer'}")
        parts.append(f"client futures: { ({str(k): s.status for k, s in client.futures.items()}) }")
    names = {t.ident: t.name for t in threading.enumerate()}
    for ident, frame in sys._current_frames().items():
        parts.append(
            f"thread {names.get(ident, ident)}:\n" + "".join(traceback.format_stack(frame))
        )
    return "\n".join(parts)


def swept(
    sweep: Sweep, fmu: Path, client: Any, timeout: float = SWEEP_TIMEOUT, **options: Any
) -> SweepResult:
    """``run_sweep`` of ``sweep`` on ``fmu`` through ``client`` with no progress bar (and
    ``options``), watched by ``within`` for ``timeout``."""
    from twip_fmu.sweep.execute import run_sweep

    return within(
        lambda: run_sweep(sweep, fmu, client=client, progress=False, **options), client, timeout
    )

"""Processes that ran the pythonfmu FMUs exit cleanly (twip_fmu/fmu/exit_guard.py).

pythonfmu 0.7.0's binary decrements a reference count inside a block that glibc's exit handlers
have already freed. The control is a plain pythonfmu FMU (no twip-fmu code in it), built here:
valgrind's memcheck reports that access in a process that ran it through fmpy and exited. The
project's FMUs, whose entry script registers the remedy, must show no such access, and a process
that ran the closed loop in libcosim and then in fmpy (an abort at exit every time before the
remedy, "corrupted double-linked list") must exit with status 0.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

PLAIN_SLAVE = """
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Plain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y += step_size
        return True
"""


def _valgrind() -> str:
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.fail("valgrind is not installed: make test installs it")
    return valgrind


def _run(script: str, tmp_path: Path, *, valgrind: bool = False) -> tuple[int, str, str]:
    """Run ``script`` in a fresh Python that exits normally; return its exit status, stderr and
    (under valgrind) the memcheck log."""
    path = tmp_path / "child.py"
    path.write_text(textwrap.dedent(script))
    log = tmp_path / "memcheck.log"
    command = [sys.executable, str(path)]
    if valgrind:
        command = [_valgrind(), "--tool=memcheck", f"--log-file={log}", *command]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path
    )
    return done.returncode, done.stderr, log.read_text() if valgrind else ""


def _errors_in(memcheck: str, function: str) -> list[str]:
    """The memcheck error reports (a header line and its stack, up to a blank line) that
    mention ``function``."""
    blocks = re.split(r"\n==\d+== \n", memcheck)
    return [
        b for b in blocks if re.search(r"==\d+== (Invalid|Conditional|Use of)", b) and function in b
    ]


@pytest.mark.valgrind
def test_plain_pythonfmu_fmu_touches_freed_memory_at_exit(tmp_path: Path) -> None:
    from pythonfmu import FmuBuilder

    source = tmp_path / "plain.py"
    source.write_text(PLAIN_SLAVE)
    fmu = FmuBuilder.build_FMU(source, dest=tmp_path)
    status, stderr, memcheck = _run(
        f"""
        from fmpy import simulate_fmu
        r = simulate_fmu({str(fmu)!r}, stop_time=0.01, output_interval=0.001)
        assert abs(r["y"][-1] - 0.01) < 1e-12
    """,
        tmp_path,
        valgrind=True,
    )
    assert status == 0, stderr
    errors = _errors_in(memcheck, "finalizePythonInterpreter")
    assert errors, f"memcheck found no use of freed memory at exit:\n{memcheck[-3000:]}"
    assert any("free'd" in e and "__run_exit_handlers" in e for e in errors), errors[0]


@pytest.mark.valgrind
def test_project_fmus_exit_without_touching_freed_memory(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    status, stderr, memcheck = _run(
        f"""
        from fmpy import simulate_fmu
        from twip_fmu.simulate.cosim import cosimulate
        r = simulate_fmu({str(fmu_path)!r}, stop_time=0.01, output_interval=0.001)
        c = cosimulate({str(fmu_path)!r}, {str(controller_fmu)!r}, stop_time=0.01, step=0.001,
                       plant_starts={{"phi": 0.1}})
        assert r["phi"][-1] == 0.0 and c.result["phi"][-1] != 0.1
    """,
        tmp_path,
        valgrind=True,
    )
    assert status == 0, stderr
    assert "ERROR SUMMARY" in memcheck  # memcheck did run to the end of the process
    assert _errors_in(memcheck, "finalizePythonInterpreter") == []
    assert _errors_in(memcheck, "TWIP") == []  # nothing in either FMU's binary at all


def test_libcosim_then_fmpy_closed_loop_exits_normally(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    from twip_fmu.build.ssp import build_closed_loop_ssp

    ssp = build_closed_loop_ssp(fmu_path, controller_fmu, tmp_path / "loop.ssp")
    status, stderr, _ = _run(
        f"""
        from pathlib import Path
        from twip_fmu.simulate.cosim import cosimulate
        from twip_fmu.simulate.importers import Run, run_libcosim_closed_loop
        host = run_libcosim_closed_loop(Path({str(ssp)!r}), Run(0.5, 1e-3, starts={{"phi": 0.1}}))
        ours = cosimulate({str(fmu_path)!r}, {str(controller_fmu)!r}, stop_time=0.5, step=1e-3,
                          plant_starts={{"phi": 0.1}})
        assert abs(host["phi"][-1] - ours.result["phi"][-1]) < 1e-9
        print("ran", flush=True)
    """,
        tmp_path,
    )
    assert status == 0, f"exit status {status}: {stderr[-2000:]}"
    assert "corrupted" not in stderr


def test_the_remedy_is_registered_once_per_library(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    status, stderr, _ = _run(
        f"""
        import sys
        from fmpy import simulate_fmu
        from twip_fmu.simulate.cosim import cosimulate
        for _ in range(3):
            simulate_fmu({str(fmu_path)!r}, stop_time=0.01, output_interval=0.001)
        cosimulate({str(fmu_path)!r}, {str(controller_fmu)!r}, stop_time=0.01, step=0.001)
        guarded = [path for name, module in sys.modules.items()
                   if name.endswith(".exit_guard") for path in module._GUARDED]
        names = sorted(path.rsplit("/", 1)[1] for path in guarded)
        # fmpy extracts each simulate_fmu call anew: three plant libraries, then the loop's two
        assert names == ["TWIP.so"] * 4 + ["TWIP_LQR.so"], names
    """,
        tmp_path,
    )
    assert status == 0, stderr

"""The commands under what users do: bad outputs, Ctrl-C, hostile files, extreme values.

Every user error exits 2 with one message naming the cause, before anything runs, and leaves no
file behind; a Ctrl-C exits 130 with one line and removes the unzipped FMUs. Child processes get
a time limit, so that a hang fails the test instead of stalling the run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twip_fmu.cli import main as cli
from twip_fmu.io.files import MAX_FILE_BYTES, ScenarioError
from twip_fmu.simulate import scenario
from twip_fmu.simulate.closed_loop import ClosedLoopScenarioError, load_closed_loop
from twip_fmu.simulate.scenario import load_scenario
from twip_fmu.simulate.timegrid import MAX_STEPS, grid_steps

ROOT = Path(__file__).resolve().parents[1]
POSITIVE_TILT = ROOT / "scenarios" / "positive_tilt.toml"
TWIP_FMU = [
    sys.executable,
    "-c",
    "import sys; from twip_fmu.cli.main import main; sys.exit(main(sys.argv[1:]))",
]
LOADERS = [(load_scenario, ScenarioError), (load_closed_loop, ClosedLoopScenarioError)]


def _scenario(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text('title = "t"\nstop_time = 0.01\nstep = 0.001\n' + text)
    return path


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    status = cli.main(argv)
    return status, capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# Outputs are checked before running, written atomically


@pytest.mark.parametrize("command", ["simulate", "run-all", "closed-loop"])
@pytest.mark.parametrize("bad", ["/proc/nope", "file", "file/below"])
def test_an_output_that_cannot_be_written_is_refused_before_running(
    command: str,
    bad: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    (tmp_path / "file").write_text("not a folder")
    out = bad if bad.startswith("/") else str(tmp_path / bad)
    ran: list[object] = []
    # Nothing may run: a run would be lost at the end.
    # The runner's own module: patching the package's re-export would guard nothing.
    monkeypatch.setattr(
        "twip_fmu.simulate.scenario.check.simulate_reference", lambda *a, **k: ran.append(a)
    )
    argv = {
        "simulate": ["simulate", str(POSITIVE_TILT), "--fmu", str(tmp_path / "none.fmu")],
        "run-all": ["run-all", "--fmu", str(tmp_path / "none.fmu")],
        "closed-loop": [
            "closed-loop",
            "--plant",
            str(POSITIVE_TILT),
            "--controller",
            str(POSITIVE_TILT),
        ],
    }[command]
    status, err = _main([*argv, "--out", out], capsys)
    assert status == 2 and not ran
    assert err.count("\n") == 1 and out in err and "Traceback" not in err
    assert "give --out a folder" in err
    assert (tmp_path / "file").read_text() == "not a folder"


def test_an_output_file_that_is_a_folder_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "positive_tilt.png").mkdir()
    status, err = _main(["simulate", str(POSITIVE_TILT), "--out", str(tmp_path)], capsys)
    assert status == 2 and "positive_tilt.png is a folder" in err


def test_a_failure_while_writing_leaves_no_file(
    fmu_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken_plot(*_args: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("twip_fmu.simulate.plots.plot_result", broken_plot)
    path = _scenario(tmp_path, "", "short.toml")
    out = tmp_path / "out"
    with pytest.raises(OSError, match="No space left"):
        scenario.run_scenario(load_scenario(path), fmu=fmu_path, out_dir=out)
    assert _files(out) == []  # neither the CSV written before the plot nor a temporary file


def test_outputs_appear_complete_under_their_names(fmu_path: Path, tmp_path: Path) -> None:
    path = _scenario(tmp_path, "", "short.toml")
    result = scenario.run_scenario(load_scenario(path), fmu=fmu_path, out_dir=tmp_path / "o")
    assert _files(tmp_path / "o") == ["short.csv", "short.json", "short.png"]
    assert result.png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------------
# Ctrl-C


def _interrupt(argv: list[str], tmp_path: Path, marker: str) -> tuple[int, str, list[str]]:
    """Run the command in a child with its own temporary directory, send SIGINT once the FMU is
    unzipped there (and a moment into the run), return status, stderr and what is left."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "MPLBACKEND": "Agg"}
    child = subprocess.Popen(
        [*TWIP_FMU, *argv],
        cwd=tmp_path,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        while not any(p.name.startswith(marker) for p in tmp.iterdir()):
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline, "the FMU was never unzipped"
            time.sleep(0.05)
        time.sleep(1.0)  # into the stepping loop
        assert child.poll() is None, "the run ended before the interrupt"
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return child.returncode, err, _files(tmp)


@pytest.mark.slow
def test_ctrl_c_during_simulate_exits_130_and_cleans_up(fmu_path: Path, tmp_path: Path) -> None:
    long = _scenario(tmp_path, "", "long.toml")
    long.write_text('title = "long"\nstop_time = 1000.0\nstep = 0.001\n')
    status, err, left = _interrupt(
        ["simulate", str(long), "--fmu", str(fmu_path), "--out", str(tmp_path / "out")],
        tmp_path,
        "twip_scenario_",
    )
    assert status == 130, err
    assert err == "twip-fmu: interrupted\n"
    assert left == [] and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_ctrl_c_during_closed_loop_exits_130_and_cleans_up(
    fmu_path: Path, controller_fmu: Path, tmp_path: Path
) -> None:
    long = _scenario(tmp_path, "", "long.toml")
    long.write_text('title = "long"\nstop_time = 1000.0\nstep = 0.001\n[start]\nphi = 0.05\n')
    status, err, left = _interrupt(
        [
            "closed-loop",
            str(long),
            "--plant",
            str(fmu_path),
            "--controller",
            str(controller_fmu),
            "--out",
            str(tmp_path / "out"),
        ],
        tmp_path,
        "twip_cosim_",
    )
    assert status == 130, err
    assert err == "twip-fmu: interrupted\n"
    assert left == [] and not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# Scenario files: hostile contents give a message, in both parsers


@pytest.mark.parametrize(("load", "error"), LOADERS)
@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b'title = "\xff\xfe"\nstop_time = 1.0\nstep = 0.1\n', "not UTF-8 text (byte 9 is 0xff)"),
        (b"a = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
        (b"# " + b"x" * MAX_FILE_BYTES + b"\n", f"larger than {MAX_FILE_BYTES:,} bytes"),
    ],
)
def test_unreadable_scenario_files_are_refused_with_the_reason(
    tmp_path: Path, load: object, error: type[Exception], content: bytes, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(error) as info:
        load(path)  # type: ignore[operator]
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


@pytest.mark.parametrize(("load", "error"), LOADERS)
@pytest.mark.parametrize("name", ["..", ".", ".hidden", "a/b", "", "x" * 101, "a b", "ü"])
def test_a_name_must_be_a_plain_file_name_word(
    tmp_path: Path, load: object, error: type[Exception], name: str
) -> None:
    path = _scenario(tmp_path, f"name = {name!r}\n".replace("'", '"'))
    with pytest.raises(error, match="must be a plain file-name word"):
        load(path)  # type: ignore[operator]


@pytest.mark.parametrize(("load", "_error"), LOADERS)
@given(name=st.from_regex(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,40}", fullmatch=True))
@settings(deadline=None, max_examples=25)
def test_plain_names_are_accepted(
    tmp_path_factory: pytest.TempPathFactory, load: object, _error: object, name: str
) -> None:
    path = _scenario(tmp_path_factory.mktemp("n"), f'name = "{name}"\n')
    assert load(path).name == name  # type: ignore[operator]


@pytest.mark.parametrize(("load", "error"), LOADERS)
@pytest.mark.parametrize(("stop_time", "step"), [(1.0, 1e-300), (1e7, 1e-3), (1e308, 5e-324)])
def test_a_grid_too_long_to_hold_is_refused(
    tmp_path: Path, load: object, error: type[Exception], stop_time: float, step: float
) -> None:
    path = tmp_path / "long.toml"
    path.write_text(f'title = "t"\nstop_time = {stop_time!r}\nstep = {step!r}\n')
    with pytest.raises(error, match=f"at most {MAX_STEPS:,} are allowed"):
        load(path)  # type: ignore[operator]


@given(
    stop_time=st.floats(allow_nan=True, allow_infinity=True),
    step=st.floats(allow_nan=True, allow_infinity=True),
)
@settings(deadline=None, max_examples=200)
def test_grid_steps_is_bounded_or_refused(stop_time: float, step: float) -> None:
    try:
        n = grid_steps(stop_time, step)
    except ValueError as error:
        assert "stop_time" in str(error)
    else:
        assert 1 <= n <= MAX_STEPS


_TOML_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


def _toml(value: object) -> str:
    """``value`` as a TOML inline value (None, which TOML lacks, as an empty table)."""
    if value is None:
        return "{}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(value), repr(value))
    if isinstance(value, int | str):
        return repr(value).replace("'", '"') if isinstance(value, int) else _string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    assert isinstance(value, dict)
    return "{" + ", ".join(f"{_string(k)} = {_toml(v)}" for k, v in value.items()) + "}"


def _string(text: str) -> str:
    return (
        '"'
        + "".join(
            c if c.isalnum() or c in " _.-" else f"\\u{ord(c):04x}"
            for c in text
            if ord(c) < 0xD800 or ord(c) > 0xDFFF
        )
        + '"'
    )


@pytest.mark.parametrize(("load", "error"), LOADERS)
@given(
    key=st.sampled_from(
        [
            "stop_time",
            "step",
            "title",
            "name",
            "start",
            "inputs",
            "plot",
            "summary",
            "controller",
            "references",
            "disturbance",
            "note",
            "parameters",
            "outputs",
            "hypothesis",
        ]
    ),
    value=_TOML_VALUES,
)
@settings(deadline=None, max_examples=60)
def test_any_toml_value_is_accepted_or_refused_with_a_message(
    tmp_path_factory: pytest.TempPathFactory,
    load: object,
    error: type[Exception],
    key: str,
    value: object,
) -> None:
    base = {"title": '"t"', "stop_time": "0.01", "step": "0.001", key: _toml(value)}
    path = tmp_path_factory.mktemp("v") / "s.toml"
    path.write_text("".join(f"{k} = {v}\n" for k, v in base.items()))
    try:
        load(path)  # type: ignore[operator]
    except error as refused:
        assert str(refused).startswith(f"{path}: ")
    except Exception as other:  # the property: no other kind of failure
        from twip_fmu.io.ssv import SsvError

        assert isinstance(other, SsvError | OSError), f"{type(other).__name__}: {other}"


# ---------------------------------------------------------------------------------------------
# Extreme values: a run the FMU cannot compute names the input


def _run_child(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*TWIP_FMU, *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


def test_a_huge_torque_fails_with_a_message_naming_it(fmu_path: Path, tmp_path: Path) -> None:
    path = _scenario(tmp_path, "[inputs]\ntau_L = 1e308\n", "huge.toml")
    done = _run_child(["simulate", str(path), "--fmu", str(fmu_path), "--out", "out"], tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert "[inputs] tau_L = 1e+308" in done.stderr
    assert not (tmp_path / "out").exists() or _files(tmp_path / "out") == []


def test_extreme_values_rank_by_their_variables_scale() -> None:
    ranked = scenario.extreme_values(
        {"[start] m_B": 15.0, "[start] d": 1e6, "[inputs] tau_L": 2.0, "[start] phi": 0.0}
    )
    assert ranked[0] == "[start] d = 1000000.0" and "[start] phi = 0.0" not in ranked


# ---------------------------------------------------------------------------------------------
# Other commands and options


def test_ssv_write_to_an_unwritable_path(capsys: pytest.CaptureFixture[str]) -> None:
    status, err = _main(["ssv-write", "/proc/nope/table1.ssv"], capsys)
    assert status == 2 and "/proc/nope/table1.ssv" in err and err.count("\n") == 1


def test_run_all_needs_a_folder_of_scenarios(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, err = _main(["run-all", "--scenarios", str(POSITIVE_TILT)], capsys)
    assert status == 2 and "not a folder" in err


@pytest.mark.parametrize(
    ("command", "option", "message"),
    [
        (
            "build",
            ["--params", "missing.ssv"],
            "--params missing.ssv: cannot read it (No such file",
        ),
        ("build", ["--params", "."], "--params .: is a folder; give a .ssv file"),
        ("build", ["-o", "existing"], "is a folder; give the path of the FMU file to write"),
        ("build", ["-o", "file/TWIP.fmu"], "is a file, not a folder"),
        ("build", ["-o", "/proc/nope/TWIP.fmu"], "cannot write in /proc"),
        ("build-controller", ["--params", "missing.ssv"], "cannot read it"),
        ("build-controller", ["--params", "."], "is a folder"),
        ("build-controller", ["-o", "."], "is a folder"),
        ("build-controller", ["--json", "/proc/nope/d.json"], "cannot write in /proc"),
    ],
)
def test_build_commands_refuse_bad_files_with_one_line_and_write_nothing(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    command: str,
    option: list[str],
    message: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing").mkdir()
    (tmp_path / "file").write_text("")
    before = _files(tmp_path)
    try:
        status = cli.main([command, "-o", "out.fmu", *option])
    except SystemExit as exit_info:  # ``build`` is build.fmu's main, which exits
        status = exit_info.code
    err = capsys.readouterr().err
    assert status == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err
    assert _files(tmp_path) == before


def test_recovery_limit_refuses_a_grid_it_cannot_hold(
    fmu_path: Path, controller_fmu: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, err = _main(
        [
            "recovery-limit",
            "--plant",
            str(fmu_path),
            "--controller",
            str(controller_fmu),
            "--step",
            "1e-300",
        ],
        capsys,
    )
    assert status == 2 and "--step" in err and "at most 1,000,000" in err

"""The front of ``twip-fmu``: a fast ``--help`` that imports no heavy library, ``--version``,
a description on every command, one vocabulary of options, ``ssv-write --set``, ``examples``,
and ``--show`` refused without a display."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twip_fmu import __version__
from twip_fmu.cli import main as cli
from twip_fmu.io.shipped import examples_dir
from twip_fmu.io.ssv import read_ssv
from twip_fmu.model.variables import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = (
    "numpy",
    "scipy",
    "sympy",
    "matplotlib",
    "fmpy",
    "dask",
    "distributed",
    "pandas",
    "PIL",
    "pythonfmu",
)


def _python(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=env, timeout=60, check=False
    )


@pytest.mark.parametrize("flag", ["--help", "--version"])
def test_help_and_version_import_no_heavy_library(flag: str) -> None:
    done = _python("-X", "importtime", "-m", "twip_fmu.cli", flag)
    assert done.returncode == 0, done.stderr
    imported = {
        line.split("|")[-1].strip().split(".")[0]
        for line in done.stderr.splitlines()
        if line.startswith("import time:")
    }
    assert "twip_fmu" in imported
    assert not imported & set(HEAVY), sorted(imported & set(HEAVY))
    if flag == "--version":
        assert done.stdout.strip() == f"twip-fmu {__version__}"
    else:
        assert all(c.name in done.stdout for c in cli.COMMANDS)


def test_help_wall_time_is_well_under_half_a_second() -> None:
    best = min(_timed(("-m", "twip_fmu.cli", "--help")) for _ in range(3))
    print(f"twip-fmu --help: {best:.3f} s (best of 3, including the interpreter's start)")
    assert best < 0.5


def _timed(args: tuple[str, ...]) -> float:
    start = time.perf_counter()
    assert _python(*args).returncode == 0
    return time.perf_counter() - start


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = cli.build_parser(name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    chosen: argparse.ArgumentParser = sub.choices[name]
    return chosen


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions if a.help != argparse.SUPPRESS for s in a.option_strings}


@pytest.mark.parametrize("command", [c.name for c in cli.COMMANDS])
def test_every_command_has_a_description_and_a_run(command: str) -> None:
    parser = _subparser(command)
    assert parser.description and len(parser.description) > 40
    assert callable(parser.get_default("run"))


@pytest.mark.parametrize(
    ("command", "options"),
    [
        ("build", {"-o", "--out", "--params", "--native"}),
        ("build-controller", {"-o", "--out", "--params"}),
        ("ssp", {"-o", "--out", "--fmu", "--controller", "--params"}),
        ("simulate", {"--fmu", "--params", "--out", "--show", "--report"}),
        ("run-all", {"--fmu", "--params", "--out"}),
        ("closed-loop", {"--fmu", "--controller", "--params", "--out", "--show", "--report"}),
        ("recovery-limit", {"--fmu", "--controller", "--params"}),
        ("sweep", {"--fmu", "--controller", "--params", "--out", "--report"}),
        ("linearize", {"--params", "--out"}),
        ("ssv-write", {"--params", "--set"}),
    ],
)
def test_one_vocabulary_of_options(command: str, options: set[str]) -> None:
    shown = _options(_subparser(command))
    assert options <= shown, options - shown
    assert "--plant" not in shown and "--output" not in shown


@pytest.mark.parametrize("command", ["closed-loop", "recovery-limit"])
def test_plant_is_a_hidden_alias_of_fmu(command: str) -> None:
    args = cli.build_parser(command).parse_args([command, "--plant", "p.fmu"])
    assert args.fmu == Path("p.fmu")


def test_build_native_options_need_native(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert cli.main(["build", "--no-win64", "-o", str(tmp_path / "x.fmu")]) == 2
    assert "--no-win64 is an option of the native FMU; add --native" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_unknown_command_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["simualte"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'simualte'" in capsys.readouterr().err


def test_ssv_write_from_table1_a_base_file_and_set_values(tmp_path: Path) -> None:
    table1 = {v.name: float(v.start) for v in PARAMETERS}
    base = tmp_path / "base.ssv"
    assert cli.main(["ssv-write", str(base), "--set", "m_B=20", "--set", "d=0.3"]) == 0
    assert read_ssv(base) == {**table1, "m_B": 20.0, "d": 0.3}
    derived = tmp_path / "derived.ssv"
    assert (
        cli.main(
            [
                "ssv-write",
                str(derived),
                "--params",
                str(base),
                "--set",
                "phi=0.05",
                "--name",
                "tilted",
            ]
        )
        == 0
    )
    assert read_ssv(derived) == {**table1, "m_B": 20.0, "d": 0.3, "phi": 0.05}
    assert 'name="tilted"' in derived.read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("m_B=-3", "m_B = -3.0 [kg] is out of range"),
        ("mass=3", "give NAME=VALUE with NAME one of m_B"),
        ("tau_L=1", "give NAME=VALUE with NAME one of"),
        ("m_B", "give NAME=VALUE"),
        ("m_B=heavy", "'heavy' is not a number (in kg)"),
    ],
)
def test_ssv_write_refuses_bad_values_and_writes_nothing(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    item: str,
    message: str,
) -> None:
    out = tmp_path / "out.ssv"
    assert cli.main(["ssv-write", str(out), "--set", item]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    # An input is no parameter: the choices offered never include the torques.
    assert "tau_L," not in err
    assert not out.exists()


def test_examples_copies_the_shipped_scenarios(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "ex"
    assert cli.main(["examples", str(target)]) == 0
    shipped = sorted(p.relative_to(examples_dir()) for p in examples_dir().rglob("*.toml"))
    assert shipped and sorted(p.relative_to(target) for p in target.rglob("*.toml")) == shipped
    assert (target / "params" / "table1.ssv").is_file()
    capsys.readouterr()
    assert cli.main(["examples", str(target)]) == 2
    assert "not an empty folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    "environment",
    [
        {"DISPLAY": None, "WAYLAND_DISPLAY": None},
        {"DISPLAY": ":0", "MPLBACKEND": "agg"},
    ],
)
def test_show_without_a_display_is_refused_before_running(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    environment: dict[str, str | None],
) -> None:
    for name, value in environment.items():
        if value is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, value)
    monkeypatch.setattr(sys, "platform", "linux")
    out = tmp_path / "out"
    scenario = examples_dir() / "positive_tilt.toml"
    for argv in (["simulate", str(scenario)], ["closed-loop"]):
        # No FMU is given: a refusal for any other reason would name the missing FMU.
        assert (
            cli.main([*argv, "--fmu", str(tmp_path / "none.fmu"), "--out", str(out), "--show"]) == 2
        )
        err = capsys.readouterr().err
        assert "--show: " in err and ("no display" in err or "'agg'" in err.lower()), err
    assert not out.exists()

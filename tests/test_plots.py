"""The figures: ``[[plot]]`` panels with a chosen x axis and a right axis, the path on the ground,
and the sweep figures' counts and rates of yes/no metrics."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from twip_fmu.io.files import ScenarioError
from twip_fmu.simulate.plots import PANEL_HEIGHT, PATH_HEIGHT, TITLE_HEIGHT, moves_on_ground
from twip_fmu.simulate.scenario import load_scenario, run_scenario
from twip_fmu.sweep.outputs import Bin, SweepResult, plot_sweep, rate_bins
from twip_fmu.sweep.runs import RunRow
from twip_fmu.sweep.spec import load_sweep

ROOT = Path(__file__).resolve().parents[1]
DPI = 110


def _scenario(tmp_path: Path, plot: str, inputs: str = "") -> Path:
    path = tmp_path / "s.toml"
    path.write_text(
        f'title = "t"\nstop_time = 0.3\nstep = 0.01\n[start]\nphi = 0.01\n{inputs}\n{plot}',
        encoding="utf-8",
    )
    return path


def test_a_panel_takes_a_right_axis_and_a_variable_x_axis(tmp_path: Path) -> None:
    s = load_scenario(
        _scenario(
            tmp_path,
            '[[plot]]\nvariables = ["phi"]\nright = ["x", "X"]\n'
            '[[plot]]\nvariables = ["phi_dot"]\nx = "phi"\n',
        )
    )
    over_time, phase = s.plots
    assert (over_time.x, over_time.unit, over_time.right_unit) == ("time", "rad", "m")
    assert phase.x == "phi" and phase.right == ()
    # The x variable and the right axis are recorded, or the figure could not draw them.
    assert {"x", "X", "phi", "phi_dot"} <= set(s.recorded())


@pytest.mark.parametrize(
    ("plot", "named"),
    [
        ('variables = ["phi", "x"]', ["x [m]", "right = [...]"]),
        ('variables = ["phi"]\nright = ["x", "psi"]', ["right", "psi [rad]"]),
        ('variables = ["phi"]\nright = ["phi"]', ["phi on both axes"]),
        ('variables = ["phi"]\nx = "speed"', ["'speed'", '"time"', "phi_dot"]),
    ],
)
def test_a_panel_mixing_units_or_naming_no_variable_is_refused(
    tmp_path: Path, plot: str, named: list[str]
) -> None:
    with pytest.raises(ScenarioError) as error:
        load_scenario(_scenario(tmp_path, f"[[plot]]\n{plot}\n"))
    for text in named:
        assert text in str(error.value)


def test_moves_on_ground() -> None:
    table = np.zeros(3, dtype=[("time", float), ("X", float), ("Y", float)])
    assert not moves_on_ground(table)
    table["Y"][2] = 1e-9
    assert moves_on_ground(table)
    assert not moves_on_ground(np.zeros(3, dtype=[("time", float), ("x", float)]))


def _png_height(path: Path) -> int:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[20:24], "big")


def test_the_figure_adds_the_path_only_when_the_robot_moves(fmu_path: Path, tmp_path: Path) -> None:
    plots = (
        '[[plot]]\nvariables = ["phi"]\nright = ["x"]\n'
        '[[plot]]\nvariables = ["phi_dot"]\nx = "phi"\n'
    )
    moving = load_scenario(_scenario(tmp_path, plots))
    r = run_scenario(moving, fmu_path, tmp_path / "moving")
    assert moves_on_ground(r.result)
    expected = TITLE_HEIGHT + 2 * PANEL_HEIGHT + PATH_HEIGHT
    assert _png_height(r.png) == pytest.approx(expected * DPI, abs=2)

    still = tmp_path / "still"
    still.mkdir()
    path = still / "rest.toml"
    path.write_text(
        'title = "at rest"\nstop_time = 0.1\nstep = 0.01\n[[plot]]\nvariables = ["phi"]\n',
        encoding="utf-8",
    )
    r = run_scenario(load_scenario(path), fmu_path, still)
    assert not moves_on_ground(r.result)
    assert _png_height(r.png) == pytest.approx((TITLE_HEIGHT + PANEL_HEIGHT) * DPI, abs=2)


def test_rate_bins_count_every_run_once() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(0.0, 1.0, 200)
    yes = x < 0.5
    bins = rate_bins(x, yes, 8)
    assert len(bins) == 8
    assert sum(b.n for b in bins) == 200 and sum(b.yes for b in bins) == int(yes.sum())
    assert all(b.n == 25 for b in bins)  # quantile bins: equal counts
    assert bins[0].rate == 1.0 and bins[-1].rate == 0.0
    assert all(a.high <= b.low for a, b in itertools.pairwise(bins))
    # A discrete variable: equal values stay together.
    discrete = rate_bins(np.repeat([1.0, 2.0], 10), np.arange(20) % 2 == 0, 5)
    assert [(b.low, b.high, b.n) for b in discrete] == [(1.0, 1.0, 10), (2.0, 2.0, 10)]


def test_wilson_interval() -> None:
    z = 1.96
    # At 0/n the upper bound is z^2 / (n + z^2), at n/n the lower one n / (n + z^2).
    low, high = Bin(0.0, 1.0, 0.5, 0, 20).interval(z)
    assert low == 0.0 and high == pytest.approx(z * z / (20 + z * z))
    low, high = Bin(0.0, 1.0, 0.5, 20, 20).interval(z)
    assert high == 1.0 and low == pytest.approx(20 / (20 + z * z))
    # Symmetric about 1/2 at half, and narrower with more runs.
    low, high = Bin(0.0, 1.0, 0.5, 50, 100).interval(z)
    assert low + high == pytest.approx(1.0)
    assert (
        high - low
        < Bin(0.0, 1.0, 0.5, 5, 10).interval(z)[1] - Bin(0.0, 1.0, 0.5, 5, 10).interval(z)[0]
    )


def _fake_result(spec: str, failed: int = 5) -> SweepResult:
    """A sweep's rows without running it: recovered below a lean of 0.5 rad."""
    sweep = load_sweep(ROOT / "scenarios" / "sweeps" / f"{spec}.toml")
    rows = []
    for run, case in enumerate(sweep.cases()):
        values = dict(case.values)
        recovered = float(values["phi"] < 0.5)
        metrics = {
            "recovered": recovered,
            "fallen": 1.0 - recovered,
            "settling_time": 2.0 + values["phi"] if recovered else math.nan,
        }
        metrics = {m: metrics.get(m, 1.0) for m in sweep.metrics}
        if run == failed:
            rows.append(RunRow(run, values, {}, "error", "the FMU refused"))
        else:
            rows.append(RunRow(run, values, metrics, "ok"))
    return SweepResult(sweep, tuple(rows), 1.0, 1, "this process")


def test_yes_no_metrics_are_counted_in_the_summary() -> None:
    result = _fake_result("recovery_torque_grid")
    ok = [r for r in result.rows if r.status == "ok"]
    yes = sum(1 for r in ok if r.metrics["recovered"] == 1.0)
    lines = result.summary().splitlines()
    expected = f"  recovered: {yes}/{len(ok)} recovered ({100 * yes / len(ok):.0f} %)"
    assert expected in lines
    assert any(line.startswith(f"  fallen: {len(ok) - yes}/{len(ok)} fallen") for line in lines)
    settling = next(line for line in lines if line.startswith("  settling_time:"))
    assert f"did not settle in {len(ok) - yes} ok runs" in settling
    assert not any("median" in line for line in lines if line.startswith("  recovered"))


@pytest.mark.parametrize("spec", ["recovery_torque_grid", "recovery_monte_carlo"])
def test_sweep_figures_are_drawn(spec: str, tmp_path: Path) -> None:
    target = tmp_path / f"{spec}.png"
    plot_sweep(_fake_result(spec), target)
    assert _png_height(target) > 300

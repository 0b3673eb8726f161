"""A sweep's results: the table (CSV, Parquet), the figure and the summary."""

from __future__ import annotations

import csv
import importlib.util
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.io.files import (
    OutputError,
    atomic_outputs,
    check_outputs,
)
from twip_fmu.model.variables import BY_NAME, Variable
from twip_fmu.simulate.closed_loop import (
    ClosedLoopScenario,
)
from twip_fmu.simulate.scenario import (
    DEFAULT_OUT,
)
from twip_fmu.sweep.base import CONTROLLER_SWEEPABLE
from twip_fmu.sweep.metrics import METRICS, Metric
from twip_fmu.sweep.runs import RunRow
from twip_fmu.sweep.spec import Sweep


@dataclass(frozen=True)
class SweepResult:
    """Every run's row, and how the sweep ran."""

    sweep: Sweep
    rows: tuple[RunRow, ...]  # in run order
    elapsed: float  # [s] from the first submission to the last result
    workers: int  # worker processes (1 for run_serial)
    where: str  # "local cluster", the scheduler address, or "this process"
    #: False for the runs that finished before the sweep was interrupted (Ctrl-C).
    complete: bool = True

    @property
    def columns(self) -> tuple[str, ...]:
        return ("run", *self.sweep.swept, *self.sweep.metrics, "status", "error")

    def column(self, name: str) -> np.ndarray:
        """A metric or swept value per run as floats; NaN for a failed run."""
        if name in self.sweep.swept:
            return np.array([r.values[name] for r in self.rows])
        return np.array([r.metrics.get(name, math.nan) for r in self.rows])

    def failed(self) -> tuple[RunRow, ...]:
        return tuple(r for r in self.rows if r.status != "ok")

    def summary(self) -> str:
        return "\n".join(_summary_lines(self))


# ---------------------------------------------------------------------------------------------
# Results: table, plot, summary


@dataclass(frozen=True)
class Written:
    files: Mapping[str, Path]  # format -> file: "CSV", "Parquet", "PNG"
    skipped: Mapping[str, str]  # format -> why it was not written

    def describe(self) -> str:
        lines = [f"  wrote {fmt}: {path}" for fmt, path in self.files.items()]
        lines += [f"  no {fmt}: {why}" for fmt, why in self.skipped.items()]
        return "\n".join(lines)


def _described(name: str) -> Metric | Variable | None:
    """What a column is: a metric, a variable of the plant or a setting of the controller."""
    return METRICS.get(name) or BY_NAME.get(name) or CONTROLLER_SWEEPABLE.get(name)


def _unit_of(name: str) -> str:
    described = _described(name)
    return (described.unit or "") if described is not None else ""


def _cell(value: float) -> str:
    return "" if math.isnan(value) else repr(value)


def write_csv(result: SweepResult, path: Path) -> None:
    """One row per run; an empty cell is no value (a failed run, or NaN: no fall)."""
    sweep = result.sweep
    with path.open("w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file)
        writer.writerow(result.columns)
        for r in result.rows:
            writer.writerow(
                [
                    r.run,
                    *(_cell(r.values[n]) for n in sweep.swept),
                    *(_cell(r.metrics.get(m, math.nan)) for m in sweep.metrics),
                    r.status,
                    r.error,
                ]
            )


def write_parquet(result: SweepResult, path: Path) -> None:
    """The CSV's table with typed columns (null for no value) and each column's unit."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    def floats(values: np.ndarray) -> Any:
        return pa.array([None if math.isnan(v) else float(v) for v in values], pa.float64())

    def meta(name: str) -> dict[str, str]:
        described = _described(name)
        return {
            "unit": _unit_of(name),
            "description": described.description if described is not None else "",
        }

    fields_ = [pa.field("run", pa.int64())]
    arrays = [pa.array([r.run for r in result.rows], pa.int64())]
    for name in (*result.sweep.swept, *result.sweep.metrics):
        fields_.append(pa.field(name, pa.float64(), metadata=meta(name)))
        arrays.append(floats(result.column(name)))
    fields_ += [pa.field("status", pa.string()), pa.field("error", pa.string())]
    arrays += [pa.array([r.status for r in result.rows]), pa.array([r.error for r in result.rows])]
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields_)), path)


def output_paths(
    name: str, out_dir: str | Path = DEFAULT_OUT, *, complete: bool = True
) -> dict[str, Path]:
    """Format -> file of the outputs of the sweep ``name``: ``<out_dir>/<name>.csv``,
    ``.parquet`` and ``.png``; ``<name>.partial.*`` for an interrupted sweep, so that its table
    never replaces a complete one."""
    stem = name if complete else f"{name}.partial"
    out_dir = Path(out_dir)
    return {
        fmt: out_dir / f"{stem}.{ext}"
        for fmt, ext in (("CSV", "csv"), ("Parquet", "parquet"), ("PNG", "png"))
    }


def check_output_paths(name: str, out_dir: str | Path = DEFAULT_OUT) -> None:
    """Raise ``scenario.OutputError`` naming the folder or file if the outputs of the sweep
    ``name`` (complete or partial) could not be written: checked before anything runs."""
    check_outputs(out_dir, [name, f"{name}.partial"])
    for complete in (True, False):
        for target in output_paths(name, out_dir, complete=complete).values():
            if target.is_dir():
                raise OutputError(
                    f"output file {target} is a folder; remove it or choose another --out"
                )


def write_outputs(result: SweepResult, out_dir: str | Path = DEFAULT_OUT) -> Written:
    """``<out_dir>/<name>.csv``, ``.parquet`` if pyarrow is installed, and ``.png``
    (``<name>.partial.*`` if the sweep was interrupted). Each is written under a temporary name
    and all are renamed together at the end: an error or a Ctrl-C leaves none half-written."""
    paths = output_paths(result.sweep.name, out_dir, complete=result.complete)
    skipped: dict[str, str] = {}
    # Parquet is an optional format, not an optional dependency of the code: it is decided by
    # looking, and the output says which formats were written.
    if importlib.util.find_spec("pyarrow") is None:
        skipped["Parquet"] = "pyarrow is not installed (pip install pyarrow)"
        del paths["Parquet"]
    writers = {"CSV": write_csv, "Parquet": write_parquet, "PNG": plot_sweep}
    with atomic_outputs(*paths.values()) as temporaries:
        for fmt, temporary in zip(paths, temporaries, strict=True):
            writers[fmt](result, temporary)
    return Written(paths, skipped)


def _label(name: str) -> str:
    unit = _unit_of(name)
    return f"{name} [{unit}]" if unit else name


def plot_sweep(result: SweepResult, path: Path, metric: str | None = None) -> None:
    """A line over one grid variable, a heat map over two, else (Monte Carlo, or more grid
    variables) the metric against each swept variable (one panel each) and its histogram, and
    the rate of the sweep's first yes/no metric against each swept variable. Failed runs are
    marked; a yes/no metric is drawn as yes and no, and counted."""
    from matplotlib.figure import Figure

    sweep = result.sweep
    metric = metric or sweep.plot_metric or sweep.metrics[0]
    values = result.column(metric)
    ok = np.array([r.status == "ok" for r in result.rows])
    if len(sweep.grid) == 1 and not sweep.random:
        fig = Figure(figsize=(7.0, 4.2), layout="constrained")
        _line(fig.subplots(), result, metric, values, ok)
    elif len(sweep.grid) == 2 and not sweep.random:
        fig = Figure(figsize=(8.0, 5.8), layout="constrained")
        _heat_map(fig, result, metric, values, ok)
    else:
        _many(fig := Figure(layout="constrained"), result, metric, values, ok)
    errors = int(np.count_nonzero(~ok))
    note = f", {errors} failed" if errors else ""
    if not result.complete:
        note += f" (interrupted: {len(result.rows)} of {len(sweep.cases())} runs finished)"
    counts = "; ".join(_count(result, m) for m in sweep.metrics if METRICS[m].yes_no)
    fig.suptitle(
        f"{sweep.title}\n{len(result.rows)} runs{note}" + (f": {counts}" if counts else ""),
        fontsize="medium",
    )
    # The format is given: the file may be a temporary name without the .png suffix.
    fig.savefig(path, dpi=110, format="png")


def _count(result: SweepResult, metric: str) -> str:
    """ "34/56 recovered (61 %)": the yes of a yes/no metric among the runs with a value."""
    values = result.column(metric)
    ok = np.array([r.status == "ok" for r in result.rows]) & np.isfinite(values)
    yes, n = int(np.count_nonzero(values[ok] == 1.0)), int(np.count_nonzero(ok))
    share = f" ({100 * yes / n:.0f} %)" if n else ""
    return f"{yes}/{n} {metric}{share}"


def _many(fig: Any, result: SweepResult, metric: str, values: np.ndarray, ok: np.ndarray) -> None:
    """The metric against each swept variable and its histogram (a yes/no metric: neither, its
    rate says it), then the rate of the first yes/no metric against each swept variable."""
    sweep = result.sweep
    names = sweep.swept
    rated = next((m for m in (metric, *sweep.metrics) if METRICS[m].yes_no), None)
    spread = [] if METRICS[metric].yes_no else [*names, None]
    rates = list(names) if rated is not None else []
    columns = (
        2
        if len(spread) == 4 or (not spread and len(rates) == 4)
        else min(max(len(spread), len(rates)), 3)
    )
    rows_spread, rows_rate = math.ceil(len(spread) / columns), math.ceil(len(rates) / columns)
    fig.set_size_inches(4.2 * columns, 3.4 * (rows_spread + rows_rate))
    axes = fig.subplots(rows_spread + rows_rate, columns, squeeze=False)
    top, bottom = axes[:rows_spread].ravel(), axes[rows_spread:].ravel()
    for ax, name in zip(top, spread):
        if name is None:
            _histogram(ax, metric, values, ok)
        else:
            _scatter(ax, result, name, metric, values, ok)
    for ax, name in zip(bottom, rates):
        assert rated is not None
        _rate(ax, result, name, rated, ok)
    for ax in (*top[len(spread) :], *bottom[len(rates) :]):
        ax.set_visible(False)


def _line(ax: Any, result: SweepResult, metric: str, values: np.ndarray, ok: np.ndarray) -> None:
    (name,) = result.sweep.grid
    x = result.column(name)
    order = np.argsort(x)
    ax.plot(x[order], values[order], "o-", label=metric)
    _mark_failed(ax, x, values, ok, METRICS[metric].missing)
    if METRICS[metric].yes_no:
        ax.set_yticks([0.0, 1.0], [METRICS[metric].verdict(False), METRICS[metric].verdict(True)])
        ax.set_ylim(-0.15, 1.15)
    ax.set_xlabel(_label(name))
    ax.set_ylabel(_label(metric))
    ax.grid(True, alpha=0.3)


def _mark_failed(ax: Any, x: np.ndarray, values: np.ndarray, ok: np.ndarray, missing: str) -> None:
    """Runs without a point: failed ones as red crosses on the bottom edge, ok ones whose metric
    does not apply (``missing``: "no fall") as grey ticks on the top edge."""
    edge = ax.get_xaxis_transform()  # x in data, y in axes units
    failed, none = x[~ok], x[ok & np.isnan(values)]
    marks = (
        (failed, 0.0, f"failed run ({len(failed)})", {"marker": "x", "color": "tab:red"}),
        (
            none,
            1.0,
            f"{missing} ({len(none)} runs)",
            {"marker": "|", "color": "grey", "markersize": 10},
        ),
    )
    for at, edge_y, label, style in marks:
        if len(at):
            ax.plot(
                at,
                np.full_like(at, edge_y),
                linestyle="none",
                transform=edge,
                clip_on=False,
                label=label,
                **style,
            )
    if len(failed) or len(none):
        ax.legend(fontsize="x-small")


def _heat_map(
    fig: Any, result: SweepResult, metric: str, values: np.ndarray, ok: np.ndarray
) -> None:
    """Cells of even width, whatever the grid's spacing (the ticks name the values); grey: an
    ok run without a value (what that means for the metric is in the legend); hatched: a failed
    run. A yes/no metric has two colours, one per answer."""
    import matplotlib as mpl
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    described = METRICS[metric]
    x_name, y_name = result.sweep.grid
    xs = np.array(sorted(result.sweep.grid[x_name]))
    ys = np.array(sorted(result.sweep.grid[y_name]))
    grid = np.full((len(ys), len(xs)), np.nan)
    failed = np.zeros_like(grid, dtype=bool)
    x_index = {v: i for i, v in enumerate(xs)}
    y_index = {v: i for i, v in enumerate(ys)}
    for row, value, good in zip(result.rows, values, ok):
        i, j = y_index[row.values[y_name]], x_index[row.values[x_name]]
        grid[i, j] = value
        failed[i, j] = not good
    ax = fig.subplots()
    handles = []
    if described.yes_no:
        colours = ("tab:red", "tab:green") if metric != "fallen" else ("tab:green", "tab:red")
        cmap = ListedColormap(colours).with_extremes(bad="lightgrey")
        mesh = ax.pcolormesh(np.ma.masked_invalid(grid), cmap=cmap, vmin=0.0, vmax=1.0)
        handles += [
            Patch(color=colours[1], label=described.verdict(True)),
            Patch(color=colours[0], label=described.verdict(False)),
        ]
    else:
        cmap = mpl.colormaps["viridis"].with_extremes(bad="lightgrey")
        mesh = ax.pcolormesh(np.ma.masked_invalid(grid), cmap=cmap)
        fig.colorbar(mesh, ax=ax, label=_label(metric))
    none = ~failed & np.isnan(grid)
    if np.any(none):
        handles.append(
            Patch(
                facecolor="lightgrey", label=f"grey: {described.missing} ({int(none.sum())} cells)"
            )
        )
    if np.any(failed):
        # Hatched over the grey: a failed run is not a metric that does not apply.
        ax.pcolor(
            np.ma.masked_where(~failed, np.ones_like(grid)),
            hatch="xxx",
            facecolor="none",
            edgecolor="tab:red",
            linewidth=0.0,
        )
        handles.append(
            Patch(
                facecolor="lightgrey",
                edgecolor="tab:red",
                hatch="xxx",
                label=f"failed run ({int(failed.sum())})",
            )
        )
    if grid.size <= 150:
        # Few cells: the values themselves, and why a cell has none.
        finite = grid[np.isfinite(grid)]
        middle = (finite.min() + finite.max()) / 2 if len(finite) else 0.0
        for i, j in itertools.product(range(len(ys)), range(len(xs))):
            v = grid[i, j]
            if failed[i, j]:
                text = "failed"
            elif math.isnan(v):
                text = described.missing
            elif described.yes_no:
                text = "yes" if v == 1.0 else "no"
            else:
                text = f"{v:.3g}"
            dark = not described.yes_no and not math.isnan(v) and v < middle
            ax.text(
                j + 0.5,
                i + 0.5,
                text,
                ha="center",
                va="center",
                fontsize="x-small",
                color="white" if dark else "black",
            )
    ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:g}" for v in xs])
    ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:g}" for v in ys])
    ax.set_xlabel(_label(x_name) + " (cells evenly spaced; ticks: the values)")
    ax.set_ylabel(_label(y_name))
    ax.set_title(_label(metric), fontsize="small")
    if handles:
        ax.legend(
            handles=handles,
            fontsize="x-small",
            loc="upper center",
            bbox_to_anchor=(0.5, -0.12),
            ncol=len(handles),
            frameon=False,
        )


def _scatter(
    ax: Any, result: SweepResult, name: str, metric: str, values: np.ndarray, ok: np.ndarray
) -> None:
    x = result.column(name)
    ax.plot(x[ok], values[ok], ".", alpha=0.6, markersize=4)
    _mark_failed(ax, x, values, ok, METRICS[metric].missing)
    ax.set_xlabel(_label(name))
    ax.set_ylabel(_label(metric))
    ax.grid(True, alpha=0.3)


def _histogram(ax: Any, metric: str, values: np.ndarray, ok: np.ndarray) -> None:
    finite = values[ok & np.isfinite(values)]
    if len(finite):
        ax.hist(finite, bins=min(40, max(5, len(finite) // 10)))
    none = int(np.count_nonzero(ok & ~np.isfinite(values)))
    ax.set_xlabel(_label(metric))
    ax.set_ylabel("runs")
    if none:
        ax.set_title(f"not drawn: {none} ok runs ({METRICS[metric].missing})", fontsize="small")
    ax.grid(True, alpha=0.3)


@dataclass(frozen=True)
class Bin:
    """The runs whose swept value lies in ``[low, high]``, and how many of them said yes."""

    low: float
    high: float
    centre: float  # the median swept value of the bin's runs
    yes: int
    n: int

    @property
    def rate(self) -> float:
        return self.yes / self.n

    def interval(self, z: float = 1.96) -> tuple[float, float]:
        """Wilson's score interval of the rate (95 % for ``z = 1.96``): it stays inside [0, 1]
        and is not empty at 0/n or n/n, where the normal approximation collapses."""
        n, p = self.n, self.rate
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        return max(0.0, centre - half), min(1.0, centre + half)


def rate_bins(x: np.ndarray, yes: np.ndarray, bins: int) -> list[Bin]:
    """``yes`` (booleans) per quantile bin of ``x``: about as many runs in each of ``bins``
    bins; equal values stay in one bin, so a discrete ``x`` may give fewer."""
    if len(x) == 0:
        return []
    distinct = np.unique(x)
    if len(distinct) <= bins:
        # A grid variable: one bin per value.
        index = np.searchsorted(distinct, x)
        count = len(distinct)
    else:
        edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, bins + 1)))
        # Bin k holds edges[k] <= x < edges[k+1]; the largest value belongs to the last bin.
        index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
        count = len(edges) - 1
    out = []
    for k in range(count):
        members = index == k
        if not np.any(members):
            continue
        out.append(
            Bin(
                float(x[members].min()),
                float(x[members].max()),
                float(np.median(x[members])),
                int(np.count_nonzero(yes[members])),
                int(np.count_nonzero(members)),
            )
        )
    return out


def _rate(ax: Any, result: SweepResult, name: str, metric: str, ok: np.ndarray) -> None:
    """The share of yes of ``metric`` per quantile bin of ``name``, with its 95 % interval and
    the runs per bin; failed runs and runs without a value are left out (and counted)."""
    x, values = result.column(name), result.column(metric)
    counted = ok & np.isfinite(values)
    bins = rate_bins(x[counted], values[counted] == 1.0, min(10, max(2, int(counted.sum()) // 20)))
    for b in bins:
        low, high = b.interval()
        ax.plot([b.low, b.high], [b.rate, b.rate], color="tab:blue", linewidth=2.0)
        ax.plot([b.centre, b.centre], [low, high], color="tab:blue", linewidth=0.9)
        ax.text(b.centre, high + 0.02, f"n={b.n}", ha="center", va="bottom", fontsize="xx-small")
    ax.plot([], [], color="tab:blue", linewidth=2.0, label=f"share {metric} in the bin")
    ax.plot([], [], color="tab:blue", linewidth=0.9, label="95 % interval (Wilson)")
    left_out = int(np.count_nonzero(~counted))
    if left_out:
        runs = "runs" if left_out > 1 else "run"
        ax.plot([], [], " ", label=f"not counted: {left_out} {runs} (failed or no value)")
    ax.set_ylim(-0.02, 1.12)
    ax.set_xlabel(_label(name) + ", quantile bins")
    ax.set_ylabel(f"share {metric}")
    ax.yaxis.set_major_formatter(lambda v, _pos: f"{100 * v:.0f} %")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="xx-small", loc="lower left")


def _format(name: str, value: float) -> str:
    unit = _unit_of(name)
    return f"{value:.6g}" + (f" {unit}" if unit else "")


def _summary_lines(result: SweepResult) -> list[str]:
    sweep = result.sweep
    n, failed = len(result.rows), result.failed()
    rate = n / result.elapsed if result.elapsed > 0 else math.inf
    workers = f"{result.workers} worker{'s' if result.workers != 1 else ''}"
    lines = [
        f"{sweep.name}: {sweep.title}"
        + ("" if result.complete else f" (interrupted: {n} of {len(sweep.cases())} runs)"),
        f"  {n} runs of {sweep.scenario.name} on {workers} ({result.where}) in "
        f"{result.elapsed:.2f} s ({rate:.1f} runs/s): {n - len(failed)} ok, {len(failed)} failed",
    ]
    if isinstance(sweep.scenario, ClosedLoopScenario):
        s = sweep.scenario
        robot = "the nominal robot" if sweep.design == "nominal" else "each run's robot"
        limit = (
            "tau_max swept"
            if "tau_max" in sweep.swept
            else f"tau_max = {sweep.start.get('tau_max', s.tau_max):g} N.m"
        )
        lines.append(f"  controller: LQR ({s.mode} tracking, {limit}), designed for {robot}")

    def at(row: RunRow) -> str:
        return f"run {row.run}: " + ", ".join(f"{k} = {v:.6g}" for k, v in row.values.items())

    ok = np.array([r.status == "ok" for r in result.rows])
    for metric in sweep.metrics:
        values = result.column(metric)
        good = ok & np.isfinite(values)
        described = METRICS[metric]
        none = int(np.count_nonzero(ok & ~np.isfinite(values)))
        also = f"; {described.missing} in {none} ok runs" if none else ""
        if not np.any(good):
            lines.append(
                f"  {metric}: no value in any of the {np.count_nonzero(ok)} ok runs"
                + (f" ({described.missing})" if none else "")
            )
            continue
        if described.yes_no:
            lines.append(f"  {metric}: {_count(result, metric)}{also}")
            continue
        masked = np.where(good, values, np.nan)
        low, high = int(np.nanargmin(masked)), int(np.nanargmax(masked))
        spread = (
            f"min {_format(metric, values[low])} ({at(result.rows[low])}), median "
            f"{_format(metric, float(np.median(values[good])))}, mean "
            f"{_format(metric, float(np.mean(values[good])))}, max "
            f"{_format(metric, values[high])} ({at(result.rows[high])})"
        )
        if values[low] == values[high]:
            spread = f"{_format(metric, values[low])} in every run with a value"
        lines.append(f"  {metric}: {spread}{also}")
    for r in failed[:5]:
        lines.append(f"  failed: {at(r)}: {r.error}")
    if len(failed) > 5:
        lines.append(f"  ... and {len(failed) - 5} more failed runs (status = error in the table)")
    return lines

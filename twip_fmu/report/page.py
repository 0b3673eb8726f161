"""One self-contained HTML page over an output folder: ``twip-fmu report OUT [-o FILE]``.

:func:`build_report` reads every CSV under the folder (and its subfolders one level down, as
``make run`` writes them: ``out/``, ``out/closed_loop/``, ``out/sweeps/``) and writes
``<folder>/index.html``. A CSV is recognised by its header, not by its folder:

* a **scenario result** (fmpy's columns: ``time``, the states, ``fallen``...),
* a **closed-loop result** (``twip_fmu.simulate.cosim.COLUMNS``: with ``x_ref`` and ``d_tau_L``),
* a **sweep table** (one row per run: ``run`` ... ``status``, ``error``).

For each result the page shows a summary computed from the CSV (fall, peaks, final values,
settling for a closed loop), the text summary the run printed if ``<name>.summary.txt`` is beside
the CSV, its figure (``<name>.png``), its animation (``<name>.gif``, or a still drawn by
``twip_fmu.report.animate`` when there is none), interactive charts (drag across a time chart to
zoom,
double-click to zoom out, hover for values; the charts of one result zoom together), the
parameters of the scenario file of the same name, the paper's reported values where the scenario
names them, and links to the files. A sweep shows its run counts, yes/no metrics as counts
("34/56 recovered") and its figure.

Everything the page shows is inside it (images as ``data:`` URIs, the script inline): it opens
with no network and no other file; only the links to the CSVs point beside it.
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twip_fmu.report.animate import AnimationError
from twip_fmu.report.assets import _PAGE, _SCRIPT, _STYLE
from twip_fmu.report.command import add_out_file, command_main, fail, wrote
from twip_fmu.report.entries import (
    CHART_POINTS,
    Entry,
    Kind,
    classify,
    describe_sweep,
    describe_time_series,
    find_results,
)

PROG = "twip-fmu report"
DEFAULT_NAME = "index.html"

#: The page's public names, those of ``entries`` (what a result says) included: callers import
#: them from here.
__all__ = [
    "CHART_POINTS",
    "DEFAULT_NAME",
    "Entry",
    "Kind",
    "Report",
    "ReportError",
    "add_arguments",
    "build_report",
    "classify",
    "describe_sweep",
    "describe_time_series",
    "find_results",
    "main",
    "run",
]


class ReportError(ValueError):
    """A folder that cannot be reported on; the message names it."""


# ---------------------------------------------------------------------------------------------
# The page


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _still(entry: Entry, scratch: Path) -> Path | None:
    """A still of the result's last row, drawn for a result that has no animation."""
    from twip_fmu.report.animate import animate

    target = scratch / f"{entry.kind}-{entry.name}.png"
    try:
        animate(entry.csv, target)
    except AnimationError:
        return None
    return target


def _table(rows: Sequence[Sequence[str]], head: Sequence[str]) -> str:
    cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows
    )
    return f"<table><thead><tr>{cells}</tr></thead><tbody>{body}</tbody></table>"


def _section(entry: Entry, index: Path, scratch: Path) -> str:
    e = html.escape
    anchor = f"{entry.kind}-{entry.name}"
    kind = {"scenario": "scenario", "closed_loop": "closed loop", "sweep": "sweep"}[entry.kind]
    parts = [
        f'<section id="{e(anchor)}" class="result" data-kind="{entry.kind}">',
        f"<h2>{e(entry.name)} <small>{kind}</small></h2>",
    ]
    if entry.title:
        parts.append(f'<p class="title">{e(entry.title)}</p>')
    parts.append(
        "<dl>" + "".join(f"<dt>{e(k)}</dt><dd>{e(v)}</dd>" for k, v in entry.facts) + "</dl>"
    )
    figures = []
    gif = entry.csv.with_suffix(".gif")
    if entry.kind != "sweep":
        if gif.is_file():
            figures.append(
                f'<figure class="animation"><img alt="animation of {e(entry.name)}" '
                f'src="{_data_uri(gif, "image/gif")}"><figcaption>animation: side view and path '
                f"from above (a speed other than real time is on its frames)</figcaption></figure>"
            )
        elif (still := _still(entry, scratch)) is not None:
            figures.append(
                f'<figure class="animation still"><img alt="last frame of {e(entry.name)}" '
                f'src="{_data_uri(still, "image/png")}"><figcaption>the last row; animate it with '
                f"<code>twip-fmu animate {e(entry.csv.name)} -o {e(gif.name)}</code>"
                f"</figcaption></figure>"
            )
    png = entry.csv.with_suffix(".png")
    if png.is_file():
        figures.append(
            f'<figure class="plot"><a href="{e(_relative(png, index))}"><img alt="figure of '
            f'{e(entry.name)}" src="{_data_uri(png, "image/png")}"></a><figcaption>the run\'s '
            "figure (click for the file)</figcaption></figure>"
        )
    parts.append('<div class="figures">' + "".join(figures) + "</div>")
    if entry.charts:
        buttons = '<button class="reset">zoom out</button>'
        if entry.fall_time is not None:
            at = f"{entry.fall_time:g}"
            buttons += f'<button class="fall" data-t="{at}">zoom on the fall</button>'
        charts = "".join(
            f'<div class="chart" data-spec="{e(json.dumps(c, separators=(",", ":")))}"></div>'
            for c in entry.charts
        )
        parts.append(
            f'<div class="charts" data-group="g-{e(anchor)}"><p class="hint">Drag across '
            f"a time chart to zoom, double-click to zoom out, hover for values. "
            f"{buttons}</p>{charts}</div>"
        )
    if entry.printed:
        parts.append(
            f"<details open><summary>summary printed by the run</summary>"
            f"<pre>{e(entry.printed)}</pre></details>"
        )
    if entry.paper:
        parts.append("<h3>The paper</h3>" + _table(entry.paper, ("what", "paper", "here", "")))
    if entry.parameters:
        parts.append(
            "<details><summary>parameters (from the scenario file of this name)"
            "</summary>" + _table(entry.parameters, ("name", "value", "source")) + "</details>"
        )
    links = [entry.csv] + [p for p in (png, gif, entry.csv.with_suffix(".parquet")) if p.is_file()]
    parts.append(
        '<p class="files">files: '
        + ", ".join(f'<a href="{e(_relative(p, index))}">{e(p.name)}</a>' for p in links)
        + "</p>"
    )
    parts.append("</section>")
    return "\n".join(parts)


def _relative(path: Path, index: Path) -> str:
    return (
        path.resolve().relative_to(index.parent.resolve()).as_posix()
        if path.resolve().is_relative_to(index.parent.resolve())
        else path.resolve().as_uri()
    )


def _scenarios(scenario_dir: Path, closed_loop_dir: Path) -> dict[tuple[str, str], Any]:
    from twip_fmu.io.files import ScenarioError
    from twip_fmu.simulate.closed_loop import ClosedLoopScenarioError, load_closed_loop
    from twip_fmu.simulate.scenario import load_scenario

    found: dict[tuple[str, str], Any] = {}
    # A file that does not load is left out: the page then shows the CSV without parameters.
    for folder, kind, load, error in (
        (scenario_dir, "scenario", load_scenario, ScenarioError),
        (closed_loop_dir, "closed_loop", load_closed_loop, ClosedLoopScenarioError),
    ):
        for path in sorted(folder.glob("*.toml")):
            try:
                s = load(path)
            except (error, OSError, ValueError):
                continue
            found[(kind, s.name)] = s
    return found


@dataclass(frozen=True)
class Report:
    """What :func:`build_report` wrote."""

    path: Path
    results: int
    size: int


def build_report(
    folder: str | Path,
    target: str | Path | None = None,
    *,
    scenario_dir: Path | None = None,
    closed_loop_dir: Path | None = None,
) -> Report:
    """Write the page over ``folder`` to ``target`` (default ``<folder>/index.html``).

    Scenario files are looked up by name in ``scenario_dir`` and ``closed_loop_dir`` (default:
    the shipped ``scenarios/`` and ``scenarios/closed_loop/``).
    """
    import tempfile

    from twip_fmu import __version__
    from twip_fmu.simulate.closed_loop import CLOSED_LOOP_DIR
    from twip_fmu.simulate.scenario import SCENARIO_DIR

    folder = Path(folder)
    if not folder.is_dir():
        raise ReportError(
            f"{folder}: no such folder (run `make run` or `twip-fmu simulate "
            "... --out FOLDER` first)"
        )
    index = Path(target) if target is not None else folder / DEFAULT_NAME
    entries = find_results(folder)
    if not entries:
        raise ReportError(
            f"{folder}: no result CSV (a scenario's, a closed loop's or a sweep's) "
            "in it or in its subfolders"
        )
    scenarios = _scenarios(scenario_dir or SCENARIO_DIR, closed_loop_dir or CLOSED_LOOP_DIR)
    sections = []
    with tempfile.TemporaryDirectory(prefix="twip_report_") as scratch:
        for entry in entries:
            try:
                if entry.kind == "sweep":
                    describe_sweep(entry)
                else:
                    describe_time_series(entry, scenarios)
            except (AnimationError, KeyError, ValueError) as error:
                raise ReportError(
                    f"{entry.csv}: cannot be read as a {entry.kind} result ({error})"
                ) from None
            sections.append(_section(entry, index, Path(scratch)))
    nav = "".join(
        f'<li><a href="#{html.escape(e.kind)}-{html.escape(e.name)}">{html.escape(e.name)}</a> '
        f"<small>{_badge(e)}</small></li>"
        for e in entries
    )
    page = _PAGE.format(
        title=html.escape(f"twip-fmu results: {folder.resolve().name}"),
        made=html.escape(
            f"twip-fmu {__version__}, {time.strftime('%Y-%m-%d %H:%M')}, from {folder}"
        ),
        nav=nav,
        sections="\n".join(sections),
        style=_STYLE,
        script=_SCRIPT,
    )
    partial = index.with_name(f".{index.name}.partial")
    partial.write_text(page, encoding="utf-8")
    partial.replace(index)
    return Report(index, len(entries), index.stat().st_size)


def _badge(entry: Entry) -> str:
    if entry.kind == "sweep":
        return html.escape(entry.facts[0][1]) if entry.facts else "sweep"
    return "fell" if entry.fall_time is not None else "stayed up"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``twip-fmu report`` (for the CLI's sub-parser)."""
    parser.add_argument(
        "folder",
        type=Path,
        metavar="OUT",
        help="an output folder of `make run`, `simulate`, `closed-loop` or `sweep`",
    )
    add_out_file(parser, f"the page to write (default OUT/{DEFAULT_NAME})")
    parser.add_argument(
        "--scenarios",
        type=Path,
        default=None,
        metavar="DIR",
        help="where to look up scenario files by name (default scenarios/)",
    )
    parser.add_argument(
        "--closed-loop-scenarios",
        type=Path,
        default=None,
        metavar="DIR",
        help="where to look up closed-loop scenario files (default scenarios/closed_loop/)",
    )


def run(args: argparse.Namespace) -> int:
    """Run ``twip-fmu report`` on parsed arguments; a user error prints and returns 2."""
    for option in (args.scenarios, args.closed_loop_scenarios):
        if option is not None and not option.is_dir():
            return fail(PROG, f"{option}: no such folder of scenario files")
    try:
        report = build_report(
            args.folder,
            args.out,
            scenario_dir=args.scenarios,
            closed_loop_dir=args.closed_loop_scenarios,
        )
    except ReportError as error:
        return fail(PROG, error)
    return wrote(report.path, report.size, f"{report.results} results")


main = command_main(PROG, __doc__, add_arguments, run)


if __name__ == "__main__":
    sys.exit(main())

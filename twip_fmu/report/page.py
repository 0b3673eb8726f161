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
import csv
import html
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twip_fmu.model.physics import TABLE1
from twip_fmu.report.animate import AnimationError, read_columns

DEFAULT_NAME = "index.html"
#: Points per chart series: enough for a smooth curve, small enough for a light page.
CHART_POINTS = 800
Kind = Literal["scenario", "closed_loop", "sweep"]


class ReportError(ValueError):
    """A folder that cannot be reported on; the message names it."""


@dataclass
class Entry:
    """One CSV of the folder and what the page says about it."""

    csv: Path
    kind: Kind
    name: str
    title: str = ""
    facts: list[tuple[str, str]] = field(default_factory=list)
    printed: str | None = None
    parameters: list[tuple[str, str, str]] = field(default_factory=list)  # name, value, note
    #: Rows of (what, the paper's value, this run's, verdict).
    paper: list[tuple[str, str, str, str]] = field(default_factory=list)
    charts: list[dict[str, Any]] = field(default_factory=list)
    fall_time: float | None = None


def classify(header: Sequence[str]) -> Kind | None:
    """What a CSV holds, from its header; ``None`` for a file this page does not show."""
    names = set(header)
    if {"run", "status"} <= names:
        return "sweep"
    if "time" in names and "phi" in names:
        return "closed_loop" if {"x_ref", "d_tau_L"} <= names else "scenario"
    return None


def _header(path: Path) -> list[str]:
    with path.open(newline="", encoding="utf-8") as file:
        return [name.strip() for name in next(csv.reader(file), [])]


def find_results(folder: Path) -> list[Entry]:
    """The CSVs of ``folder``, then those of its immediate subfolders."""
    from twip_fmu.simulate.scenario import SHIPPED

    def order(path: Path) -> tuple[int, str, int, str]:
        # The shipped scenarios in the order the docs present them, then the rest by name.
        shipped = SHIPPED.index(path.stem) if path.stem in SHIPPED else len(SHIPPED)
        return (len(path.relative_to(folder).parts), path.parent.name, shipped, path.stem)

    paths = sorted([*folder.glob("*.csv"), *folder.glob("*/*.csv")], key=order)
    entries = []
    for path in paths:
        try:
            kind = classify(_header(path))
        except (OSError, UnicodeDecodeError):
            kind = None
        if kind is not None:
            entries.append(Entry(path, kind, path.stem))
    return entries


# ---------------------------------------------------------------------------------------------
# What a result says


def _decimate(*columns: np.ndarray) -> list[list[float]]:
    step = max(1, math.ceil(len(columns[0]) / CHART_POINTS))
    picked = np.arange(0, len(columns[0]), step)
    if picked[-1] != len(columns[0]) - 1:
        picked = np.append(picked, len(columns[0]) - 1)
    return [[float(f"{v:.6g}") for v in c[picked]] for c in columns]


def _series(cols: Mapping[str, np.ndarray], names: Sequence[str]) -> list[dict[str, Any]]:
    out = []
    for name in names:
        if name in cols:
            t, y = _decimate(cols["time"], cols[name])
            out.append({"name": name, "x": t, "y": y})
    return out


def _settled_after(t: np.ndarray, phi: np.ndarray, start: float, band: float) -> float | None:
    """First time from ``start`` on after which |phi| stays inside ``band``; None if never."""
    outside = np.flatnonzero((np.abs(phi) >= band) & (t >= start - 1e-12))
    if len(outside) == 0:
        return start
    last = int(outside[-1])
    return None if last + 1 >= len(t) else float(t[last + 1])


def describe_time_series(entry: Entry, scenarios: Mapping[tuple[str, str], Any]) -> None:
    """Fill ``entry`` from its CSV and, where there is one, the scenario file of its name."""
    from twip_fmu.control.lqr import PHI_SETTLED

    cols = read_columns(entry.csv)
    t = cols["time"]
    phi = cols["phi"]
    scenario = scenarios.get((entry.kind, entry.name))
    entry.title = scenario.title if scenario is not None else ""
    facts = entry.facts
    facts.append(("time", f"{t[0]:g} to {t[-1]:g} s, {len(t)} rows"))
    fallen = np.flatnonzero(cols["fallen"] > 0.5) if "fallen" in cols else np.array([], int)
    if len(fallen):
        i = int(fallen[0])
        entry.fall_time = float(t[i])
        where = f", x = {cols['x'][i]:+.4f} m" if "x" in cols else ""
        facts.append(("fall", f"at t = {t[i]:.4g} s (first row with fallen = 1){where}"))
    else:
        facts.append(("fall", f"none before t = {t[-1]:g} s"))
    k = int(np.argmax(np.abs(phi)))
    facts.append(
        (
            "largest |phi|",
            f"{phi[k]:+.4g} rad ({math.degrees(phi[k]):+.3g} deg) at t = {t[k]:.4g} s",
        )
    )
    torques = [n for n in ("tau_L", "tau_R") if n in cols and np.any(cols[n] != 0)]
    if torques:
        peak = max(float(np.max(np.abs(cols[n]))) for n in torques)
        facts.append(("largest |torque|", f"{peak:.4g} N.m"))
    if entry.kind == "closed_loop":
        start = float(getattr(scenario, "settle_from", 0.0))
        settled = _settled_after(t, phi, start, PHI_SETTLED)
        since = f" ({settled - start:.3f} s after t = {start:g} s)" if start and settled else ""
        facts.append(
            (
                f"settled, |phi| < {PHI_SETTLED:g} rad",
                "never" if settled is None else f"from t = {settled:.4g} s{since}",
            )
        )
    final = ", ".join(f"{n} = {cols[n][-1]:+.4g}" for n in ("x", "psi", "X", "Y") if n in cols)
    facts.append((f"at t = {t[-1]:g} s", final + " (m, rad)"))
    summary = entry.csv.with_suffix(".summary.txt")
    if summary.is_file():
        entry.printed = summary.read_text(encoding="utf-8")
    if scenario is not None:
        entry.parameters = _parameters(scenario)
        entry.paper = _paper(scenario, entry, cols)

    group = f"g-{entry.kind}-{entry.name}"
    entry.charts.append(
        {
            "kind": "time",
            "group": group,
            "title": "tilt",
            "unit": "rad",
            "series": _series(cols, ["phi"]),
            "fall": entry.fall_time,
        }
    )
    distance = (
        ["x", "x_ref"] if entry.kind == "closed_loop" and np.any(cols["x_ref"] != 0) else ["x"]
    )
    if entry.kind == "closed_loop" and np.any(cols["v_ref"] != 0):
        distance = ["x_dot", "v_ref"]
    entry.charts.append(
        {
            "kind": "time",
            "group": group,
            "title": "speed" if distance[0] == "x_dot" else "travel",
            "unit": "m/s" if distance[0] == "x_dot" else "m",
            "series": _series(cols, distance),
            "fall": entry.fall_time,
        }
    )
    yaw = [n for n in ("psi", "psi_ref") if n in cols and np.any(cols[n] != 0)]
    if yaw:
        entry.charts.append(
            {
                "kind": "time",
                "group": group,
                "title": "yaw",
                "unit": "rad",
                "series": _series(cols, yaw),
                "fall": entry.fall_time,
            }
        )
    if torques:
        entry.charts.append(
            {
                "kind": "time",
                "group": group,
                "title": "torques",
                "unit": "N.m",
                "series": _series(cols, torques),
                "fall": entry.fall_time,
            }
        )
    if "X" in cols and "Y" in cols:
        t_d, X, Y = _decimate(t, cols["X"], cols["Y"])
        entry.charts.append(
            {
                "kind": "xy",
                "group": f"{group}-xy",
                "title": "path from above",
                "unit": "m",
                "series": [{"name": "Y(X)", "x": X, "y": Y, "t": t_d}],
                "fall": None,
            }
        )


def _parameters(scenario: Any) -> list[tuple[str, str, str]]:
    from twip_fmu.model.variables import PARAMETERS

    given = {**scenario.parameters, **scenario.start}
    source = scenario.parameter_file.name if scenario.parameter_file is not None else "-"
    rows = []
    for v in PARAMETERS:
        value = float(given.get(v.name, getattr(TABLE1, v.name)))
        changed = not math.isclose(value, getattr(TABLE1, v.name))
        rows.append(
            (
                v.name,
                f"{value:g} {v.unit or ''}",
                "changed from Table 1" if changed else f"Table 1 (file {source})",
            )
        )
    for name, value in scenario.start.items():
        if name not in {v.name for v in PARAMETERS}:
            rows.append((name, f"{value:g}", "start value"))
    for label in ("inputs", "references", "disturbance"):
        for name, signal in getattr(scenario, label, {}).items():
            rows.append((name, str(signal), label))
    for label in ("mode", "tau_max", "weights", "settle_from"):
        if hasattr(scenario, label):
            rows.append((label, str(getattr(scenario, label)), "controller design"))
    rows.append(("stop_time, step", f"{scenario.stop_time:g} s, {scenario.step:g} s", "run"))
    return rows


def _paper(scenario: Any, entry: Entry, cols: Mapping[str, np.ndarray]) -> list[Any]:
    from twip_fmu.paper.claims import REPORTED
    from twip_fmu.paper.hypotheses import check_paper

    tilt = scenario.start.get("phi")
    rows = []
    for model in getattr(scenario, "paper", ()):
        for r in REPORTED:
            if r.model != model or tilt is None or not math.isclose(r.initial_tilt, tilt):
                continue
            here_t = entry.fall_time
            # The scenario runner's rule (half a unit of the paper's last digit), not a copy.
            d = (
                float(np.interp(here_t, cols["time"], cols["x"]))
                if here_t is not None and "x" in cols
                else None
            )
            check = check_paper(r, here_t, d)
            rows.append(
                (
                    f"fall time ({r.model}, {r.source})",
                    f"about {r.fall_time:g} s",
                    "no fall" if here_t is None else f"{here_t:.3f} s",
                    "agrees" if check.fall_time_agrees else "differs",
                )
            )
            if d is not None:
                way = {-1: " negative", 1: " positive", None: ""}[r.direction]
                rows.append(
                    (
                        f"distance at the fall ({r.model})",
                        f"about {r.distance:g} m{way}",
                        f"{d:+.3f} m",
                        "agrees" if check.distance_agrees else "differs",
                    )
                )
    return rows


def describe_sweep(entry: Entry) -> None:
    """Run counts and a line per metric; yes/no metrics as counts of yes."""
    from twip_fmu.sweep.metrics import METRICS

    with entry.csv.open(newline="", encoding="utf-8") as file:
        rows = list(csv.DictReader(file))
    header = _header(entry.csv)
    status = [r["status"] for r in rows]
    ok = status.count("ok")
    entry.facts.append(("runs", f"{len(rows)}: {ok} ran, {len(rows) - ok} failed"))
    metrics = [n for n in header if n in METRICS]
    swept = [n for n in header[1:] if n not in METRICS and n not in ("status", "error")]
    if swept:
        entry.facts.append(("varied", ", ".join(swept)))
    for name in metrics:
        cells = [r[name] for r in rows if r[name] != ""]
        values = np.array([float(c) for c in cells])
        missing = len(rows) - len(cells)
        none = (
            f"; no value in {missing} (a failed run, or {METRICS[name].missing})" if missing else ""
        )
        if len(values) and METRICS[name].yes_no:
            yes = int(values.sum())
            entry.facts.append(
                (name, f"{yes}/{len(values)} {name} ({100 * yes / len(values):.0f} %){none}")
            )
        elif len(values):
            unit = METRICS[name].unit
            entry.facts.append(
                (
                    name,
                    f"min {values.min():.4g}, median {np.median(values):.4g}, "
                    f"max {values.max():.4g} {unit}{none}",
                )
            )
        else:
            entry.facts.append((name, f"no value in any run{none}"))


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


_STYLE = """
body{font:15px/1.45 system-ui,sans-serif;margin:0;color:#1b1f24;background:#f6f7f9}
header{background:#1f3f66;color:#fff;padding:14px 24px}header h1{margin:0;font-size:22px}
header p{margin:4px 0 0;opacity:.8;font-size:13px}
nav{padding:8px 24px;background:#e6ebf1}nav ul{margin:0;padding:0;display:flex;flex-wrap:wrap;
gap:4px 18px;list-style:none}main{padding:0 24px 40px;max-width:1400px}
section.result{background:#fff;border:1px solid #d5dbe3;border-radius:6px;margin:18px 0;
padding:6px 18px 12px}h2 small{font-weight:normal;color:#667;font-size:14px}
.title{margin-top:-8px;color:#333}dl{display:grid;grid-template-columns:max-content 1fr;
gap:2px 14px;margin:8px 0}dt{color:#556}dd{margin:0}
.figures{display:flex;flex-wrap:wrap;gap:14px;align-items:flex-start}
figure{margin:6px 0}figure img{max-width:100%;border:1px solid #e0e4ea}
figure.plot img{width:520px}figure.animation img{width:640px}figcaption{font-size:12px;color:#667}
.charts{display:flex;flex-wrap:wrap;gap:8px}.charts .hint{width:100%;margin:4px 0;
font-size:12px;color:#556}button{margin-left:8px;font-size:12px}
.chart{width:390px}.chart svg{width:388px;height:220px;background:#fbfcfd;
border:1px solid #e0e4ea;cursor:crosshair;user-select:none}
.readout{font:12px ui-monospace,monospace;min-height:1.3em;color:#333}
table{border-collapse:collapse;margin:6px 0;font-size:13px}td,th{border:1px solid #d5dbe3;
padding:2px 8px;text-align:left}pre{background:#f3f5f8;padding:8px;overflow:auto;font-size:12px}
.files{font-size:13px}
"""

_SCRIPT = r"""
"use strict";
window.addEventListener("error", function (ev) {
  document.body.dataset.errors = (document.body.dataset.errors || "") + ev.message + ";";
});
var NS = "http://www.w3.org/2000/svg", W = 400, H = 220, L = 52, R = 10, T = 22, B = 30;
var COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];
var groups = {};
function el(name, attrs, parent) {
  var e = document.createElementNS(NS, name);
  for (var k in attrs) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}
function ticks(lo, hi) {
  var span = hi - lo || 1, step = Math.pow(10, Math.floor(Math.log10(span / 4)));
  if (span / step > 20) step *= 5; else if (span / step > 8) step *= 2;
  var out = [];
  for (var v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(v);
  return out;
}
function fmt(v) { return Math.abs(v) < 1e-12 ? "0" : Number(v.toPrecision(4)).toString(); }
function Chart(div) {
  this.div = div;
  this.spec = JSON.parse(div.dataset.spec);
  this.svg = el("svg", {viewBox: "0 0 " + W + " " + H, role: "img",
                        "aria-label": this.spec.title}, div);
  this.readout = document.createElement("div");
  this.readout.className = "readout";
  div.appendChild(this.readout);
  var xs = [], ys = [];
  this.spec.series.forEach(function (s) { xs = xs.concat(s.x); ys = ys.concat(s.y); });
  this.full = [Math.min.apply(null, xs), Math.max.apply(null, xs)];
  this.yfull = [Math.min.apply(null, ys), Math.max.apply(null, ys)];
  this.range = this.full.slice();
  var g = this.spec.group;
  (groups[g] = groups[g] || []).push(this);
  this.bind();
  this.draw();
}
Chart.prototype.scales = function () {
  var x0 = this.range[0], x1 = this.range[1], y0 = Infinity, y1 = -Infinity, self = this;
  if (this.spec.kind === "xy") { y0 = this.yfull[0]; y1 = this.yfull[1]; }
  else this.spec.series.forEach(function (s) {
    for (var i = 0; i < s.x.length; i++) if (s.x[i] >= x0 && s.x[i] <= x1) {
      y0 = Math.min(y0, s.y[i]); y1 = Math.max(y1, s.y[i]);
    }
  });
  if (!isFinite(y0)) { y0 = this.yfull[0]; y1 = this.yfull[1]; }
  var span = y1 - y0;
  // A path seen from above is padded by the larger of its two spans (at least 0.2 m).
  if (this.spec.kind === "xy") span = Math.max(span, x1 - x0, 0.2);
  var pad = span * 0.06 || Math.abs(y0) * 0.1 || 1;
  y0 -= pad; y1 += pad;
  if (this.spec.kind === "xy") { x0 -= pad; x1 += pad; }
  if (this.spec.kind === "xy") {
    // Equal scales on both axes: a path seen from above keeps its shape.
    var px = (W - L - R) / (x1 - x0 || 1), py = (H - T - B) / (y1 - y0 || 1), p = Math.min(px, py);
    var cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    x0 = cx - (W - L - R) / p / 2; x1 = cx + (W - L - R) / p / 2;
    y0 = cy - (H - T - B) / p / 2; y1 = cy + (H - T - B) / p / 2;
  }
  self.sx = function (v) { return L + (v - x0) / (x1 - x0 || 1) * (W - L - R); };
  self.sy = function (v) { return H - B - (v - y0) / (y1 - y0 || 1) * (H - T - B); };
  self.ix = function (px) { return x0 + (px - L) / (W - L - R) * (x1 - x0); };
  return [x0, x1, y0, y1];
};
Chart.prototype.draw = function () {
  var svg = this.svg, spec = this.spec, self = this;
  while (svg.firstChild) svg.removeChild(svg.firstChild);
  var b = this.scales();
  el("text", {x: L, y: 15, "font-size": 13, "font-weight": "bold"}, svg).textContent =
    spec.title + " [" + spec.unit + "]";
  ticks(b[0], b[1]).forEach(function (v) {
    var x = self.sx(v);
    el("line", {x1: x, x2: x, y1: T, y2: H - B, stroke: "#e3e7ec"}, svg);
    el("text", {x: x, y: H - B + 14, "font-size": 10, "text-anchor": "middle"}, svg)
      .textContent = fmt(v);
  });
  ticks(b[2], b[3]).forEach(function (v) {
    var y = self.sy(v);
    el("line", {x1: L, x2: W - R, y1: y, y2: y, stroke: "#e3e7ec"}, svg);
    el("text", {x: L - 4, y: y + 3, "font-size": 10, "text-anchor": "end"}, svg)
      .textContent = fmt(v);
  });
  el("text", {x: W - R, y: H - 3, "font-size": 10, "text-anchor": "end"}, svg).textContent =
    spec.kind === "xy" ? "X [m]" : "time [s]";
  var clip = "clip-" + Math.random().toString(36).slice(2);
  var cp = el("clipPath", {id: clip}, el("defs", {}, svg));
  el("rect", {x: L, y: T, width: W - L - R, height: H - T - B}, cp);
  if (spec.fall !== null && spec.fall >= b[0] && spec.fall <= b[1]) {
    var fx = this.sx(spec.fall);
    var fl = el("line", {x1: fx, x2: fx, y1: T, y2: H - B, stroke: "#000",
                         "stroke-dasharray": "3 3"}, svg);
    el("title", {}, fl).textContent = "fall at t = " + fmt(spec.fall) + " s";
  }
  spec.series.forEach(function (s, k) {
    var pts = [];
    for (var i = 0; i < s.x.length; i++) pts.push(self.sx(s.x[i]).toFixed(1) + "," +
                                                  self.sy(s.y[i]).toFixed(1));
    var line = el("polyline", {points: pts.join(" "), fill: "none", stroke: COLORS[k % 4],
                               "stroke-width": 1.6, "clip-path": "url(#" + clip + ")"}, svg);
    el("title", {}, line).textContent = s.name;
  });
  // The legend on the title's line, right-aligned, so that it never hides a curve.
  var right = W - R;
  spec.series.slice().reverse().forEach(function (s, j) {
    var k = spec.series.length - 1 - j;
    var label = el("text", {x: right, y: 15, "font-size": 11, fill: COLORS[k % 4],
                            "text-anchor": "end"}, svg);
    label.textContent = s.name;
    right -= 7 * s.name.length + 12;
  });
  this.cursor = el("g", {}, svg);
  this.band = el("rect", {x: 0, y: T, width: 0, height: H - T - B, fill: "#1f77b433"}, svg);
};
Chart.prototype.bind = function () {
  var self = this, start = null;
  function px(ev) {
    var r = self.svg.getBoundingClientRect();
    return [(ev.clientX - r.left) * W / r.width, (ev.clientY - r.top) * H / r.height];
  }
  this.svg.addEventListener("mousemove", function (ev) {
    var p = px(ev);
    self.hover(p);
    if (start !== null) {
      self.band.setAttribute("x", Math.min(start, p[0]));
      self.band.setAttribute("width", Math.abs(p[0] - start));
    }
  });
  this.svg.addEventListener("mousedown", function (ev) {
    if (self.spec.kind === "time") start = px(ev)[0];
  });
  window.addEventListener("mouseup", function (ev) {
    if (start === null) return;
    var a = self.ix(start), b = self.ix(px(ev)[0]);
    start = null;
    self.band.setAttribute("width", 0);
    if (Math.abs(b - a) > (self.range[1] - self.range[0]) / 200)
      zoom(self.spec.group, Math.min(a, b), Math.max(a, b));
  });
  this.svg.addEventListener("dblclick", function () { zoom(self.spec.group, null, null); });
};
Chart.prototype.hover = function (p) {
  var self = this, g = this.cursor, parts = [];
  while (g.firstChild) g.removeChild(g.firstChild);
  if (this.spec.kind === "xy") {
    var s = this.spec.series[0], best = 0, dist = Infinity;
    for (var i = 0; i < s.x.length; i++) {
      var d = Math.pow(this.sx(s.x[i]) - p[0], 2) + Math.pow(this.sy(s.y[i]) - p[1], 2);
      if (d < dist) { dist = d; best = i; }
    }
    el("circle", {cx: this.sx(s.x[best]), cy: this.sy(s.y[best]), r: 4, fill: COLORS[0]}, g);
    this.readout.textContent = "t = " + fmt(s.t[best]) + " s: X = " + fmt(s.x[best]) +
      " m, Y = " + fmt(s.y[best]) + " m";
    return;
  }
  var t = this.ix(p[0]);
  el("line", {x1: p[0], x2: p[0], y1: T, y2: H - B, stroke: "#888"}, g);
  this.spec.series.forEach(function (s, k) {
    var lo = 0, hi = s.x.length - 1;
    while (hi - lo > 1) { var m = (lo + hi) >> 1; if (s.x[m] <= t) lo = m; else hi = m; }
    var i = Math.abs(s.x[hi] - t) < Math.abs(s.x[lo] - t) ? hi : lo;
    el("circle", {cx: self.sx(s.x[i]), cy: self.sy(s.y[i]), r: 3, fill: COLORS[k % 4]}, g);
    parts.push(s.name + " = " + fmt(s.y[i]));
  });
  this.readout.textContent = "t = " + fmt(t) + " s: " + parts.join(", ") + " " + this.spec.unit;
};
function zoom(group, a, b) {
  (groups[group] || []).forEach(function (c) {
    c.range = a === null ? c.full.slice() : [a, b];
    c.draw();
  });
}
document.querySelectorAll(".chart").forEach(function (div) { new Chart(div); });
document.querySelectorAll(".charts").forEach(function (box) {
  var first = box.querySelector(".chart"), group = JSON.parse(first.dataset.spec).group;
  box.querySelector("button.reset").addEventListener("click", function () {
    zoom(group, null, null);
  });
  var fall = box.querySelector("button.fall");
  if (fall) fall.addEventListener("click", function () {
    var t = parseFloat(fall.dataset.t);
    zoom(group, Math.max(0, t - 0.3), t + 0.05);
  });
});
document.body.dataset.ready = "1";
"""

_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title><style>{style}</style></head>
<body><header><h1>{title}</h1><p>{made}</p></header>
<nav><ul>{nav}</ul></nav>
<main>{sections}</main>
<script>{script}</script>
</body></html>
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``twip-fmu report`` (for the CLI's sub-parser)."""
    parser.add_argument(
        "folder",
        type=Path,
        metavar="OUT",
        help="an output folder of `make run`, `simulate`, `closed-loop` or `sweep`",
    )
    parser.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        metavar="FILE",
        help=f"the page to write (default OUT/{DEFAULT_NAME})",
    )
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
            print(
                f"twip-fmu report: error: {option}: no such folder of scenario files",
                file=sys.stderr,
            )
            return 2
    try:
        report = build_report(
            args.folder,
            args.out,
            scenario_dir=args.scenarios,
            closed_loop_dir=args.closed_loop_scenarios,
        )
    except ReportError as error:
        print(f"twip-fmu report: error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {report.path} ({report.results} results, {report.size / 1024:.0f} KiB)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``twip-fmu report OUT [-o FILE]``."""
    parser = argparse.ArgumentParser(prog="twip-fmu report", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

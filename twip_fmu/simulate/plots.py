"""The figure of a scenario's run: its panels, the fall, the compared models and the paper's
markers."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from twip_fmu.model.physics import STATE_NAMES
from twip_fmu.model.variables import INPUT_NAMES
from twip_fmu.simulate.scenario import Panel, ScenarioResult, unit_of


def plot_result(r: ScenarioResult, show: bool, target: Path) -> None:
    """Draw the result's figure into the PNG file ``target`` (``r.png`` once it is complete)."""
    from matplotlib.figure import Figure

    s = r.scenario
    panels = list(s.plots)
    n = len(panels) + (1 if r.comparisons else 0)
    size = (8.0, 1.0 + 2.3 * n)
    if show:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=size, layout="constrained")
    else:
        # No pyplot: no window and no global figure registry, whatever the backend.
        fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t = r.result["time"]
    fall_time = r.fall.time if r.fall and r.fall.time is not None else (
        r.fall.step[1] if r.fall else None)
    styles = ("--", ":", "-.")
    # Of the hypotheses, those that reproduce a reported result are drawn: the others are
    # numbers in the summary.
    drawn = [(i, h) for i, h in enumerate(r.hypotheses, start=1)
             if any(c.reproduces for c in h.paper)]
    overlaid = bool(r.comparisons or drawn)
    for ax, panel in zip(axes, panels):
        for name in panel.variables:
            steps = "steps-post" if name in INPUT_NAMES else "default"
            ax.plot(t, r.result[name], label=f"{name} (FMU)" if overlaid else name,
                    drawstyle=steps)
            if name in STATE_NAMES:
                i = STATE_NAMES.index(name)
                for c, style in zip(r.comparisons, styles):
                    end = c.trajectory.t_fall or c.trajectory.t_end
                    tc = t[t <= end]
                    ax.plot(tc, c.trajectory.held(tc)[i], style, label=f"{name} ({c.label})")
            for number, h in drawn:
                assert h.hypothesis is not None and h.fall_time is not None
                th = np.linspace(0.0, h.fall_time, 400)
                if name == "x":
                    curve, what = h.distance_curve(th), (
                        "x - R phi" if h.hypothesis.distance == "encoder" else "x")
                elif name == "phi" and (h.hypothesis.changes or h.hypothesis.params):
                    curve, what = h.trajectory.held(th)[2], "phi"
                else:
                    continue
                hits = " and ".join(c.reported.model for c in h.paper if c.reproduces)
                color = ("black", "tab:brown", "tab:purple")[drawn.index((number, h)) % 3]
                ax.plot(th, curve, color=color, linewidth=0.9, alpha=0.7,
                        label=f"{what}, hypothesis {number} (reproduces {hits})")
        unit = panel.unit
        ax.set_ylabel(f"{', '.join(panel.variables)}" + (f" [{unit}]" if unit else ""))
        if panel.title:
            ax.set_title(panel.title, fontsize="medium")
        if fall_time is not None:
            ax.axvline(fall_time, color="grey", linestyle=":", linewidth=1)
        _mark_paper(ax, panel, r)
        ax.grid(True, alpha=0.3)
    if r.fall is not None and fall_time is not None:
        axes[0].plot([], [], color="grey", linestyle=":", label=f"fall (FMU), {fall_time:.4f} s")
        for ax, panel in zip(axes, panels):
            if "x" in panel.variables:
                ax.plot([fall_time], [r.fall.state["x"]], "o", color="grey",
                        label=f"x at the fall, {r.fall.state['x']:+.4f} m")
    if r.comparisons:
        ax = axes[-1]
        upright = r.result["fallen"] == 0.0
        names = [v for p in panels for v in p.variables if v in STATE_NAMES]
        for c, style in zip(r.comparisons, styles):
            end = c.trajectory.t_fall or c.trajectory.t_end
            mask = upright & (t <= end)
            states = c.trajectory.held(t[mask])
            for name in dict.fromkeys(names):
                diff = np.abs(r.result[name][mask] - states[STATE_NAMES.index(name)])
                # A log axis cannot show exact zeros; they are drawn at the axis floor.
                ax.semilogy(t[mask], np.maximum(diff, 1e-18), style,
                            label=f"{name} [{unit_of(name)}] vs {c.label}")
        ax.set_ylabel("|FMU - model|")
        ax.set_title("Difference from the FMU before the fall", fontsize="medium")
        ax.grid(True, alpha=0.3)
    for ax in axes:
        ax.legend(fontsize="x-small", loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(s.title, fontsize="medium")
    fig.savefig(target, dpi=110, format="png")
    if show:
        import matplotlib.pyplot as plt

        plt.show()


def _mark_paper(ax: Any, panel: Panel, r: ScenarioResult) -> None:
    """The paper's reported fall time and distance as markers where the panel shows them."""
    tilt = r.starts.get("phi")
    sign = math.copysign(1.0, tilt) if tilt else 1.0
    markers = ("X", "P", "D")
    for check, marker in zip(r.paper, markers):
        rep = check.reported
        label = f"paper, {rep.model}: about {rep.fall_time:g} s"
        if "phi" in panel.variables:
            ax.plot([rep.fall_time], [sign * math.pi / 2], marker, markersize=9, color="black",
                    label=f"{label}, phi = {sign * math.pi / 2:+.2f} rad")
        if "x" in panel.variables:
            directions = (rep.direction,) if rep.direction is not None else (-1, 1)
            unstated = "" if rep.direction is not None else " (direction not stated)"
            ax.plot([rep.fall_time] * len(directions), [d * rep.distance for d in directions],
                    marker, markersize=9, color="black",
                    label=f"{label}, about {rep.distance:g} m{unstated}")



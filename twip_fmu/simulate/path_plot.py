"""A top-down panel of the robot's path on the ground, for any plotter to add to its figure.

``plot_path(ax, time, X, Y, psi)`` draws the path of the axle centre with equal scales on both
axes (a 90-degree turn looks like one), the start and the end, the heading every ``arrows``-th
part of the run, and the fall where there is one. A robot that does not move (a turn on the
spot, a fall in place) still gets a readable panel: the view is at least ``min_span`` wide.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def plot_path(
    ax: Any,
    time: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    psi: np.ndarray | None = None,
    *,
    fall_time: float | None = None,
    arrows: int = 8,
    min_span: float = 0.4,
) -> None:
    """Draw the path ``(X, Y)`` [m] on the matplotlib axes ``ax``; ``psi`` [rad] adds headings."""
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("plot_path: X and Y must be finite (a failed run has no path to draw)")
    ax.plot(X, Y, color="tab:blue", linewidth=1.5, label="path of the axle centre")
    ax.plot([X[0]], [Y[0]], "o", color="tab:green", label=f"start, t = {time[0]:g} s")
    ax.plot([X[-1]], [Y[-1]], "s", color="tab:blue", label=f"end, t = {time[-1]:g} s")
    span = max(float(np.ptp(X)), float(np.ptp(Y)), min_span)
    if psi is not None and arrows > 0:
        rows = np.linspace(0, len(time) - 1, arrows + 1).astype(int)
        length = 0.08 * span
        ax.quiver(
            X[rows], Y[rows], length * np.cos(psi[rows]), length * np.sin(psi[rows]),
            angles="xy", scale_units="xy", scale=1.0, width=0.006, color="0.35",
            label="heading",
        )  # fmt: skip
    if fall_time is not None and time[0] <= fall_time <= time[-1]:
        fx, fy = float(np.interp(fall_time, time, X)), float(np.interp(fall_time, time, Y))
        ax.plot([fx], [fy], "x", color="black", markersize=9, label=f"fall, t = {fall_time:.3f} s")
    cx, cy = 0.5 * (float(X.max()) + float(X.min())), 0.5 * (float(Y.max()) + float(Y.min()))
    half = 0.5 * span * 1.15
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("X [m], along the initial heading")
    ax.set_ylabel("Y [m], to its left")
    ax.set_title("Path on the ground, from above", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="x-small", loc="best")

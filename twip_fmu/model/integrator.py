"""Adaptive DOP853 integration with dense output and a terminal event, in plain Python.

The FMU integrates the plant inside each communication step with this solver: its step is not the
communication step. The method is Dormand & Prince's DOP853 (order 8, embedded error estimators of
orders 5 and 3, a dense output of order 7; Hairer, Norsett & Wanner, "Solving Ordinary
Differential Equations I", 2nd ed., sec. II.10), unrolled into ``_dop853.py`` by
``codegen_dop853.py``. Written over tuples of floats, not numpy arrays: with 8 states, array
overhead would cost more than the arithmetic. The high order matters here: for the accuracy the
FMU promises (1e-8 relative), DOP853 takes about 33 steps for the paper's tilt test where a
5th-order pair (Dormand-Prince 5(4)) took about 260, and a step costs far more than evaluating the
dense output between steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

from . import _dop853

Vector = tuple[float, ...]
Rhs = Callable[[Vector], Vector]
#: A scalar function of the state whose sign change ends the integration (the fall).
Event = Callable[[Vector], float]

# Step-size control: Hairer's DOP853 bounds (factor in [1/3, 6], safety 0.9) with a PI controller
# on the error norm (Gustafsson; Hairer & Wanner, Solving ODEs II, sec. IV.2), whose memory damps
# the swings of DOP853's error estimate, and no growth right after a rejected step.
_SAFETY, _FAC_MIN, _FAC_MAX, _EXPONENT = 0.9, 0.333, 6.0, 1.0 / 8.0
_ALPHA, _BETA = 0.7 / 8.0, 0.4 / 8.0


class Segment(NamedTuple):
    """Dense output over one accepted step ``[t0, t0 + h]``."""

    t0: float
    h: float
    rows: tuple[tuple[float, ...], ...]

    def __call__(self, t: float) -> Vector:
        return _dop853.evaluate(self.rows, (t - self.t0) / self.h)  # type: ignore[no-any-return]


class Dop853:
    """Adaptive integrator that carries its step size, last stage and last step across calls.

    ``rtol`` and ``atol`` bound the local error per step, mixed as ``atol + rtol * |y|`` per state.
    Between calls it holds a node ``(t, y)`` at the end of its last step. While the right-hand side
    stays the same object it steps past the requested time and answers from the dense output; when
    a new right-hand side arrives (the held inputs changed) it restarts from the state at the start
    of the request and lands its steps on the requested end, because inputs that changed once are
    likely to change again (a controller in the loop), and a step past the end would be wasted.
    """

    def __init__(self, rtol: float, atol: float, h_max: float = 0.25) -> None:
        if not (rtol > 0.0 and atol > 0.0):
            raise ValueError(f"tolerances must be > 0, got rtol={rtol!r}, atol={atol!r}")
        self.rtol = rtol
        self.atol = atol
        self.h_max = h_max
        self.h: float | None = None  # proposed next step; None until the first step
        self.t = 0.0
        self.y: Vector = ()
        self.steps = 0
        self.rejected = 0
        self.event_time: float | None = None
        self._err_prev = 1e-4
        self._just_rejected = False
        self._key: object = _NO_KEY
        self._k: Vector | None = None  # f(y) for the current right-hand side, if known
        self._segment: Segment | None = None  # the step that ended at the node, if dense

    def start(self, t: float, y: Vector) -> None:
        """Forget all history and start from ``y`` at ``t``."""
        self.t, self.y = t, tuple(y)
        self.h = None
        self.event_time = None
        self._err_prev = 1e-4
        self._just_rejected = False
        self._key = _NO_KEY
        self._k = None
        self._segment = None

    def snapshot(self) -> dict[str, Any]:
        """Everything the integration depends on, as plain JSON-able data (for FMU states).

        ``current_key`` records whether the right-hand side in use was the caller's current one;
        ``restore`` needs that object again, since functions are not data.
        """
        segment = self._segment
        return {
            "rtol": self.rtol, "atol": self.atol, "h_max": self.h_max, "h": self.h,
            "t": self.t, "y": list(self.y), "steps": self.steps, "rejected": self.rejected,
            "event_time": self.event_time, "err_prev": self._err_prev,
            "just_rejected": self._just_rejected, "current_key": self._key is not _NO_KEY,
            "k": None if self._k is None else list(self._k),
            "segment": None if segment is None else
            [segment.t0, segment.h, [list(row) for row in segment.rows]],
        }

    def restore(self, snap: dict[str, Any], key: object) -> None:
        """Go back to ``snap``; ``key`` now stands for the right-hand side that was in use."""
        self.rtol, self.atol, self.h_max = snap["rtol"], snap["atol"], snap["h_max"]
        self.h, self.t, self.y = snap["h"], snap["t"], tuple(snap["y"])
        self.steps, self.rejected = snap["steps"], snap["rejected"]
        self.event_time, self._err_prev = snap["event_time"], snap["err_prev"]
        self._just_rejected = bool(snap["just_rejected"])
        self._key = key if snap["current_key"] else _NO_KEY
        self._k = None if snap["k"] is None else tuple(snap["k"])
        seg = snap["segment"]
        self._segment = (
            None if seg is None else Segment(seg[0], seg[1], tuple(tuple(r) for r in seg[2]))
        )

    def _initial_step(self, y: Vector, k1: Vector) -> float:
        # Hairer's starting-step heuristic: h ~ 0.01 |y| / |y'| in the error norm.
        scale = [self.atol + self.rtol * abs(v) for v in y]
        d0 = math.sqrt(sum((v / s) ** 2 for v, s in zip(y, scale)) / len(y))
        d1 = math.sqrt(sum((v / s) ** 2 for v, s in zip(k1, scale)) / len(y))
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        return min(h0, self.h_max)

    def advance(
        self,
        f: Rhs,
        t_start: float,
        t_end: float,
        event: Event | None = None,
    ) -> Vector:
        """The state at ``t_end``, integrating ``y' = f(y)`` from the state at ``t_start``.

        ``f`` is the same object for as long as the right-hand side is unchanged (the caller
        makes a new one when its held inputs change). ``t_start`` must lie within the last step
        taken (it is where the previous call ended). If ``event`` changes sign from negative to
        non-negative, integration stops at its root, located to ~1e-13 s; ``event_time`` then
        holds the time and, once ``t_end`` reaches it, the node state (at the root) is returned
        for every later request.
        """
        segment = self._segment
        if f is self._key and t_end < self.t and segment is not None:
            return segment(t_end)  # the hot path: answered by the step already taken
        if self.event_time is not None and t_end >= self.event_time:
            return self.y
        landing = f is not self._key
        if landing:
            if t_start < self.t and segment is not None:
                # The last step ran ahead with the old right-hand side: restart from the state at
                # t_start, which the previous call returned from the same dense output.
                self.t, self.y = t_start, segment(t_start)
                self.event_time = None
            self._key, self._k, self._segment = f, None, None
        while self.t < t_end and self.event_time is None:
            y = self.y
            k1 = self._k if self._k is not None else f(y)
            if self.h is None:
                self.h = self._initial_step(y, k1)
            remaining = t_end - self.t
            if landing and self.h >= remaining * 0.99:
                # Land exactly on t_end; stretch the step a little rather than leave a sliver.
                h = remaining
            else:
                h = min(self.h, self.h_max)
            y_new, e, stages = _dop853.step(f, y, k1, h, self.atol, self.rtol)
            if not e <= 1.0:  # also catches NaN
                self.rejected += 1
                factor = _SAFETY * e**-_EXPONENT if math.isfinite(e) else _FAC_MIN
                self.h = h * max(_FAC_MIN, factor)
                self._k = k1
                self._just_rejected = True
                if self.h < 1e-14 * max(1.0, abs(self.t)):
                    raise FloatingPointError(
                        f"step size underflow at t = {self.t!r}: the solution is not smooth"
                    )
                continue
            self.steps += 1
            fired = event is not None and event(y_new) >= 0.0
            if fired:
                h, y_new, stages = self._locate(f, y, k1, h, y_new, event)  # type: ignore[arg-type]
            if not landing:
                self._segment = Segment(self.t, h, _dop853.dense(f, y, y_new, stages, h))
            self.t = t_end if h == remaining else self.t + h
            self.y, self._k = y_new, stages[12]
            if fired:
                self.event_time = self.t
                break
            if not (h == remaining and h < self.h):
                # A step cut short to land on t_end says nothing about the next step's size.
                e = max(e, 1e-10)
                factor = _SAFETY * e**-_ALPHA * self._err_prev**_BETA
                growth = 1.0 if self._just_rejected else _FAC_MAX
                self.h = min(self.h_max, h * min(growth, max(_FAC_MIN, factor)))
                self._err_prev = max(e, 1e-4)
            self._just_rejected = False
        if t_end >= self.t:
            return self.y  # landed, or the event fired before t_end
        assert self._segment is not None
        return self._segment(t_end)

    def _locate(
        self, f: Rhs, y: Vector, k1: Vector, h: float, y_hi: Vector, event: Event
    ) -> tuple[float, Vector, tuple[Vector, ...]]:
        """Root of ``event`` along the step from ``y``, by Illinois regula falsi on the step size.

        Re-stepping the same Runge-Kutta formula with a shorter step is as accurate as the step
        itself, which an interpolant would not quite be.
        """
        lo, g_lo = 0.0, event(y)
        hi, g_hi = h, event(y_hi)
        stages: tuple[Vector, ...] = ()
        side = 0
        for _ in range(100):
            if hi - lo <= 1e-13:
                break
            mid = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
            if not lo < mid < hi:
                mid = 0.5 * (lo + hi)
            y_mid = _dop853.step(f, y, k1, mid, self.atol, self.rtol)[0]
            g_mid = event(y_mid)
            if g_mid >= 0.0:
                hi, y_hi, g_hi = mid, y_mid, g_mid
                if side == 1:
                    g_lo *= 0.5
                side = 1
            else:
                lo, g_lo = mid, g_mid
                if side == -1:
                    g_hi *= 0.5
                side = -1
        y_hi, _, stages = _dop853.step(f, y, k1, hi, self.atol, self.rtol)
        return hi, y_hi, stages


_NO_KEY = object()

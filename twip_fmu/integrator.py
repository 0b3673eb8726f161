"""Adaptive Dormand–Prince 5(4) integration with dense output and a terminal event, in plain Python.

The FMU integrates the plant inside each communication step with this solver: its step is not the
communication step. It is written over tuples of floats, not numpy arrays: with 8 states, array
overhead would cost more than the arithmetic. The Butcher tableau is Dormand & Prince (1980),
"A family of embedded Runge-Kutta formulae", J. Comput. Appl. Math. 6(1), 19-26; the dense output
(continuous extension of order 4) is Shampine's, as given by Hairer, Norsett & Wanner, "Solving
Ordinary Differential Equations I", 2nd ed., sec. II.6.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

Vector = tuple[float, ...]
Rhs = Callable[[Vector], Vector]
#: A scalar function of the state whose sign change ends the integration (the fall).
Event = Callable[[Vector], float]

_C2, _C3, _C4, _C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
_A21 = 1 / 5
_A31, _A32 = 3 / 40, 9 / 40
_A41, _A42, _A43 = 44 / 45, -56 / 15, 32 / 9
_A51, _A52, _A53, _A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
_A61, _A62, _A63, _A64, _A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
_B1, _B3, _B4, _B5, _B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
# Differences between the 5th-order weights and the embedded 4th-order ones (the error estimate).
_E1, _E3, _E4, _E5, _E6, _E7 = (
    71 / 57600,
    -71 / 16695,
    71 / 1920,
    -17253 / 339200,
    22 / 525,
    -1 / 40,
)

# Step-size control: a PI controller on the error norm (Hairer, Norsett & Wanner, Solving ODEs I,
# sec. II.4), clamped so one bad estimate cannot shrink or grow the step wildly.
_SAFETY, _FAC_MIN, _FAC_MAX = 0.9, 0.2, 5.0
_ALPHA, _BETA = 0.7 / 5, 0.4 / 5


_D1, _D3, _D4, _D5, _D6, _D7 = (
    -12715105075 / 11282082432,
    87487479700 / 32700410799,
    -10690763975 / 1880347072,
    701980252875 / 199316789632,
    -1453857185 / 822651844,
    69997945 / 29380423,
)


class Step(NamedTuple):
    """One Runge-Kutta step: the new state, its derivative (FSAL) and the error estimate."""

    y: Vector
    k_end: Vector
    err: Vector
    #: The stages the dense output needs, ``(k1, k3, k4, k5, k6)``.
    stages: tuple[Vector, Vector, Vector, Vector, Vector]


def dopri5_step(f: Rhs, y: Vector, k1: Vector, h: float) -> Step:
    """One step of size ``h`` from ``y`` with ``k1 = f(y)``.

    The last stage is ``f(y_new)`` (first same as last), so the next step needs only six new
    evaluations of ``f``.
    """
    a = h * _A21
    k2 = f([yi + a * p for yi, p in zip(y, k1)])
    a, b = h * _A31, h * _A32
    k3 = f([yi + a * p + b * q for yi, p, q in zip(y, k1, k2)])
    a, b, c = h * _A41, h * _A42, h * _A43
    k4 = f([yi + a * p + b * q + c * r for yi, p, q, r in zip(y, k1, k2, k3)])
    a, b, c, d = h * _A51, h * _A52, h * _A53, h * _A54
    k5 = f([yi + a * p + b * q + c * r + d * s for yi, p, q, r, s in zip(y, k1, k2, k3, k4)])
    a, b, c, d, e = h * _A61, h * _A62, h * _A63, h * _A64, h * _A65
    k6 = f(
        [
            yi + a * p + b * q + c * r + d * s + e * t
            for yi, p, q, r, s, t in zip(y, k1, k2, k3, k4, k5)
        ]
    )
    a, c, d, e, g = h * _B1, h * _B3, h * _B4, h * _B5, h * _B6
    y_new = tuple(
        [
            yi + a * p + c * r + d * s + e * t + g * u
            for yi, p, r, s, t, u in zip(y, k1, k3, k4, k5, k6)
        ]
    )
    k7 = f(y_new)
    a, c, d, e, g, m = h * _E1, h * _E3, h * _E4, h * _E5, h * _E6, h * _E7
    err = tuple(
        [
            a * p + c * r + d * s + e * t + g * u + m * v
            for p, r, s, t, u, v in zip(k1, k3, k4, k5, k6, k7)
        ]
    )
    return Step(y_new, k7, err, (k1, k3, k4, k5, k6))


class Segment(NamedTuple):
    """Dense output over one accepted step ``[t0, t0 + h]``.

    ``rows[i]`` holds the five coefficients of state ``i``, grouped per state because evaluating
    the interpolant is the hot path of a communication step shorter than the solver's step.
    """

    t0: float
    h: float
    rows: tuple[tuple[float, float, float, float, float], ...]

    @classmethod
    def of(cls, t0: float, h: float, y0: Vector, step: Step) -> Segment:
        k1, k3, k4, k5, k6 = step.stages
        a, c, d, e, g, m = h * _D1, h * _D3, h * _D4, h * _D5, h * _D6, h * _D7
        rows = []
        # One pass per state: y0, y1 - y0, h k1 - (y1 - y0), (y1 - y0) - h k7 - (h k1 - (y1 - y0)),
        # and the fifth-order correction (Hairer's CONTD5 coefficients).
        for y_0, y_1, p, r, s_, t, u, v in zip(y0, step.y, k1, k3, k4, k5, k6, step.k_end):
            dy = y_1 - y_0
            b = h * p - dy
            rows.append(
                (y_0, dy, b, dy - h * v - b, a * p + c * r + d * s_ + e * t + g * u + m * v)
            )
        return cls(t0, h, tuple(rows))

    def __call__(self, t: float) -> Vector:
        th = (t - self.t0) / self.h
        th1 = 1.0 - th
        return tuple([a + th * (b + th1 * (c + th * (d + th1 * e))) for a, b, c, d, e in self.rows])


class Dopri5:
    """Adaptive integrator that carries its step size, last stage and last step across calls.

    ``rtol`` and ``atol`` bound the local error per step, mixed as ``atol + rtol * |y|`` per state.
    Between calls it holds a node ``(t, y)`` at the end of its last step. While the right-hand side
    stays the same (same ``key``) it steps past the requested time and answers from the dense
    output; when the key changes it restarts from the state at the start of the request and lands
    its steps on the requested end, because a key that changed once is likely to change again
    (a controller in the loop), and a step past the end would then be wasted.
    """

    def __init__(self, rtol: float, atol: float, h_max: float = 0.05) -> None:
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
        self._key: object = _NO_KEY
        self._k: Vector | None = None  # f(y) for the current key, if known
        self._segment: Segment | None = None  # the step that ended at the node, if dense

    def start(self, t: float, y: Vector) -> None:
        """Forget all history and start from ``y`` at ``t``."""
        self.t, self.y = t, tuple(y)
        self.h = None
        self.event_time = None
        self._err_prev = 1e-4
        self._key = _NO_KEY
        self._k = None
        self._segment = None

    def _initial_step(self, y: Vector, k1: Vector) -> float:
        # Hairer's starting-step heuristic: h ~ 0.01 |y| / |y'| in the error norm.
        scale = [self.atol + self.rtol * abs(v) for v in y]
        d0 = math.sqrt(sum((v / s) ** 2 for v, s in zip(y, scale)) / len(y))
        d1 = math.sqrt(sum((v / s) ** 2 for v, s in zip(k1, scale)) / len(y))
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        return min(h0, self.h_max)

    def _norm(self, err: Vector, y0: Vector, y1: Vector) -> float:
        """RMS of the error scaled by ``atol + rtol * max(|y0|, |y1|)`` per state."""
        atol, rtol = self.atol, self.rtol
        total = 0.0
        for e, a, b in zip(err, y0, y1):
            a, b = abs(a), abs(b)
            r = e / (atol + rtol * (a if a > b else b))
            total += r * r
        return math.sqrt(total / len(err))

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
        key = f
        landing = key is not self._key
        if landing:
            if t_start < self.t and self._segment is not None:
                # The last step ran ahead with the old right-hand side: restart from the state at
                # t_start, which the previous call returned from the same dense output.
                self.t, self.y = t_start, self._segment(t_start)
                self.event_time = None
            self._key, self._k, self._segment = key, None, None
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
            step = dopri5_step(f, y, k1, h)
            e = self._norm(step.err, y, step.y)
            if not e <= 1.0:  # also catches NaN
                self.rejected += 1
                factor = _SAFETY * e ** (-1 / 5) if math.isfinite(e) else _FAC_MIN
                self.h = h * max(_FAC_MIN, factor)
                self._k = k1
                if self.h < 1e-14 * max(1.0, abs(self.t)):
                    raise FloatingPointError(
                        f"step size underflow at t = {self.t!r}: the solution is not smooth"
                    )
                continue
            self.steps += 1
            fired = event is not None and event(step.y) >= 0.0
            if fired:
                h, step = self._locate(f, y, k1, h, step, event)  # type: ignore[arg-type]
            if not landing:
                self._segment = Segment.of(self.t, h, y, step)
            self.t = t_end if h == remaining else self.t + h
            self.y, self._k = step.y, step.k_end
            if fired:
                self.event_time = self.t
                break
            factor = _SAFETY * max(e, 1e-10) ** -_ALPHA * self._err_prev**_BETA
            self._err_prev = max(e, 1e-4)
            if not (h == remaining and h < self.h):
                # A step cut short to land on t_end says nothing about the next step's size.
                self.h = min(self.h_max, h * min(_FAC_MAX, max(_FAC_MIN, factor)))
        if t_end >= self.t:
            return self.y  # landed, or the event fired before t_end
        assert self._segment is not None
        return self._segment(t_end)

    def _locate(
        self, f: Rhs, y: Vector, k1: Vector, h: float, step: Step, event: Event
    ) -> tuple[float, Step]:
        """Root of ``event`` along the step from ``y``, by Illinois regula falsi on the step size.

        Re-stepping the same Runge-Kutta formula with a shorter step is as accurate as the step
        itself, which an interpolant would not be.
        """
        lo, g_lo = 0.0, event(y)
        hi, g_hi = h, event(step.y)
        side = 0
        for _ in range(100):
            if hi - lo <= 1e-13:
                break
            mid = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
            if not lo < mid < hi:
                mid = 0.5 * (lo + hi)
            trial = dopri5_step(f, y, k1, mid)
            g_mid = event(trial.y)
            if g_mid >= 0.0:
                hi, step, g_hi = mid, trial, g_mid
                if side == 1:
                    g_lo *= 0.5
                side = 1
            else:
                lo, g_lo = mid, g_mid
                if side == -1:
                    g_hi *= 0.5
                side = -1
        return hi, step


_NO_KEY = object()

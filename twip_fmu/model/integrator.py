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

Under a controller the inputs change at every communication step, so no step may run past its
end and a 1 ms interval gets a 1 ms step. There one classical RK4 step with an embedded 3rd-order
estimate (``_dop853.step4``: five evaluations, against DOP853's thirteen) meets the tolerance by
orders of magnitude; the solver tries it first when the interval fits within the step size
DOP853 proposes, and hands the interval to DOP853 if its error estimate is above the tolerance.

Bounded work: one ``advance`` call either returns or raises ``IntegrationError`` (naming the cause
and the time) within ``MAX_STEP_ATTEMPTS`` step attempts. It fails when the derivative, the new
state or the error estimate is not finite (an overflow: the rejected-step branch checks it, so no
accepted step pays for it), when the step size underflows, and when the budget runs out.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Sequence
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
# The RK4(3) landing step's error estimate is of order 4: its step scales as e^(-1/4).
_EXPONENT_LOW = 1.0 / 4.0

#: The smallest relative or absolute tolerance DOP853 can honour in double precision: below it the
#: error estimate is rounding noise, every step is rejected and the step size shrinks to nothing.
MIN_TOLERANCE = 1e-14

#: Relative and absolute tolerance of the plant FMUs' solver when ``setupExperiment`` gives
#: none (all of them, Python and native). Chosen so that the paper's tilt test stays within
#: 1e-8 (1 + |reference|) of a DOP853 reference at communication steps from 1e-4 s to 0.1 s
#: (tests/test_fmu.py measures it).
DEFAULT_TOLERANCE = 1e-10

#: Step attempts (accepted or rejected) allowed in one ``advance`` call. A 1e4 s request (the
#: longest communication step the FMUs accept) at ``MIN_TOLERANCE`` with the plant's motion at a
#: few rad/s takes about 4e5; each attempt costs about 70 us in CPython, so a call returns within
#: about 75 s whatever it is given; every 4096 attempts it also stops early if the current
#: step size cannot reach the end within the attempts left. The RK4(3) landing step adds at most
#: one cheaper attempt per call.
MAX_STEP_ATTEMPTS = 1_000_000

#: The smallest normal double. A state component below it in magnitude (a subnormal number) is
#: no information at any tolerance the solver accepts, and on x86 every operation on one takes a
#: microcode assist: a plant held at rest by a controller decays into subnormal numbers after a
#: few hundred seconds and then cost about 35 % more a step (benchmarks/bench_workloads.py,
#: growth). An accepted step sets such components, and those of the derivative and the dense
#: output it keeps, to 0 (an interpolated value may still come out subnormal; none is kept).
_TINY = sys.float_info.min
#: Only a step whose error norm is below this is scanned for subnormal components: a state
#: decaying to rest (the case above) gives such norms long before it becomes subnormal, and the
#: scan then costs nothing on the steps of a state in motion.
_SCAN_BELOW = 1e-250


class IntegrationError(ArithmeticError):
    """A step that cannot be computed. ``t`` and ``y`` are where the solver stood; ``cause`` says
    why without naming variables (the solver does not know their names: the caller does)."""

    def __init__(self, cause: str, t: float, y: Sequence[float]) -> None:
        super().__init__(f"{cause} at t = {t!r}")
        self.cause, self.t, self.y = cause, t, tuple(y)


class Segment(NamedTuple):
    """Dense output over one accepted step ``[t0, t0 + h]``."""

    t0: float
    h: float
    rows: tuple[tuple[float, ...], ...]

    def __call__(self, t: float) -> Vector:
        return _dop853.evaluate(self.rows, (t - self.t0) / self.h)


class Dop853:
    """Adaptive integrator that carries its step size, last stage and last step across calls.

    ``rtol`` and ``atol`` bound the local error per step, mixed as ``atol + rtol * |y|`` per state.
    Between calls it holds a node ``(t, y)`` at the end of its last step. While the right-hand side
    stays the same object it steps past the requested time and answers from the dense output; when
    a new right-hand side arrives (the held inputs changed) it restarts from the state at the start
    of the request and lands its steps on the requested end, because inputs that changed once are
    likely to change again (a controller in the loop), and a step past the end would be wasted.
    A landing interval no longer than the proposed step is first tried with one RK4(3) step
    (``land``); DOP853 takes over if that step is rejected.

    ``ignored`` names the state components the right-hand side does not read (by index): when
    they include ``_dop853.IGNORED``, the RK4(3) step does not compute their stage values.
    """

    def __init__(
        self, rtol: float, atol: float, h_max: float = 0.25, ignored: Sequence[int] = ()
    ) -> None:
        if not (MIN_TOLERANCE <= rtol < 1.0 and MIN_TOLERANCE <= atol < 1.0):
            raise ValueError(
                f"tolerances must lie in [{MIN_TOLERANCE:g}, 1), got rtol={rtol!r}, atol={atol!r}"
            )
        if not 0.0 < h_max < math.inf:
            raise ValueError(f"h_max must be positive and finite, got {h_max!r}")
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
        self._ignoring = set(_dop853.IGNORED) <= set(ignored)
        # The generated functions for the state's length (set with the node).
        self._rk_step: Any = _dop853.step
        self._rk_dense: Any = _dop853.dense
        self._step4: Any = None  # the RK4(3) step, for STATES components only

    def _set_node(self, t: float, y: Vector) -> None:
        """``(t, y)`` becomes the node, with the generated functions for ``y``'s length: the
        ``_ignoring`` variants for ``STATES`` components if the right-hand side ignores
        ``_dop853.IGNORED``."""
        self.t, self.y = t, y
        if len(y) != _dop853.STATES:
            self._rk_step, self._rk_dense, self._step4 = _dop853.step, _dop853.dense, None
        elif self._ignoring:
            self._rk_step, self._rk_dense = _dop853.step_ignoring, _dop853.dense_ignoring
            self._step4 = _dop853.step4_ignoring
        else:
            self._rk_step, self._rk_dense, self._step4 = _dop853.step, _dop853.dense, _dop853.step4

    def start(self, t: float, y: Vector) -> None:
        """Forget all history and start from ``y`` at ``t``."""
        self._set_node(t, tuple(y))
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
            "rtol": self.rtol,
            "atol": self.atol,
            "h_max": self.h_max,
            "h": self.h,
            "t": self.t,
            "y": list(self.y),
            "steps": self.steps,
            "rejected": self.rejected,
            "event_time": self.event_time,
            "err_prev": self._err_prev,
            "just_rejected": self._just_rejected,
            "current_key": self._key is not _NO_KEY,
            "k": None if self._k is None else list(self._k),
            "segment": None
            if segment is None
            else [segment.t0, segment.h, [list(row) for row in segment.rows]],
        }

    def restore(self, snap: dict[str, Any], key: object) -> None:
        """Go back to ``snap``; ``key`` now stands for the right-hand side that was in use.

        Every field is checked first (type, range, consistency); a bad one raises ``ValueError``
        naming the field and what would be valid, and leaves the solver as it was.
        """
        if not isinstance(snap, dict):
            raise ValueError(f"solver: expected an object, got {type(snap).__name__}")
        missing = sorted(set(_SNAPSHOT_FIELDS) - set(snap))
        extra = sorted(set(snap) - set(_SNAPSHOT_FIELDS))
        if missing or extra:
            raise ValueError(f"solver: missing fields {missing}, unknown fields {extra}")
        rtol, atol = _real(snap, "rtol"), _real(snap, "atol")
        for name, tol in (("rtol", rtol), ("atol", atol)):
            if not MIN_TOLERANCE <= tol < 1.0:
                raise ValueError(f"solver.{name} = {tol!r}; valid: {MIN_TOLERANCE:g} <= {name} < 1")
        h_max = _real(snap, "h_max")
        if not 0.0 < h_max < math.inf:
            raise ValueError(f"solver.h_max = {h_max!r}; valid: a positive finite step")
        h = None if snap["h"] is None else _real(snap, "h")
        if h is not None and not 0.0 < h <= h_max:
            raise ValueError(f"solver.h = {h!r}; valid: null or 0 < h <= h_max = {h_max!r}")
        t = _real(snap, "t")
        y = _vector(snap["y"], "solver.y", None)
        steps, rejected = _count(snap, "steps"), _count(snap, "rejected")
        event_time = None if snap["event_time"] is None else _real(snap, "event_time")
        err_prev = _real(snap, "err_prev")
        if not 1e-4 <= err_prev <= 1.0:  # an accepted step's error, floored at 1e-4
            raise ValueError(f"solver.err_prev = {err_prev!r}; valid: 1e-4 <= err_prev <= 1")
        just_rejected, current_key = _flag(snap, "just_rejected"), _flag(snap, "current_key")
        k = None if snap["k"] is None else _vector(snap["k"], "solver.k", len(y))
        seg = snap["segment"]
        segment = None
        if seg is not None:
            if not (
                isinstance(seg, list)
                and len(seg) == 3
                and isinstance(seg[2], list)
                and len(seg[2]) == len(y)
            ):
                raise ValueError(
                    f"solver.segment: expected [t0, h, {len(y)} rows], got {seg!r:.80}"
                )
            t0, seg_h = _real({"t0": seg[0]}, "t0"), _real({"h": seg[1]}, "h")
            if not (0.0 < seg_h <= h_max and abs(t0 + seg_h - t) <= 1e-9 * max(1.0, abs(t))):
                raise ValueError(
                    f"solver.segment = [{t0!r}, {seg_h!r}, ...] does not end at "
                    f"solver.t = {t!r} with 0 < h <= h_max"
                )
            rows = tuple(_vector(r, f"solver.segment row {i}", 8) for i, r in enumerate(seg[2]))
            segment = Segment(t0, seg_h, rows)
        self.rtol, self.atol, self.h_max, self.h = rtol, atol, h_max, h
        self._set_node(t, y)
        self.steps, self.rejected, self.event_time, self._err_prev = (
            steps,
            rejected,
            event_time,
            err_prev,
        )
        self._just_rejected = just_rejected
        self._key = key if current_key else _NO_KEY
        self._k, self._segment = k, segment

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

        ``f`` is the same object for as long as the right-hand side is unchanged: when its
        held inputs change, the caller passes a new one, or changes it in place and calls
        ``land``. ``t_start`` must lie within the last step
        taken (it is where the previous call ended). If ``event`` changes sign from negative to
        non-negative, integration stops at its root, located to ~1e-13 s; ``event_time`` then
        holds the time and, once ``t_end`` reaches it, the node state (at the root) is returned
        for every later request.
        """
        if f is not self._key:
            return self.land(f, t_start, t_end, event)
        segment = self._segment
        if t_end < self.t and segment is not None:
            # The hot path: answered by the step already taken (Segment.__call__, inlined).
            t0, h, rows = segment
            return _evaluate(rows, (t_end - t0) / h)
        if self.event_time is not None and t_end >= self.event_time:
            return self.y
        return self._integrate(f, t_end, event, False)

    def land(self, f: Rhs, t_start: float, t_end: float, event: Event | None = None) -> Vector:
        """``advance`` with a new right-hand side ``f`` (the held inputs changed: a new
        object, or the one in use changed in place): restart from the state at ``t_start``
        and land on ``t_end``.

        An interval no longer than the proposed step is tried with one RK4(3) step first: one
        step lands on it, and at the short intervals a controller in the loop gives (1 ms) its
        five evaluations meet the tolerance where DOP853 spends thirteen. If that step is
        rejected (error above tolerance, not finite, or the fall inside it), DOP853 takes over
        from ``t`` with ``f(y)`` kept.

        Only DOP853 sets the scale: the proposed step comes from its steps (the first step of a
        run is DOP853's), and the RK4(3) step may shrink it but never grows it. The RK4(3)
        estimate compares two evaluations at the end of the step, so it can be blind where
        DOP853's thirteen stages are not: a state whose derivative depends only on components
        the step integrates exactly (the position under a constant yaw rate far beyond 1 / h)
        would get a zero estimate. Within a step DOP853 accepts, the solution is smooth and it
        is not.
        """
        if self.event_time is not None and t_end >= self.event_time:
            return self.y
        segment = self._segment
        if t_start < self.t and segment is not None:
            # The last step ran ahead with the old right-hand side: restart from the state at
            # t_start, which the previous call returned from the same dense output.
            self.t, self.y = t_start, segment(t_start)
            self.event_time = None
        self._key, self._k, self._segment = f, None, None
        y, h, step4 = self.y, t_end - self.t, self._step4
        if 0.0 < h and step4 is not None and self.h is not None and h <= self.h:
            if self.event_time is None:
                try:
                    k1 = f(y)
                    y_new, e, k_end = step4(f, y, k1, h, self.atol, self.rtol)
                except (ArithmeticError, ValueError) as error:
                    raise IntegrationError(
                        f"the derivatives overflowed ({error})", self.t, y
                    ) from None
                if e <= 1.0 and math.isfinite(sum(y_new)):
                    if event is None or event(y_new) < 0.0:
                        self.steps += 1
                        if e < _SCAN_BELOW:
                            y_new, k_end = _flushed(y_new), _flushed(k_end)
                        self.t, self.y, self._k = t_end, y_new, k_end
                        if e > 0.5:  # close to the tolerance: the next interval may need less
                            self.h = min(self.h, h * _SAFETY * e**-_EXPONENT_LOW)
                        return y_new
                    # The fall inside the step: DOP853 locates it.
                elif math.isfinite(e):  # NaN and inf: DOP853 names the cause
                    self.rejected += 1
                    self.h = h * max(_FAC_MIN, _SAFETY * e**-_EXPONENT_LOW)
                self._k = k1
        return self._integrate(f, t_end, event, True)

    def _integrate(self, f: Rhs, t_end: float, event: Event | None, landing: bool) -> Vector:
        """DOP853 steps from the node to ``t_end``: landing on it (``landing``) or, for a
        right-hand side already in use, past it with the dense output kept."""
        attempts = 0
        while self.t < t_end and self.event_time is None:
            attempts += 1
            if attempts > MAX_STEP_ATTEMPTS:
                raise IntegrationError(
                    f"{MAX_STEP_ATTEMPTS} step attempts did not reach t = {t_end!r} (last step "
                    f"size {self.h!r} s)",
                    self.t,
                    self.y,
                )
            if (
                not attempts & 4095
                and self.h is not None
                and (t_end - self.t > self.h * (MAX_STEP_ATTEMPTS - attempts))
            ):
                # Hopeless at the current step size: say so now, not after the whole budget.
                raise IntegrationError(
                    f"the step size h = {self.h!r} s would need about "
                    f"{(t_end - self.t) / self.h:.3g} more steps to reach t = {t_end!r}, beyond "
                    f"the budget of {MAX_STEP_ATTEMPTS} per call",
                    self.t,
                    self.y,
                )
            y = self.y
            try:
                k1 = self._k if self._k is not None else f(y)
                if self.h is None:
                    self.h = self._initial_step(y, k1)
                remaining = t_end - self.t
                if landing and self.h >= remaining * 0.99:
                    # Land exactly on t_end; stretch the step a little rather than leave a sliver.
                    h = remaining
                else:
                    h = min(self.h, self.h_max)
                y_new, e, stages = self._rk_step(f, y, k1, h, self.atol, self.rtol)
                if e <= 1.0 and not math.isfinite(sum(y_new)):
                    e = math.nan  # an infinite state scales its own error to zero: refuse it
            except (ArithmeticError, ValueError) as error:
                # OverflowError from ``**``, "math domain error" from sin(inf), 0 / 0.
                raise IntegrationError(f"the derivatives overflowed ({error})", self.t, y) from None
            if not e <= 1.0:  # also catches NaN
                self._reject_step(h, e, k1, y)
                continue
            self.steps += 1
            fired = event is not None and event(y_new) >= 0.0
            k_end, tiny = stages[12], e < _SCAN_BELOW
            try:
                # Both evaluate f where the accepted step did not: at the fall's instant (a
                # division by zero in the equations there, say) and at the dense output's stages.
                if fired:
                    # fired implies an event function (mypy does not follow the bool).
                    h, y_new, stages = self._locate(f, y, k1, h, y_new, event)  # type: ignore[arg-type]
                    k_end = stages[12]
                rows = None if landing else self._rk_dense(f, y, y_new, stages, h)
            except (ArithmeticError, ValueError) as error:
                raise IntegrationError(f"the derivatives overflowed ({error})", self.t, y) from None
            if tiny:
                y_new, k_end = _flushed(y_new), _flushed(k_end)
            if rows is not None:
                if tiny:
                    rows = tuple(_flushed(row) for row in rows)
                self._segment = Segment(self.t, h, rows)
            self.t = t_end if h == remaining else self.t + h
            self.y, self._k = y_new, k_end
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

    def _reject_step(self, h: float, e: float, k1: Vector, y: Vector) -> None:
        """Shrink the step after a rejection, or raise if no smaller step can succeed."""
        self.rejected += 1
        if not math.isfinite(e):
            what = "derivative" if not math.isfinite(sum(k1)) else "new state or error estimate"
            raise IntegrationError(f"the {what} is not finite (an overflow)", self.t, y)
        self.h = h * max(_FAC_MIN, _SAFETY * e**-_EXPONENT)
        self._k = k1
        self._just_rejected = True
        if not self.h >= 1e-14 * max(1.0, abs(self.t)):  # NaN too
            raise IntegrationError(
                f"step size underflow (h = {self.h!r} s): the solution is not smooth at the "
                f"tolerance rtol = {self.rtol!r}, atol = {self.atol!r}",
                self.t,
                y,
            )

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
            y_mid = self._rk_step(f, y, k1, mid, self.atol, self.rtol)[0]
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
        y_hi, _, stages = self._rk_step(f, y, k1, hi, self.atol, self.rtol)
        return hi, y_hi, stages


_NO_KEY = object()
_evaluate = _dop853.evaluate

_SNAPSHOT_FIELDS = (
    "rtol",
    "atol",
    "h_max",
    "h",
    "t",
    "y",
    "steps",
    "rejected",
    "event_time",
    "err_prev",
    "just_rejected",
    "current_key",
    "k",
    "segment",
)


def _flushed(v: Vector) -> Vector:
    """``v`` with its subnormal components set to 0."""
    return tuple(0.0 if -_TINY < c < _TINY else c for c in v)


def _real(fields: dict[str, Any], name: str) -> float:
    """A finite float field of a snapshot (JSON may give an int for a whole number)."""
    value = fields[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"solver.{name} = {value!r:.80}; valid: a finite number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"solver.{name} = {value!r}; valid: a finite number")
    return value


def _count(fields: dict[str, Any], name: str) -> int:
    value = fields[name]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"solver.{name} = {value!r:.80}; valid: an integer >= 0")
    return value


def _flag(fields: dict[str, Any], name: str) -> bool:
    value = fields[name]
    if not isinstance(value, bool):
        raise ValueError(f"solver.{name} = {value!r:.80}; valid: true or false")
    return value


def _vector(value: object, name: str, length: int | None) -> Vector:
    if not isinstance(value, list) or (length is not None and len(value) != length) or not value:
        size = "a non-empty list" if length is None else f"a list of {length}"
        raise ValueError(f"{name} = {value!r:.80}; valid: {size} finite numbers")
    if not all(type(v) in (int, float) and math.isfinite(v) for v in value):
        raise ValueError(f"{name} = {value!r:.80}; valid: finite numbers only")
    return tuple(float(v) for v in value)

"""``PlantSlave``: what every Python plant FMU (the torque plant ``fmu.plant``, the motor robot
``fmu.robot``) adds to ``TableSlave``: its solver's tolerance from ``setupExperiment`` (the rule
of ``fmu.tolerance``), and the solver's part of ``doStep``: integrate over the communication
step, reject the step naming the cause when the integration fails, log the fall when the body
reaches the ground within it.

Bundled inside the FMUs: standard library, pythonfmu and sibling modules only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import TypeVar

from pythonfmu.enums import Fmi2Status

from ..model.integrator import DEFAULT_TOLERANCE, Dop853, Event, IntegrationError, Rhs, Vector
from .table_slave import INSTANTIATED, TableSlave
from .tolerance import solver_tolerance

#: A plant's state tuple.
_S = TypeVar("_S")

#: A parameter this many times larger or smaller than its default (a state or input this large
#: in SI units) is named as a likely cause when the equations overflow.
EXTREME = 1e6


def extreme_causes(
    entries: Iterable[tuple[str, str | None, float, float | None]], none: str
) -> str:
    """The values among ``entries`` ``(name, unit, value, scale)`` with an extreme magnitude,
    largest first, as text (``none`` if there is none). A value with a ``scale`` (a parameter's
    default) is extreme both ways, beyond ``EXTREME`` times or below 1/``EXTREME`` of it; one
    without (a state, an input) beyond ``EXTREME`` in SI units."""
    found: list[tuple[float, str]] = []
    for name, unit, value, scale in entries:
        if not math.isfinite(value):
            found.append((math.inf, f"{name} = {value!r}"))
        elif value != 0.0:
            ratio = abs(value) / (scale or 1.0)
            # A ratio that underflows to 0 (5e-324 kg) is as far below its scale as can be.
            far = (max(ratio, 1.0 / ratio) if ratio > 0.0 else math.inf) if scale else ratio
            if far >= EXTREME:
                found.append((far, f"{name} = {value!r} {unit or ''}".rstrip()))
    if not found:
        return none
    found.sort(key=lambda item: -item[0])
    return "caused by the extreme value(s) " + ", ".join(text for _, text in found[:4])


class PlantSlave(TableSlave):
    __slots__ = ("_tolerance",)

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        #: The solver's tolerance (rtol = atol) from the next exitInitializationMode on.
        self._tolerance = DEFAULT_TOLERANCE

    def setup_experiment(
        self, start_time: float, stop_time: float | None, tolerance: float | None
    ) -> None:
        phase = self._phase
        super().setup_experiment(start_time, stop_time, tolerance)
        if phase != INSTANTIATED or tolerance is None:
            return
        self._tolerance, warning = solver_tolerance(tolerance, DEFAULT_TOLERANCE)
        if warning is not None:
            self.log(warning, Fmi2Status.warning)

    def _extreme(self, y: Sequence[float]) -> str:
        """The parameters, inputs and states ``y`` of extreme magnitude, as text: a likely cause
        of a failed step."""
        raise NotImplementedError

    def _advance(
        self,
        solver: Dop853,
        rhs: Rhs,
        span: tuple[float, float],
        event: Event,
        state_of: Callable[[Vector], _S],
        rest_on_ground: Callable[[_S], _S],
    ) -> _S | None:
        """The state (``state_of`` the solver's) at the end of ``span = (current_time,
        step_size)``; on the ground (``rest_on_ground``, the fall logged) if the body reached
        it by then. ``None`` if the integration fails: the step is then rejected with the
        cause, where the solver stood and ``_extreme(y)`` there."""
        current_time, step_size = span
        t_end = current_time + step_size
        try:
            y = solver.advance(rhs, current_time, t_end, event)
        except IntegrationError as error:
            self._step_failed(span, error)
            return None
        state = state_of(y)
        if solver.event_time is None or solver.event_time > t_end:
            return state
        return self._on_ground(solver.event_time, state, rest_on_ground)

    def _step_failed(self, span: tuple[float, float], error: IntegrationError) -> None:
        """Reject the step ``span = (current_time, step_size)`` with the solver's ``error``:
        the cause, where the solver stood and ``_extreme(y)`` there."""
        current_time, step_size = span
        self._reject(
            f"doStep({current_time!r}, {step_size!r}) failed: {error.cause} at "
            f"t = {error.t!r} (tolerance = {self._tolerance!r}), {self._extreme(error.y)}"
        )

    def _on_ground(self, event_time: float, state: _S, rest_on_ground: Callable[[_S], _S]) -> _S:
        """``state`` at rest on the ground (``rest_on_ground``), the fall at ``event_time``
        logged."""
        self.log(
            f"the body reached the ground at t = {event_time!r} s; the states stay there",
            Fmi2Status.ok,
        )
        return rest_on_ground(state)

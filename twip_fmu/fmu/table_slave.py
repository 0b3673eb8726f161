"""A pythonfmu slave driven by a variable table: the FMI 2.0 bookkeeping both FMUs share.

``TableSlave`` registers the table in order (position = value reference), loads the start values
(with the build's ``start_values.json``), follows the co-simulation state machine, rejects bad
values and calls with a logged reason, and checks every ``doStep``. Subclasses say what a step
does (``_step``) and what initialization computes (``_initialize``).

pythonfmu turns any Python exception into ``fmi2Fatal`` and discards the Python object, so
nothing here raises: a rejected value is not applied, an ``fmi2Error`` message naming the
variable and its valid range is logged, and the instance is marked failed (the first failure is
kept as the cause), so every following ``doStep`` returns ``fmi2Discard`` until ``fmi2Reset``.

FMU states (``fmi2Get/SetFMUstate``, serialization): a plain JSON-able dict tagged with the FMU's
own ``STATE_FORMAT``, so that each FMU refuses another's state. ``setFMUstate`` checks every field
as strictly as ``setReal`` checks values (type, the table's range, consistency, the subclass's own
fields through ``_parse_state_extra``) before it applies any of it; a bad state is refused with a
logged reason naming the field, like a rejected value: nothing of it is applied and the instance
is marked failed. pythonfmu 0.7.0 gives setFMUstate no way to return fmi2Error, so the mark is
the only way the host learns of it, on the next doStep.

Bundled inside the FMUs: standard library, pythonfmu and sibling modules only.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, ClassVar, NamedTuple, TypeVar

from pythonfmu import (
    Boolean,
    Fmi2Causality,
    Fmi2Initial,
    Fmi2Slave,
    Fmi2Variability,
    Integer,
    Real,
)
from pythonfmu.enums import Fmi2Status

from ..model.variables import Variable, load_start_values
from .exit_guard import guard

_T = TypeVar("_T")

# FMI 2.0 co-simulation states of an instance (spec section 4.2.4).
INSTANTIATED, INITIALIZING, STEPPING, TERMINATED = range(4)
PHASE_NAME = ("instantiated", "initialization mode", "step mode", "terminated")

#: The longest communication step accepted [s]: it bounds the work of one doStep, so an absurd
#: step size gets an error instead of hanging the host.
MAX_STEP_SIZE = 1e4


#: The range of an fmi2Integer (a C int).
_INT_MIN, _INT_MAX = -(2**31), 2**31 - 1


def _as_number(value: float | bool | int) -> int | float:
    """An Integer variable's value as an int, or as the float it holds if that has none
    (infinite or NaN), for ``get_integer`` to refuse."""
    return int(value) if math.isfinite(value) else float(value)


#: The fields every FMU state holds; subclasses add theirs in ``STATE_FIELDS``.
_COMMON_STATE_FIELDS = ("format", "values", "phase", "failure", "time")


class StateHeader(NamedTuple):
    """The common fields of an FMU state (``format`` aside), checked, as the subclass's
    ``_parse_state_extra`` receives them."""

    values: list[float | bool]
    phase: int
    failure: str | None
    time: float

    @property
    def running(self) -> bool:
        """A healthy instance in step mode: its internals must agree with its values."""
        return self.phase == STEPPING and self.failure is None


class TableSlave(Fmi2Slave):
    # The instance's own attributes in slots, not in its __dict__: CPython 3.11 reads an
    # attribute fast from a slot, and from a dict only while the instance has at most 26 (a
    # shared-keys dict); pythonfmu's base class sets 13, the plant slave adds 20 more, and each
    # read of a dict past the limit costs about 90 instructions more (callgrind).
    __slots__ = (
        "_boolean_vrs",
        "_failure",
        "_get_log_queue",
        "_integer_vrs",
        "_phase",
        "_real_vrs",
        "_time",
        "_values",
    )

    #: The model description's author, of every FMU of this project (pythonfmu reads the class's).
    author: ClassVar[str] = "twip-fmu"
    #: The FMU's variable table, in value-reference order.
    TABLE: ClassVar[Sequence[Variable]] = ()
    #: Tag of this FMU's state layout: a state with another tag is refused.
    STATE_FORMAT: ClassVar[str] = ""
    #: The fields of the state beyond the common ones (``_state_extra`` writes them).
    STATE_FIELDS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        # pythonfmu's binary corrupts the heap at process exit unless its global is reset first.
        guard(self.resources, self.modelName)  # pythonfmu: modelName is the model identifier
        # pythonfmu's binary calls ``_get_log_queue()`` after every FMI call to drain the log;
        # pythonfmu's own method is a Python frame each time. The queue is one list for the
        # instance's life (the binary empties it in place), so a C callable that returns it
        # does the same without the frame: about 1k instructions a call, 2-3 calls a step.
        self._get_log_queue = itertools.repeat(self.log_queue).__next__
        table = self.TABLE
        self._values = load_start_values(self.resources, table)
        self._phase = INSTANTIATED
        self._failure: str | None = None
        self._time = 0.0  # where the last step ended (startTime before the first)
        self._real_vrs = frozenset(i for i, v in enumerate(table) if v.type == "Real")
        self._boolean_vrs = frozenset(i for i, v in enumerate(table) if v.type == "Boolean")
        self._integer_vrs = frozenset(i for i, v in enumerate(table) if v.type == "Integer")
        kinds = {"Real": Real, "Boolean": Boolean, "Integer": Integer}
        for vr, var in enumerate(table):
            kind = kinds[var.type]
            self.register_variable(
                kind(
                    var.name,
                    causality=Fmi2Causality[var.causality],
                    variability=Fmi2Variability[var.variability],
                    initial=None if var.initial is None else Fmi2Initial[var.initial],
                    description=var.description,
                    getter=lambda vr=vr: self._values[vr],
                    setter=lambda value, vr=vr: self._set(vr, value),
                )
            )

    # -- what subclasses define --------------------------------------------------------------

    def _initialize(self) -> None:
        """exitInitializationMode: the values are final; prepare the first step."""

    def _step(self, current_time: float, step_size: float) -> bool:
        """One checked communication step; ``False`` fails it (after logging why)."""
        raise NotImplementedError

    # -- values ------------------------------------------------------------------------------

    def _reject(self, message: str) -> None:
        # The first failure is the cause; later refusals follow from it.
        if self._failure is None:
            self._failure = message
        self.log(message, Fmi2Status.error)

    def log(
        self,
        msg: str,
        status: Fmi2Status = Fmi2Status.ok,
        category: str | None = None,
        debug: object = None,
    ) -> None:
        # FMI 2.0 defines the logger's message as a printf format string, and native hosts
        # (libcosim, Ecos) format it: a "%" from a value or a state would read stray arguments.
        super().log(msg.replace("%", "%%"), status, category)

    def _settable(self, var: Variable) -> str | None:
        """Why ``var`` cannot be set in the current phase, or ``None`` if it can."""
        if var.causality == "input":
            return None if self._phase != TERMINATED else f"{var.name}: the instance is terminated"
        if var.causality == "parameter" or var.initial == "exact":
            if self._phase in (INSTANTIATED, INITIALIZING):
                return None
            return (
                f"{var.name} can only be set before exitInitializationMode "
                f"(it is {'a fixed parameter' if var.causality == 'parameter' else 'a state'}); "
                f"the instance is in {PHASE_NAME[self._phase]}"
            )
        return f"{var.name} is a calculated output and cannot be set"

    def _set(self, vr: int, value: float | bool, function: str = "setReal") -> None:
        var = self.TABLE[vr]
        why = self._settable(var)
        if why is None:
            problem = var.check(value)
            if problem is None:
                self._values[vr] = value
                return
            why = problem
        self._reject(f"{function} rejected: {why}")

    def _set_all(
        self,
        function: str,
        kind: str,
        allowed: frozenset[int],
        coerce: Callable[[Any], float | bool | int],
        vrs: Iterable[int],
        values: Iterable[Any],
    ) -> None:
        """``function`` (``setReal``, ...) setting ``vrs`` to ``values``, the variables of
        ``allowed`` (those of FMI type ``kind``), each value made that type by ``coerce``."""
        for vr, value in zip(vrs, values):
            if vr in allowed:
                self._set(vr, coerce(value), function)
            elif not allowed:
                self._reject(f"{function} rejected: value reference {vr}: this FMU has no {kind}")
            else:
                article = "an" if kind[0] in "AEIOU" else "a"
                self._reject(
                    f"{function} rejected: value reference {vr} is not {article} {kind} variable"
                )

    def set_real(self, vrs: Iterable[int], values: Iterable[float]) -> None:
        self._set_all("setReal", "Real", self._real_vrs, float, vrs, values)

    def set_boolean(self, vrs: Iterable[int], values: Iterable[bool]) -> None:
        self._set_all("setBoolean", "Boolean", self._boolean_vrs, bool, vrs, values)

    def set_integer(self, vrs: Iterable[int], values: Iterable[int]) -> None:
        self._set_all("setInteger", "Integer", self._integer_vrs, int, vrs, values)

    def set_string(self, vrs: Iterable[int], values: Iterable[str]) -> None:
        for vr in vrs:
            self._reject(f"setString rejected: value reference {vr}: this FMU has no String")

    def get_real(self, vrs: Iterable[int]) -> list[float]:
        values = self._values
        try:
            if self._real_vrs.issuperset(vrs):
                # A loop, not ``list(map(values.__getitem__, vrs))`` (a bound method and a map
                # object each call) nor a comprehension (a frame of its own in CPython 3.11):
                # callgrind counts 1.1k instructions for two values, against 2.9k and 2.7k.
                out = []
                for vr in vrs:
                    out.append(values[vr])
                return out
        except TypeError:
            pass
        self.log(
            f"getReal: value references {list(vrs)} include a non-Real variable", Fmi2Status.error
        )
        return [values[vr] if vr in self._real_vrs else 0.0 for vr in vrs]

    def _get_all(
        self,
        function: str,
        kind: str,
        allowed: frozenset[int],
        coerce: Callable[[Any], _T],
        vrs: Iterable[int],
    ) -> list[_T]:
        """``function`` (``getBoolean``, ...) reading ``vrs``, the variables of ``allowed``
        (those of FMI type ``kind``), each value made that type by ``coerce``; another value
        reference is logged as an error and reads as the type's zero."""
        values = self._values
        if not allowed.issuperset(vrs):
            self.log(
                f"{function}: value references {list(vrs)} include a non-{kind} variable",
                Fmi2Status.error,
            )
        return [coerce(values[vr] if vr in allowed else 0) for vr in vrs]

    def get_boolean(self, vrs: Iterable[int]) -> list[bool]:
        return self._get_all("getBoolean", "Boolean", self._boolean_vrs, bool, vrs)

    def get_integer(self, vrs: Iterable[int]) -> list[int]:
        values = self._get_all("getInteger", "Integer", self._integer_vrs, _as_number, vrs)
        out = []
        for vr, value in zip(vrs, values):
            # An fmi2Integer is a C int: a count beyond it (an encoder of a wheel turned 2^31 /
            # cpr times, or offset by a huge bias) has none. pythonfmu would fail converting
            # it; as the native FMU does, the read names the variable (and reads 0).
            if isinstance(value, int) and _INT_MIN <= value <= _INT_MAX:
                out.append(value)
            else:
                self.log(
                    f"getInteger: {self.TABLE[vr].name} = {value!r} is not a 32-bit integer "
                    f"at t = {self._time!r}",
                    Fmi2Status.error,
                )
                out.append(0)
        return out

    def get_string(self, vrs: Iterable[int]) -> list[str]:
        self.log(
            f"getString: value references {list(vrs)}: this FMU has no String", Fmi2Status.error
        )
        return ["" for _ in vrs]

    # -- life cycle --------------------------------------------------------------------------

    def setup_experiment(
        self, start_time: float, stop_time: float | None, tolerance: float | None
    ) -> None:
        if self._phase != INSTANTIATED:
            self._reject(f"setupExperiment called in {PHASE_NAME[self._phase]}")
            return
        if not math.isfinite(start_time):
            self._reject(f"setupExperiment: startTime = {start_time!r} is not finite")
            return
        self._time = start_time

    def enter_initialization_mode(self) -> None:
        if self._phase != INSTANTIATED:
            self._reject(f"enterInitializationMode called in {PHASE_NAME[self._phase]}")
            return
        self._phase = INITIALIZING

    def exit_initialization_mode(self) -> None:
        if self._phase != INITIALIZING:
            self._reject(f"exitInitializationMode called in {PHASE_NAME[self._phase]}")
            return
        self._phase = STEPPING
        self._initialize()

    def terminate(self) -> None:
        self._phase = TERMINATED

    def do_step(self, current_time: float, step_size: float) -> bool:
        # The checks are written out (no property, no abs/max/isfinite calls): this is the hot
        # path of every co-simulation, and each call costs about as much as a comparison.
        if self._phase != STEPPING or self._failure is not None:
            return self._refuse_step()
        if not 0.0 < step_size <= MAX_STEP_SIZE:  # NaN fails both comparisons
            self.log(
                f"doStep rejected: communicationStepSize = {step_size!r}; valid: "
                f"0 < step size <= {MAX_STEP_SIZE:g} s",
                Fmi2Status.error,
            )
            return False
        # Masters compute communication points in their own arithmetic: accept a lag of
        # 1e-9 max(1, |t|). Within 1e-9, the common case, the slack need not be computed.
        last = self._time
        lag = current_time - last
        if not -1e-9 <= lag <= 1e-9:  # NaN fails too
            slack = 1e-9 * (last if last > 1.0 else (-last if last < -1.0 else 1.0))
            if not -slack <= lag <= slack:
                self.log(
                    f"doStep rejected: currentCommunicationPoint = {current_time!r}, but the "
                    f"last step ended at {self._time!r}",
                    Fmi2Status.error,
                )
                return False
        if not self._step(current_time, step_size):
            return False
        self._time = current_time + step_size
        return True

    def _refuse_step(self) -> bool:
        if self._phase == TERMINATED:
            self.log(
                "doStep rejected: the instance is terminated (fmi2Reset starts it anew)",
                Fmi2Status.error,
            )
        elif self._phase != STEPPING:
            self.log(
                f"doStep rejected: the instance is in {PHASE_NAME[self._phase]}, "
                "not in step mode (call exitInitializationMode first)",
                Fmi2Status.error,
            )
        else:
            self.log(f"doStep refused: an earlier call failed: {self._failure}", Fmi2Status.error)
        return False

    # -- FMU state -----------------------------------------------------------------------------

    def _state_extra(self) -> dict[str, Any]:
        """The subclass's fields of the FMU state (names ``STATE_FIELDS``)."""
        return {}

    def _parse_state_extra(self, state: dict[str, Any], header: StateHeader) -> Callable[[], None]:
        """Check the subclass's fields of ``state`` (the common ones are already checked and
        given in ``header``); raise ``ValueError`` naming a bad field, else return what applies
        them."""
        return lambda: None

    def _get_fmu_state(self) -> dict[str, Any]:
        """A copy of everything a later step depends on, as plain JSON-able data, so that the
        serialization (JSON, floats written with repr) round-trips it bit for bit."""
        state: dict[str, Any] = {
            "format": self.STATE_FORMAT,
            "values": list(self._values),
            "phase": self._phase,
            "failure": self._failure,
            "time": self._time,
        }
        state.update(self._state_extra())
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            apply = self._parse_state(state)
        except ValueError as error:
            problem = str(error)
        except Exception as error:  # pythonfmu would turn a raise into fmi2Fatal
            problem = f"a malformed state ({type(error).__name__}: {error!s:.200})"
        else:
            apply()
            return
        self._reject(f"setFMUstate rejected: {problem}")

    def _parse_state(self, state: object) -> Callable[[], None]:
        if not isinstance(state, dict):
            raise ValueError(f"not a state of {self.modelName}")
        if set(state) == {"invalid"}:
            raise ValueError(str(state["invalid"]))
        tag = state.get("format")
        if tag != self.STATE_FORMAT:
            raise ValueError(
                f"format {tag!r:.80}, expected {self.STATE_FORMAT!r} (a state of "
                f"another FMU or layout is not a state of {self.modelName})"
            )
        expected = (*_COMMON_STATE_FIELDS, *self.STATE_FIELDS)
        missing = [f for f in expected if f not in state]
        unknown = sorted(str(f) for f in state if f not in expected)
        if missing or unknown:
            raise ValueError(
                f"missing fields {missing}, unknown fields {unknown!s:.200}; "
                f"valid: exactly {list(expected)}"
            )
        values = self._parse_values(state["values"])
        phase = state["phase"]
        if isinstance(phase, bool) or not isinstance(phase, int) or not 0 <= phase < 4:
            raise ValueError(
                f"phase = {phase!r:.80}; valid: an integer 0..3 ({', '.join(PHASE_NAME)})"
            )
        failure = state["failure"]
        if failure is not None and not isinstance(failure, str):
            raise ValueError(f"failure = {failure!r:.80}; valid: null or a message")
        time = state["time"]
        if isinstance(time, bool) or not isinstance(time, (int, float)) or not math.isfinite(time):
            raise ValueError(f"time = {time!r:.80}; valid: a finite number")
        time = float(time)
        apply_extra = self._parse_state_extra(state, StateHeader(values, phase, failure, time))

        def apply() -> None:
            self._values, self._phase, self._failure = values, phase, failure
            self._time = time
            apply_extra()

        return apply

    def _parse_values(self, values: object) -> list[float | bool]:
        """The ``values`` field: one per variable, each of its type and within the table's
        checks (as ``setReal`` applies them)."""
        table = self.TABLE
        if not isinstance(values, list) or len(values) != len(table):
            size = len(values) if isinstance(values, list) else type(values).__name__
            raise ValueError(
                f"values: {size} entries; valid: a list of {len(table)}, one per variable"
            )
        parsed: list[float | bool] = []
        for var, value in zip(table, values, strict=True):
            if var.type == "Boolean":
                if not isinstance(value, bool):
                    raise ValueError(f"values: {var.name} = {value!r:.80}; valid: true or false")
                parsed.append(value)
                continue
            if var.type == "Integer":
                if isinstance(value, bool) or not isinstance(value, int):
                    raise ValueError(
                        f"values: {var.name} = {value!r:.80}; valid: {var.valid_range()}"
                    )
                problem = var.check(value)
                if problem is not None:
                    raise ValueError(f"values: {problem}")
                parsed.append(value)
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(
                    f"values: {var.name} = {value!r:.80}; valid: a number, {var.valid_range()}"
                )
            problem = var.check(float(value))
            if problem is not None:
                raise ValueError(f"values: {problem}")
            parsed.append(float(value))
        return parsed

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data: bytes) -> dict[str, Any]:
        # Must not raise (pythonfmu would turn it into fmi2Fatal): bad bytes become a state that
        # _set_fmu_state refuses with the reason. Deep nesting ends in RecursionError.
        try:
            state = json.loads(bytes(data).decode("utf-8"))
        except Exception as error:  # any failure to decode is the same refusal
            return {
                "invalid": f"the serialized state does not decode "
                f"({type(error).__name__}: {error!s:.200})"
            }
        return (
            state
            if isinstance(state, dict)
            else {
                "invalid": f"the serialized state is a JSON {type(state).__name__}, not an object"
            }
        )

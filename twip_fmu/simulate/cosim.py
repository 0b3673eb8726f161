"""Closed-loop co-simulation: the plant FMU and the LQR controller FMU stepped together by fmpy.

The master (``ClosedLoop.run``) instantiates both FMUs with fmpy's ``FMU2Slave`` and steps them at
one fixed communication step ``h``. At each communication point ``t_k = k h``:

1. it reads the plant's states ``y(t_k)`` and the controller's command ``u_k``;
2. it records the row ``t_k``: references, command, disturbance, states (the command and the
   disturbance are what the plant holds over ``[t_k, t_k + h]``);
3. it sets the plant's ``tau_L``, ``tau_R`` to ``u_k + d(t_k)`` (``d``: a disturbance torque),
   and the controller's inputs to ``y(t_k)`` and the references ``r(t_k)``;
4. it steps both from ``t_k`` to ``t_k + h``.

Two masters run these steps, with the same calls in the same order and the same table bit for
bit: this module's Python loop through fmpy's wrappers, and, when both FMUs are native (no
pythonfmu FMU, whose own per-call cost dwarfs the master's), a compiled C loop on the same fmpy
instances (``twip_fmu.simulate.cmaster``: gcc at first use; 40-70 times less per step than fmpy's
wrappers). ``choose_master`` picks one (``master="auto"``, the default; ``"python"`` or
``"compiled"`` to insist); without gcc the Python master runs, and ``CosimResult.master`` and
this module's logger say which ran and why.

The controller outputs at ``t_k + h`` the command computed from its inputs at ``t_k`` (one step
of delay, ``controller_slave``), so the order of the two ``doStep`` calls does not matter; the
first command is computed in its initialization mode from the plant's initial states.
References and disturbances are functions of time sampled at the communication points; their
jumps must lie on them.

Closed-loop scenarios (``scenarios/closed_loop/*.toml``) name the plant's start values, the
controller's mode, weights and torque limit (the master designs the LQR for the plant's
parameters and sets the gains as the controller FMU's start values), the references, a
disturbance, and what to plot::

    title = "Balance recovery from phi0 = 0.1 rad"
    stop_time = 5.0                       # [s], an integer multiple of step
    step = 0.001                          # [s], the communication step
    parameters = "../params/table1.ssv"   # optional SSP parameter set of the plant
    [start]                               # plant start values (states, parameters)
    phi = 0.1
    [controller]                          # all optional
    mode = "position"                     # or "speed"
    tau_max = 15.0                        # [N.m] a wheel
    weights = { phi = 100.0 }             # fields of control.Weights
    [references]                          # x_ref, v_ref, psi_ref: a constant or a shape
    psi_ref = { shape = "step", start = 3.0, height = 1.5707963 }
    [disturbance]                         # tau_L, tau_R added to the command at the plant
    tau_R = { shape = "pulse", start = 1.0, duration = 0.1, amplitude = 10.0 }
    [[plot]]                              # panels, variables of one unit
    variables = ["phi"]
    [summary]
    settle_from = 1.0                     # settling time counted from here (default 0)

Shapes are those of the plant's scenarios (``twip_fmu.simulate.scenario.SHAPES``: step, pulse, ramp,
sine). ``run_closed_loop`` writes ``<out>/<name>.csv`` and ``<out>/<name>.png`` and summarises
settling time (``|phi| < 0.002 rad``), peak tilt, peak torque and final errors, beside the
linear prediction of the design (``control.LqrDesign.predict``).
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twip_fmu.analysis.linearize import parameters_from
from twip_fmu.build.controller import DEFAULT_CONTROLLER_FMU as DEFAULT_CONTROLLER
from twip_fmu.build.fmu import DEFAULT_OUTPUT as DEFAULT_PLANT
from twip_fmu.control.lqr import LOOP_COLUMNS, PHI_SETTLED, LqrDesign, Signal, settling_time
from twip_fmu.model.controller_variables import COMMANDS, CONTROLLER_BY_NAME, MEASURED, REFERENCES
from twip_fmu.model.physics import Parameters
from twip_fmu.model.variables import BY_NAME, PARAMETERS

# ``instantiate`` and ``_FMI2_ERROR`` stay importable from here, where their callers take them.
from twip_fmu.simulate.instance import FMI2_ERROR as _FMI2_ERROR
from twip_fmu.simulate.instance import Port, logged_errors
from twip_fmu.simulate.instance import instantiate as instantiate
from twip_fmu.simulate.timegrid import grid_steps

#: Plant outputs recorded besides the measured states.
PLANT_EXTRA = ("X", "Y", "E", "fallen")
COLUMNS = (*LOOP_COLUMNS, *PLANT_EXTRA)
DISTURBED = ("tau_L", "tau_R")
_LOG = logging.getLogger(__name__)


class CosimError(RuntimeError):
    """An FMU refused a call during the co-simulation; the message has what it logged."""


def column_unit(name: str) -> str:
    """Unit of a result column."""
    if name.startswith("d_tau_"):
        return "N.m"
    var = CONTROLLER_BY_NAME.get(name) if name not in BY_NAME else BY_NAME[name]
    return (var.unit if var is not None else None) or ""


# ---------------------------------------------------------------------------------------------
# The master


MasterChoice = Literal["auto", "python", "compiled"]


@dataclass(frozen=True)
class Master:
    """The master that runs a co-simulation's steps, and why that one."""

    kind: Literal["python", "compiled"]
    reason: str


def is_python_fmu(port: Port) -> bool:
    """A pythonfmu FMU (its ``resources/slavemodule.txt``), as opposed to a native one."""
    folder = getattr(port.fmu, "unzipDirectory", None)
    return folder is not None and (Path(folder) / "resources" / "slavemodule.txt").is_file()


_SAID: set[Master] = set()


def choose_master(plant: Port, controller: Port, master: MasterChoice = "auto") -> Master:
    """``"auto"``: the compiled master when both FMUs are native, fmpy logs no calls and gcc
    compiled it, else the Python master; ``"python"``; ``"compiled"`` (whatever the FMUs are; a
    ``RuntimeError`` if it cannot be compiled). The first choice of each kind is logged."""
    from twip_fmu.simulate.cmaster import compiled_master

    if master not in ("auto", "python", "compiled"):
        raise ValueError(f"master {master!r}: valid are 'auto', 'python', 'compiled'")
    if master == "python":
        chosen = Master("python", "the Python master, as asked")
    elif master == "compiled":
        compiled = compiled_master()
        if compiled.library is None:
            raise RuntimeError(f"no compiled master: {compiled.reason}")
        chosen = Master("compiled", compiled.reason)
    else:
        python = [
            who for who, p in (("plant", plant), ("controller", controller)) if is_python_fmu(p)
        ]
        logged = [
            who
            for who, p in (("plant", plant), ("controller", controller))
            if getattr(p.fmu, "fmiCallLogger", None) is not None
        ]
        if python:
            chosen = Master("python", f"the Python master: {' and '.join(python)} pythonfmu")
        elif logged:
            chosen = Master(
                "python", f"the Python master: fmpy logs the {' and '.join(logged)}'s calls"
            )
        else:
            compiled = compiled_master()
            kind: Literal["python", "compiled"] = (
                "python" if compiled.library is None else "compiled"
            )
            chosen = Master(
                kind,
                compiled.reason if compiled.library else f"the Python master: {compiled.reason}",
            )
    if chosen not in _SAID:
        _SAID.add(chosen)
        _LOG.info("closed loop: %s", chosen.reason)
    return chosen


def drive(
    plant: Port,
    controller: Port,
    *,
    stop_time: float,
    step: float,
    plant_starts: Mapping[str, float] | None = None,
    controller_starts: Mapping[str, float | bool] | None = None,
    references: Mapping[str, Signal] | None = None,
    disturbance: Mapping[str, Signal] | None = None,
    stop_on_fall: bool = False,
    master: Master | MasterChoice = "auto",
) -> np.ndarray:
    """Initialize two freshly instantiated (or reset) FMUs and co-simulate them from 0 to
    ``stop_time`` as the module docstring says; return the table ``time`` and ``COLUMNS``, up to
    the first fallen point with ``stop_on_fall``. ``master``: a ``choose_master`` result or its
    argument. An FMU's refusal raises fmpy's ``FMICallException`` (from either master); the
    instances are left to the caller, to free or to reset."""
    if not isinstance(master, Master):
        master = choose_master(plant, controller, master)
    n = grid_steps(stop_time, step)
    refs = _signals(references, REFERENCES, "references")
    dist = _signals(disturbance, DISTURBED, "disturbance")
    out = np.zeros(n + 1, dtype=[("time", np.float64)] + [(c, np.float64) for c in COLUMNS])
    plant.start(plant_starts or {}, tolerance=plant.tolerance)
    plant.fmu.exitInitializationMode()
    controller.start(controller_starts or {})

    plant_vrs = [plant.vr[v] for v in (*MEASURED, "X", "Y", "E")]
    fallen_vr = [plant.vr["fallen"]]
    torque_in = [plant.vr[v] for v in COMMANDS]
    command_vrs = [controller.vr[v] for v in COMMANDS]
    saturated_vr = [controller.vr["saturated"]]
    controller_in = [controller.vr[v] for v in (*MEASURED, *REFERENCES)]
    get_plant, get_fallen = plant.fmu.getReal, plant.fmu.getBoolean
    get_command, get_saturated = controller.fmu.getReal, controller.fmu.getBoolean
    set_torque, set_controller = plant.fmu.setReal, controller.fmu.setReal
    step_plant, step_controller = plant.fmu.doStep, controller.fmu.doStep

    y = get_plant(plant_vrs)
    set_controller(controller_in, [*y[:6], *(f(0.0) for f in refs)])
    controller.fmu.exitInitializationMode()
    if master.kind == "compiled":
        return _compiled_steps(
            plant.fmu,
            controller.fmu,
            {
                "plant_out": plant_vrs,
                "fallen": fallen_vr,
                "torques": torque_in,
                "commands": command_vrs,
                "saturated": saturated_vr,
                "controller_in": controller_in,
            },
            n=n,
            step=step,
            stop_on_fall=stop_on_fall,
            signals=(refs, dist),
            out=out,
        )
    for k in range(n + 1):
        t = k * step  # the products fmpy's own loop computes
        y = get_plant(plant_vrs)
        fallen = get_fallen(fallen_vr)[0]
        u = get_command(command_vrs)
        r = [f(t) for f in refs]
        d = [f(t) for f in dist]
        out[k] = (
            t,
            *r,
            *u,
            float(get_saturated(saturated_vr)[0]),
            *d,
            *y[:6],
            *y[6:],
            float(fallen),
        )
        if k == n or (fallen and stop_on_fall):
            return out[: k + 1]
        set_torque(torque_in, [u[0] + d[0], u[1] + d[1]])
        set_controller(controller_in, [*y[:6], *r])
        step_plant(t, step)
        step_controller(t, step)
    raise AssertionError("unreachable: the loop returns at k == n")


def _compiled_steps(
    plant: Any,
    controller: Any,
    vrs: dict[str, list[int]],
    *,
    n: int,
    step: float,
    stop_on_fall: bool,
    signals: tuple[list[Signal], list[Signal]],
    out: np.ndarray,
) -> np.ndarray:
    """``drive``'s loop in the compiled master: the signals sampled where the Python loop
    samples them (``k * step``, which ``np.arange(n + 1) * step`` reproduces bit for bit)."""
    from twip_fmu.simulate.cmaster import compiled_master, run_loop

    library = compiled_master().library
    assert library is not None  # choose_master picked it
    points = (np.arange(n + 1, dtype=np.float64) * step).tolist()
    sampled = []
    for functions in signals:
        table = np.zeros((n + 1, len(functions)))
        for j, f in enumerate(functions):
            if f is not _zero:  # the common case: no call per point needed
                table[:, j] = [f(t) for t in points]
        sampled.append(table)
    rows = run_loop(
        library,
        plant,
        controller,
        vrs=vrs,
        n=n,
        step=step,
        stop_on_fall=stop_on_fall,
        references=sampled[0],
        disturbance=sampled[1],
        out=out,
    )
    return out[:rows]


def fall_time_of(table: np.ndarray) -> float | None:
    """The first time of a loop's result ``table`` at which the plant reports ``fallen``."""
    fallen = np.flatnonzero(table["fallen"])
    return float(table["time"][fallen[0]]) if len(fallen) else None


def settled_time_of(
    table: np.ndarray, start: float, threshold: float = PHI_SETTLED
) -> float | None:
    """The settling time of the tilt of a loop's result ``table`` (``settling_time`` after
    ``start``); ``None`` if the plant fell or never settled."""
    if np.any(table["fallen"]):
        return None
    return settling_time(table["time"], table["phi"], threshold=threshold, start=start)


def peak_of(table: np.ndarray, *names: str) -> tuple[float, float]:
    """``(time, value)`` of the largest magnitude among the columns ``names`` of a loop's
    result ``table`` (on a tie, the first column's and the earliest)."""
    peak = (0.0, 0.0)
    for i, name in enumerate(names):
        values = table[name]
        at = int(np.argmax(np.abs(values)))
        if i == 0 or abs(values[at]) > abs(peak[1]):
            peak = (float(table["time"][at]), float(values[at]))
    return peak


@dataclass(frozen=True)
class CosimResult:
    """A co-simulation: ``result`` has ``time`` and ``COLUMNS`` (Booleans as 0.0/1.0), one row
    per communication point; ``messages`` are the FMUs' log lines ``(fmu, status, text)``."""

    result: np.ndarray
    messages: tuple[tuple[str, int, str], ...]
    #: Which master ran the steps, and why (``choose_master``).
    master: Master = Master("python", "the Python master")

    @property
    def fall_time(self) -> float | None:
        """The first communication point at which the plant reports ``fallen``."""
        return fall_time_of(self.result)


def built_parameters(plant_md: Any) -> Parameters:
    """The parameters a plant FMU was built with: the start values in its model description."""
    names = {p.name for p in PARAMETERS}
    return Parameters().with_values(
        {v.name: float(v.start) for v in plant_md.modelVariables if v.name in names}
    )


class ClosedLoop:
    """The plant and the controller FMU, unzipped once, for any number of runs."""

    def __init__(
        self, plant: Path | str = DEFAULT_PLANT, controller: Path | str = DEFAULT_CONTROLLER
    ) -> None:
        from fmpy import extract, read_model_description

        self.paths = (Path(plant), Path(controller))
        for p in self.paths:
            if not p.is_file():
                raise FileNotFoundError(
                    f"{p}: no such FMU (build it with `twip-fmu build` / "
                    "`twip-fmu build-controller`)"
                )
        self._tmp = Path(tempfile.mkdtemp(prefix="twip_cosim_"))
        try:
            self._unzipped = tuple(
                extract(str(p), str(self._tmp / name))
                for p, name in zip(self.paths, ("plant", "controller"), strict=True)
            )
            self.plant_md, self.controller_md = (read_model_description(u) for u in self._unzipped)
        except BaseException:
            # Not a valid FMU, or Ctrl-C while unzipping: nothing may stay behind.
            self.close()
            raise

    def close(self) -> None:
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> ClosedLoop:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def plant_parameters(self, starts: Mapping[str, float] | None = None) -> Parameters:
        """The parameters the plant runs with: its start values, then ``starts``."""
        return parameters_from(starts or {}, built_parameters(self.plant_md))

    def run(
        self,
        *,
        stop_time: float,
        step: float = 1e-3,
        plant_starts: Mapping[str, float] | None = None,
        controller_starts: Mapping[str, float | bool] | None = None,
        references: Mapping[str, Signal] | None = None,
        disturbance: Mapping[str, Signal] | None = None,
        stop_on_fall: bool = False,
        master: MasterChoice = "auto",
    ) -> CosimResult:
        """Co-simulate from 0 to ``stop_time`` (the module docstring's step); with
        ``stop_on_fall`` the result ends at the first point where the plant has fallen;
        ``master`` as ``choose_master`` takes it."""
        messages: list[tuple[str, int, str]] = []

        def sink(label: str) -> Callable[[int, str], None]:
            return lambda status, text: messages.append((label, status, text))

        plant = Port.open(self._unzipped[0], self.plant_md, "plant", sink("plant"))
        try:
            controller = Port.open(
                self._unzipped[1], self.controller_md, "controller", sink("controller")
            )
        except Exception:
            plant.close()
            raise
        from fmpy.fmi1 import FMICallException

        try:
            chosen = choose_master(plant, controller, master)
            out = drive(
                plant,
                controller,
                stop_time=stop_time,
                step=step,
                plant_starts=plant_starts,
                controller_starts=controller_starts,
                references=references,
                disturbance=disturbance,
                stop_on_fall=stop_on_fall,
                master=chosen,
            )
        except FMICallException as error:
            logged = logged_errors(messages, _FMI2_ERROR)
            raise CosimError(
                f"{error}; the FMUs logged: {' | '.join(logged) or 'nothing'}"
            ) from None
        finally:
            plant.close()
            controller.close()
        return CosimResult(out, tuple(messages), chosen)


def cosimulate(
    plant: Path | str = DEFAULT_PLANT, controller: Path | str = DEFAULT_CONTROLLER, **run: Any
) -> CosimResult:
    """One run of ``ClosedLoop(plant, controller).run(**run)``."""
    with ClosedLoop(plant, controller) as loop:
        return loop.run(**run)


def _signals(signals: Mapping[str, Signal] | None, names: Sequence[str], what: str) -> list[Signal]:
    signals = dict(signals or {})
    unknown = sorted(set(signals) - set(names))
    if unknown:
        raise KeyError(f"{what}: unknown {unknown}; valid: {', '.join(names)}")
    return [signals.get(name, _zero) for name in names]


def _zero(_t: float) -> float:
    return 0.0


# ---------------------------------------------------------------------------------------------
# Recovery from an initial tilt


def recovered(result: np.ndarray) -> bool:
    """Upright (``|phi| < PHI_SETTLED``, staying so) at the end, never fallen."""
    return not np.any(result["fallen"]) and settling_time(result["time"], result["phi"]) is not None


@dataclass(frozen=True)
class RecoveryLimit:
    """Bisection result: recovers from ``recovers`` rad, falls (or does not settle) from
    ``fails`` rad, ``fails - recovers <= tolerance``."""

    recovers: float
    fails: float
    runs: int


def largest_recoverable_tilt(
    loop: ClosedLoop,
    design: LqrDesign,
    *,
    step: float = 1e-3,
    horizon: float = 8.0,
    bracket: tuple[float, float] = (0.1, 1.5),
    tolerance: float = 1e-3,
) -> RecoveryLimit:
    """The largest initial tilt (at rest, upright references) from which ``design`` with its
    torque limit brings the nonlinear plant back upright within ``horizon``: bisection on the
    co-simulation, assuming (and checking at the ends of ``bracket``) one change of outcome."""
    starts = design.fmu_start_values()

    def ok(phi0: float) -> bool:
        r = loop.run(
            stop_time=horizon,
            step=step,
            plant_starts={"phi": phi0},
            controller_starts=starts,
            stop_on_fall=True,
        )
        return recovered(r.result)

    lo, hi = bracket
    if not ok(lo) or ok(hi):
        raise ValueError(f"the bracket {bracket} does not contain the limit")
    runs = 2
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        runs += 1
    return RecoveryLimit(lo, hi, runs)

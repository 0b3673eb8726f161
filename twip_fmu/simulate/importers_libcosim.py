"""The plant and the closed loop in libcosim (OSP), through libcosimpy.

Part of :mod:`twip_fmu.simulate.importers` (which re-exports these names; its docstring states
the experiment and the samples returned).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from twip_fmu.build.ssp import COMPONENT, CONTROLLER_COMPONENT
from twip_fmu.model.controller_variables import COMMANDS
from twip_fmu.model.variables import VALUE_REFERENCE
from twip_fmu.simulate import importers_base as base

_NS_PER_S = 1_000_000_000


# -- libcosim --------------------------------------------------------------------------------


def run_libcosim(
    path: Path,
    run: base.Run,
    outputs: Sequence[str] = base.REAL_OUTPUTS,
    value_references: Mapping[str, int] = VALUE_REFERENCE,
) -> base.Result:
    """The experiment in libcosim: an ``.fmu`` alone, or an ``.ssp`` with its parameter set
    (``value_references``: the FMU's, the torque plant's by default).

    libcosim applies the first parameter set bound to a component, but only its parameters and
    inputs; ``run.starts`` are set as initial values after it, so they win. ``run.inputs`` go
    through an override manipulator, libcosim's way of setting a variable while stepping.
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    # libcosimc logs every FMI call at debug level by default; warnings (an ignored parameter
    # set entry, a failing step) still show. The level is process-wide.
    log_output_level(CosimLogLevel.WARNING)
    path = Path(path)
    step_ns = round(run.step_size * _NS_PER_S)
    if path.suffix == ".ssp":
        execution = CosimExecution.from_ssp_file(str(path), step_size=step_ns)
        index = execution.slave_index_from_instance_name(COMPONENT)
    else:
        execution = CosimExecution.from_step_size(step_size=step_ns)
        index = execution.add_local_slave(
            CosimLocalSlave(fmu_path=str(path), instance_name=COMPONENT)
        )
    if index < 0:
        raise base.ImporterError(f"libcosim could not load {path}")
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    for name, value in run.starts.items():
        if not execution.real_initial_value(index, value_references[name], value):
            raise base.ImporterError(f"libcosim refused the initial value {name} = {value!r}")
    if run.inputs:
        override = CosimManipulator.create_override()
        execution.add_manipulator(override)
        override.slave_real_values(
            index, [value_references[n] for n in run.inputs], list(run.inputs.values())
        )
    vrs = [value_references[n] for n in outputs]
    times, rows = [], []
    for _ in range(run.steps):
        if not execution.step():
            raise base.ImporterError(f"libcosim failed a step: {execution.status()}")
        times.append(execution.status().current_time / _NS_PER_S)
        rows.append(observer.last_real_values(index, vrs))
    return base._result(times, rows, outputs)


def run_libcosim_closed_loop(
    ssp: Path,
    run: base.Run,
    outputs: Sequence[str] = base.REAL_OUTPUTS,
    controller_outputs: Sequence[str] = COMMANDS,
) -> base.Result:
    """A closed-loop SSP (``ssp.build_closed_loop_ssp``: the torque loop or the motor loop) in
    libcosim.

    ``run.starts`` are the plant's initial values (set after its parameter set, each with its
    connector's type: the motor plant's ``seed`` is an Integer); ``run.inputs`` must be empty.
    Returns the plant's ``outputs`` and the controller's ``controller_outputs`` (default: the
    torque commands) after each step, ``t = h, ..., stop_time``, any FMI type as floats. Both
    are read from their own component: libcosim samples a component after its step and before
    the connections are transferred, so the plant's own ``tau_L`` would show the torque of the
    step before. Value references come from libcosim's own view of each FMU.

    libcosim keeps a pythonfmu library it loaded mapped until the process exits, where
    pythonfmu's own teardown would use freed memory but for ``exit_guard`` (tests/test_exit.py).
    """
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    observed, types = base._observed(ssp, run, outputs, controller_outputs)
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(ssp), step_size=round(run.step_size * _NS_PER_S))
    index = {
        name: execution.slave_index_from_instance_name(name)
        for name in (COMPONENT, CONTROLLER_COMPONENT)
    }
    if min(index.values()) < 0:
        raise base.ImporterError(f"libcosim could not load {ssp}")
    reference = {
        (component, v.name.decode()): int(v.reference)
        for component, i in index.items()
        for v in execution.slave_variables(i)
    }
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    setters = {
        "Real": (execution.real_initial_value, float),
        "Integer": (execution.integer_initial_value, int),
        "Boolean": (execution.boolean_initial_value, bool),
    }
    for name, value in run.starts.items():
        setter, cast = setters[types[(COMPONENT, name)]]
        if not setter(index[COMPONENT], reference[(COMPONENT, name)], cast(value)):
            raise base.ImporterError(f"libcosim refused the initial value {name} = {value!r}")
    getters = {
        "Real": observer.last_real_values,
        "Integer": observer.last_integer_values,
        "Boolean": observer.last_boolean_values,
    }
    # One read per component and type each step: (getter, slave, references, result columns).
    groups = []
    for component in (COMPONENT, CONTROLLER_COMPONENT):
        for kind, getter in getters.items():
            slots = [
                i
                for i, (_, c, n) in enumerate(observed)
                if c == component and types[(c, n)] == kind
            ]
            if slots:
                vrs = [reference[(component, observed[i][2])] for i in slots]
                groups.append((getter, index[component], vrs, slots))
    times, rows = [], []
    for _ in range(run.steps):
        if not execution.step():
            raise base.ImporterError(f"libcosim failed a step: {execution.status()}")
        times.append(execution.status().current_time / _NS_PER_S)
        row = [0.0] * len(observed)
        for getter, slave, vrs, slots in groups:
            for slot, value in zip(slots, getter(slave, vrs), strict=True):
                row[slot] = float(value)
        rows.append(row)
    return base._result(times, rows, [column for column, _, _ in observed])

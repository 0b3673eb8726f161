"""Declarative scenarios and the one runner that executes them against the FMU with fmpy.

A scenario is a small TOML file (see ``scenarios/*.toml``)::

    name = "positive_tilt"              # optional, default the file's stem: the output files
                                        # <out>/<name>.csv, <name>.png and <name>.json
    title = "Tilt test: phi0 = {phi:+g} rad, zero torque"  # {name} fields: the run's values
    stop_time = 2.5                     # [s], an integer multiple of step
    step = 0.001                        # [s], the communication step
    parameters = "params/table1.ssv"    # optional SSP parameter set, relative to this file
    outputs = ["x", "phi", "fallen"]    # optional; default: every output of the FMU
    paper = ["Kane"]                    # optional: compare with paper.REPORTED when the run
                                        # is the paper's test (else a one-line note)
    compare = ["lagrange"]              # optional: models integrated on the same test and
                                        # overlaid: lagrange, paper_printed, paper_autonomous
    note = "..."                        # optional text printed under the summary

    [start]                             # start values (states, parameters), table units
    phi = 1e-4

    [inputs]                            # optional; a missing input is 0 N.m
    tau_L = 0.5                         # a constant, or a shape:
    tau_R = { shape = "pulse", start = 0.1, duration = 0.5, amplitude = 0.5 }
    # or, instead of per-input entries, rows (time, tau_L, tau_R), each held until the next:
    # table = [[0.0, 0.5, 0.5], [0.2, 0.0, 0.0]]

    [[plot]]                            # one panel each
    title = "Tilt"
    variables = ["phi"]                 # the left y axis: variables of one unit
    right = ["x"]                       # optional: a second y axis, variables of one other unit
    x = "time"                          # optional: the x axis, "time" (default) or a variable

    [summary]
    peaks = ["x_dot"]                   # largest |value| and when
    final = ["x"]                       # value at the stop time

    [[hypothesis]]                      # optional: a changed Kane model, integrated alike
    label = "x equation without its coupling term"
    # set the coefficient of a term of Kane's (28), (29) or (30)
    # (twip_fmu.analysis.derivation.kane());
    # a product of x_ddot, psi_ddot, phi_ddot, the speeds and torques, or "1" for the rest
    change = [{ equation = 28, term = "phi_ddot", coefficient = "0" }]
    params = { m_W = 16.2 }             # and/or changed parameters
    distance = "encoder"                # "x" (default) or "encoder": R (theta - phi)
    coupling = 0.191  # N m s/rad per wheel: a viscous body-wheel coupling

The motor FMU. ``plant = "motor"`` (default ``"torque"``: ``dist/TWIP.fmu``) runs the scenario on
``TWIP_motor`` (``dist/TWIP_motor.fmu``, or ``--motor-fmu``; the runner builds nothing): its
``parameters`` file is read against ``ROBOT_VARIABLES``; ``[inputs]`` are ``v_L``, ``v_R`` [V],
``F_push`` [N], ``tau_yaw`` [N.m] (same shapes; a table's rows are ``[time, v_L, v_R, F_push,
tau_yaw]``); ``[start]`` takes its parameters and states (the currents ``i_L``, ``i_R`` too);
``outputs``, ``[[plot]]`` and ``[summary]`` take its outputs (the Integer ``enc_L``, ``enc_R``
as floats) and ``SENSOR_COLUMNS``, which the runner computes from the FMU's states with
``model.robot`` as the FMU samples its sensors: ``gyro_y_exact`` (and every sensor's
``*_exact``: no bias, noise or quantization), ``acc_x_gravity`` (what a motionless IMU reads at
that attitude), ``enc_angle_L_exact`` (``theta_L - phi``). ``paper``, ``compare`` and
``[[hypothesis]]`` are of the torque plant: a motor scenario that asks for them is refused.

The reference check. ``reference_tolerance = 1e-6`` (a motor scenario's default
``DEFAULT_REFERENCE_TOLERANCE``; a torque scenario is checked only when it states one): the
states are integrated again by scipy's DOP853 at rtol 1e-12 (``analysis.reference``:
``simulate_reference`` for the plant, ``simulate_robot`` for the motor FMU, restarting at every
change of the held inputs), and at every communication point before the fall ``max |FMU -
reference| / max(1, max |reference|)`` of each state must stay within it. The summary prints
the largest, ``<name>.json`` every state's; ``twip-fmu simulate`` / ``run-all`` exit with 1
when a run exceeds it (its outputs are written).

A file is UTF-8 TOML of at most ``MAX_FILE_BYTES``; ``name`` (default: the file's stem) is a
plain file-name word (letters, digits, ``_ . -``, not starting with a dot). The output folder is
checked before the run, and the CSV and PNG are written under temporary names and renamed when
both are complete; a run the FMU cannot compute raises :class:`ScenarioRunError` naming the
scenario's most extreme values, and writes nothing.

Each hypothesis is integrated until it falls (at most ``HYPOTHESIS_HORIZON``) and its fall time
and distance are checked against every result of ``paper`` to the digits the paper gives.

Signal shapes (times in s, values in N.m; every shape takes ``offset``, default 0):
``step`` (``start``, ``height``), ``pulse`` (``start``, ``duration``, ``amplitude``), ``ramp``
(``start``, ``duration``, ``height``: linear from ``offset`` to ``offset + height``, then held),
``sine`` (``amplitude``, ``frequency`` [Hz], ``phase`` [rad], ``start``; ``offset`` before).

Input contract. The FMU holds its inputs over each communication step (zero-order hold). The
runner steps on the grid ``k * step`` plus every discontinuity of a signal (a step, a pulse edge,
a table row; one within 1e-9 relative of a grid point is moved onto it), and gives fmpy a table
whose value at each communication point is the signal's value there (right-continuous), with a
repeated time at each discontinuity so fmpy applies the value after it. A smooth shape (ramp,
sine) is therefore sampled at the communication points and held. The ``tau_L``, ``tau_R``
columns of the CSV are these applied values: held from that row's time until the next row.

Precedence of start values: the FMU's own start values, then the scenario's parameter file, then
its ``[start]``, then the ``params`` given to :func:`run_scenario` (the command line's
``--params``). The reference model, the compared models and the hypotheses use the same values.

What a run used is on record: ``<name>.json`` beside the CSV holds every parameter and start
value with where it came from, the inputs, the parameter files and their warnings, and the FMU
(path, SHA-256, GUID, generation tool and date); the summary prints the values that differ from
Table 1 (parameters) and from the FMU's defaults (states). The title's ``{name}`` fields are
filled from the run's values, and values ``params`` changed that the title does not show are
appended to it. ``paper`` results are compared only when the run is the paper's test (its
initial tilt, at rest, zero torque, the Table 1 robot, ``paper.hypotheses.paper_test``);
otherwise the summary says in one line why not. A relative ``parameters`` path is read from the
scenario's own folder; a missing file is an error naming the key and the resolved path.

The package, one concern a module: ``plants`` (the torque plant and the motor FMU), ``format``
(the file format and :func:`load_scenario`), ``schedule`` (the inputs as fmpy sees them, the
result table), ``result`` (the result and its summary), ``check`` (the reference check and the
paper's step on a finished run), ``run`` (:func:`run_scenario`). Import from the package: its
names are these modules', re-exported.
"""

# Names the module had before it was a package, which callers still import from here.
from twip_fmu.analysis.reference import simulate_reference
from twip_fmu.io.files import ScenarioError, ScenarioRunError, extreme_values
from twip_fmu.simulate.scenario.check import reference_check
from twip_fmu.simulate.scenario.format import (
    DEFAULT_REFERENCE_TOLERANCE,
    TITLE_FIELDS,
    Panel,
    Scenario,
    ScenarioBase,
    load_scenario,
    panels_key,
    scenario_files,
)
from twip_fmu.simulate.scenario.plants import (
    DEFAULT_FMU,
    DEFAULT_OUT,
    MODELS,
    MOTOR,
    MOTOR_DIR,
    SCENARIO_DIR,
    SENSOR_COLUMNS,
    SHIPPED,
    SHIPPED_MOTOR,
    TORQUE,
    Model,
    unit_of,
)
from twip_fmu.simulate.scenario.result import FALL_LOG, Fall, ReferenceCheck, ScenarioResult
from twip_fmu.simulate.scenario.run import (
    record_head,
    run_record,
    run_scenario,
    signal_record,
    values_record,
)
from twip_fmu.simulate.scenario.schedule import (
    InputSchedule,
    column_names,
    input_schedule,
    result_table,
)

__all__ = [
    "DEFAULT_FMU",
    "DEFAULT_OUT",
    "DEFAULT_REFERENCE_TOLERANCE",
    "FALL_LOG",
    "MODELS",
    "MOTOR",
    "MOTOR_DIR",
    "SCENARIO_DIR",
    "SENSOR_COLUMNS",
    "SHIPPED",
    "SHIPPED_MOTOR",
    "TITLE_FIELDS",
    "TORQUE",
    "Fall",
    "InputSchedule",
    "Model",
    "Panel",
    "ReferenceCheck",
    "Scenario",
    "ScenarioBase",
    "ScenarioError",
    "ScenarioResult",
    "ScenarioRunError",
    "column_names",
    "extreme_values",
    "input_schedule",
    "load_scenario",
    "panels_key",
    "record_head",
    "reference_check",
    "result_table",
    "run_record",
    "run_scenario",
    "scenario_files",
    "signal_record",
    "simulate_reference",
    "unit_of",
    "values_record",
]

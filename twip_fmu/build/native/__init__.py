"""The native TWIP FMU: C generated from the derivation, FMI 2.0 Co-Simulation and Model Exchange.

``python -m twip_fmu.build.native.build`` (or ``build.build_native_fmu(path)``) writes
``dist/TWIP_native.fmu``: a binary for linux64 (and win64 when gcc-mingw-w64 is installed) and
the C sources, for hosts that have no Python. Its variables, names, units, value references and
sign conventions are those of ``dist/TWIP.fmu``; the state derivatives ``der(x)`` ... ``der(Y)``
(Model Exchange) follow them, value references 31 to 38 (after the plant variables).

Where the code comes from
-------------------------
* ``codegen``: the equations of motion (``twip_fmu.analysis.derivation.accelerations()``), the
energy and
  the wheel angles become C through sympy's C99 printer, their parameter-only coefficients
  computed once per parameter set; the variable table becomes a C table; DOP853's step and dense
  output are unrolled from scipy's tableau in the same order of operations as the Python FMU's.
* ``c/``: hand-written and physics-free: ``twip_fmi2_common.c`` (the FMI functions, shared with
  the motor FMU, and the parts it includes by concern: ``twip_fmi2_messages.c``,
  ``twip_fmi2_values.c``, ``twip_fmi2_fmu_state.c``, ``twip_fmi2_me_cs.c``; ``twip_fmi2.c``,
  ``twip_motor_fmi2.c`` add what each FMU has of its own and compile it into their translation
  unit), ``twip_solver.c``
  (a port of ``twip_fmu.model.integrator.Dop853``: PI step control, stepping ahead with dense
  output,
  restart on an input change, Illinois location of the fall), and the FMI 2.0 headers of
  modelica/fmi-standard v2.0.5 (BSD 2-clause, ``c/third_party/LICENSE-fmi-standard.txt``).
* ``model_description``: ``twip_fmu.build.model_description.build_model_description`` with Model
  Exchange added (derivatives, ``ModelStructure/Derivatives``, one event indicator).

Contract
--------
Co-Simulation is the Python FMU's step contract (README, "Step contract"): inputs held over a
step, DOP853 at the ``fmi2SetupExperiment`` tolerance (else 1e-10), the fall located to ~1e-13 s,
then ``phi = +-pi/2`` exactly, speeds 0, ``fallen`` true and the states frozen until
``fmi2Reset``. Same tolerance, same steps: the two FMUs agree to ~1e-13. Model Exchange gives the
importer's integrator the derivatives and the event indicator ``pi/2 - |phi|`` (1 once fallen);
``fmi2NewDiscreteStates`` at its zero rests the body on the ground as above.

Differences from the pythonfmu FMU, all where pythonfmu cannot do better:

* a rejected value (out of range, non-finite, a fixed parameter or a state after
  initialization, a calculated output, an unknown value reference) makes ``fmi2SetReal`` return
  ``fmi2Error`` at once, with the Python FMU's message word for word; the value is not applied
  and every later ``fmi2DoStep`` returns ``fmi2Error`` with that reason, until ``fmi2Reset`` or
  ``fmi2SetFMUstate`` with a state saved before. (pythonfmu can only log and return ``fmi2OK``;
  its next step returns ``fmi2Discard``.) A refused ``fmi2DoStep`` argument (step size, wrong
  communication point, wrong phase) returns ``fmi2Discard`` and changes nothing, as in Python;
* errors and warnings reach the logger even with ``loggingOn = fmi2False``;
* the FMU state is the whole instance as plain data, solver internals included; serialized, it
  carries the FMU's GUID and a checksum and is accepted only by the same build.

Bounded work, no silent NaN
---------------------------
No value, start value, tolerance or FMU state makes a call fail to return. A tolerance below
``twip_fmu.integrator.MIN_TOLERANCE`` (1e-14) is raised to it with a warning. A step that cannot
be computed returns ``fmi2Error`` and fails the instance, logging ``doStep failed at t = ...``
with the cause: derivatives, error estimate or a new state not finite (an overflow: the message
lists the derivatives that are not finite and the variables of extreme magnitude, beyond 1e100 or
below 1e-100), step size underflow, or more than ``MAX_STEP_ATTEMPTS`` (1e6) step attempts in one
call (with the step size and the tolerance); at about 0.7 us an attempt, no ``fmi2DoStep``
takes more than about a second. Huge-but-finite parameters stay legal (the variable table has no
upper bounds): they fail the step, not ``fmi2SetReal``. ``fmi2LastSuccessfulTime`` is then the
end of the last step that succeeded. A calculated output or derivative that is not finite
(``fmi2GetReal``, ``fmi2GetDerivatives``, ``fmi2GetEventIndicators``) makes that read return
``fmi2Error`` with the same diagnosis; a read does not fail the instance.
``fmi2SetContinuousStates`` refuses NaN and inf as ``fmi2SetReal`` does (the instance fails).

``fmi2SetFMUstate`` and ``fmi2DeSerializeFMUstate`` check every field of a state as strictly as
``fmi2SetReal`` checks a value: the build (GUID), type and phase; parameters and inputs through
the variable table's ranges, start values too before initialization; states, time and solver
fields finite and consistent (tolerances in range, step sizes in (0, 0.25], flags 0 or 1, counts
whole, the dense output finite, the solver's key the state's right-hand side, a fallen body on
the ground); the coefficients equal to those of the parameters. A bad state is refused with
``fmi2Error`` and the field's name, and the instance is left as it was.
"""

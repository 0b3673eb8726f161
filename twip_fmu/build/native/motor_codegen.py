"""Generate the native motor FMU's (``TWIP_motor_native``) model sources from the derivation.

``twip_model.h`` / ``twip_model.c`` for the robot of ``twip_fmu.model.robot``, none edited by hand:

* the accelerations are ``twip_fmu.analysis.robot_derivation.robot_accelerations()``, ``M^-1 f``
  in the loads ``T_L, T_R`` (the rotors' electromagnetic torques, ``k_t i``), ``Q_L, Q_R`` (the
  friction torques at the wheels), ``F_push`` and ``tau_yaw``. The loads come first in
  ``twip_derivatives``, from the electrics and the friction as ``robot.held_derivatives``
  computes them (the clamp to ``+-V_max``, the back-EMF, the quasi-static or inductive current,
  ``-b_v w - tau_c tanh(w / omega_c)``): the only lines written here rather than derived, since
  they are branches, not expressions;
* the energy is ``robot_kane().energy``, the IMU ``robot_imu_expressions()`` (the kinematics of
  the mounting point, in the accelerations), the wheel and encoder angles
  ``physics.wheel_angles`` and ``robot.encoder_angles`` evaluated on symbols;
* the variable table is ``ROBOT_VARIABLES`` (Integer variables flagged) plus the ten state
  derivatives ``der(x)`` ... ``der(i_R)``, and a ``TWIP_VR_<name>`` macro per variable.

The header keeps the names the plant's solver needs (``TWIP_N_STATES``, ``TWIP_N_INPUTS``,
``TWIP_PHI``, ``twip_derivatives``), so ``c/twip_solver.c`` and ``codegen.dop853_sources()``
serve both FMUs unchanged. Parameter-only coefficients are computed once per parameter set, as
in ``codegen``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace

import sympy as sp

from twip_fmu.analysis import derivation as dv
from twip_fmu.analysis import robot_derivation as rd
from twip_fmu.build.native.codegen import (
    MESSAGE_SIZE,
    Identity,
    _Coefficients,
    _function_body,
    _kind,
    _limits,
    _split,
    c_double,
    c_string,
    calculated_function,
    variable_table_declarations,
    variable_table_definitions,
)
from twip_fmu.build.native.model_description import Derivative
from twip_fmu.model import physics, robot
from twip_fmu.model.robot_variables import ROBOT_VARIABLES, ROBOT_VR
from twip_fmu.model.variables import Variable

#: The state derivatives of the motor FMU (Model Exchange), after ``ROBOT_VARIABLES``.
MOTOR_DERIVATIVES: tuple[Derivative, ...] = tuple(
    Derivative(
        f"der({v.name})",
        v.name,
        f"{v.unit}2" if str(v.unit).endswith("/s") else f"{v.unit}/s",
        f"Time derivative of {v.name} (Model Exchange)",
    )
    for v in ROBOT_VARIABLES
    if v.initial == "exact"
)
MOTOR_DERIVATIVE_VR: dict[str, int] = {
    d.name: len(ROBOT_VARIABLES) + i for i, d in enumerate(MOTOR_DERIVATIVES)
}

#: The raw parameters the hand-written electrics read, each in a named coefficient slot.
_ELECTRIC = ("V_max", "R_a", "L_a", "b_v", "tau_c", "omega_c", "k_t", "L")


@dataclass(frozen=True)
class MotorExpressions:
    """What the motor C model computes, as sympy expressions in named symbols."""

    states: tuple[sp.Symbol, ...]  #: in the order of ``robot.ROBOT_STATE_NAMES``
    inputs: tuple[sp.Symbol, ...]  #: ``v_L, v_R, F_push, tau_yaw``
    loads: tuple[sp.Symbol, ...]  #: ``robot_derivation.LOAD_SYMBOLS``
    accelerations: tuple[sp.Expr, ...]  #: ``x_ddot, psi_ddot, phi_ddot`` in the loads
    calculated: dict[str, sp.Expr]  #: ``theta_L``, ``theta_R``, ``E``
    encoder_angles: tuple[sp.Expr, sp.Expr]
    imu: tuple[sp.Expr, ...]  #: gyro x, y, z, specific force x, y, z in the accelerations
    parameters: dict[str, sp.Symbol]  #: every parameter symbol by table name


@functools.lru_cache(maxsize=1)
def motor_expressions() -> MotorExpressions:
    """The accelerations, outputs and IMU of the robot, from its derivation."""
    parameters = {
        v.name: sp.Symbol(v.name, real=True) for v in ROBOT_VARIABLES if v.causality == "parameter"
    }
    for s in (*rd.ROBOT_PARAMETER_SYMBOLS, *rd.IMU_SYMBOLS):
        parameters[s.name] = s
    by_name: dict[str, sp.Symbol] = {
        s.name: s for s in (dv.phi, rd.psi, rd.X, rd.Y, *dv.SPEEDS, *rd.LOAD_SYMBOLS)
    }
    for name in robot.ROBOT_STATE_NAMES:
        by_name.setdefault(name, sp.Symbol(name, real=True))
    states = tuple(by_name[n] for n in robot.ROBOT_STATE_NAMES)
    inputs = (sp.Symbol("v_L", real=True), sp.Symbol("v_R", real=True), rd.F_push, rd.tau_yaw)
    table_inputs = [v.name for v in ROBOT_VARIABLES if v.causality == "input"]
    if [s.name for s in inputs] != table_inputs:
        raise AssertionError(f"the table's inputs {table_inputs} must be v_L, v_R, F_push, tau_yaw")
    x, psi = states[0], states[1]

    accelerations = tuple(rd.robot_accelerations())
    p = SimpleNamespace(**parameters)
    theta_L, theta_R = physics.wheel_angles(p, x, psi)  # type: ignore[arg-type]
    coefficients = SimpleNamespace(L=parameters["L"], inv_R=1 / parameters["R"])
    enc = robot.encoder_angles(coefficients, states)  # type: ignore[arg-type]
    gyro, specific = rd.robot_imu_expressions()
    calculated = {"theta_L": theta_L, "theta_R": theta_R, "E": rd.robot_kane().energy}
    known = {*states, *inputs, *rd.LOAD_SYMBOLS, *parameters.values(), *dv.ACCELERATIONS}
    for e in (*accelerations, *calculated.values(), *enc, *gyro, *specific):
        if not e.free_symbols <= known:
            raise AssertionError(f"{e} depends on {e.free_symbols - known}")
    return MotorExpressions(
        states=states,
        inputs=inputs,
        loads=rd.LOAD_SYMBOLS,
        accelerations=accelerations,
        calculated=calculated,
        encoder_angles=(enc[0], enc[1]),
        imu=(*gyro, *specific),
        parameters=parameters,
    )


def _trig(states: tuple[sp.Symbol, ...]) -> dict[sp.Expr, sp.Symbol]:
    """``sin``/``cos`` of the angles that change along a run: the hot path computes them once;
    those of parameters (the slope) stay inside the coefficients."""
    out: dict[sp.Expr, sp.Symbol] = {}
    for angle in states[1:3]:  # psi, phi
        out[sp.sin(angle)] = sp.Symbol(f"sin_{angle.name}")
        out[sp.cos(angle)] = sp.Symbol(f"cos_{angle.name}")
    return out


def _array_function(
    signature: Sequence[str],
    array: str,
    exprs: Sequence[sp.Expr],
    unpack: Sequence[tuple[str, str]],
    trig: Mapping[sp.Expr, sp.Symbol],
    first: int = 0,
) -> list[str]:
    """The lines of a C function (its ``signature`` lines) that sets ``array[first + i]`` to
    each of ``exprs``, reading the locals ``unpack``."""
    outputs = [(f"{array}[{first + i}] =", e) for i, e in enumerate(exprs)]
    return [*signature, "{", *_function_body(outputs, unpack, trig), "}", ""]


def _macro(name: str) -> str | None:
    return name if name.replace("_", "").isalnum() else None


def _row(
    var: Variable | Derivative, kind: str, index: int, start: float, integer: bool = False
) -> str:
    if isinstance(var, Derivative):
        limits = ["0", "0", "0", "0.0", "0.0"]
        unit, valid = var.unit, ""
    else:
        limits = _limits(var)
        unit, valid = str(var.unit), var.valid_range()
    fields_ = [
        c_string(var.name),
        kind,
        "1" if integer else "0",
        str(index),
        c_double(float(start)),
        *limits,
        c_string(unit),  # "None" included, as the Python FMU prints it
        c_string(valid),
    ]
    return "    {" + ", ".join(fields_) + "},"


def motor_model_sources(
    identity: Identity, starts: Mapping[str, float] | None = None
) -> dict[str, str]:
    """``twip_model.h`` and ``twip_model.c`` of the motor FMU; ``starts`` replace start values."""
    from twip_fmu.fmu.table_slave import MAX_STEP_SIZE
    from twip_fmu.model.integrator import DEFAULT_TOLERANCE

    starts = dict(starts or {})
    ex = motor_expressions()
    state_index = {s.name: i for i, s in enumerate(ex.states)}
    input_index = {s.name: i for i, s in enumerate(ex.inputs)}
    trig = _trig(ex.states)
    coefficients = _Coefficients()
    accelerations = sp.Matrix(dv.ACCELERATIONS)

    def split(e: sp.Expr, hot: list[sp.Symbol]) -> sp.Expr:
        return _split(e.xreplace(trig), [*trig.values(), *hot], coefficients)

    speeds = list(ex.states[3:6])
    positions = list(ex.states[6:8])
    acc_exprs = [split(e, [*speeds, *ex.loads]) for e in ex.accelerations]
    calc_exprs = {
        n: split(e, [*ex.states[:2], *speeds, *positions]) for n, e in ex.calculated.items()
    }
    enc_exprs = [split(e, list(ex.states[:3])) for e in ex.encoder_angles]
    imu_exprs = [split(e, [*speeds, *accelerations]) for e in ex.imu]
    # The electrics' raw parameters (and 1/R, n_g k_e, n_g k_t as robot.RobotCoefficients
    # computes them) after the derived coefficients.
    P = ex.parameters
    named = {
        **{n: P[n] for n in _ELECTRIC},
        "inv_R": 1 / P["R"],
        "n_ke": P["n_g"] * P["k_e"],
        "n_kt": P["n_g"] * P["k_t"],
    }
    base = len(coefficients.exprs)
    slot = {n: base + i for i, n in enumerate(named)}
    n_coefficients = base + len(named)

    unpack_state = [(s.name, f"y[{i}]") for i, s in enumerate(ex.states)]
    unpack_acc = [(a.name, f"acc[{i}]") for i, a in enumerate(dv.ACCELERATIONS)]
    unpack_loads = [(s.name, f"loads[{i}]") for i, s in enumerate(ex.loads)]

    rows = []
    for var in ROBOT_VARIABLES:
        index = state_index.get(var.name, input_index.get(var.name, -1))
        start = starts.get(var.name, var.start)
        rows.append(_row(var, _kind(var), index, float(start), var.type == "Integer"))
    for der in MOTOR_DERIVATIVES:
        rows.append(_row(der, "TWIP_DERIVATIVE", state_index[der.state], 0.0))
    macros = [
        f"#define TWIP_VR_{name} {vr}"
        for vr, v in enumerate(ROBOT_VARIABLES)
        if (name := _macro(v.name)) is not None
    ]
    n_vars = len(ROBOT_VARIABLES) + len(MOTOR_DERIVATIVES)
    speed_index = [state_index[s.name] for s in speeds]
    header = [
        "/* The TWIP robot with DC motors, sensors, slope and push, for the native motor FMU.",
        "   Generated by twip_fmu/build/native/motor_codegen.py from",
        "   twip_fmu/model/robot_variables.py and twip_fmu/analysis/robot_derivation.py: do not",
        "   edit. */",
        "#ifndef TWIP_MODEL_H",
        "#define TWIP_MODEL_H",
        "",
        f"#define TWIP_MODEL_IDENTIFIER {c_string(identity.model_identifier)}",
        f"#define TWIP_GUID {c_string(identity.guid)}",
        "",
        f"#define TWIP_N_VARIABLES {n_vars} /* the robot's {len(ROBOT_VARIABLES)}, then the "
        "state derivatives */",
        f"#define TWIP_N_TABLE {len(ROBOT_VARIABLES)}",
        f"#define TWIP_N_STATES {len(ex.states)}",
        f"#define TWIP_N_INPUTS {len(ex.inputs)}",
        f"#define TWIP_N_SPEEDS {len(speed_index)}",
        f"#define TWIP_N_COEFFICIENTS {n_coefficients}",
        f"#define TWIP_PHI {state_index['phi']} /* index of the tilt in y */",
        f"#define TWIP_I_L {state_index['i_L']} /* indices of the currents in y */",
        f"#define TWIP_I_R {state_index['i_R']}",
        f"#define TWIP_K_L_A {slot['L_a']} /* L_a's slot in k: > 0, the currents are states */",
        f"#define TWIP_DEFAULT_TOLERANCE {c_double(DEFAULT_TOLERANCE)}",
        f"#define TWIP_MAX_STEP_SIZE {c_double(MAX_STEP_SIZE)}",
        f"#define TWIP_MESSAGE_SIZE {MESSAGE_SIZE}",
        f"#define TWIP_N_NOISE_CHANNELS {len(robot.NOISE_CHANNELS)}",
        "",
        "/* Value references, by variable name. */",
        *macros,
        "",
        *variable_table_declarations(integer_field=True),
        "",
        "/* The electrics at y with the commands u: robot.applied_voltage, robot.currents. */",
        "typedef struct {",
        "    double v_L, v_R;   /* applied voltages */",
        "    double i_L, i_R;   /* currents: the states if L_a > 0, else quasi-static */",
        "    double di_L, di_R; /* their rates (0 if L_a = 0) */",
        "    double loads[6];   /* T_L, T_R, Q_L, Q_R, F_push, tau_yaw */",
        "    double tau_L, tau_R, P_el; /* n_g k_t i, and v_L i_L + v_R i_R */",
        "} twip_electrics;",
        "",
        "/* The parameter-only coefficients k of the equations, from values[] (by vr). */",
        "void twip_coefficients(const double *values, double *k);",
        "void twip_electric(const double *k, const double *y, const double *u, twip_electrics *e);",
        "/* dy = dy/dt at the state y with the inputs u held. */",
        "void twip_derivatives(const double *k, const double *y, const double *u, double *dy);",
        "/* theta_L, theta_R or E (by value reference) at the state y. */",
        "double twip_calculated(const double *k, const double *y, int vr);",
        "/* The encoders' exact angles theta - phi at y. */",
        "void twip_encoder_angles(const double *k, const double *y, double *angles);",
        "/* The IMU's exact gyro (0..2) and specific force (3..5) in body axes at y, with the",
        "   accelerations acc = (x_ddot, psi_ddot, phi_ddot). */",
        "void twip_imu(const double *k, const double *y, const double *acc, double *out);",
        "",
        "#endif",
        "",
    ]

    vr_of = ROBOT_VR
    param_unpack = [(name, f"values[{vr_of[name]}]") for name in P]
    coeff_outputs = [(f"k[{i}] =", e) for i, e in enumerate(coefficients.exprs)]
    coeff_outputs += [(f"k[{slot[n]}] =", e) for n, e in named.items()]

    def k(name: str) -> str:
        return f"k[{slot[name]}]"

    source = [
        "/* The TWIP robot for the native motor FMU. Generated by",
        "   twip_fmu/build/native/motor_codegen.py: do not edit. */",
        "#include <math.h>",
        '#include "twip_model.h"',
        "",
        *variable_table_definitions(
            rows, [vr_of[s.name] for s in ex.inputs], speed_index, integer_field=True
        ),
        "",
        "void twip_coefficients(const double *values, double *k)",
        "{",
        *_function_body(coeff_outputs, param_unpack, {}),
        "}",
        "",
        "static double clamp(double command, double v_max)",
        "{",
        "    return command > v_max ? v_max : (command < -v_max ? -v_max : command);",
        "}",
        "",
        "/* The loads as twip_fmu/model/robot.py computes them (held_derivatives, friction,",
        "   currents), operation for operation. */",
        "void twip_electric(const double *k, const double *y, const double *u, twip_electrics *e)",
        "{",
        f"    const double turn = {k('L')} * y[{state_index['psi_dot']}];",
        f"    const double w_L = (y[{state_index['x_dot']}] - turn) * {k('inv_R')} "
        f"- y[{state_index['phi_dot']}];",
        f"    const double w_R = (y[{state_index['x_dot']}] + turn) * {k('inv_R')} "
        f"- y[{state_index['phi_dot']}];",
        "    double e_L, e_R, q_L, q_R;",
        f"    e->v_L = clamp(u[0], {k('V_max')});",
        f"    e->v_R = clamp(u[1], {k('V_max')});",
        f"    e_L = e->v_L - {k('n_ke')} * w_L;",
        f"    e_R = e->v_R - {k('n_ke')} * w_R;",
        f"    if ({k('L_a')} > 0.0) {{",
        "        e->i_L = y[TWIP_I_L];",
        "        e->i_R = y[TWIP_I_R];",
        f"        e->di_L = (e_L - {k('R_a')} * e->i_L) / {k('L_a')};",
        f"        e->di_R = (e_R - {k('R_a')} * e->i_R) / {k('L_a')};",
        "    } else {",
        f"        e->i_L = e_L / {k('R_a')};",
        f"        e->i_R = e_R / {k('R_a')};",
        "        e->di_L = e->di_R = 0.0;",
        "    }",
        f"    q_L = -{k('b_v')} * w_L;",
        f"    q_R = -{k('b_v')} * w_R;",
        f"    if ({k('tau_c')} != 0.0) {{",
        f"        q_L -= {k('tau_c')} * tanh(w_L / {k('omega_c')});",
        f"        q_R -= {k('tau_c')} * tanh(w_R / {k('omega_c')});",
        "    }",
        f"    e->loads[0] = {k('k_t')} * e->i_L;",
        f"    e->loads[1] = {k('k_t')} * e->i_R;",
        "    e->loads[2] = q_L;",
        "    e->loads[3] = q_R;",
        "    e->loads[4] = u[2];",
        "    e->loads[5] = u[3];",
        f"    e->tau_L = {k('n_kt')} * e->i_L;",
        f"    e->tau_R = {k('n_kt')} * e->i_R;",
        "    e->P_el = e->v_L * e->i_L + e->v_R * e->i_R;",
        "}",
        "",
        *_array_function(
            [
                "static void accelerations(const double *k, const double *y, const double *loads,",
                "                          double *dy)",
            ],
            "dy",
            acc_exprs,
            [*unpack_state, *unpack_loads],
            trig,
            first=3,
        ),
        "void twip_derivatives(const double *k, const double *y, const double *u, double *dy)",
        "{",
        "    twip_electrics e;",
        f"    const double cos_psi = cos(y[{state_index['psi']}]);",
        f"    const double sin_psi = sin(y[{state_index['psi']}]);",
        "    twip_electric(k, y, u, &e);",
        "    dy[0] = y[3];",
        "    dy[1] = y[4];",
        "    dy[2] = y[5];",
        "    accelerations(k, y, e.loads, dy);",
        "    /* The axle centre rolls along its heading (derivation.kane's kinematics). */",
        "    dy[6] = y[3] * cos_psi;",
        "    dy[7] = y[3] * sin_psi;",
        "    dy[TWIP_I_L] = e.di_L;",
        "    dy[TWIP_I_R] = e.di_R;",
        "}",
        "",
        *calculated_function(calc_exprs, vr_of, unpack_state, trig),
        *_array_function(
            ["void twip_encoder_angles(const double *k, const double *y, double *angles)"],
            "angles",
            enc_exprs,
            unpack_state,
            trig,
        ),
        *_array_function(
            ["void twip_imu(const double *k, const double *y, const double *acc, double *out)"],
            "out",
            imu_exprs,
            [*unpack_state, *unpack_acc],
            trig,
        ),
    ]
    return {"twip_model.h": "\n".join(header), "twip_model.c": "\n".join(source)}

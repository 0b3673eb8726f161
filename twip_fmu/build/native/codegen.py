"""Generate the native FMU's C sources from the derivation, the variable table and the tableau.

Two pairs of files come out, none edited by hand:

* ``twip_model.h`` / ``twip_model.c``: the plant. The state derivatives are
  ``twip_fmu.analysis.derivation.accelerations()`` (Kane's equations solved for the accelerations),
  the
  kinematics ``q_dot = u`` and the ground-plane velocity of the axle centre; the calculated outputs
  are the derived energy (``kane().energy``) and ``physics.wheel_angles`` evaluated on symbols. The
  variable table (names, value references, kinds, start values, ranges and the text of their
  error messages) is written from ``twip_fmu.model.variables.VARIABLES`` plus the state derivatives
  of
  ``twip_fmu.build.native.model_description.DERIVATIVES``.
* ``twip_dop853.h`` / ``twip_dop853.c``: one DOP853 step, its dense output and the interpolant,
  unrolled from scipy's copy of the tableau exactly as ``twip_fmu.build.codegen_dop853`` unrolls the
  Python solver (same coefficients, same order of operations), so the two FMUs take the same
  steps. The step-size controller's constants, the smallest tolerance (``MIN_TOLERANCE``) and the
  budget of step attempts per call (``MAX_STEP_ATTEMPTS``) come from ``twip_fmu.model.integrator``.

How the equations become C. Every expression is a ratio of polynomials in the "hot" quantities
(the states, the inputs, ``sin``/``cos`` of the angles) whose coefficients depend on the
parameters only. Those coefficients are factored, deduplicated and computed once per parameter set
(``twip_coefficients``, at ``fmi2ExitInitializationMode``); the hot path (``twip_derivatives``,
called 12 times per solver step) only evaluates short polynomials in them, printed by sympy's C99
code printer after common-subexpression elimination.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy as sp

from twip_fmu.analysis import derivation

# The C model's table and sources and the DOP853 sources live here; the equations and the C
# printer are modules of their own (issue 13: no module over 600 lines), re-exported for callers
# (motor_codegen.py uses the private helpers too).
from twip_fmu.build.native.codegen_equations import (
    PlantExpressions,
    _Coefficients,
    _function_body,
    _split,
    _trig_atoms,
    calculated_function,
    dependencies,
    plant_expressions,
)
from twip_fmu.build.native.codegen_printer import MESSAGE_SIZE, c_double, c_string
from twip_fmu.build.native.model_description import DERIVATIVES
from twip_fmu.model.variables import INITIAL_STATE_PARAMETERS, VARIABLES, Variable

#: The module's public names, those of its parts included: callers import them from here.
__all__ = [
    "MESSAGE_SIZE",
    "Identity",
    "PlantExpressions",
    "c_double",
    "c_string",
    "calculated_function",
    "dependencies",
    "dop853_sources",
    "model_sources",
    "plant_expressions",
]


# -- the C model -------------------------------------------------------------------------------


_KIND = {"parameter": "TWIP_PARAMETER", "input": "TWIP_INPUT"}


def _kind(var: Variable) -> str:
    if var.causality in _KIND:
        return _KIND[var.causality]
    if var.type == "Boolean":
        return "TWIP_BOOLEAN"
    return "TWIP_STATE" if var.initial == "exact" else "TWIP_CALCULATED"


def _limits(var: Variable) -> list[str]:
    """The ``has_min, has_max, min_exclusive, min, max`` fields of ``var``'s table row."""
    return [
        "1" if var.min is not None else "0",
        "1" if var.max is not None else "0",
        "1" if var.min_exclusive else "0",
        c_double(var.min if var.min is not None else 0.0),
        c_double(var.max if var.max is not None else 0.0),
    ]


def _variable_row(var: Variable, start: float | bool, index: int) -> str:
    fields_ = [
        c_string(var.name),
        _kind(var),
        str(index),
        c_double(float(start)),
        *_limits(var),
        # The Python FMU prints the unit as it is, "None" included: the same text here.
        c_string(str(var.unit)),
        c_string(var.valid_range()),
    ]
    return "    {" + ", ".join(fields_) + "},"


@dataclass(frozen=True)
class Identity:
    """What distinguishes one build of the native FMU from another."""

    model_identifier: str
    guid: str
    do_nothing: bool = False  #: the benchmark floor: ``fmi2DoStep`` only advances time


def variable_table_declarations(*, integer_field: bool) -> list[str]:
    """The lines of ``twip_model.h`` that declare the variable table, the input value references
    and the speed indices; ``integer_field`` adds the ``integer`` flag of a table that holds FMI
    Integer variables (the motor FMU's)."""
    integer = (
        ["    int integer; /* an FMI Integer (parameter or output); its value is a whole double */"]
        if integer_field
        else []
    )
    return [
        "typedef enum {",
        "    TWIP_PARAMETER, TWIP_INPUT, TWIP_STATE, TWIP_CALCULATED, TWIP_BOOLEAN,",
        "    TWIP_DERIVATIVE",
        "} twip_kind;",
        "",
        "/* A row of the variable table; its position in twip_variables is its value reference. */",
        "typedef struct {",
        "    const char *name;",
        "    twip_kind kind;",
        *integer,
        "    int index; /* in y for states and derivatives, in u for inputs, else -1 */",
        "    double start;",
        "    int has_min, has_max, min_exclusive;",
        "    double min, max;",
        "    const char *unit;",
        "    const char *valid_range; /* as twip_fmu.model.variables.Variable.valid_range() */",
        "} twip_variable;",
        "",
        "extern const twip_variable twip_variables[TWIP_N_VARIABLES];",
        "/* Value references of the inputs, in the order of u. */",
        "extern const int twip_input_vr[TWIP_N_INPUTS];",
        "/* Indices in y of the speeds, which a fall sets to zero. */",
        "extern const int twip_speeds[TWIP_N_SPEEDS];",
    ]


def variable_table_definitions(
    rows: Sequence[str], input_vrs: Sequence[int], speeds: Sequence[int], *, integer_field: bool
) -> list[str]:
    """The lines of ``twip_model.c`` that define what ``variable_table_declarations`` declares:
    the table (``rows``, one C initializer each), the inputs' value references and the speeds'
    indices in y."""
    integer = " integer," if integer_field else ""
    return [
        "const twip_variable twip_variables[TWIP_N_VARIABLES] = {",
        f"    /* name, kind,{integer} index, start, has_min, has_max, min_exclusive, min, max,",
        "       unit, valid range */",
        *rows,
        "};",
        "",
        "const int twip_input_vr[TWIP_N_INPUTS] = {" + ", ".join(map(str, input_vrs)) + "};",
        "const int twip_speeds[TWIP_N_SPEEDS] = {" + ", ".join(map(str, speeds)) + "};",
    ]


def model_sources(identity: Identity, starts: Mapping[str, float] | None = None) -> dict[str, str]:
    """``twip_model.h`` and ``twip_model.c``; ``starts`` replace the table's start values."""
    from twip_fmu.fmu.table_slave import MAX_STEP_SIZE
    from twip_fmu.model.integrator import DEFAULT_TOLERANCE

    starts = dict(starts or {})
    plant = plant_expressions()
    state_index = {s.name: i for i, s in enumerate(plant.states)}
    input_index = {s.name: i for i, s in enumerate(plant.inputs)}
    hot = [*plant.states, *plant.inputs]
    coefficients = _Coefficients()
    every = [*plant.derivatives, *plant.calculated.values()]
    trig = _trig_atoms(every)
    hot_symbols = [*trig.values(), *hot]

    def split(e: sp.Expr) -> sp.Expr:
        return _split(e.xreplace(trig), hot_symbols, coefficients)

    derivative_exprs = [split(e) for e in plant.derivatives]
    calculated_exprs = {name: split(e) for name, e in plant.calculated.items()}
    unpack_state = [(s.name, f"y[{i}]") for i, s in enumerate(plant.states)]
    unpack_input = [(s.name, f"u[{i}]") for i, s in enumerate(plant.inputs)]

    vr_of = {v.name: vr for vr, v in enumerate(VARIABLES)}
    n_plant = len(VARIABLES)
    rows = []
    for var in VARIABLES:
        index = state_index.get(var.name, input_index.get(var.name, -1))
        rows.append(_variable_row(var, starts.get(var.name, var.start), index))
    for der in DERIVATIVES:
        rows.append(
            "    {"
            + ", ".join(
                [
                    c_string(der.name),
                    "TWIP_DERIVATIVE",
                    str(state_index[der.state]),
                    "0.0",
                    "0",
                    "0",
                    "0",
                    "0.0",
                    "0.0",
                    c_string(der.unit),
                    c_string(""),
                ]
            )
            + "},"
        )

    speeds = [state_index[s.name] for s in derivation.SPEEDS]
    header = [
        "/* The TWIP plant for the native FMU. Generated by twip_fmu/build/native/codegen.py from",
        "   twip_fmu/model/variables.py and twip_fmu/analysis/derivation.py: do not edit. */",
        "#ifndef TWIP_MODEL_H",
        "#define TWIP_MODEL_H",
        "",
        f"#define TWIP_MODEL_IDENTIFIER {c_string(identity.model_identifier)}",
        f"#define TWIP_GUID {c_string(identity.guid)}",
        "/* 1 in the benchmarks' do-nothing floor: fmi2DoStep only advances time. */",
        f"#define TWIP_DO_NOTHING {int(identity.do_nothing)}",
        "",
        f"#define TWIP_N_VARIABLES {n_plant + len(DERIVATIVES)} "
        f"/* the plant's {n_plant}, then the state derivatives */",
        f"#define TWIP_N_STATES {len(plant.states)}",
        f"#define TWIP_N_INPUTS {len(plant.inputs)}",
        f"#define TWIP_N_SPEEDS {len(speeds)}",
        f"#define TWIP_N_COEFFICIENTS {max(1, len(coefficients.exprs))}",
        f"#define TWIP_PHI {state_index[derivation.phi.name]} /* index of the tilt in y */",
        f"#define TWIP_VR_FALLEN {vr_of['fallen']}",
        f"#define TWIP_DEFAULT_TOLERANCE {c_double(DEFAULT_TOLERANCE)}",
        f"#define TWIP_MAX_STEP_SIZE {c_double(MAX_STEP_SIZE)}",
        f"#define TWIP_MESSAGE_SIZE {MESSAGE_SIZE}",
        "",
        *variable_table_declarations(integer_field=False),
        "/* Value reference of each state's initial-state parameter, in the order of y: the",
        "   state starts at its start value plus that parameter. */",
        "extern const int twip_initial_vr[TWIP_N_STATES];",
        "",
        "/* The parameter-only coefficients k of the equations, from values[] (by vr). */",
        "void twip_coefficients(const double *values, double *k);",
        "/* dy = dy/dt at the state y with the inputs u held. */",
        "void twip_derivatives(const double *k, const double *y, const double *u, double *dy);",
        "/* The calculated Real output with value reference vr at the state y. */",
        "double twip_calculated(const double *k, const double *y, int vr);",
        "",
        "#endif",
        "",
    ]

    source = [
        "/* The TWIP plant for the native FMU. Generated by twip_fmu/build/native/codegen.py from",
        "   twip_fmu/model/variables.py and twip_fmu/analysis/derivation.py: do not edit. */",
        "#include <math.h>",
        '#include "twip_model.h"',
        "",
        *variable_table_definitions(
            rows, [vr_of[s.name] for s in plant.inputs], speeds, integer_field=False
        ),
        "const int twip_initial_vr[TWIP_N_STATES] = {"
        + ", ".join(str(vr_of[v.name]) for v in INITIAL_STATE_PARAMETERS)
        + "};",
        "",
        "void twip_coefficients(const double *values, double *k)",
        "{",
    ]
    param_unpack = [(p.name, f"values[{vr_of[p.name]}]") for p in plant.parameters]
    coeff_outputs = [(f"k[{i}] =", e) for i, e in enumerate(coefficients.exprs)] or [
        ("k[0] =", sp.S.Zero)
    ]
    source += _function_body(coeff_outputs, param_unpack, {})
    source += [
        "}",
        "",
        "void twip_derivatives(const double *k, const double *y, const double *u, double *dy)",
        "{",
    ]
    source += _function_body(
        [(f"dy[{i}] =", e) for i, e in enumerate(derivative_exprs)],
        [*unpack_state, *unpack_input],
        trig,
    )
    source += [
        "}",
        "",
        *calculated_function(calculated_exprs, vr_of, unpack_state, trig),
    ]
    return {"twip_model.h": "\n".join(header), "twip_model.c": "\n".join(source)}


# -- DOP853 ------------------------------------------------------------------------------------


def _nonzero(row: Sequence[float], upto: int) -> list[tuple[float, int]]:
    return [(float(row[j]), j) for j in range(upto) if row[j] != 0.0]


def _stage_sum(base: str | None, terms: list[tuple[float, int]], coeff: str = "c") -> str:
    """``base[i] + c_j * k[j][i] + ...`` left to right, as the Python comprehension adds."""
    parts = [f"{coeff}{j} * k[{j}][i]" for _, j in terms]
    return " + ".join(([f"{base}[i]"] if base else []) + parts)


def _used(rows: Sequence[list[tuple[float, int]]]) -> list[int]:
    return sorted({j for terms in rows for _, j in terms})


def dop853_sources() -> dict[str, str]:
    """``twip_dop853.h`` and ``twip_dop853.c``, unrolled from the tableau like ``_dop853.py``."""
    from scipy.integrate._ivp import dop853_coefficients as tab

    from twip_fmu.model import integrator

    n = tab.N_STAGES
    tightest = integrator.MIN_TOLERANCE
    h_max = integrator.Dop853(tightest, tightest).h_max  # the solver's default largest step
    header = [
        "/* One DOP853 step, its dense output and the interpolant. Generated by",
        "   twip_fmu/build/native/codegen.py from scipy's DOP853 tableau: do not edit. */",
        "#ifndef TWIP_DOP853_H",
        "#define TWIP_DOP853_H",
        "",
        '#include "twip_model.h"',
        "",
        f"#define TWIP_DOP853_STAGES {tab.N_STAGES_EXTENDED} "
        f"/* {n + 1} of a step (the last is f(y_new)), 3 more for the dense output */",
        f"#define TWIP_DOP853_F_NEW {n} /* the stage that holds f(y_new) */",
        f"#define TWIP_DOP853_ROWS {4 + len(tab.D)} /* interpolant coefficients per state */",
        "/* Step-size control, as twip_fmu/model/integrator.py. */",
        f"#define TWIP_DOP853_SAFETY {c_double(integrator._SAFETY)}",
        f"#define TWIP_DOP853_FAC_MIN {c_double(integrator._FAC_MIN)}",
        f"#define TWIP_DOP853_FAC_MAX {c_double(integrator._FAC_MAX)}",
        f"#define TWIP_DOP853_EXPONENT {c_double(integrator._EXPONENT)}",
        f"#define TWIP_DOP853_ALPHA {c_double(integrator._ALPHA)}",
        f"#define TWIP_DOP853_BETA {c_double(integrator._BETA)}",
        f"#define TWIP_DOP853_H_MAX {c_double(h_max)}",
        "/* The smallest tolerance DOP853 honours in double precision; smaller ones are raised. */",
        f"#define TWIP_MIN_TOLERANCE {c_double(integrator.MIN_TOLERANCE)}",
        "/* Step attempts (accepted or rejected) one solver call, one doStep, may make. */",
        f"#define TWIP_MAX_STEP_ATTEMPTS {int(integrator.MAX_STEP_ATTEMPTS)}",
        "",
        "/* The right-hand side: the plant's coefficients and the inputs held over the step. */",
        "typedef struct {",
        "    const double *k;",
        "    double u[TWIP_N_INPUTS];",
        "} twip_rhs;",
        "",
        "typedef double twip_stages[TWIP_DOP853_STAGES][TWIP_N_STATES];",
        "",
        "/* One step of size h from y, with k[0] = f(y) on entry. Writes y_new and the stages",
        "   k[1..12], k[12] = f(y_new); returns the error norm (<= 1: accept). */",
        "double twip_dop853_step(const twip_rhs *f, const double *y, double h, double atol,",
        "                        double rtol, double *y_new, twip_stages k);",
        "/* The interpolant's coefficients over an accepted step y0 -> y1 of size h (3 more",
        "   evaluations of f, into k[13..15]). */",
        "void twip_dop853_dense(const twip_rhs *f, const double *y0, const double *y1, double h,",
        "                       twip_stages k, double rows[TWIP_N_STATES][TWIP_DOP853_ROWS]);",
        "/* The interpolant at x = (t - t0) / h in [0, 1]. */",
        "void twip_dop853_evaluate(const double rows[TWIP_N_STATES][TWIP_DOP853_ROWS], double x,",
        "                          double *y);",
        "",
        "#endif",
        "",
    ]
    source = [
        "/* One DOP853 step, its dense output and the interpolant. Generated by",
        "   twip_fmu/build/native/codegen.py from scipy's DOP853 tableau (E. Hairer,",
        "   S. P. Norsett, G. Wanner, Solving Ordinary Differential Equations I, 2nd ed.,",
        "   sec. II.10): do not edit. Every sum is written in the order",
        "   twip_fmu/model/_dop853.py adds, so both FMUs compute the same numbers. */",
        "#include <math.h>",
        '#include "twip_dop853.h"',
        "",
        "static void rhs(const twip_rhs *f, const double *y, double *dy)",
        "{",
        "    twip_derivatives(f->k, y, f->u, dy);",
        "}",
        "",
        "double twip_dop853_step(const twip_rhs *f, const double *y, double h, double atol,",
        "                        double rtol, double *y_new, twip_stages k)",
        "{",
        "    double tmp[TWIP_N_STATES];",
        "    double n5 = 0.0, n3 = 0.0;",
        "    int i;",
    ]
    step_terms = [_nonzero(tab.A[s], s) for s in range(1, n)] + [_nonzero(tab.B, n)]
    source.append("    double " + ", ".join(f"c{j}" for j in _used(step_terms)) + ";")
    for s in range(1, n):
        terms = _nonzero(tab.A[s], s)
        source += [f"    c{j} = h * {c_double(v)};" for v, j in terms]
        source += [
            f"    for (i = 0; i < TWIP_N_STATES; ++i) tmp[i] = {_stage_sum('y', terms)};",
            f"    rhs(f, tmp, k[{s}]);",
        ]
    b_terms = _nonzero(tab.B, n)
    source += [f"    c{j} = h * {c_double(v)};" for v, j in b_terms]
    source += [
        f"    for (i = 0; i < TWIP_N_STATES; ++i) y_new[i] = {_stage_sum('y', b_terms)};",
        f"    rhs(f, y_new, k[{n}]);",
        "    for (i = 0; i < TWIP_N_STATES; ++i) {",
        "        const double a = fabs(y[i]), b = fabs(y_new[i]);",
        "        const double scale = atol + rtol * (a > b ? a : b);",
    ]
    for name, row in (("e5", tab.E5), ("e3", tab.E3)):
        terms = _nonzero(row, n + 1)
        sum_ = " + ".join(f"{c_double(v)} * k[{j}][i]" for v, j in terms)
        source.append(f"        const double {name} = ({sum_}) / scale;")
    source += [
        "        n5 += e5 * e5;",
        "        n3 += e3 * e3;",
        "    }",
        # Python tests n5 == n3 == 0; n5 == 0 alone gives the same norm, 0, and spares the 0/0
        # that Python raises on when 0.01 n3 underflows (tiny states, tests/test_fuzz.py).
        "    if (n5 == 0.0) return 0.0;",
        "    return fabs(h) * n5 / sqrt((n5 + 0.01 * n3) * TWIP_N_STATES);",
        "}",
        "",
        "void twip_dop853_dense(const twip_rhs *f, const double *y0, const double *y1, double h,",
        "                       twip_stages k, double rows[TWIP_N_STATES][TWIP_DOP853_ROWS])",
        "{",
        "    double tmp[TWIP_N_STATES];",
        "    int i;",
    ]
    dense_terms = [_nonzero(tab.A[s], s) for s in range(n + 1, tab.N_STAGES_EXTENDED)] + [
        _nonzero(row, tab.N_STAGES_EXTENDED) for row in tab.D
    ]
    source.append("    double " + ", ".join(f"c{j}" for j in _used(dense_terms)) + ";")
    for s in range(n + 1, tab.N_STAGES_EXTENDED):
        terms = _nonzero(tab.A[s], s)
        source += [f"    c{j} = h * {c_double(v)};" for v, j in terms]
        source += [
            f"    for (i = 0; i < TWIP_N_STATES; ++i) tmp[i] = {_stage_sum('y0', terms)};",
            f"    rhs(f, tmp, k[{s}]);",
        ]
    source.append("    for (i = 0; i < TWIP_N_STATES; ++i) {")
    source += [
        "        const double dy = y1[i] - y0[i];",
        "        rows[i][0] = y0[i];",
        "        rows[i][1] = dy;",
        "        rows[i][2] = h * k[0][i] - dy;",
        f"        rows[i][3] = 2.0 * dy - h * (k[{n}][i] + k[0][i]);",
        "    }",
    ]
    for r, row in enumerate(tab.D):
        terms = _nonzero(row, tab.N_STAGES_EXTENDED)
        source += [f"    c{j} = h * {c_double(v)};" for v, j in terms]
        source.append(
            f"    for (i = 0; i < TWIP_N_STATES; ++i) rows[i][{4 + r}] = {_stage_sum(None, terms)};"
        )
    source += [
        "}",
        "",
        "void twip_dop853_evaluate(const double rows[TWIP_N_STATES][TWIP_DOP853_ROWS], double x,",
        "                          double *y)",
        "{",
        "    const double z = 1.0 - x;",
        "    int i;",
        "    for (i = 0; i < TWIP_N_STATES; ++i) {",
        "        const double *r = rows[i];",
        "        y[i] = r[0] + x * (r[1] + z * (r[2] + x * (r[3] + z * (r[4] + x * (r[5]",
        "               + z * (r[6] + x * r[7]))))));",
        "    }",
        "}",
        "",
    ]
    if len(tab.D) != 4:
        raise AssertionError("the interpolant above is written for DOP853's four D rows")
    return {"twip_dop853.h": "\n".join(header), "twip_dop853.c": "\n".join(source)}

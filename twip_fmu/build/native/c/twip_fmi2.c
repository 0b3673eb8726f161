/* FMI 2.0 Co-Simulation and Model Exchange for the TWIP plant: the adapter around the generated
   model (twip_model.c) and the solver (twip_solver.c). It knows no physics. The FMI functions
   are twip_fmi2_common.c's, shared with the motor FMU's adapter; this file holds what the
   torque plant has of its own: the initial-state parameters, the outputs read off the state, no
   Integer variables.

   Co-Simulation follows twip_fmu/slave.py (the pythonfmu FMU) call for call: the same step
   contract, fall handling, checks and log messages (numbers printed as Python's repr prints
   them), so a master sees the same FMU. The differences, all where pythonfmu cannot do better:
   - a rejected value makes fmi2SetReal (and every other call that rejects) return fmi2Error at
     once; pythonfmu can only log and return fmi2OK. The instance is then failed, as FMI 2.0
     prescribes after fmi2Error: every following fmi2DoStep returns fmi2Error with the reason,
     until fmi2Reset, or fmi2SetFMUstate with a state saved before the failure;
   - errors and warnings reach the logger whether or not logging is on (pythonfmu forwards
     nothing with loggingOn = fmi2False); other messages need logging on;
   - the FMU state (fmi2GetFMUstate, serialization) holds everything, the solver's internals
     included, as plain data; a state given back is checked field by field first.

   No call runs without bound or answers NaN under fmi2OK: a step that cannot be computed (an
   overflow, a step size underflow, the budget of step attempts) fails with the cause and the
   variables of extreme magnitude named; a non-finite output read is an fmi2Error. The checks
   stay off the hot path: the solver tests finiteness where a step is rejected, and 8 isfinite
   calls per accepted step and per doStep are all the rest costs.

   Model Exchange exposes the same variables plus the state derivatives, and one event
   indicator, pi/2 - |phi|: at its zero fmi2NewDiscreteStates puts the body on the ground
   (phi = +-pi/2 exactly, speeds 0, fallen), after which the derivatives are zero and the
   indicator stays at 1. */
#define TWIP_STATE_MAGIC {'T', 'W', 'I', 'P', 's', 't', 'a', '1'}
#include "twip_fmi2_common.h"

/* -- hooks --------------------------------------------------------------------------------- */

static int is_integer(const twip_variable *v)
{
    (void)v; /* the plant has no Integer variable */
    return 0;
}

static void adapter_start_values(model_state *s) { (void)s; }

static void adapter_initial_state(model_state *s)
{
    int i;
    /* The initial-state parameters (phi_0, ...; 0 by default) offset the states' start values,
       for hosts that set only parameters: the one rule, as the Python FMU's. */
    for (i = 0; i < TWIP_N_STATES; ++i) s->y[i] += s->values[twip_initial_vr[i]];
}

/* Each output is its own formula of the state: nothing to share between reads. */
struct output_cache {
    int have;
};

static fmi2Status read_output(const instance *m, const twip_variable *v, fmi2ValueReference vr,
                              output_cache *cache, double *value)
{
    (void)cache;
    if (v->kind == TWIP_STATE) {
        *value = m->s.y[v->index];
        return fmi2OK;
    }
    *value = twip_calculated(m->s.k, m->s.y, (int)vr);
    return isfinite(*value) ? fmi2OK : not_finite(m, "getReal", v, *value, m->s.y);
}

static int adapter_state_ok(const model_state *s, char *why, size_t size)
{
    (void)s;
    (void)why;
    (void)size;
    return 1;
}

/* The outputs are the state's: the step has published them. */
static fmi2Status publish_step(instance *m, const double *y_before, int fallen_before, double t,
                               double h)
{
    (void)m;
    (void)y_before;
    (void)fallen_before;
    (void)t;
    (void)h;
    return fmi2OK;
}

/* -- no Integer variables ------------------------------------------------------------------ */

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    if (nvr > 0) memset(value, 0, nvr * sizeof *value);
    return none_of_type(c, "getInteger:", vr, nvr, "Integer");
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)value;
    return none_of_type(c, "setInteger rejected:", vr, nvr, "Integer");
}

/* -- the shared FMI functions ------------------------------------------------------------- */

#include "twip_fmi2_common.c"

/* Part of twip_fmi2_common.c, the FMI 2.0 core of the native plants: the calls of one
   interface type each, Model Exchange's (the event of the fall, derivatives, states, nominals)
   and Co-Simulation's fmi2DoStep (the solver's step, the fall inside it, the adapter's
   publish_step).

   The last part of the core (twip_fmi2_optional.c follows it), for it needs all the rest:
   phases, messages, set_time, explain. Compiled where twip_fmi2_common.c is, in the adapter. */
#ifndef TWIP_FMI2_COMMON_C
#error "part of twip_fmi2_common.c, which includes it; not a translation unit"
#endif

/* -- Model Exchange ------------------------------------------------------------------------ */

/* 0 if the Model Exchange call may proceed in this instance now; else -1, logged. */
static int me_allowed(instance *m, const char *caller, unsigned phases)
{
    char message[TWIP_MESSAGE_SIZE];
    if (m->s.type != fmi2ModelExchange) {
        format(message, sizeof message, "%s: a Model Exchange function, but the instance was "
               "instantiated for Co-Simulation", caller);
    } else if (m->s.failed) {
        format(message, sizeof message, "%s refused: an earlier call failed: %s", caller,
               m->s.failure);
    } else if (!(phases & (1u << m->s.phase))) {
        format(message, sizeof message, "%s called in %s", caller, PHASE_NAME[m->s.phase]);
    } else {
        return 0;
    }
    log_message(m, fmi2Error, message);
    return -1;
}

#define IN(p) (1u << (p))
#define EVALUATION_PHASES (IN(PHASE_INITIALIZATION) | IN(PHASE_EVENT) | IN(PHASE_CONTINUOUS) \
                           | IN(PHASE_TERMINATED))

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "enterEventMode", IN(PHASE_EVENT) | IN(PHASE_CONTINUOUS))) return fmi2Error;
    m->s.phase = PHASE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE], text[32];
    if (m == NULL || eventInfo == NULL) return fmi2Error;
    if (me_allowed(m, "newDiscreteStates", IN(PHASE_EVENT))) return fmi2Error;
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    if (!m->s.fallen && fabs(m->s.y[TWIP_PHI]) >= HALF_PI) {
        rest_on_ground(&m->s);
        eventInfo->valuesOfContinuousStatesChanged = fmi2True;
        repr(m->s.time, text, sizeof text);
        format(message, sizeof message, "the body reached the ground at t = %s s; the states "
               "stay there", text);
        log_message(m, fmi2OK, message);
    }
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "enterContinuousTimeMode", IN(PHASE_EVENT))) return fmi2Error;
    m->s.phase = PHASE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    instance *m = (instance *)c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (m == NULL || enterEventMode == NULL || terminateSimulation == NULL) return fmi2Error;
    if (me_allowed(m, "completedIntegratorStep", IN(PHASE_CONTINUOUS))) return fmi2Error;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "setTime", IN(PHASE_EVENT) | IN(PHASE_CONTINUOUS))) return fmi2Error;
    if (not_finite_time(m, "setTime rejected: time", time)) return fmi2Error;
    set_time(&m->s, time);
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE];
    size_t i;
    if (m == NULL) return fmi2Error;
    if (me_allowed(m, "setContinuousStates", IN(PHASE_CONTINUOUS))) return fmi2Error;
    if (x == NULL || nx != TWIP_N_STATES) {
        format(message, sizeof message, "setContinuousStates rejected: nx = %lu, the FMU has "
               "%d states", (unsigned long)nx, TWIP_N_STATES);
        reject(m, message);
        return fmi2Error;
    }
    /* Any finite value: an integrator may try a state past the event before it locates it. */
    for (i = 0; i < nx; ++i) {
        if (!isfinite(x[i])) {
            const twip_variable *v = state_variable((int)i);
            char text[32];
            repr(x[i], text, sizeof text);
            format(message, sizeof message, "setContinuousStates rejected: %s = %s is not a "
                   "finite number; valid: any finite value [%s]", v->name, text, v->unit);
            reject(m, message);
            return fmi2Error;
        }
    }
    memcpy(m->s.y, x, sizeof m->s.y);
    return fmi2OK;
}

static fmi2Status check_size(instance *m, const char *caller, const void *array, size_t n,
                             size_t expected)
{
    char message[TWIP_MESSAGE_SIZE];
    if (array != NULL && n == expected) return fmi2OK;
    format(message, sizeof message, "%s: needs an array of %lu, got %lu", caller,
           (unsigned long)expected, (unsigned long)n);
    log_message(m, fmi2Error, message);
    return fmi2Error;
}

/* The instance c if the Model Exchange call caller may run in its phase now (one of phases)
   with an array of the expected size; else NULL, logged. */
static instance *me_array(fmi2Component c, const char *caller, unsigned phases,
                          const void *array, size_t n, size_t expected)
{
    instance *m = (instance *)c;
    if (m == NULL || me_allowed(m, caller, phases) || check_size(m, caller, array, n, expected))
        return NULL;
    return m;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives_[], size_t nx)
{
    instance *m = me_array(c, "getDerivatives", EVALUATION_PHASES, derivatives_, nx,
                           TWIP_N_STATES);
    int i;
    if (m == NULL) return fmi2Error;
    derivatives(&m->s, derivatives_);
    for (i = 0; i < TWIP_N_STATES; ++i) {
        if (!isfinite(derivatives_[i])) {
            int vr;
            for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
                if (twip_variables[vr].kind == TWIP_DERIVATIVE && twip_variables[vr].index == i)
                    break;
            }
            return not_finite(m, "getDerivatives", &twip_variables[vr], derivatives_[i],
                              m->s.y);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    instance *m = me_array(c, "getEventIndicators", EVALUATION_PHASES, eventIndicators, ni, 1);
    if (m == NULL) return fmi2Error;
    /* Positive while upright; after the fall a constant, so that no further event fires. */
    eventIndicators[0] = m->s.fallen ? 1.0 : HALF_PI - fabs(m->s.y[TWIP_PHI]);
    if (!isfinite(eventIndicators[0])) {
        return not_finite(m, "getEventIndicators", state_variable(TWIP_PHI), m->s.y[TWIP_PHI],
                          m->s.y);
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    instance *m = me_array(c, "getContinuousStates", EVALUATION_PHASES, x, nx, TWIP_N_STATES);
    if (m == NULL) return fmi2Error;
    memcpy(x, m->s.y, sizeof m->s.y);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    instance *m = me_array(c, "getNominalsOfContinuousStates",
                           EVALUATION_PHASES | IN(PHASE_INSTANTIATED), x_nominal, nx,
                           TWIP_N_STATES);
    size_t i;
    if (m == NULL) return fmi2Error;
    /* Metres, radians and their rates: all of order one for this robot. */
    for (i = 0; i < nx; ++i) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* -- Co-Simulation ------------------------------------------------------------------------- */

/* A refused step changes nothing. Its status follows the Python FMU (fmi2Discard), but after a
   failure the instance is in FMI's error state and says so (fmi2Error). */
static fmi2Status refuse_step(instance *m)
{
    char message[TWIP_MESSAGE_SIZE];
    if (m->s.phase == PHASE_TERMINATED) {
        log_message(m, fmi2Error, "doStep rejected: the instance is terminated (fmi2Reset "
                    "starts it anew)");
        return fmi2Discard;
    }
    if (m->s.phase != PHASE_STEP) {
        format(message, sizeof message, "doStep rejected: the instance is in %s, not in step "
               "mode (call exitInitializationMode first)", PHASE_NAME[m->s.phase]);
        log_message(m, fmi2Error, message);
        return fmi2Discard;
    }
    format(message, sizeof message, "doStep refused: an earlier call failed: %s", m->s.failure);
    log_message(m, fmi2Error, message);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    instance *m = (instance *)c;
    model_state *s;
    char message[TWIP_MESSAGE_SIZE], a[32], b[32], error[TWIP_MESSAGE_SIZE];
    double lag, t_end, y[TWIP_N_STATES], y_before[TWIP_N_STATES];
    int fallen_before;
    fmi2Status published;
    (void)noSetFMUStatePriorToCurrentPoint; /* a state saved earlier stays valid regardless */
    if (m == NULL) return fmi2Error;
    s = &m->s;
    if (s->type != fmi2CoSimulation) {
        log_message(m, fmi2Error, "doStep: a Co-Simulation function, but the instance was "
                    "instantiated for Model Exchange");
        return fmi2Error;
    }
    if (TWIP_DO_NOTHING) { /* the benchmarks' floor: the same call, no work */
        set_time(s, currentCommunicationPoint + communicationStepSize);
        return fmi2OK;
    }
    if (s->phase != PHASE_STEP || s->failed) return refuse_step(m);
    if (!(communicationStepSize > 0.0 && communicationStepSize <= TWIP_MAX_STEP_SIZE)) {
        repr(communicationStepSize, a, sizeof a);
        format(message, sizeof message, "doStep rejected: communicationStepSize = %s; valid: 0 "
               "< step size <= %g s", a, TWIP_MAX_STEP_SIZE);
        log_message(m, fmi2Error, message);
        return fmi2Discard;
    }
    lag = currentCommunicationPoint - s->time;
    if (!(-s->time_slack <= lag && lag <= s->time_slack)) { /* NaN fails too */
        repr(currentCommunicationPoint, a, sizeof a);
        repr(s->time, b, sizeof b);
        format(message, sizeof message, "doStep rejected: currentCommunicationPoint = %s, but "
               "the last step ended at %s", a, b);
        log_message(m, fmi2Error, message);
        return fmi2Discard;
    }
    t_end = currentCommunicationPoint + communicationStepSize;
    memcpy(y_before, s->y, sizeof y_before);
    fallen_before = s->fallen;
    if (!s->fallen) {
        twip_rhs rhs;
        int i, changed = 0, failure;
        rhs.k = s->k;
        inputs(s, rhs.u);
        for (i = 0; i < TWIP_N_INPUTS; ++i) changed |= rhs.u[i] != s->rhs_inputs[i];
        if (changed) {
            /* A new right-hand side: the solver restarts at the communication point. */
            memcpy(s->rhs_inputs, rhs.u, sizeof rhs.u);
            s->rhs_id += 1.0;
        }
        /* Into y, not s->y: a failed step leaves the outputs where the last good one did. */
        failure = twip_solver_advance(&s->solver, &rhs, s->rhs_id, currentCommunicationPoint,
                                      t_end, 1, y, error, sizeof error);
        if (failure != TWIP_SOLVER_OK) {
            repr(currentCommunicationPoint, a, sizeof a);
            repr(s->solver.t, b, sizeof b);
            format(message, sizeof message, "doStep failed at t = %s: %s at t = %s", a, error, b);
            if (failure == TWIP_SOLVER_BUDGET || failure == TWIP_SOLVER_UNDERFLOW) {
                /* Too many or too small steps: the tolerance is part of the cause. */
                repr(s->solver.h, a, sizeof a);
                repr(s->solver.rtol, b, sizeof b);
                append(message, sizeof message, " (step size %s s, tolerance %s)", a, b);
            }
            explain(s, s->solver.y, failure == TWIP_SOLVER_NOT_FINITE, message, sizeof message);
            reject(m, message);
            return fmi2Error;
        }
        for (i = 0; i < TWIP_N_STATES; ++i) {
            if (!isfinite(y[i])) { /* the dense output of huge values can overflow */
                repr(currentCommunicationPoint, a, sizeof a);
                repr(y[i], b, sizeof b);
                format(message, sizeof message, "doStep failed at t = %s: %s = %s is not "
                       "finite", a, state_variable(i)->name, b);
                explain(s, s->solver.y, 1, message, sizeof message);
                reject(m, message);
                return fmi2Error;
            }
        }
        memcpy(s->y, y, sizeof y);
        if (s->solver.has_event && s->solver.event_time <= t_end) {
            rest_on_ground(s);
            repr(s->solver.event_time, a, sizeof a);
            format(message, sizeof message, "the body reached the ground at t = %s s; the "
                   "states stay there", a);
            log_message(m, fmi2OK, message);
        }
    }
    published = publish_step(m, y_before, fallen_before, currentCommunicationPoint,
                             communicationStepSize);
    if (published != fmi2OK) return published;
    set_time(s, t_end);
    return fmi2OK;
}

/* Part of twip_lqr_fmi2.c, the native LQR controller's FMI 2.0 adapter: the FMU state, saved
   with its checksum, checked field by field (check_state) before it is taken, and serialized
   as its plain bytes.

   Included at the end of twip_lqr_fmi2.c, after fmi2DoStep and before the optional calls; it
   uses check_value and the state layout defined there, so only that file compiles it. */
#ifndef TWIP_LQR_FMI2_C
#error "part of twip_lqr_fmi2.c, which includes it; not a translation unit"
#endif

/* 1, with the reason (a printf format and its values) in why: a check of check_state failed. */
static int refused(char *why, size_t size, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(why, size, format, args);
    va_end(args);
    return 1;
}

/* Why the state is not one this build could have saved, or 0. */
static int check_state(const lqr_state *s, char *why, size_t size)
{
    char problem[MESSAGE_SIZE - 128];
    int i;
    if (memcmp(s->magic, STATE_MAGIC, sizeof STATE_MAGIC) != 0)
        return refused(why, size, "not a state of " LQR_MODEL_IDENTIFIER " (format tag)");
    if (memcmp(s->guid, LQR_GUID, sizeof LQR_GUID) != 0)
        return refused(why, size, "guid: a state of another build; valid: %s", LQR_GUID);
    if (s->checksum != checksum(s))
        return refused(why, size, "checksum: the state was changed after it was saved");
    if (s->phase < INSTANTIATED || s->phase > TERMINATED) {
        return refused(why, size, "phase = %d; valid: 0..3 (instantiated, initialization mode, "
                       "step mode, terminated)", s->phase);
    }
    if (s->failed != 0 && s->failed != 1)
        return refused(why, size, "failed = %d; valid: 0 or 1", s->failed);
    if (memchr(s->failure, '\0', sizeof s->failure) == NULL
        || (!s->failed && s->failure[0] != '\0'))
        return refused(why, size, "failure: not a message of this state");
    if (!isfinite(s->time) || !isfinite(s->last_successful_time)) {
        return refused(why, size, "time = %.17g, last successful time = %.17g; valid: finite "
                       "numbers", s->time, s->last_successful_time);
    }
    for (i = 0; i < LQR_N_VARIABLES; ++i) {
        if (check_value((fmi2ValueReference)i, s->values[i], problem, sizeof problem))
            return refused(why, size, "values: %s", problem);
    }
    if (!(fabs(s->values[LQR_VR_tau_L]) <= s->values[LQR_VR_tau_max]
          && fabs(s->values[LQR_VR_tau_R]) <= s->values[LQR_VR_tau_max])) {
        return refused(why, size, "values: tau_L = %.17g, tau_R = %.17g; valid: |tau_L|, "
                       "|tau_R| <= tau_max = %.17g", s->values[LQR_VR_tau_L],
                       s->values[LQR_VR_tau_R], s->values[LQR_VR_tau_max]);
    }
    return 0;
}

static fmi2Status apply_state(lqr_instance *c, const lqr_state *s, const char *function)
{
    char why[MESSAGE_SIZE - 64], message[MESSAGE_SIZE];
    if (check_state(s, why, sizeof why)) {
        snprintf(message, sizeof message, "%s rejected: %s", function, why);
        log_error(c, message);
        return fmi2Error;
    }
    memcpy(&c->s, s, sizeof c->s);
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    lqr_instance *c = (lqr_instance *)component;
    lqr_state *s = (lqr_state *)*FMUstate;
    if (s == NULL) {
        s = (lqr_state *)c->allocate(1, sizeof *s);
        if (s == NULL) {
            log_error(c, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
    }
    c->s.checksum = checksum(&c->s);
    memcpy(s, &c->s, sizeof *s);
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate)
{
    lqr_instance *c = (lqr_instance *)component;
    if (FMUstate == NULL) {
        log_error(c, "setFMUstate rejected: no state (NULL)");
        return fmi2Error;
    }
    return apply_state(c, (const lqr_state *)FMUstate, "setFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    if (FMUstate != NULL && *FMUstate != NULL) {
        ((lqr_instance *)component)->release(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate,
                                      size_t *size)
{
    (void)component;
    (void)FMUstate;
    *size = sizeof(lqr_state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    lqr_instance *c = (lqr_instance *)component;
    if (FMUstate == NULL || size < sizeof(lqr_state)) {
        log_error(c, "fmi2SerializeFMUstate: no state, or a buffer smaller than "
                  "fmi2SerializedFMUstateSize");
        return fmi2Error;
    }
    memcpy(serializedState, FMUstate, sizeof(lqr_state));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    lqr_instance *c = (lqr_instance *)component;
    lqr_state copy, *s;
    char why[MESSAGE_SIZE - 64], message[MESSAGE_SIZE];
    if (size != sizeof copy) {
        snprintf(message, sizeof message, "deSerializeFMUstate rejected: %lu bytes; valid: "
                 "%lu, a state this build serialized", (unsigned long)size,
                 (unsigned long)sizeof copy);
        log_error(c, message);
        return fmi2Error;
    }
    memcpy(&copy, serializedState, sizeof copy);
    if (check_state(&copy, why, sizeof why)) {
        snprintf(message, sizeof message, "deSerializeFMUstate rejected: %s", why);
        log_error(c, message);
        return fmi2Error;
    }
    s = (lqr_state *)*FMUstate;
    if (s == NULL) {
        s = (lqr_state *)c->allocate(1, sizeof *s);
        if (s == NULL) {
            log_error(c, "fmi2DeSerializeFMUstate: out of memory");
            return fmi2Error;
        }
    }
    memcpy(s, &copy, sizeof *s);
    *FMUstate = s;
    return fmi2OK;
}

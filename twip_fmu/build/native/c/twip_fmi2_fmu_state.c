/* Part of twip_fmi2_common.c, the FMI 2.0 core of the native plants: the FMU state, saved and
   restored (fmi2GetFMUstate, fmi2SetFMUstate), checked field by field before it is taken
   (state_ok, solver_ok) and serialized under a header with a checksum. The FMI 3.0 adapter
   (twip_fmi3.c) keeps its larger state with the same functions (state_kind).

   The third part twip_fmi2_common.c includes, after the values' calls: state_ok judges every
   restored field with valid, as fmi2SetReal judges a value. Like the other parts it is built
   within the adapter's translation unit, never by itself. */
#ifndef TWIP_FMI2_COMMON_C
#error "part of twip_fmi2_common.c, which includes it; not a translation unit"
#endif

/* -- FMU state ----------------------------------------------------------------------------- */

/* The memory of an FMU state of size bytes: existing, else allocated with the instance's
   callbacks (the FMI 3.0 adapter's are calloc and free); NULL, logged, when out of memory. The
   FMI 3.0 adapter keeps its own state (the FMI 2.0 one and more) with these functions too. */
static void *state_memory(const instance *m, const char *caller, void *existing, size_t size)
{
    char message[TWIP_MESSAGE_SIZE];
    void *state = existing != NULL ? existing : m->cb.allocateMemory(1, size);
    if (state == NULL) {
        format(message, sizeof message, "%s: out of memory", caller);
        log_message(m, fmi2Error, message);
    }
    return state;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    instance *m = (instance *)c;
    void *state;
    if (m == NULL || FMUstate == NULL) return fmi2Error;
    state = state_memory(m, "getFMUstate", *FMUstate, sizeof(model_state));
    if (state == NULL) return fmi2Error;
    memcpy(state, &m->s, sizeof m->s);
    *FMUstate = state;
    return fmi2OK;
}

/* -- validating a state -------------------------------------------------------------------- */

/* Each check below writes the reason into why and returns 0 if the state fails it. A state is
   data from outside (a host's buffer, bytes from a file): every field is checked as fmi2SetReal
   checks a value, so that no restored state can make a call hang, crash or return NaN. */

static int is_flag(double v) { return v == 0.0 || v == 1.0; }

static int is_count(double v) { return v >= 0.0 && v <= 9007199254740992.0 && v == floor(v); }

static int all_finite(const double *v, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* "the state's <field> = <value>; valid: <range>", returning 0. */
static int bad_field(char *why, size_t size, const char *field, double value, const char *range)
{
    char text[32];
    repr(value, text, sizeof text);
    format(why, size, "the state's %s = %s; valid: %s", field, text, range);
    return 0;
}

static int solver_ok(const model_state *s, char *why, size_t size)
{
    const twip_solver *v = &s->solver;
    const int running = s->phase == PHASE_STEP || s->phase == PHASE_EVENT
                        || s->phase == PHASE_CONTINUOUS;
    char range[64];
    int i;
    format(range, sizeof range, "%g <= rtol < 1", TWIP_MIN_TOLERANCE);
    if (!(v->rtol >= TWIP_MIN_TOLERANCE && v->rtol < 1.0))
        return bad_field(why, size, "solver rtol", v->rtol, range);
    if (v->atol != v->rtol) return bad_field(why, size, "solver atol", v->atol, "atol = rtol");
    if (running && v->rtol != s->tolerance)
        return bad_field(why, size, "solver rtol", v->rtol, "the state's tolerance");
    format(range, sizeof range, "%g", TWIP_DOP853_H_MAX);
    if (v->h_max != TWIP_DOP853_H_MAX) return bad_field(why, size, "solver h_max", v->h_max, range);
    if (!is_flag(v->has_h)) return bad_field(why, size, "solver has_h", v->has_h, "0 or 1");
    if (!is_flag(v->has_event))
        return bad_field(why, size, "solver has_event", v->has_event, "0 or 1");
    if (!is_flag(v->has_k)) return bad_field(why, size, "solver has_k", v->has_k, "0 or 1");
    if (!is_flag(v->has_segment))
        return bad_field(why, size, "solver has_segment", v->has_segment, "0 or 1");
    if (!is_flag(v->has_key)) return bad_field(why, size, "solver has_key", v->has_key, "0 or 1");
    if (!is_flag(v->just_rejected))
        return bad_field(why, size, "solver just_rejected", v->just_rejected, "0 or 1");
    format(range, sizeof range, "0 < h <= %g s", TWIP_DOP853_H_MAX);
    if (v->has_h && !(v->h > 0.0 && v->h <= v->h_max))
        return bad_field(why, size, "solver step size h", v->h, range);
    if (!isfinite(v->t)) return bad_field(why, size, "solver time t", v->t, "a finite number");
    for (i = 0; i < TWIP_N_STATES; ++i) {
        if (!isfinite(v->y[i]))
            return bad_field(why, size, "solver state y", v->y[i], "finite numbers");
    }
    if (!(v->err_prev >= 1e-4 && v->err_prev <= 1.0))
        return bad_field(why, size, "solver err_prev", v->err_prev, "1e-4 <= err_prev <= 1");
    if (v->has_event && !isfinite(v->event_time))
        return bad_field(why, size, "solver event_time", v->event_time, "a finite number");
    if (v->has_k && !all_finite(v->k, TWIP_N_STATES)) {
        format(why, size, "the state's solver stage k is not finite; valid: finite numbers");
        return 0;
    }
    if (v->has_segment) {
        if (!isfinite(v->segment_t0) || v->segment_t0 > v->t)
            return bad_field(why, size, "solver segment_t0", v->segment_t0,
                             "a finite number <= the solver's t");
        format(range, sizeof range, "0 < segment_h <= %g s", TWIP_DOP853_H_MAX);
        if (!(v->segment_h > 0.0 && v->segment_h <= v->h_max))
            return bad_field(why, size, "solver segment_h", v->segment_h, range);
        if (!all_finite(&v->rows[0][0], TWIP_N_STATES * TWIP_DOP853_ROWS)) {
            format(why, size, "the state's solver dense output is not finite; valid: finite "
                   "numbers");
            return 0;
        }
    }
    if (v->has_key && v->key != s->rhs_id)
        return bad_field(why, size, "solver key", v->key, "the state's rhs_id");
    if (!is_count(v->steps)) return bad_field(why, size, "solver steps", v->steps, "a count");
    if (!is_count(v->rejected))
        return bad_field(why, size, "solver rejected", v->rejected, "a count");
    return 1;
}

static int state_ok(const instance *m, const model_state *s, char *why, size_t size)
{
    char check[TWIP_MESSAGE_SIZE];
    double k[TWIP_N_COEFFICIENTS];
    const int before_exit = s->phase == PHASE_INSTANTIATED || s->phase == PHASE_INITIALIZATION;
    int vr, i, nan_inputs = 0;
    const char *end;
    if (memchr(s->guid, '\0', sizeof s->guid) == NULL || strcmp(s->guid, TWIP_GUID) != 0) {
        format(why, size, "the state is not of this FMU (another FMU or build, GUID %s)",
               TWIP_GUID);
        return 0;
    }
    if (s->type != m->s.type) {
        format(why, size, "the state is of an instance of the other FMU type");
        return 0;
    }
    if (s->phase < 0 || s->phase >= PHASE_COUNT
        || (s->type == fmi2CoSimulation
            && (s->phase == PHASE_EVENT || s->phase == PHASE_CONTINUOUS))
        || (s->type == fmi2ModelExchange && s->phase == PHASE_STEP)) {
        format(why, size, "the state has no valid phase (%d)", s->phase);
        return 0;
    }
    if (s->fallen != 0 && s->fallen != 1) {
        format(why, size, "the state's fallen = %d; valid: 0 or 1", s->fallen);
        return 0;
    }
    end = memchr(s->failure, '\0', sizeof s->failure);
    if ((s->failed != 0 && s->failed != 1) || end == NULL
        || (s->failed == 1) != (s->failure[0] != '\0')) {
        format(why, size, "the state's failure record is malformed");
        return 0;
    }
    for (i = 0; s->failure + i < end; ++i) {
        if (s->failure[i] < ' ' || s->failure[i] > '~') {
            format(why, size, "the state's failure message is not printable text");
            return 0;
        }
    }
    for (vr = 0; vr < TWIP_N_VARIABLES; ++vr) {
        const twip_variable *v = &twip_variables[vr];
        if (v->kind == TWIP_PARAMETER || v->kind == TWIP_INPUT) {
            if (!valid(v, s->values[vr], check, sizeof check)) {
                format(why, size, "the state's %s", check);
                return 0;
            }
        } else if (s->values[vr] != 0.0) {
            format(why, size, "the state's slot of %s (value reference %d) holds a value; "
                   "valid: 0", v->name, vr);
            return 0;
        } else if (v->kind == TWIP_STATE
                   && !(before_exit ? valid(v, s->y[v->index], check, sizeof check)
                                    : (isfinite(s->y[v->index]) != 0
                                       || valid(v, s->y[v->index], check, sizeof check)))) {
            /* Before initialization a state is a start value, with its range; after it, the
               solution, any finite value (Model Exchange may go past the ground). */
            format(why, size, "the state's %s", check);
            return 0;
        }
    }
    if (s->fallen && s->type == fmi2CoSimulation) {
        if (fabs(s->y[TWIP_PHI]) != HALF_PI)
            return bad_field(why, size, "phi", s->y[TWIP_PHI], "+-pi/2 once fallen");
        for (i = 0; i < TWIP_N_SPEEDS; ++i) {
            if (s->y[twip_speeds[i]] != 0.0)
                return bad_field(why, size, state_variable(twip_speeds[i])->name,
                                 s->y[twip_speeds[i]], "0 once fallen");
        }
    }
    twip_coefficients(s->values, k);
    if (memcmp(k, s->k, sizeof k) != 0) {
        format(why, size, "the state's coefficients do not match its parameters");
        return 0;
    }
    if (!isfinite(s->time)) return bad_field(why, size, "time", s->time, "a finite number");
    {
        model_state slack;
        set_time(&slack, s->time);
        if (slack.time_slack != s->time_slack)
            return bad_field(why, size, "time_slack", s->time_slack, "1e-9 max(1, |time|)");
    }
    format(check, sizeof check, "%g <= tolerance < 1", TWIP_MIN_TOLERANCE);
    if (!(s->tolerance >= TWIP_MIN_TOLERANCE && s->tolerance < 1.0))
        return bad_field(why, size, "tolerance", s->tolerance, check);
    for (i = 0; i < TWIP_N_INPUTS; ++i) {
        if (isnan(s->rhs_inputs[i])) {
            ++nan_inputs;
        } else if (!valid(&twip_variables[twip_input_vr[i]], s->rhs_inputs[i], check,
                          sizeof check)) {
            format(why, size, "the state's solver input %s", check);
            return 0;
        }
    }
    if (nan_inputs != 0 && nan_inputs != TWIP_N_INPUTS) {
        format(why, size, "the state's solver inputs are partly unset; valid: all or none");
        return 0;
    }
    if (!is_count(s->rhs_id)) return bad_field(why, size, "rhs_id", s->rhs_id, "a count");
    if (!adapter_state_ok(s, why, size)) return 0;
    return solver_ok(s, why, size);
}

/* 0 if s is a state this instance can take, else -1 with the reason logged. */
static int acceptable(const instance *m, const model_state *s, const char *caller)
{
    char message[TWIP_MESSAGE_SIZE], why[TWIP_MESSAGE_SIZE];
    if (state_ok(m, s, why, sizeof why)) return 0;
    format(message, sizeof message, "%s rejected: %s; the instance is unchanged", caller, why);
    log_message(m, fmi2Error, message);
    return -1;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    instance *m = (instance *)c;
    if (m == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        log_message(m, fmi2Error, "setFMUstate rejected: the state is NULL");
        return fmi2Error;
    }
    if (acceptable(m, (const model_state *)FMUstate, "setFMUstate") != 0) return fmi2Error;
    memcpy(&m->s, FMUstate, sizeof m->s);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    instance *m = (instance *)c;
    if (m == NULL || FMUstate == NULL) return fmi2Error;
    if (*FMUstate != NULL) m->cb.freeMemory(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

static unsigned long long checksum(const void *data, size_t size)
{
    const unsigned char *p = (const unsigned char *)data;
    unsigned long long hash = 14695981039346656037ULL;
    size_t i;
    for (i = 0; i < size; ++i) {
        hash ^= p[i];
        hash *= 1099511628211ULL;
    }
    return hash;
}

/* The serialized form of a state: a state_header, then the state's bytes. Writes it into out
   (size bytes) and returns 0, else logs what the call needs and returns -1. */
static int serialize_state(const instance *m, const char *caller, const state_kind *kind,
                           const void *state, void *out, size_t size)
{
    state_header header;
    char message[TWIP_MESSAGE_SIZE];
    if (state == NULL || out == NULL || size != sizeof header + kind->size) {
        format(message, sizeof message, "%s: needs a state and %lu bytes", caller,
               (unsigned long)(sizeof header + kind->size));
        log_message(m, fmi2Error, message);
        return -1;
    }
    memset(&header, 0, sizeof header);
    memcpy(header.magic, kind->magic, sizeof header.magic);
    format(header.guid, sizeof header.guid, "%s", TWIP_GUID);
    header.size = kind->size;
    header.checksum = checksum(state, kind->size);
    memcpy(out, &header, sizeof header);
    memcpy((char *)out + sizeof header, state, kind->size);
    return 0;
}

/* 0 if the serialized bytes in (size bytes) are a state of this FMU, undamaged, that
   kind->acceptable takes: then it is in *FMUstate (the host's state, else new memory). Else -1
   with the reason logged, and *FMUstate as it was. */
static int deserialize_state(const instance *m, const char *caller, const state_kind *kind,
                             const void *owner, const void *in, size_t size, void **FMUstate)
{
    state_header header;
    char message[TWIP_MESSAGE_SIZE];
    void *candidate; /* aligned: the host's bytes may sit at any address */
    if (in == NULL || size != sizeof header + kind->size) {
        format(message, sizeof message, "%s rejected: the bytes are not a state of this FMU "
               "(wrong size: %lu bytes; valid: %lu)", caller, (unsigned long)size,
               (unsigned long)(sizeof header + kind->size));
        log_message(m, fmi2Error, message);
        return -1;
    }
    memcpy(&header, in, sizeof header);
    if (memcmp(header.magic, kind->magic, sizeof header.magic) != 0
        || strncmp(header.guid, TWIP_GUID, sizeof header.guid) != 0
        || header.size != kind->size) {
        format(message, sizeof message, "%s rejected: the bytes are not a state of this FMU "
               "(another FMU, build or layout)", caller);
        log_message(m, fmi2Error, message);
        return -1;
    }
    candidate = state_memory(m, caller, NULL, kind->size);
    if (candidate == NULL) return -1;
    memcpy(candidate, (const char *)in + sizeof header, kind->size);
    if (checksum(candidate, kind->size) != header.checksum) {
        format(message, sizeof message, "%s rejected: the bytes are damaged (their checksum "
               "does not match)", caller);
        log_message(m, fmi2Error, message);
        m->cb.freeMemory(candidate);
        return -1;
    }
    if (kind->acceptable(owner, candidate, caller) != 0) {
        m->cb.freeMemory(candidate);
        return -1;
    }
    if (*FMUstate == NULL) {
        *FMUstate = candidate;
    } else {
        memcpy(*FMUstate, candidate, kind->size);
        m->cb.freeMemory(candidate);
    }
    return 0;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    (void)FMUstate;
    if (c == NULL || size == NULL) return fmi2Error;
    *size = sizeof(state_header) + ((const instance *)c)->state->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    const instance *m = (const instance *)c;
    if (m == NULL) return fmi2Error;
    return serialize_state(m, "serializeFMUstate", m->state, FMUstate, serializedState, size) == 0
               ? fmi2OK : fmi2Error;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    const instance *m = (const instance *)c;
    if (m == NULL || FMUstate == NULL) return fmi2Error;
    return deserialize_state(m, "deSerializeFMUstate", m->state, m->state_owner, serializedState,
                             size, FMUstate) == 0 ? fmi2OK : fmi2Error;
}

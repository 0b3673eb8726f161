/* Part of twip_fmi2_common.c, the FMI 2.0 core of the native plants: fmi2GetReal,
   fmi2GetBoolean, fmi2GetString and their setters.

   Included by twip_fmi2_common.c after the life cycle, once the checks it applies (settable,
   valid) and the adapter's hooks (is_integer, read_output) exist; so it compiles inside an
   adapter only. */
#ifndef TWIP_FMI2_COMMON_C
#error "part of twip_fmi2_common.c, which includes it; not a translation unit"
#endif

/* -- values -------------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    instance *m = (instance *)c;
    fmi2Status status = fmi2OK;
    double dy[TWIP_N_STATES];
    int have_dy = 0;
    output_cache cache;
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    cache.have = 0;
    for (i = 0; i < nvr; ++i) {
        const twip_variable *v = vr[i] < TWIP_N_VARIABLES ? &twip_variables[vr[i]] : NULL;
        switch (v != NULL && !is_integer(v) ? (int)v->kind : -1) {
        case TWIP_PARAMETER:
        case TWIP_INPUT:
            value[i] = m->s.values[vr[i]];
            break;
        case TWIP_STATE:
        case TWIP_CALCULATED:
            if (read_output(m, v, vr[i], &cache, &value[i]) != fmi2OK) status = fmi2Error;
            break;
        case TWIP_DERIVATIVE:
            if (!have_dy) derivatives(&m->s, dy);
            have_dy = 1;
            value[i] = dy[v->index];
            if (!isfinite(value[i])) status = not_finite(m, "getReal", v, value[i], m->s.y);
            break;
        default:
            value[i] = 0.0;
            status = not_of_type(m, "getReal", vr[i], "a Real", 0);
        }
    }
    return status;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    instance *m = (instance *)c;
    fmi2Status status = fmi2OK;
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (vr[i] == TWIP_VR_FALLEN) {
            value[i] = m->s.fallen ? fmi2True : fmi2False;
        } else {
            value[i] = fmi2False;
            status = not_of_type(m, "getBoolean", vr[i], "a Boolean", 0);
        }
    }
    return status;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    for (i = 0; i < nvr; ++i) value[i] = "";
    return none_of_type(c, "getString:", vr, nvr, "String");
}

static fmi2Status set_value(instance *m, fmi2ValueReference vr, double value, int integer)
{
    const char *call = integer ? "setInteger rejected" : "setReal rejected";
    char why[TWIP_MESSAGE_SIZE], message[TWIP_MESSAGE_SIZE];
    const twip_variable *v = vr < TWIP_N_VARIABLES ? &twip_variables[vr] : NULL;
    if (v == NULL || v->kind == TWIP_BOOLEAN || is_integer(v) != integer)
        return not_of_type(m, call, vr, integer ? "an Integer" : "a Real", 1);
    if (!settable(m, v, why, sizeof why) || !valid(v, value, why, sizeof why)) {
        /* The value is not applied: the previous one stays. */
        format(message, sizeof message, "%s: %s", call, why);
        reject(m, message);
        return fmi2Error;
    }
    if (v->kind == TWIP_STATE) {
        m->s.y[v->index] = value;
    } else {
        m->s.values[vr] = value;
        /* Kept current so that calculated outputs read before initialization are right. */
        if (v->kind == TWIP_PARAMETER) twip_coefficients(m->s.values, m->s.k);
    }
    return fmi2OK;
}

TWIP_SET_VALUES(fmi2SetReal, fmi2Real, 0)

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE], name[32];
    size_t i;
    (void)value;
    if (m == NULL || (nvr > 0 && vr == NULL)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        /* The same reasons as the Python FMU's (twip_fmu/table_slave.py): the only Boolean,
           fallen, is a calculated output. */
        if (vr[i] == TWIP_VR_FALLEN) {
            format(name, sizeof name, "%s", twip_variables[TWIP_VR_FALLEN].name);
            format(message, sizeof message,
                   "setBoolean rejected: %s is a calculated output and cannot be set", name);
        } else {
            format(message, sizeof message,
                   "setBoolean rejected: value reference %u is not a Boolean variable", vr[i]);
        }
        reject(m, message);
    }
    return nvr > 0 ? fmi2Error : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)value;
    return none_of_type(c, "setString rejected:", vr, nvr, "String");
}

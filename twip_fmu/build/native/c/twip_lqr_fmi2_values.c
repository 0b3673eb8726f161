/* Part of twip_lqr_fmi2.c, the native LQR controller's FMI 2.0 adapter: the get and set calls
   of every type, through the checks (check_value, not_settable) defined before them.

   twip_lqr_fmi2.c includes it after the life cycle: the adapter stays one translation unit
   whose helpers are static, which twip_lqr_fmi3.c compiles again with renamed fmi2 functions.
   The builder copies it into sources/; SourceFiles names twip_lqr_fmi2.c alone. */
#ifndef TWIP_LQR_FMI2_C
#error "part of twip_lqr_fmi2.c, which includes it; not a translation unit"
#endif

static fmi2Status set_values(lqr_instance *c, const char *function, lqr_type type,
                             const fmi2ValueReference vr[], size_t nvr, const double *reals,
                             const fmi2Boolean *booleans)
{
    char why[MESSAGE_SIZE - 64], message[MESSAGE_SIZE];
    fmi2Status status = fmi2OK;
    size_t i;
    for (i = 0; i < nvr; ++i) {
        double value;
        if (vr[i] >= LQR_N_VARIABLES || lqr_variables[vr[i]].type != type) {
            snprintf(message, sizeof message, "%s rejected: value reference %u is not a %s "
                     "variable", function, vr[i], type == LQR_REAL ? "Real" : "Boolean");
            status = reject(c, message);
            continue;
        }
        value = type == LQR_REAL ? reals[i] : (booleans[i] != fmi2False ? 1.0 : 0.0);
        if (not_settable(&lqr_variables[vr[i]], c->s.phase, why, sizeof why)
            || check_value(vr[i], value, why, sizeof why)) {
            snprintf(message, sizeof message, "%s rejected: %s", function, why);
            status = reject(c, message);
            continue;
        }
        c->s.values[vr[i]] = value;
    }
    return status;
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    return set_values((lqr_instance *)component, "setReal", LQR_REAL, vr, nvr, value, NULL);
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    return set_values((lqr_instance *)component, "setBoolean", LQR_BOOLEAN, vr, nvr, NULL,
                      value);
}

/* A set of a type the controller has no variable of: the first value reference is refused and
   the instance failed, as by any rejected value. */
static fmi2Status set_none(fmi2Component component, const char *function,
                           const fmi2ValueReference vr[], size_t nvr, const char *type)
{
    char message[128];
    if (nvr == 0) return fmi2OK;
    snprintf(message, sizeof message, "%s rejected: value reference %u: this FMU has no %s",
             function, vr[0], type);
    return reject((lqr_instance *)component, message);
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)value;
    return set_none(component, "setInteger", vr, nvr, "Integer");
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)value;
    return set_none(component, "setString", vr, nvr, "String");
}

static fmi2Status bad_read(lqr_instance *c, const char *function, fmi2ValueReference vr,
                           const char *type)
{
    char message[160];
    snprintf(message, sizeof message, "%s: value reference %u is not a %s variable", function,
             vr, type);
    log_error(c, message);
    return fmi2Error;
}

/* fmi2GetReal (reals) and fmi2GetBoolean (booleans): stops at the first value reference that is
   not a variable of the type. */
static fmi2Status get_values(lqr_instance *c, const char *function, lqr_type type,
                             const fmi2ValueReference vr[], size_t nvr, fmi2Real *reals,
                             fmi2Boolean *booleans)
{
    size_t i;
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= LQR_N_VARIABLES || lqr_variables[vr[i]].type != type)
            return bad_read(c, function, vr[i], type == LQR_REAL ? "Real" : "Boolean");
        if (type == LQR_REAL) {
            reals[i] = c->s.values[vr[i]];
        } else {
            booleans[i] = c->s.values[vr[i]] != 0.0 ? fmi2True : fmi2False;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    return get_values((lqr_instance *)component, "getReal", LQR_REAL, vr, nvr, value, NULL);
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    return get_values((lqr_instance *)component, "getBoolean", LQR_BOOLEAN, vr, nvr, NULL,
                      value);
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    (void)value;
    return nvr == 0 ? fmi2OK : bad_read((lqr_instance *)component, "getInteger", vr[0],
                                        "Integer");
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)value;
    return nvr == 0 ? fmi2OK : bad_read((lqr_instance *)component, "getString", vr[0],
                                        "String");
}

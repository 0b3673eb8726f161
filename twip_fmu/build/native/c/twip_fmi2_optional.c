/* The FMI 2.0 functions that the native plant (twip_fmi2_common.c) and the native controller
   (twip_lqr_fmi2.c) answer alike: the version inquiries, the status inquiries of a doStep that
   never runs asynchronously, and the optional calls neither provides, each refused in one
   wording. Included by both after their own definitions; not a translation unit of its own.

   Before the include, each defines refuse_optional(c, status, text): text logged with status
   by the instance c, status returned (no instance: fmi2Error); and last_successful_time(c),
   the time the last successful doStep ended at. */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

/* The inputs are held over a step, not interpolated, and the outputs have no derivatives. */
#define NO_DERIVATIVES(NAME, VALUE, TEXT)                                                      \
    fmi2Status fmi2##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,          \
                          const fmi2Integer order[], VALUE value[])                            \
    {                                                                                          \
        (void)vr;                                                                              \
        (void)nvr;                                                                             \
        (void)order;                                                                           \
        (void)value;                                                                           \
        return refuse_optional(c, fmi2Error, TEXT);                                            \
    }

NO_DERIVATIVES(SetRealInputDerivatives, const fmi2Real,
               "setRealInputDerivatives: inputs are held, not interpolated "
               "(canInterpolateInputs = false)")
NO_DERIVATIVES(GetRealOutputDerivatives, fmi2Real,
               "getRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)")

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return refuse_optional(c, fmi2Error, "getDirectionalDerivative: not provided "
                           "(providesDirectionalDerivative = false)");
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return refuse_optional(c, fmi2Error, "cancelStep: doStep never runs asynchronously, nothing to "
                           "cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    (void)value;
    return refuse_optional(c, fmi2Discard, "getStatus: no status, doStep never returns "
                           "fmi2Pending");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (c == NULL || value == NULL) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = last_successful_time(c);
        return fmi2OK;
    }
    return refuse_optional(c, fmi2Discard, "getRealStatus: only fmi2LastSuccessfulTime is "
                           "provided");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s;
    (void)value;
    return refuse_optional(c, fmi2Discard, "getIntegerStatus: no Integer status is provided");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (c == NULL || value == NULL) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False; /* the FMU never asks the master to stop */
        return fmi2OK;
    }
    return refuse_optional(c, fmi2Discard, "getBooleanStatus: only fmi2Terminated is provided");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s;
    (void)value;
    return refuse_optional(c, fmi2Discard, "getStringStatus: no String status is provided");
}

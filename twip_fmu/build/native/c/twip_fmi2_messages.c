/* Part of twip_fmi2_common.c, the FMI 2.0 core of the native plants: the messages (numbers
   printed as Python's repr prints them, the logger, the failed instance and its first reason)
   and the refusals every call shares (wrong phase, a time not finite, a value reference of no
   variable of the type).

   twip_fmi2_common.c includes it right after PHASE_NAME and CATEGORY, which it uses, and before
   everything else, which uses it. No translation unit of its own: the core lives in each
   adapter's one translation unit, its helpers static (twip_fmi2_common.h tells why), and
   sources/ carries this file without SourceFiles naming it. */
#ifndef TWIP_FMI2_COMMON_C
#error "part of twip_fmi2_common.c, which includes it; not a translation unit"
#endif

/* -- messages ------------------------------------------------------------------------------ */

/* v as Python's repr writes it: the shortest digits that read back as v, in fixed notation for
   decimal exponents -4 to 15, else d.ddde+XX. The Python FMU's messages print numbers so. */
static void repr(double v, char *out, size_t size)
{
    char buf[40], digits[24];
    int precision, exponent = 0, n = 0, i, at;
    const char *p;
    char *end = out + size - 1, *o = out;
    if (size == 0) return;
    if (isnan(v)) { snprintf(out, size, "nan"); return; }
    if (isinf(v)) { snprintf(out, size, v > 0 ? "inf" : "-inf"); return; }
    if (v == 0.0) { snprintf(out, size, signbit(v) ? "-0.0" : "0.0"); return; }
    for (precision = 0; precision < 17; ++precision) {
        snprintf(buf, sizeof buf, "%.*e", precision, v);
        if (strtod(buf, NULL) == v) break;
    }
    /* Digits before the exponent, whatever the locale's decimal separator. */
    for (p = buf; *p && *p != 'e' && *p != 'E'; ++p) {
        if (*p >= '0' && *p <= '9' && n < (int)sizeof digits - 1) digits[n++] = *p;
    }
    if (*p) exponent = atoi(p + 1);
    while (n > 1 && digits[n - 1] == '0') --n;
    digits[n] = '\0';
#define PUT(ch) do { if (o < end) *o++ = (ch); } while (0)
    if (v < 0) PUT('-');
    if (exponent >= -4 && exponent < 16) {
        if (exponent >= 0) {
            for (i = 0; i <= exponent; ++i) PUT(i < n ? digits[i] : '0');
            PUT('.');
            if (n > exponent + 1) {
                for (i = exponent + 1; i < n; ++i) PUT(digits[i]);
            } else {
                PUT('0');
            }
        } else {
            PUT('0');
            PUT('.');
            for (i = 0; i < -exponent - 1; ++i) PUT('0');
            for (i = 0; i < n; ++i) PUT(digits[i]);
        }
    } else {
        PUT(digits[0]);
        if (n > 1) {
            PUT('.');
            for (i = 1; i < n; ++i) PUT(digits[i]);
        }
        PUT('e');
        PUT(exponent < 0 ? '-' : '+');
        at = exponent < 0 ? -exponent : exponent;
        if (at >= 100) PUT((char)('0' + at / 100));
        PUT((char)('0' + at / 10 % 10));
        PUT((char)('0' + at % 10));
    }
#undef PUT
    *o = '\0';
}

static void format(char *out, size_t size, const char *fmt, ...)
{
    va_list args;
    va_start(args, fmt);
    vsnprintf(out, size, fmt, args);
    va_end(args);
}

/* format, after what out already holds (truncated at size). */
static void append(char *out, size_t size, const char *fmt, ...)
{
    va_list args;
    const size_t used = strlen(out);
    if (used + 1 >= size) return;
    va_start(args, fmt);
    vsnprintf(out + used, size - used, fmt, args);
    va_end(args);
}

static void emit(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status status,
                 const char *category, const char *text)
{
    /* FMI 2.0's logger takes a printf format: a "%" in the text must not read stray
       arguments. The messages come from this file, the variable table and numbers; only a
       category name passed by the host could carry one. */
    char escaped[2 * TWIP_MESSAGE_SIZE];
    size_t i = 0;
    for (; *text && i + 2 < sizeof escaped; ++text) {
        if (*text == '%') escaped[i++] = '%';
        escaped[i++] = *text;
    }
    escaped[i] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, escaped);
}

static void log_message(const instance *m, fmi2Status status, const char *text)
{
    int category;
    switch (status) {
    case fmi2Warning: category = CAT_WARNING; break;
    case fmi2Discard: category = CAT_DISCARD; break;
    case fmi2Error: category = CAT_ERROR; break;
    case fmi2Fatal: category = CAT_FATAL; break;
    default: category = CAT_ALL; break;
    }
    if (m->cb.logger == NULL) return;
    if (status == fmi2OK || status == fmi2Pending || status == fmi2Discard) {
        if (!m->logging_on || !(m->categories & (1u << category))) return;
    }
    emit(&m->cb, m->name, status, CATEGORY[category], text);
}

/* The instance is failed from now on; the first reason is the one every refusal repeats. */
static void reject(instance *m, const char *message)
{
    if (!m->s.failed) {
        m->s.failed = 1;
        format(m->s.failure, sizeof m->s.failure, "%s", message);
    }
    log_message(m, fmi2Error, message);
}

/* A call this FMU does not provide: text logged with status, which the call returns (fmi2Error
   without an instance to log to). */
static fmi2Status refuse_call(fmi2Component c, fmi2Status status, const char *text)
{
    if (c == NULL) return fmi2Error;
    log_message((const instance *)c, status, text);
    return status;
}

/* Each of the nvr value references refused by call ("getString:", "setString rejected:"): the
   FMU has no variable of the type. A get is an error logged, a set a rejected value (the
   instance is failed, as by any rejected value); fmi2Error unless nvr is 0. No instance or no
   value references: fmi2Error, nothing logged. */
static fmi2Status none_of_type(fmi2Component c, const char *call, const fmi2ValueReference vr[],
                               size_t nvr, const char *type)
{
    instance *m = (instance *)c;
    char message[TWIP_MESSAGE_SIZE];
    const int rejects = strncmp(call, "set", 3) == 0;
    size_t i;
    if (m == NULL || (nvr > 0 && vr == NULL)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        format(message, sizeof message, "%s value reference %u: this FMU has no %s", call, vr[i],
               type);
        if (rejects) {
            reject(m, message);
        } else {
            log_message(m, fmi2Error, message);
        }
    }
    return nvr > 0 ? fmi2Error : fmi2OK;
}

/* 0 if the instance is in phase, where caller may run; else 1, the instance failed with the
   refusal "<caller> called in <its phase>". */
static int out_of_phase(instance *m, const char *caller, int phase)
{
    char message[TWIP_MESSAGE_SIZE];
    if (m->s.phase == phase) return 0;
    format(message, sizeof message, "%s called in %s", caller, PHASE_NAME[m->s.phase]);
    reject(m, message);
    return 1;
}

/* 0 if the time t is finite; else 1, the instance failed with "<what> = <t> is not finite". */
static int not_finite_time(instance *m, const char *what, double t)
{
    char message[TWIP_MESSAGE_SIZE], text[32];
    if (isfinite(t)) return 0;
    repr(t, text, sizeof text);
    format(message, sizeof message, "%s = %s is not finite", what, text);
    reject(m, message);
    return 1;
}

static int unusable(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                    const void *value)
{
    return c == NULL || (nvr > 0 && (vr == NULL || value == NULL));
}

static fmi2Status not_of_type(instance *m, const char *call, fmi2ValueReference vr,
                              const char *what, int set)
{
    char message[TWIP_MESSAGE_SIZE];
    format(message, sizeof message, "%s: value reference %u is not %s variable", call, vr, what);
    if (set) {
        reject(m, message);
    } else {
        log_message(m, fmi2Error, message);
    }
    return fmi2Error;
}

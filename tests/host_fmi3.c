/* A minimal FMI 3.0 host with no Python: load an FMU's binary, run it, print the outputs.

   host_fmi3 LIBRARY TOKEN MODE STEPS STEP_SIZE STARTS OUTPUTS
     MODE     cs (Co-Simulation), cs-early (earlyReturnAllowed and eventModeUsed: the host
              follows the FMU's early returns and enters event mode when asked), or me (Model
              Exchange, explicit Euler with STEP_SIZE, event indicator and state events)
     STARTS   start values "vr=value,vr=value" set before initialization ("-": none)
     OUTPUTS  value references "vr,vr,..." read after every step

   Prints "final vr=value ..." (%.17g), "events N" (early returns in cs-early, state events in
   me) and "state ok" once a serialized state, restored mid-run, has replayed the next step to
   the same bits. Exit status 1 with the FMU's message on stderr when a call fails. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "third_party/fmi3Functions.h"

/* tests/host_fmi3_loop.c includes this file for the helpers up to HOST_FMI3_HELPERS_ONLY:
   the log, the FMI 3.0 functions and their loading, and argument parsing of both hosts. */
#ifndef MAX_VARIABLES
#define MAX_VARIABLES 64
#endif

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                        fmi3String message)
{
    (void)env;
    if (status != fmi3OK) fprintf(stderr, "[%d] %s: %s\n", (int)status, category, message);
}

static int load(void *library, const char *name, void **slot)
{
    *slot = dlsym(library, name);
    if (*slot == NULL) fprintf(stderr, "%s not found: %s\n", name, dlerror());
    return *slot == NULL;
}

/* "a,b,c" into vr[]; the count. */
static size_t parse_vrs(const char *text, fmi3ValueReference *vr)
{
    size_t n = 0;
    char *copy = strdup(text), *item, *save = NULL;
    for (item = strtok_r(copy, ",", &save); item != NULL && n < MAX_VARIABLES;
         item = strtok_r(NULL, ",", &save)) {
        vr[n++] = (fmi3ValueReference)strtoul(item, NULL, 10);
    }
    free(copy);
    return n;
}

/* "vr=value,..." into vr[] and value[]; the count. */
static size_t parse_starts(const char *text, fmi3ValueReference *vr, double *value)
{
    size_t n = 0;
    char *copy, *item, *save = NULL;
    if (strcmp(text, "-") == 0) return 0;
    copy = strdup(text);
    for (item = strtok_r(copy, ",", &save); item != NULL && n < MAX_VARIABLES;
         item = strtok_r(NULL, ",", &save)) {
        char *equals = strchr(item, '=');
        if (equals == NULL) continue;
        vr[n] = (fmi3ValueReference)strtoul(item, NULL, 10);
        value[n++] = strtod(equals + 1, NULL);
    }
    free(copy);
    return n;
}

typedef struct {
    fmi3InstantiateCoSimulationTYPE *instantiate_cs;
    fmi3InstantiateModelExchangeTYPE *instantiate_me;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_initialization;
    fmi3ExitInitializationModeTYPE *exit_initialization;
    fmi3EnterEventModeTYPE *enter_event_mode;
    fmi3UpdateDiscreteStatesTYPE *update_discrete_states;
    fmi3EnterStepModeTYPE *enter_step_mode;
    fmi3EnterContinuousTimeModeTYPE *enter_continuous_time_mode;
    fmi3TerminateTYPE *terminate;
    fmi3SetFloat64TYPE *set_float64;
    fmi3GetFloat64TYPE *get_float64;
    fmi3DoStepTYPE *do_step;
    fmi3SetTimeTYPE *set_time;
    fmi3GetContinuousStatesTYPE *get_states;
    fmi3SetContinuousStatesTYPE *set_states;
    fmi3GetContinuousStateDerivativesTYPE *get_derivatives;
    fmi3GetEventIndicatorsTYPE *get_event_indicators;
    fmi3CompletedIntegratorStepTYPE *completed_integrator_step;
    fmi3GetNumberOfContinuousStatesTYPE *number_of_states;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *serialized_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
} api;

#define LOAD(field, name) failed |= load(library, name, (void **)&f->field)

static int load_api(void *library, api *f)
{
    int failed = 0;
    LOAD(instantiate_cs, "fmi3InstantiateCoSimulation");
    LOAD(instantiate_me, "fmi3InstantiateModelExchange");
    LOAD(free_instance, "fmi3FreeInstance");
    LOAD(enter_initialization, "fmi3EnterInitializationMode");
    LOAD(exit_initialization, "fmi3ExitInitializationMode");
    LOAD(enter_event_mode, "fmi3EnterEventMode");
    LOAD(update_discrete_states, "fmi3UpdateDiscreteStates");
    LOAD(enter_step_mode, "fmi3EnterStepMode");
    LOAD(enter_continuous_time_mode, "fmi3EnterContinuousTimeMode");
    LOAD(terminate, "fmi3Terminate");
    LOAD(set_float64, "fmi3SetFloat64");
    LOAD(get_float64, "fmi3GetFloat64");
    LOAD(do_step, "fmi3DoStep");
    LOAD(set_time, "fmi3SetTime");
    LOAD(get_states, "fmi3GetContinuousStates");
    LOAD(set_states, "fmi3SetContinuousStates");
    LOAD(get_derivatives, "fmi3GetContinuousStateDerivatives");
    LOAD(get_event_indicators, "fmi3GetEventIndicators");
    LOAD(completed_integrator_step, "fmi3CompletedIntegratorStep");
    LOAD(number_of_states, "fmi3GetNumberOfContinuousStates");
    LOAD(get_state, "fmi3GetFMUState");
    LOAD(set_state, "fmi3SetFMUState");
    LOAD(free_state, "fmi3FreeFMUState");
    LOAD(serialized_size, "fmi3SerializedFMUStateSize");
    LOAD(serialize, "fmi3SerializeFMUState");
    LOAD(deserialize, "fmi3DeserializeFMUState");
    return failed;
}

#undef LOAD

#ifndef HOST_FMI3_HELPERS_ONLY

/* Serialize the instance's state, take one step, restore from the bytes, take it again: the
   outputs must be bit-identical. Returns 0 if they are, *t then the end of that step. */
static int check_state(const api *f, fmi3Instance c, double *t, double h,
                       const fmi3ValueReference *out, size_t n_out)
{
    fmi3FMUState state = NULL, restored = NULL;
    fmi3Boolean event, terminate, early;
    double last, first[MAX_VARIABLES], again[MAX_VARIABLES];
    size_t size = 0;
    unsigned char *bytes;
    int same;
    if (f->get_state(c, &state) != fmi3OK || f->serialized_size(c, state, &size) != fmi3OK)
        return 1;
    bytes = (unsigned char *)malloc(size);
    if (bytes == NULL || f->serialize(c, state, bytes, size) != fmi3OK) {
        free(bytes);
        return 1;
    }
    f->free_state(c, &state);
    if (f->do_step(c, *t, h, fmi3False, &event, &terminate, &early, &last) != fmi3OK
        || f->get_float64(c, out, n_out, first, n_out) != fmi3OK
        || f->deserialize(c, bytes, size, &restored) != fmi3OK
        || f->set_state(c, restored) != fmi3OK
        || f->do_step(c, *t, h, fmi3False, &event, &terminate, &early, &last) != fmi3OK
        || f->get_float64(c, out, n_out, again, n_out) != fmi3OK) {
        free(bytes);
        f->free_state(c, &restored);
        return 1;
    }
    same = memcmp(first, again, n_out * sizeof *first) == 0;
    *t = early ? last : *t + h;
    free(bytes);
    f->free_state(c, &restored);
    return same ? 0 : 1;
}

static int fail(const char *what)
{
    fprintf(stderr, "host_fmi3: %s failed\n", what);
    return 1;
}

static int run_cs(const api *f, fmi3Instance c, int early_mode, long steps, double h,
                  const fmi3ValueReference *out, size_t n_out, int *events)
{
    double t = 0.0, end;
    long i;
    int checked = 0;
    for (i = 0; i < steps; ++i) {
        end = (double)(i + 1) * h;
        while (t < end) {
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            double last = t;
            if (!checked && i == steps / 4) {
                if (check_state(f, c, &t, end - t, out, n_out)) return fail("state round trip");
                printf("state ok\n");
                checked = 1;
                continue;
            }
            if (f->do_step(c, t, end - t, fmi3False, &event, &terminate, &early, &last)
                != fmi3OK)
                return fail("fmi3DoStep");
            t = early ? last : end;
            if (early) ++*events;
            if (early_mode && event) {
                fmi3Boolean again = fmi3True, stop, nominals, values, defined;
                double next;
                if (f->enter_event_mode(c) != fmi3OK) return fail("fmi3EnterEventMode");
                while (again) {
                    if (f->update_discrete_states(c, &again, &stop, &nominals, &values,
                                                  &defined, &next) != fmi3OK)
                        return fail("fmi3UpdateDiscreteStates");
                }
                if (f->enter_step_mode(c) != fmi3OK) return fail("fmi3EnterStepMode");
            }
        }
    }
    return 0;
}

static int run_me(const api *f, fmi3Instance c, long steps, double h, int *events)
{
    double x[MAX_VARIABLES], dx[MAX_VARIABLES], z = 0.0, z_previous;
    size_t nx = 0, j;
    long i;
    fmi3Boolean again = fmi3True, stop, nominals, values, defined, enter, terminate;
    double next;
    if (f->number_of_states(c, &nx) != fmi3OK || nx > MAX_VARIABLES)
        return fail("fmi3GetNumberOfContinuousStates");
    while (again) {
        if (f->update_discrete_states(c, &again, &stop, &nominals, &values, &defined, &next)
            != fmi3OK)
            return fail("fmi3UpdateDiscreteStates");
    }
    if (f->enter_continuous_time_mode(c) != fmi3OK) return fail("fmi3EnterContinuousTimeMode");
    if (f->get_event_indicators(c, &z, 1) != fmi3OK) return fail("fmi3GetEventIndicators");
    for (i = 0; i < steps; ++i) {
        if (f->get_states(c, x, nx) != fmi3OK || f->get_derivatives(c, dx, nx) != fmi3OK)
            return fail("fmi3GetContinuousStates or Derivatives");
        for (j = 0; j < nx; ++j) x[j] += h * dx[j];
        if (f->set_time(c, (double)(i + 1) * h) != fmi3OK || f->set_states(c, x, nx) != fmi3OK)
            return fail("fmi3SetTime or fmi3SetContinuousStates");
        z_previous = z;
        if (f->get_event_indicators(c, &z, 1) != fmi3OK) return fail("fmi3GetEventIndicators");
        if (f->completed_integrator_step(c, fmi3True, &enter, &terminate) != fmi3OK)
            return fail("fmi3CompletedIntegratorStep");
        if ((z_previous > 0.0) != (z > 0.0) || enter) {
            ++*events;
            if (f->enter_event_mode(c) != fmi3OK) return fail("fmi3EnterEventMode");
            again = fmi3True;
            while (again) {
                if (f->update_discrete_states(c, &again, &stop, &nominals, &values, &defined,
                                              &next) != fmi3OK)
                    return fail("fmi3UpdateDiscreteStates");
            }
            if (f->enter_continuous_time_mode(c) != fmi3OK)
                return fail("fmi3EnterContinuousTimeMode");
            if (f->get_event_indicators(c, &z, 1) != fmi3OK)
                return fail("fmi3GetEventIndicators");
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    void *library;
    api f;
    fmi3Instance c;
    fmi3ValueReference start_vr[MAX_VARIABLES], out[MAX_VARIABLES];
    double start_value[MAX_VARIABLES], value[MAX_VARIABLES];
    size_t n_starts, n_out, i;
    long steps;
    double h;
    int me, early, events = 0, status;
    if (argc != 8) {
        fprintf(stderr, "usage: host_fmi3 LIBRARY TOKEN cs|cs-early|me STEPS STEP_SIZE STARTS "
                "OUTPUTS\n");
        return 2;
    }
    me = strcmp(argv[3], "me") == 0;
    early = strcmp(argv[3], "cs-early") == 0;
    if (!me && !early && strcmp(argv[3], "cs") != 0) {
        fprintf(stderr, "host_fmi3: mode %s; valid: cs, cs-early, me\n", argv[3]);
        return 2;
    }
    steps = strtol(argv[4], NULL, 10);
    h = strtod(argv[5], NULL);
    n_starts = parse_starts(argv[6], start_vr, start_value);
    n_out = parse_vrs(argv[7], out);
    library = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "host_fmi3: %s\n", dlerror());
        return 1;
    }
    if (load_api(library, &f)) {
        dlclose(library);
        return 1;
    }
    c = me ? f.instantiate_me("host", argv[2], NULL, fmi3False, fmi3False, NULL, log_message)
           : f.instantiate_cs("host", argv[2], NULL, fmi3False, fmi3False, early, early, NULL,
                              0, NULL, log_message, NULL);
    if (c == NULL) {
        dlclose(library);
        return fail("instantiation");
    }
    status = f.set_float64(c, start_vr, n_starts, start_value, n_starts) != fmi3OK
             || f.enter_initialization(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK
             || f.exit_initialization(c) != fmi3OK;
    if (status) {
        fail("initialization");
    } else if (early) {
        /* eventModeUsed: the instance starts in event mode. */
        fmi3Boolean again = fmi3True, stop, nominals, values, defined;
        double next;
        while (again && !status) {
            status = f.update_discrete_states(c, &again, &stop, &nominals, &values, &defined,
                                              &next) != fmi3OK;
        }
        status = status || f.enter_step_mode(c) != fmi3OK;
        status = status || run_cs(&f, c, 1, steps, h, out, n_out, &events);
    } else {
        status = me ? run_me(&f, c, steps, h, &events)
                    : run_cs(&f, c, 0, steps, h, out, n_out, &events);
    }
    if (!status && f.get_float64(c, out, n_out, value, n_out) == fmi3OK) {
        printf("final");
        for (i = 0; i < n_out; ++i) printf(" %u=%.17g", (unsigned)out[i], value[i]);
        printf("\nevents %d\n", events);
    } else {
        status = 1;
    }
    f.terminate(c);
    f.free_instance(c);
    dlclose(library);
    return status;
}

#endif /* HOST_FMI3_HELPERS_ONLY */

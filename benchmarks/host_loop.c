/* A minimal native co-simulation host: load an FMU's binary, step it, time the steps.

   host_loop LIBRARY GUID RESOURCE_URI STEPS STEP_SIZE STARTS OUTPUTS
     STARTS   start values "vr=value,vr=value" set before initialization ("-": none)
     OUTPUTS  value references "vr,vr,..." read after every step, as a master records them

   Prints "ns_per_step N" (wall time of the stepping loop, doStep and getReal, divided by
   STEPS; instantiation and initialization excluded) and "final vr=value ..." (%.17g). No Python:
   a pythonfmu FMU needs its libpython preloaded (LD_PRELOAD) and PYTHONHOME set. */
#define _POSIX_C_SOURCE 200809L
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* The same host on Windows (cross-compiled with MinGW, run under Wine for the tests): the
   loader and the clock are the only differences. */
#ifdef _WIN32
#include <windows.h>
typedef HMODULE library_t;
static library_t open_library(const char *path) { return LoadLibraryA(path); }
static void *find_symbol(library_t l, const char *name)
{
    FARPROC f = GetProcAddress(l, name);
    void *p;
    memcpy(&p, &f, sizeof p);
    return p;
}
static const char *load_error(void) { return "LoadLibrary or GetProcAddress failed"; }
static void close_library(library_t l) { FreeLibrary(l); }
static double seconds(void)
{
    LARGE_INTEGER count, frequency;
    QueryPerformanceCounter(&count);
    QueryPerformanceFrequency(&frequency);
    return (double)count.QuadPart / (double)frequency.QuadPart;
}
#else
#include <dlfcn.h>
#include <time.h>
typedef void *library_t;
static library_t open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *find_symbol(library_t l, const char *name) { return dlsym(l, name); }
static const char *load_error(void) { return dlerror(); }
static void close_library(library_t l) { dlclose(l); }
static double seconds(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}
#endif

#define MAX_VARIABLES 64

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] %s (status %d): ", name, category, (int)status);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void *symbol(library_t library, const char *name)
{
    void *f = find_symbol(library, name);
    if (f == NULL) {
        fprintf(stderr, "host_loop: %s: %s\n", name, load_error());
        exit(2);
    }
    return f;
}

/* Comma-separated "vr" or "vr=value" items; returns how many. */
static int parse(const char *text, fmi2ValueReference *vr, double *value)
{
    int n = 0;
    char *copy = strdup(text), *item, *rest = copy;
    while (strcmp(text, "-") != 0 && (item = strtok(rest, ",")) != NULL && n < MAX_VARIABLES) {
        char *eq = strchr(item, '=');
        rest = NULL;
        vr[n] = (fmi2ValueReference)strtoul(item, NULL, 10);
        if (value != NULL) value[n] = eq != NULL ? strtod(eq + 1, NULL) : 0.0;
        ++n;
    }
    free(copy);
    return n;
}

/* The loaders return an object pointer; POSIX guarantees it converts to the function's type,
   but ISO C has no cast for it, so the bits are copied. */
#define LOAD(f, name) do { void *p_ = symbol(library, name); memcpy(&(f), &p_, sizeof(f)); } \
    while (0)

/* After an error FMI 2.0 still allows fmi2FreeInstance: a host that frees the instance leaves
   nothing behind, which the valgrind test of a failing step checks. */
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ > fmi2Warning) { \
    fprintf(stderr, "host_loop: %s returned %d\n", #call, (int)s_); release(c); \
    close_library(library); return 1; } } while (0)

int main(int argc, char **argv)
{
    fmi2ValueReference start_vr[MAX_VARIABLES], out_vr[MAX_VARIABLES];
    double start_value[MAX_VARIABLES], out[MAX_VARIABLES];
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    double t0, t1;
    library_t library;
    fmi2Component c;
    long steps, k;
    double h;
    int n_start, n_out, i;
    if (argc != 8) {
        fprintf(stderr, "usage: host_loop LIBRARY GUID RESOURCE_URI STEPS STEP_SIZE STARTS "
                "OUTPUTS\n");
        return 2;
    }
    library = open_library(argv[1]);
    if (library == NULL) {
        fprintf(stderr, "host_loop: %s: %s\n", argv[1], load_error());
        return 2;
    }
    steps = strtol(argv[4], NULL, 10);
    h = strtod(argv[5], NULL);
    n_start = parse(argv[6], start_vr, start_value);
    n_out = parse(argv[7], out_vr, NULL);
    {
        fmi2InstantiateTYPE *instantiate;
        fmi2SetupExperimentTYPE *setup;
        fmi2EnterInitializationModeTYPE *enter;
        fmi2ExitInitializationModeTYPE *leave;
        fmi2SetRealTYPE *set_real;
        fmi2GetRealTYPE *get_real;
        fmi2DoStepTYPE *do_step;
        fmi2TerminateTYPE *terminate;
        fmi2FreeInstanceTYPE *release;
        LOAD(instantiate, "fmi2Instantiate");
        LOAD(setup, "fmi2SetupExperiment");
        LOAD(enter, "fmi2EnterInitializationMode");
        LOAD(leave, "fmi2ExitInitializationMode");
        LOAD(set_real, "fmi2SetReal");
        LOAD(get_real, "fmi2GetReal");
        LOAD(do_step, "fmi2DoStep");
        LOAD(terminate, "fmi2Terminate");
        LOAD(release, "fmi2FreeInstance");
        c = instantiate("host_loop", fmi2CoSimulation, argv[2], argv[3], &callbacks, fmi2False,
                        fmi2False);
        if (c == NULL) {
            fprintf(stderr, "host_loop: fmi2Instantiate failed\n");
            return 1;
        }
        CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(enter(c));
        if (n_start > 0) CHECK(set_real(c, start_vr, (size_t)n_start, start_value));
        CHECK(leave(c));
        t0 = seconds();
        for (k = 0; k < steps; ++k) {
            /* Communication points as fmpy computes them: k h, not a running sum, and the
               step size as the difference of two of them. */
            const double t = (double)k * h;
            CHECK(do_step(c, t, (double)(k + 1) * h - t, fmi2True));
            CHECK(get_real(c, out_vr, (size_t)n_out, out));
        }
        t1 = seconds();
        printf("ns_per_step %.3f\n", (t1 - t0) * 1e9 / (double)steps);
        printf("final");
        for (i = 0; i < n_out; ++i) printf(" %u=%.17g", out_vr[i], out[i]);
        printf("\n");
        CHECK(terminate(c));
        release(c);
    }
    close_library(library);
    return 0;
}

/* The binary of a pythonfmu FMU for hosts with no Python in the process (Linux).

   pythonfmu's own binary calls the Python C API without linking libpython, so a C host that
   loads it dies at the first call (undefined symbol _Py_NoneStruct) unless the user preloads
   libpython and sets PYTHONHOME. This shim is the FMU's binaries/linux64/<id>.so; pythonfmu's
   binary sits beside it as <id>.pythonfmu.so. At the first fmi2Instantiate it

   1. uses the Python already in the process if there is one (fmpy, libcosimpy, ecospy);
   2. else loads a libpython with RTLD_GLOBAL, the first that loads of: $TWIP_FMU_LIBPYTHON
      (a path; set but unusable is an error), the one the build recorded (SHIM_LIBPYTHON), the
      build's soname (SHIM_SONAME) and libpython3.so, through the system's library search path;
      a version below SHIM_MIN_VERSION is refused;
   3. sets the interpreter's home unless PYTHONHOME is set: the build's prefix for the recorded
      library, else the prefix that holds lib/python3.X/encodings of the loaded library;
   4. loads <id>.pythonfmu.so and hands every fmi2 call on to it.

   When no usable Python is found, fmi2Instantiate logs what to install or set and returns NULL.

   The shim also answers fmi2GetRealStatus(fmi2LastSuccessfulTime) itself, from the end of the
   last doStep that returned fmi2OK or fmi2Warning (kept in its FMU states too), since pythonfmu
   0.7.0 answers it wrongly after a discarded step and after fmi2SetFMUstate. Serialized states
   are pythonfmu's bytes unchanged; on deserialization the shim reads the slave's top-level
   "time" (twip_fmu/fmu/table_slave.py: the end of its last successful step).

   Built by twip_fmu/build/shim.py with SHIM_LIBPYTHON, SHIM_PYTHONHOME, SHIM_SONAME (strings),
   SHIM_VERSION (the build's Python, 311 for 3.11) and SHIM_MIN_VERSION defined. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "third_party/fmi2Functions.h"

#define EXPORT __attribute__((visibility("default")))
#define INNER_SUFFIX ".pythonfmu.so"

typedef struct {
    fmi2Component inner;
    double start_time;
    double last_successful_time;
} shim_instance;

typedef struct {
    fmi2FMUstate inner;
    double last_successful_time; /* NAN: unknown */
} shim_state;

/* The FMI 2.0 functions the shim takes from pythonfmu's binary, named once: X(Name) for
   fmi2Name. They are inner's members (inner.Name) and load_inner looks up each. */
#define INNER_FUNCTIONS(X)                                                                     \
    X(Instantiate) X(FreeInstance) X(SetDebugLogging) X(SetupExperiment)                       \
    X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate) X(Reset) X(GetReal)      \
    X(GetInteger) X(GetBoolean) X(GetString) X(SetReal) X(SetInteger) X(SetBoolean)            \
    X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate) X(SerializedFMUstateSize)       \
    X(SerializeFMUstate) X(DeSerializeFMUstate) X(GetDirectionalDerivative)                    \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep) X(CancelStep)             \
    X(GetStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)

#define MEMBER(NAME) fmi2##NAME##TYPE *NAME;

/* pythonfmu's binary, loaded once per process and never unloaded (it cannot be: its
   STB_GNU_UNIQUE symbols pin it, twip_fmu/fmu/exit_guard.py). */
static struct {
    void *library;
    INNER_FUNCTIONS(MEMBER)
    void (*finalize)(void);
} inner;

typedef const char *py_get_version(void);
typedef wchar_t *py_decode_locale(const char *, size_t *);
typedef void py_set_python_home(const wchar_t *);

static void say(const fmi2CallbackFunctions *f, fmi2String name, const char *message)
{
    char format[2048];
    size_t i, n = 0;
    if (f == NULL || f->logger == NULL) {
        fprintf(stderr, "%s: %s\n", name != NULL ? name : "fmi2Instantiate", message);
        return;
    }
    /* The logger's message is a printf format: the text, every % doubled. */
    for (i = 0; message[i] != '\0' && n + 2 < sizeof format; ++i) {
        if (message[i] == '%') format[n++] = '%';
        format[n++] = message[i];
    }
    format[n] = '\0';
    f->logger(f->componentEnvironment, name, fmi2Error, "logStatusError", format);
}

static int is_file(const char *path)
{
    struct stat s;
    return stat(path, &s) == 0 && S_ISREG(s.st_mode);
}

/* The directory of the file, in place. */
static void strip_name(char *path)
{
    char *slash = strrchr(path, '/');
    if (slash != NULL) *slash = '\0';
}

/* "3.11.7 (main, ...)" -> 311; 0 if unreadable. */
static int version_number(const char *text)
{
    int major = 0, minor = 0;
    if (text == NULL || sscanf(text, "%d.%d", &major, &minor) != 2) return 0;
    return 100 * major + minor;
}

/* The prefix whose lib/python3.X/encodings/__init__.py belongs to the library at path:
   the library's folder or up to three above it (/usr for /usr/lib/x86_64-linux-gnu). */
static int find_home(const char *library_path, int version, char *home, size_t size)
{
    char folder[PATH_MAX], probe[PATH_MAX + 64];
    int up;
    /* The real path: with a merged /usr, /lib/x86_64-linux-gnu/libpython3.11.so.1.0 is
       /usr/lib/..., whose prefix /usr holds the standard library. */
    if (realpath(library_path, folder) == NULL) snprintf(folder, sizeof folder, "%s", library_path);
    strip_name(folder);
    for (up = 0; up < 4 && folder[0] != '\0'; ++up) {
        snprintf(probe, sizeof probe, "%s/lib/python%d.%d/encodings/__init__.py", folder,
                 version / 100, version % 100);
        if (is_file(probe)) {
            if (strlen(folder) >= size) return 0;
            memcpy(home, folder, strlen(folder) + 1);
            return 1;
        }
        strip_name(folder);
    }
    return 0;
}

/* Load a libpython globally and set the interpreter's home; 0 with why filled in if none. */
static int load_python(char *why, size_t size)
{
    const char *forced = getenv("TWIP_FMU_LIBPYTHON");
    const char *candidates[4];
    int n = 0, i, version = 0;
    void *library = NULL;
    const char *loaded = NULL;
    char home[PATH_MAX];
    py_get_version *get_version;
    if (forced != NULL && forced[0] != '\0') {
        candidates[n++] = forced;
    } else {
        candidates[n++] = SHIM_LIBPYTHON;
        candidates[n++] = SHIM_SONAME;
        candidates[n++] = "libpython3.so";
    }
    for (i = 0; i < n && library == NULL; ++i) {
        library = dlopen(candidates[i], RTLD_NOW | RTLD_GLOBAL);
        loaded = candidates[i];
    }
    if (library == NULL) {
        if (forced != NULL && forced[0] != '\0')
            snprintf(why, size, "TWIP_FMU_LIBPYTHON=%s cannot be loaded (%s); set it to the "
                     "path of a shared libpython3 (libpython3.X.so.1.0, Python >= %d.%d) or "
                     "unset it", forced, dlerror(), SHIM_MIN_VERSION / 100,
                     SHIM_MIN_VERSION % 100);
        else
            snprintf(why, size, "no Python found for this pythonfmu FMU: neither %s (recorded "
                     "by the build) nor %s nor libpython3.so can be loaded. Install a Python "
                     ">= %d.%d with its shared library (e.g. Debian's libpython3-dev or "
                     "libpython3.X), or set TWIP_FMU_LIBPYTHON to the path of a "
                     "libpython3.X.so.1.0", SHIM_LIBPYTHON, SHIM_SONAME,
                     SHIM_MIN_VERSION / 100, SHIM_MIN_VERSION % 100);
        return 0;
    }
    *(void **)&get_version = dlsym(library, "Py_GetVersion");
    if (get_version == NULL || (version = version_number(get_version())) < SHIM_MIN_VERSION) {
        snprintf(why, size, "%s is Python %d.%d; this FMU needs Python >= %d.%d (set "
                 "TWIP_FMU_LIBPYTHON to the path of a newer libpython3.X.so.1.0)", loaded,
                 version / 100, version % 100, SHIM_MIN_VERSION / 100, SHIM_MIN_VERSION % 100);
        return 0;
    }
    if (getenv("PYTHONHOME") != NULL) return 1; /* the user's choice */
    if (strcmp(loaded, SHIM_LIBPYTHON) == 0 && version == SHIM_VERSION) {
        snprintf(home, sizeof home, "%s", SHIM_PYTHONHOME);
    } else {
        Dl_info info;
        void *symbol = dlsym(library, "Py_GetVersion");
        if (dladdr(symbol, &info) == 0 || info.dli_fname == NULL
            || !find_home(info.dli_fname, version, home, sizeof home)) {
            snprintf(why, size, "%s (Python %d.%d) loaded, but its standard library "
                     "(lib/python%d.%d/encodings) is not found beside it; set PYTHONHOME to "
                     "the prefix of that Python", loaded, version / 100, version % 100,
                     version / 100, version % 100);
            return 0;
        }
    }
    {
        char probe[PATH_MAX + 64];
        snprintf(probe, sizeof probe, "%s/lib/python%d.%d/encodings/__init__.py", home,
                 version / 100, version % 100);
        if (!is_file(probe)) {
            snprintf(why, size, "the standard library of Python %d.%d is not at %s (the "
                     "build's prefix); set PYTHONHOME to the prefix of the Python whose "
                     "libpython is %s", version / 100, version % 100, home, loaded);
            return 0;
        }
    }
    {
        py_decode_locale *decode;
        py_set_python_home *set_home;
        *(void **)&decode = dlsym(library, "Py_DecodeLocale");
        *(void **)&set_home = dlsym(library, "Py_SetPythonHome");
        if (decode != NULL && set_home != NULL) {
            /* Kept for the life of the process, as Py_SetPythonHome requires. */
            wchar_t *wide = decode(home, NULL);
            if (wide != NULL) {
                set_home(wide);
                return 1;
            }
        }
        setenv("PYTHONHOME", home, 0);
    }
    return 1;
}

#define LOAD(field, name) (*(void **)&inner.field = dlsym(inner.library, name), \
                           inner.field != NULL)

static int load_inner(char *why, size_t size)
{
    Dl_info self;
    char path[1200];
    if (inner.library != NULL) return 1;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") == NULL && !load_python(why, size)) return 0;
    if (dladdr((void *)&inner, &self) == 0 || self.dli_fname == NULL) {
        snprintf(why, size, "the shim cannot find its own file (dladdr)");
        return 0;
    }
    snprintf(path, sizeof path, "%s", self.dli_fname);
    {
        char *dot = strrchr(path, '.');
        if (dot == NULL || strcmp(dot, ".so") != 0) {
            snprintf(why, size, "the shim %s is not a .so", self.dli_fname);
            return 0;
        }
        *dot = '\0';
        strncat(path, INNER_SUFFIX, sizeof path - strlen(path) - 1);
    }
    inner.library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (inner.library == NULL) {
        snprintf(why, size, "pythonfmu's binary %s does not load: %s", path, dlerror());
        return 0;
    }
#define LOADED(NAME) && LOAD(NAME, "fmi2" #NAME)
    if (!(1 INNER_FUNCTIONS(LOADED))) {
        snprintf(why, size, "%s lacks an FMI 2.0 function (%s)", path, dlerror());
        inner.library = NULL;
        return 0;
    }
    (void)LOAD(finalize, "finalizePythonInterpreter"); /* absent from other builds */
    return 1;
}

/* pythonfmu's exit-time remedy (twip_fmu/fmu/exit_guard.py) looks this up in <id>.so. */
EXPORT void finalizePythonInterpreter(void)
{
    if (inner.finalize != NULL) inner.finalize();
}

#define IN(c) (((shim_instance *)(c))->inner)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    char why[1536];
    shim_instance *c;
    fmi2Component component;
    if (!load_inner(why, sizeof why)) {
        say(functions, instanceName, why);
        return NULL;
    }
    component = inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                  functions, visible, loggingOn);
    if (component == NULL) return NULL;
    c = (shim_instance *)calloc(1, sizeof *c);
    if (c == NULL) {
        inner.FreeInstance(component);
        say(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    c->inner = component;
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL) return;
    inner.FreeInstance(IN(c));
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[])
{
    return inner.SetDebugLogging(IN(c), on, n, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime)
{
    fmi2Status s = inner.SetupExperiment(IN(c), toleranceDefined, tolerance, startTime,
                                         stopTimeDefined, stopTime);
    if (s <= fmi2Warning) {
        ((shim_instance *)c)->start_time = startTime;
        ((shim_instance *)c)->last_successful_time = startTime;
    }
    return s;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return inner.EnterInitializationMode(IN(c));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return inner.ExitInitializationMode(IN(c));
}

fmi2Status fmi2Terminate(fmi2Component c) { return inner.Terminate(IN(c)); }

fmi2Status fmi2Reset(fmi2Component c)
{
    fmi2Status s = inner.Reset(IN(c));
    if (s <= fmi2Warning) {
        /* fmi2Reset returns to the instantiated state: setupExperiment comes again. */
        ((shim_instance *)c)->start_time = 0.0;
        ((shim_instance *)c)->last_successful_time = 0.0;
    }
    return s;
}

/* The value calls: the inner FMU's, as they are. */
#define FORWARD_VALUES(NAME, TYPE)                                                      \
    fmi2Status fmi2##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t n, TYPE v[]) \
    {                                                                                          \
        return inner.NAME(IN(c), vr, n, v);                                                    \
    }

FORWARD_VALUES(GetReal, fmi2Real)
FORWARD_VALUES(GetInteger, fmi2Integer)
FORWARD_VALUES(GetBoolean, fmi2Boolean)
FORWARD_VALUES(GetString, fmi2String)
FORWARD_VALUES(SetReal, const fmi2Real)
FORWARD_VALUES(SetInteger, const fmi2Integer)
FORWARD_VALUES(SetBoolean, const fmi2Boolean)
FORWARD_VALUES(SetString, const fmi2String)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    shim_state *s = (shim_state *)*state;
    int created = s == NULL;
    fmi2Status status;
    if (created && (s = (shim_state *)calloc(1, sizeof *s)) == NULL) return fmi2Error;
    status = inner.GetFMUstate(IN(c), &s->inner);
    if (status > fmi2Warning) {
        if (created) free(s);
        return status;
    }
    s->last_successful_time = ((shim_instance *)c)->last_successful_time;
    *state = s;
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    shim_state *s = (shim_state *)state;
    fmi2Status status;
    if (s == NULL) return inner.SetFMUstate(IN(c), NULL);
    status = inner.SetFMUstate(IN(c), s->inner);
    if (status <= fmi2Warning && !isnan(s->last_successful_time))
        ((shim_instance *)c)->last_successful_time = s->last_successful_time;
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    shim_state *s;
    fmi2Status status = fmi2OK;
    if (state == NULL || *state == NULL) return fmi2OK;
    s = (shim_state *)*state;
    if (s->inner != NULL) status = inner.FreeFMUstate(IN(c), &s->inner);
    free(s);
    *state = NULL;
    return status;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    return inner.SerializedFMUstateSize(IN(c), state != NULL ? ((shim_state *)state)->inner
                                                             : NULL, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size)
{
    return inner.SerializeFMUstate(IN(c), state != NULL ? ((shim_state *)state)->inner : NULL,
                                   bytes, size);
}

/* The top-level "time" of a table_slave state (JSON written by json.dumps), or NAN. The
   fields before it (format, values, phase, failure) hold no unescaped "time": ". */
static double state_time(const fmi2Byte bytes[], size_t size)
{
    static const char key[] = "\"time\": ";
    char number[64];
    size_t i, k;
    for (i = 0; i + sizeof key - 1 < size; ++i) {
        if (memcmp(bytes + i, key, sizeof key - 1) != 0) continue;
        i += sizeof key - 1;
        for (k = 0; k + 1 < sizeof number && i + k < size && bytes[i + k] != '\0'
             && strchr("0123456789+-.eE", bytes[i + k]) != NULL; ++k)
            number[k] = bytes[i + k];
        number[k] = '\0';
        if (k == 0) return NAN;
        {
            char *end;
            double t = strtod(number, &end);
            return *end == '\0' && isfinite(t) ? t : NAN;
        }
    }
    return NAN;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state)
{
    shim_state *s = (shim_state *)*state;
    int created = s == NULL;
    fmi2Status status;
    if (created && (s = (shim_state *)calloc(1, sizeof *s)) == NULL) return fmi2Error;
    status = inner.DeSerializeFMUstate(IN(c), bytes, size, &s->inner);
    if (status > fmi2Warning) {
        if (created) free(s);
        return status;
    }
    s->last_successful_time = state_time(bytes, size);
    *state = s;
    return status;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference k[], size_t nk,
                                        const fmi2Real dk[], fmi2Real du[])
{
    return inner.GetDirectionalDerivative(IN(c), u, nu, k, nk, dk, du);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t n, const fmi2Integer order[],
                                       const fmi2Real v[])
{
    return inner.SetRealInputDerivatives(IN(c), vr, n, order, v);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[], fmi2Real v[])
{
    return inner.GetRealOutputDerivatives(IN(c), vr, n, order, v);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    fmi2Status s = inner.DoStep(IN(c), t, h, noSetPrior);
    if (s <= fmi2Warning) ((shim_instance *)c)->last_successful_time = t + h;
    return s;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return inner.CancelStep(IN(c)); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    return inner.GetStatus(IN(c), k, v);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((shim_instance *)c)->last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    return inner.GetIntegerStatus(IN(c), k, v);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    return inner.GetBooleanStatus(IN(c), k, v);
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    return inner.GetStringStatus(IN(c), k, v);
}

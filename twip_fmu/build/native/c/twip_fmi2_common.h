/* What the FMI 2.0 adapters of the native plants share (TWIP_native's twip_fmi2.c, and
   TWIP_motor_native's twip_motor_fmi2.c): the instance and its FMU state, the messages, the
   checks of values and states, and the FMI functions that work alike in both. It knows no
   physics and no variable by name beyond the generated table's (twip_model.h).

   An adapter is one translation unit: it defines what its FMU adds (the macros below), includes
   this header, writes the hooks declared at the end and the functions it has of its own
   (fmi2GetInteger, fmi2SetInteger), and then includes twip_fmi2_common.c, the shared functions.
   One translation unit rather than a linked object: every helper stays static, so the FMU
   exports the FMI functions only (on Windows too), the hooks inline where they are trivial (the
   torque plant's hot path is the code it was) and twip_fmi3.c can compile an adapter into its
   own translation unit with renamed fmi2 functions.

   Before the include, an adapter may define:
   - TWIP_STATE_MAGIC: the 8 characters that begin its serialized FMU state (required);
   - TWIP_STATE_EXTENSION: members it adds to model_state, which the FMU state then carries;
   - TWIP_VR_FALLEN: the value reference of the Boolean output fallen, if twip_model.h names it
     otherwise. */
#ifndef TWIP_FMI2_COMMON_H
#define TWIP_FMI2_COMMON_H

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "third_party/fmi2Functions.h"
#include "twip_model.h"
#include "twip_solver.h"

#ifndef TWIP_STATE_MAGIC
#error "define TWIP_STATE_MAGIC, the serialized state's 8 characters, before this header"
#endif
#ifndef TWIP_STATE_EXTENSION
#define TWIP_STATE_EXTENSION
#endif
/* Only the torque plant has the benchmarks' do-nothing floor (codegen.Identity.do_nothing). */
#ifndef TWIP_DO_NOTHING
#define TWIP_DO_NOTHING 0
#endif

#define HALF_PI 1.5707963267948966

typedef enum {
    PHASE_INSTANTIATED,
    PHASE_INITIALIZATION,
    PHASE_STEP,       /* Co-Simulation */
    PHASE_EVENT,      /* Model Exchange */
    PHASE_CONTINUOUS, /* Model Exchange */
    PHASE_TERMINATED,
    PHASE_COUNT
} phase;

enum { CAT_WARNING, CAT_DISCARD, CAT_ERROR, CAT_FATAL, CAT_ALL, CATEGORY_COUNT };
#define ALL_CATEGORIES ((1u << CATEGORY_COUNT) - 1u)

/* Everything fmi2GetFMUstate saves. Plain data without pointers, so a state is a memcpy; the
   members are ordered so that the struct has no padding (an extension adds doubles). */
typedef struct {
    double values[TWIP_N_VARIABLES]; /* parameters and inputs, by value reference */
    double y[TWIP_N_STATES];         /* the state vector, in twip_variables' index order */
    double k[TWIP_N_COEFFICIENTS];   /* the equations' coefficients for the parameters */
    double time, time_slack, tolerance;
    double rhs_inputs[TWIP_N_INPUTS]; /* the inputs the solver's right-hand side holds */
    double rhs_id;                    /* changes whenever rhs_inputs do */
    TWIP_STATE_EXTENSION
    twip_solver solver;
    int phase, fallen, failed, type;
    char guid[40];                   /* TWIP_GUID: the build whose state this is */
    char failure[TWIP_MESSAGE_SIZE]; /* the first failure, the reason every step is refused */
} model_state;

/* What an FMU state is to its serialized form: the magic of its layout, its size, and the
   check that a restored one must pass (owner: what is to take it). model_state by default; the
   FMI 3.0 adapter's larger state under its own magic. */
typedef struct {
    const char *magic; /* 8 characters */
    size_t size;
    int (*acceptable)(const void *owner, const void *state, const char *caller);
} state_kind;

typedef struct {
    model_state s;
    fmi2CallbackFunctions cb;
    char *name;
    int logging_on;
    unsigned categories;
    /* The states fmi2SerializeFMUstate and fmi2DeSerializeFMUstate handle, and their owner:
       model_state and the instance, unless the FMI 3.0 adapter sets its own. */
    const state_kind *state;
    const void *state_owner;
} instance;

/* The serialized form: a header that identifies the FMU and the layout, then the state. The
   checksum (64-bit FNV-1a of the state's bytes) refuses bytes damaged in storage or transit. */
typedef struct {
    char magic[8];
    char guid[40];
    unsigned long long size;
    unsigned long long checksum;
} state_header;

/* -- shared helpers (twip_fmi2_common.c and the parts it includes) ----------------------------- */

/* v as Python's repr writes it; the Python FMUs' messages print numbers so. */
static void repr(double v, char *out, size_t size);
static void format(char *out, size_t size, const char *fmt, ...);
/* format, after what out already holds (truncated at size). */
static void append(char *out, size_t size, const char *fmt, ...);
static void log_message(const instance *m, fmi2Status status, const char *text);
/* The instance is failed from now on; the first reason is the one every refusal repeats. */
static void reject(instance *m, const char *message);
/* Refuses each of nvr value references for call ("getInteger:", "setInteger rejected:"): the FMU
   has no variable of that type. */
static fmi2Status none_of_type(fmi2Component c, const char *call, const fmi2ValueReference vr[],
                               size_t nvr, const char *type);
/* 1 if a get or set cannot use its arguments: no instance, or value references and no values
   (nothing to log to, or nowhere to write). */
static int unusable(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                    const void *value);
/* The refusal of value reference vr by call ("getReal", "setInteger rejected"), which is not
   what ("a Real", "an Integer") variable: a get's is logged, a set's (set != 0) fails the
   instance as any rejected value does; fmi2Error. */
static fmi2Status not_of_type(instance *m, const char *call, fmi2ValueReference vr,
                              const char *what, int set);
static void inputs(const model_state *s, double *u);
static void derivatives(const model_state *s, double *dy);
/* Appends to out what makes the equations overflow at the state y. */
static void explain(const model_state *s, const double *y, int with_largest, char *out,
                    size_t size);
/* Logs that an output computed at the state y is not finite; fmi2Error. */
static fmi2Status not_finite(const instance *m, const char *caller, const twip_variable *v,
                             double value, const double *y);
/* Sets value reference vr to value, by fmi2SetReal (integer 0) or fmi2SetInteger (1): refused,
   the instance failed and the value not applied, if vr is no variable of that type, cannot be
   set now or value is out of its range; fmi2OK or fmi2Error. */
static fmi2Status set_value(instance *m, fmi2ValueReference vr, double value, int integer);
/* fmi2SetReal (INTEGER 0) or fmi2SetInteger (1): set_value on every value reference, each one
   tried; fmi2Error if any is refused. */
#define TWIP_SET_VALUES(NAME, TYPE, INTEGER)                                                   \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,               \
                    const TYPE value[])                                                        \
    {                                                                                          \
        fmi2Status status = fmi2OK;                                                            \
        size_t i;                                                                              \
        if (unusable(c, vr, nvr, value)) return fmi2Error;                                     \
        for (i = 0; i < nvr; ++i) {                                                            \
            if (set_value((instance *)c, vr[i], (double)value[i], INTEGER) != fmi2OK)          \
                status = fmi2Error;                                                            \
        }                                                                                      \
        return status;                                                                         \
    }
/* 1 if v can be set now; else 0 with the reason in why. */
static int settable(const instance *m, const twip_variable *v, char *why, size_t size);
/* 1 if value is in the variable's range (and whole, for an Integer); else 0 with the reason. */
static int valid(const twip_variable *v, double value, char *why, size_t size);
static int is_count(double v);
/* "the state's <field> = <value>; valid: <range>", returning 0. */
static int bad_field(char *why, size_t size, const char *field, double value, const char *range);

/* -- hooks: what each adapter writes for the shared functions ------------------------------ */

/* 1 if v is an FMI Integer (fmi2GetReal and fmi2SetReal refuse it; valid wants it whole). */
static int is_integer(const twip_variable *v);
/* start_values (instantiation, fmi2Reset), after the table's start values: the extension. */
static void adapter_start_values(model_state *s);
/* fmi2ExitInitializationMode, after the solver's reset and before a body past the ground is
   put on it: the initial state from the parameters and inputs. */
static void adapter_initial_state(model_state *s);
/* fmi2GetReal of a state or calculated output v (value reference vr) into value; a not-finite
   value is the adapter's to report. output_cache, the adapter's type, lets one call compute
   the outputs once; fmi2GetReal sets its member have to 0 first. */
typedef struct output_cache output_cache;
static fmi2Status read_output(const instance *m, const twip_variable *v, fmi2ValueReference vr,
                              output_cache *cache, double *value);
/* state_ok, after the shared fields: the extension's; 0 with the reason in why. */
static int adapter_state_ok(const model_state *s, char *why, size_t size);
/* fmi2DoStep, after the solver's step from t over h (the state held before it in y_before and
   fallen_before): what the step publishes. fmi2OK, or the failure, the step undone. */
static fmi2Status publish_step(instance *m, const double *y_before, int fallen_before, double t,
                               double h);

#endif

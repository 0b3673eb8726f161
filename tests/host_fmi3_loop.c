/* A closed-loop FMI 3.0 host with no Python: the plant and the controller FMU's binaries,
   stepped as twip_fmu.simulate.cosim.drive steps them, the outputs of the last point printed.

   host_fmi3_loop PLANT TOKEN CONTROLLER TOKEN STEPS STEP_SIZE TOLERANCE STARTS
                  PLANT_OUT PLANT_IN CONTROLLER_IN CONTROLLER_OUT
     STARTS          plant start values "vr=value,..." set in initialization mode ("-": none)
     PLANT_OUT       the plant's measured outputs "vr,..." (x, psi, phi, x_dot, psi_dot, phi_dot)
     PLANT_IN        the plant's torque inputs (tau_L, tau_R)
     CONTROLLER_IN   the controller's inputs: the measured states, then the references (held 0)
     CONTROLLER_OUT  the controller's commands (tau_L, tau_R)

   At t_k = k h: read the plant's outputs and the controller's commands; set the commands on the
   plant and the outputs (and the references) on the controller; step the plant, then the
   controller, from t_k to t_k + h. The first command comes from the controller's
   initialization mode, the plant's initial outputs set as its inputs there. At a quarter of
   the run a serialized controller state, restored, replays the next step to the same bits
   ("state ok"). Prints "final p<vr>=value ... c<vr>=value ..." (%.17g) at t = STEPS h; exit
   status 1 with the failing call on stderr. */
#define MAX_VARIABLES 16
/* host_fmi3.c's log, FMI 3.0 functions and their loading, and argument parsing (its includes
   with them); not its host. */
#define HOST_FMI3_HELPERS_ONLY
#include "host_fmi3.c"

typedef struct {
    void *library;
    api fn;
    fmi3Instance instance;
} fmu;

static int open_fmu(fmu *f, const char *path, const char *token, const char *name)
{
    memset(f, 0, sizeof *f);
    f->library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (f->library == NULL) {
        fprintf(stderr, "host_fmi3_loop: %s\n", dlerror());
        return 1;
    }
    if (load_api(f->library, &f->fn)) return 1;
    /* The instance's name is its environment: the logger tells the two apart by it. */
    f->instance = f->fn.instantiate_cs(name, token, NULL, fmi3False, fmi3False, fmi3False,
                                       fmi3False, NULL, 0, (fmi3InstanceEnvironment)name,
                                       log_message, NULL);
    if (f->instance == NULL) fprintf(stderr, "host_fmi3_loop: %s: instantiation failed\n", name);
    return f->instance == NULL;
}

static void close_fmu(fmu *f)
{
    if (f->instance != NULL) {
        f->fn.terminate(f->instance);
        f->fn.free_instance(f->instance);
    }
    if (f->library != NULL) dlclose(f->library);
}

static int fail(const char *what)
{
    fprintf(stderr, "host_fmi3_loop: %s failed\n", what);
    return 1;
}

static int step(const fmu *f, double t, double h)
{
    fmi3Boolean event, terminate, early;
    double last;
    return f->fn.do_step(f->instance, t, h, fmi3True, &event, &terminate, &early, &last) != fmi3OK
           || early;
}

/* Serialize the controller's state, step it, restore from the bytes, step it again: the
   commands must be bit-identical. 0 if they are. */
static int check_state(const fmu *c, double t, double h, const fmi3ValueReference *out,
                       size_t n_out)
{
    fmi3FMUState state = NULL, restored = NULL;
    double first[MAX_VARIABLES], again[MAX_VARIABLES];
    size_t size = 0;
    unsigned char *bytes;
    int failed;
    if (c->fn.get_state(c->instance, &state) != fmi3OK
        || c->fn.serialized_size(c->instance, state, &size) != fmi3OK)
        return 1;
    bytes = (unsigned char *)malloc(size);
    failed = bytes == NULL || c->fn.serialize(c->instance, state, bytes, size) != fmi3OK;
    c->fn.free_state(c->instance, &state);
    failed = failed || step(c, t, h)
             || c->fn.get_float64(c->instance, out, n_out, first, n_out) != fmi3OK
             || c->fn.deserialize(c->instance, bytes, size, &restored) != fmi3OK
             || c->fn.set_state(c->instance, restored) != fmi3OK || step(c, t, h)
             || c->fn.get_float64(c->instance, out, n_out, again, n_out) != fmi3OK
             || memcmp(first, again, n_out * sizeof *first) != 0;
    if (restored != NULL) c->fn.free_state(c->instance, &restored);
    free(bytes);
    return failed;
}

static int run(const fmu *p, const fmu *c, long steps, double h, double tolerance,
               const char *starts, char **vr_lists)
{
    fmi3ValueReference start_vr[MAX_VARIABLES], p_out[MAX_VARIABLES], p_in[MAX_VARIABLES];
    fmi3ValueReference c_in[MAX_VARIABLES], c_out[MAX_VARIABLES];
    double start_value[MAX_VARIABLES], y[MAX_VARIABLES], u[MAX_VARIABLES];
    double c_values[MAX_VARIABLES] = {0.0};
    const size_t n_starts = parse_starts(starts, start_vr, start_value);
    const size_t n_p_out = parse_vrs(vr_lists[0], p_out), n_p_in = parse_vrs(vr_lists[1], p_in);
    const size_t n_c_in = parse_vrs(vr_lists[2], c_in), n_c_out = parse_vrs(vr_lists[3], c_out);
    size_t i;
    long k;
    if (n_c_in < n_p_out || n_p_in != n_c_out) return fail("the value reference lists");
    if (p->fn.enter_initialization(p->instance, fmi3True, tolerance, 0.0, fmi3False, 0.0) != fmi3OK
        || p->fn.set_float64(p->instance, start_vr, n_starts, start_value, n_starts) != fmi3OK
        || p->fn.exit_initialization(p->instance) != fmi3OK)
        return fail("the plant's initialization");
    if (c->fn.enter_initialization(c->instance, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK
        || p->fn.get_float64(p->instance, p_out, n_p_out, y, n_p_out) != fmi3OK)
        return fail("the controller's initialization");
    /* The references (the inputs after the measured states) stay 0. */
    memcpy(c_values, y, n_p_out * sizeof *y);
    if (c->fn.set_float64(c->instance, c_in, n_c_in, c_values, n_c_in) != fmi3OK
        || c->fn.exit_initialization(c->instance) != fmi3OK)
        return fail("the controller's initialization");
    for (k = 0; k < steps; ++k) {
        const double t = (double)k * h; /* the products the Python master computes */
        if (p->fn.get_float64(p->instance, p_out, n_p_out, y, n_p_out) != fmi3OK
            || c->fn.get_float64(c->instance, c_out, n_c_out, u, n_c_out) != fmi3OK)
            return fail("fmi3GetFloat64");
        memcpy(c_values, y, n_p_out * sizeof *y);
        if (p->fn.set_float64(p->instance, p_in, n_p_in, u, n_p_in) != fmi3OK
            || c->fn.set_float64(c->instance, c_in, n_c_in, c_values, n_c_in) != fmi3OK)
            return fail("fmi3SetFloat64");
        if (step(p, t, h)) return fail("the plant's fmi3DoStep");
        if (k == steps / 4) {
            if (check_state(c, t, h, c_out, n_c_out)) return fail("the state round trip");
            printf("state ok\n");
        } else if (step(c, t, h)) {
            return fail("the controller's fmi3DoStep");
        }
    }
    if (p->fn.get_float64(p->instance, p_out, n_p_out, y, n_p_out) != fmi3OK
        || c->fn.get_float64(c->instance, c_out, n_c_out, u, n_c_out) != fmi3OK)
        return fail("fmi3GetFloat64");
    printf("final");
    for (i = 0; i < n_p_out; ++i) printf(" p%u=%.17g", (unsigned)p_out[i], y[i]);
    for (i = 0; i < n_c_out; ++i) printf(" c%u=%.17g", (unsigned)c_out[i], u[i]);
    printf("\n");
    return 0;
}

int main(int argc, char **argv)
{
    fmu plant, controller;
    int status;
    memset(&plant, 0, sizeof plant);
    memset(&controller, 0, sizeof controller);
    if (argc != 13) {
        fprintf(stderr, "usage: host_fmi3_loop PLANT TOKEN CONTROLLER TOKEN STEPS STEP_SIZE "
                "TOLERANCE STARTS PLANT_OUT PLANT_IN CONTROLLER_IN CONTROLLER_OUT\n");
        return 2;
    }
    status = open_fmu(&plant, argv[1], argv[2], "plant");
    status = status || open_fmu(&controller, argv[3], argv[4], "controller");
    status = status || run(&plant, &controller, strtol(argv[5], NULL, 10), strtod(argv[6], NULL),
                           strtod(argv[7], NULL), argv[8], argv + 9);
    close_fmu(&controller);
    close_fmu(&plant);
    return status;
}

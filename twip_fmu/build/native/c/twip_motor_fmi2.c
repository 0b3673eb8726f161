/* FMI 2.0 Co-Simulation and Model Exchange for the TWIP robot with DC motors, sensors, slope
   and push (TWIP_motor_native): the adapter around the generated model (twip_model.c), the
   solver (twip_solver.c, the torque plant's, unchanged) and the sensors' sampling
   (twip_sensors.c). It knows no physics. The FMI functions are twip_fmi2_common.c's, shared
   with the torque plant's twip_fmi2.c; this file holds what the motor FMU has of its own: the
   outputs computed from the state, the inputs of the last step and the sensors' sample, and
   the Integer variables.

   Co-Simulation follows twip_fmu/fmu/robot.py (the pythonfmu TWIP_motor) call for call: inputs
   held over a step, DOP853 at the fmi2SetupExperiment tolerance, the fall located and the body
   then at rest on the ground until fmi2Reset. Outputs are the values at the communication point
   with the inputs held over the step that ended there (no direct feedthrough): the state (the
   currents quasi-static when L_a = 0), and the sensors' sample k after the k-th successful
   fmi2DoStep (0 at initialization), its noise fixed by seed, k and the channel. The outputs are
   computed on read from the state, the inputs of the last step and the sample counter, all of
   them in the FMU state, so a restored state continues the same noise.

   Model Exchange exposes the same variables plus the derivatives der(x) ... der(i_R) and the
   fall's event indicator pi/2 - |phi|. Its outputs are those of the current state and inputs,
   the sensors exact plus bias, without noise (noise is a sampled quantity: ME has no samples).

   Refusals as in the torque plant's adapter (fmi2Error at once, the instance failed, the
   Python FMU's messages); Integer variables (enc_cpr, seed; enc_L, enc_R) through
   fmi2SetInteger and fmi2GetInteger with the table's ranges. */
#include "twip_sensors.h"

#define TWIP_STATE_MAGIC {'T', 'W', 'I', 'P', 'm', 'o', 't', '1'}
#define TWIP_STATE_EXTENSION                                                                   \
    double u_out[TWIP_N_INPUTS]; /* the inputs the outputs are computed with (CS) */         \
    double sample;               /* the sensors' sample index (CS) */
#define TWIP_VR_FALLEN TWIP_VR_fallen
#include "twip_fmi2_common.h"

/* -- the outputs --------------------------------------------------------------------------- */

/* With L_a = 0 the current slots of y carry the quasi-static currents for the inputs u
   (robot.quasi_static); with an inductance they are states and stay. */
static void quasi_static(const double *k, double *y, const double *u)
{
    twip_electrics e;
    if (k[TWIP_K_L_A] > 0.0) return;
    twip_electric(k, y, u, &e);
    y[TWIP_I_L] = e.i_L;
    y[TWIP_I_R] = e.i_R;
}

/* Every output of the table (by value reference; parameters and inputs not written): in
   Co-Simulation the published state with the inputs of the last step and the sensors' sample,
   in Model Exchange the current state and inputs, the sensors without noise. Integer outputs
   as whole doubles. */
static void outputs(const model_state *s, double *out)
{
    const int cs = s->type == fmi2CoSimulation;
    double y[TWIP_N_STATES], u[TWIP_N_INPUTS], dy[TWIP_N_STATES], imu[6], angles[2], sensed[10];
    twip_electrics e;
    twip_sensor_parameters p;
    int vr, i;
    memcpy(y, s->y, sizeof y);
    if (cs) {
        memcpy(u, s->u_out, sizeof u);
    } else {
        inputs(s, u);
        quasi_static(s->k, y, u);
    }
    for (vr = 0; vr < TWIP_N_TABLE; ++vr) {
        const twip_variable *v = &twip_variables[vr];
        if (v->kind == TWIP_STATE) out[vr] = y[v->index];
    }
    out[TWIP_VR_theta_L] = twip_calculated(s->k, y, TWIP_VR_theta_L);
    out[TWIP_VR_theta_R] = twip_calculated(s->k, y, TWIP_VR_theta_R);
    out[TWIP_VR_E] = twip_calculated(s->k, y, TWIP_VR_E);
    out[TWIP_VR_fallen] = s->fallen;
    twip_electric(s->k, y, u, &e);
    out[TWIP_VR_v_app_L] = e.v_L;
    out[TWIP_VR_v_app_R] = e.v_R;
    out[TWIP_VR_tau_L] = e.tau_L;
    out[TWIP_VR_tau_R] = e.tau_R;
    out[TWIP_VR_P_el] = e.P_el;
    /* At rest on the ground the body does not accelerate: the IMU reads gravity. */
    if (s->fallen) {
        memset(dy, 0, sizeof dy);
    } else {
        twip_derivatives(s->k, y, u, dy);
    }
    twip_imu(s->k, y, dy + 3, imu);
    twip_encoder_angles(s->k, y, angles);
    p.bias[0] = s->values[TWIP_VR_gyro_bias_x];
    p.bias[1] = s->values[TWIP_VR_gyro_bias_y];
    p.bias[2] = s->values[TWIP_VR_gyro_bias_z];
    p.bias[3] = s->values[TWIP_VR_acc_bias_x];
    p.bias[4] = s->values[TWIP_VR_acc_bias_y];
    p.bias[5] = s->values[TWIP_VR_acc_bias_z];
    for (i = 0; i < 3; ++i) p.sigma[i] = s->values[TWIP_VR_gyro_noise];
    for (i = 3; i < 6; ++i) p.sigma[i] = s->values[TWIP_VR_acc_noise];
    p.enc_bias = s->values[TWIP_VR_enc_bias];
    p.enc_noise = s->values[TWIP_VR_enc_noise];
    p.enc_cpr = s->values[TWIP_VR_enc_cpr];
    p.seed = (int64_t)s->values[TWIP_VR_seed];
    twip_read_sensors(&p, imu, angles, (uint64_t)s->sample, cs, sensed);
    out[TWIP_VR_gyro_x] = sensed[0];
    out[TWIP_VR_gyro_y] = sensed[1];
    out[TWIP_VR_gyro_z] = sensed[2];
    out[TWIP_VR_acc_x] = sensed[3];
    out[TWIP_VR_acc_y] = sensed[4];
    out[TWIP_VR_acc_z] = sensed[5];
    out[TWIP_VR_enc_L] = sensed[6];
    out[TWIP_VR_enc_R] = sensed[7];
    out[TWIP_VR_enc_angle_L] = sensed[8];
    out[TWIP_VR_enc_angle_R] = sensed[9];
}

/* -- hooks --------------------------------------------------------------------------------- */

static int is_integer(const twip_variable *v) { return v->integer; }

static void adapter_start_values(model_state *s)
{
    int i;
    for (i = 0; i < TWIP_N_INPUTS; ++i) s->u_out[i] = s->values[twip_input_vr[i]];
}

static void adapter_initial_state(model_state *s)
{
    /* The Python FMU's order: the currents' start values give way to the quasi-static ones
       (L_a = 0), then a body past the ground lies on it; sample 0 is published. */
    inputs(s, s->u_out);
    quasi_static(s->k, s->y, s->u_out);
    s->sample = 0.0;
}

/* One computation of every output serves all the reads of one fmi2GetReal. */
struct output_cache {
    int have;
    double out[TWIP_N_TABLE];
};

static fmi2Status read_output(const instance *m, const twip_variable *v, fmi2ValueReference vr,
                              output_cache *cache, double *value)
{
    if (!cache->have) outputs(&m->s, cache->out);
    cache->have = 1;
    *value = cache->out[vr];
    return isfinite(*value) ? fmi2OK : not_finite(m, "getReal", v, *value, m->s.y);
}

static int adapter_state_ok(const model_state *s, char *why, size_t size)
{
    char check[TWIP_MESSAGE_SIZE];
    int i;
    for (i = 0; i < TWIP_N_INPUTS; ++i) {
        if (!valid(&twip_variables[twip_input_vr[i]], s->u_out[i], check, sizeof check)) {
            format(why, size, "the state's output input %s", check);
            return 0;
        }
    }
    if (!is_count(s->sample)) return bad_field(why, size, "sample", s->sample, "a count");
    return 1;
}

static fmi2Status publish_step(instance *m, const double *y_before, int fallen_before, double t,
                               double h)
{
    model_state *s = &m->s;
    char message[TWIP_MESSAGE_SIZE], a[32], b[32];
    double held[TWIP_N_INPUTS], u_before[TWIP_N_INPUTS], out[TWIP_N_TABLE];
    int vr, finite = 1;
    /* Publish: the currents for the held inputs, the inputs the outputs use, the next sample;
       outputs that overflow fail the step and stay where the last good one left them. */
    inputs(s, held);
    memcpy(u_before, s->u_out, sizeof u_before);
    quasi_static(s->k, s->y, held);
    memcpy(s->u_out, held, sizeof held);
    s->sample += 1.0;
    outputs(s, out);
    for (vr = 0; vr < TWIP_N_TABLE; ++vr) {
        if (twip_variables[vr].kind == TWIP_CALCULATED || twip_variables[vr].kind == TWIP_STATE)
            finite &= isfinite(out[vr]) != 0;
    }
    if (finite) return fmi2OK;
    memcpy(s->y, y_before, sizeof s->y);
    memcpy(s->u_out, u_before, sizeof s->u_out);
    s->fallen = fallen_before;
    s->sample -= 1.0;
    repr(t, a, sizeof a);
    repr(h, b, sizeof b);
    format(message, sizeof message, "doStep(%s, %s) failed: the outputs overflow", a, b);
    explain(s, s->y, 1, message, sizeof message);
    reject(m, message);
    return fmi2Error;
}

/* -- Integer variables --------------------------------------------------------------------- */

/* fmi2GetInteger of value reference vr into *value: a parameter's value or an output's, from
   the outputs computed once a call (cache); else 0 and the refusal logged: vr is no Integer, or
   its value has no fmi2Integer. */
static fmi2Status get_integer(instance *m, fmi2ValueReference vr, output_cache *cache,
                              fmi2Integer *value)
{
    const twip_variable *v = vr < TWIP_N_TABLE ? &twip_variables[vr] : NULL;
    char message[TWIP_MESSAGE_SIZE], text[32];
    double x;
    *value = 0;
    if (v == NULL || !v->integer) return not_of_type(m, "getInteger", vr, "an Integer", 0);
    if (v->kind == TWIP_PARAMETER) {
        x = m->s.values[vr];
    } else {
        if (!cache->have) outputs(&m->s, cache->out);
        cache->have = 1;
        x = cache->out[vr];
    }
    /* An encoder count beyond a C int (a wheel turned 2^31 / enc_cpr times) or of a state that
       overflowed has no fmi2Integer. */
    if (fabs(x) <= 2147483647.0) {
        *value = (fmi2Integer)x;
        return fmi2OK;
    }
    repr(x, text, sizeof text);
    format(message, sizeof message, "getInteger: %s = %s is not a 32-bit integer at t = ",
           v->name, text);
    repr(m->s.time, text, sizeof text);
    append(message, sizeof message, "%s", text);
    explain(&m->s, m->s.y, 1, message, sizeof message);
    log_message(m, fmi2Error, message);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    output_cache cache;
    fmi2Status status = fmi2OK;
    size_t i;
    if (unusable(c, vr, nvr, value)) return fmi2Error;
    cache.have = 0;
    for (i = 0; i < nvr; ++i) {
        if (get_integer((instance *)c, vr[i], &cache, &value[i]) != fmi2OK) status = fmi2Error;
    }
    return status;
}

TWIP_SET_VALUES(fmi2SetInteger, fmi2Integer, 1)

/* -- the shared FMI functions ------------------------------------------------------------- */

#include "twip_fmi2_common.c"

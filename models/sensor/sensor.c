/* Sensor model: four fluorometers and a current meter, filling the model interface of model.h.
 *
 * Per doStep (t, t + h] with inputs held: every instrument tick j with t0 + j*Ts in the step is
 * sampled in order, the response lag being advanced exactly to the tick instant first; outputs
 * hold the last sample. All state lives in the variable arrays (lag_state, drift, next_tick), so
 * the glue's fmi2Get/SetFMUstate saves it and m->data stays unused.
 */
#include <limits.h>
#include <math.h>
#include "model.h"
#include "fluorometer.h"

#define N_CHANNELS 4
#define TICK_TOLERANCE 1e-9 /* a tick within 1e-9 sample periods after t + h belongs to this step */

enum { KIND_WHITE = 0, KIND_DRIFT = 1 };
static uint32_t stream(int channel, int kind) { return 16u * (uint32_t)channel + (uint32_t)kind; }

static uint64_t seed_of(const ModelInstance *m) { return (uint64_t)(int64_t)m->i[I_seed]; }

/* Take instrument sample j from the current lag state and inputs. */
static void sample(ModelInstance *m, int j) {
    uint64_t seed = seed_of(m);
    int bits = m->i[I_adc_bits];
    double range = m->r[R_adc_range];
    double drift_std = m->r[R_drift_std];
    double a = exp(-m->r[R_sample_period] / m->r[R_drift_time]);
    for (int k = 0; k < N_CHANNELS; k++) {
        int channel = k + 1, gain = m->i[I_gain + k];
        double blank = m->r[R_blank_voltage + k];
        double *drift = &m->r[R_drift + k];
        if (drift_std == 0) {
            *drift = 0;
        } else if (j == 0) { /* start from the drift's stationary distribution */
            *drift = drift_std * fluor_normal(seed, stream(channel, KIND_DRIFT), 0);
        } else {             /* exact discretisation of the Ornstein-Uhlenbeck process */
            *drift = a * *drift + drift_std * sqrt(1 - a * a) * fluor_normal(seed, stream(channel, KIND_DRIFT), j);
        }
        double c_sensed = m->r[R_lag_state + k] + *drift
                        + m->r[R_noise_std] * fluor_normal(seed, stream(channel, KIND_WHITE), j);
        int saturated, clipped;
        double v = fluor_concentration_to_voltage(c_sensed, gain, blank, &saturated);
        int32_t code = fluor_adc_code(v, bits, range, &clipped);
        double c = fluor_voltage_to_concentration(fluor_code_to_voltage(code, bits, range), gain, blank,
                                                  m->r[R_cal_scale_error + k], m->r[R_cal_offset_error + k]);
        m->r[R_voltage + k] = v;
        m->i[I_adc_code + k] = code;
        m->b[B_saturated + k] = (saturated || clipped) ? fmi2True : fmi2False;
        m->r[R_c_meas + k] = fluor_clamp_detection_limit(c, m->r[R_detection_limit]);
    }
    double std = m->r[R_current_noise_std];
    m->r[R_current_u_meas] = m->r[R_current_u_true] + m->r[R_current_bias_u]
                           + std * fluor_normal(seed, stream(N_CHANNELS + 1, KIND_WHITE), j);
    m->r[R_current_v_meas] = m->r[R_current_v_true] + m->r[R_current_bias_v]
                           + std * fluor_normal(seed, stream(N_CHANNELS + 2, KIND_WHITE), j);
}

/* Exact step of the lag dy/dt = (c_true - y) / response_time over dt with c_true held. */
static void advance_lag(ModelInstance *m, double dt) {
    if (dt <= 0) return;
    double decay = exp(-dt / m->r[R_response_time]);
    for (int k = 0; k < N_CHANNELS; k++) {
        double c = m->r[R_c_true + k];
        m->r[R_lag_state + k] = c + (m->r[R_lag_state + k] - c) * decay;
    }
}

/* The state at t0: the lags in equilibrium with the inputs, and sample 0 taken from them. */
static void start_in_equilibrium(ModelInstance *m) {
    for (int k = 0; k < N_CHANNELS; k++) m->r[R_lag_state + k] = m->r[R_c_true + k];
    sample(m, 0);
}

ModelStatus model_initialize(ModelInstance *m) {
    /* every parameter's limit (model.toml) is checked by the glue first (check_parameter_limits) */
    start_in_equilibrium(m);
    m->i[I_next_tick] = 1;
    return MODEL_OK;
}

ModelStatus model_step(ModelInstance *m, double t, double h) {
    double ts = m->r[R_sample_period], t0 = m->start_time;
    double last = floor((t + h - t0) / ts + TICK_TOLERANCE);
    if (last >= INT_MAX) {
        model_log(m, MODEL_ERROR, "time %g is beyond the %d samples of sample_period %g s", t + h, INT_MAX, ts);
        return MODEL_ERROR;
    }
    double lag_time = t;
    for (int j = m->i[I_next_tick]; j <= (int)last; j++) {
        double tick = t0 + j * ts;
        advance_lag(m, tick - lag_time);
        lag_time = fmax(lag_time, tick);
        sample(m, j);
        m->i[I_next_tick] = j + 1;
    }
    advance_lag(m, t + h - lag_time);
    return MODEL_OK;
}

/* Outputs are held samples; only in Initialization Mode does sample 0 follow the inputs. */
void model_update_outputs(ModelInstance *m) {
    if (m->initializing) start_in_equilibrium(m);
}
void model_free(ModelInstance *m) { (void)m; }
size_t model_state_size(const ModelInstance *m) { (void)m; return 0; }
void model_state_save(const ModelInstance *m, void *buffer) { (void)m; (void)buffer; }
void model_state_restore(ModelInstance *m, const void *buffer) { (void)m; (void)buffer; }

/* Controller model: runs the casadi-generated control_tick (law_variant 0, 1), robust_tick
 * (law_variant 2) or integrity_tick (3) on its own tick grid t0 + j*T and holds the commands between ticks (zero-order
 * hold). Outputs at a tick time depend directly on the inputs at that time (no computational
 * delay); ticks strictly inside a macro step use the inputs of the step's start. All equations are
 * in plumecosim/physics/controller.py and plumecosim/physics/robust.py. */
#include <math.h>
#include "model.h"
#include "controller_casadi.h"
#include "controller_parameters.h"

ModelStatus model_initialize(ModelInstance *m) {
    /* every parameter's limit is checked by the glue first (check_parameter_limits, generated) */
    m->r[R_xhat_next_x] = m->r[R_xhat_x0];
    m->r[R_xhat_next_y] = m->r[R_xhat_y0];
    m->r[R_xhat_x] = m->r[R_xhat_x0];
    m->r[R_xhat_y] = m->r[R_xhat_y0];
    m->r[R_integral_surge] = m->r[R_integral_yaw] = 0;
    m->r[R_shaft_model_port] = m->r[R_shaft_model_stbd] = 0; /* the vessel's shafts start at rest */
    m->r[R_ur_filtered_x] = m->r[R_ur_filtered_y] = 0;
    m->i[I_ticks_done] = 0;
    for (int k = 0; k < ROBUST_STATE_SIZE; k++) m->r[R_robust_state_1 + k] = 0; /* zeros: not started */
    for (int k = 0; k < INTEGRITY_STATE_SIZE; k++) m->r[R_integrity_state_1 + k] = 0;
    m->r[R_curve_distance] = 0;
    for (int k = 0; k < 4; k++) m->b[B_sensor_ok + k] = fmi2True;
    m->i[I_isolated_sensor] = 0;
    m->r[R_consistency] = 0;
    m->r[R_noise_estimate] = 0;
    return MODEL_OK;
}

/* One tick of the robust variant (plumecosim.physics.robust.robust_tick); its state is robust_state. */
static ModelStatus robust(ModelInstance *m, bool commit) {
    const double p[N_CONTROLLER_PARAMETERS] = CONTROLLER_PARAMETERS(m);
    const double pose[3] = {m->r[R_x], m->r[R_y], m->r[R_psi]};
    const double speed[3] = {m->r[R_u], m->r[R_v], m->r[R_r]};
    const double shaft[2] = {m->r[R_n_port], m->r[R_n_stbd]};
    const double current[2] = {m->r[R_current_u_meas], m->r[R_current_v_meas]};
    double reference[2], grad[2], velocity[2], mode, state_next[ROBUST_STATE_SIZE];
    const double *arg[9] = {&m->r[R_c_meas], &m->r[R_sensor_x], &m->r[R_sensor_y], pose, speed, shaft, current,
                            &m->r[R_robust_state_1], p};
    double *res[12] = {&m->r[R_n_port_cmd], &m->r[R_n_stbd_cmd], &m->r[R_nu_ref], &m->r[R_omega_ref],
                       reference, &m->r[R_c_hat], grad, &m->r[R_lap], velocity, &mode,
                       &m->r[R_curve_distance], state_next};
    casadi_int iw[robust_tick_SZ_IW > 0 ? robust_tick_SZ_IW : 1];
    casadi_real w[robust_tick_SZ_W > 0 ? robust_tick_SZ_W : 1];
    if (robust_tick(arg, res, iw, w, 0)) {
        model_log(m, MODEL_ERROR, "robust_tick failed at t = %g", m->time);
        return MODEL_ERROR;
    }
    m->r[R_xhat_x] = reference[0];
    m->r[R_xhat_y] = reference[1];
    m->r[R_grad_x] = grad[0];
    m->r[R_grad_y] = grad[1];
    m->r[R_ur_x] = velocity[0];
    m->r[R_ur_y] = velocity[1];
    m->i[I_mode] = (int)mode;
    if (commit) {
        for (int k = 0; k < ROBUST_STATE_SIZE; k++) m->r[R_robust_state_1 + k] = state_next[k];
        m->i[I_ticks_done] += 1;
    }
    return MODEL_OK;
}

/* One tick of the integrity variant (plumecosim.physics.robust.integrity_tick): robust_state and
 * integrity_state. */
static ModelStatus integrity(ModelInstance *m, bool commit) {
    const double p[N_CONTROLLER_PARAMETERS] = CONTROLLER_PARAMETERS(m);
    const double pose[3] = {m->r[R_x], m->r[R_y], m->r[R_psi]};
    const double speed[3] = {m->r[R_u], m->r[R_v], m->r[R_r]};
    const double shaft[2] = {m->r[R_n_port], m->r[R_n_stbd]};
    const double current[2] = {m->r[R_current_u_meas], m->r[R_current_v_meas]};
    double reference[2], grad[2], velocity[2], mode, state_next[ROBUST_STATE_SIZE];
    double integrity_next[INTEGRITY_STATE_SIZE], ok[4], isolated;
    const double *arg[10] = {&m->r[R_c_meas], &m->r[R_sensor_x], &m->r[R_sensor_y], pose, speed, shaft, current,
                             &m->r[R_robust_state_1], &m->r[R_integrity_state_1], p};
    double *res[17] = {&m->r[R_n_port_cmd], &m->r[R_n_stbd_cmd], &m->r[R_nu_ref], &m->r[R_omega_ref],
                       reference, &m->r[R_c_hat], grad, &m->r[R_lap], velocity, &mode,
                       &m->r[R_curve_distance], state_next, integrity_next, ok, &isolated,
                       &m->r[R_consistency], &m->r[R_noise_estimate]};
    casadi_int iw[integrity_tick_SZ_IW > 0 ? integrity_tick_SZ_IW : 1];
    casadi_real w[integrity_tick_SZ_W > 0 ? integrity_tick_SZ_W : 1];
    if (integrity_tick(arg, res, iw, w, 0)) {
        model_log(m, MODEL_ERROR, "integrity_tick failed at t = %g", m->time);
        return MODEL_ERROR;
    }
    m->r[R_xhat_x] = reference[0];
    m->r[R_xhat_y] = reference[1];
    m->r[R_grad_x] = grad[0];
    m->r[R_grad_y] = grad[1];
    m->r[R_ur_x] = velocity[0];
    m->r[R_ur_y] = velocity[1];
    m->i[I_mode] = (int)mode;
    m->i[I_isolated_sensor] = (int)isolated;
    for (int k = 0; k < 4; k++) m->b[B_sensor_ok + k] = ok[k] > 0.5 ? fmi2True : fmi2False;
    if (commit) {
        for (int k = 0; k < ROBUST_STATE_SIZE; k++) m->r[R_robust_state_1 + k] = state_next[k];
        for (int k = 0; k < INTEGRITY_STATE_SIZE; k++) m->r[R_integrity_state_1 + k] = integrity_next[k];
        m->i[I_ticks_done] += 1;
    }
    return MODEL_OK;
}

/* Evaluate one tick with the current inputs; write the outputs; commit the state if asked. */
static ModelStatus tick(ModelInstance *m, bool commit) {
    if (m->i[I_law_variant] == 2) return robust(m, commit);
    if (m->i[I_law_variant] == 3) return integrity(m, commit);
    const double p[N_CONTROLLER_PARAMETERS] = CONTROLLER_PARAMETERS(m);
    const double pose[3] = {m->r[R_x], m->r[R_y], m->r[R_psi]};
    const double speed[2] = {m->r[R_u], m->r[R_r]};
    const double current[2] = {m->r[R_current_u_meas], m->r[R_current_v_meas]};
    const double xhat[2] = {m->r[R_xhat_next_x], m->r[R_xhat_next_y]};
    const double integral[2] = {m->r[R_integral_surge], m->r[R_integral_yaw]};
    const double reset = (m->i[I_ticks_done] == 0 && m->b[B_xhat_start_at_vessel]) ? 1.0 : 0.0;
    const double shaping[4] = {m->r[R_shaft_model_port], m->r[R_shaft_model_stbd], m->r[R_ur_filtered_x],
                               m->r[R_ur_filtered_y]};
    double xhat_used[2], xhat_next[2], integral_next[2], grad[2], ur[2], mode, shaping_next[4];
    const double *arg[11] = {&m->r[R_c_meas], &m->r[R_sensor_x], &m->r[R_sensor_y], pose, speed, current,
                             xhat, integral, &reset, p, shaping};
    double *res[13] = {&m->r[R_n_port_cmd], &m->r[R_n_stbd_cmd], &m->r[R_nu_ref], &m->r[R_omega_ref],
                       xhat_used, xhat_next, integral_next, &m->r[R_c_hat], grad, &m->r[R_lap], &mode, ur,
                       shaping_next};
    casadi_int iw[control_tick_SZ_IW > 0 ? control_tick_SZ_IW : 1];
    casadi_real w[control_tick_SZ_W > 0 ? control_tick_SZ_W : 1];
    if (control_tick(arg, res, iw, w, 0)) {
        model_log(m, MODEL_ERROR, "control_tick failed at t = %g", m->time);
        return MODEL_ERROR;
    }
    m->r[R_xhat_x] = xhat_used[0];
    m->r[R_xhat_y] = xhat_used[1];
    m->r[R_grad_x] = grad[0];
    m->r[R_grad_y] = grad[1];
    m->r[R_ur_x] = ur[0];
    m->r[R_ur_y] = ur[1];
    m->i[I_mode] = (int)mode;
    if (commit) {
        m->r[R_xhat_next_x] = xhat_next[0];
        m->r[R_xhat_next_y] = xhat_next[1];
        m->r[R_integral_surge] = integral_next[0];
        m->r[R_integral_yaw] = integral_next[1];
        m->r[R_shaft_model_port] = shaping_next[0];
        m->r[R_shaft_model_stbd] = shaping_next[1];
        m->r[R_ur_filtered_x] = shaping_next[2];
        m->r[R_ur_filtered_y] = shaping_next[3];
        m->i[I_ticks_done] += 1;
    }
    return MODEL_OK;
}

static double tick_time(const ModelInstance *m, int j) { return m->start_time + j * m->r[R_control_period]; }

ModelStatus model_step(ModelInstance *m, double t, double h) {
    const double eps = 1e-9 * m->r[R_control_period];
    while (tick_time(m, m->i[I_ticks_done]) < t + h - eps) {
        if (tick(m, true) != MODEL_OK) return MODEL_ERROR;
    }
    return MODEL_OK;
}

void model_update_outputs(ModelInstance *m) {
    /* At a tick time the outputs are those of the coming tick with the present inputs. */
    if (fabs(tick_time(m, m->i[I_ticks_done]) - m->time) <= 1e-9 * m->r[R_control_period]) tick(m, false);
}

void model_free(ModelInstance *m) { (void)m; }
size_t model_state_size(const ModelInstance *m) { (void)m; return 0; }
void model_state_save(const ModelInstance *m, void *buffer) { (void)m; (void)buffer; }
void model_state_restore(ModelInstance *m, const void *buffer) { (void)m; (void)buffer; }

/* USV model: fills the model interface of model.h around the casadi-generated RK4 step and
 * outputs (usv_casadi.c) and the generated packing/checks (usv_vectors.h). The state lives in the
 * variable arrays (x, y, psi, u, v, r, n_port, n_stbd), so FMU get/set state needs nothing more. */
#include <math.h>
#include <stdlib.h>
#include "model.h"
#include "usv_casadi.h"
#include "usv_vectors.h"

#define MAX_SUBSTEPS 100000000.0 /* refuse a step that would take longer than this many sub-steps */

/* Work memory for the generated functions, sized from their *_work queries. */
typedef struct {
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
} Work;

static void *alloc(ModelInstance *m, size_t n, size_t size) {
    return m->callbacks.allocateMemory(n ? n : 1, size);
}

ModelStatus model_initialize(ModelInstance *m) {
    /* every parameter's limit is checked by the glue first (check_parameter_limits, generated) */
    casadi_int n_arg, n_res, n_iw, n_w, a, r, iw, w;
    usv_step_work(&n_arg, &n_res, &n_iw, &n_w);
    usv_outputs_work(&a, &r, &iw, &w);
    n_arg = a > n_arg ? a : n_arg;
    n_res = r > n_res ? r : n_res;
    n_iw = iw > n_iw ? iw : n_iw;
    n_w = w > n_w ? w : n_w;
    model_free(m);
    Work *work = alloc(m, 1, sizeof(Work));
    if (!work) goto out_of_memory;
    m->data = work;
    work->arg = alloc(m, (size_t)n_arg, sizeof(*work->arg));
    work->res = alloc(m, (size_t)n_res, sizeof(*work->res));
    work->iw = alloc(m, (size_t)n_iw, sizeof(*work->iw));
    work->w = alloc(m, (size_t)n_w, sizeof(*work->w));
    if (!work->arg || !work->res || !work->iw || !work->w) goto out_of_memory;
    const double state[USV_N_STATE] = {m->r[R_x0], m->r[R_y0], m->r[R_psi0], m->r[R_u0], 0, 0, 0, 0};
    usv_set_state(m, state);
    return MODEL_OK;
out_of_memory:
    model_log(m, MODEL_ERROR, "model_initialize: out of memory");
    return MODEL_ERROR;
}

ModelStatus model_step(ModelInstance *m, double t, double h) {
    (void)t;
    Work *work = m->data;
    double ratio = h / m->r[R_max_substep] - 1e-9; /* same formula as usv.substep_count */
    if (ratio > MAX_SUBSTEPS) {
        model_log(m, MODEL_ERROR, "fmi2DoStep: step %g needs more than %g sub-steps of max_substep = %g", h,
                  MAX_SUBSTEPS, m->r[R_max_substep]);
        return MODEL_ERROR;
    }
    long count = (long)ceil(ratio);
    if (count < 1) count = 1;
    double dt = h / (double)count;
    double state[USV_N_STATE], next[USV_N_STATE], inputs[USV_N_INPUT], p[USV_N_PARAM];
    usv_get_state(m, state);
    usv_get_inputs(m, inputs);
    usv_get_params(m, p);
    work->arg[0] = state;
    work->arg[1] = inputs;
    work->arg[2] = p;
    work->arg[3] = &dt;
    work->res[0] = next;
    for (long k = 0; k < count; k++) {
        if (usv_step(work->arg, work->res, work->iw, work->w, 0)) return MODEL_ERROR;
        for (int j = 0; j < USV_N_STATE; j++) state[j] = next[j];
    }
    for (int j = 0; j < USV_N_STATE; j++) {
        if (!isfinite(state[j])) {
            model_log(m, MODEL_ERROR, "fmi2DoStep: state %d became %g at t = %g", j, state[j], t + h);
            return MODEL_ERROR;
        }
    }
    usv_set_state(m, state);
    return MODEL_OK;
}

void model_update_outputs(ModelInstance *m) {
    Work *work = m->data;
    if (!work) return;
    double state[USV_N_STATE], p[USV_N_PARAM], thrust[2];
    usv_get_state(m, state);
    usv_get_params(m, p);
    work->arg[0] = state;
    work->arg[1] = p;
    work->arg[2] = &m->r[R_sensor_offset_x];
    work->arg[3] = &m->r[R_sensor_offset_y];
    work->res[0] = &m->r[R_sensor_x];
    work->res[1] = &m->r[R_sensor_y];
    work->res[2] = thrust;
    work->res[3] = &m->r[R_speed_over_ground];
    usv_outputs(work->arg, work->res, work->iw, work->w, 0);
    m->r[R_thrust_port] = thrust[0];
    m->r[R_thrust_stbd] = thrust[1];
    m->r[R_thrust_total] = fabs(thrust[0]) + fabs(thrust[1]);
}

void model_free(ModelInstance *m) {
    Work *work = m->data;
    if (!work) return;
    m->callbacks.freeMemory((void *)work->arg);
    m->callbacks.freeMemory(work->res);
    m->callbacks.freeMemory(work->iw);
    m->callbacks.freeMemory(work->w);
    m->callbacks.freeMemory(work);
    m->data = NULL;
}

/* The state is in the variable arrays, which the glue saves; m->data is scratch only. */
size_t model_state_size(const ModelInstance *m) { (void)m; return 0; }
void model_state_save(const ModelInstance *m, void *buffer) { (void)m; (void)buffer; }
void model_state_restore(ModelInstance *m, const void *buffer) { (void)m; (void)buffer; }

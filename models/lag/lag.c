/* Lag model: fills the model interface of model.h around the casadi-generated step. */
#include "model.h"
#include "lag_casadi.h"

ModelStatus model_initialize(ModelInstance *m) {
    if (!(m->r[R_T] > 0)) {
        model_log(m, MODEL_ERROR, "parameter T = %g must be positive", m->r[R_T]);
        return MODEL_ERROR;
    }
    m->r[R_x] = m->r[R_x0];
    return MODEL_OK;
}

ModelStatus model_step(ModelInstance *m, double t, double h) {
    (void)t;
    const double *arg[4] = {&m->r[R_x], &m->r[R_u], &h, &m->r[R_T]};
    double x_next;
    double *res[1] = {&x_next};
    if (lag_step(arg, res, 0, 0, 0)) return MODEL_ERROR;
    m->r[R_x] = x_next;
    return MODEL_OK;
}

void model_update_outputs(ModelInstance *m) { m->r[R_y] = m->r[R_gain] * m->r[R_x]; }
void model_free(ModelInstance *m) { (void)m; }
size_t model_state_size(const ModelInstance *m) { (void)m; return 0; }
void model_state_save(const ModelInstance *m, void *buffer) { (void)m; (void)buffer; }
void model_state_restore(ModelInstance *m, const void *buffer) { (void)m; (void)buffer; }

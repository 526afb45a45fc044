/* Counter model: counts steps; the step that would pass stop_at ends there with fmi2Discard and
 * fmi2Terminated, its last successful time being stop_at (see model.h, MODEL_DISCARD). */
#include <math.h>
#include "model.h"

ModelStatus model_initialize(ModelInstance *m) {
    if (!(m->r[R_stop_at] > m->start_time) || !isfinite(m->r[R_stop_at])) {
        model_log(m, MODEL_ERROR, "parameter stop_at = %g must be finite and after the start time %g",
                  m->r[R_stop_at], m->start_time);
        return MODEL_ERROR;
    }
    return MODEL_OK; /* steps counts on from its start value (initial="exact") */
}

ModelStatus model_step(ModelInstance *m, double t, double h) {
    m->i[I_steps] += 1;
    if (t + h > m->r[R_stop_at] * (1 + 1e-12)) {
        m->time = m->r[R_stop_at];
        m->terminated = true;
        return MODEL_DISCARD;
    }
    return MODEL_OK;
}

void model_update_outputs(ModelInstance *m) {
    m->r[R_elapsed] = m->time - m->start_time;
    m->i[I_level_out] = m->i[I_level];
    m->i[I_level_seen] = m->i[I_level_in];
}
void model_free(ModelInstance *m) { (void)m; }
size_t model_state_size(const ModelInstance *m) { (void)m; return 0; }
void model_state_save(const ModelInstance *m, void *buffer) { (void)m; (void)buffer; }
void model_state_restore(ModelInstance *m, const void *buffer) { (void)m; (void)buffer; }

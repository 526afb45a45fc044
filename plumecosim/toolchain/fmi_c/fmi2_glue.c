/* Shared FMI 2.0 Co-Simulation glue for every plumecosim model.
 *
 * Implements the fmi2... API, the FMI state machine and argument checks once; the model fills
 * the interface of model.h. Value references are global: reals are 0..N_REALS-1, then integers,
 * booleans and strings follow (offsets VR_OFFSET_* in the generated variables.h).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "model.h"

enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT_MODE = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_TERMINATED = 1 << 3,
    ST_ERROR = 1 << 4,
    ST_FATAL = 1 << 5,
};
#define ST_ANY_LIVE (ST_INSTANTIATED | ST_INIT_MODE | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)
#define GET_STATES_FOR_SLICE (ST_INIT_MODE | ST_STEP_COMPLETE | ST_TERMINATED)

void set_start_values(ModelInstance *m); /* generated in variables.c */
ModelStatus check_parameter_limits(ModelInstance *m); /* generated in variables.c from the declared limits */
extern const unsigned char VARIABLE_IS_INPUT[]; /* generated: 1 for an input, by value reference */

static const fmi2Status STATUS_MAP[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error};

void model_log(ModelInstance *m, ModelStatus status, const char *fmt, ...) {
    if (!m || !m->callbacks.logger) return;
    if (status == MODEL_OK && !m->logging_on) return;
    char message[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    const char *category = status == MODEL_ERROR ? "logStatusError"
                         : status == MODEL_WARNING ? "logStatusWarning" : "logAll";
    m->callbacks.logger(m->callbacks.componentEnvironment, m->instance_name,
                        STATUS_MAP[status], category, "%s", message);
}

static bool allowed(ModelInstance *m, const char *function, int states) {
    if (!m) return false;
    if (m->fmi_state & states) return true;
    model_log(m, MODEL_ERROR, "%s: not allowed in the current state (%d)", function, m->fmi_state);
    m->fmi_state = ST_ERROR;
    return false;
}

static char *copy_string(const fmi2CallbackFunctions *cb, const char *text) {
    if (!text) return NULL;
    size_t n = strlen(text) + 1;
    char *copy = cb->allocateMemory(n, 1);
    if (copy) memcpy(copy, text, n);
    return copy;
}

/* ---------------------------------------------------------------- instance life cycle ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ModelInstance *m = c;
    (void)nCategories; (void)categories;
    if (!allowed(m, "fmi2SetDebugLogging", ST_ANY_LIVE)) return fmi2Error;
    m->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName || !*instanceName) instanceName = MODEL_NAME;
    ModelInstance *m = functions->allocateMemory(1, sizeof(ModelInstance));
    if (!m) return NULL;
    memset(m, 0, sizeof *m);
    m->callbacks = *functions;
    m->instance_name = copy_string(functions, instanceName);
    m->resource_location = copy_string(functions, fmuResourceLocation);
    m->logging_on = loggingOn;
    m->fmi_state = ST_INSTANTIATED;
    if (fmuType != fmi2CoSimulation) {
        model_log(m, MODEL_ERROR, "fmi2Instantiate: %s supports Co-Simulation only", MODEL_NAME);
        goto fail;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        model_log(m, MODEL_ERROR, "fmi2Instantiate: GUID '%s' does not match '%s'",
                  fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        goto fail;
    }
    set_start_values(m);
    return m;
fail:
    functions->freeMemory((void *)m->instance_name);
    functions->freeMemory((void *)m->resource_location);
    functions->freeMemory(m);
    return NULL;
}

static void free_strings(ModelInstance *m) {
    for (int k = 0; k < N_STRINGS; k++) {
        m->callbacks.freeMemory(m->s[k]);
        m->s[k] = NULL;
    }
}

void fmi2FreeInstance(fmi2Component c) {
    ModelInstance *m = c;
    if (!m) return;
    model_free(m);
    free_strings(m);
    m->callbacks.freeMemory((void *)m->instance_name);
    m->callbacks.freeMemory((void *)m->resource_location);
    m->callbacks.freeMemory(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    ModelInstance *m = c;
    (void)toleranceDefined; (void)tolerance;
    if (!allowed(m, "fmi2SetupExperiment", ST_INSTANTIATED)) return fmi2Error;
    m->start_time = startTime;
    m->time = startTime;
    m->stop_time_defined = stopTimeDefined;
    m->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ModelInstance *m = c;
    if (!allowed(m, "fmi2EnterInitializationMode", ST_INSTANTIATED)) return fmi2Error;
    m->fmi_state = ST_INIT_MODE;
    m->initializing = true;
    m->parameters_dirty = m->outputs_dirty = true;
    return fmi2OK;
}

/* Bring the outputs up to date with the variables set so far. In Initialization Mode that means
 * the initial state from the parameters (model_initialize, again only if a parameter changed)
 * and then the direct feedthrough from the inputs, so that every InitialUnknown reads its value. */
__attribute__((weak)) ModelStatus model_initialize_slice(ModelInstance *m, double budget, double *fraction) {
    (void)m; (void)budget;
    *fraction = 1;
    return MODEL_OK;
}

/* In Initialization Mode: (re)start the initialization if a parameter changed since it started, then
 * do up to `budget` units of its long part; false after an error (the state is then ST_ERROR). */
static bool initialize_some(ModelInstance *m, double budget, double *fraction) {
    *fraction = 1;
    if (!(m->fmi_state & ST_INIT_MODE)) return true;
    if (m->parameters_dirty) {
        model_free(m);
        m->data = NULL;
        m->init_pending = false;
        if (check_parameter_limits(m) == MODEL_ERROR || model_initialize(m) == MODEL_ERROR) {
            m->fmi_state = ST_ERROR;
            return false;
        }
        m->parameters_dirty = false;
        m->init_pending = true;
    }
    if (!m->init_pending) return true;
    if (model_initialize_slice(m, budget, fraction) == MODEL_ERROR) {
        m->fmi_state = ST_ERROR;
        return false;
    }
    if (*fraction >= 1) {
        m->init_pending = false;
        m->outputs_dirty = true;
    }
    return true;
}

static bool refresh(ModelInstance *m) {
    double fraction;
    if (!initialize_some(m, INFINITY, &fraction)) return false;
    if (m->outputs_dirty && (m->fmi_state & (ST_STEP_COMPLETE | ST_INIT_MODE))) {
        model_update_outputs(m);
        m->outputs_dirty = false;
    }
    return true;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelInstance *m = c;
    if (!allowed(m, "fmi2ExitInitializationMode", ST_INIT_MODE)) return fmi2Error;
    if (!refresh(m)) return fmi2Error;
    m->initializing = false;
    m->fmi_state = ST_STEP_COMPLETE;
    return fmi2OK;
}

/* plumecosim's extension, not an FMI 2.0 function (other masters never call it and lose nothing): in
 * Initialization Mode, do at most about `budget` units of the initialization that the next get or
 * fmi2ExitInitializationMode would otherwise do in one call, and set *fraction to the fraction done
 * (1: finished, later gets return at once). The result is the same, bit for bit, however it is sliced.
 * A master calls it until *fraction is 1, seeing signals (Ctrl-C) and reporting progress between
 * calls. Outside Initialization Mode there is nothing to do (*fraction = 1). */
fmi2Status plumecosimInitializeSlice(fmi2Component c, fmi2Real budget, fmi2Real *fraction) {
    ModelInstance *m = c;
    if (!allowed(m, "plumecosimInitializeSlice", GET_STATES_FOR_SLICE)) return fmi2Error;
    if (!fraction || !(budget > 0)) {
        model_log(m, MODEL_ERROR, "plumecosimInitializeSlice: expected a positive budget and a fraction pointer");
        return fmi2Error;
    }
    return initialize_some(m, budget, fraction) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ModelInstance *m = c;
    if (!allowed(m, "fmi2Terminate", ST_STEP_COMPLETE | ST_ERROR)) return fmi2Error;
    m->fmi_state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ModelInstance *m = c;
    if (!allowed(m, "fmi2Reset", ST_ANY_LIVE)) return fmi2Error;
    model_free(m);
    m->data = NULL;
    free_strings(m);
    set_start_values(m);
    m->initializing = m->terminated = m->init_pending = false;
    m->time = m->start_time = 0;
    m->fmi_state = ST_INSTANTIATED;
    return fmi2OK;
}

/* ------------------------------------------------------------------------- get / set ---- */

#define CHECK_ARRAYS(fn)                                                                   \
    if (nvr > 0 && (!vr || !value)) {                                                      \
        model_log(m, MODEL_ERROR, fn ": NULL argument");                                   \
        return fmi2Error;                                                                  \
    }

static bool vr_in(ModelInstance *m, const char *fn, fmi2ValueReference vr, unsigned offset,
                  unsigned count) {
    if (vr >= offset && vr < offset + count) return true;
    model_log(m, MODEL_ERROR, "%s: value reference %u is not a variable of this type", fn, vr);
    return false;
}

#define GET_STATES (ST_INIT_MODE | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)
#define SET_STATES (ST_INSTANTIATED | ST_INIT_MODE | ST_STEP_COMPLETE)

/* One body per direction, instantiated per type (as Reference-FMUs' GET_VARIABLES(T) does):
 * TYPE the FMI type, NAME the function suffix, FIELD the model's array, OFFSET/COUNT its value
 * references. GET_FROM and SET_TO say how one value is read and stored. */
#define DEFINE_GET(TYPE, NAME, FIELD, OFFSET, COUNT, GET_FROM)                             \
    fmi2Status fmi2Get##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,  \
                             TYPE value[]) {                                              \
        ModelInstance *m = c;                                                             \
        if (!allowed(m, "fmi2Get" #NAME, GET_STATES)) return fmi2Error;                   \
        CHECK_ARRAYS("fmi2Get" #NAME);                                                    \
        if (!refresh(m)) return fmi2Error;                                                \
        for (size_t k = 0; k < nvr; k++) {                                                \
            if (!vr_in(m, "fmi2Get" #NAME, vr[k], OFFSET, COUNT)) return fmi2Error;       \
            const unsigned idx = vr[k] - (OFFSET);                                        \
            value[k] = GET_FROM(m->FIELD[idx]);                                           \
        }                                                                                 \
        return fmi2OK;                                                                    \
    }

#define DEFINE_SET(TYPE, NAME, FIELD, OFFSET, COUNT, SET_TO)                               \
    fmi2Status fmi2Set##NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,  \
                             const TYPE value[]) {                                        \
        ModelInstance *m = c;                                                             \
        if (!allowed(m, "fmi2Set" #NAME, SET_STATES)) return fmi2Error;                   \
        CHECK_ARRAYS("fmi2Set" #NAME);                                                    \
        for (size_t k = 0; k < nvr; k++) {                                                \
            if (!vr_in(m, "fmi2Set" #NAME, vr[k], OFFSET, COUNT)) return fmi2Error;       \
            const unsigned idx = vr[k] - (OFFSET);                                        \
            SET_TO(m->FIELD[idx], value[k]);                                              \
            if (!VARIABLE_IS_INPUT[vr[k]]) m->parameters_dirty = true;                    \
        }                                                                                 \
        m->outputs_dirty = true;                                                          \
        return fmi2OK;                                                                    \
    }

#define AS_IS(x) (x)
#define STRING_OR_EMPTY(x) ((x) ? (x) : "")
#define STORE(dst, v) ((dst) = (v))
#define STORE_BOOLEAN(dst, v) ((dst) = (v) ? fmi2True : fmi2False)
#define STORE_STRING(dst, v)                                   \
    do {                                                       \
        m->callbacks.freeMemory(dst);                          \
        (dst) = copy_string(&m->callbacks, (v) ? (v) : "");    \
    } while (0)

DEFINE_GET(fmi2Real, Real, r, VR_OFFSET_REAL, N_REALS, AS_IS)
DEFINE_GET(fmi2Integer, Integer, i, VR_OFFSET_INTEGER, N_INTEGERS, AS_IS)
DEFINE_GET(fmi2Boolean, Boolean, b, VR_OFFSET_BOOLEAN, N_BOOLEANS, AS_IS)
DEFINE_GET(fmi2String, String, s, VR_OFFSET_STRING, N_STRINGS, STRING_OR_EMPTY)
DEFINE_SET(fmi2Real, Real, r, VR_OFFSET_REAL, N_REALS, STORE)
DEFINE_SET(fmi2Integer, Integer, i, VR_OFFSET_INTEGER, N_INTEGERS, STORE)
DEFINE_SET(fmi2Boolean, Boolean, b, VR_OFFSET_BOOLEAN, N_BOOLEANS, STORE_BOOLEAN)
DEFINE_SET(fmi2String, String, s, VR_OFFSET_STRING, N_STRINGS, STORE_STRING)

/* ------------------------------------------------------------------------- FMU state ---- */

typedef struct {
    size_t model_bytes;
    int fmi_state;
    double time;
    double r[N_REALS + 1];
    int i[N_INTEGERS + 1];
    int b[N_BOOLEANS + 1];
} StateHeader; /* followed by model_bytes of model state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ModelInstance *m = c;
    if (!allowed(m, "fmi2GetFMUstate", ST_INIT_MODE | ST_STEP_COMPLETE | ST_TERMINATED)) return fmi2Error;
    if (!state) return fmi2Error;
    size_t model_bytes = m->data ? model_state_size(m) : 0;
    StateHeader *h = *state;
    if (h && h->model_bytes != model_bytes) {
        m->callbacks.freeMemory(h);
        h = NULL;
    }
    if (!h) h = m->callbacks.allocateMemory(1, sizeof(StateHeader) + model_bytes);
    if (!h) {
        model_log(m, MODEL_ERROR, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    h->model_bytes = model_bytes;
    h->fmi_state = m->fmi_state;
    h->time = m->time;
    memcpy(h->r, m->r, sizeof h->r);
    memcpy(h->i, m->i, sizeof h->i);
    memcpy(h->b, m->b, sizeof h->b);
    if (model_bytes) model_state_save(m, (char *)h + sizeof(StateHeader));
    *state = h;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ModelInstance *m = c;
    if (!allowed(m, "fmi2SetFMUstate", ST_INIT_MODE | ST_STEP_COMPLETE | ST_TERMINATED)) return fmi2Error;
    StateHeader *h = state;
    if (!h) return fmi2Error;
    size_t model_bytes = m->data ? model_state_size(m) : 0;
    if (h->model_bytes != model_bytes) {
        model_log(m, MODEL_ERROR, "fmi2SetFMUstate: state of %zu bytes does not fit this instance (%zu)",
                  h->model_bytes, model_bytes);
        return fmi2Error;
    }
    m->fmi_state = h->fmi_state;
    m->time = h->time;
    memcpy(m->r, h->r, sizeof h->r);
    memcpy(m->i, h->i, sizeof h->i);
    memcpy(m->b, h->b, sizeof h->b);
    if (model_bytes) model_state_restore(m, (char *)h + sizeof(StateHeader));
    m->parameters_dirty = false; /* the state holds its parameters' values and what was initialized from them */
    m->outputs_dirty = true;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ModelInstance *m = c;
    if (!m || !state) return fmi2Error;
    m->callbacks.freeMemory(*state);
    *state = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    (void)c;
    StateHeader *h = state;
    if (!h || !size) return fmi2Error;
    *size = sizeof(StateHeader) + h->model_bytes;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    ModelInstance *m = c;
    StateHeader *h = state;
    if (!h || !bytes || size < sizeof(StateHeader) + h->model_bytes) {
        model_log(m, MODEL_ERROR, "fmi2SerializeFMUstate: buffer too small");
        return fmi2Error;
    }
    memcpy(bytes, h, sizeof(StateHeader) + h->model_bytes);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    ModelInstance *m = c;
    if (!m || !bytes || !state || size < sizeof(StateHeader)) return fmi2Error;
    const StateHeader *src = (const StateHeader *)bytes;
    if (size != sizeof(StateHeader) + src->model_bytes) {
        model_log(m, MODEL_ERROR, "fmi2DeSerializeFMUstate: %zu bytes is not a state of this model", size);
        return fmi2Error;
    }
    void *copy = m->callbacks.allocateMemory(1, size);
    if (!copy) return fmi2Error;
    memcpy(copy, bytes, size);
    m->callbacks.freeMemory(*state);
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    model_log(c, MODEL_ERROR, "fmi2GetDirectionalDerivative: not supported");
    return fmi2Error;
}

/* -------------------------------------------------------------------- co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    model_log(c, MODEL_ERROR, "fmi2SetRealInputDerivatives: not supported");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    model_log(c, MODEL_ERROR, "fmi2GetRealOutputDerivatives: not supported");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    ModelInstance *m = c;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!allowed(m, "fmi2DoStep", ST_STEP_COMPLETE)) return fmi2Error;
    if (!(communicationStepSize > 0) || !isfinite(currentCommunicationPoint)) {
        model_log(m, MODEL_ERROR, "fmi2DoStep: step size %g must be positive and finite",
                  communicationStepSize);
        return fmi2Error;
    }
    double tolerance = 1e-9 * fmax(1.0, fabs(currentCommunicationPoint));
    if (fabs(currentCommunicationPoint - m->time) > tolerance) {
        model_log(m, MODEL_ERROR, "fmi2DoStep: communication point %.17g differs from the FMU time %.17g",
                  currentCommunicationPoint, m->time);
        return fmi2Error;
    }
    if (m->terminated) {
        model_log(m, MODEL_ERROR, "fmi2DoStep: the model ended the simulation at t = %.17g", m->time);
        return fmi2Error;
    }
    ModelStatus status = model_step(m, currentCommunicationPoint, communicationStepSize);
    if (status == MODEL_ERROR) {
        m->fmi_state = ST_ERROR;
        return fmi2Error;
    }
    if (status != MODEL_DISCARD) m->time = currentCommunicationPoint + communicationStepSize;
    model_update_outputs(m);
    m->outputs_dirty = false;
    return STATUS_MAP[status];
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    model_log(c, MODEL_ERROR, "fmi2CancelStep: steps run synchronously; nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ModelInstance *m = c;
    if (m && s == fmi2LastSuccessfulTime && value) {
        *value = m->time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ModelInstance *m = c;
    if (m && s == fmi2Terminated && value) {
        *value = m->terminated ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

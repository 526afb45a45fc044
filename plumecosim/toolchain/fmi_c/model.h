/* The FMI-free model interface every plumecosim model fills.
 *
 * The shared glue (fmi2_glue.c) implements every fmi2... function, the FMI state machine and
 * the argument checks. A model only provides the functions declared at the bottom of this file
 * and reads/writes its variables through the arrays r[], i[], b[], s[] indexed by the R_/I_/B_/S_
 * macros that `plumecosim build` generates from the model's variable table (model.toml).
 */
#ifndef PLUMECOSIM_MODEL_H
#define PLUMECOSIM_MODEL_H

#include <stddef.h>
#include <stdbool.h>
#include "fmi2Functions.h"
#include "variables.h" /* generated: N_REALS, R_<name>, ..., MODEL_NAME, MODEL_GUID */

/* MODEL_DISCARD from model_step: the step was not completed; the model sets m->time to its last
 * successful time and m->terminated if the simulation cannot go on (fmi2Terminated). */
typedef enum { MODEL_OK = 0, MODEL_WARNING = 1, MODEL_DISCARD = 2, MODEL_ERROR = 3 } ModelStatus;

typedef struct ModelInstance {
    const char *instance_name;
    const char *resource_location;
    fmi2CallbackFunctions callbacks;
    bool logging_on;
    int fmi_state;            /* glue-internal state machine */
    double start_time;
    double stop_time;
    bool stop_time_defined;
    double time;              /* current communication point, set by the master's t0 + k*h */
    bool outputs_dirty;       /* a variable changed since model_update_outputs last ran */
    bool parameters_dirty;    /* a non-input changed since model_initialize last ran (Init Mode) */
    bool initializing;        /* between fmi2EnterInitializationMode and fmi2ExitInitializationMode */
    bool init_pending;        /* model_initialize ran; model_initialize_slice has work left */
    bool terminated;          /* set by the model: the simulation ends at m->time (fmi2Terminated) */
    double r[N_REALS + 1];
    int i[N_INTEGERS + 1];
    int b[N_BOOLEANS + 1];    /* fmi2Boolean */
    char *s[N_STRINGS + 1];
    void *data;               /* owned by the model */
} ModelInstance;

/* Log through the FMI logger callback (printf-style). */
void model_log(ModelInstance *m, ModelStatus status, const char *fmt, ...);

/* --- to be provided by each model --------------------------------------------------------- */

/* Check what the declared limits cannot say (relations between parameters; every parameter's own
 * `limit` of the variable table was checked by the generated check_parameter_limits just before) and
 * log and return MODEL_ERROR on a bad one; allocate m->data, set the initial state. Called in Initialization Mode before the first get, again (after model_free) whenever a
 * parameter was set since, and at fmi2ExitInitializationMode if one was set after the last get:
 * it must depend only on the parameters and inputs. */
ModelStatus model_initialize(ModelInstance *m);

/* The long part of the initialization (e.g. the plume's spin-up), after model_initialize: do at most
 * about `budget` units of work (the model's unit, e.g. cell updates; INFINITY: all of it), set
 * *fraction to the fraction of the whole done so far (1 when finished) and return MODEL_ERROR on a
 * failure. Optional: the glue's default (a weak symbol) has nothing to do. The glue calls it until
 * it finishes before the first get and at fmi2ExitInitializationMode, so any master sees a
 * complete initialization; plumecosimInitializeSlice lets a master that knows it run it in slices. */
ModelStatus model_initialize_slice(ModelInstance *m, double budget, double *fraction);

/* Advance the model from communication point t to t + h. */
ModelStatus model_step(ModelInstance *m, double t, double h);

/* Recompute outputs that depend directly on inputs (called lazily before a get, in
 * Initialization Mode too, after model_initialize; m->initializing says which mode). */
void model_update_outputs(ModelInstance *m);

/* Release m->data (may be NULL). */
void model_free(ModelInstance *m);

/* Bytes of model-owned state beyond the variable arrays, for fmi2Get/SetFMUstate. */
size_t model_state_size(const ModelInstance *m);
void model_state_save(const ModelInstance *m, void *buffer);
void model_state_restore(ModelInstance *m, const void *buffer);

#endif

/* One base step of the master's stepping loop in C, for components that are all FMUs exchanging reals
 * in order (plumecosim/runtime/stepper.py): the Python loop makes one call a step instead of three FMI
 * calls and a gather per component. The operations are those of FixedStepMaster's loops, in the same
 * order, so the results are the same bits: each input gathered from the master's value array, set, the
 * step, the outputs read back into the value array and the connected ones checked to be finite. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

typedef int (*SetReal)(void *, const unsigned int *, size_t, const double *);
typedef int (*DoStep)(void *, double, double, int);
typedef int (*Get)(void *, const unsigned int *, size_t, void *); /* fmi2GetReal, fmi2GetInteger, fmi2GetBoolean */

/* The outputs of one FMI type: read into the buffer, then copied to their positions in the block (reals
 * in order, positions NULL: read into the block itself). */
typedef struct {
    Get get;
    const unsigned int *refs;
    const int64_t *positions;
    void *buffer;
    int64_t n, integer; /* integer: the buffer holds ints (fmi2Integer, fmi2Boolean) */
} Batch;

typedef struct {
    void *instance;
    SetReal set_real;
    DoStep do_step;
    const unsigned int *input_refs;
    const int64_t *sources;      /* each input's position in the value array */
    double *inputs;              /* where the inputs are gathered */
    double *outputs;             /* the component's block of the value array */
    Batch gets[3];
    int64_t n_gets, n_inputs, n_connected, decimation;
    int64_t every;               /* exchanged at every base step */
    double h;                    /* its step: decimation base steps */
} Unit;

/* What stopped a step: the unit, the call (CALL_*), the batch of a get and the FMI status it returned. */
typedef struct {
    int64_t unit, call, batch, status;
} Failure;

enum { CALL_SET = 1, CALL_STEP = 2, CALL_GET = 3, CALL_NOT_FINITE = 4 };

static int fail(Failure *failure, int64_t unit, int64_t call, int64_t batch, int64_t status) {
    failure->unit = unit, failure->call = call, failure->batch = batch, failure->status = status;
    return 1;
}

static int set_inputs(Unit *u, const double *values) {
    for (int64_t i = 0; i < u->n_inputs; i++) u->inputs[i] = values[u->sources[i]];
    return u->set_real(u->instance, u->input_refs, (size_t)u->n_inputs, u->inputs);
}

/* Read the outputs, batch by batch; 0, or 1 with *failure. */
static int get_outputs(Unit *u, int64_t q, Failure *failure) {
    for (int64_t b = 0; b < u->n_gets; b++) {
        Batch *g = &u->gets[b];
        int status = g->get(u->instance, g->refs, (size_t)g->n, g->positions ? g->buffer : u->outputs);
        if (status > 1) return fail(failure, q, CALL_GET, b, status);
        if (!g->positions) continue;
        for (int64_t i = 0; i < g->n; i++)
            u->outputs[g->positions[i]] = g->integer ? (double)((const int *)g->buffer)[i] : ((const double *)g->buffer)[i];
    }
    for (int64_t i = 0; i < u->n_connected; i++)
        if (!isfinite(u->outputs[i])) return fail(failure, q, CALL_NOT_FINITE, 0, 0);
    return 0;
}

/* Base step k at time t (Gauss-Seidel: each component's inputs set from the values its predecessors
 * have just read back; jacobi: every input set before any step); returns 0, or 1 with *failure. */
int plumecosim_step(Unit *units, int64_t n, const double *values, int64_t k, double t, int64_t jacobi,
                    Failure *failure) {
    int status;
    for (int64_t q = 0; q < n; q++) {
        Unit *u = &units[q];
        int due = k % u->decimation == 0;
        if (u->n_inputs && (due || u->every) && (status = set_inputs(u, values)) > 1)
            return fail(failure, q, CALL_SET, 0, status);
        if (jacobi) continue;
        if (due && (status = u->do_step(u->instance, t, u->h, 1)) > 1) return fail(failure, q, CALL_STEP, 0, status);
        if ((u->every || (k + 1) % u->decimation == 0) && get_outputs(u, q, failure)) return 1;
    }
    if (!jacobi) return 0;
    for (int64_t q = 0; q < n; q++) {
        Unit *u = &units[q];
        if (k % u->decimation == 0 && (status = u->do_step(u->instance, t, u->h, 1)) > 1)
            return fail(failure, q, CALL_STEP, 0, status);
    }
    for (int64_t q = 0; q < n; q++) {
        Unit *u = &units[q];
        if ((u->every || (k + 1) % u->decimation == 0) && get_outputs(u, q, failure)) return 1;
    }
    return 0;
}

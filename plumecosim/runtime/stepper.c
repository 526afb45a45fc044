/* One base step of the master's stepping loop in C, for components that are all FMUs exchanging reals
 * in order (plumecosim/runtime/stepper.py): the Python loop makes one call a step instead of three FMI
 * calls and a gather per component. It walks the table of entries it is given, the run's schedule
 * (plumecosim/runtime/schedule.py: the scheme is only the table's order), as FixedStepMaster's Python
 * loop walks it, doing the same operations, so the results are the same bits: set_inputs (each input
 * gathered from the master's value array, then set), do_step, get_outputs (read back into the value
 * array, the connected ones checked to be finite) and override_outputs. A system's
 * [[events]] (plumecosim/runtime/events.py) are applied here as EventSchedule does in Python, with the
 * same arithmetic in the same order: an input target's value after its gather, an output target's after
 * its read (from its own value, kept in Events.raw) at every base step, then each event's flag. */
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

/* An event on ticks: in effect for k0 <= k < k1 (intermittent: while (k - k0) % m < on). */
typedef struct {
    int64_t k0, k1, action, m;
    double on, value, rate, h;
} Rule;

enum { ACT_VALUE = 0, ACT_HOLD = 1, ACT_OFFSET = 2, ACT_SCALE = 3, ACT_INTERMITTENT = 4 };

/* A variable events act on: an input (where: its slot in the unit's inputs) or an output (where: its
 * position in the value array; raw: its own value's index in Events.raw); its rules are links[first..+n). */
typedef struct {
    int64_t where, raw, first, n;
} Target;

typedef struct {
    int64_t rule, held; /* the rule, and the index of the value a hold froze for this variable */
} Link;

typedef struct {
    const Rule *rules;
    int64_t n_rules;
    const Link *links;
    double *held;      /* shared with the Python EventSchedule */
    int64_t *has_held;
    double *raw;
    const int64_t *flags; /* each rule's flag in the value array */
} Events;

typedef struct {
    void *instance;
    SetReal set_real;
    DoStep do_step;
    const unsigned int *input_refs;
    const int64_t *sources;      /* each input's position in the value array */
    double *inputs;              /* where the inputs are gathered */
    double *outputs;             /* the component's block of the value array */
    Batch gets[3];
    int64_t n_gets, n_inputs, n_connected;
    double h;                    /* its step: decimation base steps */
    const Target *in_targets, *out_targets; /* the unit's inputs and outputs events act on */
    int64_t n_in_targets, n_out_targets;
} Unit;

/* An entry of the schedule's table (schedule.py: Entry): operation OP_* on units[unit], done at base
 * step k when (k + offset) % modulus == 0 (its decimation condition). */
typedef struct {
    int64_t unit, operation, offset, modulus;
} Entry;

enum { OP_SET_INPUTS = 1, OP_DO_STEP = 2, OP_GET_OUTPUTS = 3, OP_OVERRIDE_OUTPUTS = 4 };

/* What stopped a step: the entry, the call (CALL_*), the batch of a get and the FMI status it returned. */
typedef struct {
    int64_t entry, call, batch, status;
} Failure;

enum { CALL_SET = 1, CALL_STEP = 2, CALL_GET = 3, CALL_NOT_FINITE = 4 };

static int fail(Failure *failure, int64_t entry, int64_t call, int64_t batch, int64_t status) {
    failure->entry = entry, failure->call = call, failure->batch = batch, failure->status = status;
    return 1;
}

static int in_effect(const Rule *r, int64_t k) {
    if (k < r->k0 || k >= r->k1) return 0;
    return r->action != ACT_INTERMITTENT || (double)((k - r->k0) % r->m) < r->on;
}

/* x transformed by the target's events in effect at tick k, in file order (events.py: _compose). */
static double compose(const Events *e, const Target *g, int64_t k, double x) {
    for (int64_t j = g->first; j < g->first + g->n; j++) {
        const Link *l = &e->links[j];
        const Rule *r = &e->rules[l->rule];
        if (!in_effect(r, k)) continue;
        if (r->action == ACT_VALUE || r->action == ACT_INTERMITTENT) x = r->value;
        else if (r->action == ACT_OFFSET) x = x + r->value + r->rate * ((double)(k - r->k0) * r->h);
        else if (r->action == ACT_SCALE) x = x * r->value;
        else {
            if (!e->has_held[l->held]) e->held[l->held] = x, e->has_held[l->held] = 1;
            x = e->held[l->held];
        }
    }
    return x;
}

static int set_inputs(Unit *u, const double *values, const Events *events, int64_t k) {
    for (int64_t i = 0; i < u->n_inputs; i++) u->inputs[i] = values[u->sources[i]];
    for (int64_t i = 0; i < u->n_in_targets; i++) {
        const Target *g = &u->in_targets[i];
        u->inputs[g->where] = compose(events, g, k, u->inputs[g->where]);
    }
    return u->set_real(u->instance, u->input_refs, (size_t)u->n_inputs, u->inputs);
}

/* After the unit's step from tick k: write its targeted outputs' values at tick k + 1 from their own
 * values (every base step: a held output's offset is not applied twice). */
static void override_outputs(Unit *u, double *values, const Events *events, int64_t k) {
    for (int64_t i = 0; i < u->n_out_targets; i++) {
        const Target *g = &u->out_targets[i];
        values[g->where] = compose(events, g, k + 1, events->raw[g->raw]);
    }
}

/* Read the outputs, batch by batch, and keep the own values of those events act on; 0, or 1 with
 * *failure (entry: the entry being done). */
static int get_outputs(Unit *u, const double *values, const Events *events, int64_t entry, Failure *failure) {
    for (int64_t b = 0; b < u->n_gets; b++) {
        Batch *g = &u->gets[b];
        int status = g->get(u->instance, g->refs, (size_t)g->n, g->positions ? g->buffer : u->outputs);
        if (status > 1) return fail(failure, entry, CALL_GET, b, status);
        if (!g->positions) continue;
        for (int64_t i = 0; i < g->n; i++)
            u->outputs[g->positions[i]] = g->integer ? (double)((const int *)g->buffer)[i] : ((const double *)g->buffer)[i];
    }
    for (int64_t i = 0; i < u->n_connected; i++)
        if (!isfinite(u->outputs[i])) return fail(failure, entry, CALL_NOT_FINITE, 0, 0);
    for (int64_t i = 0; i < u->n_out_targets; i++) events->raw[u->out_targets[i].raw] = values[u->out_targets[i].where];
    return 0;
}

/* Each event's flag at tick k: 1 in effect, else 0. */
static void set_flags(const Events *e, double *values, int64_t k) {
    for (int64_t i = 0; i < e->n_rules; i++) values[e->flags[i]] = in_effect(&e->rules[i], k) ? 1.0 : 0.0;
}

/* Base step k at time t: the entries of the table, in its order, each if due; events may be NULL (none);
 * returns 0, or 1 with *failure. */
int plumecosim_step(Unit *units, const Entry *entries, int64_t n_entries, double *values, int64_t k, double t,
                    const Events *events, Failure *failure) {
    int status;
    for (int64_t i = 0; i < n_entries; i++) {
        const Entry *e = &entries[i];
        if ((k + e->offset) % e->modulus) continue;
        Unit *u = &units[e->unit];
        switch (e->operation) {
        case OP_SET_INPUTS:
            if ((status = set_inputs(u, values, events, k)) > 1) return fail(failure, i, CALL_SET, 0, status);
            break;
        case OP_DO_STEP:
            if ((status = u->do_step(u->instance, t, u->h, 1)) > 1) return fail(failure, i, CALL_STEP, 0, status);
            break;
        case OP_GET_OUTPUTS:
            if (get_outputs(u, values, events, i, failure)) return 1;
            break;
        case OP_OVERRIDE_OUTPUTS:
            override_outputs(u, values, events, k);
            break;
        }
    }
    if (events) set_flags(events, values, k + 1);
    return 0;
}

/*
 * Compiled stepping core of the co-simulation master (see cosim/core.py, docs/ARCHITECTURE.md).
 *
 * Runs the master's fixed call plan for many base steps per call: per step n the ops of
 * schedule phase n % period (batched fmi2SetXXX, fmi2DoStep, batched fmi2GetXXX with output
 * overrides, connection copies U[dst] = fac*Y[src] + off, input overrides), then one row of
 * each recorder every `every` steps of its own. The arrays (exchange vectors, value references, recorder
 * buffers) belong to Python (numpy); the FMI functions are the ones fmpy loaded, so the
 * instances are shared with the Python path. Every FMI status is checked.
 *
 * A slave's sampled reads (variables only recorders every > 1 steps need) are made after its
 * other reads at the steps such a recorder samples, and for every slave at each hand-back
 * (so Python always sees current values); the values recorded are those of a read after
 * every step, bit for bit.
 *
 * Hand-back (core_run returns): the end step, a failed call (slave, function id, status),
 * a full recorder buffer (any of them), or a nonzero *stop flag (checked after every step).
 *
 * Floating point: compiled with -ffp-contract=off so that fac*y + off is rounded twice, as
 * numpy does (bit-identical trajectories with the Python path); time t = t0 + (double)n*h as
 * Python's `t0 + n * h`.
 *
 * No Python.h: plain C99, loaded with ctypes.PyDLL (the GIL stays held, which makes
 * pythonfmu's per-call PyGILState_Ensure/Release a counter update).
 */
#include <stddef.h>
#include <stdint.h>

typedef int (*core_rw_fn)(void *component, const unsigned int *vr, size_t n, void *values);
typedef int (*core_step_fn)(void *component, double t, double h, int no_set_prior);

enum { KIND_REAL = 0, KIND_INT = 1 }; /* INT: fmi2Integer and fmi2Boolean (both C int) */
enum { OP_SET = 1, OP_STEP = 2, OP_GET = 3, OP_COPY = 4, OP_UFORCE = 5 };
enum { DONE = 0, FAILED = 1, RECORDER_FULL = 2, STOPPED = 3 };
enum { STATUS_WARNING = 1 };

typedef struct { /* one batched fmi2Set/GetXXX */
    core_rw_fn fn;
    const unsigned int *vr;
    int64_t n;
    void *values;
    int32_t function; /* id of the FMI function name (Python table), for error reports */
    int32_t pad;
} core_call;

typedef struct { /* an output override: Y[kind][index] = value after every read */
    void *base;
    int64_t index;
    double value;
    int32_t kind;
    int32_t pad;
} core_force;

typedef struct {
    void *component;
    core_step_fn do_step;
    double step_size;
    const core_call *set;
    int64_t n_set;
    const core_call *get;
    int64_t n_get;
    const core_force *forces;
    int64_t n_forces;
    const core_call *sampled; /* reads needed only where a recorder every > 1 steps samples */
    int64_t n_sampled;
} core_slave;

typedef struct { /* connections of one base type: U[dst] = fac*Y[src] + off */
    const void *y;
    void *u;
    const int64_t *src;
    const int64_t *dst;
    const double *fac;
    const double *off;
    int64_t n;
    int32_t kind;
    int32_t identity;
} core_copy;

typedef struct { /* input overrides of one base type: U[index] = values */
    void *u;
    const int64_t *index;
    const void *values;
    int64_t n;
    int32_t kind;
    int32_t pad;
} core_uforce;

typedef struct {
    int32_t op;
    int32_t arg;
} core_op;

typedef struct { /* one recorded column: data[row, column] = Y[kind][index] */
    const void *y;
    int64_t index;
    int64_t column;
    int32_t kind;
    int32_t pad;
} core_item;

typedef struct {
    double *time;
    double *data;
    int64_t capacity; /* rows allocated */
    int64_t columns;
    int64_t rows;      /* rows written (updated) */
    int64_t every;
    int64_t last_step; /* step of the last row written (updated) */
    const core_item *items;
    int64_t n_items;
} core_recorder;

typedef struct {
    double t0;
    double h;
    const core_slave *slaves;
    int64_t n_slaves;
    const core_op *ops;
    const int64_t *phase_start; /* ops of phase p: [phase_start[p], phase_start[p+1]) */
    int64_t period;
    const core_copy *copies;
    const int64_t *copy_start; /* copies of group g: [copy_start[g], copy_start[g+1]) */
    const core_uforce *uforces;
    int64_t n_uforces;
    core_recorder *recorders; /* n_recorders of them (none: nothing recorded) */
    int64_t n_recorders;
    double *last_time;       /* per slave: communication point of its last fmi2DoStep */
    volatile int32_t *stop;  /* nonzero: return after the current step */
} core_plan;

typedef struct {
    int64_t steps; /* base steps completed: the next step to take */
    int64_t reason;
    int64_t slave;
    int64_t function;
    int64_t status;
} core_outcome;

#define EXPORT __attribute__((visibility("default")))

static int call_all(const core_call *calls, int64_t n, void *component, int32_t *failed) {
    for (int64_t k = 0; k < n; k++) {
        int st = calls[k].fn(component, calls[k].vr, (size_t)calls[k].n, calls[k].values);
        if (st > STATUS_WARNING) {
            *failed = calls[k].function;
            return st;
        }
    }
    return 0;
}

static void apply_forces(const core_force *f, int64_t n) {
    for (int64_t k = 0; k < n; k++) {
        if (f[k].kind == KIND_REAL)
            ((double *)f[k].base)[f[k].index] = f[k].value;
        else
            ((int32_t *)f[k].base)[f[k].index] = (int32_t)f[k].value;
    }
}

static void copy_links(const core_copy *c) {
    const int64_t *src = c->src, *dst = c->dst;
    if (c->kind == KIND_REAL) {
        const double *y = (const double *)c->y;
        double *u = (double *)c->u;
        if (c->identity) {
            for (int64_t k = 0; k < c->n; k++) u[dst[k]] = y[src[k]];
        } else {
            for (int64_t k = 0; k < c->n; k++) u[dst[k]] = y[src[k]] * c->fac[k] + c->off[k];
        }
    } else {
        const int32_t *y = (const int32_t *)c->y;
        int32_t *u = (int32_t *)c->u;
        if (c->identity) {
            for (int64_t k = 0; k < c->n; k++) u[dst[k]] = y[src[k]];
        } else {
            for (int64_t k = 0; k < c->n; k++)
                u[dst[k]] = (int32_t)((double)y[src[k]] * c->fac[k] + c->off[k]);
        }
    }
}

static void apply_uforces(const core_uforce *f, int64_t n) {
    for (int64_t g = 0; g < n; g++) {
        if (f[g].kind == KIND_REAL) {
            double *u = (double *)f[g].u;
            const double *v = (const double *)f[g].values;
            for (int64_t k = 0; k < f[g].n; k++) u[f[g].index[k]] = v[k];
        } else {
            int32_t *u = (int32_t *)f[g].u;
            const int32_t *v = (const int32_t *)f[g].values;
            for (int64_t k = 0; k < f[g].n; k++) u[f[g].index[k]] = v[k];
        }
    }
}

static void record_row(core_recorder *r, int64_t step, double time) {
    double *row = r->data + r->rows * r->columns;
    for (int64_t k = 0; k < r->n_items; k++) {
        const core_item *it = &r->items[k];
        row[it->column] = it->kind == KIND_REAL ? ((const double *)it->y)[it->index]
                                                : (double)((const int32_t *)it->y)[it->index];
    }
    r->time[r->rows] = time;
    r->rows += 1;
    r->last_step = step;
}

/* Step n_start .. n_end-1 (or until a hand-back reason); fills *out. Returns out->reason. */
/* Whether a recorder sampling every > 1 steps records after step n (sampled reads due). */
static int sampled_due(const core_plan *p, int64_t n) {
    for (int64_t k = 0; k < p->n_recorders; k++) {
        const core_recorder *rec = &p->recorders[k];
        if (rec->every > 1 && (n + 1) % rec->every == 0) return 1;
    }
    return 0;
}

/* Every slave's sampled reads (at a hand-back); nonzero status on failure. */
static int read_sampled(const core_plan *p, core_outcome *out) {
    for (int64_t i = 0; i < p->n_slaves; i++) {
        const core_slave *s = &p->slaves[i];
        int32_t function = -1;
        if (!s->n_sampled) continue;
        int st = call_all(s->sampled, s->n_sampled, s->component, &function);
        if (st) {
            out->reason = FAILED;
            out->slave = i;
            out->function = function;
            out->status = st;
            return st;
        }
        if (s->n_forces) apply_forces(s->forces, s->n_forces);
    }
    return 0;
}

static int recorder_full(const core_plan *p, int64_t n) {
    for (int64_t k = 0; k < p->n_recorders; k++) {
        const core_recorder *rec = &p->recorders[k];
        if ((n + 1) % rec->every == 0 && rec->rows >= rec->capacity) return 1;
    }
    return 0;
}

EXPORT int64_t core_run(const core_plan *p, int64_t n_start, int64_t n_end, core_outcome *out) {
    int64_t n = n_start;
    out->slave = -1;
    out->function = -1;
    out->status = 0;
    for (; n < n_end; n++) {
        if (p->n_recorders && recorder_full(p, n)) {
            out->reason = RECORDER_FULL;
            break;
        }
        double t = p->t0 + (double)n * p->h;
        const core_op *op = p->ops + p->phase_start[n % p->period];
        const core_op *op_end = p->ops + p->phase_start[n % p->period + 1];
        int due = p->n_recorders && sampled_due(p, n);
        for (; op < op_end; op++) {
            const core_slave *s = op->op <= OP_GET ? &p->slaves[op->arg] : NULL;
            int st = 0;
            int32_t function = -1;
            switch (op->op) {
            case OP_SET:
                st = call_all(s->set, s->n_set, s->component, &function);
                break;
            case OP_STEP:
                p->last_time[op->arg] = t;
                st = s->do_step(s->component, t, s->step_size, 1);
                if (st == STATUS_WARNING) st = 0;
                function = -2; /* fmi2DoStep: the Python side tells Discard/terminated apart */
                break;
            case OP_GET:
                st = call_all(s->get, s->n_get, s->component, &function);
                if (!st && due && s->n_sampled)
                    st = call_all(s->sampled, s->n_sampled, s->component, &function);
                if (!st && s->n_forces) apply_forces(s->forces, s->n_forces);
                break;
            case OP_COPY:
                for (int64_t g = p->copy_start[op->arg]; g < p->copy_start[op->arg + 1]; g++)
                    copy_links(&p->copies[g]);
                break;
            case OP_UFORCE:
                apply_uforces(p->uforces, p->n_uforces);
                break;
            default:
                break;
            }
            if (st) {
                out->steps = n;
                out->reason = FAILED;
                out->slave = op->arg;
                out->function = function;
                out->status = st;
                return FAILED;
            }
        }
        for (int64_t k = 0; k < p->n_recorders; k++) {
            core_recorder *rec = &p->recorders[k];
            if ((n + 1) % rec->every == 0) record_row(rec, n + 1, p->t0 + (double)(n + 1) * p->h);
        }
        if (p->stop && *p->stop) {
            n++;
            out->reason = STOPPED;
            out->steps = n;
            if (read_sampled(p, out)) out->steps = n; /* the steps are done; the read failed */
            return out->reason;
        }
    }
    if (n >= n_end) out->reason = DONE;
    out->steps = n;
    read_sampled(p, out);
    return out->reason;
}

/* The bare FMI-call floor: the plan's set/step/get calls for steps n_start..n_end-1, with no
 * copies, overrides, recording or status checks (benchmarks only). */
EXPORT void core_floor(const core_plan *p, int64_t n_start, int64_t n_end) {
    for (int64_t n = n_start; n < n_end; n++) {
        double t = p->t0 + (double)n * p->h;
        const core_op *op = p->ops + p->phase_start[n % p->period];
        const core_op *op_end = p->ops + p->phase_start[n % p->period + 1];
        for (; op < op_end; op++) {
            if (op->op > OP_GET) continue;
            const core_slave *s = &p->slaves[op->arg];
            if (op->op == OP_SET) {
                for (int64_t k = 0; k < s->n_set; k++)
                    s->set[k].fn(s->component, s->set[k].vr, (size_t)s->set[k].n, s->set[k].values);
            } else if (op->op == OP_STEP) {
                s->do_step(s->component, t, s->step_size, 1);
            } else if (op->op == OP_GET) {
                for (int64_t k = 0; k < s->n_get; k++)
                    s->get[k].fn(s->component, s->get[k].vr, (size_t)s->get[k].n, s->get[k].values);
            }
        }
    }
}

/* Layout check: the Python side compares these sizes with its ctypes mirrors. */
EXPORT int64_t core_layout(int64_t which) {
    switch (which) {
    case 0: return (int64_t)sizeof(core_call);
    case 1: return (int64_t)sizeof(core_force);
    case 2: return (int64_t)sizeof(core_slave);
    case 3: return (int64_t)sizeof(core_copy);
    case 4: return (int64_t)sizeof(core_uforce);
    case 5: return (int64_t)sizeof(core_op);
    case 6: return (int64_t)sizeof(core_item);
    case 7: return (int64_t)sizeof(core_recorder);
    case 8: return (int64_t)sizeof(core_plan);
    case 9: return (int64_t)sizeof(core_outcome);
    default: return -1;
    }
}

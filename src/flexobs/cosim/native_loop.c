/*
 * flexobs.cosim native engine: the master's tick loop in C (see native.py).
 *
 * Python (fmpy and flexobs.cosim.master) loads, instantiates, parameterises, initialises and
 * frees the FMUs and builds the plan of one run (flexobs.cosim.plan; native.py mirrors it in
 * the structs below): the FMI function pointers of every instance, the value-reference and
 * value buffers of every batched get/set (the very ctypes arrays the Python loop uses), the
 * copies along the connections, the recorders into preallocated numpy arrays.  This file only
 * runs ticks [k0, k1) of that plan, in exactly the Python loop's order:
 *
 *   FMI 3 with input clocks, per FMU:   [k > 0: fmi3EnterEventMode] -> fmi3SetClock
 *   all FMUs, in schedule order:        copies into the inputs, then fmi*Set* / fmi*Get*
 *   extra gets for recording, then the recorders
 *   FMI 3 with input clocks, per FMU:   fmi3UpdateDiscreteStates (repeated while it asks)
 *                                       -> fmi3EnterStepMode
 *   every FMI 3 FMU:                    fmi3DoStep(t_k, Ts)
 *   every FMI 2 FMU:                    fmi2DoStep(t_k, Ts)
 *
 * with t_k = (double)k * Ts (never accumulated).  A status worse than Warning (or a request to
 * terminate, an early return, too many event iterations) stops the loop; the tick, the FMU, the
 * call and the status go back to Python, which raises the same FMUError as its own loop.
 *
 * Compiled with flexobs.toolchain.COMPILE_FLAGS: -std=c99 -O2 -Wall -Wextra -Werror
 * -ffp-contract=off (no fused multiply-add in the affine connections, so that factor * x +
 * offset rounds like Python's).
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime, for the optional profile */

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#if defined(__GNUC__)
#define NL_EXPORT __attribute__((visibility("default")))
#else
#define NL_EXPORT
#endif

/* element types of value buffers, override samples and record arrays (native.py: _F64 ...) */
enum {
    NL_F64 = 0,
    NL_F32 = 1,
    NL_I8 = 2,
    NL_U8 = 3,
    NL_I16 = 4,
    NL_U16 = 5,
    NL_I32 = 6,
    NL_U32 = 7,
    NL_I64 = 8,
    NL_U64 = 9,
    NL_BOOL = 10 /* C bool (fmi3Boolean, numpy bool) */
};

/* the calls, for error reports (native.py: _ENTER_EVENT_MODE ...) */
enum {
    NL_ENTER_EVENT_MODE = 1,
    NL_SET_CLOCK = 2,
    NL_TRANSFER = 3, /* an exchange get/set: NlError.op is its index */
    NL_RECORD_GET = 4, /* a get for recording: NlError.op is its index */
    NL_UPDATE_DISCRETE_STATES = 5,
    NL_ENTER_STEP_MODE = 6,
    NL_DO_STEP3 = 7,
    NL_DO_STEP2 = 8
};

/* why the loop stopped (native.py: _STATUS ...); the field order of every struct below is
 * mirrored by the ctypes Structures in native.py */
enum {
    NL_STATUS = 1,            /* the call returned NlError.status > Warning */
    NL_TERMINATE = 2,         /* terminateSimulation was set */
    NL_EARLY_RETURN = 3,      /* fmi3DoStep returned early although earlyReturnAllowed = false */
    NL_EVENT_ITERATIONS = 4,  /* discreteStatesNeedUpdate after max_event_iterations calls */
    NL_BAD_PLAN = 5           /* an unknown type code: a bug in native.py */
};

typedef void (*nl_fn)(void);

typedef struct {
    int32_t version; /* 2 or 3 */
    int32_t clocked; /* FMI 3 in Event Mode use: enterEventMode/setClock/update/enterStepMode */
    void *instance;
    nl_fn enter_event_mode, set_clock, update_discrete_states, enter_step_mode, do_step;
    const fmi3ValueReference *clock_vrs;
    size_t n_clocks;
    const fmi3Clock *clock_values;
    /* flags written by the FMU: the Python instance's own ctypes objects */
    fmi3Boolean *need_update, *terminate_requested, *nominals_changed, *values_changed,
        *next_event_defined, *event_handling_needed, *early_return;
    fmi3Float64 *next_event_time, *last_successful_time;
    /* the slower input clocks (interval m * Ts, m > 1), the slowest first: each activated on
     * its own, with clock_values[0] (true), at the ticks k = j * m, before clock_vrs */
    int32_t n_slow;
    const int64_t *slow_periods;
    const fmi3ValueReference *slow_vrs;
    /* multi-rate: a doStep of `step` = period * Ts at the ticks k = j * period, k <= last_start;
     * the FMU's transfers run at those ticks only */
    int64_t period;
    int64_t last_start;
    double step;
} NlFmu;

typedef struct {
    int32_t api; /* which fmi*Get* / fmi*Set* function (see transfer()) */
    int32_t set; /* 0: fmi*Get*, 1: fmi*Set* */
    int32_t fmu; /* index into NlPlan.fmus */
    nl_fn fn;
    void *instance;
    const uint32_t *vrs;
    size_t n;
    void *values;
    int32_t first_copy; /* copies[first_copy : first_copy + n_copies] run before the call */
    int32_t n_copies;
    int32_t watch_code; /* the call's code in isolation.CALLS */
} NlTransfer;

typedef struct {
    void *dst; /* the element to write */
    const void *src; /* the element to read, or the first override sample */
    int32_t dst_type, src_type;
    int32_t src_is_samples; /* src[k]: an input_override */
    int32_t affine;         /* dst = src * factor + offset */
    double factor, offset;
} NlCopy;

typedef struct {
    void *out;       /* numpy array, element k written at tick k */
    const void *src; /* the element to read */
    int32_t out_type, src_type;
} NlRecord;

typedef struct {
    double ts;
    double t0; /* start time: t_k = t0 + k * Ts */
    int32_t max_event_iterations;
    int32_t n_fmus;
    NlFmu *fmus;
    int32_t n_exchange;
    NlTransfer *exchange;
    int32_t n_record_gets;
    NlTransfer *record_gets;
    NlCopy *copies;
    int32_t n_records;
    NlRecord *records;
    double *profile; /* NULL, or 2 n_fmus + 2 accumulators: [0, n_fmus) ns inside each FMU's
                        calls, [n_fmus, 2 n_fmus) their number, [2 n_fmus] ns of the whole run,
                        [2 n_fmus + 1] ns of one empty timed call (the timer's own cost) */
    /* NULL, or [tick, fmu, call code] kept current before every FMI call (an isolated run's
     * shared memory: the parent reads it when the child crashed or hung) */
    volatile int64_t *watch;
    int64_t watch_codes[9]; /* code of each NL_ call (NL_ENTER_EVENT_MODE ... NL_DO_STEP2) */
} NlPlan;

typedef struct {
    int64_t tick;
    int32_t fmu;
    int32_t call;
    int32_t op;
    int32_t status;
    int32_t reason;
} NlError;

/* ------------------------------------------------------------------------------- values */

static int is_float(int32_t t) { return t == NL_F64 || t == NL_F32; }

static size_t type_size(int32_t t) {
    switch (t) {
    case NL_F64: case NL_I64: case NL_U64: return 8;
    case NL_F32: case NL_I32: case NL_U32: return 4;
    case NL_I16: case NL_U16: return 2;
    default: return 1;
    }
}

static double read_float(int32_t t, const void *p) {
    return t == NL_F64 ? *(const double *)p : (double)*(const float *)p;
}

/* integer value of an integer or bool element (uint64 beyond INT64_MAX wraps, see native.py) */
static int64_t read_int(int32_t t, const void *p) {
    switch (t) {
    case NL_I8: return *(const int8_t *)p;
    case NL_U8: return *(const uint8_t *)p;
    case NL_I16: return *(const int16_t *)p;
    case NL_U16: return *(const uint16_t *)p;
    case NL_I32: return *(const int32_t *)p;
    case NL_U32: return *(const uint32_t *)p;
    case NL_I64: return *(const int64_t *)p;
    case NL_U64: return (int64_t) * (const uint64_t *)p;
    default: return *(const bool *)p ? 1 : 0;
    }
}

static void write_float(int32_t t, void *p, double v) {
    if (t == NL_F64)
        *(double *)p = v;
    else
        *(float *)p = (float)v;
}

static void write_int(int32_t t, void *p, int64_t v) {
    switch (t) {
    case NL_I8: *(int8_t *)p = (int8_t)v; break;
    case NL_U8: *(uint8_t *)p = (uint8_t)v; break;
    case NL_I16: *(int16_t *)p = (int16_t)v; break;
    case NL_U16: *(uint16_t *)p = (uint16_t)v; break;
    case NL_I32: *(int32_t *)p = (int32_t)v; break;
    case NL_U32: *(uint32_t *)p = (uint32_t)v; break;
    case NL_I64: *(int64_t *)p = v; break;
    case NL_U64: *(uint64_t *)p = (uint64_t)v; break;
    default: *(bool *)p = v != 0; break;
    }
}

/* dst := src as Python converts it: to float from anything; to int/bool from int/bool
 * (native.py refuses float -> int, as Python's ctypes does) */
static void convert(int32_t dt, void *dst, int32_t st, const void *src) {
    if (dt == st) {
        memcpy(dst, src, type_size(dt));
    } else if (dt == NL_BOOL && is_float(st)) {
        *(bool *)dst = read_float(st, src) != 0.0; /* Python's truth value; NaN is true */
    } else if (is_float(dt)) {
        write_float(dt, dst, is_float(st) ? read_float(st, src) : (double)read_int(st, src));
    } else {
        write_int(dt, dst, read_int(st, src));
    }
}

static void run_copy(const NlCopy *c, int64_t k) {
    const void *src = c->src;
    if (c->src_is_samples) src = (const char *)src + (size_t)k * type_size(c->src_type);
    if (c->affine) {
        const double x = is_float(c->src_type) ? read_float(c->src_type, src)
                                               : (double)read_int(c->src_type, src);
        const double y = x * c->factor + c->offset;
        if (c->dst_type == NL_BOOL)
            *(bool *)c->dst = y != 0.0;
        else
            write_float(c->dst_type, c->dst, y);
    } else {
        convert(c->dst_type, c->dst, c->src_type, src);
    }
}

/* ------------------------------------------------------------------------------ get/set */

/* the get/set function kind of a transfer (native.py: _API): FMI 3 by element type, FMI 2 by
 * its three C types */
enum { NL_FMI2_REAL = 100, NL_FMI2_INTEGER = 101, NL_FMI2_BOOLEAN = 102 };

#define XFER3(code, Name, CType)                                                              \
    case code:                                                                                \
        return t->set ? (int)((fmi3Set##Name##TYPE *)t->fn)(t->instance, t->vrs, t->n,       \
                                                           (const CType *)t->values, t->n)    \
                      : (int)((fmi3Get##Name##TYPE *)t->fn)(t->instance, t->vrs, t->n,       \
                                                           (CType *)t->values, t->n);

#define XFER2(code, Name, CType)                                                              \
    case code:                                                                                \
        return t->set ? (int)((fmi2Set##Name##TYPE *)t->fn)(                                  \
                            t->instance, (const fmi2ValueReference *)t->vrs, t->n,           \
                            (const CType *)t->values)                                         \
                      : (int)((fmi2Get##Name##TYPE *)t->fn)(                                  \
                            t->instance, (const fmi2ValueReference *)t->vrs, t->n,           \
                            (CType *)t->values);

/* the FMI status of the call, or -1 for a kind the plan should never contain */
static int transfer(const NlTransfer *t) {
    switch (t->api) {
        XFER3(NL_F64, Float64, fmi3Float64)
        XFER3(NL_F32, Float32, fmi3Float32)
        XFER3(NL_I8, Int8, fmi3Int8)
        XFER3(NL_U8, UInt8, fmi3UInt8)
        XFER3(NL_I16, Int16, fmi3Int16)
        XFER3(NL_U16, UInt16, fmi3UInt16)
        XFER3(NL_I32, Int32, fmi3Int32)
        XFER3(NL_U32, UInt32, fmi3UInt32)
        XFER3(NL_I64, Int64, fmi3Int64)
        XFER3(NL_U64, UInt64, fmi3UInt64)
        XFER3(NL_BOOL, Boolean, fmi3Boolean)
        XFER2(NL_FMI2_REAL, Real, fmi2Real)
        XFER2(NL_FMI2_INTEGER, Integer, fmi2Integer)
        XFER2(NL_FMI2_BOOLEAN, Boolean, fmi2Boolean)
    default: return -1;
    }
}

/* ---------------------------------------------------------------------------------- run */

static int fail(NlError *e, int64_t k, int32_t fmu, int32_t call, int32_t op, int status,
                int32_t reason) {
    e->tick = k;
    e->fmu = fmu;
    e->call = call;
    e->op = op;
    e->status = status;
    e->reason = reason;
    return 1;
}

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

/* st = call, timed into profile[fmu] when profiling */
#define CALL(fmu, call)                                                                       \
    do {                                                                                      \
        if (p->profile) {                                                                     \
            const double t0_ = now_ns();                                                      \
            st = (int)(call);                                                                 \
            p->profile[fmu] += now_ns() - t0_;                                                \
            p->profile[p->n_fmus + (fmu)] += 1.0;                                             \
        } else {                                                                              \
            st = (int)(call);                                                                 \
        }                                                                                     \
    } while (0)

/* note the call about to be made (isolated runs) */
#define WATCH(fmu, code)                                                                      \
    do {                                                                                      \
        if (p->watch) {                                                                       \
            p->watch[1] = (fmu);                                                              \
            p->watch[2] = (code);                                                             \
        }                                                                                     \
    } while (0)

#define FAILED(st) ((st) > (int)fmi3Warning || (st) < 0)
#define STATUS_REASON(st) ((st) < 0 ? NL_BAD_PLAN : NL_STATUS)

/* fmi3EnterEventMode or fmi3EnterStepMode (call), of every clocked FMU in order.  Both take
 * the instance alone.  Returns 0, or 1 with *err filled in. */
static int enter_mode(const NlPlan *p, int64_t k, int32_t call, NlError *err) {
    int32_t i;
    int st;
    for (i = 0; i < p->n_fmus; i++) {
        const NlFmu *f = &p->fmus[i];
        const nl_fn fn = call == NL_ENTER_EVENT_MODE ? f->enter_event_mode : f->enter_step_mode;
        if (!f->clocked) continue;
        WATCH(i, p->watch_codes[call]);
        CALL(i, ((fmi3EnterEventModeTYPE *)fn)(f->instance));
        if (FAILED(st)) return fail(err, k, i, call, -1, st, NL_STATUS);
    }
    return 0;
}

/* Runs ticks k0 <= k < k1.  Returns 0, or 1 with *err filled in. */
NL_EXPORT int flexobs_native_run(const NlPlan *p, int64_t k0, int64_t k1, NlError *err) {
    const double ts = p->ts;
    int32_t i, j;
    int64_t k;
    int st;
    double start = 0.0;
    if (p->profile) {
        /* the cost of an empty timed call, to be taken off every timed call */
        enum { CAL = 2000 };
        double best = 1e300;
        int rep, c;
        for (rep = 0; rep < 5; rep++) {
            double sum = 0.0;
            for (c = 0; c < CAL; c++) {
                const double a = now_ns();
                sum += now_ns() - a;
            }
            if (sum / CAL < best) best = sum / CAL;
        }
        if (p->profile[2 * p->n_fmus + 1] == 0.0 || best < p->profile[2 * p->n_fmus + 1])
            p->profile[2 * p->n_fmus + 1] = best;
        start = now_ns();
    }
    for (k = k0; k < k1; k++) {
        const double t = p->t0 + (double)k * ts; /* t_k = t0 + k * Ts, never accumulated */
        if (p->watch) p->watch[0] = k;
        if (k && enter_mode(p, k, NL_ENTER_EVENT_MODE, err)) return 1;
        for (i = 0; i < p->n_fmus; i++) {
            const NlFmu *f = &p->fmus[i];
            int32_t c;
            for (c = 0; c < f->n_slow; c++) {
                if (k % f->slow_periods[c] != 0) continue;
                WATCH(i, p->watch_codes[NL_SET_CLOCK]);
                CALL(i, ((fmi3SetClockTYPE *)f->set_clock)(f->instance, &f->slow_vrs[c], 1,
                                                            f->clock_values));
                if (FAILED(st)) return fail(err, k, i, NL_SET_CLOCK, -1, st, NL_STATUS);
            }
        }
        for (i = 0; i < p->n_fmus; i++) {
            const NlFmu *f = &p->fmus[i];
            if (!f->clocked) continue;
            WATCH(i, p->watch_codes[NL_SET_CLOCK]);
            CALL(i, ((fmi3SetClockTYPE *)f->set_clock)(f->instance, f->clock_vrs, f->n_clocks,
                                                        f->clock_values));
            if (FAILED(st)) return fail(err, k, i, NL_SET_CLOCK, -1, st, NL_STATUS);
        }
        for (j = 0; j < p->n_exchange; j++) {
            const NlTransfer *tr = &p->exchange[j];
            const int64_t m = p->fmus[tr->fmu].period;
            int32_t c;
            if (m > 1 && k % m) continue; /* a slower FMU: set and read at its steps only */
            for (c = 0; c < tr->n_copies; c++) run_copy(&p->copies[tr->first_copy + c], k);
            WATCH(tr->fmu, tr->watch_code);
            CALL(tr->fmu, transfer(tr));
            if (FAILED(st)) return fail(err, k, tr->fmu, NL_TRANSFER, j, st, STATUS_REASON(st));
        }
        for (j = 0; j < p->n_record_gets; j++) {
            const NlTransfer *tr = &p->record_gets[j];
            const int64_t m = p->fmus[tr->fmu].period;
            if (m > 1 && k % m) continue;
            WATCH(tr->fmu, tr->watch_code);
            CALL(tr->fmu, transfer(tr));
            if (FAILED(st))
                return fail(err, k, tr->fmu, NL_RECORD_GET, j, st, STATUS_REASON(st));
        }
        for (j = 0; j < p->n_records; j++) {
            const NlRecord *r = &p->records[j];
            convert(r->out_type, (char *)r->out + (size_t)k * type_size(r->out_type), r->src_type,
                    r->src);
        }
        for (i = 0; i < p->n_fmus; i++) {
            const NlFmu *f = &p->fmus[i];
            int32_t it;
            if (!f->clocked) continue;
            for (it = 0;; it++) {
                if (it == p->max_event_iterations)
                    return fail(err, k, i, NL_UPDATE_DISCRETE_STATES, -1, 0,
                                NL_EVENT_ITERATIONS);
                WATCH(i, p->watch_codes[NL_UPDATE_DISCRETE_STATES]);
                CALL(i, ((fmi3UpdateDiscreteStatesTYPE *)f->update_discrete_states)(
                            f->instance, f->need_update, f->terminate_requested,
                            f->nominals_changed, f->values_changed, f->next_event_defined,
                            f->next_event_time));
                if (FAILED(st))
                    return fail(err, k, i, NL_UPDATE_DISCRETE_STATES, -1, st, NL_STATUS);
                if (*f->terminate_requested)
                    return fail(err, k, i, NL_UPDATE_DISCRETE_STATES, -1, st, NL_TERMINATE);
                if (!*f->need_update) break;
            }
        }
        if (enter_mode(p, k, NL_ENTER_STEP_MODE, err)) return 1;
        for (i = 0; i < p->n_fmus; i++) {
            const NlFmu *f = &p->fmus[i];
            if (f->version != 3) continue;
            if (f->period > 1 && (k % f->period || k > f->last_start)) continue;
            WATCH(i, p->watch_codes[NL_DO_STEP3]);
            CALL(i, ((fmi3DoStepTYPE *)f->do_step)(f->instance, t, f->step, fmi3True,
                                                    f->event_handling_needed,
                                                    f->terminate_requested, f->early_return,
                                                    f->last_successful_time));
            if (FAILED(st)) return fail(err, k, i, NL_DO_STEP3, -1, st, NL_STATUS);
            if (*f->terminate_requested)
                return fail(err, k, i, NL_DO_STEP3, -1, st, NL_TERMINATE);
            if (*f->early_return) return fail(err, k, i, NL_DO_STEP3, -1, st, NL_EARLY_RETURN);
        }
        for (i = 0; i < p->n_fmus; i++) {
            const NlFmu *f = &p->fmus[i];
            if (f->version != 2) continue;
            if (f->period > 1 && (k % f->period || k > f->last_start)) continue;
            WATCH(i, p->watch_codes[NL_DO_STEP2]);
            CALL(i, ((fmi2DoStepTYPE *)f->do_step)(f->instance, t, f->step, fmi2True));
            if (FAILED(st)) return fail(err, k, i, NL_DO_STEP2, -1, st, NL_STATUS);
        }
    }
    if (p->profile) p->profile[2 * p->n_fmus] += now_ns() - start;
    return 0;
}

/* The struct sizes, so that native.py can check its ctypes mirror against this file. */
NL_EXPORT size_t flexobs_native_sizeof(int what) {
    switch (what) {
    case 0: return sizeof(NlPlan);
    case 1: return sizeof(NlFmu);
    case 2: return sizeof(NlTransfer);
    case 3: return sizeof(NlCopy);
    case 4: return sizeof(NlRecord);
    case 5: return sizeof(NlError);
    default: return 0;
    }
}

/*
 * flexobs FMU framework -- the FMI-version independent core (see fmu_core.h).
 *
 * No global mutable state but the registry of live instances: everything else lives in the
 * FmuInstance, so any number of instances can run in one process, in any threads.  The core uses
 * no libm function (the source-FMU build of an importer may not link libm); isfinite is a macro.
 */
#include "fmu_core.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <math.h> /* isfinite (a macro, no libm call) */

#if defined(_WIN32)
#ifndef WIN32_LEAN_AND_MEAN
#define WIN32_LEAN_AND_MEAN
#endif
#ifndef NOMINMAX
#define NOMINMAX
#endif
#include <windows.h> /* SRWLOCK: kernel32, Vista and later */
#else
#include <pthread.h> /* in libc on glibc 2.34+, macOS; older glibc has the mutex calls in libc too */
#endif

#define STATE_MAGIC 0x534F5846u /* "FXOS" */
#define STATE_FORMAT 1u
#define STATE_HEADER_SIZE 24u

/* ---------------------------------------------------------------------------------------------
 * small helpers
 * -------------------------------------------------------------------------------------------*/

static double abs_d(double x) { return x < 0.0 ? -x : x; }

/* Nearest integer; callers guarantee |x| < 2^62. */
static int64_t round_i64(double x) { return (int64_t)(x < 0.0 ? x - 0.5 : x + 0.5); }

static int64_t floor_div(int64_t a, int64_t b) {
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) q--;
    return q;
}

/* Tolerance for comparing communication points with the FMU's grid k*Ts + s*h: relative to the
 * time (a master that accumulates floats drifts in proportion to t), never more than h/4 so that
 * neighbouring grid points stay distinct. */
static double time_tol(double t) {
    double a = abs_d(t);
    double tol;
    if (a < MODEL_TS) a = MODEL_TS;
    tol = 1e-9 * a;
    if (tol > 0.25 * MODEL_H) tol = 0.25 * MODEL_H;
    return tol;
}

static bool same_time(double a, double b) { return abs_d(a - b) <= time_tol(b); }

static double time_of_pos(int64_t pos) {
    const int64_t k = floor_div(pos, MODEL_SUBSTEPS);
    const int64_t s = pos - k * MODEL_SUBSTEPS;
    return (double)k * MODEL_TS + (double)s * MODEL_H;
}

static int64_t pos_now(const FmuInstance *I) {
    return I->s.tick * MODEL_SUBSTEPS + I->s.substep;
}

/* the time of the FMU's grid position (CS: its time; ME: the start of the current segment) */
static double grid_time(const FmuInstance *I) {
    return (double)I->s.tick * MODEL_TS + (double)I->s.substep * MODEL_H;
}

double fmu_time(const FmuInstance *I) {
#if defined(MODEL_NX)
    return I->s.me_time; /* Model Exchange: the time the importer set */
#else
    return grid_time(I);
#endif
}

static FmuTime now_of(const FmuInstance *I) {
    FmuTime t;
    t.tick = I->s.tick;
    t.substep = I->s.substep;
    t.time = fmu_time(I);
    return t;
}

static uint32_t token_hash(void) {
    const char *p = MODEL_TOKEN;
    uint32_t h = 2166136261u;
    while (*p) {
        h ^= (uint8_t)*p++;
        h *= 16777619u;
    }
    return h;
}

static void *field_of(FmuInstance *I, const FmuVariable *v) {
    return (char *)&I->s.model + v->offset;
}

static const FmuVariable *lookup(uint32_t vr) {
    if (vr < MODEL_VR_FIRST || vr - MODEL_VR_FIRST >= MODEL_NUM_VARIABLES) return NULL;
    return &fmu_variables[vr - MODEL_VR_FIRST];
}

static const char *type_name(int type) {
    switch (type) {
    case FMU_FLOAT64: return "Float64";
    case FMU_INT32: return "Int32";
    case FMU_BOOLEAN: return "Boolean";
    default: return "?";
    }
}

static const char *causality_name(int causality) {
    switch (causality) {
    case FMU_PARAMETER: return "parameter";
    case FMU_INPUT: return "input";
    case FMU_OUTPUT: return "output";
    case FMU_LOCAL: return "local variable";
    default: return "?";
    }
}

/* ---------------------------------------------------------------------------------------------
 * messages and logging
 * -------------------------------------------------------------------------------------------*/

const char *fmu_msgf(FmuMsg *msg, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg->text, sizeof msg->text, fmt, ap);
    va_end(ap);
    return msg->text;
}

static void vlog(FmuInstance *I, FmuStatus status, const char *category, const char *fmt,
                 va_list ap) {
    if (!I->emit) return;
    vsnprintf(I->logbuf, sizeof I->logbuf, fmt, ap);
    I->emit(I, status, category, I->logbuf);
}

FmuStatus fmu_fail(FmuInstance *I, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(I, FMU_ERROR, "logStatusError", fmt, ap);
    va_end(ap);
    /* FMI 3: any Error moves the instance to Terminated; FMI 2: to the error state.  From there
     * only getters, reset, free and fmi*SetFMUState (to resume from a saved state) are allowed. */
    I->s.mode = I->error_mode;
    return FMU_ERROR;
}

void fmu_log_debug(FmuInstance *I, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(I, FMU_OK, "logEvents", fmt, ap);
    va_end(ap);
}

FmuStatus fmu_set_debug_logging(FmuInstance *I, const char *fn, bool on, size_t n,
                                const char *const categories[]) {
    bool events = (n == 0);
    size_t i;
    if (n > 0 && !categories) return fmu_fail(I, "%s: categories is NULL", fn);
    for (i = 0; i < n; i++) {
        const char *c = categories[i];
        if (!c) return fmu_fail(I, "%s: category %zu is NULL", fn, i);
        if (strcmp(c, "logEvents") == 0) {
            events = true;
        } else if (strcmp(c, "logStatusError") != 0) {
            return fmu_fail(I, "%s: unknown log category '%s' (known: logEvents, logStatusError)",
                            fn, c);
        }
    }
    I->logging_on = on;
    I->log_events = events;
    return FMU_OK;
}

/* ---------------------------------------------------------------------------------------------
 * state machine
 * -------------------------------------------------------------------------------------------*/

const char *fmu_mode_name(const FmuInstance *I, int mode) {
    switch (mode) {
    case FMU_INSTANTIATED: return "Instantiated";
    case FMU_INIT: return "Initialization Mode";
    case FMU_EVENT: return "Event Mode";
#if defined(MODEL_NX)
    case FMU_STEP: return "Continuous-Time Mode";
#else
    case FMU_STEP: return I->fmi_version == 2 ? "Step Complete" : "Step Mode";
#endif
    case FMU_TERMINATED: return "Terminated";
    case FMU_ERROR_STATE: return "Error";
    default: return "unknown";
    }
}

bool fmu_allowed(FmuInstance *I, const char *fn, int modes) {
    char allowed[200];
    size_t used = 0;
    int bit;
    if (I->s.mode & modes) return true;
    allowed[0] = '\0';
    for (bit = 1; bit <= FMU_ERROR_STATE; bit <<= 1) {
        const char *name;
        if (!(modes & bit)) continue;
        if (I->fmi_version == 3 && bit == FMU_ERROR_STATE) continue;
#if !defined(MODEL_NX) /* FMI 2 Model Exchange has an Event Mode, Co-Simulation has none */
        if (I->fmi_version == 2 && bit == FMU_EVENT) continue;
#endif
        name = fmu_mode_name(I, bit);
        if (used + strlen(name) + 3 >= sizeof allowed) break;
        used += (size_t)snprintf(allowed + used, sizeof allowed - used, "%s%s",
                                 used ? ", " : "", name);
    }
    fmu_fail(I, "%s called in state %s (allowed in: %s)", fn, fmu_mode_name(I, I->s.mode),
             used ? allowed : "none");
    return false;
}

FmuStatus fmu_unsupported(FmuInstance *I, const char *fn) {
    return fmu_fail(I, "%s is not supported by this FMU (%s)", fn, MODEL_NAME);
}

FmuStatus fmu_no_variables_of_type(FmuInstance *I, const char *fn, const char *tname,
                                   const uint32_t vr[], size_t nvr) {
    if (nvr == 0) return FMU_OK;
    if (!vr) return fmu_fail(I, "%s: valueReferences is NULL", fn);
    return fmu_fail(I, "%s: value reference %u is not a %s variable (this FMU has none)", fn,
                    (unsigned)vr[0], tname);
}

/* ---------------------------------------------------------------------------------------------
 * the registry of live instances
 *
 * So that a call on a freed handle (or on one that never was an instance) is refused without
 * reading its memory.  Writers, fmu_create and fmu_destroy, hold a lock.  The lookup in every
 * entry point takes none: it compares the slots of one bucket (a cache line) with relaxed
 * atomic loads.  That suffices: an instance's slot is written before its handle is returned and
 * stays until it is freed, and an importer hands a handle to another thread only through some
 * synchronization of its own (FMI: one instance, one thread at a time).  A lookup racing with
 * the free of the same instance in another thread is the importer's bug and not caught.  Nor is
 * a stale handle whose address the allocator has given to a new instance.  More than
 * FMU_REG_SLOTS live instances in one bucket spill into a list searched under the lock.  The
 * lookup, fmu_instance, is inline in fmu_core.h.
 * -------------------------------------------------------------------------------------------*/

#if defined(_WIN32)
static SRWLOCK reg_lock = SRWLOCK_INIT;
static void reg_acquire(void) { AcquireSRWLockExclusive(&reg_lock); }
static void reg_release(void) { ReleaseSRWLockExclusive(&reg_lock); }
#else
static pthread_mutex_t reg_lock = PTHREAD_MUTEX_INITIALIZER;
static void reg_acquire(void) { pthread_mutex_lock(&reg_lock); }
static void reg_release(void) { pthread_mutex_unlock(&reg_lock); }
#endif

FmuInstance *fmu_reg_slots[FMU_REG_BUCKETS][FMU_REG_SLOTS];
size_t fmu_reg_spilled;
static FmuInstance **reg_spill; /* realloc'ed from the C runtime: it outlives every instance */
static size_t reg_spill_cap;

FmuInstance *fmu_reg_find_spilled(const void *handle) {
    bool found = false;
    size_t i;
    reg_acquire();
    for (i = 0; i < fmu_reg_spilled && !found; i++) found = reg_spill[i] == handle;
    reg_release();
    return found ? (FmuInstance *)handle : NULL;
}

static bool reg_add(FmuInstance *I) {
    FmuInstance **b = fmu_reg_bucket(I);
    bool ok = true;
    size_t i;
    reg_acquire();
    i = 0;
    while (i < FMU_REG_SLOTS && b[i]) i++;
    if (i < FMU_REG_SLOTS) {
        FMU_STORE_RELAXED(FmuInstance *, b[i], I);
    } else {
        if (fmu_reg_spilled == reg_spill_cap) {
            const size_t cap = reg_spill_cap ? 2 * reg_spill_cap : 16;
            FmuInstance **grown = (FmuInstance **)realloc(reg_spill, cap * sizeof *grown);
            if (grown) {
                reg_spill = grown;
                reg_spill_cap = cap;
            }
        }
        ok = fmu_reg_spilled < reg_spill_cap;
        if (ok) {
            reg_spill[fmu_reg_spilled] = I;
            FMU_STORE_RELAXED(size_t, fmu_reg_spilled, fmu_reg_spilled + 1);
        }
    }
    reg_release();
    return ok;
}

/* Removes a live handle; false if it was not registered (freed already, or never made). */
static bool reg_remove(const void *handle) {
    FmuInstance **b = fmu_reg_bucket(handle);
    bool found = false;
    size_t i;
    reg_acquire();
    for (i = 0; i < FMU_REG_SLOTS && !found; i++) {
        if (b[i] == handle) {
            FMU_STORE_RELAXED(FmuInstance *, b[i], NULL);
            found = true;
        }
    }
    for (i = 0; i < fmu_reg_spilled && !found; i++) {
        if (reg_spill[i] == handle) {
            reg_spill[i] = reg_spill[fmu_reg_spilled - 1];
            FMU_STORE_RELAXED(size_t, fmu_reg_spilled, fmu_reg_spilled - 1);
            found = true;
        }
    }
    reg_release();
    return found;
}

/* ---------------------------------------------------------------------------------------------
 * creation, reset, initialization
 * -------------------------------------------------------------------------------------------*/

static void reset_state(FmuInstance *I) {
    memset(&I->s, 0, sizeof I->s);
    fmu_set_start_values(&I->s.model);
    I->s.mode = FMU_INSTANTIATED;
    I->s.tick_done = -1;
#if defined(MODEL_SCHEDULE_TICKS)
    I->s.schedule_done = -1;
#endif
    I->s.outputs_dirty = 1;
}

static bool blank(const char *s) {
    for (; *s; s++) {
        if (*s != ' ' && *s != '\t' && *s != '\n' && *s != '\r') return false;
    }
    return true;
}

FmuInstance *fmu_create(const char *fn, const char *name, const char *token, int fmi_version,
                        FmuEmit emit, FmuGenericFunction logger, void *env, bool logging_on,
                        FmuAlloc alloc, FmuDealloc dealloc) {
    FmuInstance probe; /* only to log before an instance exists */
    FmuInstance *I;
    size_t len;
    if (!alloc) alloc = calloc;
    if (!dealloc) dealloc = free;
    memset(&probe, 0, sizeof probe);
    probe.fmi_version = fmi_version;
    probe.error_mode = fmi_version == 3 ? FMU_TERMINATED : FMU_ERROR_STATE;
    probe.emit = emit;
    probe.importer_logger = logger;
    probe.importer_env = env;
    probe.name = (char *)(name ? name : "?");
    if (!name || blank(name)) {
        fmu_fail(&probe, "%s: instanceName must be a non-empty string", fn);
        return NULL;
    }
    if (!token || strcmp(token, MODEL_TOKEN) != 0) {
        fmu_fail(&probe,
                 "%s: instantiation token '%s' does not match this binary's '%s' "
                 "(modelDescription.xml and binary come from different builds)",
                 fn, token ? token : "(null)", MODEL_TOKEN);
        return NULL;
    }
    I = (FmuInstance *)alloc(1, sizeof *I);
    len = strlen(name);
    if (I) {
        memset(I, 0, sizeof *I);
        I->name = (char *)alloc(len + 1, 1);
    }
    if (!I || !I->name) {
        if (I) dealloc(I);
        fmu_fail(&probe, "%s: out of memory", fn);
        return NULL;
    }
    memcpy(I->name, name, len + 1);
    I->fmi_version = fmi_version;
    I->error_mode = probe.error_mode;
    I->emit = emit;
    I->importer_logger = logger;
    I->importer_env = env;
    I->logging_on = logging_on;
    I->log_events = true;
    I->alloc = alloc;
    I->dealloc = dealloc;
    reset_state(I);
    if (!reg_add(I)) {
        dealloc(I->name);
        dealloc(I);
        fmu_fail(&probe, "%s: out of memory", fn);
        return NULL;
    }
    fmu_debug(I, "%s: instance of %s (FMI %d) created", fn, MODEL_NAME, fmi_version);
    return I;
}

void fmu_destroy(void *handle) {
    FmuInstance *I = (FmuInstance *)handle;
    FmuDealloc dealloc;
    if (!handle || !reg_remove(handle)) return; /* never read a freed instance */
    dealloc = I->dealloc;
    dealloc(I->name);
    dealloc(I);
}

FmuStatus fmu_reset(FmuInstance *I) {
    reset_state(I);
    fmu_debug(I, "reset to Instantiated with start values");
    return FMU_OK;
}

FmuStatus fmu_setup_experiment(FmuInstance *I, const char *fn, double start, bool stop_defined,
                               double stop) {
    int64_t k0;
    if (!isfinite(start) || abs_d(start / MODEL_TS) > 1e15)
        return fmu_fail(I, "%s: startTime %.17g is not a usable finite time", fn, start);
    k0 = round_i64(start / MODEL_TS);
    if (!same_time(start, (double)k0 * MODEL_TS))
        return fmu_fail(I, "%s: startTime %.17g is not a multiple of the sample time Ts = %.17g",
                        fn, start, MODEL_TS);
    if (stop_defined && (!isfinite(stop) || stop < start))
        return fmu_fail(I, "%s: stopTime %.17g is before startTime %.17g", fn, stop, start);
    I->s.start_tick = k0;
    I->s.tick = k0;
    I->s.substep = 0;
    I->s.tick_done = k0 - 1;
#if defined(MODEL_SCHEDULE_TICKS)
    I->s.schedule_done = k0 - 1;
#endif
    I->s.stop_defined = stop_defined ? 1 : 0;
    I->s.stop_time = stop_defined ? stop : 0.0;
    return FMU_OK;
}

FmuStatus fmu_enter_initialization(FmuInstance *I, const char *fn) {
    I->s.mode = FMU_INIT;
    I->s.initialized = 0;
    I->s.outputs_dirty = 1;
    fmu_debug(I, "%s: Initialization Mode at t = %.17g", fn, fmu_time(I));
    return FMU_OK;
}

static FmuStatus ensure_initialized(FmuInstance *I, const char *fn) {
    const char *why;
    if (I->s.initialized) return FMU_OK;
    I->msg.text[0] = '\0';
    why = model_validate(&I->s.model, &I->msg);
    if (why) return fmu_fail(I, "%s: invalid parameters: %s", fn, why);
    model_initialize(&I->s.model);
    I->s.initialized = 1;
    I->s.outputs_dirty = 1;
    return FMU_OK;
}

/* Recomputes outputs if an input, a parameter or the state changed since the last time. */
static FmuStatus update_outputs(FmuInstance *I, const char *fn) {
    FmuTime now;
    size_t i;
    if (!I->s.outputs_dirty) return FMU_OK;
    now = now_of(I);
#if defined(MODEL_NX)
    /* Model Exchange: the sampled outputs change at a tick only (before its update, or in
       Initialization Mode); in between, the continuous ones follow the state */
    if (I->s.substep == 0 && I->s.tick_done < I->s.tick) model_outputs(&I->s.model, &now);
    model_me_outputs(&I->s.model, &now);
#else
    model_outputs(&I->s.model, &now);
#endif
    for (i = 0; i < MODEL_NUM_CALCULATED_F64; i++) {
        const FmuVariable *v = &fmu_variables[fmu_calculated_f64[i]];
        const double x = *(const double *)field_of(I, v);
        if (!isfinite(x))
            return fmu_fail(I, "%s: the model computed %s = %g at t = %.17g (tick %lld): not finite",
                            fn, v->name, x, now.time, (long long)now.tick);
    }
    I->s.outputs_dirty = 0;
    return FMU_OK;
}

FmuStatus fmu_exit_initialization(FmuInstance *I, const char *fn) {
    FmuStatus st;
    I->s.initialized = 0; /* always validate and initialize with the final parameters */
    st = ensure_initialized(I, fn);
    if (st != FMU_OK) return st;
    I->s.tick = I->s.start_tick;
    I->s.substep = 0;
    I->s.tick_done = I->s.start_tick - 1;
    I->s.clock_active = 0;
#if defined(MODEL_SCHEDULE_TICKS)
    I->s.schedule_done = I->s.start_tick - 1;
    I->s.schedule_active = 0;
#endif
    st = update_outputs(I, fn);
    if (st != FMU_OK) return st;
    /* FMI 3 CS with eventModeUsed: Event Mode (FMI 3.0 Sec. 4.2), where the clocked flavour
     * handles the tick at startTime first; otherwise Step Mode (FMI 2: stepComplete). */
    I->s.mode = I->fmi_version == 3 && I->event_mode_used ? FMU_EVENT : FMU_STEP;
    fmu_debug(I, "%s: initialized, now in %s", fn, fmu_mode_name(I, I->s.mode));
    return FMU_OK;
}

FmuStatus fmu_terminate(FmuInstance *I, const char *fn) {
    I->s.mode = FMU_TERMINATED;
    fmu_debug(I, "%s: terminated at t = %.17g", fn, fmu_time(I));
    return FMU_OK;
}

/* ---------------------------------------------------------------------------------------------
 * variable access
 * -------------------------------------------------------------------------------------------*/

static FmuStatus bad_reference(FmuInstance *I, const char *fn, uint32_t vr) {
    if (I->clocks && vr == MODEL_VR_TICK)
        return fmu_fail(I, "%s: value reference %u is the clock 'tick': use fmi3GetClock or "
                           "fmi3SetClock", fn, (unsigned)vr);
#if defined(MODEL_SCHEDULE_TICKS)
    if (I->clocks && vr == MODEL_VR_SCHEDULE)
        return fmu_fail(I, "%s: value reference %u is the clock 'schedule': use fmi3GetClock or "
                           "fmi3SetClock", fn, (unsigned)vr);
#endif
    return fmu_fail(I, "%s: unknown value reference %u", fn, (unsigned)vr);
}

static bool is_calculated(const FmuVariable *v) {
    return v->causality == FMU_OUTPUT || v->causality == FMU_LOCAL;
}

static FmuStatus clocked_access(FmuInstance *I, const char *fn, const FmuVariable *v,
                                bool setting) {
    const int mode = I->s.mode;
    bool active;
    if (!v->clocked || !I->clocks) return FMU_OK; /* FMI 2, FMI 3 fixed step: no clocks */
    active = I->s.clock_active != 0;
#if defined(MODEL_SCHEDULE_TICKS)
    /* the inputs are clocked by both clocks (the schedule reads them), the outputs by tick */
    if (v->causality == FMU_INPUT && I->s.schedule_active) active = true;
#endif
    if (mode & (FMU_EVENT | FMU_STEP)) {
        if (!active)
            return fmu_fail(I,
                            "%s: '%s' is clocked by 'tick' and can only be %s while the clock is "
                            "active (in Event Mode between fmi3SetClock and "
                            "fmi3UpdateDiscreteStates); now in %s with the clock inactive",
                            fn, v->name, setting ? "set" : "read", fmu_mode_name(I, mode));
    } else if (mode == FMU_INSTANTIATED && is_calculated(v)) {
        /* FMI 3.0 Sec. 2.2: Initialization Mode may read clocked variables "irrespective of
           Clock activation status" (they are computed from the initial state); before it
           there is no model to compute them from */
        return fmu_fail(I, "%s: clocked %s '%s' has no value before Initialization Mode", fn,
                        causality_name(v->causality), v->name);
    }
    return FMU_OK;
}

FmuStatus fmu_get(FmuInstance *I, const char *fn, FmuType type, const uint32_t vr[], size_t nvr,
                  void *values, size_t nvalues) {
    bool need_outputs = false;
    size_t i;
    FmuStatus st;
    if (nvr == 0) return FMU_OK;
    if (!vr || !values) return fmu_fail(I, "%s: NULL valueReferences or values", fn);
    if (nvalues != nvr)
        return fmu_fail(I, "%s: nValues = %zu differs from nValueReferences = %zu (all variables "
                           "are scalars)", fn, nvalues, nvr);
    for (i = 0; i < nvr; i++) {
        const FmuVariable *v;
        if (I->fmi_version == 3 && vr[i] == MODEL_VR_TIME) {
            if (type != FMU_FLOAT64)
                return fmu_fail(I, "%s: value reference %u is 'time', a Float64", fn,
                                (unsigned)vr[i]);
            continue;
        }
        v = lookup(vr[i]);
        if (!v) return bad_reference(I, fn, vr[i]);
        if (v->type != type)
            return fmu_fail(I, "%s: '%s' (vr %u) is %s, not %s", fn, v->name, (unsigned)vr[i],
                            type_name(v->type), type_name(type));
        st = clocked_access(I, fn, v, false);
        if (st != FMU_OK) return st;
        if (is_calculated(v)) need_outputs = true;
    }
    if (need_outputs && (I->s.mode & (FMU_INIT | FMU_EVENT | FMU_STEP))) {
        if (I->s.mode == FMU_INIT) {
            st = ensure_initialized(I, fn);
            if (st != FMU_OK) return st;
        }
        st = update_outputs(I, fn);
        if (st != FMU_OK) return st;
    }
    for (i = 0; i < nvr; i++) {
        const FmuVariable *v;
        const void *p;
        if (I->fmi_version == 3 && vr[i] == MODEL_VR_TIME) {
            ((double *)values)[i] = fmu_time(I);
            continue;
        }
        v = lookup(vr[i]);
        p = field_of(I, v);
        switch (type) {
        case FMU_FLOAT64: ((double *)values)[i] = *(const double *)p; break;
        case FMU_INT32:
            if (I->fmi_version == 3) ((int32_t *)values)[i] = *(const int32_t *)p;
            else ((int *)values)[i] = (int)*(const int32_t *)p;
            break;
        case FMU_BOOLEAN:
            if (I->fmi_version == 3) ((bool *)values)[i] = *(const bool *)p;
            else ((int *)values)[i] = *(const bool *)p ? 1 : 0;
            break;
        }
    }
    return FMU_OK;
}

static double numeric_value(const FmuInstance *I, FmuType type, const void *values, size_t i) {
    switch (type) {
    case FMU_FLOAT64: return ((const double *)values)[i];
    case FMU_INT32:
        return I->fmi_version == 3 ? (double)((const int32_t *)values)[i]
                                   : (double)((const int *)values)[i];
    case FMU_BOOLEAN:
    default:
        if (I->fmi_version == 3) return ((const bool *)values)[i] ? 1.0 : 0.0;
        return ((const int *)values)[i] ? 1.0 : 0.0;
    }
}

/* What a set demands of a value of v (a restored state of each parameter and input, too):
 * finite and within the declared min and max.  NULL if it passes, else the reason. */
static const char *check_value(FmuInstance *I, const FmuVariable *v, double x) {
    if (!isfinite(x))
        return fmu_msgf(&I->msg, "value %g for '%s' (vr %u) is not finite", x, v->name,
                        (unsigned)v->vr);
    if (v->has_min && x < v->min)
        return fmu_msgf(&I->msg, "value %.17g for '%s' is below its minimum %.17g", x, v->name,
                        v->min);
    if (v->has_max && x > v->max)
        return fmu_msgf(&I->msg, "value %.17g for '%s' is above its maximum %.17g", x, v->name,
                        v->max);
    return NULL;
}

static void store_value(const FmuInstance *I, FmuType type, void *p, const void *values, size_t i) {
    switch (type) {
    case FMU_FLOAT64: *(double *)p = ((const double *)values)[i]; break;
    case FMU_INT32:
        *(int32_t *)p = I->fmi_version == 3 ? ((const int32_t *)values)[i]
                                            : (int32_t)((const int *)values)[i];
        break;
    case FMU_BOOLEAN:
        *(bool *)p = I->fmi_version == 3 ? ((const bool *)values)[i]
                                         : ((const int *)values)[i] != 0;
        break;
    }
}

FmuStatus fmu_set(FmuInstance *I, const char *fn, FmuType type, const uint32_t vr[], size_t nvr,
                  const void *values, size_t nvalues) {
    const int mode = I->s.mode;
    const bool running = (mode & (FMU_EVENT | FMU_STEP)) != 0;
    bool tunable_running = false;
    bool any_parameter = false;
    ModelData *target;
    const char *why;
    size_t i;
    FmuStatus st;
    if (nvr == 0) return FMU_OK;
    if (!vr || !values) return fmu_fail(I, "%s: NULL valueReferences or values", fn);
    if (nvalues != nvr)
        return fmu_fail(I, "%s: nValues = %zu differs from nValueReferences = %zu (all variables "
                           "are scalars)", fn, nvalues, nvr);
    /* 1. check everything; take nothing if anything is refused */
    for (i = 0; i < nvr; i++) {
        const FmuVariable *v;
        if (I->fmi_version == 3 && vr[i] == MODEL_VR_TIME)
            return fmu_fail(I, "%s: 'time' (vr %u) is the independent variable and cannot be set",
                            fn, (unsigned)vr[i]);
        v = lookup(vr[i]);
        if (!v) return bad_reference(I, fn, vr[i]);
        if (v->type != type)
            return fmu_fail(I, "%s: '%s' (vr %u) is %s, not %s", fn, v->name, (unsigned)vr[i],
                            type_name(v->type), type_name(type));
        switch (v->causality) {
        case FMU_OUTPUT:
        case FMU_LOCAL:
            return fmu_fail(I, "%s: '%s' (vr %u) is an %s and cannot be set", fn, v->name,
                            (unsigned)vr[i], causality_name(v->causality));
        case FMU_PARAMETER:
            any_parameter = true;
            if (v->variability == FMU_FIXED && !(mode & (FMU_INSTANTIATED | FMU_INIT)))
                return fmu_fail(I,
                                "%s: '%s' is a fixed parameter; it can only be set before "
                                "fmi%dExitInitializationMode (now in %s)",
                                fn, v->name, I->fmi_version, fmu_mode_name(I, mode));
            if (running) tunable_running = true;
            break;
        default: /* input */
            st = clocked_access(I, fn, v, true);
            if (st != FMU_OK) return st;
            break;
        }
        why = check_value(I, v, numeric_value(I, type, values, i));
        if (why) return fmu_fail(I, "%s: %s; value not taken", fn, why);
    }
    /* 2. a tunable parameter changed while running: let the model accept or refuse the new set */
    target = &I->s.model;
    if (tunable_running) {
        target = (ModelData *)I->alloc(1, sizeof *target);
        if (!target) return fmu_fail(I, "%s: out of memory", fn);
        memcpy(target, &I->s.model, sizeof *target);
    }
    for (i = 0; i < nvr; i++) {
        const FmuVariable *v = lookup(vr[i]);
        store_value(I, type, (char *)target + v->offset, values, i);
    }
    if (tunable_running) {
        I->msg.text[0] = '\0';
        why = model_validate(target, &I->msg);
        if (why) {
            st = fmu_fail(I, "%s: parameter change refused: %s; values not taken", fn, why);
            I->dealloc(target);
            return st;
        }
        memcpy(&I->s.model, target, sizeof *target);
        I->dealloc(target);
    }
    if (any_parameter && !running) I->s.initialized = 0;
    if (mode == FMU_INIT) I->s.initialized = 0; /* model_initialize may read inputs too */
    I->s.outputs_dirty = 1;
    return FMU_OK;
}

/* ---------------------------------------------------------------------------------------------
 * time advance: ticks and sub-steps
 * -------------------------------------------------------------------------------------------*/

#if defined(MODEL_SCHEDULE_TICKS)
/* The clocked update `schedule` at the current tick (see model_schedule).  It does not mark the
 * outputs dirty: they are the tick's, read before the update, and the schedule must not change
 * them. */
static FmuStatus run_schedule(FmuInstance *I, const char *fn) {
    const FmuTime now = now_of(I);
    const char *why;
    I->msg.text[0] = '\0';
    why = model_schedule(&I->s.model, &now, &I->msg);
    if (why)
        return fmu_fail(I, "%s: schedule at tick %lld (t = %.17g) failed: %s", fn,
                        (long long)now.tick, now.time, why);
    I->s.schedule_done = I->s.tick;
    fmu_debug(I, "%s: schedule at tick %lld handled (t = %.17g)", fn, (long long)now.tick,
              now.time);
    return FMU_OK;
}
#endif

static FmuStatus run_tick(FmuInstance *I, const char *fn) {
    FmuTime now;
    const char *why;
    FmuStatus st = update_outputs(I, fn); /* outputs at t_k from the inputs set at t_k */
    if (st != FMU_OK) return st;
#if defined(MODEL_SCHEDULE_TICKS)
    /* without clocks the schedule runs inside every MODEL_SCHEDULE_TICKS-th tick, first */
    if (!I->clocks && I->s.tick % MODEL_SCHEDULE_TICKS == 0 && I->s.schedule_done < I->s.tick) {
        st = run_schedule(I, fn);
        if (st != FMU_OK) return st;
    }
#endif
    now = now_of(I);
    I->msg.text[0] = '\0';
    why = model_tick(&I->s.model, &now, &I->msg);
    I->s.outputs_dirty = 1;
    if (why)
        return fmu_fail(I, "%s: discrete update at tick %lld (t = %.17g) failed: %s", fn,
                        (long long)now.tick, now.time, why);
    I->s.tick_done = I->s.tick;
    fmu_debug(I, "%s: tick %lld handled (t = %.17g)", fn, (long long)now.tick, now.time);
    return FMU_OK;
}

static FmuStatus run_substeps(FmuInstance *I, const char *fn, int64_t n) {
    int64_t i;
    for (i = 0; i < n; i++) {
        const FmuTime now = now_of(I);
        const char *why;
        I->msg.text[0] = '\0';
        why = model_continuous_step(&I->s.model, &now, MODEL_H, &I->msg);
        I->s.outputs_dirty = 1;
        if (why)
            return fmu_fail(I, "%s: continuous step from t = %.17g failed: %s", fn, now.time, why);
        if (++I->s.substep == MODEL_SUBSTEPS) {
            I->s.substep = 0;
            I->s.tick++;
        }
    }
    return FMU_OK;
}

static FmuStatus check_step_args(FmuInstance *I, const char *fn, double t, double h) {
    const double now = fmu_time(I);
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return fmu_fail(I, "%s: currentCommunicationPoint %.17g and communicationStepSize %.17g "
                           "must be finite, the step size > 0", fn, t, h);
    if (!same_time(t, now))
        return fmu_fail(I, "%s: currentCommunicationPoint %.17g differs from the FMU's time "
                           "%.17g (tick %lld, sub-step %d)",
                        fn, t, now, (long long)I->s.tick, (int)I->s.substep);
    if (I->s.stop_defined && t + h > I->s.stop_time + time_tol(I->s.stop_time))
        return fmu_fail(I, "%s: a step to t = %.17g goes past stopTime %.17g", fn, t + h,
                        I->s.stop_time);
    return FMU_OK;
}

FmuStatus fmu_do_step(FmuInstance *I, const char *fn, double t, double h) {
    const double now = fmu_time(I);
    double end, q;
    int64_t target, n;
    FmuStatus st = check_step_args(I, fn, t, h);
    if (st != FMU_OK) return st;
    end = t + h;
    q = end / MODEL_H;
    if (abs_d(q) > 1e15) return fmu_fail(I, "%s: t + h = %.17g is out of range", fn, end);
    target = round_i64(q);
    n = target - pos_now(I);
    if (n < 1 || !same_time(end, time_of_pos(target)))
        return fmu_fail(I, "%s: communicationStepSize %.17g is not a positive multiple of the "
                           "internal step h = Ts/%d = %.17g",
                        fn, h, (int)MODEL_SUBSTEPS, MODEL_H);
    if (I->s.substep == 0 && I->s.tick_done < I->s.tick)
        return fmu_fail(I,
                        "%s: the tick at t = %.17g (k = %lld) has not been handled: "
                        "fmi3EnterEventMode, fmi3SetClock(tick), set the inputs, "
                        "fmi3UpdateDiscreteStates and fmi3EnterStepMode come first",
                        fn, now, (long long)I->s.tick);
    if (I->s.substep + n > MODEL_SUBSTEPS)
        return fmu_fail(I, "%s: a step from t = %.17g to %.17g crosses the tick at t = %.17g, "
                           "which must be handled in Event Mode first",
                        fn, now, end, (double)(I->s.tick + 1) * MODEL_TS);
    return run_substeps(I, fn, n);
}

/* the ticks one fmi3DoStep of the fixed flavour may run (4000 s simulated, ~15 s of CPU): the
 * call cannot be interrupted, and 1e9 ticks ran 23 minutes (issue 26) */
#define MAX_TICKS_PER_STEP 10000000

/* n whole ticks from t_k, each the discrete update with the inputs set at t_k (held over the
 * step) and the sub-steps to the next tick; refused unless t + h = t_k + n*Ts, 1 <= n <= most. */
static FmuStatus run_ticks(FmuInstance *I, const char *fn, double t, double h, int64_t most) {
    double q;
    int64_t n, i;
    FmuStatus st = check_step_args(I, fn, t, h);
    if (st != FMU_OK) return st;
    if (I->s.substep != 0)
        return fmu_fail(I, "%s: internal error: FMU time is between ticks", fn);
    q = h / MODEL_TS;
    if (most > MAX_TICKS_PER_STEP && q > MAX_TICKS_PER_STEP + 0.5)
        return fmu_fail(I, "%s: communicationStepSize %.17g s is %.3g ticks of Ts = %.17g, more "
                           "than the %d one step may run: make several steps",
                        fn, h, q, MODEL_TS, (int)MAX_TICKS_PER_STEP);
    n = q < 0.5 || q > 1e15 ? 0 : round_i64(q);
    if (n < 1 || n > most || !same_time(t + h, (double)(I->s.tick + n) * MODEL_TS)) {
        if (most == 1)
            return fmu_fail(I, "%s: communicationStepSize %.17g differs from the fixed "
                               "communication step Ts = %.17g "
                               "(canHandleVariableCommunicationStepSize = false)",
                            fn, h, MODEL_TS);
        return fmu_fail(I, "%s: communicationStepSize %.17g is not a whole multiple of the sample "
                           "time Ts = %.17g (this FMU has no clock: a step of n*Ts runs n ticks)",
                        fn, h, MODEL_TS);
    }
    for (i = 0; i < n; i++) {
        st = run_tick(I, fn);
        if (st != FMU_OK) return st;
        st = run_substeps(I, fn, MODEL_SUBSTEPS);
        if (st != FMU_OK) return st;
    }
    return FMU_OK;
}

FmuStatus fmu_do_tick_step(FmuInstance *I, const char *fn, double t, double h) {
    return run_ticks(I, fn, t, h, 1);
}

FmuStatus fmu_do_ticks(FmuInstance *I, const char *fn, double t, double h) {
    return run_ticks(I, fn, t, h, INT64_MAX);
}

/* ---------------------------------------------------------------------------------------------
 * FMI 3 events and the input clock `tick`
 * -------------------------------------------------------------------------------------------*/

FmuStatus fmu_enter_event_mode(FmuInstance *I, const char *fn) {
    I->s.mode = FMU_EVENT;
    fmu_debug(I, "%s: Event Mode at t = %.17g", fn, fmu_time(I));
    return FMU_OK;
}

FmuStatus fmu_check_clock_refs(FmuInstance *I, const char *fn, const uint32_t vr[], size_t nvr) {
    size_t i;
    if (nvr > 0 && !vr) return fmu_fail(I, "%s: valueReferences is NULL", fn);
#if defined(MODEL_NX)
    if (nvr > 0)
        return fmu_fail(I, "%s: value reference %u is not a clock (the Model Exchange FMU has "
                           "none: its sampling is a time event)", fn, (unsigned)vr[0]);
#endif
    if (nvr > 0 && !I->clocks)
        return fmu_fail(I, "%s: value reference %u is not a clock: this flavour of %s has no "
                           "clocks (fixed communication step Ts = %.17g)",
                        fn, (unsigned)vr[0], MODEL_NAME, MODEL_TS);
    for (i = 0; i < nvr; i++) {
#if defined(MODEL_SCHEDULE_TICKS)
        if (vr[i] != MODEL_VR_TICK && vr[i] != MODEL_VR_SCHEDULE)
            return fmu_fail(I, "%s: value reference %u is not a clock (the clocks are 'tick', "
                               "vr %u, and 'schedule', vr %u)", fn, (unsigned)vr[i],
                            (unsigned)MODEL_VR_TICK, (unsigned)MODEL_VR_SCHEDULE);
#else
        if (vr[i] != MODEL_VR_TICK)
            return fmu_fail(I, "%s: value reference %u is not a clock (the only clock is 'tick', "
                               "vr %u)", fn, (unsigned)vr[i], (unsigned)MODEL_VR_TICK);
#endif
    }
    return FMU_OK;
}

uint64_t fmu_clock_ticks(uint32_t vr) {
#if defined(MODEL_SCHEDULE_TICKS)
    if (vr == MODEL_VR_SCHEDULE) return MODEL_SCHEDULE_TICKS;
#endif
    (void)vr;
    return 1;
}

#if defined(MODEL_SCHEDULE_TICKS)
/* fmi3SetClock(schedule): at the ticks k = j * MODEL_SCHEDULE_TICKS, before or with `tick` (the
 * schedule is handled first, so it cannot follow an update of the same instant), once. */
static FmuStatus set_schedule_clock(FmuInstance *I, const char *fn, bool on) {
    if (!on) {
        if (I->s.schedule_active)
            return fmu_fail(I, "%s: deactivating clock 'schedule' before "
                               "fmi3UpdateDiscreteStates is not supported", fn);
        return FMU_OK;
    }
    if (I->s.schedule_active) return FMU_OK;
    if (I->s.substep != 0 || I->s.tick % MODEL_SCHEDULE_TICKS != 0)
        return fmu_fail(I, "%s: clock 'schedule' ticks at multiples of %d Ts = %.17g s only; the "
                           "FMU is at t = %.17g (sub-step %d of tick %lld)",
                        fn, MODEL_SCHEDULE_TICKS, MODEL_SCHEDULE_TICKS * MODEL_TS, fmu_time(I),
                        (int)I->s.substep, (long long)I->s.tick);
    if (I->s.tick_done >= I->s.tick)
        return fmu_fail(I, "%s: the tick at t = %.17g (k = %lld) has already been handled; "
                           "'schedule' comes before or with 'tick' at the same instant",
                        fn, fmu_time(I), (long long)I->s.tick);
    if (I->s.schedule_done >= I->s.tick)
        return fmu_fail(I, "%s: the schedule at t = %.17g (k = %lld) has already been handled",
                        fn, fmu_time(I), (long long)I->s.tick);
    I->s.schedule_active = 1;
    fmu_debug(I, "%s: schedule at tick %lld active", fn, (long long)I->s.tick);
    return FMU_OK;
}
#endif

FmuStatus fmu_set_clocks(FmuInstance *I, const char *fn, const uint32_t vr[], size_t nvr,
                         const bool active[]) {
    size_t i;
    FmuStatus st = fmu_check_clock_refs(I, fn, vr, nvr);
    if (st != FMU_OK) return st;
    if (nvr > 0 && !active) return fmu_fail(I, "%s: values is NULL", fn);
    for (i = 0; i < nvr; i++) {
#if defined(MODEL_SCHEDULE_TICKS)
        if (vr[i] == MODEL_VR_SCHEDULE) {
            st = set_schedule_clock(I, fn, active[i]);
            if (st != FMU_OK) return st;
            continue;
        }
#endif
        if (active[i]) {
            if (I->s.clock_active) continue;
            if (I->s.substep != 0)
                return fmu_fail(I, "%s: clock 'tick' ticks at multiples of Ts = %.17g only; the "
                                   "FMU is at t = %.17g (sub-step %d of tick %lld)",
                                fn, MODEL_TS, fmu_time(I), (int)I->s.substep,
                                (long long)I->s.tick);
            if (I->s.tick_done >= I->s.tick)
                return fmu_fail(I, "%s: the tick at t = %.17g (k = %lld) has already been handled",
                                fn, fmu_time(I), (long long)I->s.tick);
            I->s.clock_active = 1;
            I->s.outputs_dirty = 1;
            fmu_debug(I, "%s: tick %lld active", fn, (long long)I->s.tick);
        } else if (I->s.clock_active) {
            return fmu_fail(I, "%s: deactivating clock 'tick' before fmi3UpdateDiscreteStates is "
                               "not supported (a time-based clock stays active until the update)",
                            fn);
        }
    }
    return FMU_OK;
}

FmuStatus fmu_get_clocks(FmuInstance *I, const char *fn, const uint32_t vr[], size_t nvr,
                         bool active[]) {
    size_t i;
    FmuStatus st = fmu_check_clock_refs(I, fn, vr, nvr);
    if (st != FMU_OK) return st;
    if (nvr > 0 && !active) return fmu_fail(I, "%s: values is NULL", fn);
    for (i = 0; i < nvr; i++) {
#if defined(MODEL_SCHEDULE_TICKS)
        if (vr[i] == MODEL_VR_SCHEDULE) {
            active[i] = I->s.schedule_active != 0;
            continue;
        }
#endif
        active[i] = I->s.clock_active != 0;
    }
    return FMU_OK;
}

FmuStatus fmu_update_discrete_states(FmuInstance *I, const char *fn) {
    FmuStatus st;
#if defined(MODEL_SCHEDULE_TICKS)
    if (I->s.schedule_active) { /* first: `schedule` before `tick` at the same instant */
        st = run_schedule(I, fn);
        I->s.schedule_active = 0;
        if (st != FMU_OK) return st;
    }
#endif
    if (!I->s.clock_active) return FMU_OK; /* an event iteration without our clock */
    st = run_tick(I, fn);
    I->s.clock_active = 0;
    return st;
}

FmuStatus fmu_enter_step_mode(FmuInstance *I, const char *fn) {
    if (I->s.clock_active)
        return fmu_fail(I, "%s: clock 'tick' is still active: call fmi3UpdateDiscreteStates first",
                        fn);
#if defined(MODEL_SCHEDULE_TICKS)
    if (I->s.schedule_active)
        return fmu_fail(I, "%s: clock 'schedule' is still active: call fmi3UpdateDiscreteStates "
                           "first", fn);
#endif
    I->s.mode = FMU_STEP;
    return FMU_OK;
}

/* ---------------------------------------------------------------------------------------------
 * FMU state
 * -------------------------------------------------------------------------------------------*/

FmuStatus fmu_get_state(FmuInstance *I, const char *fn, void **state) {
    FmuState *copy;
    if (!state) return fmu_fail(I, "%s: FMUState is NULL", fn);
    copy = (FmuState *)*state;
    if (!copy) {
        copy = (FmuState *)I->alloc(1, sizeof *copy);
        if (!copy) return fmu_fail(I, "%s: out of memory", fn);
    }
    memcpy(copy, &I->s, sizeof *copy);
    *state = copy;
    return FMU_OK;
}

static bool valid_mode(const FmuInstance *I, int32_t mode) {
    if (I->fmi_version == 3)
        return mode == FMU_INSTANTIATED || mode == FMU_INIT ||
               (mode == FMU_EVENT && I->event_mode_used) || mode == FMU_STEP ||
               mode == FMU_TERMINATED;
#if defined(MODEL_NX)
    if (mode == FMU_EVENT) return true; /* FMI 2 Model Exchange */
#endif
    return mode == FMU_INSTANTIATED || mode == FMU_INIT || mode == FMU_STEP ||
           mode == FMU_TERMINATED || mode == FMU_ERROR_STATE;
}

static bool is_flag(int32_t x) { return x == 0 || x == 1; }

/* Ticks a state may be at: startTime is within 1e15 ticks (fmu_setup_experiment), and the
 * position tick * MODEL_SUBSTEPS + substep must not overflow. */
#define START_TICK_LIMIT INT64_C(1000000000000000)
#define TICK_LIMIT (INT64_MAX / 4 / MODEL_SUBSTEPS)

/* Can the instance continue from state s?  What the framework's own bookkeeping guarantees,
 * the checks of a set on every parameter and input, and, if the model can run from s, the
 * model's checks at exitInitializationMode (model_validate) and of its state
 * (model_validate_state).  NULL if s passes, else the reason (in I->msg). */
static const char *check_state(FmuInstance *I, const FmuState *s) {
    const ModelData *m = &s->model;
    const char *why;
    size_t i;
    if (!valid_mode(I, s->mode))
        return fmu_msgf(&I->msg, "mode %d is not a state of the FMI %d state machine",
                        (int)s->mode, I->fmi_version);
    if (s->substep < 0 || s->substep >= MODEL_SUBSTEPS)
        return fmu_msgf(&I->msg, "sub-step %d is outside 0..%d", (int)s->substep,
                        MODEL_SUBSTEPS - 1);
    if (!is_flag(s->clock_active) || !is_flag(s->outputs_dirty) || !is_flag(s->initialized) ||
        !is_flag(s->stop_defined))
        return fmu_msgf(&I->msg, "a flag (clock active, outputs dirty, initialized, stop "
                                 "defined) is neither 0 nor 1");
    if (s->start_tick < -START_TICK_LIMIT || s->start_tick > START_TICK_LIMIT ||
        s->tick < s->start_tick || s->tick > TICK_LIMIT)
        return fmu_msgf(&I->msg, "tick %lld does not lie in start tick %lld .. %lld",
                        (long long)s->tick, (long long)s->start_tick, (long long)TICK_LIMIT);
    /* a tick is handled once, before the sub-steps after it */
    if (!(s->tick_done == s->tick || s->tick_done == s->tick - 1) ||
        (s->substep > 0 && s->tick_done != s->tick))
        return fmu_msgf(&I->msg, "last handled tick %lld does not fit tick %lld, sub-step %d",
                        (long long)s->tick_done, (long long)s->tick, (int)s->substep);
    if (s->clock_active && (!I->clocks || s->tick_done != s->tick - 1))
        return fmu_msgf(&I->msg, "the clock is active at an already handled tick");
#if defined(MODEL_SCHEDULE_TICKS)
    if (!is_flag(s->schedule_active) || s->schedule_done < s->start_tick - 1 ||
        s->schedule_done > s->tick)
        return fmu_msgf(&I->msg, "schedule flag %d or last schedule %lld does not fit tick %lld",
                        (int)s->schedule_active, (long long)s->schedule_done, (long long)s->tick);
    if (s->schedule_active &&
        (!I->clocks || s->substep != 0 || s->tick % MODEL_SCHEDULE_TICKS != 0 ||
         s->tick_done >= s->tick || s->schedule_done >= s->tick))
        return fmu_msgf(&I->msg, "the clock 'schedule' is active where it cannot be");
#endif
    if (s->stop_defined && !isfinite(s->stop_time))
        return fmu_msgf(&I->msg, "stopTime %g is not finite", s->stop_time);
#if defined(MODEL_NX)
    {
        const double t0 = (double)s->tick * MODEL_TS + (double)s->substep * MODEL_H;
        if (!(isfinite(s->me_time) && s->me_time >= t0 - time_tol(t0)))
            return fmu_msgf(&I->msg, "time %g lies before the last event at %.17g", s->me_time,
                            t0);
    }
#endif
    if ((s->mode & (FMU_EVENT | FMU_STEP)) && !s->initialized)
        return fmu_msgf(&I->msg, "in %s but not initialized", fmu_mode_name(I, s->mode));
    for (i = 0; i < MODEL_NUM_VARIABLES; i++) {
        const FmuVariable *v = &fmu_variables[i];
        const char *p = (const char *)m + v->offset;
        double x;
        if (v->causality != FMU_PARAMETER && v->causality != FMU_INPUT) continue;
        if (v->type == FMU_FLOAT64) {
            memcpy(&x, p, sizeof x);
        } else if (v->type == FMU_INT32) {
            int32_t k;
            memcpy(&k, p, sizeof k);
            x = (double)k;
        } else { /* a bool's byte: anything but 0 or 1 is no bool value at all */
            uint8_t b;
            memcpy(&b, p, 1);
            if (b > 1) return fmu_msgf(&I->msg, "Boolean '%s' holds %u", v->name, (unsigned)b);
            x = b;
        }
        why = check_value(I, v, x);
        if (why) return why;
    }
    /* The model runs only where it is initialized; elsewhere model_initialize runs (after
     * model_validate) before it does, and the model's state is overwritten. */
    if (!s->initialized || !(s->mode & (FMU_INIT | FMU_EVENT | FMU_STEP))) return NULL;
    why = model_validate(m, &I->msg);
    if (why) return why;
    why = model_validate_state(m, &I->msg);
    if (why) return why;
    if (!s->outputs_dirty) { /* what update_outputs guarantees until something changes */
        for (i = 0; i < MODEL_NUM_CALCULATED_F64; i++) {
            const FmuVariable *v = &fmu_variables[fmu_calculated_f64[i]];
            double x;
            memcpy(&x, (const char *)m + v->offset, sizeof x);
            if (!isfinite(x))
                return fmu_msgf(&I->msg, "output '%s' = %g is not finite", v->name, x);
        }
    }
    return NULL;
}

/* A refused state changes none of the instance's data; like every Error, it moves the instance
 * to the error mode (FMI 3 Terminated, FMI 2 error state), from where fmi*SetFMUState with a
 * valid state (or reset) resumes. */
FmuStatus fmu_set_state(FmuInstance *I, const char *fn, const void *state) {
    const char *why;
    if (!state) return fmu_fail(I, "%s: FMUState is NULL", fn);
    I->msg.text[0] = '\0';
    why = check_state(I, (const FmuState *)state);
    if (why) return fmu_fail(I, "%s: state refused, nothing restored: %s", fn, why);
    memcpy(&I->s, state, sizeof I->s);
    fmu_debug(I, "%s: state restored at t = %.17g, %s", fn, fmu_time(I),
              fmu_mode_name(I, I->s.mode));
    return FMU_OK;
}

FmuStatus fmu_free_state(FmuInstance *I, const char *fn, void **state) {
    (void)fn;
    if (state && *state) {
        I->dealloc(*state);
        *state = NULL;
    }
    return FMU_OK;
}

size_t fmu_serialized_size(void) { return STATE_HEADER_SIZE + sizeof(FmuState); }

static void make_header(const FmuInstance *I, uint8_t header[STATE_HEADER_SIZE]) {
    uint32_t words[4];
    uint64_t payload = (uint64_t)sizeof(FmuState);
    words[0] = STATE_MAGIC;
    words[1] = STATE_FORMAT;
    words[2] = (uint32_t)I->fmi_version;
    words[3] = token_hash();
    memcpy(header, words, sizeof words);
    memcpy(header + sizeof words, &payload, sizeof payload);
}

FmuStatus fmu_serialize(FmuInstance *I, const char *fn, const void *state, uint8_t *buffer,
                        size_t size) {
    if (!state || !buffer) return fmu_fail(I, "%s: NULL FMUState or buffer", fn);
    if (size != fmu_serialized_size())
        return fmu_fail(I, "%s: size %zu differs from the serialized state size %zu", fn, size,
                        fmu_serialized_size());
    make_header(I, buffer);
    memcpy(buffer + STATE_HEADER_SIZE, state, sizeof(FmuState));
    return FMU_OK;
}

FmuStatus fmu_deserialize(FmuInstance *I, const char *fn, const uint8_t *buffer, size_t size,
                          void **state) {
    uint8_t header[STATE_HEADER_SIZE];
    FmuState *probe; /* on the heap: a ModelData can be large (Excitation: 75 kB) */
    const char *why;
    if (!buffer || !state) return fmu_fail(I, "%s: NULL buffer or FMUState", fn);
    if (size != fmu_serialized_size())
        return fmu_fail(I, "%s: size %zu differs from the serialized state size %zu of %s", fn,
                        size, fmu_serialized_size(), MODEL_NAME);
    make_header(I, header);
    if (memcmp(header, buffer, STATE_HEADER_SIZE) != 0)
        return fmu_fail(I, "%s: not a serialized state of this FMU (model, FMI version or build "
                           "differ)", fn);
    probe = (FmuState *)I->alloc(1, sizeof *probe);
    if (!probe) return fmu_fail(I, "%s: out of memory", fn);
    memcpy(probe, buffer + STATE_HEADER_SIZE, sizeof *probe);
    I->msg.text[0] = '\0';
    why = check_state(I, probe);
    if (why) {
        FmuStatus st = fmu_fail(I, "%s: corrupt serialized state refused: %s", fn, why);
        I->dealloc(probe);
        return st;
    }
    if (*state) { /* reuse the caller's state object; it is untouched if the blob is refused */
        memcpy(*state, probe, sizeof *probe);
        I->dealloc(probe);
    } else {
        *state = probe;
    }
    return FMU_OK;
}

#if defined(MODEL_NX)
/* ---------------------------------------------------------------------------------------------
 * Model Exchange (see fmu_core.h).  The importer integrates the continuous states with its own
 * solver; the FMU keeps the start of the current segment as its grid position (tick, substep)
 * and the importer's time in me_time.  The importer may evaluate the right-hand side beyond
 * the next time event (CVODE in CV_NORMAL mode steps past its output time and interpolates
 * back): the segment's dynamics then simply continue, as the importer assumes.
 * -------------------------------------------------------------------------------------------*/

static FmuStatus me_check_nx(FmuInstance *I, const char *fn, const void *x, size_t nx) {
    if (nx != MODEL_NX)
        return fmu_fail(I, "%s: nx = %zu, but %s has %u continuous states", fn, nx, MODEL_NAME,
                        (unsigned)MODEL_NX);
    if (!x) return fmu_fail(I, "%s: the array is NULL", fn);
    return FMU_OK;
}

/* the next grid position after the current one at which an event is due */
static int64_t me_next_event(const FmuInstance *I) {
    int32_t s;
    for (s = I->s.substep + 1; s < MODEL_SUBSTEPS; s++)
        if (model_me_event(&I->s.model, s)) return I->s.tick * MODEL_SUBSTEPS + s;
    return (I->s.tick + 1) * MODEL_SUBSTEPS;
}

FmuStatus fmu_me_setup_time(FmuInstance *I) {
    I->s.me_time = grid_time(I);
    return FMU_OK;
}

FmuStatus fmu_me_exit_initialization(FmuInstance *I, const char *fn) {
    FmuStatus st = fmu_exit_initialization(I, fn);
    if (st != FMU_OK) return st;
    fmu_me_setup_time(I);
    I->s.mode = FMU_EVENT; /* the tick at startTime is the first event (FMI 2.0 Sec. 3.2.3) */
    return FMU_OK;
}

FmuStatus fmu_me_set_time(FmuInstance *I, const char *fn, double t) {
    const double t0 = grid_time(I);
    if (!isfinite(t) || abs_d(t / MODEL_TS) > 1e15)
        return fmu_fail(I, "%s: time %.17g is not a usable finite time", fn, t);
    if (t < t0 - time_tol(t0))
        return fmu_fail(I, "%s: time %.17g lies before the last event at t = %.17g", fn, t, t0);
    I->s.me_time = t;
    I->s.outputs_dirty = 1;
    return FMU_OK;
}

FmuStatus fmu_me_set_states(FmuInstance *I, const char *fn, const double x[], size_t nx) {
    size_t i;
    FmuStatus st = me_check_nx(I, fn, x, nx);
    if (st != FMU_OK) return st;
    for (i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return fmu_fail(I, "%s: state %zu = %g is not finite; states not taken", fn, i, x[i]);
    model_me_set_states(&I->s.model, x);
    I->s.outputs_dirty = 1;
    return FMU_OK;
}

FmuStatus fmu_me_get_states(FmuInstance *I, const char *fn, double x[], size_t nx) {
    FmuStatus st = me_check_nx(I, fn, x, nx);
    if (st != FMU_OK) return st;
    if (I->s.mode == FMU_INIT) {
        st = ensure_initialized(I, fn);
        if (st != FMU_OK) return st;
    }
    model_me_get_states(&I->s.model, x);
    return FMU_OK;
}

FmuStatus fmu_me_get_derivatives(FmuInstance *I, const char *fn, double dx[], size_t nx) {
    FmuTime now;
    size_t i;
    FmuStatus st = me_check_nx(I, fn, dx, nx);
    if (st != FMU_OK) return st;
    if (I->s.mode == FMU_INIT) {
        st = ensure_initialized(I, fn);
        if (st != FMU_OK) return st;
    }
    now = now_of(I);
    model_me_derivatives(&I->s.model, &now, dx);
    for (i = 0; i < nx; i++)
        if (!isfinite(dx[i]))
            return fmu_fail(I, "%s: the derivative of state %zu is %g at t = %.17g: the state "
                               "diverged", fn, i, dx[i], now.time);
    return FMU_OK;
}

FmuStatus fmu_me_get_nominals(FmuInstance *I, const char *fn, double x[], size_t nx) {
    size_t i;
    FmuStatus st = me_check_nx(I, fn, x, nx);
    if (st != FMU_OK) return st;
    for (i = 0; i < nx; i++) x[i] = 1.0; /* no nominal attribute: FMI's default */
    return FMU_OK;
}

FmuStatus fmu_me_check_no_indicators(FmuInstance *I, const char *fn, size_t ni) {
    if (ni != 0)
        return fmu_fail(I, "%s: ni = %zu, but %s has no event indicators (time events only)", fn,
                        ni, MODEL_NAME);
    return FMU_OK;
}

FmuStatus fmu_me_update(FmuInstance *I, const char *fn, double *next) {
    int64_t pos;
    for (;;) {
        FmuStatus st;
        if (I->s.substep == 0 && I->s.tick_done < I->s.tick) {
            st = run_tick(I, fn); /* sample and quantise the outputs, latch the inputs */
            if (st != FMU_OK) return st;
            continue;
        }
        pos = me_next_event(I);
        if (time_of_pos(pos) > I->s.me_time + time_tol(I->s.me_time)) break;
        if (!same_time(I->s.me_time, time_of_pos(pos)))
            return fmu_fail(I, "%s: at t = %.17g the time event at t = %.17g has been passed "
                               "(integrate up to the next event time it reports, then enter "
                               "Event Mode)", fn, I->s.me_time, time_of_pos(pos));
        I->s.tick = floor_div(pos, MODEL_SUBSTEPS);
        I->s.substep = (int32_t)(pos - I->s.tick * MODEL_SUBSTEPS);
        I->s.outputs_dirty = 1;
        fmu_debug(I, "%s: time event at t = %.17g (tick %lld, sub-step %d)", fn, I->s.me_time,
                  (long long)I->s.tick, (int)I->s.substep);
    }
    if (next) *next = time_of_pos(pos);
    return FMU_OK;
}

FmuStatus fmu_me_enter_continuous_time(FmuInstance *I, const char *fn) {
    if (I->s.substep == 0 && I->s.tick_done < I->s.tick)
        return fmu_fail(I, "%s: the time event at t = %.17g has not been handled: call "
                           "%s first", fn, grid_time(I),
                        I->fmi_version == 2 ? "fmi2NewDiscreteStates" : "fmi3UpdateDiscreteStates");
    I->s.mode = FMU_STEP;
    return FMU_OK;
}
#endif /* MODEL_NX */

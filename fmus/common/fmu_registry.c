/*
 * flexobs FMU framework -- the registry of live instances, and their creation, reset and freeing.
 *
 * The registry is the framework's one global mutable state; everything else lives in the
 * FmuInstance, so any number of instances can run in one process, in any threads.
 */
#include "fmu_internal.h"

#include <stdlib.h>
#include <string.h>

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
 * creation, reset, freeing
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
    FmuInstance probe; /* logs before an instance exists; then the instance's first value */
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
    probe.logging_on = logging_on;
    probe.log_events = true;
    probe.alloc = alloc;
    probe.dealloc = dealloc;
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
        *I = probe; /* its name is the caller's until the copy below */
        I->name = (char *)alloc(len + 1, 1);
    }
    if (!I || !I->name) {
        if (I) dealloc(I);
        fmu_fail(&probe, "%s: out of memory", fn);
        return NULL;
    }
    memcpy(I->name, name, len + 1);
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
    if (I->strings) dealloc(I->strings);
    dealloc(I->name);
    dealloc(I);
}

FmuStatus fmu_reset(FmuInstance *I) {
    reset_state(I);
    fmu_debug(I, "reset to Instantiated with start values");
    return FMU_OK;
}

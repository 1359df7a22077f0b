/*
 * flexobs FMU framework -- the FMU state: get/set/free, serialization (a fixed header + the
 * FmuState copy), and the validation of every state before it is restored (check_state: a
 * refused state changes nothing).
 */
#include "fmu_internal.h"

#include <string.h>

#include <math.h> /* isfinite (a macro, no libm call) */

#define STATE_MAGIC 0x534F5846u /* "FXOS" */
#define STATE_FORMAT 1u
#define STATE_HEADER_SIZE 24u

static uint32_t token_hash(void) {
    const char *p = MODEL_TOKEN;
    uint32_t h = 2166136261u;
    while (*p) {
        h ^= (uint8_t)*p++;
        h *= 16777619u;
    }
    return h;
}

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
        if (v->type == FMU_STRING) { /* the arrays it packs: finite, as a set demands */
            uint32_t p;
            size_t k;
            for (p = 0; p < v->npacks; p++)
                for (k = 0; k < v->packs[p].count; k++) {
                    memcpy(&x, (const char *)m + v->packs[p].offset + k * sizeof x, sizeof x);
                    if (!isfinite(x))
                        return fmu_msgf(&I->msg, "'%s' packs a value %g that is not finite",
                                        v->name, x);
                }
            continue;
        }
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
        why = fmu_check_value(I, v, x);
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

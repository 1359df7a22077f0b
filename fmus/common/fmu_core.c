/*
 * flexobs FMU framework -- the FMI-version independent core (see fmu_core.h): the state machine
 * and the instance's lifecycle (Initialization Mode, the model's validation and
 * initialization, the outputs computed on demand, terminate).
 *
 * The framework's other concerns have files of their own: fmu_log.c (messages), fmu_time.c
 * (time and the tick grid), fmu_registry.c (live instances), fmu_access.c (get/set and value
 * checks), fmu_step.c (clocks and stepping), fmu_state.c (FMU state and its validation),
 * fmu_me.c (Model Exchange).  The core uses no libm function (the source-FMU build of an
 * importer may not link libm); isfinite is a macro.
 */
#include "fmu_internal.h"

#include <stdio.h>
#include <string.h>

#include <math.h> /* isfinite (a macro, no libm call) */

/* ---------------------------------------------------------------------------------------------
 * state machine
 * -------------------------------------------------------------------------------------------*/

const char *fmu_mode_name(const FmuInstance *I, int mode) {
    (void)I; /* unused in Model Exchange */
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
 * initialization and the outputs
 * -------------------------------------------------------------------------------------------*/

FmuStatus fmu_enter_initialization(FmuInstance *I, const char *fn) {
    I->s.mode = FMU_INIT;
    I->s.initialized = 0;
    I->s.outputs_dirty = 1;
    fmu_debug(I, "%s: Initialization Mode at t = %.17g", fn, fmu_time(I));
    return FMU_OK;
}

FmuStatus fmu_ensure_initialized(FmuInstance *I, const char *fn) {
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
FmuStatus fmu_update_outputs(FmuInstance *I, const char *fn) {
    FmuTime now;
    size_t i;
    if (!I->s.outputs_dirty) return FMU_OK;
    now = fmu_now(I);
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
    st = fmu_ensure_initialized(I, fn);
    if (st != FMU_OK) return st;
    I->s.tick = I->s.start_tick;
    I->s.substep = 0;
    I->s.tick_done = I->s.start_tick - 1;
    I->s.clock_active = 0;
#if defined(MODEL_SCHEDULE_TICKS)
    I->s.schedule_done = I->s.start_tick - 1;
    I->s.schedule_active = 0;
#endif
    st = fmu_update_outputs(I, fn);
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

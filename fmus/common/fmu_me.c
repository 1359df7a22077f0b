/*
 * flexobs FMU framework -- Model Exchange (compiled only where the generated model_vars.h
 * defines MODEL_NX: the Plant's fmi2-me/fmi3-me flavours): time set by the importer, continuous
 * states and derivatives, time events on the sub-step grid.
 */
#include "fmu_internal.h"

#include <math.h> /* isfinite (a macro, no libm call) */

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
        st = fmu_ensure_initialized(I, fn);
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
        st = fmu_ensure_initialized(I, fn);
        if (st != FMU_OK) return st;
    }
    now = fmu_now(I);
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
            st = fmu_run_tick(I, fn); /* sample and quantise the outputs, latch the inputs */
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
#else
typedef int fmu_me_unused; /* ISO C wants a declaration in every translation unit */
#endif /* MODEL_NX */

/*
 * flexobs FMU framework -- clocks and stepping: the tick (discrete update) and the schedule, the
 * RK4 sub-steps, the three doStep semantics (FMI 3 with clocks, FMI 2, FMI 3 without clocks),
 * Event Mode and the FMI 3 input clocks `tick` and `schedule`.
 */
#include "fmu_internal.h"

#include <math.h> /* isfinite (a macro, no libm call) */

/* ---------------------------------------------------------------------------------------------
 * time advance: ticks and sub-steps
 * -------------------------------------------------------------------------------------------*/

#if defined(MODEL_SCHEDULE_TICKS)
/* The clocked update `schedule` at the current tick (see model_schedule).  It does not mark the
 * outputs dirty: they are the tick's, read before the update, and the schedule must not change
 * them. */
static FmuStatus run_schedule(FmuInstance *I, const char *fn) {
    const FmuTime now = fmu_now(I);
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

FmuStatus fmu_run_tick(FmuInstance *I, const char *fn) {
    FmuTime now;
    const char *why;
    FmuStatus st = fmu_update_outputs(I, fn); /* outputs at t_k from the inputs set at t_k */
    if (st != FMU_OK) return st;
#if defined(MODEL_SCHEDULE_TICKS)
    /* without clocks the schedule runs inside every MODEL_SCHEDULE_TICKS-th tick, first */
    if (!I->clocks && I->s.tick % MODEL_SCHEDULE_TICKS == 0 && I->s.schedule_done < I->s.tick) {
        st = run_schedule(I, fn);
        if (st != FMU_OK) return st;
    }
#endif
    now = fmu_now(I);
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
        const FmuTime now = fmu_now(I);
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
    if (same_time(t + h, fmu_time(I))) {
        /* a sliver: an importer that accumulates t += h lands a rounding remainder short of
         * its stop time and steps it (issue 27); no tick, the outputs stay those of t_k */
        fmu_debug(I, "%s: communicationStepSize %.17g ends on the current communication point "
                     "t = %.17g (within its time tolerance): a rounding remainder, no tick",
                  fn, h, fmu_time(I));
        return FMU_OK;
    }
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
        st = fmu_run_tick(I, fn);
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

FMU_INLINE int32_t schedule_active(const FmuInstance *I) {
#if defined(MODEL_SCHEDULE_TICKS)
    return I->s.schedule_active;
#else
    (void)I;
    return 0;
#endif
}

/* fmi3SetClock, fmi3GetClock: every reference a clock, the values there */
static FmuStatus check_clock_args(FmuInstance *I, const char *fn, const uint32_t vr[],
                                  size_t nvr, const bool active[]) {
    FmuStatus st = fmu_check_clock_refs(I, fn, vr, nvr);
    if (st != FMU_OK) return st;
    if (nvr > 0 && !active) return fmu_fail(I, "%s: values is NULL", fn);
    return FMU_OK;
}

FmuStatus fmu_set_clocks(FmuInstance *I, const char *fn, const uint32_t vr[], size_t nvr,
                         const bool active[]) {
    size_t i;
    FmuStatus st = check_clock_args(I, fn, vr, nvr, active);
    if (st != FMU_OK) return st;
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
    FmuStatus st = check_clock_args(I, fn, vr, nvr, active);
    if (st != FMU_OK) return st;
    for (i = 0; i < nvr; i++) /* each is a clock (checked): tick or schedule */
        active[i] = (vr[i] == MODEL_VR_TICK ? I->s.clock_active : schedule_active(I)) != 0;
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
    st = fmu_run_tick(I, fn);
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

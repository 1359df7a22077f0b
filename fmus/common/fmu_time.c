/*
 * flexobs FMU framework -- time and the tick grid (see fmu_internal.h for the grid arithmetic).
 *
 * Owns the instance's time as the importer sees it (fmu_time: the grid position in
 * Co-Simulation, the importer's time in Model Exchange), the time handed to the model's
 * callbacks and the start of the grid (startTime, a multiple of Ts; the stop time).
 */
#include "fmu_internal.h"

#include <math.h> /* isfinite (a macro, no libm call) */

double fmu_time(const FmuInstance *I) {
#if defined(MODEL_NX)
    return I->s.me_time; /* Model Exchange: the time the importer set */
#else
    return grid_time(I);
#endif
}

FmuTime fmu_now(const FmuInstance *I) {
    FmuTime t;
    t.tick = I->s.tick;
    t.substep = I->s.substep;
    t.time = fmu_time(I);
    return t;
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

/*
 * flexobs FMU framework -- what the framework's files share and the front ends do not call.
 *
 * Owns the time grid's arithmetic: an instance is at grid position tick * MODEL_SUBSTEPS +
 * substep, at time k*Ts + s*h, and importers' times are compared with it within time_tol.
 * Inline (static) here because every concern needs it and the build may compile each .c file
 * on its own (a source FMU) or all as one unit.  The other declarations are the hidden
 * functions one framework file offers another.  The files: fmu_core.c (lifecycle), fmu_log.c,
 * fmu_time.c, fmu_registry.c, fmu_access.c, fmu_step.c, fmu_state.c, fmu_me.c.
 */
#ifndef FMU_INTERNAL_H
#define FMU_INTERNAL_H

#include "fmu_core.h"

FMU_INLINE double abs_d(double x) { return x < 0.0 ? -x : x; }

/* Nearest integer; callers guarantee |x| < 2^62. */
FMU_INLINE int64_t round_i64(double x) { return (int64_t)(x < 0.0 ? x - 0.5 : x + 0.5); }

FMU_INLINE int64_t floor_div(int64_t a, int64_t b) {
    int64_t q = a / b;
    if ((a % b != 0) && ((a < 0) != (b < 0))) q--;
    return q;
}

/* Tolerance for comparing communication points with the FMU's grid k*Ts + s*h: relative to the
 * time (a master that accumulates floats drifts in proportion to t), never more than h/4 so that
 * neighbouring grid points stay distinct. */
FMU_INLINE double time_tol(double t) {
    double a = abs_d(t);
    double tol;
    if (a < MODEL_TS) a = MODEL_TS;
    tol = 1e-9 * a;
    if (tol > 0.25 * MODEL_H) tol = 0.25 * MODEL_H;
    return tol;
}

FMU_INLINE bool same_time(double a, double b) { return abs_d(a - b) <= time_tol(b); }

FMU_INLINE double time_of_pos(int64_t pos) {
    const int64_t k = floor_div(pos, MODEL_SUBSTEPS);
    const int64_t s = pos - k * MODEL_SUBSTEPS;
    return (double)k * MODEL_TS + (double)s * MODEL_H;
}

FMU_INLINE int64_t pos_now(const FmuInstance *I) {
    return I->s.tick * MODEL_SUBSTEPS + I->s.substep;
}

/* the time of the FMU's grid position (CS: its time; ME: the start of the current segment) */
FMU_INLINE double grid_time(const FmuInstance *I) {
    return (double)I->s.tick * MODEL_TS + (double)I->s.substep * MODEL_H;
}

FMU_INLINE void *field_of(FmuInstance *I, const FmuVariable *v) {
    return (char *)&I->s.model + v->offset;
}

/* fmu_time.c: the time and grid position handed to the model's callbacks */
FMU_HIDDEN FmuTime fmu_now(const FmuInstance *I);

/* fmu_core.c: model_validate + model_initialize unless done with the current parameters */
FMU_HIDDEN FmuStatus fmu_ensure_initialized(FmuInstance *I, const char *fn);
/* fmu_core.c: recomputes outputs if an input, a parameter or the state changed since */
FMU_HIDDEN FmuStatus fmu_update_outputs(FmuInstance *I, const char *fn);

/* fmu_access.c: what a set (or a restored state) demands of a value of v: finite, within its
 * min and max; NULL if it passes, else the reason (in I->msg) */
FMU_HIDDEN const char *fmu_check_value(FmuInstance *I, const FmuVariable *v, double x);

/* fmu_step.c: the discrete update at the current tick (and, without clocks, the schedule) */
FMU_HIDDEN FmuStatus fmu_run_tick(FmuInstance *I, const char *fn);

#endif /* FMU_INTERNAL_H */

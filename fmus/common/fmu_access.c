/*
 * flexobs FMU framework -- value access: fmi*Get/fmi*Set through the generated variable table,
 * their checks (value reference, type, causality, variability, clock activation) and the checks
 * of each value (finite, within min and max), also applied to a restored state.
 */
#include "fmu_internal.h"

#include <stdlib.h>
#include <string.h>

#include <math.h> /* isfinite (a macro, no libm call) */

static const FmuVariable *lookup(const FmuInstance *I, uint32_t vr) {
#if MODEL_NUM_ARRAYS > 0 /* FMI 3: the packed tables as arrays */
    if (I->fmi_version == 3 && vr >= MODEL_VR_ARRAYS && vr - MODEL_VR_ARRAYS < MODEL_NUM_ARRAYS)
        return &fmu_arrays[vr - MODEL_VR_ARRAYS];
#else
    (void)I;
#endif
    if (vr < MODEL_VR_FIRST || vr - MODEL_VR_FIRST >= MODEL_NUM_VARIABLES) return NULL;
    return &fmu_variables[vr - MODEL_VR_FIRST];
}

/* the values a variable takes in get and set: an FMI 3 array's elements, else 1 */
static size_t elements(const FmuVariable *v) {
    return v->type == FMU_FLOAT64 && v->packs ? v->packs[0].count : 1;
}

static const char *type_name(int type) {
    switch (type) {
    case FMU_FLOAT64: return "Float64";
    case FMU_INT32: return "Int32";
    case FMU_BOOLEAN: return "Boolean";
    case FMU_STRING: return "String";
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

/* The checks of get and set on their arrays (none for nvr = 0: nothing is accessed). */
static FmuStatus check_arrays(FmuInstance *I, const char *fn, const uint32_t vr[], size_t nvr,
                              const void *values) {
    if (nvr == 0) return FMU_OK;
    if (!vr || !values) return fmu_fail(I, "%s: NULL valueReferences or values", fn);
    return FMU_OK;
}

/* nValues against the values of the variables (total, counted while checking them) */
static FmuStatus check_count(FmuInstance *I, const char *fn, size_t nvr, size_t total,
                             size_t nvalues) {
    if (nvalues == total) return FMU_OK;
    if (total == nvr)
        return fmu_fail(I, "%s: nValues = %zu differs from nValueReferences = %zu (all variables "
                           "are scalars)", fn, nvalues, nvr);
    return fmu_fail(I, "%s: nValues = %zu differs from the %zu values of these %zu variables (an "
                       "array has one per element)", fn, nvalues, total, nvr);
}

/* The variable of value reference vr if it is one of `type`; else NULL, the reason logged. */
static const FmuVariable *typed_variable(FmuInstance *I, const char *fn, FmuType type,
                                         uint32_t vr) {
    const FmuVariable *v = lookup(I, vr);
    if (!v) {
        bad_reference(I, fn, vr);
        return NULL;
    }
    if (v->type != type) {
        fmu_fail(I, "%s: '%s' (vr %u) is %s, not %s", fn, v->name, (unsigned)vr,
                 type_name(v->type), type_name(type));
        return NULL;
    }
    return v;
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
    FmuStatus st = check_arrays(I, fn, vr, nvr, values);
    bool need_outputs = false;
    size_t i, j, total = 0;
    if (st != FMU_OK || nvr == 0) return st;
    for (i = 0; i < nvr; i++) {
        const FmuVariable *v;
        if (I->fmi_version == 3 && vr[i] == MODEL_VR_TIME) {
            if (type != FMU_FLOAT64)
                return fmu_fail(I, "%s: value reference %u is 'time', a Float64", fn,
                                (unsigned)vr[i]);
            total++;
            continue;
        }
        v = typed_variable(I, fn, type, vr[i]);
        if (!v) return FMU_ERROR; /* logged */
        st = clocked_access(I, fn, v, false);
        if (st != FMU_OK) return st;
        if (is_calculated(v)) need_outputs = true;
        total += elements(v);
    }
    st = check_count(I, fn, nvr, total, nvalues);
    if (st != FMU_OK) return st;
    if (type == FMU_STRING && !I->strings) {
        I->strings = (char *)I->alloc(MODEL_NUM_STRINGS, MODEL_STRING_CHARS);
        if (!I->strings) return fmu_fail(I, "%s: out of memory", fn);
    }
    if (need_outputs && (I->s.mode & (FMU_INIT | FMU_EVENT | FMU_STEP))) {
        if (I->s.mode == FMU_INIT) {
            st = fmu_ensure_initialized(I, fn);
            if (st != FMU_OK) return st;
        }
        st = fmu_update_outputs(I, fn);
        if (st != FMU_OK) return st;
    }
    for (i = j = 0; i < nvr; i++, j++) { /* j: the value of vr[i] (its first, for an array) */
        const FmuVariable *v;
        const void *p;
        if (I->fmi_version == 3 && vr[i] == MODEL_VR_TIME) {
            ((double *)values)[j] = fmu_time(I);
            continue;
        }
        v = lookup(I, vr[i]);
        p = field_of(I, v);
        if (elements(v) > 1) { /* an FMI 3 array of a packed table */
            memcpy((double *)values + j, p, elements(v) * sizeof(double));
            j += elements(v) - 1;
            continue;
        }
        switch (type) {
        case FMU_FLOAT64: ((double *)values)[j] = *(const double *)p; break;
        case FMU_INT32:
            if (I->fmi_version == 3) ((int32_t *)values)[j] = *(const int32_t *)p;
            else ((int *)values)[j] = (int)*(const int32_t *)p;
            break;
        case FMU_BOOLEAN:
            if (I->fmi_version == 3) ((bool *)values)[j] = *(const bool *)p;
            else ((int *)values)[j] = *(const bool *)p ? 1 : 0;
            break;
        case FMU_STRING: {
            char *out = I->strings + (size_t)v->slot * MODEL_STRING_CHARS;
            fmu_pack_encode(v, &I->s.model, out);
            ((const char **)values)[j] = out;
            break;
        }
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
const char *fmu_check_value(FmuInstance *I, const FmuVariable *v, double x) {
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
    case FMU_STRING: break; /* decoded by fmu_pack_decode */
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
    size_t i, j, e;
    FmuStatus st = check_arrays(I, fn, vr, nvr, values);
    if (st != FMU_OK || nvr == 0) return st;
    for (i = j = 0; i < nvr; i++) { /* the count first: the values' indices depend on it */
        const FmuVariable *v = lookup(I, vr[i]);
        j += v ? elements(v) : 1;
    }
    st = check_count(I, fn, nvr, j, nvalues);
    if (st != FMU_OK) return st;
    /* 1. check everything; take nothing if anything is refused */
    for (i = j = 0; i < nvr; j += elements(lookup(I, vr[i])), i++) {
        const FmuVariable *v;
        if (I->fmi_version == 3 && vr[i] == MODEL_VR_TIME)
            return fmu_fail(I, "%s: 'time' (vr %u) is the independent variable and cannot be set",
                            fn, (unsigned)vr[i]);
        v = typed_variable(I, fn, type, vr[i]);
        if (!v) return FMU_ERROR; /* logged */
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
        for (e = 0; e < elements(v); e++) {
            why = type == FMU_STRING ? fmu_pack_check(I, v, ((const char *const *)values)[j])
                                     : fmu_check_value(I, v, numeric_value(I, type, values, j + e));
            if (why) return fmu_fail(I, "%s: %s; value not taken", fn, why);
        }
    }
    /* 2. a tunable parameter changed while running: let the model accept or refuse the new set */
    target = &I->s.model;
    if (tunable_running) {
        target = (ModelData *)I->alloc(1, sizeof *target);
        if (!target) return fmu_fail(I, "%s: out of memory", fn);
        memcpy(target, &I->s.model, sizeof *target);
    }
    for (i = j = 0; i < nvr; j += elements(lookup(I, vr[i])), i++) {
        const FmuVariable *v = lookup(I, vr[i]);
        if (type == FMU_STRING) fmu_pack_decode(v, ((const char *const *)values)[j], target);
        else if (elements(v) > 1) /* an FMI 3 array: its elements in row-major order */
            memcpy((char *)target + v->offset, (const double *)values + j,
                   elements(v) * sizeof(double));
        else store_value(I, type, (char *)target + v->offset, values, j);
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

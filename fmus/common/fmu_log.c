/*
 * flexobs FMU framework -- messages and logging: the model's reason strings (fmu_msgf), errors
 * (fmu_fail: logged, and the instance enters its error mode) and the debug trace.
 */
#include "fmu_core.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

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

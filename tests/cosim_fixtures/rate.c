/* Test FMU (FMI 2.0 Co-Simulation, plain C, no flexobs framework): a discrete state stepped at
 * whatever communication step the importer gives, and a misbehaviour on demand.
 *
 *   doStep(t, h):  x := a * x + h * u + t;  y = x;  n := n + 1
 *   (hold = 1:     x := u, a sample-and-hold: a unity gain at the FMU's step)
 *
 * so every output sample depends on the step's start time, its length and the input held over
 * it.  The FMU checks that each step starts where the last one ended (FMI 2.0 Sec. 4.2.2) and
 * refuses one that does not, with a logged reason.  From t >= fail_at its doStep does
 * fail_mode: 1 SIGSEGV, 2 hang (sleeps forever), 3 asks to terminate (fmi2Discard with
 * fmi2Terminated = true, no error logged), 4 fmi2Error.
 *
 * Value references: 0 a, 1 fail_at, 2 fail_mode, 3 u, 4 y, 5 n, 6 hold (Integers). */
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2CallbackFunctions cb;
    fmi2String name;
    double a, fail_at, u, x, next_t;
    int fail_mode, n, hold, started, terminated;
} Rate;

static void say(Rate *r, fmi2Status st, const char *msg) {
    if (r->cb.logger) r->cb.logger(r->cb.componentEnvironment, r->name, st, "logStatusError", msg);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String s[]) {
    (void)c; (void)on; (void)n; (void)s;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Rate *r = calloc(1, sizeof(Rate));
    (void)guid; (void)res; (void)vis; (void)log;
    if (!r || type != fmi2CoSimulation) { free(r); return NULL; }
    r->cb = *cb;
    r->name = name;
    r->a = 0.5;
    r->fail_at = INFINITY;
    return r;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_on, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stop_on, fmi2Real stop) {
    Rate *r = c;
    (void)tol_on; (void)tol; (void)stop_on; (void)stop;
    r->next_t = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Rate *r = c;
    r->x = r->u = 0.0;
    r->n = r->started = r->terminated = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Rate *r = c;
    size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
        case 0: v[i] = r->a; break;
        case 1: v[i] = r->fail_at; break;
        case 3: v[i] = r->u; break;
        case 4: v[i] = r->x; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
    Rate *r = c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] == 2) v[i] = r->fail_mode;
        else if (vr[i] == 5) v[i] = r->n;
        else if (vr[i] == 6) v[i] = r->hold;
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    Rate *r = c;
    size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
        case 0: r->a = v[i]; break;
        case 1: r->fail_at = v[i]; break;
        case 3: r->u = v[i]; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    Rate *r = c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] == 2) r->fail_mode = v[i];
        else if (vr[i] == 6) r->hold = v[i];
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    Rate *r = c;
    char msg[160];
    (void)no_set_prior;
    if (fabs(t - r->next_t) > 1e-9 * fmax(1.0, fabs(t))) {
        snprintf(msg, sizeof msg, "step from t = %.17g, the last one ended at %.17g", t,
                 r->next_t);
        say(r, fmi2Error, msg);
        return fmi2Error;
    }
    if (t >= r->fail_at) {
        switch (r->fail_mode) {
        case 1: raise(SIGSEGV); break;
        case 2: for (;;) sleep(1);
        case 3: r->terminated = 1; return fmi2Discard;
        case 4: say(r, fmi2Error, "fail_mode 4: refused"); return fmi2Error;
        default: break;
        }
    }
    r->x = r->hold ? r->u : r->a * r->x + h * r->u + t;
    r->n++;
    r->next_t = t + h;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
/* the status kinds this FMU knows: fmi2LastSuccessfulTime and fmi2Terminated */
#define NO_STATUS(Name, T)                                                                    \
    fmi2Status fmi2Get##Name##Status(fmi2Component c, const fmi2StatusKind s, T *v) {        \
        (void)c; (void)s; (void)v;                                                            \
        return fmi2Discard;                                                                   \
    }
NO_STATUS(, fmi2Status)
NO_STATUS(Integer, fmi2Integer)
NO_STATUS(String, fmi2String)
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    Rate *r = c;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = r->next_t;
    return fmi2OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    Rate *r = c;
    if (s != fmi2Terminated) return fmi2Discard;
    *v = r->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}

/* not supported (canGetAndSetFMUstate etc. are false in the modelDescription) */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n;
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n;
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s;
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v;
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v;
    return fmi2Error;
}

/* A first-order low-pass filter as an FMI 2.0 Co-Simulation FMU: the user's own component of
 * the example CI project (docs/check.md).  y(k+1) = y(k) + a (k_gain u(k) - y(k)),
 * a = 1 - exp(-h / tau): the exact discretisation of tau y' = k_gain u - y with u held over the
 * step h.  The output is the state (no feed-through).  Every FMI 2.0 function exists (importers
 * bind them all); the ones this filter does not support return fmi2Error. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

enum { VR_U = 0, VR_Y = 1, VR_TAU = 2, VR_GAIN = 3, N_VARS = 4 };

typedef struct {
    double v[N_VARS];
    fmi2CallbackFunctions cb;
    fmi2String name;
} Filter;

static fmi2Status refuse(Filter *f, const char *why) {
    if (f && f->cb.logger)
        f->cb.logger(f->cb.componentEnvironment, f->name, fmi2Error, "logStatusError", why);
    return fmi2Error;
}

static void defaults(Filter *f) {
    f->v[VR_U] = 0.0;
    f->v[VR_Y] = 0.0;
    f->v[VR_TAU] = 0.01;
    f->v[VR_GAIN] = 1.0;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    (void)location; (void)visible; (void)logging; (void)guid;
    if (type != fmi2CoSimulation || !cb) return NULL;
    Filter *f = calloc(1, sizeof *f);
    if (!f) return NULL;
    f->cb = *cb;
    f->name = name;
    defaults(f);
    return f;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    (void)c; (void)tol_defined; (void)tol; (void)start; (void)stop_defined; (void)stop;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Filter *f = c;
    if (!(f->v[VR_TAU] > 0.0) || !isfinite(f->v[VR_TAU]))
        return refuse(f, "tau must be a positive time constant [s]");
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component c) {
    defaults(c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS) return refuse(f, "no such value reference");
        v[i] = f->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    Filter *f = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || vr[i] == VR_Y) return refuse(f, "not settable");
        if (!isfinite(v[i])) return refuse(f, "NaN or inf refused");
        f->v[vr[i]] = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Filter *f = c;
    (void)t; (void)no_prior;
    if (!(h > 0.0)) return refuse(f, "the step size must be positive");
    double a = 1.0 - exp(-h / f->v[VR_TAU]);
    f->v[VR_Y] += a * (f->v[VR_GAIN] * f->v[VR_U] - f->v[VR_Y]);
    return fmi2OK;
}

/* not supported by this filter */
#define NO(...) { return refuse((Filter *)c, "not supported"); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) NO()
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) NO()
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) NO()
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) NO()
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) NO()
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) NO()
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) NO()
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) NO()
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) NO()
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) NO()
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) NO()
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) NO()
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
    const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[]) NO()
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer order[], const fmi2Real v[]) NO()
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
    const fmi2Integer order[], fmi2Real v[]) NO()
fmi2Status fmi2CancelStep(fmi2Component c) NO()
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) NO()
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) NO()
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) NO()
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) NO()
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) NO()

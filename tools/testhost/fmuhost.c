/*
 * fmuhost -- a minimal FMI 2.0 / 3.0 Co-Simulation host for cross-platform bit-equality tests.
 *
 * Loads one FMU shared library (dlopen / LoadLibrary), instantiates it, sets parameters, runs N
 * ticks of sample time Ts with inputs read from a file and prints, per tick, the requested
 * Float64 outputs as the 16 hex digits of their IEEE-754 bits.  The tick follows ARCHITECTURE Sec. 4
 * (tests/fmu_driver.py): FMI 2: set inputs, get outputs, doStep(k*Ts, Ts); FMI 3: (k > 0:
 * enterEventMode), setClock(tick), set inputs, get outputs, updateDiscreteStates,
 * enterStepMode, doStep(k*Ts, Ts); FMI 3 without clocks ("3f", the fmi3-fixed flavour, made
 * with eventModeUsed = false): set inputs, get outputs, doStep(k*Ts, Ts).  All doubles cross
 * the command line as hex bits, so no decimal conversion of the C library is involved.
 *
 * Model Exchange (version "2meNX" / "3meNX", NX continuous states): the host integrates the
 * states with RK4 at h = Ts/8 -- the CS plant's integrator, in its order of operations -- and
 * handles every time event the FMU announces (all on that grid); it prints the outputs after
 * each tick's event, so that an ME plant prints the CS plant's bits.
 *
 *   fmuhost 2|3|3f|2meNX|3meNX LIBRARY TOKEN TICKS TS_BITS INPUTS OUTPUTS [SET ...]
 *     TOKEN    the GUID (FMI 2) / instantiationToken (FMI 3) of modelDescription.xml
 *     TS_BITS  Ts as 16 hex digits, e.g. 3f3a36e2eb1c432d for 0.0004
 *     INPUTS   "-" (none) or VR,VR,...:FILE -- FILE holds TICKS rows of one little-endian
 *              double per VR
 *     OUTPUTS  VR,VR,... of Float64 variables
 *     SET      r:VR=BITS (Float64) | i:VR=INT (Int32) | b:VR=0|1 (Boolean), before
 *              initialization
 *   exit status 0, or 1 with the reason (and the FMU's log) on stderr.
 *
 * Build (the FMI headers come from fmpy's c-code directory, as for the FMUs):
 *   gcc -std=c99 -O2 -I<fmpy>/c-code fmuhost.c -o fmuhost -ldl
 *   python -m ziglang cc -target x86_64-windows-gnu -std=c99 -O2 -s -I<fmpy>/c-code \
 *       fmuhost.c -o fmuhost.exe
 */
/* no fused multiply-add: the RK4 of the ME runs must round as the FMUs' own (fmu_model.h) */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "fmi3FunctionTypes.h"

#ifdef _WIN32
#include <fcntl.h>
#include <io.h>
#include <windows.h>
#define LOAD(path) ((void *)LoadLibraryA(path))
#define SYM(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#else
#include <dlfcn.h>
#define LOAD(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYM(lib, name) dlsym(lib, name)
#endif

#define MAX_VARS 64
#define VR_TICK 1
#define SUBSTEPS 8 /* RK4 sub-steps per tick of the ME runs */

static void *lib;
static int version, me, nx;
static void *c;

static void die(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    exit(1);
}

static void *sym(const char *name) {
    void *f = SYM(lib, name);
    if (!f) die("%s not exported", name);
    return f;
}
#define F(type, name) ((type)sym(#name))
#define CHECK(call)                                               \
    do {                                                          \
        if ((int)(call) != 0) die("%s failed at tick %ld", #call, k); \
    } while (0)

static double bits_to_double(const char *hex) {
    uint64_t u = strtoull(hex, NULL, 16);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

static int parse_vrs(const char *text, unsigned int *vrs) {
    int n = 0;
    while (*text && *text != ':') {
        if (n == MAX_VARS) die("more than %d value references", MAX_VARS);
        char *end;
        vrs[n++] = (unsigned int)strtoul(text, &end, 10);
        if (end == text) die("bad value reference list %s", text);
        text = end;
        if (*text == ',') text++;
    }
    return n;
}

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                    fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    va_start(ap, message);
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}

/* ---- Model Exchange ---- */
static double next_event;

static void me_event(long k, int enter) {
    fmi3Boolean b1, b2, b3, b4, defined;
    if (version == 2) {
        fmi2EventInfo info;
        if (enter) CHECK(F(fmi2EnterEventModeTYPE *, fmi2EnterEventMode)(c));
        CHECK(F(fmi2NewDiscreteStatesTYPE *, fmi2NewDiscreteStates)(c, &info));
        if (!info.nextEventTimeDefined) die("no next event time at tick %ld", k);
        next_event = info.nextEventTime;
        CHECK(F(fmi2EnterContinuousTimeModeTYPE *, fmi2EnterContinuousTimeMode)(c));
    } else {
        if (enter) CHECK(F(fmi3EnterEventModeTYPE *, fmi3EnterEventMode)(c));
        CHECK(F(fmi3UpdateDiscreteStatesTYPE *, fmi3UpdateDiscreteStates)(
            c, &b1, &b2, &b3, &b4, &defined, &next_event));
        if (!defined) die("no next event time at tick %ld", k);
        CHECK(F(fmi3EnterContinuousTimeModeTYPE *, fmi3EnterContinuousTimeMode)(c));
    }
}

static void me_f(long k, const double *x, double *dx) {
    if (version == 2) {
        CHECK(F(fmi2SetContinuousStatesTYPE *, fmi2SetContinuousStates)(c, x, (size_t)nx));
        CHECK(F(fmi2GetDerivativesTYPE *, fmi2GetDerivatives)(c, dx, (size_t)nx));
    } else {
        CHECK(F(fmi3SetContinuousStatesTYPE *, fmi3SetContinuousStates)(c, x, (size_t)nx));
        CHECK(F(fmi3GetContinuousStateDerivativesTYPE *, fmi3GetContinuousStateDerivatives)(
            c, dx, (size_t)nx));
    }
}

/* Tick k: the event at t_k (inputs set first, outputs read after it), then SUBSTEPS RK4 steps
 * with the events inside the tick handled at their sub-step boundaries. */
static void me_tick(long k, double ts, const unsigned int *in_vr, int n_in, const double *in,
                    const unsigned int *out_vr, int n_out, double *out) {
    const double h = ts / SUBSTEPS;
    double x[MAX_VARS], y[MAX_VARS], k1[MAX_VARS], k2[MAX_VARS], k3[MAX_VARS], k4[MAX_VARS];
    int s, i;
    if (k > 0) {
        if (version == 2) CHECK(F(fmi2EnterEventModeTYPE *, fmi2EnterEventMode)(c));
        else CHECK(F(fmi3EnterEventModeTYPE *, fmi3EnterEventMode)(c));
    }
    if (version == 2) {
        CHECK(F(fmi2SetRealTYPE *, fmi2SetReal)(c, in_vr, (size_t)n_in, in));
    } else {
        CHECK(F(fmi3SetFloat64TYPE *, fmi3SetFloat64)(c, in_vr, (size_t)n_in, in, (size_t)n_in));
    }
    me_event(k, 0);
    if (version == 2) CHECK(F(fmi2GetRealTYPE *, fmi2GetReal)(c, out_vr, (size_t)n_out, out));
    else CHECK(F(fmi3GetFloat64TYPE *, fmi3GetFloat64)(c, out_vr, (size_t)n_out, out,
                                                       (size_t)n_out));
    for (s = 0; s < SUBSTEPS; s++) {
        const double t = (double)k * ts + (double)s * h;
        const double t1 = s + 1 < SUBSTEPS ? (double)k * ts + (double)(s + 1) * h
                                           : (double)(k + 1) * ts;
        if (s > 0 && t == next_event) me_event(k, 1);
        if (version == 2) {
            CHECK(F(fmi2GetContinuousStatesTYPE *, fmi2GetContinuousStates)(c, x, (size_t)nx));
        } else {
            CHECK(F(fmi3GetContinuousStatesTYPE *, fmi3GetContinuousStates)(c, x, (size_t)nx));
        }
        me_f(k, x, k1);
        for (i = 0; i < nx; i++) y[i] = x[i] + 0.5 * h * k1[i];
        me_f(k, y, k2);
        for (i = 0; i < nx; i++) y[i] = x[i] + 0.5 * h * k2[i];
        me_f(k, y, k3);
        for (i = 0; i < nx; i++) y[i] = x[i] + h * k3[i];
        me_f(k, y, k4);
        for (i = 0; i < nx; i++)
            y[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        if (version == 2) {
            CHECK(F(fmi2SetContinuousStatesTYPE *, fmi2SetContinuousStates)(c, y, (size_t)nx));
            CHECK(F(fmi2SetTimeTYPE *, fmi2SetTime)(c, t1));
        } else {
            CHECK(F(fmi3SetContinuousStatesTYPE *, fmi3SetContinuousStates)(c, y, (size_t)nx));
            CHECK(F(fmi3SetTimeTYPE *, fmi3SetTime)(c, t1));
        }
    }
}

int main(int argc, char **argv) {
    unsigned int in_vr[MAX_VARS], out_vr[MAX_VARS];
    double in[MAX_VARS], out[MAX_VARS];
    int n_in = 0, n_out, clocks, i;
    long k = -1, ticks;
    double ts;
    FILE *inputs = NULL;

#ifdef _WIN32
    _setmode(_fileno(stdout), _O_BINARY); /* "\n", not "\r\n": the same bytes as on Linux */
#endif
    if (argc < 8)
        die("usage: fmuhost 2|3|3f|2meNX|3meNX LIBRARY TOKEN TICKS TS_BITS INPUTS OUTPUTS [SET ...]");
    version = argv[1][0] - '0';
    me = strncmp(argv[1] + 1, "me", 2) == 0;
    nx = me ? atoi(argv[1] + 3) : 0;
    clocks = strcmp(argv[1], "3") == 0;
    if ((version != 2 && version != 3) ||
        !(me ? nx >= 1 && nx <= MAX_VARS
             : strcmp(argv[1], "2") == 0 || clocks || strcmp(argv[1], "3f") == 0))
        die("the first argument must be 2, 3, 3f (FMI 3 without clocks), 2meNX or 3meNX");
    lib = LOAD(argv[2]);
    if (!lib) die("cannot load %s", argv[2]);
    ticks = strtol(argv[4], NULL, 10);
    ts = bits_to_double(argv[5]);
    if (strcmp(argv[6], "-") != 0) {
        const char *file = strchr(argv[6], ':');
        if (!file) die("INPUTS must be VR,...:FILE");
        n_in = parse_vrs(argv[6], in_vr);
        inputs = fopen(file + 1, "rb");
        if (!inputs) die("cannot open %s", file + 1);
    }
    n_out = parse_vrs(argv[7], out_vr);

    if (version == 2) {
        static fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
        c = F(fmi2InstantiateTYPE *, fmi2Instantiate)("host",
                                                       me ? fmi2ModelExchange : fmi2CoSimulation,
                                                       argv[3], "", &cb, fmi2False, fmi2False);
    } else if (me) {
        c = F(fmi3InstantiateModelExchangeTYPE *, fmi3InstantiateModelExchange)(
            "host", argv[3], "", fmi3False, fmi3False, NULL, logger3);
    } else {
        c = F(fmi3InstantiateCoSimulationTYPE *, fmi3InstantiateCoSimulation)(
            "host", argv[3], "", fmi3False, fmi3False, clocks ? fmi3True : fmi3False, fmi3False,
            NULL, 0, NULL, logger3, NULL);
    }
    if (!c) die("instantiation failed");

    for (i = 8; i < argc; i++) {
        const char *a = argv[i];
        unsigned int vr = (unsigned int)strtoul(a + 2, NULL, 10);
        const char *value = strchr(a, '=');
        if (!value || a[1] != ':') die("bad SET %s", a);
        value++;
        if (a[0] == 'r') {
            double d = bits_to_double(value);
            CHECK(version == 2 ? F(fmi2SetRealTYPE *, fmi2SetReal)(c, &vr, 1, &d)
                               : F(fmi3SetFloat64TYPE *, fmi3SetFloat64)(c, &vr, 1, &d, 1));
        } else if (a[0] == 'i') {
            int v = atoi(value);
            int32_t v3 = (int32_t)v;
            CHECK(version == 2 ? F(fmi2SetIntegerTYPE *, fmi2SetInteger)(c, &vr, 1, &v)
                               : F(fmi3SetInt32TYPE *, fmi3SetInt32)(c, &vr, 1, &v3, 1));
        } else if (a[0] == 'b') {
            fmi2Boolean v = atoi(value) != 0;
            fmi3Boolean v3 = v != 0;
            CHECK(version == 2 ? F(fmi2SetBooleanTYPE *, fmi2SetBoolean)(c, &vr, 1, &v)
                               : F(fmi3SetBooleanTYPE *, fmi3SetBoolean)(c, &vr, 1, &v3, 1));
        } else {
            die("bad SET %s", a);
        }
    }

    if (version == 2) {
        CHECK(F(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0,
                                                                 fmi2False, 0.0));
        CHECK(F(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)(c));
        CHECK(F(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)(c));
    } else {
        CHECK(F(fmi3EnterInitializationModeTYPE *, fmi3EnterInitializationMode)(
            c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        CHECK(F(fmi3ExitInitializationModeTYPE *, fmi3ExitInitializationMode)(c));
    }

    for (k = 0; k < ticks; k++) {
        const double t = (double)k * ts;
        if (n_in && fread(in, sizeof(double), (size_t)n_in, inputs) != (size_t)n_in)
            die("%s: too few inputs for tick %ld", argv[6], k);
        if (me) {
            me_tick(k, ts, in_vr, n_in, in, out_vr, n_out, out);
        } else if (version == 2) {
            CHECK(F(fmi2SetRealTYPE *, fmi2SetReal)(c, in_vr, (size_t)n_in, in));
            CHECK(F(fmi2GetRealTYPE *, fmi2GetReal)(c, out_vr, (size_t)n_out, out));
            CHECK(F(fmi2DoStepTYPE *, fmi2DoStep)(c, t, ts, fmi2True));
        } else {
            const fmi3ValueReference tick = VR_TICK;
            const fmi3Clock active = fmi3ClockActive;
            fmi3Boolean b1, b2, b3, b4, b5, b6;
            fmi3Float64 next, last;
            if (clocks && k > 0) CHECK(F(fmi3EnterEventModeTYPE *, fmi3EnterEventMode)(c));
            if (clocks) CHECK(F(fmi3SetClockTYPE *, fmi3SetClock)(c, &tick, 1, &active));
            CHECK(F(fmi3SetFloat64TYPE *, fmi3SetFloat64)(c, in_vr, (size_t)n_in, in,
                                                         (size_t)n_in));
            CHECK(F(fmi3GetFloat64TYPE *, fmi3GetFloat64)(c, out_vr, (size_t)n_out, out,
                                                         (size_t)n_out));
            if (clocks) {
                CHECK(F(fmi3UpdateDiscreteStatesTYPE *, fmi3UpdateDiscreteStates)(
                    c, &b1, &b2, &b3, &b4, &b5, &next));
                CHECK(F(fmi3EnterStepModeTYPE *, fmi3EnterStepMode)(c));
            }
            CHECK(F(fmi3DoStepTYPE *, fmi3DoStep)(c, t, ts, fmi3True, &b1, &b2, &b6, &last));
        }
        for (i = 0; i < n_out; i++) {
            uint64_t u;
            memcpy(&u, &out[i], sizeof u);
            printf(i ? " %08lx%08lx" : "%08lx%08lx", (unsigned long)(u >> 32),
                   (unsigned long)(u & 0xffffffffu));
        }
        putchar('\n');
    }
    if (version == 2) {
        CHECK(F(fmi2TerminateTYPE *, fmi2Terminate)(c));
        F(fmi2FreeInstanceTYPE *, fmi2FreeInstance)(c);
    } else {
        CHECK(F(fmi3TerminateTYPE *, fmi3Terminate)(c));
        F(fmi3FreeInstanceTYPE *, fmi3FreeInstance)(c);
    }
    if (inputs) fclose(inputs);
    return fflush(stdout) == 0 ? 0 : 1;
}

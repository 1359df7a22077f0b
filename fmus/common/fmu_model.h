/*
 * flexobs FMU framework -- the interface between ONE model file and the FMI front ends.
 *
 * A model file (fmus/<name>/model.c) includes this header FIRST, before any system header,
 * and defines the six model_* callbacks declared below.  It knows its equations, not FMI:
 * the state machine, time keeping, clocks, argument checks, logging and FMU-state handling
 * live in fmu_*.c, fmi3_api.c and fmi2_api.c.  See fmus/README.md.
 *
 * ModelData (the model's whole instance data) is generated from description.toml into
 * model_vars.h: one field per FMI variable (arrays for families such as Phi[i,j]) plus the
 * [[internal]] fields.  It is a plain struct without pointers, so that an FMU state is a copy.
 */
#ifndef FMU_MODEL_H
#define FMU_MODEL_H

/* Results must not depend on the compiler's whims: no fused multiply-add contraction, also when
 * an importer rebuilds the source FMU with its own flags (fmpy's CMake template does not pass
 * -ffp-contract=off).  This must precede every system header, hence "include this first". */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#elif defined(_MSC_VER)
#pragma fp_contract(off)
#endif

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "model_vars.h" /* generated: ModelData, MODEL_TS, MODEL_SUBSTEPS, ... */

/* Framework and model symbols stay inside the shared library: two different FMUs loaded in one
 * process must never bind each other's model_tick.  Only the fmi2* / fmi3* entry points (marked
 * by the FMI headers) are exported. */
#if defined(__GNUC__)
#define FMU_HIDDEN __attribute__((visibility("hidden")))
#define FMU_PRINTF(fmt, args) __attribute__((format(printf, fmt, args)))
#else
#define FMU_HIDDEN
#define FMU_PRINTF(fmt, args)
#endif

/* Length of one internal sub-step h = Ts / MODEL_SUBSTEPS [s]. */
#define MODEL_H (MODEL_TS / (double)MODEL_SUBSTEPS)

/* Where the FMU is in time.  Time is an integer count, never an accumulated float:
 * t = tick * MODEL_TS + substep * MODEL_H. */
typedef struct {
    int64_t tick;    /* k: index of the last tick at or before t (t_k = k * Ts) */
    int32_t substep; /* s: sub-steps done since t_k, 0 <= s < MODEL_SUBSTEPS */
    double time;     /* t [s], computed from tick and substep */
} FmuTime;

/* A buffer for a model's error message, so that a reason can name values. */
#define FMU_MSG_SIZE 512
typedef struct {
    char text[FMU_MSG_SIZE];
} FmuMsg;

/* Formats into msg and returns msg->text: `return fmu_msgf(msg, "K22 = %g must be > 0", K22);` */
FMU_HIDDEN const char *fmu_msgf(FmuMsg *msg, const char *fmt, ...) FMU_PRINTF(2, 3);

/* ----------------------------------------------------------------------------------------------
 * The model callbacks.  All get the instance's ModelData; none may keep pointers or globals.
 * Callbacks returning `const char *` return NULL on success, else the reason (a static string or
 * fmu_msgf(msg, ...)); the framework then returns Error and logs the reason.
 * --------------------------------------------------------------------------------------------*/

/* Are the parameters acceptable?  Called at exitInitializationMode, before outputs are computed
 * in Initialization Mode, and after a tunable parameter changes (the change is then undone if the
 * model refuses it).  Must not modify anything. */
FMU_HIDDEN const char *model_validate(const ModelData *m, FmuMsg *msg);

/* Can the model run from this restored FMU state (fmi*SetFMUState, fmi*DeserializeFMUState)?
 * Called only for a state whose model was initialized and which can run (Initialization, Event
 * or Step Mode), after its parameters and inputs passed the checks of a set and model_validate:
 * checks what model_initialize, model_tick and model_continuous_step leave behind (indices and
 * counters in range, floats finite where the equations need them).  A state is a byte blob an
 * importer may have stored anywhere: nothing in it may crash the model.  Must not modify
 * anything. */
FMU_HIDDEN const char *model_validate_state(const ModelData *m, FmuMsg *msg);

/* Sets the initial state (and [[internal]] fields) from the parameters and start values.
 * Called once the parameters are valid; must be idempotent (it may be called more than once in
 * Initialization Mode when parameters change there). */
FMU_HIDDEN void model_initialize(ModelData *m);

/* Recomputes ALL outputs (and locals) from the state and the current inputs at time `now`.
 * Must be a pure function of (state, inputs, parameters): the framework calls it lazily,
 * whenever an input changed or the state advanced and someone reads an output, and before
 * every tick.  Randomness belongs in the state and advances in model_tick. */
FMU_HIDDEN void model_outputs(ModelData *m, const FmuTime *now);

/* The clocked discrete update at tick now->tick (now->substep == 0).  The inputs are those set
 * at this tick and the outputs have just been computed from them (model_outputs). */
FMU_HIDDEN const char *model_tick(ModelData *m, const FmuTime *now, FmuMsg *msg);

#if defined(MODEL_SCHEDULE_TICKS)
/* The second clocked update, `schedule` (description.toml [model] schedule_ticks), at tick
 * now->tick with the inputs of that instant: FMI 3 runs it when the importer activates the
 * clock `schedule`, before model_tick when `tick` fires at the same instant; FMI 2 and FMI 3
 * without clocks run it inside every tick that is a multiple of MODEL_SCHEDULE_TICKS, before
 * model_tick.  It may change the state, not the outputs of the tick. */
FMU_HIDDEN const char *model_schedule(ModelData *m, const FmuTime *now, FmuMsg *msg);
#endif

/* Advances the continuous state from now->time to now->time + h (h == MODEL_H) inside
 * [t_k, t_k + Ts]; now->substep tells which of the MODEL_SUBSTEPS sub-steps this is.
 * A purely discrete model declares substeps = 1 and does nothing here. */
FMU_HIDDEN const char *model_continuous_step(ModelData *m, const FmuTime *now, double h,
                                             FmuMsg *msg);

#endif /* FMU_MODEL_H */

/*
 * flexobs FMU framework -- the FMI-version independent core.
 *
 * The core owns the instance: mode (state machine), integer time, the tick clock, variable
 * access through the generated table, argument checks, logging and the FMU state, one file per
 * concern: fmu_core.c (state machine, initialization, outputs), fmu_log.c (messages),
 * fmu_time.c (time and the tick grid), fmu_registry.c (live instances: create, reset, free),
 * fmu_access.c (get/set and value checks), fmu_step.c (clocks and stepping), fmu_state.c (FMU
 * state and its validation), fmu_me.c (Model Exchange), fmu_packed.c (String parameters that
 * carry double arrays); fmu_internal.h is what they share.
 * The front ends fmi3_api.c and fmi2_api.c translate the FMI C API onto it and check which
 * calls are allowed in which mode.  Nothing here knows a model; nothing here includes an FMI
 * header.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include "fmu_model.h"

typedef enum { FMU_OK = 0, FMU_WARNING = 1, FMU_DISCARD = 2, FMU_ERROR = 3, FMU_FATAL = 4 } FmuStatus;

typedef enum { FMU_FLOAT64 = 1, FMU_INT32 = 2, FMU_BOOLEAN = 3, FMU_STRING = 4 } FmuType;
typedef enum { FMU_PARAMETER = 1, FMU_INPUT = 2, FMU_OUTPUT = 3, FMU_LOCAL = 4 } FmuCausality;
typedef enum { FMU_FIXED = 1, FMU_TUNABLE = 2, FMU_DISCRETE = 3, FMU_CONTINUOUS = 4 } FmuVariability;

/* One array a String parameter carries (fmu_packed.c): count doubles at offset in ModelData. */
typedef struct {
    size_t offset;
    size_t count;
} FmuPack;

/* One scalar FMI variable; the table is generated from description.toml into model_vars.c. */
typedef struct {
    uint32_t vr;
    const char *name;
    uint8_t type;        /* FmuType */
    uint8_t causality;   /* FmuCausality */
    uint8_t variability; /* FmuVariability */
    bool clocked;        /* clocked by the input clock `tick` (FMI 3) */
    size_t offset;       /* offsetof(ModelData, field) */
    bool has_min;
    double min;
    bool has_max;
    double max;
    const FmuPack *packs; /* a String: the arrays it carries (else NULL) */
    uint32_t npacks;
    uint32_t slot;        /* a String: its buffer for get, 0..MODEL_NUM_STRINGS-1 */
} FmuVariable;

FMU_HIDDEN extern const FmuVariable fmu_variables[MODEL_NUM_VARIABLES];
/* FMI 3 only: Float64 array variables of packed tables (references MODEL_VR_ARRAYS...); an
 * array's packs[0].count is its number of elements (a scalar's packs is NULL) */
FMU_HIDDEN extern const FmuVariable fmu_arrays[MODEL_NUM_ARRAYS + 1];
/* indices into fmu_variables of the Float64 outputs and locals (one spare entry: C has no
 * zero-length arrays) */
FMU_HIDDEN extern const uint32_t fmu_calculated_f64[MODEL_NUM_CALCULATED_F64 + 1];
FMU_HIDDEN void fmu_set_start_values(ModelData *m);

/* Modes (bit masks, so that a front end lists the modes a call is allowed in). */
enum {
    FMU_INSTANTIATED = 1 << 0,
    FMU_INIT = 1 << 1,        /* Initialization Mode */
    FMU_EVENT = 1 << 2,       /* FMI 3 Event Mode */
    FMU_STEP = 1 << 3,        /* FMI 3 Step Mode, FMI 2 slaveInitialized / stepComplete */
    FMU_TERMINATED = 1 << 4,  /* after terminate; FMI 3 also after any Error */
    FMU_ERROR_STATE = 1 << 5, /* FMI 2 "error" state, after any fmi2Error */
    FMU_ANY_MODE = 0x3F
};

/* Everything that makes up the FMU state: what fmi*GetFMUState copies. */
typedef struct {
    int32_t mode;
    int32_t substep;      /* sub-steps done since t_k */
    int64_t tick;         /* k */
    int64_t tick_done;    /* last tick whose discrete update ran */
    int64_t start_tick;   /* startTime / Ts */
    int32_t clock_active; /* FMI 3: tick activated by fmi3SetClock, not yet updated */
    int32_t outputs_dirty;
    int32_t initialized;  /* model_initialize ran with the current parameters */
    int32_t stop_defined;
    double stop_time;
#if defined(MODEL_NX)
    double me_time; /* Model Exchange: t set by fmi*SetTime; tick/substep are the segment start */
#endif
    ModelData model;
#if defined(MODEL_SCHEDULE_TICKS) /* after the model: its offset is the same in every FMU */
    int64_t schedule_done;   /* tick of the last schedule that ran */
    int32_t schedule_active; /* FMI 3: clock schedule activated, not yet updated */
#endif
} FmuState;

struct FmuInstance;
typedef void (*FmuEmit)(const struct FmuInstance *inst, FmuStatus status, const char *category,
                        const char *message);
typedef void (*FmuGenericFunction)(void);
typedef void *(*FmuAlloc)(size_t nobj, size_t size);
typedef void (*FmuDealloc)(void *obj);

typedef struct FmuInstance {
    FmuState s;
    int fmi_version;      /* 2 or 3 */
    bool clocks;          /* FMI 3 with the input clock `tick` (MODEL_FMI3_CLOCKS); else the
                           * fixed-step flavour: a tick per Ts inside doStep, as in FMI 2 */
    bool event_mode_used; /* FMI 3 eventModeUsed: Event Mode after exitInitializationMode */
    int error_mode;       /* mode entered on Error: FMU_TERMINATED (3) or FMU_ERROR_STATE (2) */
    char *name;
    FmuEmit emit;                       /* front end: forwards a message to the importer */
    FmuGenericFunction importer_logger; /* the importer's callback, cast back by the front end */
    void *importer_env;
    bool logging_on;
    bool log_events;     /* category logEvents enabled (debug trace) */
    FmuAlloc alloc;
    FmuDealloc dealloc;
    FmuMsg msg;          /* scratch for model messages */
    char *strings;       /* MODEL_NUM_STRINGS buffers of MODEL_STRING_CHARS: what get returns */
    char logbuf[1024];
} FmuInstance;

/* Creation; returns NULL (after logging through emit) on a bad name or instantiation token. */
FMU_HIDDEN FmuInstance *fmu_create(const char *fn, const char *name, const char *token,
                                   int fmi_version, FmuEmit emit, FmuGenericFunction logger,
                                   void *env, bool logging_on, FmuAlloc alloc, FmuDealloc dealloc);
/* Frees a live instance; a freed handle or one that never was an instance is ignored (freeing
 * twice is undefined in FMI: here it is harmless). */
FMU_HIDDEN void fmu_destroy(void *handle);

/* The registry of live instances (see fmu_registry.c): slots in buckets by a hash of the address,
 * written under a lock by fmu_create and fmu_destroy, read without one by fmu_instance. */
#define FMU_REG_BUCKETS 256 /* 16 kB per loaded FMU binary */
#define FMU_REG_SLOTS 8     /* one cache line; more live instances in a bucket are spilled */
FMU_HIDDEN extern FmuInstance *fmu_reg_slots[FMU_REG_BUCKETS][FMU_REG_SLOTS];
FMU_HIDDEN extern size_t fmu_reg_spilled; /* instances in the spill list */
FMU_HIDDEN FmuInstance *fmu_reg_find_spilled(const void *handle);

#if defined(__GNUC__) || defined(__clang__)
#define FMU_LOAD_RELAXED(T, lvalue) __atomic_load_n(&(lvalue), __ATOMIC_RELAXED)
#define FMU_STORE_RELAXED(T, lvalue, v) __atomic_store_n(&(lvalue), (v), __ATOMIC_RELAXED)
#else /* MSVC: an aligned, pointer-sized volatile access is single-copy atomic */
#define FMU_LOAD_RELAXED(T, lvalue) (*(T volatile *)&(lvalue))
#define FMU_STORE_RELAXED(T, lvalue, v) (*(T volatile *)&(lvalue) = (v))
#endif
#if defined(_MSC_VER)
#define FMU_INLINE static __inline
#else
#define FMU_INLINE static inline
#endif

FMU_INLINE FmuInstance **fmu_reg_bucket(const void *handle) {
    /* Fibonacci hashing: the top bits of the product mix all bits of the address */
    const uint64_t h = (uint64_t)(uintptr_t)handle * UINT64_C(0x9E3779B97F4A7C15);
    return fmu_reg_slots[h >> 56]; /* 2^8 = FMU_REG_BUCKETS */
}

/* The live instance behind an importer's handle; NULL for NULL, a freed handle or one that never
 * was an instance.  Reads the registry only, never the handle's memory.  Inline and lock-free:
 * every entry point calls it (about 30 calls per tick of the clocked system). */
FMU_INLINE FmuInstance *fmu_instance(const void *handle) {
    FmuInstance **b;
    int i;
    if (!handle) return NULL;
    b = fmu_reg_bucket(handle);
    for (i = 0; i < FMU_REG_SLOTS; i++)
        if (FMU_LOAD_RELAXED(FmuInstance *, b[i]) == handle) return (FmuInstance *)handle;
    return FMU_LOAD_RELAXED(size_t, fmu_reg_spilled) == 0 ? NULL : fmu_reg_find_spilled(handle);
}

/* Logging.  Errors are always forwarded; debug messages only with logging on (logEvents). */
FMU_HIDDEN FmuStatus fmu_fail(FmuInstance *inst, const char *fmt, ...) FMU_PRINTF(2, 3);
FMU_HIDDEN void fmu_log_debug(FmuInstance *inst, const char *fmt, ...) FMU_PRINTF(2, 3);
/* the debug trace: arguments evaluated only when logEvents is on (it is off in every tick) */
#define fmu_debug(inst, ...)                                                                     \
    do {                                                                                        \
        if ((inst)->logging_on && (inst)->log_events) fmu_log_debug((inst), __VA_ARGS__);       \
    } while (0)
FMU_HIDDEN FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *fn, bool on,
                                           size_t n, const char *const categories[]);

/* State machine: true if the current mode is in `modes`, else logs
 * "<fn> called in state <mode> (allowed in: ...)", enters the error mode and returns false. */
FMU_HIDDEN bool fmu_allowed(FmuInstance *inst, const char *fn, int modes);
FMU_HIDDEN const char *fmu_mode_name(const FmuInstance *inst, int mode);
FMU_HIDDEN FmuStatus fmu_unsupported(FmuInstance *inst, const char *fn);
FMU_HIDDEN FmuStatus fmu_no_variables_of_type(FmuInstance *inst, const char *fn,
                                              const char *type_name, const uint32_t vr[],
                                              size_t nvr);

FMU_HIDDEN double fmu_time(const FmuInstance *inst);
FMU_HIDDEN FmuStatus fmu_reset(FmuInstance *inst);
FMU_HIDDEN FmuStatus fmu_setup_experiment(FmuInstance *inst, const char *fn, double start,
                                          bool stop_defined, double stop);
FMU_HIDDEN FmuStatus fmu_enter_initialization(FmuInstance *inst, const char *fn);
FMU_HIDDEN FmuStatus fmu_exit_initialization(FmuInstance *inst, const char *fn);
FMU_HIDDEN FmuStatus fmu_terminate(FmuInstance *inst, const char *fn);

/* Variable access.  `values` is double[] (Float64), int32_t[] / int[] (Int32: FMI 3 / FMI 2),
 * bool[] / int[] (Boolean: FMI 3 / FMI 2) or const char *[] (String; a get's strings stay valid
 * until the next get); nvalues must equal nvr (all variables are scalars).
 * A set checks every value first and takes none if one is refused. */
FMU_HIDDEN FmuStatus fmu_get(FmuInstance *inst, const char *fn, FmuType type, const uint32_t vr[],
                             size_t nvr, void *values, size_t nvalues);
FMU_HIDDEN FmuStatus fmu_set(FmuInstance *inst, const char *fn, FmuType type, const uint32_t vr[],
                             size_t nvr, const void *values, size_t nvalues);

/* Packed tables (fmu_packed.c, flexobs/packed.py): a String that carries double arrays.  The
 * check gives NULL if s is a value of v (the reason in I->msg otherwise); decode writes it into
 * m; encode writes m's arrays as v's value into out (MODEL_STRING_CHARS bytes). */
FMU_HIDDEN const char *fmu_pack_check(FmuInstance *I, const FmuVariable *v, const char *s);
FMU_HIDDEN void fmu_pack_decode(const FmuVariable *v, const char *s, ModelData *m);
FMU_HIDDEN void fmu_pack_encode(const FmuVariable *v, const ModelData *m, char *out);
FMU_HIDDEN size_t fmu_pack_chars(const FmuVariable *v); /* the encoding's length with NUL */

/* FMI 3 clock and event handling (the input clock `tick`). */
FMU_HIDDEN FmuStatus fmu_enter_event_mode(FmuInstance *inst, const char *fn);
FMU_HIDDEN FmuStatus fmu_set_clocks(FmuInstance *inst, const char *fn, const uint32_t vr[],
                                    size_t nvr, const bool active[]);
FMU_HIDDEN FmuStatus fmu_get_clocks(FmuInstance *inst, const char *fn, const uint32_t vr[],
                                    size_t nvr, bool active[]);
FMU_HIDDEN FmuStatus fmu_check_clock_refs(FmuInstance *inst, const char *fn, const uint32_t vr[],
                                          size_t nvr);
/* the interval of an input clock (checked by fmu_check_clock_refs) in ticks: 1 for `tick`,
 * MODEL_SCHEDULE_TICKS for `schedule` */
FMU_HIDDEN uint64_t fmu_clock_ticks(uint32_t vr);
FMU_HIDDEN FmuStatus fmu_update_discrete_states(FmuInstance *inst, const char *fn);
FMU_HIDDEN FmuStatus fmu_enter_step_mode(FmuInstance *inst, const char *fn);
/* FMI 3 doStep: whole sub-steps, never across an unhandled tick. */
FMU_HIDDEN FmuStatus fmu_do_step(FmuInstance *inst, const char *fn, double t, double h);
/* FMI 2 doStep: exactly one tick (the discrete update at t_k) plus its sub-steps. */
FMU_HIDDEN FmuStatus fmu_do_tick_step(FmuInstance *inst, const char *fn, double t, double h);
/* FMI 3 doStep without clocks: h = n*Ts, n >= 1 ticks (each as fmu_do_tick_step), inputs held. */
FMU_HIDDEN FmuStatus fmu_do_ticks(FmuInstance *inst, const char *fn, double t, double h);

/* FMU state: a copy of FmuState; serialized = fixed header + FmuState. */
FMU_HIDDEN FmuStatus fmu_get_state(FmuInstance *inst, const char *fn, void **state);
FMU_HIDDEN FmuStatus fmu_set_state(FmuInstance *inst, const char *fn, const void *state);
FMU_HIDDEN FmuStatus fmu_free_state(FmuInstance *inst, const char *fn, void **state);
FMU_HIDDEN size_t fmu_serialized_size(void);
FMU_HIDDEN FmuStatus fmu_serialize(FmuInstance *inst, const char *fn, const void *state,
                                   uint8_t *buffer, size_t size);
FMU_HIDDEN FmuStatus fmu_deserialize(FmuInstance *inst, const char *fn, const uint8_t *buffer,
                                     size_t size, void **state);

#if defined(MODEL_NX)
/* ---- Model Exchange (FMI 2.0 Sec. 3, FMI 3.0 Sec. 3): the flavour whose generated
 * model_vars.h defines MODEL_NX, the number of continuous states.  Continuous-Time Mode is the
 * mode bit FMU_STEP.  Time events lie on the sub-step grid k*Ts + s*h: the ticks (the clocked
 * discrete update of CS: model_outputs samples, model_tick latches) and the sub-step boundaries
 * at which model_me_event says the right-hand side switches.  Between two events the model's
 * continuous-time behaviour is the one of the segment that began at the last event. */

/* The model's side (fmus/<name>/model.c, compiled only when MODEL_NX is defined). */
FMU_HIDDEN void model_me_get_states(const ModelData *m, double x[]);
FMU_HIDDEN void model_me_set_states(ModelData *m, const double x[]);
/* dx/dt at now->time in the segment that began at sub-step now->substep of tick now->tick */
FMU_HIDDEN void model_me_derivatives(const ModelData *m, const FmuTime *now, double dx[]);
/* the continuous outputs and locals between events (model_outputs computes them all at ticks) */
FMU_HIDDEN void model_me_outputs(ModelData *m, const FmuTime *now);
/* does the right-hand side switch at the boundary before sub-step `substep` (1..SUBSTEPS-1)? */
FMU_HIDDEN bool model_me_event(const ModelData *m, int32_t substep);

FMU_HIDDEN FmuStatus fmu_me_setup_time(FmuInstance *inst);
FMU_HIDDEN FmuStatus fmu_me_exit_initialization(FmuInstance *inst, const char *fn);
FMU_HIDDEN FmuStatus fmu_me_set_time(FmuInstance *inst, const char *fn, double t);
FMU_HIDDEN FmuStatus fmu_me_set_states(FmuInstance *inst, const char *fn, const double x[],
                                       size_t nx);
FMU_HIDDEN FmuStatus fmu_me_get_states(FmuInstance *inst, const char *fn, double x[], size_t nx);
FMU_HIDDEN FmuStatus fmu_me_get_derivatives(FmuInstance *inst, const char *fn, double dx[],
                                            size_t nx);
FMU_HIDDEN FmuStatus fmu_me_get_nominals(FmuInstance *inst, const char *fn, double x[],
                                         size_t nx);
FMU_HIDDEN FmuStatus fmu_me_check_no_indicators(FmuInstance *inst, const char *fn, size_t ni);
/* Event Mode: handles every event due at the current time; *next = the next time event */
FMU_HIDDEN FmuStatus fmu_me_update(FmuInstance *inst, const char *fn, double *next);
FMU_HIDDEN FmuStatus fmu_me_enter_continuous_time(FmuInstance *inst, const char *fn);
#endif

#endif /* FMU_CORE_H */

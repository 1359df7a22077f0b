/*
 * Times one model's per-tick arithmetic -- model_outputs(), model_tick() and, for a continuous
 * model, its MODEL_SUBSTEPS calls of model_continuous_step(): the code an FMU runs at every
 * tick, without the FMI layer -- over many iterations (observer_cost.py, cosim.py).
 *
 * Built per model against its fmus/<name>/model.c and the generated model_vars.[ch] with the
 * FMUs' own flags (-std=c99 -O2 -ffp-contract=off); model.c is a separate translation unit
 * and there is no LTO, so nothing is inlined into or optimised out of the timed loop.
 *
 * A model with a second clock (MODEL_SCHEDULE_TICKS: the Observer's `schedule`) runs
 * model_schedule() before every MODEL_SCHEDULE_TICKS-th tick, as its clockless flavours do.
 *
 * Usage: harness PARAMS INPUTS ITERATIONS REPEATS [schedule]
 *   PARAMS: lines "name value" (FMI variable names: n, Phi[1,2], coulomb, ...)
 *   INPUTS: a first line of input names, then rows of values, cycled through
 *   schedule: time model_schedule() alone, once per iteration (the cost of one update)
 * Prints: "ns_per_tick <min over repeats> <median> ns_empty <the same loop without the model
 * calls> checksum <sum of the Float64 outputs at the end>".
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */

#include "fmu_core.h" /* includes fmu_model.h first, as a model file must */

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static const FmuVariable *find(const char *name) {
    unsigned i;
    for (i = 0; i < MODEL_NUM_VARIABLES; i++)
        if (fmu_variables[i].name && strcmp(fmu_variables[i].name, name) == 0)
            return &fmu_variables[i];
    return NULL;
}

static void set(ModelData *m, const FmuVariable *v, double x) {
    char *p = (char *)m + v->offset;
    switch (v->type) {
    case FMU_FLOAT64: *(double *)p = x; break;
    case FMU_INT32: *(int32_t *)p = (int32_t)x; break;
    default: *(bool *)p = x != 0.0; break;
    }
}

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#define MAX_IN 8
#define MAX_ROWS 100000

int main(int argc, char **argv) {
    static ModelData model;
    static double rows[MAX_ROWS][MAX_IN];
    ModelData *m = &model;
    FmuMsg msg;
    FmuTime now = {0, 0, 0.0};
    size_t in_off[MAX_IN];
    int n_in = 0, n_rows = 0, r, reps;
    long iters, it;
    double best = 1e300, empty = 1e300, times[64], checksum = 0.0;
    char name[128];
    static char line[1 << 16]; /* a packed table (String) takes one line of ~35 kB */
    FILE *f;
    const char *err;

    int schedule_only = 0;
    if (argc == 6 && strcmp(argv[5], "schedule") == 0) schedule_only = 1;
    if (argc != 5 && !schedule_only) {
        fprintf(stderr, "usage: %s PARAMS INPUTS ITERATIONS REPEATS [schedule]\n", argv[0]);
        return 2;
    }
#if !defined(MODEL_SCHEDULE_TICKS)
    if (schedule_only) {
        fprintf(stderr, "this model has no clock schedule\n");
        return 2;
    }
#endif
    iters = atol(argv[3]);
    reps = atoi(argv[4]);
    if (reps < 1 || reps > 64 || iters < 1) return 2;

    fmu_set_start_values(m);
    if (!(f = fopen(argv[1], "r"))) return 3;
    while (fgets(line, sizeof line, f)) {
        double x;
        const FmuVariable *v;
        if (sscanf(line, "%127s", name) != 1) continue;
        if (!(v = find(name))) {
            fprintf(stderr, "no variable %s\n", name);
            return 3;
        }
        if (v->type == FMU_STRING) { /* "name" or "name VALUE": packed tables (fmu_packed.c) */
            char *value = line + strlen(name);
            value[strcspn(value, "\r\n")] = '\0';
            while (*value == ' ') value++;
            if (*value && strlen(value) + 1 != fmu_pack_chars(v)) {
                fprintf(stderr, "%s: not a packed table of this model\n", name);
                return 3;
            }
            fmu_pack_decode(v, value, m);
            continue;
        }
        if (sscanf(line, "%127s %lf", name, &x) != 2) continue;
        set(m, v, x);
    }
    fclose(f);
    if ((err = model_validate(m, &msg)) != NULL) {
        fprintf(stderr, "parameters refused: %s\n", err);
        return 3;
    }
    model_initialize(m);

    if (!(f = fopen(argv[2], "r")) || !fgets(line, sizeof line, f)) return 4;
    {
        char *tok = strtok(line, " \t\r\n");
        for (; tok && n_in < MAX_IN; tok = strtok(NULL, " \t\r\n")) {
            const FmuVariable *v = find(tok);
            if (!v || v->type != FMU_FLOAT64) {
                fprintf(stderr, "no Float64 input %s\n", tok);
                return 4;
            }
            in_off[n_in++] = v->offset;
        }
    }
    while (n_rows < MAX_ROWS && fgets(line, sizeof line, f)) {
        char *p = line, *end;
        int j;
        for (j = 0; j < n_in; j++, p = end) rows[n_rows][j] = strtod(p, &end);
        n_rows++;
    }
    fclose(f);
    if (n_rows == 0) return 4;

    for (r = 0; r < reps; r++) {
        double t0, t1;
        int row = 0, j;
        /* the loop without the model calls: input stores and the row counter */
        t0 = now_s();
        for (it = 0; it < iters; it++) {
            for (j = 0; j < n_in; j++) *(volatile double *)((char *)m + in_off[j]) = rows[row][j];
            if (++row == n_rows) row = 0;
        }
        t1 = now_s();
        if (t1 - t0 < empty) empty = t1 - t0;
        row = 0;
        t0 = now_s();
        for (it = 0; it < iters; it++) {
            for (j = 0; j < n_in; j++) *(double *)((char *)m + in_off[j]) = rows[row][j];
            if (++row == n_rows) row = 0;
            now.tick = it;
            now.substep = 0;
#if defined(MODEL_SCHEDULE_TICKS)
            if (schedule_only || it % MODEL_SCHEDULE_TICKS == 0) {
                if ((err = model_schedule(m, &now, &msg)) != NULL) {
                    fprintf(stderr, "model_schedule: %s\n", err);
                    return 5;
                }
                if (schedule_only) continue;
            }
#endif
            model_outputs(m, &now);
            if ((err = model_tick(m, &now, &msg)) != NULL) {
                fprintf(stderr, "model_tick: %s\n", err);
                return 5;
            }
#if MODEL_SUBSTEPS > 1 /* a continuous model: its sub-steps to t_k + Ts */
            for (now.substep = 0; now.substep < MODEL_SUBSTEPS; now.substep++)
                if ((err = model_continuous_step(m, &now, MODEL_H, &msg)) != NULL) {
                    fprintf(stderr, "model_continuous_step: %s\n", err);
                    return 5;
                }
#endif
        }
        t1 = now_s();
        times[r] = t1 - t0;
        if (times[r] < best) best = times[r];
    }
    { /* every Float64 output, so that the result is visibly used */
        unsigned i;
        for (i = 0; i < MODEL_NUM_VARIABLES; i++)
            if (fmu_variables[i].causality == FMU_OUTPUT && fmu_variables[i].type == FMU_FLOAT64)
                checksum += *(const double *)((const char *)m + fmu_variables[i].offset);
    }
    qsort(times, (size_t)reps, sizeof times[0], cmp);
    printf("ns_per_tick %.3f %.3f ns_empty %.3f checksum %.17g\n", 1e9 * best / (double)iters,
           1e9 * times[reps / 2] / (double)iters, 1e9 * empty / (double)iters, checksum);
    return 0;
}

/* DisturbanceObserver: z(k+1) = A z + B e, d_hat = C z (paper Sec. 5.2; ARCHITECTURE Sec. 3).
 * Strictly proper: d_hat(k) never sees e(k). Mirrors flexobs.reference.DisturbanceObserver. */
#include "fmu_model.h"

#include <math.h>

#define NDO 9

const char *model_validate(const ModelData *m, FmuMsg *msg) {
    const int n = m->n_do;
    int i, j;
    if (n < 0 || n > NDO) return fmu_msgf(msg, "n_do = %d must lie in 0..%d", n, NDO);
    for (i = 0; i < NDO; i++) {
        const double b = m->B_do[i], c = m->C_do[i];
        if (!(fabs(b) < INFINITY && fabs(c) < INFINITY))
            return fmu_msgf(msg, "B_do[%d] or C_do[%d] is not finite", i + 1, i + 1);
        if (i >= n && (b != 0.0 || c != 0.0))
            return fmu_msgf(msg, "B_do[%d]/C_do[%d] lie beyond n_do = %d and must be 0", i + 1,
                            i + 1, n);
        for (j = 0; j < NDO; j++) {
            const double a = m->A_do[i][j];
            if (!(fabs(a) < INFINITY)) return fmu_msgf(msg, "A_do[%d,%d] = %g", i + 1, j + 1, a);
            if ((i >= n || j >= n) && a != 0.0)
                return fmu_msgf(msg, "A_do[%d,%d] = %g lies beyond n_do = %d and must be 0",
                                i + 1, j + 1, a, n);
        }
    }
    return NULL;
}

/* n_do is checked by model_validate; the state must be finite, 0 beyond n_do as
 * model_initialize leaves it (model_tick updates z[0..n_do) only). */
const char *model_validate_state(const ModelData *m, FmuMsg *msg) {
    int i;
    for (i = 0; i < NDO; i++) {
        if (!(fabs(m->z[i]) < INFINITY)) return fmu_msgf(msg, "z[%d] = %g", i + 1, m->z[i]);
        if (i >= m->n_do && m->z[i] != 0.0)
            return fmu_msgf(msg, "z[%d] = %g lies beyond n_do = %d and must be 0", i + 1,
                            m->z[i], m->n_do);
    }
    return NULL;
}

void model_initialize(ModelData *m) {
    int i;
    for (i = 0; i < NDO; i++) m->z[i] = 0.0;
}

void model_outputs(ModelData *m, const FmuTime *now) {
    double s = 0.0;
    int i;
    (void)now;
    for (i = 0; i < m->n_do; i++) s += m->C_do[i] * m->z[i];
    m->d_hat = s;
}

const char *model_tick(ModelData *m, const FmuTime *now, FmuMsg *msg) {
    const int n = m->n_do;
    double zn[NDO];
    int i, j;
    (void)now;
    (void)msg;
    for (i = 0; i < n; i++) {
        double s = 0.0;
        for (j = 0; j < n; j++) s += m->A_do[i][j] * m->z[j];
        zn[i] = s + m->B_do[i] * m->e;
    }
    for (i = 0; i < n; i++) m->z[i] = zn[i];
    return NULL;
}

const char *model_continuous_step(ModelData *m, const FmuTime *now, double h, FmuMsg *msg) {
    (void)m, (void)now, (void)h, (void)msg; /* purely discrete */
    return NULL;
}

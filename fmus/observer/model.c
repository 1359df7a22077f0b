/* Observer: the discrete link-velocity observer of ARCHITECTURE Sec. 3 (paper Eqs. (19), (27)).
 * Mirrors flexobs.reference.Observer. It knows its equations, not FMI. */
#include "fmu_model.h"

#include "fx_math.h"

#define NMAX 7

const char *model_validate(const ModelData *m, FmuMsg *msg) {
    const double *vecs[6] = {m->Gamma1, m->Gamma2, m->Gamma_d, m->Gamma_p, m->C, m->L};
    const char *names[6] = {"Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "C", "L"};
    int i, j, k;
    const int n = m->n;
    if (n < 4 || n > NMAX) return fmu_msgf(msg, "n = %d must be 4, 5, 6 or 7", n);
    if (m->comp_index < 1 || m->comp_index > n)
        return fmu_msgf(msg, "comp_index = %d must lie in 1..n = %d", m->comp_index, n);
    for (i = 0; i < NMAX; i++)
        for (j = 0; j < NMAX; j++) {
            double v = m->Phi[i][j];
            if (!(fabs(v) < INFINITY)) return fmu_msgf(msg, "Phi[%d,%d] = %g", i + 1, j + 1, v);
            if ((i >= n || j >= n) && v != 0.0)
                return fmu_msgf(msg, "Phi[%d,%d] = %g lies beyond n = %d and must be 0", i + 1,
                                j + 1, v, n);
        }
    for (k = 0; k < 6; k++)
        for (i = 0; i < NMAX; i++) {
            double v = vecs[k][i];
            if (!(fabs(v) < INFINITY)) return fmu_msgf(msg, "%s[%d] = %g", names[k], i + 1, v);
            if (i >= n && v != 0.0)
                return fmu_msgf(msg, "%s[%d] = %g lies beyond n = %d and must be 0", names[k],
                                i + 1, v, n);
        }
    if (!(m->Cw >= 0.0 && m->Cw < INFINITY)) return fmu_msgf(msg, "Cw = %g must be >= 0", m->Cw);
    if (!(fabs(m->g_sin22) < INFINITY && fabs(m->g_cos22) < INFINITY))
        return fmu_msgf(msg, "g_sin22 and g_cos22 must be finite");
    if (!(m->Ntr2 > 0.0 && m->Ntr2 < INFINITY))
        return fmu_msgf(msg, "Ntr2 = %g must be positive", m->Ntr2);
    return NULL;
}

/* n and comp_index are checked by model_validate; the estimate must be finite, 0 beyond n as
 * model_initialize leaves it (model_tick updates x[0..n) only). */
const char *model_validate_state(const ModelData *m, FmuMsg *msg) {
    int i;
    for (i = 0; i < NMAX; i++) {
        if (!(fabs(m->x[i]) < INFINITY)) return fmu_msgf(msg, "x[%d] = %g", i + 1, m->x[i]);
        if (i >= m->n && m->x[i] != 0.0)
            return fmu_msgf(msg, "x[%d] = %g lies beyond n = %d and must be 0", i + 1, m->x[i],
                            m->n);
    }
    if (!(fabs(m->u1) < INFINITY && fabs(m->u2) < INFINITY))
        return fmu_msgf(msg, "the past currents u1 = %g, u2 = %g must be finite", m->u1, m->u2);
    return NULL;
}

void model_initialize(ModelData *m) {
    int i;
    for (i = 0; i < NMAX; i++) m->x[i] = 0.0;
    m->u1 = 0.0;
    m->u2 = 0.0;
}

void model_outputs(ModelData *m, const FmuTime *now) {
    double y = 0.0;
    int i;
    (void)now;
    for (i = 0; i < m->n; i++) y += m->C[i] * m->x[i];
    m->q2m_hat = y;
    m->e = m->q2m - y; /* depends on q2m only */
    m->dq2_hat = m->x[0];
    for (i = 0; i < NMAX; i++) m->x_hat[i] = m->x[i];
}

const char *model_tick(ModelData *m, const FmuTime *now, FmuMsg *msg) {
    const int n = m->n;
    double d = m->d_hat, tp = m->tau_pred, xn[NMAX];
    int i, j;
    (void)now;
    (void)msg;
    if (m->coulomb) d = d - m->Cw * fx_atan(m->x[m->comp_index - 1]);
    if (m->g_sin22 != 0.0 || m->g_cos22 != 0.0) {
        double q2 = m->q2m / m->Ntr2; /* link angle as if rigid (Sec. 5) */
        tp = tp + m->g_sin22 * fx_sin(q2) + m->g_cos22 * fx_cos(q2);
    }
    for (i = 0; i < n; i++) {
        double s = 0.0;
        for (j = 0; j < n; j++) s += m->Phi[i][j] * m->x[j];
        xn[i] = s + m->Gamma1[i] * m->u1 + m->Gamma2[i] * m->u2 + m->Gamma_d[i] * d +
                m->Gamma_p[i] * tp + m->L[i] * m->e;
    }
    for (i = 0; i < n; i++) m->x[i] = xn[i];
    m->u2 = m->u1;
    m->u1 = m->Iref2;
    return NULL;
}

const char *model_continuous_step(ModelData *m, const FmuTime *now, double h, FmuMsg *msg) {
    (void)m, (void)now, (void)h, (void)msg; /* purely discrete */
    return NULL;
}

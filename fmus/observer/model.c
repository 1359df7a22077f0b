/* Observer: the discrete link-velocity observer of ARCHITECTURE Sec. 3 (paper Eqs. (19), (27)).
 * Mirrors flexobs.reference.Observer; with lpv on, flexobs.reference.lpv_observer.LPVObserver
 * (issue 18): model_schedule switches the matrices to the tables at q3 = q3m/Ntr3, model_tick
 * adds the measured motor-3 end of the link-3 spring.  It knows its equations, not FMI. */
#include "fmu_model.h"

#include "fx_math.h"

#define NMAX 7
#define GMAX 33 /* grid points of the LPV tables (description.toml: lpv_points <= 33) */
#define NVEC 7  /* the scheduled vectors: Gamma1, Gamma2, Gamma_d, Gamma_p, L, Gamma_w, Gamma_v */

/* the scheduled vectors' tables and working copies, in the reference's VECTORS order */
static const double *table_vec(const ModelData *m, int b, int g) {
    switch (b) {
    case 0: return m->Gamma1_lpv[g];
    case 1: return m->Gamma2_lpv[g];
    case 2: return m->Gamma_d_lpv[g];
    case 3: return m->Gamma_p_lpv[g];
    case 4: return m->L_lpv[g];
    case 5: return m->Gamma_w_lpv[g];
    default: return m->Gamma_v_lpv[g];
    }
}

static double *work_vec(ModelData *m, int b) {
    switch (b) {
    case 0: return m->Gamma1_s;
    case 1: return m->Gamma2_s;
    case 2: return m->Gamma_d_s;
    case 3: return m->Gamma_p_s;
    case 4: return m->L_s;
    case 5: return m->Gamma_w_s;
    default: return m->Gamma_v_s;
    }
}

static const char *const VEC_NAMES[NVEC] = {"Gamma1", "Gamma2", "Gamma_d", "Gamma_p",
                                            "L",      "Gamma_w", "Gamma_v"};

static const char *validate_lpv(const ModelData *m, FmuMsg *msg) {
    const int n = m->n;
    int g, i, j, b;
    if (!(m->Ntr3 > 0.0 && m->Ntr3 < INFINITY))
        return fmu_msgf(msg, "Ntr3 = %g must be positive", m->Ntr3);
    if (m->lpv_interpolation != 0 && m->lpv_interpolation != 1)
        return fmu_msgf(msg, "lpv_interpolation = %d must be 0 (linear) or 1 (nearest)",
                        (int)m->lpv_interpolation);
    if (m->lpv_points < 2 || m->lpv_points > GMAX)
        return fmu_msgf(msg, "lpv_points = %d must lie in 2..%d", (int)m->lpv_points, GMAX);
    if (!(fabs(m->lpv_q3_min) < INFINITY))
        return fmu_msgf(msg, "lpv_q3_min = %g must be finite", m->lpv_q3_min);
    if (!(m->lpv_q3_step > 0.0 && m->lpv_q3_step < INFINITY))
        return fmu_msgf(msg, "lpv_q3_step = %g must be > 0 (the q3 grid must increase)",
                        m->lpv_q3_step);
    if (!m->lpv) return NULL;
    /* the tables' finiteness is the framework's (every set is checked); beyond n they are 0 */
    for (g = 0; g < m->lpv_points; g++) {
        for (i = 0; i < NMAX; i++)
            for (j = 0; j < NMAX; j++)
                if ((i >= n || j >= n) && m->Phi_lpv[g][i][j] != 0.0)
                    return fmu_msgf(msg, "Phi_lpv[%d,%d,%d] = %g lies beyond n = %d and must be 0",
                                    g + 1, i + 1, j + 1, m->Phi_lpv[g][i][j], n);
        for (b = 0; b < NVEC; b++) {
            const double *v = table_vec(m, b, g);
            for (i = n; i < NMAX; i++)
                if (v[i] != 0.0)
                    return fmu_msgf(msg, "%s_lpv[%d,%d] = %g lies beyond n = %d and must be 0",
                                    VEC_NAMES[b], g + 1, i + 1, v[i], n);
        }
    }
    return NULL;
}

const char *model_validate(const ModelData *m, FmuMsg *msg) {
    const double *vecs[6] = {m->Gamma1, m->Gamma2, m->Gamma_d, m->Gamma_p, m->C, m->L};
    const char *names[6] = {"Gamma1", "Gamma2", "Gamma_d", "Gamma_p", "C", "L"};
    int i, j, k;
    const int n = m->n;
    if (n < 4 || n > NMAX) return fmu_msgf(msg, "n = %d must be 4, 5, 6 or 7", n);
    if (m->comp_index < 1 || m->comp_index > n)
        return fmu_msgf(msg, "comp_index = %d must lie in 1..n = %d", m->comp_index, n);
    if (m->coulomb_velocity != 0 && m->coulomb_velocity != 1)
        return fmu_msgf(msg, "coulomb_velocity = %d must be 0 (the estimate) or 1 (the encoder)",
                        (int)m->coulomb_velocity);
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
    return validate_lpv(m, msg);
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
    if (!(fabs(m->q2m1) < INFINITY) || (m->q2m1_set != 0 && m->q2m1_set != 1))
        return fmu_msgf(msg, "q2m(k-1) = %g must be finite and its flag %d 0 or 1", m->q2m1,
                        (int)m->q2m1_set);
    if (m->lpv) { /* the scheduled matrices: finite, 0 beyond n, as model_schedule leaves them */
        int j, b;
        if (!(fabs(m->theta1) < INFINITY))
            return fmu_msgf(msg, "theta(k-1) = %g must be finite", m->theta1);
        for (i = 0; i < NMAX; i++)
            for (j = 0; j < NMAX; j++) {
                const double v = m->Phi_s[i][j];
                if (!(fabs(v) < INFINITY) || ((i >= m->n || j >= m->n) && v != 0.0))
                    return fmu_msgf(msg, "scheduled Phi[%d,%d] = %g", i + 1, j + 1, v);
            }
        for (b = 0; b < NVEC; b++) {
            const double *v = work_vec((ModelData *)m, b);
            for (i = 0; i < NMAX; i++)
                if (!(fabs(v[i]) < INFINITY) || (i >= m->n && v[i] != 0.0))
                    return fmu_msgf(msg, "scheduled %s[%d] = %g", VEC_NAMES[b], i + 1, v[i]);
        }
    }
    return NULL;
}

/* The scheduled matrices start as the parameters Phi, ..., L (the design until the first
 * schedule) and without the spring anchor; the motor-3 angle starts at theta(-1) = 0. */
void model_initialize(ModelData *m) {
    int i, j;
    for (i = 0; i < NMAX; i++) m->x[i] = 0.0;
    m->u1 = 0.0;
    m->u2 = 0.0;
    m->q2m1 = 0.0;
    m->q2m1_set = 0;
    for (i = 0; i < NMAX; i++) {
        for (j = 0; j < NMAX; j++) m->Phi_s[i][j] = m->Phi[i][j];
        m->Gamma1_s[i] = m->Gamma1[i];
        m->Gamma2_s[i] = m->Gamma2[i];
        m->Gamma_d_s[i] = m->Gamma_d[i];
        m->Gamma_p_s[i] = m->Gamma_p[i];
        m->L_s[i] = m->L[i];
        m->Gamma_w_s[i] = 0.0;
        m->Gamma_v_s[i] = 0.0;
    }
    m->theta1 = 0.0;
}

/* The schedule (LPVObserver.schedule, ScheduleGrid.locate/interpolate, in their order of
 * operations): q3 = q3m/Ntr3, pos = (q3 - q3_min)/step clamped to [0, points-1]; nearest: row
 * floor(pos + 0.5); linear: rows i = min(floor(pos), points-2) and i+1, each entry
 * a + w (b - a) with w = pos - i.  pos >= 0, so the truncating cast is floor. */
const char *model_schedule(ModelData *m, const FmuTime *now, FmuMsg *msg) {
    const int n = m->n;
    const int last = m->lpv_points - 1;
    double q3, pos, w;
    int g, i, j, b;
    (void)now;
    (void)msg;
    if (!m->lpv) return NULL;
    q3 = m->q3m / m->Ntr3;
    pos = (q3 - m->lpv_q3_min) / m->lpv_q3_step;
    if (pos < 0.0) pos = 0.0;
    if (pos > (double)last) pos = (double)last;
    if (m->lpv_interpolation == 1) {
        g = (int)(pos + 0.5);
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) m->Phi_s[i][j] = m->Phi_lpv[g][i][j];
        for (b = 0; b < NVEC; b++) {
            const double *a = table_vec(m, b, g);
            double *v = work_vec(m, b);
            for (i = 0; i < n; i++) v[i] = a[i];
        }
        return NULL;
    }
    g = (int)pos;
    if (g > last - 1) g = last - 1;
    w = pos - (double)g;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) {
            const double a = m->Phi_lpv[g][i][j];
            m->Phi_s[i][j] = a + w * (m->Phi_lpv[g + 1][i][j] - a);
        }
    for (b = 0; b < NVEC; b++) {
        const double *a = table_vec(m, b, g), *c = table_vec(m, b, g + 1);
        double *v = work_vec(m, b);
        for (i = 0; i < n; i++) v[i] = a[i] + w * (c[i] - a[i]);
    }
    return NULL;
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
    const bool lpv = m->lpv;
    /* LPV: the scheduled matrices; else the parameters (today's observer, bit for bit) */
    const double(*Phi)[NMAX] = lpv ? m->Phi_s : m->Phi;
    const double *G1 = lpv ? m->Gamma1_s : m->Gamma1, *G2 = lpv ? m->Gamma2_s : m->Gamma2;
    const double *Gd = lpv ? m->Gamma_d_s : m->Gamma_d, *Gp = lpv ? m->Gamma_p_s : m->Gamma_p;
    const double *L = lpv ? m->L_s : m->L;
    double d = m->d_hat, tp = m->tau_pred, xn[NMAX];
    int i, j;
    (void)now;
    (void)msg;
    if (m->coulomb) { /* Eq. (27) at the estimate, or at the encoder's velocity (issue 17) */
        double v = m->x[m->comp_index - 1];
        if (m->coulomb_velocity == 1) v = m->q2m1_set ? (m->q2m - m->q2m1) / MODEL_TS : 0.0;
        d = d - m->Cw * fx_atan(v);
    }
    if (m->g_sin22 != 0.0 || m->g_cos22 != 0.0) {
        double q2 = m->q2m / m->Ntr2; /* link angle as if rigid (Sec. 5) */
        tp = tp + m->g_sin22 * fx_sin(q2) + m->g_cos22 * fx_cos(q2);
    }
    for (i = 0; i < n; i++) {
        double s = 0.0;
        for (j = 0; j < n; j++) s += Phi[i][j] * m->x[j];
        xn[i] = s + G1[i] * m->u1 + G2[i] * m->u2 + Gd[i] * d + Gp[i] * tp + L[i] * m->e;
    }
    if (lpv) { /* the link-3 spring's measured motor end, added last to each row */
        const double theta = m->q3m / m->Ntr3;
        const double dd = theta - m->theta1;
        const double dtheta = dd / MODEL_TS, thetabar = theta + 0.5 * dd;
        for (i = 0; i < n; i++)
            xn[i] = xn[i] + (m->Gamma_w_s[i] * thetabar + m->Gamma_v_s[i] * dtheta);
        m->theta1 = theta;
    }
    for (i = 0; i < n; i++) m->x[i] = xn[i];
    m->u2 = m->u1;
    m->u1 = m->Iref2;
    m->q2m1 = m->q2m;
    m->q2m1_set = 1;
    return NULL;
}

const char *model_continuous_step(ModelData *m, const FmuTime *now, double h, FmuMsg *msg) {
    (void)m, (void)now, (void)h, (void)msg; /* purely discrete */
    return NULL;
}

/* Excitation: Iref2(k) as a pure function of the tick (paper Sec. 6; ARCHITECTURE Sec. 3), and
 * with axis3_sweep Iref3(k) of the axis-3 sweep (issue 18). Mirrors flexobs.reference.Excitation
 * and flexobs.reference.axis3_sweep operation for operation. */
#include "fmu_model.h"

#include "fx_math.h"
#include "fx_rng.h"

#define TWO_PI 0x1.921fb54442d18p+2
#define NYQUIST (0.5 / MODEL_TS)
/* multisine ticks per block: sin(omega_i t_k + phase_i) comes from the block's first tick a and
 * the offset j = k - a by the addition theorem (model_outputs); 16 x 256 x 2 table entries */
#define BLOCK 16
#define HALF_PI 0x1.921fb54442d18p+0

/* The rigid-body feed-forward current [A] for link speed v [rad/s] and acceleration a [rad/s^2]
 * (reference profile.feed_forward_current), shared by the slow profile (axis 2) and the sweep
 * (axis 3): I = (J a_m + beta_m v_m + beta_c atan(v_m)) / Kt, v_m = N v, a_m = N a. */
static double feed_forward(double J, double N, double Kt, double beta_m, double beta_c, double v,
                           double a) {
    const double vm = N * v, am = N * a;
    return (J * am + beta_m * vm + beta_c * fx_atan(vm)) / Kt;
}

/* Waypoint w_j of the sweep [rad] (Axis3Sweep.waypoint): 0 for j <= 0, then alternating sign,
 * magnitude amplitude3 (0.75 + 0.25 u_j), u_j uniform from (seed3, stream 8, j). */
static double waypoint3(const ModelData *m, int64_t j) {
    double w;
    if (j <= 0) return 0.0;
    w = m->amplitude3 *
        (0.75 + 0.25 * fx_rng_uniform((uint64_t)m->seed3, FX_STREAM_AXIS3, (uint64_t)j));
    return j % 2 ? w : -w;
}

/* Iref3 at the tick [A] (Axis3Sweep.current_at): the minimum-jerk stroke from w_j to w_j+1,
 * s(tau) = tau^3 (10 - 15 tau + 6 tau^2), through the feed-forward. */
static double sweep_current(const ModelData *m, int64_t tick) {
    const double t = (double)tick * MODEL_TS, seg = m->segment3;
    const int64_t j = (int64_t)floor(t / seg);
    const double tau = t / seg - (double)j;
    const double d = waypoint3(m, j + 1) - waypoint3(m, j);
    const double one_m = 1.0 - tau;
    const double ds = 30.0 * (tau * tau) * (one_m * one_m) / seg;
    const double dds = 60.0 * tau * one_m * (1.0 - 2.0 * tau) / (seg * seg);
    return feed_forward(m->J_ff3, m->Ntr_ff3, m->Kt_ff3, m->beta_m_ff3, m->beta_c_ff3, d * ds,
                        d * dds);
}

const char *model_validate(const ModelData *m, FmuMsg *msg) {
    int i;
    if (!(m->f_min > 0.0 && m->f_min < m->f_max && m->f_max < NYQUIST))
        return fmu_msgf(msg, "the band needs 0 < f_min (%g) < f_max (%g) < %g Hz", m->f_min,
                        m->f_max, NYQUIST);
    if (!(m->rms < INFINITY && m->noise_rms < INFINITY && m->hold < INFINITY &&
          m->dwell < INFINITY && m->J_ff < INFINITY && m->beta_m_ff < INFINITY &&
          m->beta_c_ff < INFINITY))
        return fmu_msgf(msg, "amplitudes, times and feed-forward coefficients must be finite");
    if (!(m->accel > 0.0 && m->accel < INFINITY))
        return fmu_msgf(msg, "accel = %g must be positive", m->accel);
    if (!(m->Ntr_ff > 0.0 && m->Ntr_ff < INFINITY && m->Kt_ff > 0.0 && m->Kt_ff < INFINITY))
        return fmu_msgf(msg, "Ntr_ff and Kt_ff must be positive");
    if (m->kind == 1)
        for (i = 0; i < m->n_speeds; i++)
            if (!(m->speed[i] > 0.0 && m->speed[i] < INFINITY))
                return fmu_msgf(msg, "speed[%d] = %g must be positive", i + 1, m->speed[i]);
    /* the axis-3 sweep (Axis3SweepConfig), checked whether or not it is on */
    if (!(m->amplitude3 >= 0.0 && m->amplitude3 < HALF_PI))
        return fmu_msgf(msg, "axis-3 sweep amplitude3 = %g rad must lie in [0, 90 deg)",
                        m->amplitude3);
    if (!(m->segment3 >= MODEL_TS && m->segment3 < INFINITY))
        return fmu_msgf(msg, "axis-3 sweep segment3 = %g s must last at least one tick (%g s)",
                        m->segment3, MODEL_TS);
    if (!(m->J_ff3 < INFINITY && m->beta_m_ff3 < INFINITY && m->beta_c_ff3 < INFINITY))
        return fmu_msgf(msg, "J_ff3, beta_m_ff3 and beta_c_ff3 must be finite");
    if (!(m->Ntr_ff3 > 0.0 && m->Ntr_ff3 < INFINITY && m->Kt_ff3 > 0.0 && m->Kt_ff3 < INFINITY))
        return fmu_msgf(msg, "Ntr_ff3 and Kt_ff3 must be positive");
    return NULL;
}

/* kind, n_components and n_speeds are checked by their min/max, the rest by model_validate.
 * What model_initialize derived must be usable: n_seg indexes seg, the tables hold finite
 * values (sines and cosines within [-1, 1]), and the block cache belongs to a block. */
const char *model_validate_state(const ModelData *m, FmuMsg *msg) {
    const int n = m->n_components;
    int i, s;
    if (m->n_seg != 8 * m->n_speeds)
        return fmu_msgf(msg, "n_seg = %d differs from 8 n_speeds = %d", (int)m->n_seg,
                        8 * (int)m->n_speeds);
    for (s = 0; s < m->n_seg; s++)
        for (i = 0; i < 4; i++)
            if (!(fabs(m->seg[s][i]) < INFINITY))
                return fmu_msgf(msg, "profile piece seg[%d][%d] = %g", s, i, m->seg[s][i]);
    if (!(fabs(m->amplitude) < INFINITY))
        return fmu_msgf(msg, "amplitude = %g must be finite", m->amplitude);
    if (m->block != -1 && m->block % BLOCK != 0)
        return fmu_msgf(msg, "block = %lld is not the first tick of a block",
                        (long long)m->block);
    for (i = 0; i < n; i++) {
        if (!(fabs(m->omega[i]) < INFINITY && fabs(m->phase[i]) < INFINITY))
            return fmu_msgf(msg, "omega[%d] or phase[%d] is not finite", i, i);
        if (!(fabs(m->sin_a[i]) <= 1.0 && fabs(m->cos_a[i]) <= 1.0))
            return fmu_msgf(msg, "sin_a[%d] or cos_a[%d] lies outside [-1, 1]", i, i);
        for (s = 0; s < BLOCK; s++)
            if (!(fabs(m->sin_b[s][i]) <= 1.0 && fabs(m->cos_b[s][i]) <= 1.0))
                return fmu_msgf(msg, "sin_b[%d][%d] or cos_b[%d][%d] lies outside [-1, 1]", s, i,
                                s, i);
    }
    return NULL;
}

void model_initialize(ModelData *m) {
    const int n = m->n_components;
    const double ratio = m->f_max / m->f_min;
    double t = 0.0;
    int i, s, p;
    for (i = 0; i < n; i++) {
        double f = n > 1 ? m->f_min * fx_pow_pos(ratio, (double)i / (double)(n - 1)) : m->f_min;
        m->omega[i] = TWO_PI * f;
        m->phase[i] = TWO_PI * fx_rng_uniform((uint64_t)m->seed, FX_STREAM_PHASE, (uint64_t)i);
    }
    for (s = 0; m->kind == 0 && s < BLOCK; s++) {
        const double tj = (double)s * MODEL_TS;
        for (i = 0; i < n; i++) {
            m->sin_b[s][i] = fx_sin(m->omega[i] * tj);
            m->cos_b[s][i] = fx_cos(m->omega[i] * tj);
        }
    }
    m->block = -1;
    m->amplitude = m->rms / sqrt((double)n / 2.0);
    /* slow profile: per speed and direction ramp up, hold, ramp down, dwell */
    m->n_seg = 0;
    for (s = 0; s < m->n_speeds; s++)
        for (p = 0; p < 2; p++) {
            const double sign = p == 0 ? 1.0 : -1.0, v = m->speed[s], ramp = v / m->accel;
            const double piece[4][3] = {{ramp, 0.0, sign * m->accel},
                                        {m->hold, sign * v, 0.0},
                                        {ramp, sign * v, -sign * m->accel},
                                        {m->dwell, 0.0, 0.0}};
            for (i = 0; i < 4; i++) {
                double *g = m->seg[m->n_seg++];
                g[0] = t;
                g[1] = t + piece[i][0];
                g[2] = piece[i][1];
                g[3] = piece[i][2];
                t += piece[i][0];
            }
        }
}

void model_outputs(ModelData *m, const FmuTime *now) {
    const double t = (double)now->tick * MODEL_TS;
    const double noise =
        m->noise_rms * fx_rng_normal((uint64_t)m->seed, FX_STREAM_EXCITATION, (uint64_t)now->tick);
    int i;
    if (m->kind == 0) {
        /* sin(w t_k + p) = sin(w t_a + p) cos(w t_j) + cos(w t_a + p) sin(w t_j), k = a + j:
         * two fx_sin/fx_cos per component and block instead of one fx_sin per tick, as
         * accurate (a few ulp of 1; the phase w t_k + p itself is rounded to ~1e-13 rad) */
        /* floor division: a negative startTime must not index sin_b/cos_b below 0 */
        const int64_t a = (now->tick >= 0 ? now->tick : now->tick - (BLOCK - 1)) / BLOCK * BLOCK;
        const int j = (int)(now->tick - a);
        double s = 0.0;
        if (a != m->block) {
            const double ta = (double)a * MODEL_TS;
            for (i = 0; i < m->n_components; i++) {
                const double theta = m->omega[i] * ta + m->phase[i];
                m->sin_a[i] = fx_sin(theta);
                m->cos_a[i] = fx_cos(theta);
            }
            m->block = a;
        }
        for (i = 0; i < m->n_components; i++)
            s = s + (m->sin_a[i] * m->cos_b[j][i] + m->cos_a[i] * m->sin_b[j][i]);
        m->Iref2 = m->amplitude * s + noise;
    } else {
        const double tt = fmod(t, m->seg[m->n_seg - 1][1]);
        double v = 0.0, a = 0.0;
        for (i = 0; i < m->n_seg; i++)
            if (tt >= m->seg[i][0] && tt < m->seg[i][1]) {
                v = m->seg[i][2] + m->seg[i][3] * (tt - m->seg[i][0]);
                a = m->seg[i][3];
            }
        m->Iref2 = feed_forward(m->J_ff, m->Ntr_ff, m->Kt_ff, m->beta_m_ff, m->beta_c_ff, v, a) +
                   noise;
    }
    m->Iref3 = m->axis3_sweep ? sweep_current(m, now->tick) : 0.0;
}

const char *model_tick(ModelData *m, const FmuTime *now, FmuMsg *msg) {
    (void)m, (void)now, (void)msg; /* no state: Iref2 is a function of the tick */
    return NULL;
}

const char *model_continuous_step(ModelData *m, const FmuTime *now, double h, FmuMsg *msg) {
    (void)m, (void)now, (void)h, (void)msg;
    return NULL;
}

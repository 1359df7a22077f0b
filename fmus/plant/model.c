/* Plant: the simulated two-axis elastic-joint robot (paper Eqs. (1)-(3); ARCHITECTURE Sec. 3).
 * Mirrors flexobs.reference.Plant operation for operation. It knows its equations, not FMI. */
#include "fmu_model.h"

#include "fx_math.h"
#include "fx_rng.h"

#define HIST ((int)(sizeof(((ModelData *)0)->hist) / sizeof(double)))
#define TWO_PI 0x1.921fb54442d18p+2

const char *model_validate(const ModelData *m, FmuMsg *msg) {
    const struct { const char *name; double v; } pos[] = {
        {"M22", m->M22}, {"M33", m->M33}, {"Jm2", m->Jm2}, {"Ntr2", m->Ntr2},
        {"Kt2", m->Kt2}, {"K22", m->K22}, {"K33", m->K33}, {"v_s22", m->v_s22}};
    const struct { const char *name; double v; } nonneg[] = {
        {"beta_l22", m->beta_l22},   {"beta_l33", m->beta_l33}, {"beta_ml22", m->beta_ml22},
        {"beta_ml33", m->beta_ml33}, {"beta_m22", m->beta_m22}, {"beta_c22", m->beta_c22},
        {"beta_s22", m->beta_s22},   {"beta_lc22", m->beta_lc22}, {"noise_std", m->noise_std},
        {"torque_noise_std", m->torque_noise_std}};
    size_t i;
    for (i = 0; i < sizeof pos / sizeof pos[0]; i++)
        if (!(pos[i].v > 0.0 && pos[i].v < INFINITY))
            return fmu_msgf(msg, "%s = %g must be positive and finite", pos[i].name, pos[i].v);
    for (i = 0; i < sizeof nonneg / sizeof nonneg[0]; i++)
        if (!(nonneg[i].v >= 0.0 && nonneg[i].v < INFINITY))
            return fmu_msgf(msg, "%s = %g must be >= 0 (damping and friction dissipate energy)",
                            nonneg[i].name, nonneg[i].v);
    if (!(fabs(m->M23) < INFINITY && fabs(m->g_sin22) < INFINITY && fabs(m->g_cos22) < INFINITY))
        return fmu_msgf(msg, "M23, g_sin22 and g_cos22 must be finite");
    if (!(m->M22 * m->M33 - m->M23 * m->M23 > 0.0))
        return fmu_msgf(msg, "inertia matrix M(q0) = [[%g, %g], [%g, %g]] is not positive definite",
                        m->M22, m->M23, m->M23, m->M33);
    {
        double d = m->delay / MODEL_H;
        if (!(d >= 0.0 && fabs(d - floor(d + 0.5)) < 1e-9))
            return fmu_msgf(msg, "delay = %g s must be a non-negative multiple of h = %g s",
                            m->delay, MODEL_H);
        if (floor(d + 0.5) / MODEL_SUBSTEPS + 2 > HIST)
            return fmu_msgf(msg, "delay = %g s is longer than the %d ticks the plant keeps",
                            m->delay, HIST - 2);
    }
    return NULL;
}

void model_initialize(ModelData *m) {
    double det = m->M22 * m->M33 - m->M23 * m->M23;
    int j;
    for (j = 0; j < 6; j++) m->x[j] = 0.0;
    for (j = 0; j < HIST; j++) m->hist[j] = 0.0;
    m->minv[0] = m->M33 / det;
    m->minv[1] = -m->M23 / det;
    m->minv[2] = m->M22 / det;
    m->inv_Ntr2 = 1.0 / m->Ntr2;
    m->inv_Jm2 = 1.0 / m->Jm2;
    m->quantum = m->encoder_bits > 0 ? TWO_PI * ldexp(1.0, -m->encoder_bits) : 0.0;
    m->delay_substeps = (int32_t)floor(m->delay / MODEL_H + 0.5);
}

/* The parameters passed model_validate.  The derived fields (the delay as an index into hist,
 * M^-1, the encoder count, ...) must be exactly what model_initialize makes of them; the state
 * and the command history must be finite. */
const char *model_validate_state(const ModelData *m, FmuMsg *msg) {
    ModelData d = *m;
    int j;
    model_initialize(&d);
    if (m->delay_substeps != d.delay_substeps)
        return fmu_msgf(msg, "delay_substeps = %d differs from delay / h = %d",
                        (int)m->delay_substeps, (int)d.delay_substeps);
    if (m->minv[0] != d.minv[0] || m->minv[1] != d.minv[1] || m->minv[2] != d.minv[2] ||
        m->inv_Ntr2 != d.inv_Ntr2 || m->inv_Jm2 != d.inv_Jm2 || m->quantum != d.quantum)
        return fmu_msgf(msg, "M^-1, 1/Ntr2, 1/Jm2 or the encoder count differ from what the "
                             "parameters give");
    for (j = 0; j < 6; j++)
        if (!(fabs(m->x[j]) < INFINITY)) return fmu_msgf(msg, "state x[%d] = %g", j, m->x[j]);
    for (j = 0; j < HIST; j++)
        if (!(fabs(m->hist[j]) < INFINITY))
            return fmu_msgf(msg, "command history hist[%d] = %g", j, m->hist[j]);
    return NULL;
}

/* tau_f = (beta_c22 + Stribeck bump) atan(dq2m) + beta_m22 dq2m (Sec. 5.1, Eq. (26)) */
static double motor_friction(const ModelData *m, double dq2m) {
    double c = m->beta_c22;
    if (m->beta_s22 != 0.0) {
        double r = dq2m / m->v_s22;
        c = c + m->beta_s22 * fx_exp(-(r * r));
    }
    return c * fx_atan(dq2m) + m->beta_m22 * dq2m;
}

/* tau_w: the motor-torque noise [N m], added only when the plant has some (bit for bit without) */
static void derivative(const ModelData *m, const double *x, double current, double tau_w,
                       double *dx) {
    const double dq2 = x[0], dq3 = x[1], dq2m = x[2], q2 = x[3], q3 = x[4], q2m = x[5];
    const double N = m->Ntr2, iN = m->inv_Ntr2;
    const double tau_l2 = m->K22 * (q2m * iN - q2) + m->beta_ml22 * (dq2m * iN - dq2);
    const double tau_l3 = -m->K33 * q3 - m->beta_ml33 * dq3;
    /* gravity off (the paper's scenario): skip sin/cos, g*sin = 0 anyway (reference does too) */
    const double tau_ext = (m->g_sin22 != 0.0 || m->g_cos22 != 0.0)
                               ? m->g_sin22 * fx_sin(q2) + m->g_cos22 * fx_cos(q2)
                               : 0.0;
    double r2 = tau_l2 - m->beta_l22 * dq2 - tau_ext;
    const double r3 = tau_l3 - m->beta_l33 * dq3;
    if (m->beta_lc22 != 0.0) r2 = r2 - m->beta_lc22 * fx_atan(N * dq2);
    dx[0] = m->minv[0] * r2 + m->minv[1] * r3;
    dx[1] = m->minv[1] * r2 + m->minv[2] * r3;
    double tau_m = m->Kt2 * current;
    if (m->torque_noise_std > 0.0) tau_m = tau_m + tau_w;
    dx[2] = (tau_m - motor_friction(m, dq2m) - tau_l2 * iN) * m->inv_Jm2;
    dx[3] = dq2;
    dx[4] = dq3;
    dx[5] = dq2m;
}

void model_outputs(ModelData *m, const FmuTime *now) {
    double v = m->x[5];
    if (m->noise_std > 0.0)
        v = v + m->noise_std * fx_rng_normal((uint64_t)m->seed, FX_STREAM_ENCODER,
                                             (uint64_t)now->tick);
    if (m->quantum > 0.0) v = floor(v / m->quantum + 0.5) * m->quantum;
    m->q2m = v;
    m->dq2 = m->x[0];
    m->dq3 = m->x[1];
    m->dq2m = m->x[2];
    m->q2 = m->x[3];
    m->q3 = m->x[4];
    m->tau_f = motor_friction(m, m->x[2]);
}

const char *model_tick(ModelData *m, const FmuTime *now, FmuMsg *msg) {
    int j;
    (void)now;
    (void)msg;
    for (j = HIST - 1; j > 0; j--) m->hist[j] = m->hist[j - 1];
    m->hist[0] = m->Iref2; /* hist[j] = Iref2(k - j) */
    return NULL;
}

/* The index j into hist of the command applied during sub-step s of a tick: u(k - j).  The
 * delay is delay_substeps whole sub-steps, so the command switches on a sub-step boundary. */
static int command_index(const ModelData *m, int32_t substep) {
    return (m->delay_substeps - substep + MODEL_SUBSTEPS - 1) / MODEL_SUBSTEPS;
}

/* The motor-torque noise w(k) [N m] over tick k: constant over the tick, its own stream of the
 * seed (reference Plant.torque_noise); 0 without torque noise. */
static double torque_noise(const ModelData *m, int64_t tick) {
    return m->torque_noise_std > 0.0 ? m->torque_noise_std * fx_rng_normal((uint64_t)m->seed,
                                                                           FX_STREAM_TORQUE,
                                                                           (uint64_t)tick)
                                     : 0.0;
}

/* One RK4 sub-step; the delayed command is constant within it and switches on its boundary. */
const char *model_continuous_step(ModelData *m, const FmuTime *now, double h, FmuMsg *msg) {
    const double u = m->hist[command_index(m, now->substep)];
    const double w = torque_noise(m, now->tick);
    double k1[6], k2[6], k3[6], k4[6], y[6];
    int i;
    (void)msg;
    derivative(m, m->x, u, w, k1);
    for (i = 0; i < 6; i++) y[i] = m->x[i] + 0.5 * h * k1[i];
    derivative(m, y, u, w, k2);
    for (i = 0; i < 6; i++) y[i] = m->x[i] + 0.5 * h * k2[i];
    derivative(m, y, u, w, k3);
    for (i = 0; i < 6; i++) y[i] = m->x[i] + h * k3[i];
    derivative(m, y, u, w, k4);
    for (i = 0; i < 6; i++)
        m->x[i] = m->x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    if (!(fabs(m->x[0]) < 1e12 && fabs(m->x[2]) < 1e12))
        return fmu_msgf(msg, "the plant state diverged at t = %g s", now->time);
    return NULL;
}

#if defined(MODEL_NX)
/* The Model Exchange flavour (fmu_core.h): the importer integrates x with its own solver, the
 * right-hand side is `derivative` above, the one the CS plant's RK4 uses.  Events: the tick
 * (model_outputs samples and quantises q2m, model_tick latches Iref2) and the sub-step boundary
 * at which the delayed command switches (k Ts + delay, the delay rounded to whole sub-steps as
 * in CS).  The state variables: x[0..4] are the outputs dq2 .. q3, x[5] the local q2m_c. */
void model_me_get_states(const ModelData *m, double x[]) {
    int i;
    for (i = 0; i < 6; i++) x[i] = m->x[i];
}

void model_me_set_states(ModelData *m, const double x[]) {
    int i;
    for (i = 0; i < 6; i++) m->x[i] = x[i];
}

void model_me_derivatives(const ModelData *m, const FmuTime *now, double dx[]) {
    derivative(m, m->x, m->hist[command_index(m, now->substep)], torque_noise(m, now->tick), dx);
}

void model_me_outputs(ModelData *m, const FmuTime *now) {
    double dx[6];
    model_me_derivatives(m, now, dx);
    m->dq2 = m->x[0];
    m->dq3 = m->x[1];
    m->dq2m = m->x[2];
    m->q2 = m->x[3];
    m->q3 = m->x[4];
    m->q2m_c = m->x[5];
    m->tau_f = motor_friction(m, m->x[2]);
    m->der_dq2 = dx[0];
    m->der_dq3 = dx[1];
    m->der_dq2m = dx[2];
    m->der_q2 = dx[3];
    m->der_q3 = dx[4];
    m->der_q2m_c = dx[5];
}

bool model_me_event(const ModelData *m, int32_t substep) {
    return command_index(m, substep) != command_index(m, substep - 1);
}
#endif

/* Plant: the simulated two-axis elastic-joint robot (paper Eqs. (1)-(3); ARCHITECTURE Sec. 3).
 * Mirrors flexobs.reference.Plant operation for operation, and with axis3_moving the two-axis
 * plant of issue 18, flexobs.reference.TwoAxisPlant (derivative2). It knows its equations, not
 * FMI. */
#include "fmu_model.h"

#include "fx_math.h"
#include "fx_rng.h"

#define HIST ((int)(sizeof(((ModelData *)0)->hist) / sizeof(double)))
#define TWO_PI 0x1.921fb54442d18p+2

/* The two-link arm's constants (TwoLinkArm.alpha, beta, delta, g_link2, g_link3): the same
 * operations in the same order as the reference, so that M(q3) has the same bits. */
static void arm_constants(const ModelData *m, double *alpha, double *beta, double *delta,
                          double *g_link2, double *g_link3) {
    *delta = m->I3 + m->m3 * m->lc3 * m->lc3;
    *alpha = m->I2 + m->m2 * m->lc2 * m->lc2 + m->m3 * m->l2 * m->l2 + *delta;
    *beta = m->m3 * m->l2 * m->lc3;
    *g_link2 = m->g * (m->m2 * m->lc2 + m->m3 * m->l2);
    *g_link3 = m->g * (m->m3 * m->lc3);
}

/* The arm and the axis-3 drive (their signs: model_validate), checked whether or not axis 3
 * moves, as the reference's TwoLinkArm is; with axis 3 moving also what TwoAxisPlant refuses. */
static const char *validate_arm(const ModelData *m, FmuMsg *msg) {
    double alpha, beta, delta, g2, g3, c, M0[3], M[3];
    int i;
    if (!(fabs(m->q2_0) < INFINITY && fabs(m->q3_0) < INFINITY))
        return fmu_msgf(msg, "q2_0 and q3_0 must be finite");
    arm_constants(m, &alpha, &beta, &delta, &g2, &g3);
    /* det M(q3) = alpha delta - delta^2 - beta^2 cos^2: positive for every q3 iff at cos = 1;
     * relative, since rounding is not inertia */
    if (!(alpha * delta - delta * delta - beta * beta > 1e-9 * alpha * delta))
        return fmu_msgf(msg, "the arm's inertia matrix M(q3) is singular for some q3 "
                             "(I2 + m2 lc2^2 and I3 must not both be 0)");
    if (!m->axis3_moving) return NULL;
#if defined(MODEL_NX)
    return fmu_msgf(msg, "axis3_moving = true: the Model Exchange Plant has the 6 states of the "
                         "braked axis 3 only; use the Co-Simulation Plant");
#endif
    if (m->torque_noise_std > 0.0)
        return fmu_msgf(msg, "torque_noise_std = %g: the motor-torque noise exists for the braked "
                             "axis 3 only (the one-axis Plant), not with axis 3 moving",
                        m->torque_noise_std);
    if (m->g_sin22 != 0.0 || m->g_cos22 != 0.0)
        return fmu_msgf(msg, "with axis 3 moving, gravity comes from the arm (g and its masses); "
                             "g_sin22 and g_cos22 must be 0");
    /* M(q3 = 0) must be the parameter set's M(q0), to 1e-9 relative (TwoLinkArm.check_matches) */
    c = cos(m->q3_0);
    M0[0] = alpha + 2.0 * beta * c;
    M0[1] = delta + beta * c;
    M0[2] = delta;
    M[0] = m->M22;
    M[1] = m->M23;
    M[2] = m->M33;
    for (i = 0; i < 3; i++)
        if (!(fabs(M0[i] - M[i]) <= 1e-9 * fabs(M[i])))
            return fmu_msgf(msg, "the arm's M(q0) = [[%.6g, %.6g], [%.6g, %.6g]] differs from the "
                                 "parameter set's M22, M23, M33 = %g, %g, %g",
                            M0[0], M0[1], M0[1], M0[2], m->M22, m->M23, m->M33);
    return NULL;
}

const char *model_validate(const ModelData *m, FmuMsg *msg) {
    const struct { const char *name; double v; } pos[] = {
        {"M22", m->M22}, {"M33", m->M33}, {"Jm2", m->Jm2}, {"Ntr2", m->Ntr2},
        {"Kt2", m->Kt2}, {"K22", m->K22}, {"K33", m->K33}, {"v_s22", m->v_s22},
        {"m2", m->m2},   {"l2", m->l2},   {"m3", m->m3},   {"Jm3", m->Jm3},
        {"Ntr3", m->Ntr3}, {"Kt3", m->Kt3}};
    const struct { const char *name; double v; } nonneg[] = {
        {"beta_l22", m->beta_l22},   {"beta_l33", m->beta_l33}, {"beta_ml22", m->beta_ml22},
        {"beta_ml33", m->beta_ml33}, {"beta_m22", m->beta_m22}, {"beta_c22", m->beta_c22},
        {"beta_s22", m->beta_s22},   {"beta_lc22", m->beta_lc22}, {"noise_std", m->noise_std},
        {"torque_noise_std", m->torque_noise_std}, {"lc2", m->lc2}, {"I2", m->I2},
        {"lc3", m->lc3}, {"I3", m->I3}, {"g", m->g}, {"beta_m33", m->beta_m33},
        {"beta_c33", m->beta_c33}};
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
        const char *why = validate_arm(m, msg);
        if (why) return why;
    }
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
    for (j = 0; j < 8; j++) m->x[j] = 0.0;
    for (j = 0; j < HIST; j++) m->hist[j] = m->hist3[j] = 0.0;
    m->minv[0] = m->M33 / det;
    m->minv[1] = -m->M23 / det;
    m->minv[2] = m->M22 / det;
    m->inv_Ntr2 = 1.0 / m->Ntr2;
    m->inv_Jm2 = 1.0 / m->Jm2;
    m->quantum = m->encoder_bits > 0 ? TWO_PI * ldexp(1.0, -m->encoder_bits) : 0.0;
    m->delay_substeps = (int32_t)floor(m->delay / MODEL_H + 0.5);
    arm_constants(m, &m->alpha, &m->beta, &m->delta, &m->g_link2, &m->g_link3);
    m->inv_Ntr3 = 1.0 / m->Ntr3;
    m->inv_Jm3 = 1.0 / m->Jm3;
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
    if (m->alpha != d.alpha || m->beta != d.beta || m->delta != d.delta ||
        m->g_link2 != d.g_link2 || m->g_link3 != d.g_link3 || m->inv_Ntr3 != d.inv_Ntr3 ||
        m->inv_Jm3 != d.inv_Jm3)
        return fmu_msgf(msg, "the arm's constants, 1/Ntr3 or 1/Jm3 differ from what the "
                             "parameters give");
    for (j = 0; j < 8; j++)
        if (!(fabs(m->x[j]) < INFINITY)) return fmu_msgf(msg, "state x[%d] = %g", j, m->x[j]);
    for (j = 0; j < HIST; j++)
        if (!(fabs(m->hist[j]) < INFINITY && fabs(m->hist3[j]) < INFINITY))
            return fmu_msgf(msg, "command history hist[%d] = %g, hist3[%d] = %g", j, m->hist[j],
                            j, m->hist3[j]);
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

/* tau_f3 = beta_c33 atan(dq3m) + beta_m33 dq3m (Table 4) */
static double motor3_friction(const ModelData *m, double dq3m) {
    return m->beta_c33 * fx_atan(dq3m) + m->beta_m33 * dq3m;
}

/* dx/dt with axis 3 moving (TwoAxisPlant.derivative2), x = [dq2, dq3, dq2m, q2, q3, q2m, dq3m,
 * q3m], for the delayed currents i2, i3: M(q3) ddq = tau_l - beta_l dq - C(q, dq) dq - G(q) with
 * one division by det M, the motors as in the one-axis plant. */
static void derivative2(const ModelData *m, const double *x, double i2, double i3, double *dx) {
    const double dq2 = x[0], dq3 = x[1], dq2m = x[2], q2 = x[3], q3 = x[4], q2m = x[5];
    const double dq3m = x[6], q3m = x[7];
    const double iN = m->inv_Ntr2, iN3 = m->inv_Ntr3;
    const double tau_l2 = m->K22 * (q2m * iN - q2) + m->beta_ml22 * (dq2m * iN - dq2);
    const double tau_l3 = m->K33 * (q3m * iN3 - q3) + m->beta_ml33 * (dq3m * iN3 - dq3);
    const double th3 = m->q3_0 + q3;
    const double c3 = fx_cos(th3), s3 = fx_sin(th3);
    const double m22 = m->alpha + 2.0 * m->beta * c3;
    const double m23 = m->delta + m->beta * c3;
    const double m33 = m->delta;
    const double hs = m->beta * s3;
    const double cor2 = -(hs * (dq3 * (2.0 * dq2 + dq3)));
    const double cor3 = hs * (dq2 * dq2);
    double g2 = 0.0, g3 = 0.0, r2, r3, inv_det;
    if (m->g_link2 != 0.0 || m->g_link3 != 0.0) {
        const double th2 = m->q2_0 + q2;
        g3 = m->g_link3 * fx_cos(th2 + th3);
        g2 = m->g_link2 * fx_cos(th2) + g3;
    }
    r2 = tau_l2 - m->beta_l22 * dq2 - cor2 - g2;
    if (m->beta_lc22 != 0.0) r2 = r2 - m->beta_lc22 * fx_atan(m->Ntr2 * dq2);
    r3 = tau_l3 - m->beta_l33 * dq3 - cor3 - g3;
    inv_det = 1.0 / (m22 * m33 - m23 * m23);
    dx[0] = (m33 * r2 - m23 * r3) * inv_det;
    dx[1] = (m22 * r3 - m23 * r2) * inv_det;
    dx[2] = (m->Kt2 * i2 - motor_friction(m, dq2m) - tau_l2 * iN) * m->inv_Jm2;
    dx[3] = dq2;
    dx[4] = dq3;
    dx[5] = dq2m;
    dx[6] = (m->Kt3 * i3 - motor3_friction(m, dq3m) - tau_l3 * iN3) * m->inv_Jm3;
    dx[7] = dq3m;
}

/* The outputs that are states as they are (both interfaces), and the friction torque. */
static void state_outputs(ModelData *m) {
    m->dq2 = m->x[0];
    m->dq3 = m->x[1];
    m->dq2m = m->x[2];
    m->q2 = m->x[3];
    m->q3 = m->x[4];
    m->tau_f = motor_friction(m, m->x[2]);
}

void model_outputs(ModelData *m, const FmuTime *now) {
    double v = m->x[5];
    if (m->noise_std > 0.0)
        v = v + m->noise_std * fx_rng_normal((uint64_t)m->seed, FX_STREAM_ENCODER,
                                             (uint64_t)now->tick);
    if (m->quantum > 0.0) v = floor(v / m->quantum + 0.5) * m->quantum;
    m->q2m = v;
    state_outputs(m);
    /* the axis-3 encoder: quantised like q2m, no noise (TwoAxisPlant.encoder3); 0 while braked */
    v = m->axis3_moving ? m->x[7] : 0.0;
    if (m->axis3_moving && m->quantum > 0.0) v = floor(v / m->quantum + 0.5) * m->quantum;
    m->q3m = v;
    m->dq3m = m->axis3_moving ? m->x[6] : 0.0;
}

const char *model_tick(ModelData *m, const FmuTime *now, FmuMsg *msg) {
    int j;
    (void)now;
    (void)msg;
    for (j = HIST - 1; j > 0; j--) {
        m->hist[j] = m->hist[j - 1];
        m->hist3[j] = m->hist3[j - 1];
    }
    m->hist[0] = m->Iref2; /* hist[j] = Iref2(k - j) */
    m->hist3[0] = m->Iref3;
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

/* dx/dt of the model in use: the one-axis plant (6 states, current u2 and torque noise w) or,
 * with axis 3 moving, the two-axis plant (8 states, currents u2 and u3). */
static void rhs(const ModelData *m, const double *x, double u2, double u3, double w, double *dx) {
    if (m->axis3_moving)
        derivative2(m, x, u2, u3, dx);
    else
        derivative(m, x, u2, w, dx);
}

/* One RK4 sub-step; the delayed commands (both from the same index of their histories) are
 * constant within it and switch on its boundary. */
const char *model_continuous_step(ModelData *m, const FmuTime *now, double h, FmuMsg *msg) {
    const int j = command_index(m, now->substep), n = m->axis3_moving ? 8 : 6;
    const double u2 = m->hist[j], u3 = m->hist3[j];
    const double w = torque_noise(m, now->tick);
    double k1[8], k2[8], k3[8], k4[8], y[8];
    int i;
    rhs(m, m->x, u2, u3, w, k1);
    for (i = 0; i < n; i++) y[i] = m->x[i] + 0.5 * h * k1[i];
    rhs(m, y, u2, u3, w, k2);
    for (i = 0; i < n; i++) y[i] = m->x[i] + 0.5 * h * k2[i];
    rhs(m, y, u2, u3, w, k3);
    for (i = 0; i < n; i++) y[i] = m->x[i] + h * k3[i];
    rhs(m, y, u2, u3, w, k4);
    for (i = 0; i < n; i++)
        m->x[i] = m->x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    /* x[6] = dq3m stays 0 while axis 3 is braked */
    if (!(fabs(m->x[0]) < 1e12 && fabs(m->x[2]) < 1e12 && fabs(m->x[6]) < 1e12))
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
    state_outputs(m);
    m->q2m_c = m->x[5];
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

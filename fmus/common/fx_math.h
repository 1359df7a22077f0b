/* fx_math.h -- the transcendental functions the models use, with the same bits on every platform.
 *
 * Each platform's libm rounds atan/sin/cos/exp/log differently in the last bit, so an FMU built
 * for Windows and one built for Linux would drift apart bit by bit. These versions use only
 * exactly rounded IEEE operations (+ - * /, floor, frexp, ldexp) in a fixed order; with
 * -ffp-contract=off (no FMA contraction) they give identical results everywhere.
 *
 * Accuracy: under one ulp over the arguments the models meet (checked against mpmath in
 * tests/test_fx_math.py). Method: argument reduction into a double-double, then a polynomial
 * on the small reduced range: for sin, cos and atan a Chebyshev fit (tools/fit_fx_math.py
 * derives the coefficients; 7, 6 and 12 terms where the Taylor series needs 12, 12 and 24,
 * which is what an FMU tick spends most of its time on), for exp and log the Taylor series
 * (coefficients 1/n! and 1/(2k+1), rounded to double).
 * fx_sin/fx_cos reduce by pi/2 split into four 24-bit parts, exact for |x| < 2^29 pi/2; beyond
 * that they return NaN, which the FMUs report as an error rather than answer wrongly.
 */
#ifndef FX_MATH_H
#define FX_MATH_H

#include <math.h>
#include <stdint.h>

/* pi/2 in four parts: the first three have 24 significant bits, so k * part is exact. */
#define FX_PIO2_1 0x1.921fb40000000p+0
#define FX_PIO2_2 0x1.4442d00000000p-24
#define FX_PIO2_3 0x1.8469880000000p-48
#define FX_PIO2_4 0x1.8cc51701b839ap-72
#define FX_2_OVER_PI 0x1.45f306dc9c883p-1
#define FX_PIO2_HI 0x1.921fb54442d18p+0
#define FX_PIO2_LO 0x1.1a62633145c07p-54
#define FX_LN2_HI 0x1.62e42fee00000p-1 /* 32 bits: k * FX_LN2_HI exact for |k| < 2^21 */
#define FX_LN2_LO 0x1.a39ef35793c76p-33
#define FX_INV_LN2 0x1.71547652b82fep+0

static inline double fx__poly(const double *c, int n, double z) {
    double p = c[n - 1];
    for (int i = n - 2; i >= 0; i--) p = c[i] + z * p;
    return p;
}

/* sin and cos on |r| <= pi/4 of r = hi + lo (|lo| <= ulp(hi)). */
static inline double fx__sin_kernel(double hi, double lo) {
    static const double S[7] = {
        -0x1.5555555555555p-3, 0x1.1111111111110p-7, -0x1.a01a01a019937p-13, 0x1.71de3a54607a5p-19,
        -0x1.ae64541295cdfp-26, 0x1.61217ee5cca1bp-33, -0x1.ab17bdcbd3414p-41};
    double z = hi * hi;
    /* sin(hi + lo) = sin(hi) + cos(hi) lo, cos(hi) ~ 1 - z/2 */
    return hi + (hi * z * fx__poly(S, 7, z) + lo * (1.0 - 0.5 * z));
}

static inline double fx__cos_kernel(double hi, double lo) {
    static const double C[6] = {
        0x1.5555555555555p-5, -0x1.6c16c16c16967p-10, 0x1.a01a019f4e9b4p-16, -0x1.27e4fa17bf139p-22,
        0x1.1eeb68cd22f56p-29, -0x1.907d8f29fe831p-37};
    double z = hi * hi;
    double hz = 0.5 * z;
    double w = 1.0 - hz;
    /* (1 - w) - hz recovers the rounding error of w exactly (Fast2Sum); cos(hi+lo) ~ - hi lo */
    return w + (((1.0 - w) - hz) + (z * z * fx__poly(C, 6, z) - hi * lo));
}

/* x = k pi/2 + (hi + lo), |hi + lo| <= ~pi/4; returns k mod 4, or -1 when out of range. */
static inline int fx__reduce(double x, double *hi, double *lo) {
    double k = floor(x * FX_2_OVER_PI + 0.5);
    if (!(fabs(k) < 536870912.0)) return -1; /* 2^29 */
    double r = x - k * FX_PIO2_1;            /* exact (Sterbenz) */
    double t = k * FX_PIO2_2;                /* exact product, 24 + 29 bits */
    double h = r - t;
    double l = (r - h) - t;                  /* TwoSum with |r| >= |t| or exact anyway */
    double t3 = k * FX_PIO2_3;
    double h2 = h - t3;
    l += (h - h2) - t3;
    l -= k * FX_PIO2_4;
    h = h2 + l;
    *lo = l - (h - h2);
    *hi = h;
    return (int)((int64_t)k & 3); /* k mod 4 in 0..3, also for k < 0 (two's complement) */
}

static inline double fx_sin(double x) {
    if (fabs(x) <= 0.785398163397448) return fx__sin_kernel(x, 0.0);
    double hi, lo;
    switch (fx__reduce(x, &hi, &lo)) {
    case 0: return fx__sin_kernel(hi, lo);
    case 1: return fx__cos_kernel(hi, lo);
    case 2: return -fx__sin_kernel(hi, lo);
    case 3: return -fx__cos_kernel(hi, lo);
    default: return NAN;
    }
}

static inline double fx_cos(double x) {
    if (fabs(x) <= 0.785398163397448) return fx__cos_kernel(x, 0.0);
    double hi, lo;
    switch (fx__reduce(x, &hi, &lo)) {
    case 0: return fx__cos_kernel(hi, lo);
    case 1: return -fx__sin_kernel(hi, lo);
    case 2: return -fx__cos_kernel(hi, lo);
    case 3: return fx__sin_kernel(hi, lo);
    default: return NAN;
    }
}

/* atan(t) - t for |t| <= 7/16; a shorter fit where |t| <= 1/16 (most calls: t = -1/|dq2m|) */
static inline double fx__atan_tail(double t) {
    static const double A[12] = {
        -0x1.5555555555555p-2, 0x1.99999999998c5p-3, -0x1.24924924854d3p-3, 0x1.c71c71bd297ddp-4,
        -0x1.745d154c29613p-4, 0x1.3b1375c51724bp-4, -0x1.110c9c528646fp-4, 0x1.e17074088e2d1p-5,
        -0x1.ab5964d962e7bp-5, 0x1.70003d828e51ep-5, -0x1.0f5fd11677ccbp-5, 0x1.e40ade8e6b30dp-7};
    static const double A_SMALL[5] = {
        -0x1.5555555555553p-2, 0x1.999999998a567p-3, -0x1.249248aa71337p-3, 0x1.c719c5628982cp-4,
        -0x1.714da24e2f3a8p-4};
    double z = t * t;
    if (z <= 0x1p-8) {
        /* Estrin's scheme: the plant's RK4 stages wait on this atan, so its depth counts */
        double z2 = z * z;
        return t * z * ((A_SMALL[0] + A_SMALL[1] * z) +
                        z2 * ((A_SMALL[2] + A_SMALL[3] * z) + z2 * A_SMALL[4]));
    }
    return t * z * fx__poly(A, 12, z);
}

static inline double fx_atan(double x) {
    /* atan(a) = atan(c) + atan((a - c)/(1 + a c)) around c = 0, 1/2, 1, 3/2, infinity */
    static const double HI[4] = {0x1.dac670561bb4fp-2, 0x1.921fb54442d18p-1,
                                 0x1.f730bd281f69bp-1, 0x1.921fb54442d18p+0};
    static const double LO[4] = {0x1.a2b7f222f65e2p-56, 0x1.1a62633145c07p-55,
                                 0x1.007887af0cbbdp-56, 0x1.1a62633145c07p-54};
    if (x != x) return x;
    double a = fabs(x);
    double r;
    if (a < 0.4375) {
        r = a + fx__atan_tail(a);
    } else {
        int i;
        double t;
        if (a < 0.6875) { i = 0; t = (2.0 * a - 1.0) / (2.0 + a); }
        else if (a < 1.1875) { i = 1; t = (a - 1.0) / (a + 1.0); }
        else if (a < 2.4375) { i = 2; t = (a - 1.5) / (1.0 + 1.5 * a); }
        else { i = 3; t = -1.0 / a; }
        r = HI[i] + (t + (fx__atan_tail(t) + LO[i]));
    }
    return x < 0 ? -r : r;
}

static inline double fx_exp(double x) {
    static const double E[15] = {
        0x1.0000000000000p-1,  0x1.5555555555555p-3, 0x1.5555555555555p-5, 0x1.1111111111111p-7,
        0x1.6c16c16c16c17p-10, 0x1.a01a01a01a01ap-13, 0x1.a01a01a01a01ap-16, 0x1.71de3a556c734p-19,
        0x1.27e4fb7789f5cp-22, 0x1.ae64567f544e4p-26, 0x1.1eed8eff8d898p-29, 0x1.6124613a86d09p-33,
        0x1.93974a8c07c9dp-37, 0x1.ae7f3e733b81fp-41, 0x1.ae7f3e733b81fp-45};
    if (x != x) return x;
    if (x > 709.78) return INFINITY;
    if (x < -745.2) return 0.0;
    double k = floor(x * FX_INV_LN2 + 0.5);
    double hi = x - k * FX_LN2_HI; /* exact */
    double lo = k * FX_LN2_LO;
    double r = hi - lo;
    double c = (hi - r) - lo;      /* rounding error of r */
    /* exp(r + c) = 1 + r + r^2 E(r) + c (1 + r) */
    double p = r + (r * r * fx__poly(E, 15, r) + c * (1.0 + r));
    double y = 1.0 + p;
    int kk = (int)k;
    if (kk < -1020) return ldexp(ldexp(y, kk + 60), -60); /* keep the subnormal rounding once */
    return ldexp(y, kk);
}

static inline double fx_log(double x) {
    static const double G[11] = {
        0x1.5555555555555p-1, 0x1.999999999999ap-2, 0x1.2492492492492p-2, 0x1.c71c71c71c71cp-3,
        0x1.745d1745d1746p-3, 0x1.3b13b13b13b14p-3, 0x1.1111111111111p-3, 0x1.e1e1e1e1e1e1ep-4,
        0x1.af286bca1af28p-4, 0x1.8618618618618p-4, 0x1.642c8590b2164p-4};
    if (x != x || x < 0) return NAN;
    if (x == 0) return -INFINITY;
    if (x == INFINITY) return x;
    int e;
    double m = frexp(x, &e); /* x = m 2^e, m in [0.5, 1) */
    if (m < 0.70710678118654752) { m *= 2.0; e -= 1; }
    double f = m - 1.0;      /* exact */
    double s = f / (2.0 + f);
    double z = s * s;
    double R = z * fx__poly(G, 11, z);
    double hfsq = 0.5 * f * f;
    /* log(1 + f) = f - hfsq + s (hfsq + R)  (2 atanh(s) with 2 s = f - s f) */
    double de = (double)e;
    return de * FX_LN2_HI + (f - (hfsq - (s * (hfsq + R) + de * FX_LN2_LO)));
}

/* x^y for x > 0 (the models need no other case). */
static inline double fx_pow_pos(double x, double y) { return fx_exp(y * fx_log(x)); }

#endif

"""Python twin of fmus/common/fx_math.h: the same operations in the same order, the same bits.

Python floats are IEEE doubles and every operation here (+, -, *, /, floor, frexp, ldexp, &)
is exactly rounded, so these functions return exactly what the FMUs' C code returns on every
platform; the numpy reference uses them wherever a model needs a transcendental function, so
reference, C FMUs and pythonfmu FMUs compute one truth to the bit. Accuracy: under one ulp
(tests/test_fx_math.py). The ``*_v`` variants do the same elementwise on numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "sin", "cos", "atan", "exp", "log", "pow_pos", "sin_v", "cos_v", "atan_v", "pow_pos_v",
]  # fmt: skip

_h = float.fromhex
PIO2_1 = _h("0x1.921fb40000000p+0")
PIO2_2 = _h("0x1.4442d00000000p-24")
PIO2_3 = _h("0x1.8469880000000p-48")
PIO2_4 = _h("0x1.8cc51701b839ap-72")
TWO_OVER_PI = _h("0x1.45f306dc9c883p-1")
LN2_HI = _h("0x1.62e42fee00000p-1")
LN2_LO = _h("0x1.a39ef35793c76p-33")
INV_LN2 = _h("0x1.71547652b82fep+0")
QUARTER_PI = 0.785398163397448

_S = [_h(c) for c in (
    "-0x1.5555555555555p-3", "0x1.1111111111110p-7", "-0x1.a01a01a019937p-13",
    "0x1.71de3a54607a5p-19", "-0x1.ae64541295cdfp-26", "0x1.61217ee5cca1bp-33",
    "-0x1.ab17bdcbd3414p-41")]  # fmt: skip
_C = [_h(c) for c in (
    "0x1.5555555555555p-5", "-0x1.6c16c16c16967p-10", "0x1.a01a019f4e9b4p-16",
    "-0x1.27e4fa17bf139p-22", "0x1.1eeb68cd22f56p-29", "-0x1.907d8f29fe831p-37")]  # fmt: skip
_A = [_h(c) for c in (
    "-0x1.5555555555555p-2", "0x1.99999999998c5p-3", "-0x1.24924924854d3p-3",
    "0x1.c71c71bd297ddp-4", "-0x1.745d154c29613p-4", "0x1.3b1375c51724bp-4",
    "-0x1.110c9c528646fp-4", "0x1.e17074088e2d1p-5", "-0x1.ab5964d962e7bp-5",
    "0x1.70003d828e51ep-5", "-0x1.0f5fd11677ccbp-5", "0x1.e40ade8e6b30dp-7")]  # fmt: skip
_A_SMALL = [_h(c) for c in (
    "-0x1.5555555555553p-2", "0x1.999999998a567p-3", "-0x1.249248aa71337p-3",
    "0x1.c719c5628982cp-4", "-0x1.714da24e2f3a8p-4")]  # fmt: skip
_E = [_h(c) for c in (
    "0x1.0000000000000p-1", "0x1.5555555555555p-3", "0x1.5555555555555p-5",
    "0x1.1111111111111p-7", "0x1.6c16c16c16c17p-10", "0x1.a01a01a01a01ap-13",
    "0x1.a01a01a01a01ap-16", "0x1.71de3a556c734p-19", "0x1.27e4fb7789f5cp-22",
    "0x1.ae64567f544e4p-26", "0x1.1eed8eff8d898p-29", "0x1.6124613a86d09p-33",
    "0x1.93974a8c07c9dp-37", "0x1.ae7f3e733b81fp-41", "0x1.ae7f3e733b81fp-45")]  # fmt: skip
_G = [_h(c) for c in (
    "0x1.5555555555555p-1", "0x1.999999999999ap-2", "0x1.2492492492492p-2",
    "0x1.c71c71c71c71cp-3", "0x1.745d1745d1746p-3", "0x1.3b13b13b13b14p-3",
    "0x1.1111111111111p-3", "0x1.e1e1e1e1e1e1ep-4", "0x1.af286bca1af28p-4",
    "0x1.8618618618618p-4", "0x1.642c8590b2164p-4")]  # fmt: skip
_AT_HI = [_h(c) for c in (
    "0x1.dac670561bb4fp-2", "0x1.921fb54442d18p-1", "0x1.f730bd281f69bp-1",
    "0x1.921fb54442d18p+0")]  # fmt: skip
_AT_LO = [_h(c) for c in (
    "0x1.a2b7f222f65e2p-56", "0x1.1a62633145c07p-55", "0x1.007887af0cbbdp-56",
    "0x1.1a62633145c07p-54")]  # fmt: skip
_S_R, _C_R, _A_R, _E_R, _G_R = (c[-2::-1] for c in (_S, _C, _A, _E, _G))
_S_L, _C_L, _A_L, _E_L, _G_L = (c[-1] for c in (_S, _C, _A, _E, _G))
Z_SMALL = 2.0**-8  # |t| <= 1/16: fx__atan_tail's short fit


def _poly(last: float, rest: list[float], z):
    # Horner from the highest coefficient, exactly as fx__poly
    p = last
    for c in rest:
        p = c + z * p
    return p


def _sin_kernel(hi, lo):
    z = hi * hi
    return hi + (hi * z * _poly(_S_L, _S_R, z) + lo * (1.0 - 0.5 * z))


def _cos_kernel(hi, lo):
    z = hi * hi
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * z * _poly(_C_L, _C_R, z) - hi * lo))


def _reduce(x: float) -> tuple[int, float, float]:
    if not abs(x) < math.inf:  # NaN and inf: C's floor passes them on and the range test fails
        return -1, 0.0, 0.0
    k = math.floor(x * TWO_OVER_PI + 0.5)
    if not abs(k) < 536870912.0:
        return -1, 0.0, 0.0
    k = float(k)
    r = x - k * PIO2_1
    t = k * PIO2_2
    h = r - t
    lo = (r - h) - t
    t3 = k * PIO2_3
    h2 = h - t3
    lo += (h - h2) - t3
    lo -= k * PIO2_4
    h = h2 + lo
    lo = lo - (h - h2)
    return int(k) & 3, h, lo  # k mod 4 in 0..3, as fx_math.h


def _quadrant(q: int, hi: float, lo: float) -> float:
    """sin(q pi/2 + hi + lo) for q in 0..3; NaN for the reduction's out-of-range mark -1."""
    if q == 0:
        return _sin_kernel(hi, lo)
    if q == 1:
        return _cos_kernel(hi, lo)
    if q == 2:
        return -_sin_kernel(hi, lo)
    if q == 3:
        return -_cos_kernel(hi, lo)
    return math.nan


def sin(x: float) -> float:
    if abs(x) <= QUARTER_PI:
        return _sin_kernel(x, 0.0)
    return _quadrant(*_reduce(x))


def cos(x: float) -> float:
    """cos x = sin(x + pi/2): one quadrant further (fx_math.h's switch, written once)."""
    if abs(x) <= QUARTER_PI:
        return _cos_kernel(x, 0.0)
    q, hi, lo = _reduce(x)
    return _quadrant(q + 1 & 3 if q >= 0 else q, hi, lo)


def _atan_small(z):
    # Estrin's scheme, as fx__atan_tail
    a = _A_SMALL
    z2 = z * z
    return (a[0] + a[1] * z) + z2 * ((a[2] + a[3] * z) + z2 * a[4])


def _atan_tail(t: float) -> float:
    z = t * t
    return t * z * (_atan_small(z) if z <= Z_SMALL else _poly(_A_L, _A_R, z))


def _atan_tail_v(t: np.ndarray) -> np.ndarray:
    z = t * t
    return t * z * np.where(z <= Z_SMALL, _atan_small(z), _poly(_A_L, _A_R, z))


def atan(x: float) -> float:
    if x != x:
        return x
    a = abs(x)
    if a < 0.4375:
        r = a + _atan_tail(a)
    else:
        if a < 0.6875:
            i, t = 0, (2.0 * a - 1.0) / (2.0 + a)
        elif a < 1.1875:
            i, t = 1, (a - 1.0) / (a + 1.0)
        elif a < 2.4375:
            i, t = 2, (a - 1.5) / (1.0 + 1.5 * a)
        else:
            i, t = 3, -1.0 / a
        r = _AT_HI[i] + (t + (_atan_tail(t) + _AT_LO[i]))
    return -r if x < 0 else r


def exp(x: float) -> float:
    if x != x:
        return x
    if x > 709.78:
        return math.inf
    if x < -745.2:
        return 0.0
    k = float(math.floor(x * INV_LN2 + 0.5))
    hi = x - k * LN2_HI
    lo = k * LN2_LO
    r = hi - lo
    c = (hi - r) - lo
    p = r + (r * r * _poly(_E_L, _E_R, r) + c * (1.0 + r))
    y = 1.0 + p
    kk = int(k)
    if kk < -1020:
        return math.ldexp(math.ldexp(y, kk + 60), -60)
    return math.ldexp(y, kk)


def log(x: float) -> float:
    if x != x or x < 0:
        return math.nan
    if x == 0:
        return -math.inf
    if x == math.inf:
        return x
    m, e = math.frexp(x)
    if m < 0.70710678118654752:
        m *= 2.0
        e -= 1
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    R = z * _poly(_G_L, _G_R, z)
    hfsq = 0.5 * f * f
    de = float(e)
    return de * LN2_HI + (f - (hfsq - (s * (hfsq + R) + de * LN2_LO)))


def pow_pos(x: float, y: float) -> float:
    """x^y for x > 0."""
    return exp(y * log(x))


# ------------------------------------------------------------------ vectorised twins (numpy)


def sin_v(x: np.ndarray) -> np.ndarray:
    """fx_sin elementwise (numpy ufuncs are exactly rounded and never fused)."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return _trig_v(x, 0)


def cos_v(x: np.ndarray) -> np.ndarray:
    """fx_cos elementwise."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return _trig_v(x, 1)


def _trig_v(x: np.ndarray, shift: int) -> np.ndarray:
    # cos(x) = sin(x + pi/2): the quadrant of fx_cos is fx_sin's plus one
    k = np.floor(x * TWO_OVER_PI + 0.5)
    small = np.abs(x) <= QUARTER_PI
    k = np.where(small, 0.0, k)
    r = x - k * PIO2_1
    t = k * PIO2_2
    h = r - t
    lo = (r - h) - t
    t3 = k * PIO2_3
    h2 = h - t3
    lo = lo + ((h - h2) - t3)
    lo = lo - k * PIO2_4
    h = h2 + lo
    lo = lo - (h - h2)
    h = np.where(small, x, h)
    lo = np.where(small, 0.0, lo)
    q = (np.where(np.abs(k) < 536870912.0, k, 0.0).astype(np.int64) + shift) & 3
    s = _sin_kernel(h, lo)
    c = _cos_kernel(h, lo)
    out = np.select([q == 0, q == 1, q == 2, q == 3], [s, c, -s, -c])
    return np.where(np.abs(k) < 536870912.0, out, np.nan)


def atan_v(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _atan_v(x)


def _atan_v(x: np.ndarray) -> np.ndarray:
    a = np.abs(x)
    t0 = (2.0 * a - 1.0) / (2.0 + a)
    t1 = (a - 1.0) / (a + 1.0)
    t2 = (a - 1.5) / (1.0 + 1.5 * a)
    t3 = -1.0 / a
    i = np.select([a < 0.6875, a < 1.1875, a < 2.4375], [0, 1, 2], 3)
    t = np.choose(i, [t0, t1, t2, t3])
    hi = np.take(_AT_HI, i)
    lo = np.take(_AT_LO, i)
    r = np.where(a < 0.4375, a + _atan_tail_v(a), hi + (t + (_atan_tail_v(t) + lo)))
    r = np.where(x < 0, -r, r)
    return np.where(np.isnan(x), x, r)


def pow_pos_v(x: float, y: np.ndarray) -> np.ndarray:
    """x^y elementwise over y, for one x > 0 (the multisine's log-spaced frequencies)."""
    return np.array([pow_pos(x, float(v)) for v in np.asarray(y, dtype=np.float64)])

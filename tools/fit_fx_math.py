"""Derive the polynomial coefficients of fmus/common/fx_math.h (and flexobs.reference.fxmath).

The kernels approximate, on the reduced ranges the argument reduction leaves,

* atan(t) - t   = t z A(z),   z = t^2 in [0, (7/16)^2]      (fx__atan_tail)
* sin(r) - r    = r z S(z),   z = r^2 in [0, (pi/4)^2]       (fx__sin_kernel)
* cos(r) - 1 + z/2 = z^2 C(z)                                 (fx__cos_kernel)

(A also on the narrower |t| <= 1/16, where the models call it most) by Chebyshev interpolation (mpmath.chebyfit: near-minimax, far shorter than the Taylor series
for the same accuracy) with the fewest terms whose error leaves the kernel's final sum exact to
well under an ulp. The coefficients are rounded to double; the C header and the Python twin
carry them as hex literals. Run: ``python tools/fit_fx_math.py`` (prints the literals, the
fit errors and a sampled ulp check of the Python twin against mpmath).
"""

from __future__ import annotations

import inspect
import sys

import mpmath as mp

PREC = 256  # bits, for the fits (and the constants below)
mp.mp.prec = PREC

#: the fit's error enters the result multiplied by w = z_max (S, A: r z S, t z A) or z_max^2
#: (C: z^2 C) on a result of about r, t or 1; each fit keeps w * error under 2^-57, under 1/16 ulp
TARGET = mp.mpf(2) ** -57
EDGE = mp.mpf("1.0001")  # the reduced argument may exceed pi/4 (7/16, 1/16) by rounding


def _a(z):
    t = mp.sqrt(z)
    return (mp.atan(t) - t) / (t * z)


def _s(z):
    r = mp.sqrt(z)
    return (mp.sin(r) - r) / (r * z)


def _c(z):
    r = mp.sqrt(z)
    return (mp.cos(r) - 1 + z / 2) / (z * z)


#: name: (function, z_max, power of z_max that weights the error)
KERNELS = {
    "A": (_a, (mp.mpf(7) / 16) ** 2 * EDGE, 1),
    # the same for |t| <= 1/16, where atan spends most calls: the plant's motor speed is mostly
    # above 16 rad/s (t = -1/|dq2m|)
    "A_SMALL": (_a, (mp.mpf(1) / 16) ** 2 * EDGE, 1),
    "S": (_s, (mp.pi / 4) ** 2 * EDGE, 1),
    "C": (_c, (mp.pi / 4) ** 2 * EDGE, 2),
}


def fit(name: str) -> tuple[list[float], float]:
    """Fewest-term fit within TARGET: coefficients lowest first, rounded to double."""
    f, top, power = KERNELS[name]
    # mpmath >= 1.4 asks for asc=True (ascending powers); 1.3 returns descending powers only
    asc = "asc" in inspect.signature(mp.chebyfit).parameters
    with mp.workprec(PREC):
        for n in range(2, 40):
            poly, err = mp.chebyfit(f, [0, top], n, error=True, **({"asc": True} if asc else {}))
            if err * top**power < TARGET:
                return [float(c) for c in (poly if asc else reversed(poly))], float(err)
    raise SystemExit(f"{name}: no fit within {TARGET}")


def main() -> None:
    for name in KERNELS:
        coeffs, err = fit(name)
        print(f"{name}: {len(coeffs)} terms, fit error {err:.3g}")
        print("    " + ", ".join(c.hex() for c in coeffs))
    sys.path.insert(0, "src")
    import numpy as np

    from flexobs.reference import fxmath

    g = np.random.default_rng(3)
    cases = {
        "sin": (fxmath.sin, mp.sin, g.uniform(-2e4, 2e4, 20000)),
        "cos": (fxmath.cos, mp.cos, g.uniform(-2e4, 2e4, 20000)),
        "atan": (fxmath.atan, mp.atan, np.concatenate([g.uniform(-3, 3, 20000),
                                                       10 ** g.uniform(-8, 8, 10000)])),
    }  # fmt: skip
    mp.mp.prec = 120
    for name, (f, ref, xs) in cases.items():
        worst = 0.0
        for x in xs:
            r = ref(mp.mpf(float(x)))
            worst = max(worst, float(abs(mp.mpf(f(float(x))) - r) / np.spacing(abs(float(r)))))
        print(f"fxmath.{name}: max error {worst:.3f} ulp over {len(xs)} random arguments")


if __name__ == "__main__":
    main()

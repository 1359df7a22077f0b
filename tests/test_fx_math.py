"""fmus/common's own math and random numbers: accurate to an ulp, and bit-identical to Python."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

from flexobs.reference import rng
from flexobs.toolchain import COMPILE_FLAGS, find_compiler

COMMON = Path(__file__).resolve().parents[1] / "fmus" / "common"

# compiled with the FMUs' flags, so only what is marked visible is exported
SOURCE = r"""
#include "fx_math.h"
#include "fx_rng.h"
#pragma GCC visibility push(default)
double t_sin(double x) { return fx_sin(x); }
double t_cos(double x) { return fx_cos(x); }
double t_atan(double x) { return fx_atan(x); }
double t_exp(double x) { return fx_exp(x); }
double t_log(double x) { return fx_log(x); }
double t_normal(uint64_t s, uint64_t st, uint64_t c) { return fx_rng_normal(s, st, c); }
double t_uniform(uint64_t s, uint64_t st, uint64_t c) { return fx_rng_uniform(s, st, c); }
#pragma GCC visibility pop
"""


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    d = tmp_path_factory.mktemp("fx")
    (d / "t.c").write_text(SOURCE)
    so = d / "t.so"
    cmd = [find_compiler().path, *COMPILE_FLAGS, f"-I{COMMON}", str(d / "t.c"), "-o", str(so)]
    subprocess.run([*cmd, "-lm"], check=True)
    L = ctypes.CDLL(str(so))
    for name in ("t_sin", "t_cos", "t_atan", "t_exp", "t_log"):
        getattr(L, name).restype = ctypes.c_double
        getattr(L, name).argtypes = [ctypes.c_double]
    for name in ("t_normal", "t_uniform"):
        getattr(L, name).restype = ctypes.c_double
        getattr(L, name).argtypes = [ctypes.c_uint64] * 3
    return L


def _max_ulp_error(f, ref, xs) -> float:
    mp.mp.prec = 120
    worst = 0.0
    for x in xs:
        y = f(float(x))
        r = ref(mp.mpf(float(x)))
        if r == 0:
            assert y == 0
            continue
        worst = max(worst, float(abs(mp.mpf(y) - r) / mp.mpf(np.spacing(abs(float(r))))))
    return worst


_g = np.random.default_rng(1)
TRIG = np.concatenate(
    [
        _g.uniform(-1, 1, 1500),
        _g.uniform(-30, 30, 1500),
        _g.uniform(-2e4, 2e4, 1500),
        _g.uniform(-1e8, 1e8, 300),
        [np.pi / 4, np.pi / 2, np.pi, 355.0, 103993.0, 1e-300],
    ]
)


@pytest.mark.parametrize(
    "name,ref,xs",
    [
        ("t_sin", mp.sin, TRIG),
        ("t_cos", mp.cos, TRIG),
        (
            "t_atan",
            mp.atan,
            np.concatenate([_g.uniform(-3, 3, 3000), 10 ** _g.uniform(-10, 10, 1500)]),
        ),
        ("t_exp", mp.exp, np.concatenate([_g.uniform(-20, 20, 2000), _g.uniform(-700, 700, 1000)])),
        (
            "t_log",
            mp.log,
            np.concatenate([_g.uniform(0.1, 10, 2000), 10 ** _g.uniform(-300, 300, 1000)]),
        ),
    ],
)
def test_within_one_ulp(lib, name, ref, xs):
    assert _max_ulp_error(getattr(lib, name), ref, xs) < 1.0


def test_out_of_range_is_nan_not_wrong(lib):
    assert np.isnan(lib.t_sin(1e12)) and np.isnan(lib.t_cos(-1e12))
    assert np.isnan(lib.t_atan(float("nan")))
    assert lib.t_atan(float("inf")) == pytest.approx(np.pi / 2)


def test_c_random_numbers_equal_python_bitwise(lib):
    for seed, stream in ((0, 1), (12345, 3), (2**63 + 5, 2)):
        for c in (0, 1, 2, 999, 10**9):
            assert lib.t_normal(seed, stream, c) == rng.normal(seed, stream, c)
            assert lib.t_uniform(seed, stream, c) == rng.uniform(seed, stream, c)


def test_python_twin_equals_c_bitwise(lib):
    """flexobs.reference.fxmath must return the C functions' bits: the reference relies on it."""
    from flexobs.reference import fxmath

    g = np.random.default_rng(7)
    # the atan kernel switches polynomials at |t| = 1/16: t = a below 7/16, t = -1/a above 2.4375
    edges = [s * np.nextafter(e, d) for e in (16.0, 0.0625) for d in (0, 1e9) for s in (1, -1)]
    xs = np.concatenate([TRIG, g.uniform(-600, 600, 2000), [0.0, -0.0, np.nan, 16.0], edges])
    for py, c in ((fxmath.sin, lib.t_sin), (fxmath.cos, lib.t_cos), (fxmath.atan, lib.t_atan)):
        a = np.array([py(float(x)) for x in xs])
        b = np.array([c(float(x)) for x in xs])
        assert np.array_equal(a, b, equal_nan=True), py.__name__
    assert np.array_equal(fxmath.sin_v(xs), [lib.t_sin(float(x)) for x in xs], equal_nan=True)
    assert np.array_equal(fxmath.cos_v(xs), [lib.t_cos(float(x)) for x in xs], equal_nan=True)
    assert np.array_equal(fxmath.atan_v(xs), [lib.t_atan(float(x)) for x in xs], equal_nan=True)
    for x in g.uniform(-700, 700, 2000):
        assert fxmath.exp(float(x)) == lib.t_exp(float(x))
    for x in 10 ** g.uniform(-300, 300, 2000):
        assert fxmath.log(float(x)) == lib.t_log(float(x))


def test_coefficients_are_the_derived_fits():
    """The kernels' literals are tools/fit_fx_math.py's fits, not hand-edited numbers."""
    import importlib.util

    from flexobs.reference import fxmath

    path = Path(__file__).resolve().parents[1] / "tools" / "fit_fx_math.py"
    spec = importlib.util.spec_from_file_location("fit_fx_math", path)
    fit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fit)
    literals = {"A": fxmath._A, "A_SMALL": fxmath._A_SMALL, "S": fxmath._S, "C": fxmath._C}
    for name, coeffs in literals.items():
        assert fit.fit(name)[0] == coeffs, name

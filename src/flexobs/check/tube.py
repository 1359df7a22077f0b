"""The tube around a golden curve: pyfunnel, the csv-compare algorithm of the Modelica
libraries' regression tests (LBNL's funnel, a small C library).

Our tolerances map one to one onto pyfunnel's (``compareAndReport``): ``x_tol`` -> ``atolx``
and ``y_tol`` -> ``atoly`` (absolute, in s and in the signal's unit), ``x_rtol`` -> ``rtolx``
and ``y_rtol`` -> ``rtoly`` (relative to the range of the reference's time and values).  The
funnel builds a tube around the reference curve: around each reference point a rectangle of
half-widths x and y tolerance, their union's lower and upper envelope the bounds, so that an
edge shifted by less than the x tolerance stays inside even where the values jump; a test
point's error is its distance outside the tube (0 inside), on the test's own time grid (no
resampling: a 400 us edge is not lost).  docs/check.md has the picture.

pyfunnel needs the same first and last x on both curves: both are cut to their common time
span (and the window), the ends interpolated onto it.  Where pyfunnel has no binary for the
platform, a tube is one clear error.
"""

from __future__ import annotations

import math
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexobs.errors import InputError

__all__ = ["Tube", "funnel"]

#: one funnel at a time per process: the C library is not thread-safe (two threads comparing at
#: once corrupted the heap: "double free or corruption", measured with --workers 2)
_FUNNEL_LOCK = threading.Lock()


@dataclass(frozen=True)
class Tube:
    """A comparison: the test curve's points, their errors and the tube's bounds."""

    x: np.ndarray
    y: np.ndarray
    errors: np.ndarray  # distance outside the tube at each (x, y), 0 inside
    lower: tuple[np.ndarray, np.ndarray]  # (x, y) of the lower bound
    upper: tuple[np.ndarray, np.ndarray]
    reference: tuple[np.ndarray, np.ndarray]

    @property
    def outside(self) -> int:
        return int(np.count_nonzero(self.errors > 0))

    @property
    def worst(self) -> int:
        return int(np.argmax(self.errors))


def _cut(x: np.ndarray, y: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """The curve on [a, b], its ends interpolated onto a and b."""
    inside = (x > a) & (x < b)
    xs = np.concatenate(([a], x[inside], [b]))
    return xs, np.concatenate(([np.interp(a, x, y)], y[inside], [np.interp(b, x, y)]))


def funnel(
    x_ref: np.ndarray,
    y_ref: np.ndarray,
    x_test: np.ndarray,
    y_test: np.ndarray,
    *,
    x_tol: float = 0.0,
    y_tol: float = 0.0,
    x_rtol: float = 0.0,
    y_rtol: float = 0.0,
    window: tuple[float, float] = (-math.inf, math.inf),
) -> Tube:
    """Compare a test curve with the tube around a reference curve (pyfunnel)."""
    try:
        import pyfunnel
    except ImportError:
        msg = "a tube criterion needs the pyfunnel package (pip install pyfunnel)"
        raise InputError(msg) from None
    x_ref, y_ref = np.asarray(x_ref, dtype=float), np.asarray(y_ref, dtype=float)
    x_test, y_test = np.asarray(x_test, dtype=float), np.asarray(y_test, dtype=float)
    a = max(x_ref[0], x_test[0], window[0])
    b = min(x_ref[-1], x_test[-1], window[1])
    if not a < b:
        raise InputError(f"tube: the curves share no time span (window [{a:g}, {b:g}] s)")
    (xr, yr), (xt, yt) = _cut(x_ref, y_ref, a, b), _cut(x_test, y_test, a, b)
    with tempfile.TemporaryDirectory(prefix="flexobs-tube-") as out:
        try:
            with _FUNNEL_LOCK:
                status = pyfunnel.compareAndReport(
                    xr.tolist(),
                    yr.tolist(),
                    xt.tolist(),
                    yt.tolist(),
                    outputDirectory=out,
                    atolx=x_tol,
                    atoly=y_tol,
                    rtolx=x_rtol,
                    rtoly=y_rtol,
                )
        except RuntimeError as exc:  # no binary for this platform, or it failed to load
            raise InputError(f"tube: pyfunnel cannot run here: {exc}") from None
        if status != 0:  # pyfunnel has printed the C library's log (stdout is not redirected:
            # that would swallow what other threads print meanwhile)
            raise InputError(f"tube: pyfunnel failed (status {status}; its log is above)")
        read = {n: _read(Path(out) / f"{n}.csv") for n in ("errors", "lowerBound", "upperBound")}
    errors = read["errors"]
    return Tube(xt, yt, np.abs(errors[1]), read["lowerBound"], read["upperBound"], (xr, yr))


def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return data[:, 0].copy(), data[:, 1].copy()

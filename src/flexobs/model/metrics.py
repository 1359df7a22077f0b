"""Reconstruction metrics (paper Sec. 6.2)."""

from __future__ import annotations

import numpy as np

__all__ = ["fit_percent", "fit_or_none", "rms"]


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """FIT = 100 (1 - ||Y - Y_hat|| / ||Y - mean(Y)||), Sec. 6.2, on link-2 velocity."""
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.shape != y_hat.shape or y.size < 2:
        raise ValueError("fit needs two signals of the same length >= 2")
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        raise ValueError("fit is undefined for a constant reference signal")
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / den))


def fit_or_none(y: np.ndarray, y_hat: np.ndarray) -> float | None:
    """:func:`fit_percent`, or None where the FIT is undefined: a constant reference (a robot
    at rest, dq2 = 0 throughout: Sec. 6.2's denominator is 0) or fewer than two samples."""
    y = np.asarray(y, dtype=float)
    if y.size < 2 or not np.any(y != y[0]):
        return None
    return fit_percent(y, y_hat)


def rms(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x)))

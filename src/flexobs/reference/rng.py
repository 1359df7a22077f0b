"""Counter-based random numbers, bit-identical in Python and in the FMUs' C code.

A value is a pure function of (seed, stream, counter): no generator state to carry, so the
plant's encoder noise at tick k and the excitation's noise are the same in the numpy reference,
the C FMUs and the pythonfmu FMUs, whatever order they are drawn in. Only exactly rounded
operations are used (64-bit integer arithmetic; one exact integer-to-double conversion):

* ``block``: two rounds of the splitmix64 finaliser over seed, stream and counter.
* ``uniform``: 53 random bits, u in [0, 1).
* ``normal``: Irwin-Hall sum of 12 uniforms (32 bits each, midpoint-centred) minus 6: mean 0,
  variance 1 exactly, bounded by +-6 (an encoder's noise is bounded too). Every partial sum is
  an integer below 2^37, so the result is exact.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "block",
    "uniform",
    "normal",
    "STREAM_ENCODER",
    "STREAM_PHASE",
    "STREAM_EXCITATION",
    "STREAM_TORQUE",
    "STREAM_AXIS3",
]

STREAM_ENCODER = 1
STREAM_PHASE = 2
STREAM_EXCITATION = 3
STREAM_TORQUE = 4  # the plant's motor-torque (process) noise
STREAM_AXIS3 = 8  # the axis-3 sweep's waypoints (reference.axis3_sweep, issue 18)

_M = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15
_C1 = 0xBF58476D1CE4E5B9
_C2 = 0x94D049BB133111EB


def _mix(z: int) -> int:
    z = ((z ^ (z >> 30)) * _C1) & _M
    z = ((z ^ (z >> 27)) * _C2) & _M
    return z ^ (z >> 31)


def block(seed: int, stream: int, counter: int) -> int:
    """64 random bits for (seed, stream, counter); all three taken modulo 2^64."""
    key = _mix((seed & _M) ^ ((stream * _GOLDEN) & _M))
    return _mix((key + counter * _GOLDEN) & _M)


def uniform(seed: int, stream: int, counter: int) -> float:
    return (block(seed, stream, counter) >> 11) * 2.0**-53


def normal(seed: int, stream: int, counter: int) -> float:
    total = 0
    for j in range(6):
        b = block(seed, stream, 6 * counter + j)
        total += 2 * (b >> 32) + 2 * (b & 0xFFFFFFFF) + 2
    return (total - 12 * 2**32) * 2.0**-33


# ---- vectorised twins (numpy uint64 arithmetic wraps modulo 2^64, as C does) ----------------


def _mix_v(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * np.uint64(_C1)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(_C2)
    return z ^ (z >> np.uint64(31))


def block_v(seed: int, stream: int, counters: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        key = _mix_v(np.array([(seed & _M) ^ ((stream * _GOLDEN) & _M)], dtype=np.uint64))
        c = np.asarray(counters, dtype=np.uint64)
        return _mix_v(key + c * np.uint64(_GOLDEN))


def uniform_v(seed: int, stream: int, counters: np.ndarray) -> np.ndarray:
    return (block_v(seed, stream, counters) >> np.uint64(11)).astype(np.float64) * 2.0**-53


def normal_v(seed: int, stream: int, counters: np.ndarray) -> np.ndarray:
    c = np.asarray(counters, dtype=np.uint64)
    total = np.zeros(c.shape, dtype=np.int64)
    for j in range(6):
        b = block_v(seed, stream, np.uint64(6) * c + np.uint64(j))
        hi = (b >> np.uint64(32)).astype(np.int64)
        lo = (b & np.uint64(0xFFFFFFFF)).astype(np.int64)
        total += 2 * hi + 2 * lo + 2
    return (total - 12 * 2**32).astype(np.float64) * 2.0**-33

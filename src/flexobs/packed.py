"""Packed tables: double arrays carried by one String FMU parameter (issue 27).

FMI 2 has no arrays, and an FMU that declares every table entry as a scalar parameter costs an
importer per variable (docs/fmus.md). A String parameter with ``packs = [...]`` in its
description.toml carries the named ``[[internal]]`` double arrays instead, in this encoding
(the C twin is fmus/common/fmu_packed.c):

    ""                                  every packed value +0.0 (the start value)
    "fxp1:" CRC ":" BASE64              otherwise

BASE64 (RFC 4648, with padding) of the arrays' values in the order of ``packs``, each array
row-major, each value IEEE 754 binary64 little-endian; CRC the 8 lowercase hex digits of the
CRC-32 (ISO-HDLC, zlib's) of those bytes. A value is taken only if the length fits the arrays,
the checksum matches and every value is finite.
"""

from __future__ import annotations

import base64
import binascii
import zlib
from collections.abc import Sequence

import numpy as np

from flexobs.errors import ParameterError

__all__ = ["PREFIX", "pack", "unpack"]

PREFIX = "fxp1:"


def pack(arrays: Sequence[np.ndarray]) -> str:
    """The String value that carries ``arrays`` (in the order of the variable's ``packs``)."""
    values = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays])
    if not np.all(np.isfinite(values)):
        raise ParameterError("a packed table holds a value that is not finite")
    raw = values.astype("<f8").tobytes()
    if not any(raw):  # all +0.0: the start value
        return ""
    return f"{PREFIX}{zlib.crc32(raw):08x}:{base64.b64encode(raw).decode('ascii')}"


def unpack(text: str, shapes: Sequence[tuple[int, ...]], name: str = "value") -> list[np.ndarray]:
    """The arrays of ``shapes`` that ``text`` carries; ParameterError says why it is refused."""
    sizes = [int(np.prod(s)) for s in shapes]
    if text == "":
        return [np.zeros(s) for s in shapes]
    if not text.startswith(PREFIX) or text[len(PREFIX) + 8 : len(PREFIX) + 9] != ":":
        raise ParameterError(f"{name}: not a packed table (expected '{PREFIX}<crc32>:<base64>')")
    crc, body = text[len(PREFIX) : len(PREFIX) + 8], text[len(PREFIX) + 9 :]
    try:
        raw = base64.b64decode(body, validate=True)
    except (binascii.Error, ValueError):
        raise ParameterError(f"{name}: the packed table is not valid base64") from None
    if len(raw) != 8 * sum(sizes):
        raise ParameterError(
            f"{name}: the packed table holds {len(raw) // 8} values, the FMU's tables {sum(sizes)}"
        )
    if f"{zlib.crc32(raw):08x}" != crc:
        raise ParameterError(f"{name}: the packed table's checksum does not match its values")
    values = np.frombuffer(raw, dtype="<f8").astype(float)
    if not np.all(np.isfinite(values)):
        raise ParameterError(f"{name}: the packed table holds a value that is not finite")
    out, at = [], 0
    for shape, size in zip(shapes, sizes, strict=True):
        out.append(values[at : at + size].reshape(shape).copy())
        at += size
    return out

"""Is a committed generated file (ssp/*.ssv, the start values in fmus/*/description.toml)
current, i.e. what the design code computes now?

Not entry-wise at 1e-12: the designs solve pole-placement, DARE and Diophantine problems whose
small entries come out of cancellation, and those are not reproducible to 12 digits across
CPUs, BLAS kernels and library versions (Gamma1[4] = 7.86e-11 differed in its 9th digit
between a Xeon and an EPYC). A matrix or vector is compared as a whole, scaled to its norm.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import numpy as np

#: |stored - fresh| <= ARTEFACT_RTOL * ||fresh|| (Frobenius norm of the whole matrix or vector).
#: Measured: up to 8e-11 * ||M|| (A_do and C_do of the 6L+do designs, committed on a Xeon vs
#: recomputed on an EPYC with OpenBLAS's Haswell or Prescott kernels), so 1e-9 leaves a factor
#: 10; a stale file is farther off: changing K22 or Jm2 by 1e-9 (relative) moves the designs by
#: 1e-9 * ||M|| already, any real change of a pole or a formula by orders of magnitude more.
ARTEFACT_RTOL = 1e-9

_INDEXED = re.compile(r"(\w+)\[(\d+(?:,\d+)*)\]")


def assert_current(
    stored: Mapping[str, object], fresh: Mapping[str, object], where: str, scalar_rtol: float
) -> None:
    """Every name of ``fresh`` has its value in ``stored``: a scalar within ``scalar_rtol``
    (entry-wise, as before: these are no products of cancellation), each family ``M[i,j]`` /
    ``v[i]`` within ARTEFACT_RTOL of the fresh one's norm."""
    if "lpv_tables" in fresh:  # the packed LPV tables (issue 27): compared entry by entry
        from flexobs.reference.lpv_observer import lpv_table_entries

        stored = {**stored, **lpv_table_entries(str(stored["lpv_tables"]))}
        fresh = {**fresh, **lpv_table_entries(str(fresh["lpv_tables"]))}
        del stored["lpv_tables"], fresh["lpv_tables"]
    families: dict[str, list[str]] = {}
    for name in fresh:
        m = _INDEXED.fullmatch(name)
        if m is None:
            a, b = stored[name], fresh[name]
            assert a == b or np.isclose(a, b, rtol=scalar_rtol, atol=0), (where, name, a, b)
        else:
            families.setdefault(m.group(1), []).append(name)
    for base, names in families.items():
        a = np.array([stored[n] for n in names], dtype=float)
        b = np.array([fresh[n] for n in names], dtype=float)
        err, norm = float(np.abs(a - b).max()), float(np.linalg.norm(b))
        assert err <= ARTEFACT_RTOL * norm, (where, base, f"max |diff| {err:.3g}, norm {norm:.3g}")

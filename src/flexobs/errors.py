"""Typed errors of the library; the CLI turns each into one line and exit status 2 (1 for an
InfrastructureError: a sweep stopped by its machinery, not by bad input)."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class FlexobsError(Exception):
    """Base class of every error the library raises on bad input."""


class ParameterError(FlexobsError, ValueError):
    """An unphysical, unknown or malformed parameter."""


class DesignError(FlexobsError, ValueError):
    """An observer or disturbance-observer design that cannot be made (and why)."""


class SSPError(FlexobsError, ValueError):
    """A malformed or inconsistent SSP system, SSD, SSV or SSM file."""


class FMUError(FlexobsError, RuntimeError):
    """An FMU refused a call or could not be built or loaded."""


class InputError(FlexobsError, ValueError):
    """A malformed user input file (CSV log, JSON matrix, ...)."""


class ResourceError(FlexobsError, ValueError):
    """A run that would need more memory than the machine has (refused before it starts)."""


class InfrastructureError(FlexobsError, RuntimeError):
    """The machinery a sweep's runs need failed: the scheduler or every worker lost, a cache
    or disk unwritable. Never a run's result (ARCHITECTURE Sec. 5: the results table holds
    only what the runs produced): the sweep stops, keeps what finished, and a plain rerun
    resumes the rest. The CLI prints it as one line with exit status 1."""


def close_matches(name: str, names: Iterable[str], n: int = 3) -> list[str]:
    """Names that look like ``name`` (case-insensitive), for "did you mean" hints."""
    by_lower: dict[str, str] = {}
    for x in names:
        by_lower.setdefault(x.lower(), x)
    return [by_lower[m] for m in difflib.get_close_matches(name.lower(), by_lower, n=n)]


def unknown_name(what: str, name: str, known: Iterable[str]) -> str:
    """The one message for a name that is not one of ``known``: ``unknown key 'x' (did you
    mean 'y'?); known: a, b`` (the known list is left out when it is long)."""
    known = list(known)
    near = close_matches(name, known, n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    listing = f"; known: {', '.join(known)}" if len(known) <= 20 else ""
    return f"unknown {what} {name!r}{hint}{listing}"

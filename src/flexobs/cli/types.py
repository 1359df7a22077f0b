"""Argument types shared by every command: one rule per kind of value (ARCHITECTURE Sec. 7)."""

from __future__ import annotations

import argparse
import math

__all__ = [
    "Parser",
    "SEED_MAX",
    "ENCODER_BITS_MAX",
    "seed",
    "encoder_bits",
    "jobs",
    "finite_float",
    "positive_float",
    "add_coulomb_options",
]

#: seeds are integers in 0..2**31-1 in every command (the FMUs' seed parameter is an Int32)
SEED_MAX = 2**31 - 1
#: the plant quantises to 2**bits counts per turn for bits in 0..40 (0 = ideal encoder); the
#: design's rule (flexobs.design.kalman), restated here so that --help imports no numpy
ENCODER_BITS_MAX = 40


def _integer(text: str, what: str, low: int, high: int) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text!r} is not an integer") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"{what} {value} must be in {low}..{high}")
    return value


def seed(text: str) -> int:
    """A seed: an integer in 0..2**31-1."""
    return _integer(text, "seed", 0, SEED_MAX)


def encoder_bits(text: str) -> int:
    """Encoder resolution in bits: an integer in 0..40 (0 = ideal encoder)."""
    return _integer(text, "encoder bits", 0, ENCODER_BITS_MAX)


def jobs(text: str) -> int:
    """How many compilations at once: an integer in 1..1024."""
    return _integer(text, "jobs", 1, 1024)


def finite_float(text: str) -> float:
    """A finite number (no NaN, no inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (a duration, a timeout)."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr, exit status 2 (the CLI's
    contract; ``--help`` shows the usage)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"flexobs: error: {message} (see {self.prog} --help)\n")


def add_coulomb_options(p: argparse.ArgumentParser) -> None:
    """--coulomb (Eq. (27) at the estimate) or --coulomb-enc (at the encoder's velocity)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--coulomb", action="store_true", help="Coulomb compensation (Eq. (27))")
    g.add_argument(
        "--coulomb-enc",
        action="store_true",
        help="Eq. (27)'s compensation at the encoder's velocity (q2m(k)-q2m(k-1))/Ts "
        "(variant suffix +coulomb-enc)",
    )

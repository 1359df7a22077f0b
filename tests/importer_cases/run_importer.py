"""One run of an .ssp in libcosim or ecos, in a fresh process (a crash there cannot take pytest
down with it).

Usage: python run_importer.py {libcosim,ecos} SSP N OUT.npz [--parameter-set NAME]
       [--step-from-ssd] VAR...
Writes the recorded signals (``time`` and each ``Comp.var``) to OUT.npz. Exit status 3 with
``UNAVAILABLE: reason`` on stdout: the importer cannot be loaded on this machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the support package
from support.importers import ImporterUnavailable, run_ecos, run_libcosim  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("importer", choices=["libcosim", "ecos"])
    ap.add_argument("ssp")
    ap.add_argument("n", type=int)
    ap.add_argument("out")
    ap.add_argument("--parameter-set")
    ap.add_argument("--step-from-ssd", action="store_true")
    ap.add_argument("record", nargs="+")
    a = ap.parse_args()
    try:
        if a.importer == "libcosim":
            out = run_libcosim(a.ssp, a.n, a.record, step_from_ssd=a.step_from_ssd)
        else:
            out = run_ecos(a.ssp, a.n, a.record, parameter_set=a.parameter_set)
    except ImporterUnavailable as e:
        print(f"UNAVAILABLE: {e}", flush=True)
        return 3
    np.savez(a.out, **out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""One run of an .ssp through our master in a fresh process (for the pythonfmu flavour).

Usage: python ssp_case.py SSP VARIANT PARAMS STOP_TIME -> prints the recorded signals as JSON.
       python ssp_case.py SSP --as-bound STOP_TIME VAR... -> the .ssp's own bindings, VAR...
"""

from __future__ import annotations

import json
import sys

from fmu_driver import skip_shutdown

from flexobs.cosim import Master
from flexobs.ssp.simulation import SIGNALS, variant_parameters


def main() -> None:
    if sys.argv[2] == "--as-bound":
        ssp, stop, record = sys.argv[1], float(sys.argv[3]), sys.argv[4:]
        extra = None
    else:
        ssp, variant, params, stop = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
        extra = {"Plant": [f"resources/{params}.ssv", {"encoder_bits": 0}]}
        extra.update(variant_parameters(variant, set(), params))
        record = list(SIGNALS.values())
    with Master(ssp, extra_parameters=extra, record=record, progress=False) as m:
        out = m.run(stop)
    print(json.dumps({k: v.tolist() for k, v in out.items()}), flush=True)
    skip_shutdown()


if __name__ == "__main__":
    main()

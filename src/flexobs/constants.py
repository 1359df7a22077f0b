"""The time base of the paper's controller, defined once (paper Sec. 2, ARCHITECTURE Sec. 3).

Everything else imports these or reads them from an FMU's description; the FMUs' own
description.toml files carry the same numbers, and a test checks that they agree.
"""

from __future__ import annotations

__all__ = ["TS", "DELAY", "SUBSTEPS", "FIT_START", "WORKER_TIMEOUT"]

#: Sampling period of the controller and the observers [s] (the tick).
TS = 4.0e-4
#: Transport delay from the current command to the motor [s]: Ts + 250 us.
DELAY = 6.5e-4
#: RK4 sub-steps per tick (h = Ts/8 = 50 us: the delayed command switches at 250 us = 5 h).
SUBSTEPS = 8
#: The fit is computed after the first 0.2 s (the observers' transient is excluded).
FIT_START = 0.2
#: A sweep stops when its dask cluster has had no worker this long [s] (``--worker-timeout``).
WORKER_TIMEOUT = 300.0

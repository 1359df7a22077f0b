"""A generic SSP 1.0 co-simulation master for FMI 2.0 / 3.0 Co-Simulation FMUs, on fmpy.

It knows SSP and FMI and nothing about the models it runs::

    from flexobs.cosim import Master, read_csv_columns

    m = Master("system.ssp",
               extra_parameters={"Observer": "resources/6L+coulomb.Observer.ssv"},
               record=["Plant.q2m", "Observer.dq2_hat"])
    result = m.run(4.0)            # {"time": ..., "Plant.q2m": ..., "Observer.dq2_hat": ...}
    print(m.schedule)              # the Gauss-Seidel order of one tick
    print(m.last_run.us_per_tick)  # measured cost of the tick loop

Modules: :mod:`~flexobs.cosim.ssp` (reading and validating the SSP), :mod:`.parameters` (SSV,
SSM, binding precedence), :mod:`.description` (modelDescription digest), :mod:`.schedule`
(dependency ordering), :mod:`.timebase` (clock/step agreement), :mod:`.fmu` (FMI bindings),
:mod:`.master` (set-up and run), :mod:`.plan` (what a tick touches), :mod:`.engines` (what
runs the ticks: :mod:`.loop` in Python, :mod:`.native` in C), :mod:`.csvlog` (CSV logs),
:mod:`.progress`.

The names below are imported from their modules at first use, so that importing a light
module such as :mod:`.engines` or :mod:`.csvlog` does not load fmpy and the master.
"""

from __future__ import annotations

import importlib
from typing import Any

# public name -> the module that defines it
_EXPORTS = {
    "read_csv_columns": "csvlog",
    "write_csv_columns": "csvlog",
    "Clock": "description",
    "FmuDescription": "description",
    "Variable": "description",
    "read_fmu_description": "description",
    "ENGINES": "engines",
    "Master": "master",
    "ParameterSource": "master",
    "RunStats": "master",
    "simulate": "master",
    "AppliedParameter": "parameters",
    "ParameterSet": "parameters",
    "ParameterValue": "parameters",
    "Schedule": "schedule",
    "Step": "schedule",
    "build_schedule": "schedule",
    "SSP": "ssp",
    "Component": "ssp",
    "Connection": "ssp",
    "Connector": "ssp",
    "Endpoint": "ssp",
    "load_ssp": "ssp",
    "TimeBase": "timebase",
    "time_base": "timebase",
}

__all__ = sorted(_EXPORTS, key=lambda name: (name[0].islower(), name))


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # once imported, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})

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
:mod:`.master` (the tick loop), :mod:`.csvlog` (CSV inputs), :mod:`.progress`.
"""

from flexobs.cosim.csvlog import read_csv_columns
from flexobs.cosim.description import Clock, FmuDescription, Variable, read_fmu_description
from flexobs.cosim.master import Master, ParameterSource, RunStats, simulate
from flexobs.cosim.parameters import AppliedParameter, ParameterSet, ParameterValue
from flexobs.cosim.schedule import Schedule, Step, build_schedule
from flexobs.cosim.ssp import SSP, Component, Connection, Connector, Endpoint, load_ssp
from flexobs.cosim.timebase import TimeBase, time_base

__all__ = [
    "SSP",
    "AppliedParameter",
    "Clock",
    "Component",
    "Connection",
    "Connector",
    "Endpoint",
    "FmuDescription",
    "Master",
    "ParameterSet",
    "ParameterSource",
    "ParameterValue",
    "RunStats",
    "Schedule",
    "Step",
    "TimeBase",
    "Variable",
    "build_schedule",
    "load_ssp",
    "read_csv_columns",
    "read_fmu_description",
    "simulate",
    "time_base",
]

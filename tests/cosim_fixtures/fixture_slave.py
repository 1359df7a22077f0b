"""The common part of the pythonfmu test slaves (delay, faulty, gain, source): the metadata and
one call per variable.  ``support.build_pythonfmu`` ships this file in every FMU's resources/,
next to the slave's script, which imports it from there."""

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave
from pythonfmu.enums import Fmi2Variability


class FixtureSlave(Fmi2Slave):
    author = "flexobs"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.0004)

    def declare(self, kind, name, causality, variability=None, *, start=None, getter=None):
        """Register variable ``name`` of ``kind`` (pythonfmu's Real, Integer, Boolean): the
        attribute of that name, set to ``start``, or the value of ``getter`` (an output that is
        recomputed whenever it is read, i.e. direct feed-through)."""
        options = {"causality": Fmi2Causality[causality]}
        if variability is not None:
            options["variability"] = Fmi2Variability[variability]
        if getter is not None:
            options["getter"] = getter
        else:
            setattr(self, name, start)
        self.register_variable(kind(name, **options))

"""pythonfmu flavour of the Plant component.

It runs the reference's step code (flexobs.fmu.pythonfmu.slaves).

Built by `flexobs build` with pythonfmu; runs wherever flexobs is importable.
"""

from flexobs.fmu.pythonfmu.slaves import PlantSlave


class Plant(PlantSlave):
    """Plant (FMI 2.0 Co-Simulation, pythonfmu)."""

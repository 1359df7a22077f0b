"""pythonfmu flavour of the DisturbanceObserver component.

It runs the reference's step code (flexobs.fmu.pythonfmu.slaves).

Built by `flexobs build` with pythonfmu; runs wherever flexobs is importable.
"""

from flexobs.fmu.pythonfmu.slaves import DisturbanceObserverSlave


class DisturbanceObserver(DisturbanceObserverSlave):
    """DisturbanceObserver (FMI 2.0 Co-Simulation, pythonfmu)."""

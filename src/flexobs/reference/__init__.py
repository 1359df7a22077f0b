"""The numpy reference: the semantic truth every FMU must reproduce (ARCHITECTURE Sec. 3).

Four systems in the Drake manner — each declares its ports and a periodic update at the tick
t_k = k Ts, and its state lives apart from it in a small state object:

* ``Excitation`` (excitation.py): Iref2(k), the seeded multisine + white noise of Sec. 6 or a
  slow back-and-forth profile with stops.
* ``Plant`` (plant.py): the nonlinear elastic-joint model, the 650 us input delay, RK4 at
  h = Ts/8, and the encoder sampled at the tick.
* ``Observer`` and ``DisturbanceObserver`` (observer.py): Eqs. (19), (27) and Sec. 5.2.

``runs.simulate`` wires them in one loop. ``fxmath`` and ``rng`` are the Python twins of the C
FMUs' own transcendental functions and random generator, so that both give the same bits.
"""

from flexobs.constants import FIT_START, SUBSTEPS
from flexobs.reference.excitation import MULTISINE_BLOCK, Excitation, ExcitationConfig
from flexobs.reference.observer import DisturbanceObserver, Observer, ObserverState
from flexobs.reference.plant import Plant, PlantState
from flexobs.reference.runs import (
    ObserverRun,
    PlantRun,
    n_ticks,
    run_observer,
    run_plant,
    run_position_loop,
    simulate,
)

__all__ = [
    "Excitation",
    "ExcitationConfig",
    "MULTISINE_BLOCK",
    "Plant",
    "PlantState",
    "Observer",
    "ObserverState",
    "DisturbanceObserver",
    "PlantRun",
    "ObserverRun",
    "n_ticks",
    "run_plant",
    "run_position_loop",
    "run_observer",
    "simulate",
    "SUBSTEPS",
    "FIT_START",
]

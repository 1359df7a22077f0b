"""Test FMU (FMI 2.0, pythonfmu): a ramp y = a*t + b at the communication point t.

Also an Integer tick counter ``n`` and a Boolean ``even`` (n is even), to check that the master
passes Integer and Boolean connections through.
"""

from fixture_slave import FixtureSlave
from pythonfmu import Boolean, Integer, Real


class Source(FixtureSlave):
    description = "ramp y = a*t + b, tick counter n, even = n % 2 == 0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t = 0.0
        self.declare(Real, "a", "parameter", "tunable", start=1.0)
        self.declare(Real, "b", "parameter", "tunable", start=0.0)
        self.declare(Real, "y", "output", getter=lambda: self.a * self.t + self.b)
        self.declare(Integer, "n", "output", "discrete", start=0)
        self.declare(Boolean, "even", "output", "discrete", getter=lambda: self.n % 2 == 0)

    def do_step(self, current_time, step_size):
        self.n += 1
        self.t = current_time + step_size
        return True

"""Test FMU (FMI 2.0, pythonfmu): direct feed-through y = k*u + c, no = ni + 1, bo = not bi."""

from fixture_slave import FixtureSlave
from pythonfmu import Boolean, Integer, Real


class Gain(FixtureSlave):
    description = "y = k*u + c with direct feed-through"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare(Real, "k", "parameter", "tunable", start=1.0)
        self.declare(Real, "c", "parameter", "tunable", start=0.0)
        self.declare(Real, "u", "input", start=0.0)
        self.declare(Integer, "ni", "input", "discrete", start=0)
        self.declare(Boolean, "bi", "input", "discrete", start=False)
        # outputs are getters: recomputed from the current input, i.e. direct feed-through
        self.declare(Real, "y", "output", getter=lambda: self.k * self.u + self.c)
        self.declare(Integer, "no", "output", "discrete", getter=lambda: self.ni + 1)
        self.declare(Boolean, "bo", "output", "discrete", getter=lambda: not self.bi)

    def do_step(self, current_time, step_size):
        return True

"""Test FMU (FMI 2.0, pythonfmu): a unit delay y(k) = u(k-1), y(0) = x0; no feed-through."""

from fixture_slave import FixtureSlave
from pythonfmu import Real


class Delay(FixtureSlave):
    description = "unit delay y(k) = u(k-1)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare(Real, "x0", "parameter", "fixed", start=0.0)
        self.declare(Real, "u", "input", start=0.0)
        self.declare(Real, "y", "output", start=0.0)

    def exit_initialization_mode(self):
        self.y = self.x0

    def do_step(self, current_time, step_size):
        self.y = self.u
        return True

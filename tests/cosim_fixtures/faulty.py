"""Test FMU (FMI 2.0, pythonfmu): refuses its doStep at tick ``fail_at`` with a logged reason."""

from fixture_slave import FixtureSlave
from pythonfmu import Integer, Real
from pythonfmu.enums import Fmi2Status


class Faulty(FixtureSlave):
    description = "fails at tick fail_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 0
        self.declare(Integer, "fail_at", "parameter", "fixed", start=3)
        self.declare(Real, "u", "input", start=0.0)

    def do_step(self, current_time, step_size):
        if self.k == self.fail_at:
            self.log(f"u = {self.u} refused at tick {self.k}", status=Fmi2Status.error)
            return False
        self.k += 1
        return True

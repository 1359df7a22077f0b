"""The pythonfmu (FMI 2.0) flavour of the four components: the reference's step code as FMUs.

Each slave registers exactly the variables of its component's ``fmus/<name>/description.toml``
(names, types, causalities, start values) and runs the step classes of ``flexobs.reference``:
outputs are computed on demand from the state and the inputs set at t_k, and ``do_step(t_k, Ts)``
is the tick's update followed by the continuous step to t_k + Ts, as in the C flavour. It serves
Python users and cross-checks the C code; the FMUs need flexobs importable where they run.

The scripts under ``fmus/<name>/<name>_slave.py`` subclass these classes (pythonfmu builds a
script, not a library class); ``flexobs build`` corrects the modelDescription pythonfmu writes.

Limitation (pythonfmu 0.6.9 and 0.7.0, not ours): a second fmi2Instantiate of a pythonfmu FMU
with three or more variables in the same process corrupts the interpreter's heap and crashes
it, even with the first instance alive (reproduced with a three-output slave of pythonfmu's
own kind; upstream NTNU-IHB/PythonFMU#213/#228). Instantiate each pythonfmu FMU once per
process; the tests run every pythonfmu case in a fresh process.
"""

from __future__ import annotations

import copy
import math
import pickle
from typing import Any

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String

from flexobs import reference as ref
from flexobs.constants import SUBSTEPS, TS
from flexobs.model.params import PlantParams
from flexobs.model.two_link import Axis3Motor, TwoLinkArm
from flexobs.packed import unpack
from flexobs.reference.axis3_sweep import Axis3SweepConfig
from flexobs.reference.plant import PLANT_OPTIONS
from flexobs.reference.two_axis_plant import TwoAxisPlant

__all__ = ["PlantSlave", "ObserverSlave", "DisturbanceObserverSlave", "ExcitationSlave"]

_CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "local": Fmi2Causality.local,
}
_VARIABILITY = {
    "fixed": Fmi2Variability.fixed,
    "tunable": Fmi2Variability.tunable,
    "discrete": Fmi2Variability.discrete,
    "continuous": Fmi2Variability.continuous,
}


#: descriptions read once per process and folder (pythonfmu builds an instance per
#: fmi2Instantiate).
_SPECS: dict[str, Any] = {}


def sliver_tolerance(t: float) -> float:
    """The C framework's time tolerance at t (fmu_internal.h ``time_tol``): relative to t, at
    most a quarter of the RK4 sub-step."""
    return min(1e-9 * max(abs(t), TS), 0.25 * TS / SUBSTEPS)


def _spec(resources: str | None, component: str) -> Any:
    """The component's description.toml from the FMU's own resources/ folder.

    ``flexobs build`` packs description.toml into every pythonfmu FMU (and pythonfmu's build
    instantiates the slave in fmus/<component>/, which holds it), so an FMU describes itself
    with the very file it was built from, wherever it runs.
    """
    from flexobs.fmu.spec import load_model

    if not resources:
        raise RuntimeError(f"{component}: the importer passed no resources folder")
    if resources not in _SPECS:
        _SPECS[resources] = load_model(resources)
    return _SPECS[resources]


class _ReferenceSlave(Fmi2Slave):
    """Registers the component's variables from its description; values live in ``self.v``."""

    component = ""  # directory under fmus/

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        spec = _spec(self.resources, self.component)
        self.description = spec.description
        self.v: dict[str, Any] = {}
        self.spec = spec
        for var in spec.variables:
            self.v[var.name] = var.start if var.start is not None else _zero(var.type)
            kind = {"Float64": Real, "Int32": Integer, "Boolean": Boolean, "String": String}[
                var.type
            ]
            extra: dict[str, Any] = {}
            if var.causality == "output":
                extra["getter"] = self._output_getter(var.name)
            else:
                extra["getter"] = self._value_getter(var.name)
            if var.causality in ("parameter", "input"):
                extra["setter"] = self._value_setter(var.name, var.type, var.causality)
            variability = var.variability
            if var.causality == "output" and var.clocked:
                variability = "discrete"
            self.register_variable(
                kind(
                    var.name,
                    causality=_CAUSALITY[var.causality],
                    variability=_VARIABILITY[variability],
                    description=var.description or None,
                    **extra,
                ),
                nested=False,
            )
        self.state: Any = None
        self.k = 0

    # -- variable access ------------------------------------------------------------------
    def _value_getter(self, name: str):
        return lambda: self.v[name]

    def _output_getter(self, name: str):
        return lambda: self.output(name)

    def _value_setter(self, name: str, type_: str, causality: str):
        def setter(value: Any) -> None:
            if type_ == "Float64" and not math.isfinite(float(value)):
                # refused like the C flavour: the call returns fmi2Error, the value is not taken
                raise ValueError(f"{name} = {value} is not finite")
            if type_ == "String":  # packed tables: refused as fmu_packed.c refuses them
                var = self.spec.variable(name)
                unpack(str(value), self.spec.packed_shapes(var), name)
            if causality == "parameter" and self.state is not None:
                raise ValueError(f"parameter {name} cannot change after initialisation")
            self.v[name] = value

        return setter

    def values(self, *names: str) -> dict[str, Any]:
        """The variables ``names`` by name: keyword arguments of the reference's constructors."""
        return {name: self.v[name] for name in names}

    def vec(self, base: str, n: int) -> list[float]:
        return [float(self.v[f"{base}[{i + 1}]"]) for i in range(n)]

    # -- FMI --------------------------------------------------------------------------------
    def exit_initialization_mode(self) -> None:
        self.setup()  # raises on invalid parameters: pythonfmu returns fmi2Error

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.state is None:
            raise RuntimeError("do_step before initialisation")
        if abs(current_time - self.k * TS) > 1e-9 * max(1.0, current_time):
            raise ValueError(f"doStep at t = {current_time} s, expected {self.k * TS} s")
        now = self.k * TS
        if abs(current_time + step_size - now) <= sliver_tolerance(now):
            return True  # a rounding remainder of an importer's t += h: no tick (issue 27)
        if abs(step_size - TS) > 1e-9 * TS:
            raise ValueError(f"communication step {step_size} s must equal Ts = {TS} s")
        self.tick()
        self.k += 1
        return True

    # pythonfmu serialises FMU states with JSON; ours hold numpy arrays and dataclasses
    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)

    def _get_fmu_state(self) -> dict[str, Any]:
        return {"v": dict(self.v), "k": self.k, "state": copy.deepcopy(self.state)}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self.v = dict(state["v"])
        self.k = state["k"]
        self.state = copy.deepcopy(state["state"])

    # -- per model --------------------------------------------------------------------------
    def setup(self) -> None:
        raise NotImplementedError

    def output(self, name: str) -> Any:
        raise NotImplementedError

    def tick(self) -> None:
        raise NotImplementedError


def _zero(type_: str) -> Any:
    return {"Float64": 0.0, "Int32": 0, "Boolean": False, "String": ""}[type_]


class PlantSlave(_ReferenceSlave):
    component = "plant"

    def setup(self) -> None:
        params = PlantParams(**self.values(*PlantParams.__dataclass_fields__))
        # the two-axis plant with axis 3 braked is the one-axis Plant bit for bit
        self.plant = TwoAxisPlant(
            params,
            arm=TwoLinkArm(**self.values(*TwoLinkArm.__dataclass_fields__)),
            motor3=Axis3Motor(**self.values(*Axis3Motor.__dataclass_fields__)),
            axis3_moving=bool(self.v["axis3_moving"]),
            **self.values(*PLANT_OPTIONS),
        )
        self.state = self.plant.initial_state()

    def output(self, name: str) -> float:
        if self.state is None:
            return 0.0
        x = self.state.x
        if name == "q2m":
            return self.plant.encoder(self.state)
        if name == "q3m":
            return self.plant.encoder3(self.state)
        if name == "dq3m":
            return float(x[6]) if self.plant.axis3_moving else 0.0
        if name == "tau_f":
            return self.plant.motor_friction(float(x[2]))
        return float(x[("dq2", "dq3", "dq2m", "q2", "q3").index(name)])

    def tick(self) -> None:
        self.plant.update(self.state, float(self.v["Iref2"]), float(self.v["Iref3"]))


class ObserverSlave(_ReferenceSlave):
    component = "observer"

    def setup(self) -> None:
        from flexobs.reference.lpv_observer import LPVObserver

        # the reference's step code: the LPV observer with lpv on (the schedule inside every
        # 25th tick, before its update, as the C flavours without clocks), else the Observer
        self.lpv = bool(self.v["lpv"])
        if self.lpv:
            self.obs = LPVObserver.from_parameters(self.v)
            self.state = self.obs.initial_state()
        else:
            self.obs = ref.Observer.from_parameters(self.v)
            self.state = ref.ObserverState([0.0] * self.obs.n)

    def output(self, name: str) -> float:
        if self.state is None:
            return 0.0
        if name == "e":
            return self.obs.output_error(self.state, float(self.v["q2m"]))
        if name == "q2m_hat":
            return self.obs.output_estimate(self.state)
        if name == "dq2_hat":
            return float(self.state.x_hat[0])
        i = int(name[len("x_hat[") : -1]) - 1
        return float(self.state.x_hat[i]) if i < self.obs.n else 0.0

    def tick(self) -> None:
        v = self.v
        if self.lpv:
            self.obs.step(
                self.state,
                self.k,
                float(v["Iref2"]),
                float(v["q2m"]),
                float(v["q3m"]),
                float(v["d_hat"]),
                float(v["tau_pred"]),
            )
            return
        self.obs.update(
            self.state, float(v["Iref2"]), float(v["q2m"]), float(v["tau_pred"]), float(v["d_hat"])
        )


class DisturbanceObserverSlave(_ReferenceSlave):
    component = "disturbance_observer"

    def setup(self) -> None:
        self.do = ref.DisturbanceObserver.from_parameters(self.v)
        self.state = self.do.initial_state()

    def output(self, name: str) -> float:
        return 0.0 if self.state is None else self.do.output(self.state)

    def tick(self) -> None:
        self.state = self.do.update(self.state, float(self.v["e"]))


class ExcitationSlave(_ReferenceSlave):
    component = "excitation"

    def setup(self) -> None:
        v = self.v
        speeds = tuple(self.vec("speed", 5)[: int(v["n_speeds"])])
        cfg = ref.ExcitationConfig(
            kind="multisine" if int(v["kind"]) == 0 else "slow",
            n_components=int(v["n_components"]),
            seed=int(v["seed"]),
            speeds=speeds,
            **self.values(
                "rms",
                "noise_rms",
                "f_min",
                "f_max",
                "accel",
                "hold",
                "dwell",
                "J_ff",
                "Ntr_ff",
                "Kt_ff",
                "beta_m_ff",
                "beta_c_ff",
            ),
        )
        # the sweep's parameters are checked whether or not it is on, as in the C flavour
        sweep = Axis3SweepConfig(
            **{f: v[f"{f}3"] for f in Axis3SweepConfig.__dataclass_fields__ if f != "seed"},
            seed=int(v["seed3"]),
        )
        self.excitation = ref.Excitation(cfg, sweep if v["axis3_sweep"] else None)
        self.state = {"k": 0}

    def output(self, name: str) -> float:
        if self.state is None:
            return 0.0
        if name == "Iref3":
            sweep = self.excitation.axis3
            return 0.0 if sweep is None else sweep.current_at(self.k)
        return self.excitation.current_at(self.k)

    def tick(self) -> None:
        pass

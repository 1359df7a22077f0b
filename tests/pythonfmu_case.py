"""One pythonfmu test case in a fresh process (pythonfmu FMUs: one instance per process).

Usage: python pythonfmu_case.py FMU_DIR CASE ARG -> prints a JSON list of result rows.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
from fmu_driver import Driver, Unzipped, skip_shutdown

from flexobs.design import design_observer
from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
from flexobs.model.params import NOMINAL
from flexobs.reference import Excitation, ExcitationConfig, Plant, run_plant
from flexobs.reference.axis3_sweep import Axis3SweepConfig
from flexobs.ssp.system import excitation_parameters

K_TICKS = 2500
#: the two-axis cases (issue 18): 0.6 s, strokes of 0.25 s, so that q3 swings through two
#: waypoints; Iref2 and Iref3 of this excitation
K_TWO_AXIS = 1500
SWEEP = Axis3SweepConfig(segment=0.25, seed=1)
TWO_AXIS_EXCITATION = ExcitationConfig(seed=2)
TWO_AXIS_OUT = ["q2m", "dq2", "dq3", "dq2m", "q2", "q3", "tau_f", "q3m", "dq3m"]


def main() -> None:
    fmu_dir, case, arg = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    where = Path(tempfile.mkdtemp())

    def driver(name: str, outputs: list[str]) -> Driver:
        return Driver(Unzipped(fmu_dir / f"{name}.fmu", where / name), outputs=outputs)

    if case == "excitation":
        d = driver("Excitation", ["Iref2"])
        d.initialize(excitation_parameters(ExcitationConfig(kind=arg, seed=3)))
        rows = [d.tick() for _ in range(K_TICKS)]
    elif case == "plant":
        d = driver("Plant", ["q2m", "dq2", "dq3", "dq2m", "q2", "q3", "tau_f"])
        d.initialize(json.loads(arg))
        rows = [d.tick({"Iref2": float(u)}) for u in Excitation().current(np.arange(K_TICKS))]
    elif case == "plant2":
        d = driver("Plant", TWO_AXIS_OUT)
        d.initialize({"axis3_moving": True, **json.loads(arg)})
        ex, ks = Excitation(TWO_AXIS_EXCITATION, axis3=SWEEP), np.arange(K_TWO_AXIS)
        rows = [
            d.tick({"Iref2": float(a), "Iref3": float(b)})
            for a, b in zip(ex.current(ks), ex.current3(ks), strict=True)
        ]
    elif case == "excitation3":
        d = driver("Excitation", ["Iref2", "Iref3"])
        d.initialize(excitation_parameters(TWO_AXIS_EXCITATION, SWEEP))
        rows = [d.tick() for _ in range(K_TWO_AXIS)]
    elif case == "observer":
        design = design_observer(arg, NOMINAL)
        pr = run_plant(Plant(NOMINAL, encoder_bits=0), Excitation().current(np.arange(K_TICKS)))
        obs = driver("Observer", ["dq2_hat", "q2m_hat", "e"])
        do = driver("DisturbanceObserver", ["d_hat"])
        obs.initialize(observer_parameters(design))
        do.initialize(disturbance_parameters(design))
        rows = []
        for k in range(K_TICKS):
            obs.begin_tick()
            do.begin_tick()
            (d_hat,) = do.get(["d_hat"])
            obs.set({"Iref2": pr.Iref2[k], "q2m": pr.q2m[k], "d_hat": d_hat})
            out = obs.get(["dq2_hat", "q2m_hat", "e"])
            do.set({"e": out[2]})
            obs.end_tick()
            do.end_tick()
            rows.append([*out, d_hat])
    elif case == "lpv":  # arg: a JSON file {"parameters": ..., "Iref2", "q2m", "q3m": [...]}
        data = json.loads(Path(arg).read_text())
        obs = driver("Observer", ["dq2_hat", "q2m_hat", "e"])
        obs.initialize(data["parameters"])
        rows = [
            obs.tick({"Iref2": u, "q2m": y, "q3m": q})
            for u, y, q in zip(data["Iref2"], data["q2m"], data["q3m"], strict=True)
        ]
    elif case == "nan":  # ARG: PORT:VALUE, e.g. Iref3:nan (then with axis 3 moving)
        port, value = arg.split(":")
        d = driver("Plant", ["q2m"])
        d.initialize({"axis3_moving": port == "Iref3"})
        d.tick({"Iref2": 0.5, "Iref3": 0.5})
        d.begin_tick()
        try:
            d.set({port: float(value)})
            rows = [["accepted"]]
        except Exception as exc:  # fmpy raises on fmi2Error
            rows = [["refused", type(exc).__name__, d.messages]]
    elif case == "invalid":
        name, params = arg.split(":", 1)
        d = driver(name, [])
        try:
            d.initialize(json.loads(params))
            rows = [["accepted"]]
        except Exception as exc:
            rows = [["refused", type(exc).__name__, d.messages]]
    else:
        raise SystemExit(f"unknown case {case}")
    print(json.dumps(rows), flush=True)
    skip_shutdown()


if __name__ == "__main__":
    main()

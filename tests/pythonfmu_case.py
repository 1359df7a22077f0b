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
from flexobs.ssp.system import excitation_parameters

K_TICKS = 2500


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
    elif case == "nan":
        d = driver("Plant", ["q2m"])
        d.initialize()
        d.tick({"Iref2": 0.5})
        d.begin_tick()
        try:
            d.set({"Iref2": float(arg)})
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

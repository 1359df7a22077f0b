"""The controller's compute budget (paper Table 1, "computational complexity", made quantitative):
multiply-adds and nanoseconds per 400 us tick of one observer (and its DO) in C.

What is timed is ``model_outputs()`` + ``model_tick()`` of ``fmus/observer/model.c`` and
``fmus/disturbance_observer/model.c`` -- the code the FMUs run -- through a small C harness
(``model_step_harness.c`` beside this module) compiled against those files and the generated
``model_vars`` with the FMUs' flags (no LTO: nothing is inlined or hoisted), over many ticks of
realistic inputs (a recorded multisine run, cycled); the minimum over repetitions is the least
disturbed by other processes. The FMI layer is no part of a controller and is left out.

Multiply-add count (MAC), read off the C code:
  observer  outputs  y_hat = C x_hat                                        n
            update   x+ = Phi x + G1 u1 + G2 u2 + Gd d + Gp tp + L e        n^2 + 5n
            (+ Coulomb: d -= Cw atan(x_i): 1 MAC + fx_atan, ~10 MAC and one division)
  DO        outputs  d_hat = C_do z                                         n_do
            update   z+ = A_do z + B_do e                                   n_do^2 + n_do
so n^2 + 6n for the observer and n_do^2 + 2 n_do for the DO (n_do = n + m).

The LPV observer (issue 18, ``+lpv``):
  schedule (every 25 ticks)  q3 = q3m/Ntr3, pos = (q3 - q3_min)/step: 2 divisions; linear:
                             each of the n^2 + 7n scheduled entries a + w (b - a), 1 MAC;
                             nearest: n^2 + 7n copies, 0 MAC
  tick                       the observer's n^2 + 6n (+ Coulomb) plus the spring anchor
                             Gamma_w thetabar + Gamma_v dtheta: 2n MAC + 2 for thetabar and
                             dtheta, and 2 divisions (q3m/Ntr3, /Ts)
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flexobs.constants import TS
from flexobs.errors import FlexobsError

if TYPE_CHECKING:
    from flexobs.design import ObserverDesign

__all__ = [
    "ATAN_MAC",
    "LPVCost",
    "StepCost",
    "lpv_mac_count",
    "lpv_step_costs",
    "build_harness",
    "time_model",
    "mac_count",
    "observer_step_costs",
]

#: fx_atan where |t| <= 1/16 (t = -1/|x| for speeds above 16 rad/s, most ticks): z, z^2, the
#: 5-term Estrin kernel (4), t*z*p (2) and the reduction's sums (3), plus one division; the
#: 12-term branch for slower speeds is ~16
ATAN_MAC = 10

HARNESS = Path(__file__).resolve().parent / "model_step_harness.c"


@dataclass(frozen=True)
class StepCost:
    """One variant's per-tick cost: MACs and ns (minimum over repetitions) in C."""

    variant: str
    n: int
    n_do: int
    mac_observer: int
    mac_do: int
    ns_observer: float
    ns_do: float

    @property
    def mac(self) -> int:
        return self.mac_observer + self.mac_do

    @property
    def ns(self) -> float:
        return self.ns_observer + self.ns_do

    @property
    def share_of_ts(self) -> float:
        """Fraction of the tick Ts spent on the estimator."""
        return self.ns * 1e-9 / TS


def mac_count(design: ObserverDesign) -> tuple[int, int]:
    """(observer, DO) multiply-adds per tick of ``design`` (module docstring)."""
    n = design.n
    mac_obs = n * n + 6 * n + (1 + ATAN_MAC if design.variant.coulomb else 0)
    if design.variant.coulomb_encoder:  # the backward difference: a subtraction and a division
        mac_obs += 1
    n_do = 0 if design.disturbance is None else design.disturbance.n_do
    return mac_obs, n_do * n_do + 2 * n_do


@dataclass(frozen=True)
class LPVCost:
    """One LPV variant's cost in C: a schedule update, and a tick (the schedule's share of
    1/25 included), in MACs and ns (minimum over repetitions)."""

    variant: str
    n: int
    interpolation: str
    mac_schedule: int
    ns_schedule: float
    mac_tick: int
    ns_tick: float

    @property
    def share_of_ts(self) -> float:
        """Fraction of the tick Ts spent on a tick that also runs the schedule."""
        return (self.ns_tick + self.ns_schedule) * 1e-9 / TS


def lpv_mac_count(design: ObserverDesign, interpolation: str = "linear") -> tuple[int, int]:
    """(schedule update, tick) multiply-adds of the LPV observer of ``design``'s variant
    (module docstring)."""
    n = design.n
    schedule = n * n + 7 * n if interpolation == "linear" else 0
    return schedule, mac_count(design)[0] + 2 * n + 2


def build_harness(model: str, out: Path) -> Path:
    """Compile the harness against fmus/<model>/model.c and its generated model_vars.[ch]."""
    from flexobs.data import shipped_folder
    from flexobs.fmu.codegen_c import c_header, c_table
    from flexobs.fmu.spec import load_model
    from flexobs.toolchain import PORTABLE_FLAGS, find_compiler

    fmus = shipped_folder("fmus")
    spec = load_model(fmus / model)
    gen = out / f"{model}-gen"
    gen.mkdir(parents=True, exist_ok=True)
    (gen / "model_vars.h").write_text(c_header(spec, "{benchmark}"))
    (gen / "model_vars.c").write_text(c_table(spec))
    exe = out / f"{model}-bench"
    cmd = [
        find_compiler().path,
        *PORTABLE_FLAGS,
        f"-I{gen}",
        f"-I{fmus / 'common'}",
        str(HARNESS),
        str(fmus / model / "model.c"),
        str(gen / "model_vars.c"),
        str(fmus / "common" / "fmu_log.c"),  # fmu_msgf, the model's reason strings
        str(fmus / "common" / "fmu_packed.c"),  # String parameters: the packed LPV tables
        "-lm",
        "-o",
        str(exe),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise FlexobsError(f"compiling the step harness for {model} failed: {r.stderr.strip()}")
    return exe


def time_model(
    exe: Path,
    params: Mapping[str, float | str],
    inputs: Mapping[str, np.ndarray],
    tmp: Path,
    iters: int,
    reps: int,
    schedule: bool = False,
) -> tuple[float, float, float]:
    """(min, median, empty-loop) ns per tick of the harness ``exe``; ``schedule``: per
    schedule update alone (a model with the clock ``schedule``)."""
    pfile, ifile = tmp / f"{exe.name}.params", tmp / f"{exe.name}.inputs"
    pfile.write_text(
        "".join(f"{k} {v if isinstance(v, str) else repr(float(v))}\n" for k, v in params.items())
    )
    names = list(inputs)
    rows = np.column_stack([inputs[k] for k in names]) if names else np.zeros((1, 0))
    ifile.write_text(
        " ".join(names) + "\n" + "".join(" ".join(repr(float(x)) for x in r) + "\n" for r in rows)
    )
    cmd = [str(exe), str(pfile), str(ifile), str(iters), str(reps)]
    r = subprocess.run([*cmd, "schedule"] if schedule else cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise FlexobsError(f"{exe.name}: {r.stderr.strip()}")
    f = r.stdout.split()
    return float(f[1]), float(f[2]), float(f[4])


def observer_step_costs(
    variants: Sequence[str], *, iterations: int = 2_000_000, reps: int = 7
) -> list[StepCost]:
    """MACs and C ns per tick of each variant, designed on the nominal set (the infeasible
    5/7-state DO variants are left out)."""
    from flexobs.design import design_observer
    from flexobs.design.fmu_parameters import disturbance_parameters, observer_parameters
    from flexobs.errors import DesignError
    from flexobs.model.params import NOMINAL
    from flexobs.reference import Plant, run_observer, run_plant

    pr = run_plant(Plant(NOMINAL), stop_time=0.8)  # realistic inputs, 2000 ticks, cycled
    out = []
    with tempfile.TemporaryDirectory(prefix="flexobs-stepcost-") as t:
        tmp = Path(t)
        obs_exe = build_harness("observer", tmp)
        do_exe = build_harness("disturbance_observer", tmp)
        for variant in variants:
            try:
                d = design_observer(variant, NOMINAL)
            except DesignError:
                continue
            run = run_observer(d, pr.Iref2, pr.q2m)
            ns_obs = time_model(
                obs_exe,
                observer_parameters(d),
                {"Iref2": pr.Iref2, "q2m": pr.q2m, "d_hat": run.d_hat},
                tmp,
                iterations,
                reps,
            )[0]
            n_do = 0 if d.disturbance is None else d.disturbance.n_do
            ns_do = 0.0
            if n_do:
                ns_do = time_model(
                    do_exe, disturbance_parameters(d), {"e": run.e}, tmp, iterations, reps
                )[0]
            mac_obs, mac_do = mac_count(d)
            out.append(StepCost(str(d.variant), d.n, n_do, mac_obs, mac_do, ns_obs, ns_do))
    return out


def lpv_step_costs(
    variants: Sequence[str],
    interpolations: Sequence[str] = ("linear", "nearest"),
    *,
    iterations: int = 2_000_000,
    reps: int = 7,
    stop_time: float = 0.8,
) -> list[LPVCost]:
    """MACs and C ns of a schedule update and of a tick of each LPV variant (designed on the
    nominal set, the default grid), on ``stop_time`` of the two-axis run's inputs, cycled."""
    from flexobs.design.fmu_parameters import lpv_observer_parameters
    from flexobs.design.lpv import design_lpv
    from flexobs.model.params import NOMINAL
    from flexobs.reference.lpv_observer import LPVObserver
    from flexobs.reference.two_axis_plant import TwoAxisPlant
    from flexobs.reference.two_axis_runs import run_lpv_observer, run_two_axis_plant

    pr = run_two_axis_plant(TwoAxisPlant(NOMINAL, axis3_moving=True), stop_time=stop_time)
    out = []
    with tempfile.TemporaryDirectory(prefix="flexobs-lpvcost-") as t:
        tmp = Path(t)
        exe = build_harness("observer", tmp)
        for variant in variants:
            lpv = design_lpv(variant, NOMINAL)
            for method in interpolations:
                run = run_lpv_observer(LPVObserver(lpv, method), pr.Iref2, pr.q2m, pr.q3m)
                params = lpv_observer_parameters(lpv, method)
                inputs = {"Iref2": pr.Iref2, "q2m": pr.q2m, "q3m": pr.q3m, "d_hat": run.d_hat}
                ns_tick = time_model(exe, params, inputs, tmp, iterations, reps)[0]
                ns_sched = time_model(exe, params, inputs, tmp, iterations, reps, True)[0]
                mac_sched, mac_tick = lpv_mac_count(lpv.designs[0], method)
                out.append(
                    LPVCost(str(lpv.variant), lpv.n, method, mac_sched, ns_sched, mac_tick, ns_tick)
                )
    return out

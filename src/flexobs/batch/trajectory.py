"""Generated inputs of batch runs: a PD position loop along a back-and-forth profile, run on
the numpy reference plant; its recorded current replaces the Excitation FMU's Iref2."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flexobs.batch.spec import PLANT_OPTIONS, Run
from flexobs.constants import TS
from flexobs.errors import InputError

__all__ = ["make_trajectory", "trajectory_iref2"]


def _profile(tdef: Mapping[str, Any], t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Link-side reference position, speed, acceleration: ``settle`` at rest, then the
    back-and-forth strokes (one pair per speed: ramp, hold, ramp, dwell) repeated."""
    from flexobs.reference.profile import sample_profile, stroke_pieces

    pieces = stroke_pieces(tdef["speeds"], tdef["accel"], tdef["hold"], tdef["dwell"])
    return sample_profile(pieces, np.asarray(t, dtype=float) - tdef["settle"], periodic=True)


def make_trajectory(
    tdef: Mapping[str, Any],
    params: Any,
    plant_options: Mapping[str, Any],
    seed: int,
    stop_time: float,
) -> dict[str, np.ndarray]:
    """Run the position loop of a trajectory on the reference plant; the recorded signals.

    Per tick k: I(k) = (J a_ref + Kp (r - y) + Kd (dr - dy) + g_ff(y / N) / N) / Kt + dither(k),
    y the encoder reading, dy its backward difference, r, dr, a_ref the motor-side reference
    (N times the link profile), J = Jm2 + M22/N^2, Kp = J w^2, Kd = 2 zeta J w (w = 2 pi
    bandwidth), g_ff the controller's gravity model on the measured link angle y/N. J, N, Kt
    come from ``controller_params`` (default: the plant's own set). ``params``: the plant's
    PlantParams; ``plant_options``: reference.Plant options (Stribeck, link friction, encoder).
    """
    from flexobs.reference import Excitation, ExcitationConfig, Plant, n_ticks, run_position_loop
    from flexobs.ssp.parameters import get_params

    plant = Plant(params, **{k: plant_options[k] for k in PLANT_OPTIONS if k in plant_options})
    ctrl = (
        params if tdef.get("controller_params") is None else get_params(tdef["controller_params"])
    )
    K = n_ticks(stop_time)
    t = np.arange(K) * TS
    ql, vl, al = _profile(tdef, t)
    N = ctrl.Ntr2
    r, dr, ar = N * ql, N * vl, N * al
    J = ctrl.Jm2 + ctrl.M22 / N**2
    w = 2.0 * math.pi * tdef["bandwidth_hz"]
    kp, kd = J * w * w, 2.0 * tdef["damping"] * J * w
    gs, gc = tdef["gravity_ff"]
    dither = np.zeros(K)
    if tdef["dither_rms"] > 0:
        cfg = ExcitationConfig(
            rms=tdef["dither_rms"],
            noise_rms=0.0,
            f_min=tdef["dither_f_min"],
            f_max=tdef["dither_f_max"],
            seed=int(seed),
        )
        dither = Excitation(cfg).current(np.arange(K))

    def gravity_ff(y: float) -> float:  # the controller's gravity model at the link angle y/N
        q = y / N
        return (gs * math.sin(q) + gc * math.cos(q)) / N

    u, y_log, X = run_position_loop(
        plant,
        r,
        dr,
        ar,
        inertia=J,
        kp=kp,
        kd=kd,
        Kt=ctrl.Kt2,
        torque_ff=gravity_ff if (gs or gc) else None,
        dither=dither,
    )
    dq2 = X[:, 0]
    return {"time": t, "Iref2": u, "q2m": y_log, "dq2": dq2, "q2_ref": ql, "dq2_ref": vl}


def trajectory_iref2(run: Run) -> np.ndarray:
    """The generated current of a run with a trajectory (see ``make_trajectory``)."""
    if run.trajectory_def is None:
        raise InputError(f"run {run.label()} has no trajectory")
    po = run.plant_overrides()
    opts = {k: po[k] for k in PLANT_OPTIONS if k in po}
    return make_trajectory(
        run.trajectory_def,
        run.plant_params(),
        opts,
        int(run.inputs["seed"]),
        float(run.inputs["stop_time"]),
    )["Iref2"]

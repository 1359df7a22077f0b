"""Runs of the flexobs SSP through the co-simulation master (ARCHITECTURE Sec. 5).

``flexobs.cosim`` is generic; this module knows the product: which .ssv files select an
observer variant, a plant parameter set and an excitation, which signals to record, and the
fit. A variant whose parameter sets are not in the .ssp is designed on the fly.
"""

from __future__ import annotations

import json
import math
import os
import threading
import zipfile
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.constants import FIT_START, TS
from flexobs.errors import FlexobsError, FMUError, InputError, SSPError
from flexobs.memory import check_fits
from flexobs.model.metrics import fit_or_none
from flexobs.model.params import PlantParams
from flexobs.model.variants import Variant

__all__ = [
    "SIGNALS",
    "LoadedSystem",
    "SimulationResult",
    "simulate_ssp",
    "default_ssp",
    "recording_bytes",
]

#: recorded signals: column name -> SSP connector
SIGNALS = {
    "Iref2": "Excitation.Iref2",
    "q2m": "Plant.q2m",
    "dq2": "Plant.dq2",
    "dq2m": "Plant.dq2m",
    "tau_f": "Plant.tau_f",
    "dq2_hat": "Observer.dq2_hat",
    "q2m_hat": "Observer.q2m_hat",
    "e": "Observer.e",
    "d_hat": "DisturbanceObserver.d_hat",
}


@dataclass
class SimulationResult:
    """The recorded signals (``time`` plus SIGNALS' columns), the fit and the run's cost."""

    signals: dict[str, np.ndarray]
    fit: float | None
    variant: str
    us_per_tick: float
    wall_seconds: float

    @property
    def realtime_factor(self) -> float:
        """Co-simulated seconds per wall-clock second."""
        t = self.signals["time"]
        return float(len(t) * TS / self.wall_seconds) if self.wall_seconds > 0 else float("inf")


def default_ssp(build_dir: str | os.PathLike[str] = "build", flavour: str = "fmi3") -> Path:
    return Path(build_dir) / f"flexobs-{flavour}.ssp"


def _ssp_members(ssp: Path) -> set[str]:
    if not ssp.is_file():
        raise SSPError(f"{ssp}: no such .ssp file (run `flexobs build` first)")
    try:
        with zipfile.ZipFile(ssp) as z:
            return set(z.namelist())
    except zipfile.BadZipFile:
        raise SSPError(f"{ssp}: not a zip archive, so not an .ssp") from None


def variant_parameters(
    variant: str,
    members: set[str],
    params_name: str | PlantParams,
    *,
    design_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Observer and DisturbanceObserver parameter sources for ``variant``.

    ``params_name``: the set the observer is designed on (``nominal``, ``identified``, an
    .ssv/.json file or a ``PlantParams``). The .ssp's stored design is used for ``nominal``
    without ``design_options``; otherwise the design is made here with ``design_observer``
    keywords ``design_options`` (``poles_hz``, ``preset``, ``kalman_G``, ``encoder_bits``,
    ``noise_std``, ``do_order``, ``do_pole_hz``). The preset defaults to "identified" for the
    identified set, else "simulation".
    """
    v = str(Variant.parse(variant))
    obs, do = f"resources/{v}.Observer.ssv", f"resources/{v}.DisturbanceObserver.ssv"
    if (
        not design_options
        and isinstance(params_name, str)
        and params_name == "nominal"
        and obs in members
        and do in members
    ):
        return {"Observer": obs, "DisturbanceObserver": do}
    from flexobs.ssp.parameters import get_params

    opts = dict(design_options or {})
    on_identified = isinstance(params_name, str) and params_name == "identified"
    opts.setdefault("preset", "identified" if on_identified else "simulation")
    designed = _design(v, get_params(params_name), opts)
    return {comp: dict(values) for comp, values in designed.items()}


#: designs kept by :func:`_design` (a sweep has a few distinct ones, run many times)
_DESIGN_CACHE_ENTRIES = 256
_designs: OrderedDict[tuple[str, PlantParams, str], dict[str, dict[str, Any]] | FlexobsError]
_designs = OrderedDict()
_designs_lock = threading.Lock()


def _design(variant: str, plant: PlantParams, opts: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The FMU parameters of the design of ``variant`` on ``plant`` with ``design_observer``
    options ``opts``, cached by exactly these inputs (the options' numbers as their exact
    decimal repr), refusals (:class:`~flexobs.errors.DesignError`) included: a batch worker
    solves each distinct DARE or Diophantine equation once (ARCHITECTURE Sec. 3)."""
    from flexobs.design import design_observer
    from flexobs.design.fmu_parameters import (
        disturbance_parameters,
        lpv_observer_parameters,
        observer_parameters,
    )
    from flexobs.design.lpv import design_lpv

    key = (variant, plant, json.dumps(opts, sort_keys=True, default=_json_array))
    with _designs_lock:
        hit = _designs.get(key)
        if hit is not None:
            _designs.move_to_end(key)
    if hit is None:
        try:
            v = Variant.parse(variant)
            if v.lpv:  # issue 18: the per-q3 tables, linear interpolation; a DO designed at q0
                lpv = design_lpv(v.without_do(), plant, **opts)
                at_q0 = design_observer(v.without_lpv(), plant, **opts) if v.do else lpv.designs[0]
                hit = {
                    "Observer": lpv_observer_parameters(lpv),
                    "DisturbanceObserver": disturbance_parameters(at_q0),
                }
            else:
                d = design_observer(variant, plant, **opts)
                hit = {
                    "Observer": observer_parameters(d),
                    "DisturbanceObserver": disturbance_parameters(d),
                }
        except FlexobsError as exc:
            hit = exc
        with _designs_lock:
            _designs[key] = hit
            while len(_designs) > _DESIGN_CACHE_ENTRIES:
                _designs.popitem(last=False)
    if isinstance(hit, FlexobsError):
        raise type(hit)(*hit.args)  # a new exception each time: no traceback piles up
    return hit


def _json_array(obj: Any) -> Any:
    """numpy arrays and scalars in a design's options (e.g. ``kalman_G``) as JSON lists."""
    return np.asarray(obj).tolist()


class LoadedSystem:
    """One .ssp (or a single .fmu) loaded for many runs (a batch worker's thread,
    :mod:`flexobs.batch.worker`):
    the archive validated and unpacked once, its parameter sets parsed once, its FMU
    instances kept between runs (:class:`~flexobs.cosim.pool.InstancePool`: reset instead of
    loaded and instantiated again).  Pass it to :func:`simulate_ssp` in place of the path;
    the results are those of a new load.  One thread at a time; :meth:`close` frees it."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        from flexobs.cosim.pool import InstancePool
        from flexobs.cosim.ssp import load_ssp

        self.path = Path(path)
        if self.path.suffix.lower() == ".fmu":  # a single FMU: a one-component system
            from flexobs.cosim.system import single_fmu_ssp

            self.members: set[str] = set()
            self.ssp = single_fmu_ssp(self.path)
        else:
            self.members = _ssp_members(self.path)
            self.ssp = load_ssp(self.path)
        try:
            self.ssp.unpack_all()  # the parameter sets of every variant, read from here on
        except BaseException:
            self.ssp.close()
            raise
        self.pool = InstancePool()

    def close(self) -> None:
        self.pool.close()
        self.ssp.close()


def simulate_ssp(
    ssp: str | os.PathLike[str] | LoadedSystem,
    *,
    variant: str = "6L+coulomb+do",
    params: str | None = "nominal",
    stop_time: float = 4.0,
    excitation: str | None = None,
    seed: int | None = None,
    input_csv: str | os.PathLike[str] | None = None,
    progress: bool | None = None,
    design_params: str | PlantParams | None = None,
    design_options: Mapping[str, Any] | None = None,
    plant_overrides: Mapping[str, float | int] | None = None,
    observer_overrides: Mapping[str, float | int | bool] | None = None,
    input_iref2: Sequence[float] | np.ndarray | None = None,
    engine: str = "python",
    extra_signals: Sequence[str] = (),
) -> SimulationResult:
    """Co-simulate the .ssp with our master for one observer variant and plant parameter set.

    ``params``: ``nominal``/``identified``/``two-axis`` (the .ssp's plant sets; observers
    designed on the same set, on nominal for ``two-axis``, whose arm reproduces nominal's M at
    q0), an .ssv file for the plant (observers designed on nominal), or None: the Plant set the
    .ssp's SystemStructure.ssd binds (nominal.ssv; two-axis.ssv in flexobs-two-axis-*.ssp),
    observers designed on nominal. ``excitation``: the .ssp's ``multisine``/``slow``/
    ``two-axis`` set; ``seed``: the Excitation's seeds (the multisine's and the axis-3
    sweep's, which is off in the one-axis sets); ``input_csv``: replace Excitation.Iref2 by the
    ``Iref2`` column of a CSV log (``time`` on the 400 us grid). ``extra_signals``: endpoints
    recorded beside SIGNALS (e.g. ``Plant.q3``), under their endpoint names.

    Options of batch runs (``flexobs.batch.runner``), all off by default:
    ``design_params`` designs the observers on another set than the default one (e.g. a plant
    ``identified`` observed by observers designed on ``nominal``); ``design_options`` are
    ``design_observer`` keywords (see ``variant_parameters``); ``plant_overrides`` are Plant FMU
    parameter values applied after the plant set (``beta_s22``, ``beta_lc22``, ``g_sin22``,
    ``encoder_bits``, ``noise_std``, ``seed``, scaled ``beta_c22``, ...); ``observer_overrides``
    Observer FMU values applied after the design (e.g. the gravity predictor's ``g_sin22``,
    ``g_cos22``); ``input_iref2`` replaces Excitation.Iref2 by these samples (like
    ``input_csv``, without a file).

    ``engine``: ``"python"`` (the master's loop) or ``"native"`` (the same loop compiled to C,
    same results bit for bit; see ``flexobs.cosim.native``).

    ``ssp`` may be a :class:`LoadedSystem` (many runs of one .ssp: loaded once, FMU instances
    reused); the results are the same.
    """
    from flexobs.cosim import Master, read_csv_columns
    from flexobs.cosim.timebase import TimeBase

    # refused before designing or loading anything: a stop time that is not a positive whole
    # number of ticks (the master's message), or a run whose signals would not fit in memory
    n_run = TimeBase(tick=TS, clocks={}).ticks(float(stop_time))
    check_fits(
        recording_bytes(n_run, len(extra_signals)),
        f"a run of {stop_time:g} s ({n_run} ticks, "
        f"{len(SIGNALS) + len(extra_signals)} recorded signals)",
    )
    if isinstance(ssp, LoadedSystem):
        path, members, system, pool = ssp.path, ssp.members, ssp.ssp, ssp.pool
    else:
        path, system, pool = Path(ssp), None, None
        members = _ssp_members(path)
    extra: dict[str, Any] = {}
    if params is None:
        design_on = "nominal"
    elif params in ("nominal", "identified", "two-axis"):
        extra["Plant"] = f"resources/{params}.ssv"
        design_on = "identified" if params == "identified" else "nominal"
    else:
        if not Path(params).is_file():
            raise InputError(f"--params {params}: no such .ssv file")
        extra["Plant"] = str(Path(params).resolve())
        design_on = "nominal"
    if design_params is not None:
        design_on = design_params
    if plant_overrides:
        extra["Plant"] = [*([extra["Plant"]] if "Plant" in extra else []), dict(plant_overrides)]
    extra.update(variant_parameters(variant, members, design_on, design_options=design_options))
    if observer_overrides:
        extra["Observer"] = [extra["Observer"], dict(observer_overrides)]
    exc: list[Any] = []
    if excitation is not None:
        exc.append(f"resources/{excitation}.Excitation.ssv")
    if seed is not None:
        exc.append({"seed": int(seed), "seed3": int(seed)})
    if exc:
        extra["Excitation"] = exc
    override: dict[str, Any] = {}
    if input_csv is not None and input_iref2 is not None:
        raise InputError("give input_csv or input_iref2, not both")
    if input_iref2 is not None:
        samples = np.asarray(input_iref2, dtype=float)
        n = _input_ticks(stop_time, "input_iref2")
        if samples.ndim != 1 or samples.size < n:
            raise InputError(
                f"input_iref2: {samples.size} samples cover less than the stop time "
                f"{stop_time} s ({n} ticks)"
            )
        override["Excitation.Iref2"] = samples[:n]
    if input_csv is not None:
        n = _input_ticks(stop_time, str(input_csv))
        # the run's ticks only: memory and time bounded by the run, not by the log's length
        cols = read_csv_columns(input_csv, ["Iref2"], time_column="time", tick=TS, max_rows=n)
        if cols["Iref2"].size < n:
            raise InputError(
                f"{input_csv}: {cols['Iref2'].size} samples cover less than the stop time "
                f"{stop_time} s ({n} ticks)"
            )
        override["Excitation.Iref2"] = cols["Iref2"][:n]
    with Master(
        system if system is not None else path,
        extra_parameters=extra,
        record=[*SIGNALS.values(), *extra_signals],
        input_override=override or None,
        progress=progress,
        pool=pool,
    ) as m:
        raw = m.run(stop_time, engine=engine)
        stats = m.last_run
    signals = {"time": raw["time"]}
    for col, ep in SIGNALS.items():
        signals[col] = raw[ep]
    for ep in extra_signals:
        signals[ep] = raw[ep]
    k0 = int(round(FIT_START / TS))
    # None before 0.2 s (the fit starts there, as in the paper's tables) and for a constant
    # dq2 (a robot at rest), where the fit is undefined: the run's signals still count
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run is refused below
        fit = fit_or_none(signals["dq2"][k0:], signals["dq2_hat"][k0:])
    if fit is not None and not math.isfinite(fit):
        # e.g. the LPV Observer with Ntr3 = 1e-300 printed "fit -inf %" with exit 0 (issue 26)
        peak = float(np.max(np.abs(signals["dq2_hat"][k0:])))
        raise FMUError(
            f"the run diverged: the Observer's dq2_hat reaches {peak:.3g} rad/s, so the fit is "
            "not a number; check the Observer's parameters (e.g. Ntr3 > 0 of a real gear)"
        )
    return SimulationResult(
        signals, fit, str(Variant.parse(variant)), stats.us_per_tick, stats.seconds
    )


def recording_bytes(ticks: int, extra_signals: int = 0) -> float:
    """The memory a run of ``ticks`` holds: its recorded signals, the time, the fit's
    temporaries (float64 each); what :func:`simulate_ssp` checks before it starts."""
    return 8.0 * ticks * (len(SIGNALS) + extra_signals + 4)


def _input_ticks(stop_time: float, source: str) -> int:
    """The number of ticks a recorded input drives up to ``stop_time``, at least one."""
    try:
        t = float(stop_time)
    except (TypeError, ValueError):
        t = math.nan
    if not math.isfinite(t):
        raise InputError(f"stop time {stop_time!r} s must be a finite number")
    n = int(round(t / TS))
    if n < 1:
        raise InputError(
            f"{source}: stop time {stop_time:g} s is shorter than one tick ({TS * 1e6:g} us): "
            "the input drives no tick"
        )
    return n


def write_signals_csv(path: str | os.PathLike[str], signals: dict[str, np.ndarray]) -> Path:
    """Write the run's signals as a CSV log (one column per signal), atomically, with the one
    CSV writer (:func:`flexobs.cosim.csvlog.write_csv_columns`: exact shortest round-trip
    values), so that ``--input`` and ``flexobs identify`` read it back to the bit."""
    from flexobs.cosim.csvlog import write_csv_columns

    return write_csv_columns(path, signals)

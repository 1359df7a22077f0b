"""Sweep specifications: the TOML format, the run keys and their expansion into runs.

A sweep spec (TOML, ``experiments/*.toml``) names the runs; each run is one SSP co-simulation
through our master (``flexobs.ssp.simulation.simulate_ssp``) in a worker process of a
dask.distributed cluster: a ``LocalCluster`` of N single-threaded worker processes by default,
or an existing scheduler's address to go beyond one machine. The results go to a tidy table
(Parquet, one row per run) keyed by a stable run key, so a rerun skips what is done and a
failed run (an infeasible design, a refused parameter) is a row with its reason.

Spec format::

    [experiment]
    name = "simulation"              # default name of the results table (<name>.parquet)
    title = "..."
    ssp = "fmi3"                     # fmi3 | fmi2 | fmi3-fixed (in the build folder) or a path

    [defaults]                       # every run starts from these (keys: RUN_KEYS)
    stop_time = 4.0
    params = "nominal"

    [grid]                           # the product of these axes
    variant = ["4L", "6L", "6K"]
    compensation = ["none", "coulomb", "do", "coulomb+do"]
    seed = [0, 1, 2]

    [[cases]]                        # optional: runs = cases x grid (a case sets several
    design = "identified"            # keys together, e.g. a variant and its poles)

    [matrices.G6]                    # named Kalman G matrices: kalman_g = "G6"
    rows = [[...], ...]

    [trajectories.normal]            # named generated inputs: trajectory = "normal"
    kind = "position-loop"
    speeds = [0.3, 0.6]

    [quick]                          # overrides for --quick (tests, a fast report)
    defaults = { stop_time = 2.0 }
    grid = { seed = [0, 1] }

Run keys (``RUN_KEYS``; lists and tables in TOML syntax):

* ``variant`` (``6L+coulomb``), ``compensation`` (``none|coulomb|do|coulomb+do``, or
  ``coulomb-enc``/``coulomb-enc+do`` for Eq. (27) at the encoder's velocity: replaces the
  variant's suffixes, so ``variant`` x ``compensation`` spans the Table 7 analogue);
* ``params``: plant set ``nominal|identified`` (or an .ssv path); ``design``: the set the
  observers are designed on (default: as ``params``); ``preset``: gain preset ``simulation``
  (Tables 5/6) or ``identified`` (Tables 8/9), default following ``design``;
* ``seed``: drives everything seeded in the run: the Excitation's phases and noise, a
  trajectory's dither, and the plant's encoder and torque noise (``noise_std``,
  ``torque_noise_std`` > 0);
* ``excitation`` (``multisine|slow``) or ``trajectory`` (a name in ``[trajectories]``);
  ``stop_time`` [s];
* design knobs: ``poles_hz`` (Luenberger), ``kalman_g`` (a name in ``[matrices]`` or a list of
  rows), ``kalman_bits``/``kalman_noise_std`` (the Kalman R), ``do_order``, ``do_pole_hz``;
* plant knobs: ``friction_scale`` (multiplies the set's beta_c22 and beta_m22), ``plant`` (a
  table of Plant FMU parameters: ``beta_s22``, ``v_s22``, ``beta_lc22``, ``g_sin22``,
  ``g_cos22``, ``encoder_bits``, ``noise_std``, ``torque_noise_std``, ``delay``, any physical
  parameter);
  ``observer``: a table of Observer FMU parameters applied after the design (``g_sin22``,
  ``g_cos22``: the gravity model of the observer's tau_pred predictor).

Trajectories (``kind = "position-loop"``): the robot is moved by a PD position loop on the
motor encoder with rigid-body inertia and gravity feed-forward (``gravity_ff``), along a
periodic back-and-forth link-speed profile with stops (``speeds``, ``accel``, ``hold``,
``dwell`` after ``settle``), plus an optional seeded multisine current (``dither_rms``) that
excites the structure. The loop runs on the numpy reference plant (``flexobs.reference.Plant``,
which the FMUs match to 1e-12) with the run's full plant; the recorded current then replaces
the Excitation FMU's Iref2 in the SSP run. The observers do not act on the plant, so the
replayed co-simulation reproduces the closed-loop motion. (A Controller FMU in the SSP would
close this loop inside the co-simulation; the product has none yet.)
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.errors import InputError, unknown_name
from flexobs.model.variants import COMPENSATIONS
from flexobs.reference.plant import PLANT_OPTIONS  # the rest of a ``plant`` table: PlantParams

__all__ = [
    "MAX_RUNS",
    "RUN_KEYS",
    "TRAJECTORY_KEYS",
    "PLANT_OPTIONS",
    "SCHEMA_VERSION",
    "Run",
    "SweepSpec",
    "load_spec",
    "parse_spec",
]

#: bumped when the meaning of a run key's inputs changes (old results are then not reused)
SCHEMA_VERSION = 1

#: what ``compensation`` may say: the Table 7 columns, and Eq. (27) at the encoder's velocity
SPEC_COMPENSATIONS = (*COMPENSATIONS, "coulomb-enc", "coulomb-enc+do")

#: run keys and their defaults (None = "not set": the product's default applies)
RUN_KEYS: dict[str, Any] = {
    "variant": None,
    "compensation": None,
    "params": "nominal",
    "design": None,
    "preset": None,
    "seed": 0,
    "excitation": None,
    "trajectory": None,
    "stop_time": 4.0,
    "poles_hz": None,
    "kalman_g": None,
    "kalman_bits": None,
    "kalman_noise_std": None,
    "do_order": None,
    "do_pole_hz": None,
    "friction_scale": 1.0,
    "plant": {},
    "observer": {},
}

#: keys of a ``[trajectories.NAME]`` table and their defaults
TRAJECTORY_KEYS: dict[str, Any] = {
    "kind": "position-loop",
    "speeds": [0.3, 0.6],
    "accel": 3.0,
    "hold": 0.4,
    "dwell": 0.3,
    "settle": 0.2,
    "bandwidth_hz": 12.0,
    "damping": 1.0,
    "gravity_ff": [0.0, 0.0],
    "controller_params": None,
    "dither_rms": 0.0,
    "dither_f_min": 0.5,
    "dither_f_max": 50.0,
    "description": "",
}

#: a spec expands to at most this many runs: the product of the grid's axes (times the cases)
#: is known before any run is made, and 1e6 took 106 s and 850 MB to expand (issue 26 item 6)
MAX_RUNS = 100_000

#: the link-side swing of one stroke (speed^2/accel + speed*hold) [rad] stays below 100 turns:
#: beyond, the profile is no robot's and its arithmetic overflows (accel = 1e-300, issue 26)
MAX_STROKE = 200.0 * math.pi

#: the highest frequency a trajectory may name: the tick's Nyquist frequency [Hz]
NYQUIST_HZ = 1250.0

_SPEC_SECTIONS = ("experiment", "defaults", "grid", "cases", "matrices", "trajectories", "quick")
_EXPERIMENT_KEYS = ("name", "title", "description", "ssp", "paper")


# ------------------------------------------------------------------------------------ runs


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _describe(obj: Any) -> str:
    """A run's raw table for messages: like its key, but any value (NaN, a TOML date) prints."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def _hash(obj: Any, n: int = 16) -> str:
    return hashlib.sha256(_canonical(obj).encode()).hexdigest()[:n]


@dataclass(frozen=True)
class Run:
    """One resolved run: ``inputs`` (the spec's run keys, names as written) and what they
    refer to, resolved (``kalman_G`` numbers, the trajectory's definition), so that a worker
    needs nothing but this object and the .ssp."""

    inputs: dict[str, Any]
    kalman_G: list[list[float]] | None = None
    trajectory_def: dict[str, Any] | None = None
    ssp: str = "fmi3"

    @property
    def variant(self) -> str:
        from flexobs.model.variants import Variant

        v = Variant.parse(self.inputs["variant"])
        comp = self.inputs.get("compensation")
        return str(v.with_compensation(comp) if comp else v)

    @property
    def key(self) -> str:
        """Stable run key: a hash of everything that determines the result (not the names a
        spec gives to matrices or trajectories, but their content)."""
        ident = {k: v for k, v in self.inputs.items() if k not in ("compensation", "variant")}
        ident["variant"] = self.variant
        ident["kalman_g"] = self.kalman_G
        ident["trajectory"] = self.trajectory_def
        ident["ssp"] = self.ssp
        ident["schema"] = SCHEMA_VERSION
        return _hash(ident)

    # ---- what the run means ------------------------------------------------------------
    def plant_params(self):
        """The plant's PlantParams (set, friction scale and physical overrides applied)."""
        from flexobs.model.params import PARAM_NAMES
        from flexobs.ssp.parameters import get_params

        p = get_params(self.inputs["params"])
        scale = float(self.inputs["friction_scale"])
        changes: dict[str, float] = {}
        if scale != 1.0:
            changes["beta_c22"] = scale * p.beta_c22
            changes["beta_m22"] = scale * p.beta_m22
        for k, v in self.inputs["plant"].items():
            if k in PARAM_NAMES:
                changes[k] = float(v)
        return p.replace(**changes) if changes else p

    def plant_overrides(self) -> dict[str, float | int]:
        """Plant FMU parameters on top of the plant set."""
        from flexobs.ssp.parameters import get_params

        out: dict[str, float | int] = {}
        scale = float(self.inputs["friction_scale"])
        if scale != 1.0:
            p = get_params(self.inputs["params"])
            out["beta_c22"] = scale * p.beta_c22
            out["beta_m22"] = scale * p.beta_m22
        for k, v in self.inputs["plant"].items():
            out[k] = int(v) if k in ("encoder_bits", "seed") else float(v)
        if float(out.get("noise_std", 0.0)) > 0 and "seed" not in self.inputs["plant"]:
            out["seed"] = int(self.inputs["seed"])
        return out

    def design_options(self) -> dict[str, Any]:
        i = self.inputs
        out: dict[str, Any] = {}
        if i["preset"] is not None:
            out["preset"] = i["preset"]
        if i["poles_hz"] is not None:
            out["poles_hz"] = [float(f) for f in i["poles_hz"]]
        if self.kalman_G is not None:
            out["kalman_G"] = np.array(self.kalman_G, dtype=float)
        for key, name in (
            ("kalman_bits", "encoder_bits"),
            ("kalman_noise_std", "noise_std"),
            ("do_order", "do_order"),
            ("do_pole_hz", "do_pole_hz"),
        ):
            if i[key] is not None:
                out[name] = i[key]
        return out

    def simulate_kwargs(self, iref2: np.ndarray | None = None) -> dict[str, Any]:
        """Keyword arguments of ``simulate_ssp`` (without the .ssp) for this run."""
        i = self.inputs
        kw: dict[str, Any] = {
            "variant": self.variant,
            "params": i["params"],
            "stop_time": float(i["stop_time"]),
            "seed": int(i["seed"]),
            "progress": False,
        }
        if i["excitation"] is not None:
            kw["excitation"] = i["excitation"]
        if i["design"] is not None:
            kw["design_params"] = i["design"]
        opts = self.design_options()
        if opts:
            kw["design_options"] = opts
        po = self.plant_overrides()
        if po:
            kw["plant_overrides"] = po
        if i["observer"]:
            kw["observer_overrides"] = dict(i["observer"])
        if iref2 is not None:
            kw["input_iref2"] = iref2
        return kw

    @property
    def trajectory_key(self) -> str | None:
        """Runs with the same trajectory, plant, seed and length share one generated input."""
        if self.trajectory_def is None:
            return None
        i = self.inputs
        return "traj-" + _hash(
            {
                "def": self.trajectory_def,
                "params": i["params"],
                "friction_scale": i["friction_scale"],
                "plant": i["plant"],
                "seed": i["seed"],
                "stop_time": i["stop_time"],
                "schema": SCHEMA_VERSION,
            }
        )

    def row_inputs(self) -> dict[str, Any]:
        """The run's inputs as flat table columns (lists and tables as JSON text)."""
        from flexobs.model.variants import Variant

        i = self.inputs
        v = Variant.parse(self.variant)
        kg = i["kalman_g"]
        return {
            "key": self.key,
            "variant": self.variant,
            "observer": v.base,
            "compensation": v.compensation,
            "params": str(i["params"]),
            "design": str(i["design"] if i["design"] is not None else i["params"]),
            "preset": i["preset"],
            "seed": int(i["seed"]),
            "excitation": i["excitation"],
            "trajectory": i["trajectory"],
            "stop_time": float(i["stop_time"]),
            "poles_hz": None if i["poles_hz"] is None else _canonical(i["poles_hz"]),
            "kalman_g": None if kg is None else (kg if isinstance(kg, str) else _canonical(kg)),
            "kalman_bits": i["kalman_bits"],
            "kalman_noise_std": i["kalman_noise_std"],
            "do_order": i["do_order"],
            "do_pole_hz": i["do_pole_hz"],
            "friction_scale": float(i["friction_scale"]),
            "plant": _canonical(i["plant"]),
            "observer_params": _canonical(i["observer"]),
            "ssp": self.ssp,
        }

    def label(self) -> str:
        i = self.inputs
        bits = [self.variant, f"plant {i['params']}"]
        if i["design"] is not None:
            bits.append(f"design {i['design']}")
        if i["preset"] is not None:
            bits.append(f"preset {i['preset']}")
        bits.append(f"seed {i['seed']}")
        if i["trajectory"]:
            bits.append(f"trajectory {i['trajectory']}")
        return ", ".join(bits)


# ------------------------------------------------------------------------------------ spec


@dataclass
class SweepSpec:
    """A parsed sweep spec: the runs (cases x grid, resolved) and its metadata."""

    name: str
    title: str
    ssp: str
    runs: list[Run]
    trajectories: dict[str, dict[str, Any]] = field(default_factory=dict)
    matrices: dict[str, list[list[float]]] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None
    quick: bool = False


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file (a sweep spec is TOML)") from None
    except OSError as exc:
        raise InputError(f"cannot read the sweep spec {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None


def load_spec(path: str | os.PathLike[str], *, quick: bool = False) -> SweepSpec:
    """Read and resolve a sweep spec; ``quick`` applies its ``[quick]`` overrides."""
    p = Path(path)
    spec = parse_spec(_read_toml(p), origin=str(p), quick=quick)
    spec.path = p
    return spec


def _merge_quick(data: dict[str, Any], origin: str) -> dict[str, Any]:
    q = data.get("quick") or {}
    if not isinstance(q, dict):
        raise InputError(f"{origin}: [quick] must be a table")
    out = copy.deepcopy(data)
    for section, over in q.items():
        if section not in ("experiment", "defaults", "grid", "cases"):
            raise InputError(
                f"{origin}: [quick.{section}]: only experiment, defaults, grid and cases can "
                "be overridden"
            )
        if section == "cases":
            out["cases"] = copy.deepcopy(over)
        else:
            if not isinstance(over, dict):
                raise InputError(f"{origin}: [quick.{section}] must be a table")
            out.setdefault(section, {}).update(copy.deepcopy(over))
    return out


def _check_keys(table: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    allowed = list(allowed)
    for k in table:
        if k not in allowed:
            raise InputError(f"{where}: {unknown_name('key', k, allowed)}")


def _matrix(value: Any, where: str) -> list[list[float]]:
    if isinstance(value, Mapping):
        _check_keys(value, ("rows", "description"), where)
        value = value.get("rows")
    try:
        G = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: a matrix must be a list of rows of numbers") from None
    if G.ndim != 2 or not np.all(np.isfinite(G)):
        raise InputError(f"{where}: a matrix must be a finite 2-D list of rows")
    return G.tolist()


def _number(v: Any, where: str, *, integer: bool = False, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{where}: {v!r} is not a number")
    if integer and int(v) != v:
        raise InputError(f"{where}: {v!r} is not an integer")
    if not math.isfinite(v) or (positive and v <= 0):
        raise InputError(f"{where}: {v!r} must be {'positive and ' if positive else ''}finite")
    return int(v) if integer else float(v)


def _normalise_run(raw: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Defaults filled in, types checked, lists as lists (JSON-canonical)."""
    from flexobs.model.params import PARAM_NAMES

    _check_keys(raw, RUN_KEYS, where)
    r = copy.deepcopy(RUN_KEYS)
    r.update(copy.deepcopy(dict(raw)))
    if not isinstance(r["variant"], str):
        raise InputError(f'{where}: every run needs a variant (e.g. variant = "6L+coulomb")')
    if r["compensation"] is not None and r["compensation"] not in SPEC_COMPENSATIONS:
        raise InputError(
            f"{where}: compensation {r['compensation']!r} must be one of "
            + ", ".join(SPEC_COMPENSATIONS)
        )
    for k in ("params", "design", "preset", "excitation", "trajectory"):
        if r[k] is not None and not isinstance(r[k], str):
            raise InputError(f"{where}: {k} must be a string, got {r[k]!r}")
    if r["excitation"] is not None and r["trajectory"] is not None:
        raise InputError(f"{where}: give excitation or trajectory, not both")
    r["seed"] = _number(r["seed"], f"{where}: seed", integer=True)
    r["stop_time"] = _number(r["stop_time"], f"{where}: stop_time", positive=True)
    r["friction_scale"] = _number(r["friction_scale"], f"{where}: friction_scale")
    if r["friction_scale"] < 0:
        raise InputError(f"{where}: friction_scale {r['friction_scale']} must be >= 0")
    if r["poles_hz"] is not None:
        if not isinstance(r["poles_hz"], list):
            raise InputError(f"{where}: poles_hz must be a list of frequencies [Hz]")
        r["poles_hz"] = [_number(f, f"{where}: poles_hz", positive=True) for f in r["poles_hz"]]
    for k, integer in (("kalman_bits", True), ("do_order", True)):
        if r[k] is not None:
            r[k] = _number(r[k], f"{where}: {k}", integer=integer)
    for k in ("kalman_noise_std", "do_pole_hz"):
        if r[k] is not None:
            r[k] = _number(r[k], f"{where}: {k}")
    for k, allowed in (("plant", (*PLANT_OPTIONS, *PARAM_NAMES)), ("observer", None)):
        if not isinstance(r[k], Mapping):
            raise InputError(f"{where}: {k} must be a table of parameter = value")
        if allowed is not None:
            _check_keys(r[k], allowed, f"{where}: plant")
        r[k] = {
            name: (v if isinstance(v, bool) else _number(v, f"{where}: {k}.{name}"))
            for name, v in sorted(r[k].items())
        }
    if "encoder_bits" in r["plant"]:
        r["plant"]["encoder_bits"] = int(r["plant"]["encoder_bits"])
    if "seed" in r["plant"]:
        r["plant"]["seed"] = int(r["plant"]["seed"])
    return r


def _trajectory(name: str, raw: Any, origin: str) -> dict[str, Any]:
    where = f"{origin}: [trajectories.{name}]"
    if not isinstance(raw, Mapping):
        raise InputError(f"{where} must be a table")
    _check_keys(raw, TRAJECTORY_KEYS, where)
    t = copy.deepcopy(TRAJECTORY_KEYS)
    t.update(copy.deepcopy(dict(raw)))
    if t["kind"] != "position-loop":
        raise InputError(f"{where}: kind {t['kind']!r}: only 'position-loop' exists")
    if not isinstance(t["speeds"], list) or not t["speeds"]:
        raise InputError(f"{where}: speeds must be a non-empty list [rad/s, link side]")
    t["speeds"] = [_number(v, f"{where}: speeds", positive=True) for v in t["speeds"]]
    for k in ("accel", "bandwidth_hz", "damping", "dither_f_min", "dither_f_max"):
        t[k] = _number(t[k], f"{where}: {k}", positive=True)
    for k in ("hold", "dwell", "settle", "dither_rms"):
        t[k] = _number(t[k], f"{where}: {k}")
        if t[k] < 0:
            raise InputError(f"{where}: {k} must be >= 0")
    if not isinstance(t["gravity_ff"], list) or len(t["gravity_ff"]) != 2:
        raise InputError(f"{where}: gravity_ff must be [g_sin22, g_cos22] [N m]")
    t["gravity_ff"] = [_number(v, f"{where}: gravity_ff") for v in t["gravity_ff"]]
    for k in ("bandwidth_hz", "dither_f_min", "dither_f_max"):
        if t[k] > NYQUIST_HZ:
            raise InputError(f"{where}: {k} = {t[k]:g} Hz is above the tick's {NYQUIST_HZ:g} Hz")
    if t["dither_rms"] > 0 and t["dither_f_min"] >= t["dither_f_max"]:
        raise InputError(f"{where}: dither_f_min must be below dither_f_max")
    for v in t["speeds"]:
        swing = v * v / t["accel"] + v * t["hold"]  # finite: both terms are below 1.8e308
        if not swing <= MAX_STROKE:
            raise InputError(
                f"{where}: a stroke at {v:g} rad/s with accel = {t['accel']:g} rad/s^2 and "
                f"hold = {t['hold']:g} s swings the link {swing:.3g} rad, more than "
                f"{MAX_STROKE:.0f} rad (100 turns): raise accel or shorten hold"
            )
    if t["controller_params"] is not None and not isinstance(t["controller_params"], str):
        raise InputError(f"{where}: controller_params must be a parameter-set name")
    t.pop("description", None)
    return t


def _plain_name(value: Any) -> str:
    """The experiment's name, which names its results table (``<name>.parquet`` in the working
    folder): a plain file-name stem, not a path (``../../x`` or ``/tmp/x`` wrote the table
    elsewhere, issue 26 item 8)."""
    name = str(value)
    if (
        not name.strip()
        or name != Path(name).name
        or any(c in name for c in "/\\\0")
        or name.startswith(".")
    ):
        raise InputError(
            f"[experiment] name {name!r} must be a plain file name (letters, digits, '-', '_', "
            "'.'; no folder): it names the results table <name>.parquet in the working folder"
        )
    return name


def parse_spec(data: Mapping[str, Any], *, origin: str = "spec", quick: bool = False) -> SweepSpec:
    """Resolve a spec's tables (as read from TOML) into runs."""
    _check_keys(data, _SPEC_SECTIONS, origin)
    if not quick and data.get("quick"):
        # a typo in [quick] is found now, not at the first --quick (issue 26): the quick spec
        # is resolved too (it is the small one) and dropped
        parse_spec(data, origin=f"{origin} [quick]", quick=True)
    if quick:
        data = _merge_quick(dict(data), origin)
    exp = data.get("experiment") or {}
    _check_keys(exp, _EXPERIMENT_KEYS, f"{origin}: [experiment]")
    name = (
        _plain_name(exp["name"])
        if exp.get("name")
        else (Path(origin).stem if origin != "spec" else "sweep")
    )
    ssp = str(exp.get("ssp", "fmi3"))
    defaults = data.get("defaults") or {}
    grid = data.get("grid") or {}
    cases = data.get("cases") or [{}]
    if not isinstance(defaults, Mapping) or not isinstance(grid, Mapping):
        raise InputError(f"{origin}: [defaults] and [grid] must be tables")
    if not isinstance(cases, list) or not all(isinstance(c, Mapping) for c in cases):
        raise InputError(f"{origin}: [[cases]] must be an array of tables")
    _check_keys(defaults, RUN_KEYS, f"{origin}: [defaults]")
    _check_keys(grid, RUN_KEYS, f"{origin}: [grid]")
    for axis, values in grid.items():
        if not isinstance(values, list) or not values:
            raise InputError(f"{origin}: [grid] {axis} must be a non-empty list of values")
    matrices = {
        k: _matrix(v, f"{origin}: [matrices.{k}]") for k, v in (data.get("matrices") or {}).items()
    }
    trajectories = {
        k: _trajectory(k, v, origin) for k, v in (data.get("trajectories") or {}).items()
    }
    axes = list(grid)
    total = len(cases) * math.prod(len(grid[a]) for a in axes)
    if total > MAX_RUNS:
        sizes = " x ".join([*([str(len(cases))] if len(cases) > 1 else []), *(
            f"{len(grid[a])} {a}" for a in axes
        )])  # fmt: skip
        raise InputError(
            f"{origin}: the spec expands to {total:.3g} runs ({sizes}), more than {MAX_RUNS}: "
            "split it into several specs"
        )
    runs: list[Run] = []
    seen: set[str] = set()
    for ci, case in enumerate(cases):
        _check_keys(case, RUN_KEYS, f"{origin}: [[cases]] {ci + 1}")
        for combo in itertools.product(*(grid[a] for a in axes)):
            raw = {**defaults, **case, **dict(zip(axes, combo, strict=True))}
            where = f"{origin}: run {len(runs) + 1} ({_describe(raw)})"
            r = _normalise_run(raw, where)
            kg = r["kalman_g"]
            G = None
            if isinstance(kg, str):
                if kg not in matrices:
                    raise InputError(f"{where}: kalman_g {kg!r} is not in [matrices]")
                G = matrices[kg]
            elif kg is not None:
                G = _matrix(kg, f"{where}: kalman_g")
            tdef = None
            if r["trajectory"] is not None:
                if r["trajectory"] not in trajectories:
                    raise InputError(f"{where}: trajectory {r['trajectory']!r} is not defined")
                tdef = trajectories[r["trajectory"]]
            run = Run(r, G, tdef, ssp)
            run.variant  # noqa: B018 -- validates the variant name early
            if run.key not in seen:  # identical runs (e.g. overlapping cases) run once
                seen.add(run.key)
                runs.append(run)
    title = str(exp.get("title") or name)
    meta = {k: v for k, v in exp.items() if k not in ("name", "title", "ssp")}
    return SweepSpec(name, title, ssp, runs, trajectories, matrices, meta, None, quick)

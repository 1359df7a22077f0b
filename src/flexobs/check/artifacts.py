"""What a failed criterion leaves for the person who reads the CI log: a PNG of the signal with
its tube or bound and the violations marked, and a CSV of the difference.

Files go to ``DIR/<file>/<scenario>/<criterion>.png`` and ``.csv`` (``<file>``: the scenario
file's name without ``.cosim.toml``) (the criterion's name made a file
name), written atomically.  The CSV has ``time`` and, per criterion kind: the signal and the
tube's bounds on the run's time grid and the distance outside (tube); the golden and the
difference (bit_equal); the reference, the estimate and their difference (fit); the signal and
its excess over the bound (max_abs, rms) or over the band (settles).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from flexobs.check.criteria import Criterion, Outcome, label, signal_value
from flexobs.check.session import ScenarioResult
from flexobs.cosim.csvlog import write_csv_columns

__all__ = ["slug", "write_artifacts", "write_criterion_artifacts"]


def slug(text: str) -> str:
    """A criterion's name as a file name."""
    s = re.sub(r"[^A-Za-z0-9_.\-]+", "_", text).strip("_.")
    return s[:80] or "criterion"


def write_artifacts(folder: str | Path, r: ScenarioResult) -> list[Path]:
    """The PNG and CSV of every failed criterion of ``r``; the files written."""
    out: list[Path] = []
    for i, (_, o) in enumerate(r.outcomes):
        if not o.passed:
            out.extend(write_criterion_artifacts(folder, r, i))
    return out


def write_criterion_artifacts(folder: str | Path, r: ScenarioResult, index: int) -> list[Path]:
    """The PNG and CSV of ``r``'s criterion number ``index`` (a failed one)."""
    if r.signals is None:
        return []
    c, o = r.outcomes[index]
    columns, curves = _difference(c, o, r)
    s = r.scenario
    stem = s.file.name.removesuffix(".toml").removesuffix(".cosim")
    base, name = Path(folder) / stem / s.name, slug(c.name)  # (the name has dots)
    title = f"{r.scenario.name}: {c.name}"
    return [
        write_csv_columns(base / f"{name}.csv", columns),
        _plot(base / f"{name}.png", c, o, curves, title),
    ]


def _difference(
    c: Criterion, o: Outcome, r: ScenarioResult
) -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """(CSV columns, curves to plot by label) for a failed criterion."""
    sig = r.signals
    assert sig is not None
    t = np.asarray(sig["time"], dtype=float)
    t0, t1 = c.window(r.scenario.start_time)
    if c.kind in ("tube", "bit_equal"):
        golden = r.goldens[c.golden].signals  # type: ignore[index]
        cols: dict[str, np.ndarray] = {}
        curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        signals = c.signals or tuple(((1, n),) for n in golden if n != "time" and n in sig)
        for s in signals:
            name = label(s)
            y, g = signal_value(s, sig), signal_value(s, golden)
            curves[name] = (t, y)
            curves[f"{name} (golden)"] = (np.asarray(golden["time"]), g)
            if c.kind == "tube":
                from flexobs.check.tube import funnel

                tol = {k: c.options.get(k, 0.0) for k in ("x_tol", "y_tol", "x_rtol", "y_rtol")}
                tube = funnel(golden["time"], g, t, y, window=(t0, t1), **tol)
                cols["time"] = tube.x
                cols[name] = tube.y
                cols[f"{name} lower"] = np.interp(tube.x, *tube.lower)
                cols[f"{name} upper"] = np.interp(tube.x, *tube.upper)
                cols[f"{name} outside"] = tube.errors
                curves[f"{name} lower"] = tube.lower
                curves[f"{name} upper"] = tube.upper
                curves["violations"] = (tube.x[tube.errors > 0], tube.y[tube.errors > 0])
            elif g.shape == y.shape:
                cols.setdefault("time", t)
                cols[name], cols[f"{name} golden"], cols[f"{name} diff"] = y, g, y - g
        return (cols or {"time": t}), curves
    mask = (t >= t0) & (t <= t1)
    if c.kind == "fit":
        ref, est = (signal_value(s, sig) for s in c.signals)
        cols = {"time": t, label(c.signals[0]): ref, label(c.signals[1]): est, "diff": est - ref}
        curves = {label(c.signals[0]): (t, ref), label(c.signals[1]): (t, est)}
        return cols, curves
    x = signal_value(c.signals[0], sig)
    name = label(c.signals[0])
    if c.kind == "settles":
        to, band = c.options["to"], c.options["band"]
        excess = np.where(mask, np.maximum(np.abs(x - to) - band, 0.0), 0.0)
        bounds = (to - band, to + band)
    else:
        excess = np.where(mask, np.maximum(np.abs(x) - c.bound, 0.0), 0.0)
        bounds = (-c.bound, c.bound)
    curves = {
        name: (t, x),
        "lower": (t[mask], np.full(mask.sum(), bounds[0])),
        "upper": (t[mask], np.full(mask.sum(), bounds[1])),
        "violations": (t[excess > 0], x[excess > 0]),
    }
    return {"time": t, name: x, "excess": excess}, curves


def _plot(
    path: Path,
    c: Criterion,
    o: Outcome,
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str,
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from flexobs.outputs import write_atomic

    fig = Figure(figsize=(10, 4.5))  # no pyplot: thread-safe, nothing global
    ax = fig.add_subplot()
    for name, (x, y) in curves.items():
        if name == "violations":
            ax.plot(x, y, "x", color="red", ms=5, label=f"violations ({x.size})")
        elif name.endswith(("lower", "upper")) or name in ("lower", "upper"):
            ax.plot(x, y, "-", color="grey", lw=0.8, label=None if "upper" in name else "bound")
        elif name.endswith("(golden)"):
            ax.plot(x, y, "--", lw=1, label=name)
        else:
            ax.plot(x, y, lw=1, label=name)
    if o.worst_time is not None:
        ax.axvline(o.worst_time, color="red", lw=0.6, ls=":", label="worst")
    ax.set_xlabel("time [s]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{title}\n{o.message}", fontsize=8)
    fig.tight_layout()
    return write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"), "the plot")

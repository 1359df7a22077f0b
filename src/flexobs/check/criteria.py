"""Acceptance criteria of a scenario: parsed from one string each, evaluated on a run's signals.

A criterion is written like a Python expression and parsed with :mod:`ast` (never evaluated:
only the forms below are accepted, anything else is a one-line error naming file and line)::

    fit(Plant.dq2, Observer.dq2_hat, after=0.2) >= 90      # Sec. 6.2's fit [%]
    max_abs(Observer.e, window=[0.5, 2]) <= 1e-3
    rms(Plant.dq2 - Observer.dq2_hat, after=0.2) <= 0.05
    settles(Observer.dq2_hat, to=0, band=0.01, within=1.5)
    tube("golden/nominal.csv.gz", [Observer.dq2_hat], x_tol=2e-3, y_tol=1e-2)
    bit_equal("golden/nominal.csv.gz")

Signals are ``Component.variable`` (a quoted string for other names) or sums and differences
of them.  Every criterion's outcome is its measured value, its bound, pass or fail, and where
(the time) the worst sample is, so that a failure says what to look at.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flexobs.errors import InputError, unknown_name

if TYPE_CHECKING:
    from flexobs.check.golden import Golden

__all__ = ["KINDS", "Criterion", "Outcome", "parse_criterion", "signal_value"]

#: kind -> (positional arguments, keyword arguments, needs a comparison)
KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...], bool]] = {
    "fit": (("reference", "estimate"), ("after", "window"), True),
    "max_abs": (("signal",), ("after", "window"), True),
    "rms": (("signal",), ("after", "window"), True),
    "settles": (("signal",), ("to", "band", "within", "after"), False),
    "tube": (
        ("golden", "signals"),
        ("x_tol", "y_tol", "x_rtol", "y_rtol", "after", "window"),
        False,
    ),
    "bit_equal": (("golden",), ("signals",), False),
}
_OPS = {ast.GtE: ">=", ast.LtE: "<=", ast.Gt: ">", ast.Lt: "<"}

#: a signal expression: (+1 or -1, name) terms, summed
Signal = tuple[tuple[int, str], ...]


@dataclass(frozen=True)
class Outcome:
    """One criterion's result on one run."""

    passed: bool
    value: float
    bound: float
    message: str
    #: time [s] of the worst sample (largest violation or deviation), None if not defined
    worst_time: float | None = None


@dataclass(frozen=True)
class Criterion:
    """One parsed criterion (see the module docstring)."""

    kind: str
    text: str
    where: str  # FILE:LINE
    signals: tuple[Signal, ...] = ()
    op: str | None = None
    bound: float = 0.0
    options: Mapping[str, Any] = field(default_factory=dict)
    golden: Path | None = None

    @property
    def name(self) -> str:
        """The criterion as written, blanks normalised: a test's name."""
        return " ".join(self.text.split())

    def signal_names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(n for s in self.signals for _, n in s))

    def window(self, start_time: float) -> tuple[float, float]:
        """[t0, t1] the criterion looks at (``after``: [after, inf))."""
        if "window" in self.options:
            return self.options["window"]
        return (max(start_time, self.options.get("after", start_time)), math.inf)


def parse_criterion(text: str, where: str, *, base: Path, line: int = 0) -> Criterion:
    """Parse one criterion string; ``base``: the folder golden paths are relative to."""

    def fail(msg: str) -> InputError:
        return InputError(f"{where}: criterion {' '.join(text.split())!r}: {msg}")

    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        raise fail("not an expression such as 'max_abs(Plant.q2m) <= 1'") from None
    op, bound = None, 0.0
    if isinstance(tree, ast.Compare):
        if len(tree.ops) != 1 or type(tree.ops[0]) not in _OPS:
            raise fail("compare with one of >=, <=, >, <")
        op = _OPS[type(tree.ops[0])]
        bound = _number(tree.comparators[0], fail, "the bound")
        tree = tree.left
    if not isinstance(tree, ast.Call) or not isinstance(tree.func, ast.Name):
        raise fail(f"not a call of one of {', '.join(KINDS)}")
    kind = tree.func.id
    if kind not in KINDS:
        raise fail(unknown_name("criterion", kind, KINDS))
    positional, keywords, compared = KINDS[kind]
    if compared and op is None:
        op_hint = ">=" if kind == "fit" else "<="
        raise fail(f"{kind}(...) needs a bound, e.g. {kind}(...) {op_hint} X")
    if not compared and op is not None:
        raise fail(f"{kind}(...) takes no comparison")
    args = list(tree.args)
    kw: dict[str, ast.expr] = {}
    for k in tree.keywords:
        if k.arg is None or k.arg not in (*keywords, *positional):
            raise fail(unknown_name(f"argument of {kind}", str(k.arg), (*positional, *keywords)))
        kw[k.arg] = k.value
    required = positional if kind != "bit_equal" else ("golden",)
    if len(args) > len(positional):
        raise fail(f"{kind} takes {len(positional)} positional argument(s)")
    for name, node in zip(positional, args, strict=False):
        if name in kw:
            raise fail(f"{name} given twice")
        kw[name] = node
    missing = [p for p in required if p not in kw]
    if missing:
        raise fail(f"missing {', '.join(missing)}")
    opts: dict[str, Any] = {}
    signals: list[Signal] = []
    golden = None
    for name, node in kw.items():
        if name in ("reference", "estimate", "signal"):
            signals.append(_signal(node, fail))
        elif name == "signals":
            if not isinstance(node, ast.List | ast.Tuple) or not node.elts:
                raise fail("signals must be a list such as [Observer.dq2_hat]")
            signals.extend(_signal(e, fail) for e in node.elts)
        elif name == "golden":
            if not (isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value):
                raise fail("the golden file must be a quoted path")
            golden = (base / node.value).resolve()
        elif name == "window":
            if not isinstance(node, ast.List | ast.Tuple) or len(node.elts) != 2:
                raise fail("window must be [t0, t1] in s")
            t0, t1 = (_number(e, fail, "window") for e in node.elts)
            if not t0 < t1:
                raise fail(f"window [{t0:g}, {t1:g}]: t0 must be < t1")
            opts[name] = (t0, t1)
        else:
            opts[name] = _number(node, fail, name)
            if opts[name] < 0 and name != "to":
                raise fail(f"{name} = {opts[name]:g} must be >= 0")
    if "after" in opts and "window" in opts:
        raise fail("give after or window, not both")
    if kind == "settles":
        for k in ("to", "band", "within"):
            if k not in opts:
                raise fail(f"settles needs {k}=")
    if kind == "tube" and not any(k in opts for k in ("x_tol", "y_tol", "x_rtol", "y_rtol")):
        raise fail("tube needs a tolerance: x_tol, y_tol, x_rtol or y_rtol")
    if kind in ("max_abs", "rms") and op in (">=", ">"):
        raise fail(f"{kind} is bounded from above: use <= or <")
    return Criterion(kind, text, where, tuple(signals), op, bound, opts, golden)


def _number(node: ast.expr, fail, what: str) -> float:
    sign = 1.0
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        sign = -1.0 if isinstance(node.op, ast.USub) else 1.0
        node = node.operand
    if (
        isinstance(node, ast.Constant)
        and isinstance(node.value, int | float)
        and not isinstance(node.value, bool)
        and math.isfinite(node.value)
    ):
        return sign * float(node.value)
    raise fail(f"{what} must be a finite number")


def _signal(node: ast.expr, fail) -> Signal:
    """``A.b``, ``"A.b"``, ``a``, or sums and differences of those."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Sub):
        right = _signal(node.right, fail)
        if isinstance(node.op, ast.Sub):
            right = tuple((-s, n) for s, n in right)
        return _signal(node.left, fail) + right
    parts = []
    cur = node
    while isinstance(cur, ast.Attribute):
        parts.append(cur.attr)
        cur = cur.value
    if isinstance(cur, ast.Name):
        parts.append(cur.id)
        return ((1, ".".join(reversed(parts))),)
    if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value:
        return ((1, node.value),)
    raise fail("a signal is Component.variable (or a quoted name), or a sum/difference of them")


def signal_value(signal: Signal, signals: Mapping[str, np.ndarray]) -> np.ndarray:
    """The samples of a signal expression."""
    out = np.zeros_like(np.asarray(signals["time"], dtype=float))
    for sign, name in signal:
        out = out + sign * np.asarray(signals[name], dtype=float)
    return out


def label(signal: Signal) -> str:
    text = "".join(f" {'-' if s < 0 else '+'} {n}" for s, n in signal).strip()
    return text[2:] if text.startswith("+ ") else text


def evaluate(
    c: Criterion,
    signals: Mapping[str, np.ndarray],
    start_time: float,
    golden: Golden | None = None,
) -> Outcome:
    """The outcome of ``c`` on a run's ``signals`` (``time`` and the recorded names);
    ``golden``: the golden file, for ``tube`` and ``bit_equal``."""
    t = np.asarray(signals["time"], dtype=float)
    t0, t1 = c.window(start_time)
    mask = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    if c.kind == "tube":
        assert golden is not None
        return _tube_outcome(c, signals, golden, (t0, t1))
    if c.kind == "bit_equal":
        assert golden is not None
        from flexobs.check.golden import machine

        if golden.meta.get("machine") != machine():
            msg = (
                f"bit_equal is for the machine that wrote the golden ({golden.meta.get('machine')}"
                f"), this is {machine()}: use tube() across machines"
            )
            return Outcome(False, math.nan, 0.0, msg)
        return _bit_equal(c, signals, golden.signals)
    if np.count_nonzero(mask) < 2:
        return Outcome(False, math.nan, c.bound, f"the window [{t0:g}, {t1:g}] s holds < 2 samples")
    tw = t[mask]
    if c.kind == "fit":
        from flexobs.model.metrics import fit_percent

        ref, est = (signal_value(s, signals)[mask] for s in c.signals)
        if np.ptp(ref) == 0:
            return Outcome(False, math.nan, c.bound, f"{label(c.signals[0])} is constant: no fit")
        value = fit_percent(ref, est)
        k = int(np.argmax(np.abs(ref - est)))
        return _compare(c, value, tw[k], "%", f"largest |error| {abs(ref[k] - est[k]):.4g}")
    x = signal_value(c.signals[0], signals)[mask]
    if c.kind == "max_abs":
        k = int(np.argmax(np.abs(x)))
        return _compare(c, float(abs(x[k])), tw[k], "", "")
    if c.kind == "rms":
        k = int(np.argmax(np.abs(x)))
        value = float(np.sqrt(np.mean(x * x)))
        return _compare(c, value, tw[k], "", f"largest |value| {abs(x[k]):.4g}")
    return _settles(c, tw, x)


def _compare(c: Criterion, value: float, when: float, unit: str, extra: str) -> Outcome:
    ok = {">=": value >= c.bound, "<=": value <= c.bound, ">": value > c.bound}.get(
        c.op or "<", value < c.bound
    )
    detail = f" ({extra} at t = {when:.6g} s)" if extra else f" (at t = {when:.6g} s)"
    msg = f"{c.kind} = {value:.6g}{unit}, bound {c.op} {c.bound:g}{unit}{detail}"
    return Outcome(bool(ok), float(value), c.bound, msg, float(when))


def _settles(c: Criterion, t: np.ndarray, x: np.ndarray) -> Outcome:
    """Settling time: from the window's start to the last sample outside ``to ± band``."""
    to, band, within = c.options["to"], c.options["band"], c.options["within"]
    outside = np.flatnonzero(np.abs(x - to) > band)
    if outside.size == 0:
        ts, last = 0.0, None
    elif outside[-1] == t.size - 1:
        msg = f"never settles in {to:g} ± {band:g}: outside at the end, t = {t[-1]:.6g} s"
        return Outcome(False, math.inf, within, msg, float(t[-1]))
    else:
        last = float(t[outside[-1]])
        ts = float(t[outside[-1] + 1] - t[0])
    ok = ts <= within
    where = "" if last is None else f" (last outside {to:g} ± {band:g} at t = {last:.6g} s)"
    msg = f"settles after {ts:.6g} s, bound {within:g} s{where}"
    return Outcome(ok, ts, within, msg, last)


def _bit_equal(
    c: Criterion, signals: Mapping[str, np.ndarray], golden: Mapping[str, np.ndarray]
) -> Outcome:
    names = c.signal_names() or tuple(n for n in golden if n != "time")
    missing = [n for n in names if n not in signals or n not in golden]
    if missing:
        return Outcome(False, math.nan, 0.0, f"not recorded in both: {', '.join(missing)}")
    ref_t, t = np.asarray(golden["time"]), np.asarray(signals["time"])
    if ref_t.shape != t.shape or not np.array_equal(ref_t, t):
        msg = f"time grids differ ({ref_t.size} vs {t.size} samples)"
        return Outcome(False, math.nan, 0.0, msg)
    diff = 0
    first: tuple[float, str] | None = None
    for n in names:
        a, b = np.asarray(signals[n], dtype=float), np.asarray(golden[n], dtype=float)
        # the same bits: NaN equal to NaN, -0.0 not equal to 0.0
        bad = np.flatnonzero(a.view(np.uint64) != b.view(np.uint64))
        diff += bad.size
        if bad.size and (first is None or t[bad[0]] < first[0]):
            first = (float(t[bad[0]]), n)
    if first is None:
        return Outcome(True, 0.0, 0.0, f"{len(names)} signals equal to the bit", None)
    msg = f"{diff} samples differ from the golden, the first at t = {first[0]:.6g} s ({first[1]})"
    return Outcome(False, float(diff), 0.0, msg, first[0])


def names_in(criteria: Sequence[Criterion]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(n for c in criteria for n in c.signal_names()))


def _tube_outcome(
    c: Criterion,
    signals: Mapping[str, np.ndarray],
    golden: Golden,
    window: tuple[float, float],
) -> Outcome:
    """A ``tube`` criterion: every signal inside the tube around its golden curve."""
    from flexobs.check.tube import funnel

    ref = golden.signals
    tol = {k: c.options.get(k, 0.0) for k in ("x_tol", "y_tol", "x_rtol", "y_rtol")}
    worst: tuple[float, str, float] | None = None  # (error, signal, time)
    outside = total = 0
    for s in c.signals:
        names = [n for _, n in s]
        missing = [n for n in names if n not in ref]
        if missing:
            raise InputError(
                f"{c.where}: tube: the golden file {golden.path} has no {', '.join(missing)}"
            )
        span = _span_problem(ref["time"], signals["time"], window, tol["x_tol"])
        if span:
            return Outcome(False, math.inf, 0.0, f"{label(s)}: {span}")
        tube = funnel(
            ref["time"],
            signal_value(s, ref),
            signals["time"],
            signal_value(s, signals),
            window=window,
            **tol,
        )
        outside += tube.outside
        total += tube.x.size
        k = tube.worst
        if worst is None or tube.errors[k] > worst[0]:
            worst = (float(tube.errors[k]), label(s), float(tube.x[k]))
    assert worst is not None
    if outside == 0:
        return Outcome(True, 0.0, 0.0, f"all {total} samples inside the tube")
    msg = (
        f"{outside} of {total} samples outside the tube, the worst {worst[0]:.4g} outside "
        f"({worst[1]} at t = {worst[2]:.6g} s)"
    )
    return Outcome(False, worst[0], 0.0, msg, worst[2])


def _span_problem(
    t_ref: np.ndarray, t: np.ndarray, window: tuple[float, float], x_tol: float
) -> str | None:
    """Does the run cover the golden's time span in the window (to x_tol or a sample)?"""
    a, b = max(t_ref[0], window[0]), min(t_ref[-1], window[1])
    slack = max(x_tol, float(np.max(np.diff(t_ref))) if t_ref.size > 1 else 0.0)
    if t[0] > a + slack or t[-1] < b - slack:
        return (
            f"the run covers [{t[0]:g}, {t[-1]:g}] s, the golden [{a:g}, {b:g}] s: "
            "rerun with the golden's stop time or update the golden"
        )
    return None

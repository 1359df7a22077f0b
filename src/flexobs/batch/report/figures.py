"""The report's figures: the paper's Figs. 2-3, 7-8, 13-19 from our models and co-simulations."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from flexobs.constants import FIT_START, TS
from flexobs.errors import InputError

__all__ = [
    "fig_frequency_response",
    "fig_friction_error",
    "fig_coulomb",
    "fig_do_friction",
    "fig_robot",
    "virtual_sensor",
]


# -------------------------------------------------------------------------------- figures


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, png: Path) -> Path:
    """Lays out, writes and closes a figure; the PNG's path."""
    from flexobs.outputs import write_atomic

    fig.tight_layout()
    try:
        return write_atomic(png, lambda tmp: fig.savefig(tmp, dpi=100, format="png"), "figure")
    finally:
        _plt().close(fig)


def _time_axes(ax: Any) -> None:
    """A velocity-over-time panel's labels, legend and grid."""
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rad/s")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def _motor_speed_response(n: int, params, f: np.ndarray) -> np.ndarray:
    from flexobs.model.models import build_model

    m = build_model(n, params)
    e = np.zeros(n)
    e[m.dq2m_index] = 1.0
    s = 2j * np.pi * f
    return np.array([e @ np.linalg.solve(si * np.eye(n) - m.A, m.B) for si in s])


def _zeros_poles_hz(n: int, params) -> tuple[list[float], list[float]]:
    """Resonance (pole) and anti-resonance (zero) frequencies of current -> motor speed."""
    from scipy.signal import ss2zpk

    from flexobs.model.models import build_model

    m = build_model(n, params)
    e = np.zeros((1, n))
    e[0, m.dq2m_index] = 1.0
    with warnings.catch_warnings():  # scipy warns about the tiny leading coefficients
        warnings.simplefilter("ignore")
        z, p, _ = ss2zpk(m.A, m.B.reshape(-1, 1), e, np.zeros((1, 1)))

    def hz(r: np.ndarray) -> list[float]:
        return sorted({round(float(abs(x)) / (2 * np.pi), 1) for x in r if abs(x.imag) > 1.0})

    return hz(z), hz(p)


def fig_frequency_response(out: Path) -> tuple[Path, str]:
    from flexobs.model.params import NOMINAL

    plt = _plt()
    f = np.logspace(0, np.log10(300), 600)
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for col, (n, others) in enumerate(((6, ()), (5, (4, 7)))):
        for k in (n, *others):
            H = _motor_speed_response(k, NOMINAL, f)
            style = "-" if k == n else "--"
            axes[0, col].semilogx(f, 20 * np.log10(np.abs(H)), style, lw=1.2, label=f"{k}-state")
            axes[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(H))), style, lw=1.2)
        axes[0, col].set_title(f"Fig. {2 if n == 6 else 3}: {n}-state model, Iref2 -> dq2m")
        axes[0, col].legend(fontsize=8)
        axes[1, col].set_xlabel("frequency [Hz]")
    axes[0, 0].set_ylabel("|dq2m/Iref2| [dB (rad/s)/A]")
    axes[1, 0].set_ylabel("phase [deg]")
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
    png = _save(fig, out / "fig02_03_frequency_response.png")
    z, p = _zeros_poles_hz(6, NOMINAL)
    note = (
        f"6-state model (nominal set): zeros at {', '.join(f'{v:g}' for v in z)} Hz, poles at "
        f"{', '.join(f'{v:g}' for v in p)} Hz (expected: zero 17.8, pole 22.0, zero 29.9, "
        "pole 40.6 Hz); the 4-, 5- and 7-state models have the single-resonance shape of Fig. 3."
    )
    return png, note


def _do_response(d, z: np.ndarray) -> np.ndarray:
    do = d.disturbance
    return np.array(
        [do.C @ np.linalg.solve(zz * np.eye(do.n_do) - do.A, do.B) for zz in np.atleast_1d(z)]
    )


def fig_friction_error(out: Path) -> tuple[Path, str]:
    from flexobs.design import design_observer
    from flexobs.design.disturbance import loop_gain_pv
    from flexobs.model.params import NOMINAL

    plt = _plt()
    f = np.logspace(-1, np.log10(0.45 / TS), 600)
    z = np.exp(2j * np.pi * f * TS)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    notes = []
    d5 = design_observer("5L", NOMINAL)
    Pv5 = loop_gain_pv(d5.dm, d5.L, z)
    axes[0].loglog(f, np.abs(Pv5), lw=1.2, label="|Pv|, no DO possible")
    axes[0].set_title("Fig. 7: 5-state Luenberger, d -> e")
    notes.append(f"5L: |Pv| at 0.1 Hz = {abs(Pv5[0]):.2e} (a zero at z = 1: slope +1)")
    for ax, base in zip(axes[1:], ("4L", "6L"), strict=True):
        d = design_observer(base + "+do", NOMINAL)
        Pv = loop_gain_pv(d.dm, d.L, z)
        Do = _do_response(d, z)
        after = Pv / (1.0 + Pv * Do)
        ax.loglog(f, np.abs(Pv), lw=1.2, label="before the DO: |Pv|")
        ax.loglog(f, np.abs(after), lw=1.2, label="after: |Pv / (1 + Pv Do)|")
        ax.set_title(f"Fig. 8{'' if base == '4L' else ' (6-state)'}: {base}, d -> e")
        k = int(np.argmax(np.abs(after / Pv)))
        notes.append(
            f"{base}: Pv(1) = {d.disturbance.Pv1:.3g} rad/A; with the DO the error response "
            f"falls to {abs(after[0] / Pv[0]):.1e} of its value at 0.1 Hz; peak sensitivity "
            f"|1/(1 + Pv Do)| = {abs(after[k] / Pv[k]):.2f} at {f[k]:.0f} Hz"
        )
    for ax in axes:
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("|e/d| [rad/A]")
    png = _save(fig, out / "fig07_08_friction_error.png")
    return png, "; ".join(notes) + "."


def _window(t: np.ndarray, sig: np.ndarray, width: float, t_min: float = 0.3) -> slice:
    """A window of ``width`` s around the motion reversal with the largest |d sig/dt|."""
    k0 = int(np.searchsorted(t, t_min))
    s = np.sign(sig[k0:])
    flips = np.flatnonzero(np.diff(s) != 0) + k0
    if flips.size == 0:
        c = len(t) // 2
    else:
        acc = np.abs(np.gradient(sig, t))
        c = int(flips[np.argmax(acc[flips])])
    half = int(width / 2 / (t[1] - t[0]))
    a = max(0, c - half)
    return slice(a, min(len(t), a + 2 * half))


def fig_coulomb(out: Path, ssp: Path, stop_time: float) -> tuple[Path, str]:
    from flexobs.ssp.simulation import simulate_ssp

    plt = _plt()
    res = {
        v: simulate_ssp(ssp, variant=v, excitation="slow", stop_time=stop_time, progress=False)
        for v in ("5L", "5L+coulomb")
    }
    s = res["5L"].signals
    w = _window(s["time"], s["dq2m"], 0.5)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for ax, (v, r), title in zip(
        axes, res.items(), ("Fig. 13: without compensation", "Fig. 14: with Coulomb"), strict=True
    ):
        sg = r.signals
        ax.plot(sg["time"][w], sg["dq2"][w], lw=1.4, label="dq2 (truth)")
        ax.plot(sg["time"][w], sg["dq2_hat"][w], "--", lw=1.2, label=f"{v} (fit {r.fit:.2f} %)")
        ax.set_title(f"{title}: 5-state Luenberger, slow profile (stops and reversals)")
        ax.set_ylabel("rad/s")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    png = _save(fig, out / "fig13_14_coulomb.png")
    k0 = int(round(FIT_START / TS))
    peaks = {
        v: float(np.max(np.abs(r.signals["dq2"][k0:] - r.signals["dq2_hat"][k0:])))
        for v, r in res.items()
    }
    note = (
        f"slow excitation, {stop_time:g} s: fit {res['5L'].fit:.2f} % -> "
        f"{res['5L+coulomb'].fit:.2f} %, peak |dq2 - dq2_hat| {peaks['5L']:.4f} -> "
        f"{peaks['5L+coulomb']:.4f} rad/s"
    )
    return png, note


def fig_do_friction(out: Path, ssp: Path, stop_time: float) -> tuple[Path, str]:
    from flexobs.model.params import NOMINAL
    from flexobs.ssp.simulation import simulate_ssp

    plt = _plt()
    r = simulate_ssp(ssp, variant="6L+do", excitation="slow", stop_time=stop_time, progress=False)
    s = r.signals
    t = s["time"]
    truth = -(s["tau_f"] - NOMINAL.beta_m22 * s["dq2m"])
    est = NOMINAL.Kt2 * s["d_hat"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6))
    axes[0].plot(t, truth, lw=1.2, label="-(tau_f - beta_m22 dq2m) (true nonlinear friction)")
    axes[0].plot(t, est, "--", lw=1.2, label="Kt2 d_hat (DO estimate)")
    axes[0].set_title("Fig. 15: friction estimate of the DO, 6-state Luenberger inside, slow")
    w = _window(t, s["dq2m"], 0.4)
    axes[1].plot(t[w], truth[w], lw=1.2)
    axes[1].plot(t[w], est[w], "--", lw=1.2)
    axes[1].set_title("detail at a reversal: the DO follows at ~10 Hz (its dominant pole)")
    for ax in axes:
        ax.set_ylabel("N m")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time [s]")
    png = _save(fig, out / "fig15_do_friction.png")
    k0 = int(round(FIT_START / TS))
    rmse = float(np.sqrt(np.mean((truth[k0:] - est[k0:]) ** 2)))
    note = (
        f"6L+do, slow excitation: rms of the true nonlinear friction "
        f"{float(np.sqrt(np.mean(truth[k0:] ** 2))):.3f} N m, rms error of Kt2 d_hat "
        f"{rmse:.3f} N m; fit of dq2 {r.fit:.2f} %"
    )
    return png, note


def virtual_sensor(params, q2m: np.ndarray, Ts: float = TS) -> np.ndarray:
    """The "virtual sensor" of Sec. 7: the identified linear link model (6-state model's link
    rows: links 2 and 3, joint spring and damper, no friction nonlinearity, no gravity)
    driven by the measured motor position and its backward-difference velocity."""
    from scipy.signal import cont2discrete

    from flexobs.model.models import build_model

    A6 = build_model(6, params).A
    link = [0, 1, 3, 4]  # dq2, dq3, q2, q3
    motor = [2, 5]  # dq2m, q2m
    A = A6[np.ix_(link, link)]
    B = A6[np.ix_(link, motor)]
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 2))), Ts, method="zoh")
    dq2m = np.concatenate([[0.0], np.diff(q2m) / Ts])
    x = np.zeros(4)
    out = np.zeros(len(q2m))
    for k in range(len(q2m)):
        out[k] = x[0]
        x = Ad @ x + Bd @ np.array([dq2m[k], q2m[k]])
    return out


def fig_robot(out: Path, ssp: Path, spec) -> tuple[list[Path], str]:
    """Figs. 16-19 on the robot's normal trajectory (seed 0)."""
    from flexobs.batch.trajectory import trajectory_iref2
    from flexobs.ssp.parameters import get_params
    from flexobs.ssp.simulation import simulate_ssp

    plt = _plt()
    want = {
        "6L+do/nominal": ("6L+do", "nominal", "simulation"),
        "6K+do/nominal": ("6K+do", "nominal", "simulation"),
        "6K+do/identified": ("6K+do", "identified", "identified"),
        "6K+coulomb+do/identified": ("6K+coulomb+do", "identified", "identified"),
    }
    seed0 = min(x.inputs["seed"] for x in spec.runs)
    runs = {}
    for name, (v, d, p) in want.items():
        cand = [
            r
            for r in spec.runs
            if r.inputs["trajectory"] == "normal"
            and r.inputs["seed"] == seed0
            and r.inputs["design"] == d
            and r.inputs["preset"] == p
            and r.variant == v
        ]
        if cand:
            runs[name] = cand[0]
    if not runs:
        raise InputError("the robot spec has no normal-trajectory runs for Figs. 16-19")
    first = next(iter(runs.values()))
    iref2 = trajectory_iref2(first)
    res = {n: simulate_ssp(ssp, **r.simulate_kwargs(iref2)) for n, r in runs.items()}
    s0 = next(iter(res.values())).signals
    t, dq2 = s0["time"], s0["dq2"]
    vs = virtual_sensor(get_params(first.inputs["params"]), s0["q2m"])
    k0 = int(round(FIT_START / TS))
    pngs = []
    # Fig. 16: the whole trajectory
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(t[k0:], dq2[k0:], lw=1.2, label="dq2 (truth: the gyroscope)")
    ax.plot(t[k0:], vs[k0:], lw=1.0, label="virtual sensor (identified linear link model)")
    key16 = "6K+do/nominal" if "6K+do/nominal" in res else next(iter(res))
    r16 = res[key16]
    ax.plot(
        t[k0:], r16.signals["dq2_hat"][k0:], "--", lw=1.0, label=f"{key16} (fit {r16.fit:.2f} %)"
    )
    ax.set_title("Fig. 16: link-2 velocity, robot, normal trajectory")
    _time_axes(ax)
    pngs.append(_save(fig, out / "fig16_robot_normal.png"))
    w = _window(t, s0["dq2"], 0.6)
    for num, key, title in (
        (17, "6L+do/nominal", "6-state Luenberger + DO, simulation gains (nominal data)"),
        (18, "6K+do/nominal", "6-state Kalman + DO, simulation gains (nominal data)"),
    ):
        if key not in res:
            continue
        r = res[key]
        fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
        for ax, (ref, rname) in zip(
            axes, ((vs, "virtual sensor"), (dq2, "truth (gyroscope)")), strict=True
        ):
            ax.plot(t[w], ref[w], lw=1.3, label=rname)
            ax.plot(t[w], r.signals["dq2_hat"][w], "--", lw=1.2, label=f"{key} (fit {r.fit:.2f} %)")
            ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axes[0].set_ylabel("rad/s")
        fig.suptitle(f"Fig. {num}: {title}, at a motion reversal", fontsize=10)
        pngs.append(_save(fig, out / f"fig{num}_robot_{key.split('/')[0].replace('+', '_')}.png"))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t[w], dq2[w], lw=1.3, label="truth (gyroscope)")
    for key in ("6K+do/identified", "6K+coulomb+do/identified"):
        if key in res:
            r = res[key]
            ax.plot(t[w], r.signals["dq2_hat"][w], "--", lw=1.2, label=f"{key} (fit {r.fit:.2f} %)")
    ax.set_title("Fig. 19: 6-state Kalman, identified data (Table 9 G: more correction)")
    _time_axes(ax)
    pngs.append(_save(fig, out / "fig19_robot_6K_identified.png"))
    fit_vs = _fit(dq2[k0:], vs[k0:])
    note = (
        f"normal trajectory, seed {first.inputs['seed']}, {first.inputs['stop_time']:g} s: "
        f"virtual sensor fit {fit_vs:.2f} % against the truth (it has no link friction, so it "
        "rings where the robot is damped); "
        + ", ".join(f"{k} {r.fit:.2f} %" for k, r in res.items())
    )
    return pngs, note


def _fit(y: np.ndarray, yh: np.ndarray) -> float:
    from flexobs.model.metrics import fit_percent

    return fit_percent(y, yh)

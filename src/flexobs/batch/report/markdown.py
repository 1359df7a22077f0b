"""``flexobs report``: the shipped experiments, the paper's figures and tables, one Markdown file.

It builds the native C FMUs if needed, runs ``experiments/simulation.toml`` (Sec. 6, Table 7)
and ``experiments/robot.toml`` (Sec. 7, Tables 10-13) as sweeps (their results tables live in
the output folder, so a second report reuses them), makes the figures:

* Figs. 2, 3: current -> motor-speed frequency response of the 6- and 5-state models;
* Figs. 7, 8: friction -> estimation-error response |Pv| of the 5-state model, and of the 4-
  and 6-state models before and after the disturbance observer;
* Figs. 13, 14: the 5-state Luenberger reconstruction of dq2 without and with the Coulomb
  compensation;
* Fig. 15: the DO's friction estimate (6-state Luenberger inside) against the true friction;
* Figs. 16-19: link-velocity reconstructions on the robot's normal trajectory, at a motion
  reversal, against the truth ("gyroscope") and a virtual sensor (the identified linear link
  model driven by the measured motor motion, Sec. 7);

measures Table 1's computational burden (MACs and C ns per observer tick,
``flexobs.fmu.step_cost``; the same for the exported C library, ``flexobs.export.cost``),
runs the two-axis scenario beyond the paper (``two_axis``: the q0 design against the LPV
design while axis 3 sweeps, with its figure), and writes ``report.md`` with every table next
to the paper's numbers and the paper's qualitative findings checked on ours; a robot
statement that differs says why, with numbers (``diagnosis``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flexobs.batch.report.figures import (
    fig_coulomb,
    fig_do_friction,
    fig_frequency_response,
    fig_friction_error,
    fig_robot,
)
from flexobs.batch.report.findings import (
    Finding,
    cost_findings,
    findings_md,
    robot_findings,
    simulation_findings,
)
from flexobs.batch.report.tables import (
    TABLE7_ORDER,
    experiments_folder,
    robot_markdown,
    table1_markdown,
    table7_markdown,
)
from flexobs.errors import InputError
from flexobs.outputs import write_atomic

__all__ = ["ReportResult", "make_report"]


# --------------------------------------------------------------------------------- report


@dataclass
class ReportResult:
    markdown: Path
    figures: list[Path]
    outcomes: dict[str, Any]
    findings: dict[str, list[Finding]] = field(default_factory=dict)
    seconds: float = 0.0


def _export_costs(variants: Sequence[str], quick: bool) -> tuple[dict[str, Any], str, str]:
    """The exported C library's cost per variant for Table 1 (``flexobs.export.cost``, issue 29
    item 4), what its columns say without a C compiler, and the table note's sentence."""
    from flexobs.errors import FMUError
    from flexobs.export.cost import BENCH_SECONDS, export_step_costs
    from flexobs.export.runner import STRICT_FLAGS
    from flexobs.model.params import NOMINAL
    from flexobs.toolchain import find_compiler

    iterations = 100_000 if quick else 1_000_000
    try:
        cc = find_compiler()
    except FMUError:
        return {}, "no C compiler", "export-c columns: no C compiler found (set CC)."
    costs = export_step_costs(variants, NOMINAL, iterations, cc.path)
    if not costs:
        return {}, "not measured", "export-c columns: no variant to export."
    return (
        {c.variant: c for c in costs},
        "not measured",
        f"export-c columns: the generated library's NAME_step (`flexobs export-c`, double, "
        f"{cc.version.splitlines()[0]}, {' '.join(STRICT_FLAGS[:2])}), median and maximum of "
        f"{iterations} steps timed one by one over {BENCH_SECONDS:g} s of the default scenario, "
        f"cycled (each includes the clock's own {max(c.times.timer for c in costs):.0f} ns, the "
        "median of an empty timed interval; the maximum on a shared machine is its "
        "scheduler's preemption, not the code); its MAC as export counts it; benchmarks/"
        "export_c.py measures 10^6 steps and float32.",
    )


def make_report(
    out: str | os.PathLike[str] = "report",
    *,
    quick: bool = False,
    workers: int = 2,
    scheduler: str | None = None,
    build_dir: str | os.PathLike[str] = "build",
    build: bool = True,
    fresh: bool = False,
    progress: bool | None = None,
    experiments_dir: str | os.PathLike[str] | None = None,
    engine: str | None = None,
) -> ReportResult:
    """Run the experiments (resumable), make the figures, write ``out/report.md``.
    ``engine``: the master's tick loop of the sweeps (:func:`flexobs.batch.runner.run_sweep`;
    default native where a C compiler is found)."""
    from flexobs.batch.runner import cluster_client, resolve_ssp, run_sweep
    from flexobs.batch.spec import load_spec

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if build:
        from flexobs.ssp.product import build_all

        build_all(build_dir, pythonfmu=False)
    folder = Path(experiments_dir) if experiments_dir is not None else experiments_folder()
    specs = {}
    for name in ("simulation", "robot"):
        path = folder / f"{name}.toml"
        if not path.is_file():
            raise InputError(f"{path}: no such experiment spec")
        specs[name] = load_spec(path, quick=quick)
    suffix = "-quick" if quick else ""
    tables = {name: out / f"{name}{suffix}.parquet" for name in specs}
    for table in tables.values():
        if fresh and table.exists():
            table.unlink()
    outcomes = {}
    with contextlib.ExitStack() as stack:
        client = None
        if workers > 0 or scheduler is not None:  # one cluster for both sweeps
            client = stack.enter_context(cluster_client(workers, scheduler))
        for name, spec in specs.items():
            outcomes[name] = run_sweep(
                spec,
                tables[name],
                workers=workers,
                scheduler=scheduler,
                build_dir=build_dir,
                progress=progress,
                client=client,
                engine=engine,
            )
    ssp = resolve_ssp(specs["simulation"].ssp, build_dir)
    fig_dir = out / "figures"
    if fig_dir.exists():
        shutil.rmtree(fig_dir)
    fig_dir.mkdir()
    stop = float(specs["simulation"].runs[0].inputs["stop_time"])
    figures: list[tuple[Path, str, str]] = []
    png, note = fig_frequency_response(fig_dir)
    figures.append((png, "Figs. 2 and 3: current -> motor speed", note))
    png, note = fig_friction_error(fig_dir)
    figures.append((png, "Figs. 7 and 8: friction -> estimation error, before/after the DO", note))
    png, note = fig_coulomb(fig_dir, ssp, stop)
    figures.append((png, "Figs. 13 and 14: 5-state Luenberger without/with Coulomb", note))
    png, note = fig_do_friction(fig_dir, ssp, stop)
    figures.append((png, "Fig. 15: the DO's friction estimate", note))
    pngs, note = fig_robot(fig_dir, resolve_ssp(specs["robot"].ssp, build_dir), specs["robot"])
    for i, p in enumerate(pngs):
        title = "Figs. 16-19: robot, link velocity at a motion reversal" if i == 0 else ""
        figures.append((p, title, note if i == len(pngs) - 1 else ""))

    from flexobs.fmu.step_cost import observer_step_costs

    iterations, reps = (200_000, 3) if quick else (2_000_000, 7)
    load = os.getloadavg()[0]
    costs = observer_step_costs(
        [b + s for b in TABLE7_ORDER for s in ("", "+coulomb", "+do", "+coulomb+do")],
        iterations=iterations,
        reps=reps,
    )
    cost_note = (
        f"C step harness (flexobs.fmu.step_cost), designs on the nominal set, minimum of {reps} x "
        f"{iterations} ticks, load average {load:.1f} on {os.cpu_count()} cores at the start; "
        "MAC read off the C code (Coulomb: +1 and ~10 for fx_atan). The 5- and 7-state DO "
        "variants are infeasible and left out."
    )
    exported, missing, export_note = _export_costs([c.variant for c in costs], quick)
    cost_note += " " + export_note
    from flexobs.batch.report.two_axis import (
        coriolis_reason,
        fig_two_axis,
        ssp_traces,
        two_axis_findings,
        two_axis_markdown,
    )

    t_two = time.perf_counter()
    two_stop = 2.0 if quick else 4.0
    from flexobs.cosim.engines import default_engine

    two_engine = engine or default_engine()
    # the .ssp's own two-axis parameter sets and stored designs
    traces = ssp_traces(ssp, stop_time=two_stop, engine=two_engine)
    png, note = fig_two_axis(fig_dir, traces)
    figures.append((png, "Two axes moving: dq2 against the q0 and the LPV design", note))
    two_md = two_axis_markdown(
        traces,
        f"{two_stop:g} s per run, nominal parameters; axis 2 the multisine (seed s), axis 3 the "
        "seeded +-60 deg sweep (seed s); LPV tables on a 5-deg grid over +-70 deg, linear, "
        f"re-scheduled every 10 ms from q3m; {len(traces)} co-simulations of {ssp.name} "
        f"through our master, {two_engine} engine ({time.perf_counter() - t_two:.1f} s).",
    )
    sim_rows = outcomes["simulation"].rows
    rob_rows = outcomes["robot"].rows
    findings = {
        "simulation": simulation_findings(sim_rows),
        "robot": robot_findings(rob_rows, {r.key: r for r in specs["robot"].runs}),
        "cost": cost_findings(costs),
        "two-axis": two_axis_findings(traces, lambda v, s: coriolis_reason(v, s, two_stop)),
    }
    table1 = table1_markdown(costs, cost_note, exported, missing)
    md = _markdown(
        specs, outcomes, figures, findings, table1, two_md, out, quick, time.perf_counter() - t0
    )
    path = out / "report.md"
    write_atomic(path, md.encode())
    return ReportResult(
        path, [p for p, _, _ in figures], outcomes, findings, time.perf_counter() - t0
    )


def _markdown(
    specs,
    outcomes,
    figures,
    findings,
    table1: str,
    two_axis: str,
    out: Path,
    quick: bool,
    seconds: float,
) -> str:
    sim, rob = specs["simulation"], specs["robot"]
    so, ro = outcomes["simulation"], outcomes["robot"]
    s0 = sim.runs[0].inputs
    r0 = rob.runs[0].inputs
    lines = [
        "# flexobs report" + (" (quick)" if quick else ""),
        "",
        "Generated by `flexobs report"
        + (" --quick" if quick else "")
        + "`. Every run is one SSP co-simulation of the native C FMUs through our master; "
        "the numbers are ours (an illustrative plant, not Comau's robot) next to the paper's.",
        "",
        f"- simulation: {len(so.rows)} runs ({s0['stop_time']:g} s each, seeds "
        f"{sorted({r.inputs['seed'] for r in sim.runs})}), {so.executed} run now, {so.skipped} "
        f"reused from `{so.results.name}`, {so.wall_seconds:.1f} s",
        f"- robot: {len(ro.rows)} runs ({r0['stop_time']:g} s each, seeds "
        f"{sorted({r.inputs['seed'] for r in rob.runs})}), {ro.executed} run now, {ro.skipped} "
        f"reused from `{ro.results.name}`, {ro.wall_seconds:.1f} s",
        f"- workers: {so.scheduler or so.workers}; report total {seconds:.1f} s",
        "",
        "## Simulation (paper Sec. 6): Table 7",
        "",
        sim.title,
        "",
        table7_markdown(so.rows),
        "",
        "Paper's findings, checked:",
        "",
        findings_md(findings["simulation"]),
        "",
        "## Robot (paper Sec. 7): Tables 10-13",
        "",
        rob.title + ". Plant: the identified set with Stribeck + viscous + Coulomb motor "
        "friction, link Coulomb friction, gravity, 18-bit encoder with noise; the observers "
        "predict gravity with the model identified by Sec. 5.3 on this robot. Trajectories: a "
        "PD position loop with gravity feed-forward (see experiments/robot.toml for why).",
        "",
    ]
    for traj, (tk, tl) in (("normal", ("10", "11")), ("exciting", ("12", "13"))):
        lines += [
            f"### Table {tk} analogue (Kalman), {traj} trajectory",
            "",
            robot_markdown(ro.rows, traj, "K"),
            "",
            f"### Table {tl} analogue (Luenberger), {traj} trajectory",
            "",
            robot_markdown(ro.rows, traj, "L"),
            "",
        ]
    lines += [
        "Paper's statements, checked:",
        "",
        findings_md(findings["robot"]),
        "",
        "## Table 1: computational burden of one observer tick",
        "",
        table1,
        "",
        "Paper's labels, checked:",
        "",
        findings_md(findings["cost"]),
        "",
        "## Beyond the paper: both axes moving (its future work 1)",
        "",
        "The paper brakes axis 3. Here it sweeps while axis 2 gets the multisine; the observer "
        "designed at q0 is compared with the LPV observer whose matrices and gain switch every "
        "10 ms to those designed for the measured q3 (the fixed + q3m column: the q0 design "
        "with the 6-state model's link-3 spring anchored at the measured motor 3).",
        "",
        two_axis,
        "",
        "Expected results, checked:",
        "",
        findings_md(findings["two-axis"]),
        "",
        "## Figures",
        "",
    ]
    for png, title, note in figures:
        rel = png.relative_to(out)
        if title:
            lines += [f"### {title}", ""]
        lines += [f"![{png.stem}]({rel.as_posix()})", ""]
        if note:
            lines += [note, ""]
    failed = [r for r in (*so.rows, *ro.rows) if r["status"] != "ok"]
    lines += [
        "## Failed runs",
        "",
        f"{len(failed)} runs did not complete" + (":" if failed else "."),
        "",
    ]
    reasons: dict[str, list[str]] = {}
    for r in failed:
        reasons.setdefault((r["error"] or "").split(" (")[0], []).append(r["variant"])
    for msg, vs in reasons.items():
        lines.append(f"- {len(vs)} x `{msg}` ({', '.join(sorted(set(vs)))})")
    return "\n".join(lines) + "\n"

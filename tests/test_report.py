"""flexobs.batch.report: the quick report end to end, the findings on the simulation sweep."""

from __future__ import annotations

import pytest

from flexobs.batch.report import make_report, simulation_findings, summarise, table7_markdown
from flexobs.batch.report.figures import fig_frequency_response
from flexobs.batch.report.tables import Cell, paper_robot_variant


@pytest.fixture(scope="module")
def quick_report(ssps, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return make_report(out, quick=True, build=False, build_dir=ssps["fmi3"].parent, workers=2)


def test_quick_report_reproduces_the_simulation_findings(quick_report):
    found = {f.name: f for f in quick_report.findings["simulation"]}
    for name in (
        "Coulomb compensation improves every observer by more than the spread over seeds "
        "(sample std), and on every seed",
        "the 6-state observers are best (coulomb)",
        "the 5- and 7-state disturbance observers are refused",
        "every other run completed",
    ):
        assert found[name].passed, found[name].detail
    rows = quick_report.outcomes["simulation"].rows
    assert len(rows) == 72 and len({r["seed"] for r in rows}) == 3
    refused = {r["variant"] for r in rows if r["status"] == "failed"}
    assert refused == {f"{b}+{c}" for b in ("5L", "5K", "7K") for c in ("do", "coulomb+do")}


def test_quick_report_writes_figures_and_tables(quick_report):
    md = quick_report.markdown.read_text()
    assert quick_report.markdown.name == "report.md"
    for heading in ("Table 7", "Table 10 analogue", "Table 13 analogue", "Figs. 7 and 8"):
        assert heading in md
    assert "| 6K | " in md and "refused" in md and "85.64" in md  # ours beside the paper's
    assert len(quick_report.figures) == 9
    for png in quick_report.figures:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
        assert f"]({png.relative_to(quick_report.markdown.parent).as_posix()})" in md
    robot = quick_report.outcomes["robot"].rows
    assert all(r["status"] == "ok" for r in robot) and len(robot) == 72
    # Table 1 (issue 17): measured per feasible variant, the paper's labels checked
    assert "## Table 1" in md and "| 4-state | Low | 4L |" in md
    assert all(f.passed for f in quick_report.findings["cost"])
    # issue 29 item 4: the exported C library beside the FMU model code, 10^5 steps in --quick
    table1 = md.split("## Table 1:")[1].split("\n## ")[0]
    rows = [r.split(" | ") for r in table1.splitlines() if r.startswith("| ") and "-state" in r]
    assert len(rows) == 18  # 6 x 4 variants less the six infeasible 5/7-state DO ones
    for r in rows:
        assert len(r) == 10, r
        assert r[7] == r[4].rsplit("= ", 1)[1]  # export's MAC count = the FMU model code's
        median, mx = (float(x) for x in r[8].split(" / "))
        share = float(r[9].removesuffix(" % |"))
        assert 0 < median <= mx and share == pytest.approx(100 * mx * 1e-9 / 400e-6, abs=6e-4)
    assert "median and maximum of 100000 steps timed one by one" in table1
    # beyond the paper (issue 18): the two-axis table per variant and seed, its statements
    assert "## Beyond the paper: both axes moving" in md
    for v in ("4L+coulomb", "6L+coulomb", "6K+coulomb"):
        assert all(f"| {v} | {s} |" in md for s in (0, 1, 2))
    two = quick_report.findings["two-axis"]
    assert len(two) == 3 and two[0].passed  # the q0 design degrades away from q0
    # the LPV design holds within a point, or the report says why with the predictor's number
    assert two[1].passed or "fed as tau_pred from the true motion" in two[1].detail
    assert two[2].passed  # the q0 DO needs no schedule
    # every robot row the paper reports is computed (ours: with Eq. (27) at the encoder's
    # velocity) and fits >= 80 % (issue 17), and beats the row as labelled, which has no
    # friction model or leaves it to the DO alone
    columns = (("nominal", "simulation"), ("identified", "identified"))
    fits = {(r["variant"], r["design"], r["trajectory"]): r["fit"] for r in robot}
    paper = [
        r
        for r in robot
        if (r["design"], r["preset"]) in columns and r["variant"].count("coulomb-enc")
    ]
    assert len(paper) == 24 and min(r["fit"] for r in paper) >= 80.0
    ev = next(f for f in quick_report.findings["robot"] if f.name.startswith("every row"))
    assert ev.passed and f"24 of 24 runs; lowest {min(r['fit'] for r in paper):.1f} %" in ev.detail
    for label in ("7K", "6L+do"):
        for design in ("nominal", "identified"):
            bare = fits[(label, design, "exciting")]
            assert fits[(paper_robot_variant(label), design, "exciting")] > bare + 5
    md_rows = [line for line in md.splitlines() if "| **7K+coulomb-enc** |" in line]
    assert len(md_rows) == 2  # bold in Table 10 and 12: the row checked against the paper's


def test_findings_fail_when_compensation_is_within_the_spread():
    def row(base, comp, seed, fit):
        return {
            "observer": base,
            "compensation": comp,
            "variant": base if comp == "none" else f"{base}+{comp}",
            "seed": seed,
            "status": "ok",
            "fit": fit,
            "error": None,
            "error_type": None,
        }

    rows = []
    for base in ("4L", "6L", "6K", "5L", "5K", "7K"):
        good = 99.0 if base.startswith("6") else 90.0
        rows += [row(base, "none", s, 80.0 + s) for s in range(3)]
        rows += [row(base, "coulomb", s, good + s) for s in range(3)]
    assert simulation_findings(rows)[0].passed
    rows = [r if r["variant"] != "4L+coulomb" else {**r, "fit": 81.0 + r["seed"]} for r in rows]
    f = simulation_findings(rows)[0]
    assert not f.passed and "4L 81.00 -> 82.00" in f.detail
    cells = summarise(rows, ("observer", "compensation"))
    assert cells[("6L", "coulomb")] == Cell((99.0, 100.0, 101.0))
    assert "| 4L | 81.000 ± 1.000 | 82.000 ± 1.000 |" in table7_markdown(rows)


def test_frequency_response_names_the_design_resonances(tmp_path):
    png, note = fig_frequency_response(tmp_path)
    assert png.is_file()
    assert "zeros at 17.8, 29.9 Hz, poles at 22, 40.6 Hz" in note


def test_cost_findings_and_table1():
    from flexobs.batch.report.findings import cost_findings
    from flexobs.batch.report.tables import table1_markdown
    from flexobs.fmu.step_cost import StepCost

    costs = [
        StepCost("4L", 4, 0, 40, 0, 30.0, 0.0),
        StepCost("5L", 5, 0, 55, 0, 35.0, 0.0),
        StepCost("6L", 6, 0, 72, 0, 38.0, 0.0),
        StepCost("6L+do", 6, 7, 72, 63, 40.0, 55.0),
    ]
    found = cost_findings(costs)
    assert [f.passed for f in found] == [True, True]
    assert "5L 55 MAC" in found[0].detail and "6L 72 MAC" in found[0].detail
    md = table1_markdown(costs)
    assert "| 6-state | Higher" in md and "72 + 63 = 135" in md and "0.024 %" in md
    assert md.count("| not measured | not measured | not measured |") == 4
    from flexobs.export.cost import ExportCost
    from flexobs.export.runner import StepTimes

    exported = {
        "6L+do": ExportCost("6L+do", "double", 135.0, 1000, StepTimes(50, 4000, 20, 34, 80))
    }
    md = table1_markdown(costs, "", exported, "no C compiler")
    assert (
        "| 6L+do | 7 | 72 + 63 = 135 | 40 + 55 = 95 | 0.024 % | 135 | 50 / 4000 | 1.000 % |" in md
    )
    assert md.count("| no C compiler | no C compiler | no C compiler |") == 3
    slow = [*costs[:2], StepCost("6L", 6, 0, 50, 0, 5e6, 0.0)]
    assert [f.passed for f in cost_findings(slow)] == [False, False]


def test_table1_export_columns_without_a_c_compiler(monkeypatch):
    from flexobs.batch.report.markdown import _export_costs
    from flexobs.errors import FMUError

    def no_compiler():
        raise FMUError("no C compiler found (gcc or cc or clang): install one or set CC")

    monkeypatch.setattr("flexobs.toolchain.find_compiler", no_compiler)
    exported, missing, note = _export_costs(["4L", "6K+coulomb+do"], quick=True)
    assert exported == {} and missing == "no C compiler" and "no C compiler found" in note


def test_robot_finding_every_paper_row_above_80():
    from flexobs.batch.report.findings import robot_findings

    def row(variant, design, preset, fit, traj="normal"):
        return {
            "key": f"{variant}{design}{preset}{traj}",
            "variant": variant,
            "design": design,
            "preset": preset,
            "trajectory": traj,
            "seed": 0,
            "status": "ok",
            "fit": fit,
            "error": None,
        }

    ours = "6K+coulomb-enc+do"  # the paper's 6K+do row (tables.paper_robot_variant)
    rows = [
        row(ours, "nominal", "simulation", 97.9),
        row(ours, "identified", "identified", 88.9),
    ]
    rows.append(row(ours, "identified", "simulation", 12.0))  # not a column of the paper's
    rows.append(row("6K+do", "identified", "identified", 12.0))  # as labelled: not checked
    f = {x.name.split(" (")[0]: x for x in robot_findings(rows)}
    assert f["every row the paper reports is computed and fits >= 80 %"].passed
    rows[1]["fit"] = 79.0
    f = {x.name.split(" (")[0]: x for x in robot_findings(rows)}
    ev = f["every row the paper reports is computed and fits >= 80 %"]
    assert not ev.passed and f"{ours} identified data, normal, seed 0: 79.0 %" in ev.detail


def test_reason_sentence_names_the_motor_friction_and_its_handling():
    from flexobs.batch.report.diagnosis import Reason

    plain = Reason("the Stribeck bump", 78.6, 80.4).sentence("7K x")
    assert plain == "7K x: the Stribeck bump is in no observer model; without it the fit is " + (
        "80.4 % instead of 78.6 %"
    )
    r = Reason("the motor's nonlinear friction", 76.2, 98.3, "it has none", ("the bump", 78.1))
    assert r.sentence("7K y") == (
        "7K y: the motor's nonlinear friction is not in this observer's model (it has none); "
        "without it the fit is 98.3 % instead of 76.2 % (without the bump alone 78.1 %)"
    )


@pytest.fixture(scope="module")
def robot_quick_runs():
    from flexobs.batch.report import experiments_folder
    from flexobs.batch.spec import load_spec

    spec = load_spec(experiments_folder() / "robot.toml", quick=True)
    columns = (("nominal", "simulation"), ("identified", "identified"))  # the paper's two
    paper = [r for r in spec.runs if (r.inputs["design"], r.inputs["preset"]) in columns]
    return {(r.variant, r.inputs["design"], r.inputs["trajectory"]): r for r in paper}


def test_unmodelled_reason_removes_the_motor_friction_as_a_whole(robot_quick_runs):
    """Issue 17 item 2: the 7K row on the exciting trajectory is below 80 % because it has no
    model of the motor's Coulomb + Stribeck friction; removing both from the robot (beta_c22 is
    a physical parameter, beta_s22 a plant option) raises it far more than either effect of
    the old list, and Eq. (27)'s compensation, measured, does not recover it."""
    from dataclasses import replace

    from flexobs.batch.report.diagnosis import row_fit, unmodelled_reason

    run = robot_quick_runs[("7K", "identified", "exciting")]
    run = replace(run, inputs={**run.inputs, "stop_time": 0.8})  # 0.6 s of fit: a CI budget
    reason = unmodelled_reason(run)
    assert reason.what.startswith("the motor's nonlinear friction (Coulomb beta_c22 = 0.37 N m")
    assert reason.fit == row_fit(run) and reason.fit_without > reason.fit + 10
    assert reason.also is not None and reason.fit < reason.also[1] < reason.fit_without
    assert "with Eq. (27)'s Coulomb compensation the fit is" in reason.handling
    assert "its linearisation at rest being unstable (|eig| 1.0" in reason.handling
    comp = row_fit(run, variant="7K+coulomb")
    assert f"{comp:.1f} %" in reason.handling and comp < reason.fit_without - 10
    # the physical change reaches the plant: without beta_c22 the fit differs from the bump's
    assert row_fit(run, {"beta_s22": 0.0}) != reason.fit_without


def test_friction_handling_of_a_do_row_names_its_bandwidth_and_the_refused_choice(
    robot_quick_runs,
):
    from dataclasses import replace

    from flexobs.batch.report.diagnosis import friction_handling, row_fit

    run = robot_quick_runs[("6L+do", "identified", "exciting")]
    run = replace(run, inputs={**run.inputs, "stop_time": 0.8})
    text = friction_handling(run)
    assert text.startswith("its DO, m=3 at 10 Hz (noise gain 1.00)")
    assert "m=1 at 10 Hz is refused with noise gain 94" in text
    assert text.endswith(f"; without a DO the fit is {row_fit(run, variant='6L'):.1f} %")


def test_design_contrast_of_a_model_that_integrates_the_disturbance(robot_quick_runs):
    """5K's tau_ext state absorbs a constant motor-side disturbance in both columns, so their
    DC sensitivities are rounding (~1e-16): the contrast then names the slowest poles."""
    from flexobs.batch.report.diagnosis import (
        _design,
        design_contrast,
        motor_sensitivity,
        slowest_pole_hz,
    )

    pair = [robot_quick_runs[("5K+coulomb-enc", d, "exciting")] for d in ("nominal", "identified")]
    assert all(abs(motor_sensitivity(_design(r))) < 1e-12 for r in pair)
    fa, fb = (slowest_pole_hz(_design(r)) for r in pair)
    assert design_contrast(*pair) == (
        "both designs reject a constant motor-side disturbance (a model state integrates it); "
        f"their slowest observer pole {fa:.3g} -> {fb:.3g} Hz"
    )
    assert 0 < fa and 0 < fb

"""The SSP system through our master equals the numpy reference (issue: SSP and master).

FMI 3 (clocked) and FMI 2 SSPs for every variant and both parameter sets, the pythonfmu SSP for
a sample (one run per process: see flexobs.fmu.pythonfmu.slaves); fmpy's simulate_ssp is shown to
differ (Jacobi); bad input gives one line and exit status 2 from the CLI.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flexobs.cosim import Master
from flexobs.design import design_observer
from flexobs.reference import Excitation, Plant, run_observer, run_plant
from flexobs.ssp.parameters import get_params
from flexobs.ssp.simulation import SIGNALS, variant_parameters
from flexobs.ssp.system import variant_names

HERE = Path(__file__).parent
STOP = 1.0
K = int(round(STOP / 4e-4))


@pytest.fixture(scope="module")
def plants():
    iref2 = Excitation().current(np.arange(K))
    return {
        name: run_plant(Plant(get_params(name), encoder_bits=0), iref2)
        for name in ("nominal", "identified")
    }


def reference(plants, variant, params):
    pr = plants[params]
    preset = "identified" if params == "identified" else "simulation"
    d = design_observer(variant, get_params(params), preset=preset)
    r = run_observer(d, pr.Iref2, pr.q2m)
    return {
        "Iref2": pr.Iref2,
        "q2m": pr.q2m,
        "dq2": pr.dq2,
        "dq2m": pr.dq2m,
        "tau_f": pr.tau_f,
        "dq2_hat": r.dq2_hat,
        "q2m_hat": r.q2m_hat,
        "e": r.e,
        "d_hat": r.d_hat,
    }


def run_master(ssp, variant, params, encoder_bits=0, stop=STOP):
    extra = {"Plant": [f"resources/{params}.ssv", {"encoder_bits": encoder_bits}]}
    extra.update(variant_parameters(variant, set(), params))
    with Master(ssp, extra_parameters=extra, record=list(SIGNALS.values()), progress=False) as m:
        out = m.run(stop)
    return {col: out[ep] for col, ep in SIGNALS.items()}


@pytest.mark.parametrize("flavour", ["fmi3", "fmi2"])
@pytest.mark.parametrize("params", ["nominal", "identified"])
@pytest.mark.parametrize("variant", variant_names())
def test_master_equals_reference(ssps, plants, flavour, params, variant):
    got = run_master(ssps[flavour], variant, params)
    ref = reference(plants, variant, params)
    for col in SIGNALS:
        # acceptance: 1e-12 relative; the implementations share their arithmetic, so: exact
        assert np.array_equal(got[col], ref[col]), (col, np.abs(got[col] - ref[col]).max())


@pytest.mark.parametrize(
    "variant,params", [("4L+do", "nominal"), ("6K+coulomb", "identified"), ("7K", "nominal")]
)
def test_pythonfmu_ssp_equals_reference(ssps, plants, variant, params):
    r = subprocess.run(
        [
            sys.executable,
            str(HERE / "ssp_case.py"),
            str(ssps["pythonfmu"]),
            variant,
            params,
            str(0.4),
        ],
        capture_output=True,
        text=True,
        cwd=HERE,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    ref = reference(plants, variant, params)
    n = int(round(0.4 / 4e-4))
    for col, ep in SIGNALS.items():
        assert np.array_equal(np.array(out[ep]), ref[col][:n]), col


def test_encoder_counts_agree_with_quantisation(ssps):
    q = 2 * np.pi / 2**20
    got = run_master(ssps["fmi3"], "6L+coulomb", "nominal", encoder_bits=20)
    pr = run_plant(
        Plant(get_params("nominal"), encoder_bits=20), Excitation().current(np.arange(K))
    )
    flips = np.count_nonzero(np.round(got["q2m"] / q) != np.round(pr.q2m / q))
    assert flips == 0  # bit-identical arithmetic: not even an isolated count differs


def test_fmpys_simulate_ssp_is_jacobi_and_differs(ssps):
    """fmpy's simulate_ssp is no substitute for our master, measurably:

    * its time stamps are shifted: the row at t_k holds the outputs after the step, i.e. at
      t_k+1 (the Excitation, which has no inputs, shows it exactly);
    * it is Jacobi: every FMU steps with inputs from the previous exchange, so each connection
      adds one step of delay (here Iref2 reaches the plant one tick late), and the observer
      and its DO see stale values; the plant trajectory and the estimate differ.
    (It also ignores parameter bindings, so only the FMUs' start values can be compared.)
    """
    from fmpy.ssp.simulation import simulate_ssp

    ours = run_master(ssps["fmi2"], "6L+coulomb+do", "nominal", encoder_bits=20, stop=0.4)
    theirs = simulate_ssp(str(ssps["fmi2"]), stop_time=0.4, step_size=4e-4)
    n = len(theirs)
    assert np.array_equal(theirs["Excitation.Iref2"][: n - 1], ours["Iref2"][1:n])
    q_ours, q_theirs = ours["q2m"][1:n], theirs["Plant.q2m"][: n - 1]
    rel_q = np.abs(q_theirs - q_ours).max() / np.ptp(q_ours)
    v_ours, v_theirs = ours["dq2_hat"][1:n], theirs["Observer.dq2_hat"][: n - 1]
    rel_v = np.abs(v_theirs - v_ours).max() / np.ptp(v_ours)
    print(
        f"fmpy simulate_ssp vs our master (0.4 s, time stamps aligned): Plant.q2m differs by "
        f"{rel_q:.3g}, Observer.dq2_hat by {rel_v:.3g} of their ranges"
    )
    assert rel_q > 1e-3 and rel_v > 1e-2


# ------------------------------------------------------------------------------- bad input


def cli(*args):
    r = subprocess.run(
        [sys.executable, "-m", "flexobs.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return r.returncode, r.stderr.strip().splitlines()


def _edit_ssp(src: Path, dst: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            data = edit(item.filename, data)
            if data is not None:
                zout.writestr(item, data)
    return dst


def test_cli_simulate_runs_and_writes(ssps, tmp_path):
    code, err = cli(
        "simulate",
        ssps["fmi2"],
        "--variant",
        "4L+coulomb",
        "--stop-time",
        "0.4",
        "--out",
        tmp_path / "r.csv",
        "--plot",
        tmp_path / "r.png",
    )
    assert code == 0, err
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert header[:1] == ["time"] and {
        "Iref2",
        "q2m",
        "dq2",
        "dq2_hat",
        "tau_f",
        "d_hat",
        "e",
    } <= set(header)
    assert (tmp_path / "r.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "case",
    ["malformed", "missing_fmu", "unknown_param", "stop_time", "loop", "csv_missing", "csv_text"],
)
def test_cli_bad_input_exits_2_with_one_line(ssps, tmp_path, case):
    ssp = ssps["fmi2"]
    args = ["--stop-time", "0.04"]
    if case == "malformed":
        ssp = _edit_ssp(
            ssp,
            tmp_path / "x.ssp",
            lambda n, d: (
                d.replace(b"<ssd:Elements>", b"<ssd:Elementz>", 1)
                if n == "SystemStructure.ssd"
                else d
            ),
        )
        needle = "SystemStructure.ssd"
    elif case == "missing_fmu":
        ssp = _edit_ssp(
            ssp, tmp_path / "x.ssp", lambda n, d: None if n == "resources/Plant.fmu" else d
        )
        needle = "Plant"
    elif case == "unknown_param":
        bad = tmp_path / "bad.ssv"
        text = (Path(__file__).parents[1] / "ssp" / "nominal.ssv").read_text()
        bad.write_text(text.replace('name="K22"', 'name="K222"'))
        args += ["--params", bad]
        needle = "K222"
    elif case == "stop_time":
        args = ["--stop-time", "0.0401"]
        needle = "multiple"
    elif case == "loop":
        # e depends on q2m at the same tick: feeding e back into q2m is a true loop
        plant_q2m = (
            b'<ssd:Connection startElement="Plant" startConnector="q2m" '
            b'endElement="Observer" endConnector="q2m"/>'
        )
        loop = (
            b'<ssd:Connection startElement="Observer" startConnector="e" '
            b'endElement="Observer" endConnector="q2m"/>'
        )

        def edit(n, d):
            if n != "SystemStructure.ssd":
                return d
            d = d.replace(plant_q2m, b"", 1)
            return d.replace(b"</ssd:Connections>", loop + b"</ssd:Connections>", 1)

        ssp = _edit_ssp(ssp, tmp_path / "x.ssp", edit)
        needle = "loop"
    else:
        log = tmp_path / "log.csv"
        if case == "csv_missing":
            log.write_text("time,current\n0,1\n0.0004,2\n")
            needle = "Iref2"
        else:
            log.write_text("time,Iref2\n0,1\n0.0004,abc\n")
            needle = "abc"
        args += ["--input", log]
    code, err = cli("simulate", ssp, *args)
    assert code == 2, err
    assert len(err) == 1 and "Traceback" not in err[0] and needle in err[0], err


def test_cli_clocks_that_disagree(ssps, built_fmus, tmp_path):
    """An Excitation FMU clocked at 0.8 ms among 0.4 ms FMUs is refused."""
    from flexobs.fmu.build import build_fmus, fmus_root

    src = tmp_path / "excitation"
    shutil.copytree(fmus_root() / "excitation", src)
    toml = (
        (src / "description.toml")
        .read_text()
        .replace("sample_time = 0.0004", "sample_time = 0.0008")
    )
    (src / "description.toml").write_text(toml)
    slow = build_fmus(tmp_path / "b", [src], fmi_versions=(3,))["Excitation"][3]
    ssp = _edit_ssp(
        ssps["fmi3"],
        tmp_path / "x.ssp",
        lambda n, d: slow.read_bytes() if n == "resources/Excitation.fmu" else d,
    )
    code, err = cli("simulate", ssp, "--stop-time", "0.04")
    assert code == 2 and len(err) == 1 and "clock" in err[0].lower(), err

"""flexobs.batch: specs, run keys, dask fan-out, exactness, resume, failures."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import numpy as np
import pytest

from flexobs.batch.runner import ResultsTable, resolve_ssp, run_sweep
from flexobs.batch.spec import load_spec, parse_spec
from flexobs.batch.trajectory import make_trajectory
from flexobs.errors import InputError, SSPError
from flexobs.model.params import NOMINAL
from flexobs.ssp.simulation import simulate_ssp

STOP = 1.0  # simulated seconds per run (CI: <= 2 s per case)


def small_spec(ssp: str) -> dict:
    """8 runs: 4 configurations x 2 seeds; 5L+do is an infeasible design."""
    return {
        "experiment": {"name": "small", "ssp": ssp},
        "defaults": {"stop_time": STOP},
        "grid": {"seed": [0, 1]},
        "cases": [
            {"variant": "4L"},
            {"variant": "6L+coulomb", "friction_scale": 1.5},
            {"variant": "6L", "poles_hz": [60.0, 90.0, 120.0]},
            {"variant": "5L+do"},
        ],
    }


def direct(ssp, variant: str, seed: int, **kw):
    return simulate_ssp(ssp, variant=variant, seed=seed, stop_time=STOP, progress=False, **kw)


def test_small_sweep_equals_direct_runs_resumes_and_records_failures(ssps, tmp_path):
    ssp = ssps["fmi3"]
    spec = parse_spec(small_spec(str(ssp)))
    assert len(spec.runs) == 8
    out = tmp_path / "results.parquet"
    first = run_sweep(spec, out, workers=2)
    assert first.executed == 8 and first.skipped == 0 and first.workers == 2
    rows = {(r["variant"], r["seed"]): r for r in first.rows}
    scaled = {"beta_c22": 1.5 * NOMINAL.beta_c22, "beta_m22": 1.5 * NOMINAL.beta_m22}
    for seed in (0, 1):
        expect = {
            "4L": direct(ssp, "4L", seed).fit,
            "6L+coulomb": direct(ssp, "6L+coulomb", seed, plant_overrides=scaled).fit,
            "6L": direct(ssp, "6L", seed, design_options={"poles_hz": [60.0, 90.0, 120.0]}).fit,
        }
        for variant, fit in expect.items():
            row = rows[(variant, seed)]
            assert row["status"] == "ok", row["error"]
            assert row["fit"] == fit  # exactly: the same co-simulation in a worker process
            assert row["err_rms"] > 0 and row["wall_s"] > 0 and row["us_per_tick"] > 0
        bad = rows[("5L+do", seed)]
        assert bad["status"] == "failed" and bad["fit"] is None
        assert bad["error_type"] == "DesignError" and "infeasible" in bad["error"]
    # the seeds differ, so do the fits; the workers were separate processes
    assert rows[("4L", 0)]["fit"] != rows[("4L", 1)]["fit"]
    assert len({r["worker"] for r in first.rows}) >= 1
    # rerun: everything is in the table, nothing runs (not even a cluster)
    again = run_sweep(parse_spec(small_spec(str(ssp))), out, workers=2)
    assert again.executed == 0 and again.skipped == 8
    assert [r["fit"] for r in again.rows] == [r["fit"] for r in first.rows]
    table = ResultsTable(out)
    assert len(table.rows) == 8
    assert {r["status"] for r in table.rows.values()} == {"ok", "failed"}


def test_native_engine_sweep_equals_the_python_loop(ssps, tmp_path):
    """--engine native: the compiled tick loop in the dask workers, the same rows to the bit."""
    data = {
        "experiment": {"name": "engines", "ssp": str(ssps["fmi3"])},
        "defaults": {"stop_time": STOP},
        "cases": [{"variant": "6L+coulomb+do"}, {"variant": "4L", "seed": 3}],
    }
    from flexobs.cosim.engines import default_engine

    py = run_sweep(parse_spec(data), tmp_path / "py.parquet", workers=0, engine="python")
    # the default where a C compiler is found (this suite builds the FMUs with one)
    assert default_engine() == "native"
    nat = run_sweep(parse_spec(data), tmp_path / "native.parquet", workers=2)
    assert nat.workers == 2
    for a, b in zip(py.rows, nat.rows, strict=True):
        assert a["status"] == b["status"] == "ok", (a["error"], b["error"])
        assert (a["key"], a["fit"], a["err_rms"]) == (b["key"], b["fit"], b["err_rms"])
        assert (a["engine"], b["engine"]) == ("python", "native")
    assert ResultsTable(tmp_path / "native.parquet").rows[nat.rows[0]["key"]]["engine"] == "native"
    with pytest.raises(InputError, match="engine"):
        run_sweep(parse_spec(data), tmp_path / "x.parquet", workers=0, engine="fast")


def test_resume_runs_only_what_is_missing_and_retry_failed(ssps, tmp_path):
    data = small_spec(str(ssps["fmi2"]))
    data["grid"] = {"seed": [3]}
    data["cases"] = data["cases"][::3]  # 4L and 5L+do
    spec = parse_spec(data)
    out = tmp_path / "r.parquet"
    part = parse_spec({**data, "cases": data["cases"][:1]})
    assert run_sweep(part, out, workers=0).executed == 1
    o = run_sweep(spec, out, workers=0)
    assert (o.executed, o.skipped) == (1, 1)
    assert run_sweep(spec, out, workers=0).executed == 0
    o = run_sweep(spec, out, workers=0, retry_failed=True)
    assert o.executed == 1 and o.failed[0]["variant"] == "5L+do"
    # FMI 2 flavour, in-process: the same fit as a direct run
    assert o.rows[0]["fit"] == direct(ssps["fmi2"], "4L", 3).fit
    # another .ssp is another run (its own key): both flavours' rows live in one table
    o3 = run_sweep(spec, out, workers=0, ssp=ssps["fmi3"])
    assert o3.executed == 2 and o3.rows[0]["fit"] == direct(ssps["fmi3"], "4L", 3).fit
    assert len(ResultsTable(out).rows) == 4


def test_kalman_g_by_name_and_trajectory_replay(ssps, tmp_path):
    from flexobs.design.kalman import kalman_g

    G = (2.0 * kalman_g(6, NOMINAL.Ntr2)).tolist()
    data = {
        "experiment": {"name": "kg", "ssp": str(ssps["fmi3"])},
        "defaults": {"stop_time": STOP, "variant": "6K"},
        "matrices": {"G2": {"rows": G}},
        "grid": {"kalman_g": ["G2"]},
    }
    spec = parse_spec(data)
    o = run_sweep(spec, tmp_path / "kg.parquet", workers=0)
    expect = direct(ssps["fmi3"], "6K", 0, design_options={"kalman_G": np.array(G)})
    assert o.rows[0]["fit"] == expect.fit
    assert o.rows[0]["kalman_g"] == "G2"
    # the key follows the matrix, not its name
    data2 = {**data, "matrices": {"other": {"rows": G}}, "grid": {"kalman_g": ["other"]}}
    assert parse_spec(data2).runs[0].key == spec.runs[0].key


def test_position_loop_trajectory_is_reproduced_by_the_replayed_cosimulation(ssps):
    data = {
        "experiment": {"name": "t", "ssp": str(ssps["fmi3"])},
        "defaults": {
            "variant": "6L",
            "params": "identified",
            "stop_time": STOP,
            "trajectory": "move",
            "plant": {"g_sin22": 25.0, "g_cos22": 5.0, "beta_lc22": 4.0, "beta_s22": 0.1},
        },
        "trajectories": {
            "move": {"speeds": [0.4], "accel": 4.0, "hold": 0.2, "dwell": 0.1, "dither_rms": 0.5}
        },
    }
    run = parse_spec(data).runs[0]
    po = run.plant_overrides()
    log = make_trajectory(run.trajectory_def, run.plant_params(), po, 0, STOP)
    r = simulate_ssp(ssps["fmi3"], **run.simulate_kwargs(log["Iref2"]))
    # the closed-loop motion (reference plant) is what the co-simulated plant does
    assert np.max(np.abs(log["dq2"])) > 0.3  # it moved
    assert np.max(np.abs(r.signals["dq2"] - log["dq2"])) < 1e-9
    # the loop tracks its reference with gravity on (the feed-forward + PD hold the arm)
    assert np.max(np.abs(log["q2m"] / 120.0 - log["q2_ref"])) < 0.02


def test_spec_errors_and_keys(tmp_path, ssps):
    base = {"experiment": {"name": "x"}, "defaults": {"variant": "6L"}}
    with pytest.raises(InputError, match="did you mean 'stop_time'"):
        parse_spec({**base, "grid": {"stop_tme": [1.0]}})
    with pytest.raises(InputError, match="not in \\[matrices\\]"):
        parse_spec({**base, "grid": {"kalman_g": ["nope"]}})
    with pytest.raises(InputError, match="trajectory 'walk' is not defined"):
        parse_spec({**base, "defaults": {"variant": "6L", "trajectory": "walk"}})
    with pytest.raises(InputError, match="needs a variant"):
        parse_spec({"grid": {"seed": [0]}})
    with pytest.raises(InputError, match="plant: unknown key 'beta_q22'"):
        parse_spec({**base, "defaults": {"variant": "6L", "plant": {"beta_q22": 1.0}}})
    a = parse_spec({**base, "grid": {"seed": [0, 1]}}).runs
    b = parse_spec({**base, "grid": {"seed": [1, 0]}}).runs
    assert {r.key for r in a} == {r.key for r in b} and a[0].key != a[1].key
    c = parse_spec({**base, "defaults": {"variant": "6L", "stop_time": 2.0}}).runs[0]
    assert c.key not in {r.key for r in a}
    # compensation replaces the suffixes; the same run twice is one run
    d = parse_spec({**base, "grid": {"compensation": ["coulomb", "coulomb"]}}).runs
    assert [r.variant for r in d] == ["6L+coulomb"]
    with pytest.raises(SSPError, match="native C flavours"):
        resolve_ssp("pythonfmu", ssps["fmi3"].parent)
    with pytest.raises(SSPError, match="no such .ssp"):
        resolve_ssp("fmi3", tmp_path)
    assert resolve_ssp("fmi3-fixed", ssps["fmi3"].parent) == ssps["fmi3-fixed"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\nseed = 1")
    with pytest.raises(InputError, match="not valid TOML"):
        load_spec(bad)


def test_shipped_specs_parse_with_quick_overrides():
    from flexobs.batch.report import experiments_folder

    sim = load_spec(experiments_folder() / "simulation.toml")
    quick = load_spec(experiments_folder() / "simulation.toml", quick=True)
    assert len(sim.runs) == 6 * 4 * 5 and len(quick.runs) == 6 * 4 * 3
    assert {r.inputs["stop_time"] for r in quick.runs} == {2.0}
    robot = load_spec(experiments_folder() / "robot.toml")
    assert len(robot.runs) == 18 * 2 * 2 * 3  # variants x trajectories x seeds x cases
    r = robot.runs[0]
    assert r.trajectory_def is not None and r.plant_overrides()["seed"] == 0  # noisy encoder
    assert r.simulate_kwargs()["observer_overrides"]["g_sin22"] == pytest.approx(25.0622)


def test_cli_sweep_handler(ssps, tmp_path, capsys):
    from flexobs.cli import batch as cli_batch

    spec = tmp_path / "s.toml"
    spec.write_text(
        f'[experiment]\nname = "cli"\nssp = "{ssps["fmi3"]}"\n'
        '[defaults]\nstop_time = 0.4\nvariant = "4L"\n[grid]\nseed = [0]\n'
    )
    parser = argparse.ArgumentParser()
    cli_batch.register(parser.add_subparsers())
    out = tmp_path / "cli.parquet"
    args = parser.parse_args(["sweep", str(spec), "--workers", "0", "--out", str(out)])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "1 runs, 1 ok, 0 failed" in text and out.is_file()
    fast = tmp_path / "native.parquet"
    argv = ["sweep", str(spec), "--workers", "0", "--out", str(fast), "--engine", "native"]
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    (row,) = ResultsTable(fast).rows.values()
    assert (
        row["engine"] == "native"
        and row["fit"] == next(iter(ResultsTable(out).rows.values()))["fit"]
    )
    args = parser.parse_args(["sweep", str(tmp_path / "missing.toml"), "--workers", "0"])
    with pytest.raises(InputError, match="cannot read the sweep spec"):
        args.func(args)
    with pytest.raises(SystemExit):  # --workers and --scheduler exclude each other
        parser.parse_args(["sweep", str(spec), "--workers", "1", "--scheduler", "tcp://x:1"])


def test_a_planted_ssp_in_the_worker_cache_is_not_run(tmp_path, monkeypatch):
    """Issue 14: a stale or planted file at the worker's cache path was loaded as is (a copy
    with beta_c22 x 10 gave fits of -3141 % marked ok). The full hash decides."""
    import hashlib

    from flexobs.batch.worker import SspBlob as _SspBlob
    from flexobs.batch.worker import materialise as _materialise

    monkeypatch.setenv("FLEXOBS_CACHE_DIR", str(tmp_path))
    data = b"the genuine archive"
    blob = _SspBlob("x.ssp", hashlib.sha256(data).hexdigest(), data)
    path = _materialise(blob)
    with open(path, "wb") as f:
        f.write(b"a planted archive!!")
    assert _materialise(blob) == path
    assert open(path, "rb").read() == data
    assert (tmp_path / "sweep").stat().st_mode & 0o777 == 0o700


def test_spec_nan_non_utf8_and_bad_scheduler_are_input_errors(tmp_path):
    nan = tmp_path / "nan.toml"
    nan.write_text('[experiment]\nname = "n"\n[defaults]\nstop_time = nan\nvariant = "4L"\n')
    with pytest.raises(InputError, match="stop_time: nan must be positive and finite"):
        load_spec(nan)
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"# \xe9\n[experiment]\n")
    with pytest.raises(InputError, match="not a UTF-8 text file"):
        load_spec(latin)
    from flexobs.batch.runner import cluster_client

    with pytest.raises(InputError, match="cannot reach the dask scheduler at notanaddress"):
        with cluster_client(scheduler="notanaddress"):
            pass


def test_sweep_exit_status_tells_errors_from_refusals(ssps, tmp_path, capsys):
    from flexobs.cli import batch as cli_batch

    parser = argparse.ArgumentParser()
    cli_batch.register(parser.add_subparsers())
    fake = tmp_path / "fake.ssp"
    fake.write_bytes(b"not a zip")
    for name, ssp, variant, status in (
        ("refused", ssps["fmi3"], "5L+do", 0),  # an infeasible design: an answer
        ("errors", fake, "4L", 1),  # every run failed with an error
    ):
        spec = tmp_path / f"{name}.toml"
        spec.write_text(
            f'[experiment]\nname = "{name}"\nssp = "{ssp}"\n'
            f'[defaults]\nstop_time = 0.4\nvariant = "{variant}"\n'
        )
        out = tmp_path / f"{name}.parquet"
        args = parser.parse_args(["sweep", str(spec), "--workers", "0", "--out", str(out)])
        assert args.func(args) == status
        captured = capsys.readouterr()
        assert "1 runs, 0 ok, 1 failed" in captured.out
        if status:
            assert captured.err == (
                f"flexobs: error: errors: 1 of 1 runs failed with an error (not refused by "
                f"design); their reasons are in {out}\n"
            )
        else:
            assert captured.err == ""


def test_report_exits_1_when_a_run_errored(monkeypatch, tmp_path, capsys):
    """`flexobs report` follows `flexobs sweep`: errored runs (not refusals) give exit 1."""
    from types import SimpleNamespace

    import flexobs.batch.report as report
    from flexobs.cli import batch as cli_batch

    def outcome(name, errored):
        rows = [
            {
                "status": "failed",
                "error": "boom",
                "error_type": "FMUError",
                "variant": "4L",
                "fit": None,
            }
        ] * errored + [{"status": "ok", "fit": 90.0, "variant": "4L"}]
        return SimpleNamespace(
            spec=SimpleNamespace(name=name, quick=True),
            rows=rows,
            failed=rows[:errored],
            errored=rows[:errored],
            executed=len(rows),
            skipped=0,
            workers=0,
            scheduler=None,
            wall_seconds=1.0,
            results=tmp_path / f"{name}.parquet",
        )

    parser = argparse.ArgumentParser()
    cli_batch.register(parser.add_subparsers())
    for errored, status in ((0, 0), (2, 1)):
        result = SimpleNamespace(
            outcomes={"simulation": outcome("simulation", 0), "robot": outcome("robot", errored)},
            markdown=tmp_path / "report.md",
            figures=[],
            seconds=1.0,
        )
        monkeypatch.setattr(report, "make_report", lambda *a, r=result, **k: r)
        args = parser.parse_args(["report", "--out", str(tmp_path / "r"), "--workers", "0"])
        assert args.func(args) == status
        err = capsys.readouterr().err
        if status:
            assert err == (
                f"flexobs: error: robot: 2 of 3 runs failed with an error (not refused by design); "
                f"their reasons are in {tmp_path / 'robot.parquet'}\n"
            )
        else:
            assert err == ""


def test_runs_are_chunked_into_tasks_by_count_length_and_trajectory():
    """Issue 16: dask's cost per task (~2-10 ms) is paid per chunk, not per 12-ms run; the
    chunks shrink towards the sweep's end so that the workers finish together."""
    from flexobs.batch.runner import CHUNK_SIMULATED_SECONDS, chunks

    base = {"experiment": {"name": "c"}, "defaults": {"variant": "6L", "stop_time": 2.0}}
    runs = parse_spec({**base, "grid": {"seed": list(range(800))}}).runs
    got = chunks(runs, 2)
    assert [r.key for c in got for r in c] == [r.key for r in runs]  # each run once, in order
    sizes = [len(c) for c in got]
    assert sizes[0] == CHUNK_SIMULATED_SECONDS / 2.0  # 60 s simulated
    # guided: never larger than the one before, down to single runs at the end, where each
    # holds at most a quarter of what is left (2 workers)
    assert all(b <= a for a, b in zip(sizes, sizes[1:], strict=False)) and sizes[-3:] == [1] * 3
    assert all(4 * n <= max(4, sum(sizes[i:])) for i, n in enumerate(sizes))
    assert len(got) < 800 / 10  # fewer tasks than 20-s chunks would make
    assert len(chunks(runs[:32], 2)) >= 16  # every worker gets at least 8 tasks
    assert [len(c) for c in chunks(runs[:3], 4)] == [1, 1, 1]
    traj = {
        **base,
        "defaults": {"variant": "6L", "stop_time": 0.4, "trajectory": "t"},
        "trajectories": {"t": {"speeds": [0.4]}},
        "grid": {"seed": [0, 1, 0, 1], "variant": ["4L", "6L"]},
    }
    truns = parse_spec(traj).runs  # seeds 0 and 1: two generated inputs, two runs each
    for c in chunks(truns, 1):
        assert len({r.trajectory_key for r in c}) == 1  # a chunk shares one input (or none)


def _worker_settings(dask_worker) -> tuple[bool, str, int]:
    """The worker's statistical profiler, its event-loop check and its parent's pid (a
    forkserver child's parent is the server, not the process that started the cluster)."""
    import os

    import dask

    return (
        "profile" in dask_worker.periodic_callbacks,
        dask.config.get("distributed.admin.tick.interval"),
        os.getppid(),
    )


def test_a_sweeps_local_cluster_polls_less_and_uses_a_forkserver_on_linux():
    """dask's dashboard-only polling is off in the LocalCluster of a sweep (no dashboard), its
    workers come from a forkserver on Linux (not forked from this multi-threaded process, not
    spawned), and a user's configured start method is kept."""
    import sys

    import dask

    from flexobs.batch.runner import (
        QUIET_DASK,
        cluster_client,
        local_cluster_config,
        quiet_dask_environ,
    )

    method = "distributed.worker.multiprocessing-method"
    linux = sys.platform.startswith("linux")
    assert (local_cluster_config().get(method) == "forkserver") == linux
    with dask.config.set({method: "fork"}):
        assert method not in local_cluster_config()
    # the same settings for dask's CLI processes, as dask reads its environment
    with dask.config.set(dask.config.collect_env(quiet_dask_environ())):
        assert {k: dask.config.get(k) for k in QUIET_DASK} == QUIET_DASK
    import distributed  # noqa: F401 - dask's config holds distributed's defaults from here

    callers = dask.config.get("distributed.admin.tick.interval")
    with cluster_client(1) as c:
        ((profiled, tick, parent),) = c.run(_worker_settings).values()
        assert not profiled and tick == "1s"
        assert (parent != os.getpid()) == linux  # spawned elsewhere: a child of this process
        scheduler_tick = c.run_on_scheduler(lambda dask_scheduler: dask_scheduler._tick_interval)
        assert scheduler_tick == 1.0
    assert dask.config.get("distributed.admin.tick.interval") == callers  # left as it was


PRELOAD_CASE = """
import sys
from flexobs.batch.runner import WORKER_MODULES, cluster_client

with cluster_client(1) as c:
    (missing,) = c.run(lambda: [m for m in WORKER_MODULES if m not in sys.modules]).values()
print(repr(missing))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the forkserver is Linux's")
def test_a_local_clusters_workers_start_with_the_worker_modules_imported():
    """dask's forkserver preloads flexobs's worker modules (scipy, fmpy, the designs, the
    loop), so a worker of a new LocalCluster has them before its first task instead of
    importing them in every sweep; in a fresh process, whose forkserver is not yet running."""
    out = subprocess.run(
        [sys.executable, "-c", PRELOAD_CASE], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def _runs_failing_on_seed_1(runs, *args):
    from flexobs.batch.worker import execute_runs

    if any(r.inputs["seed"] == 1 for r in runs):
        raise OSError("the chunk's worker lost its disk")
    return execute_runs(runs, *args)


def test_a_chunk_that_fails_on_dask_stops_the_sweep_and_a_rerun_resumes(
    ssps, tmp_path, monkeypatch
):
    """A task of a sweep that raises (not a run: the chunk; its runs catch their own errors)
    is the machinery's failure: no row records it (issue 26, ARCHITECTURE Sec. 6). The sweep
    stops with an InfrastructureError; the rows that finished stay; a plain rerun runs the
    rest."""
    import logging

    from dask.distributed import Client, LocalCluster

    import flexobs.batch.runner as runner
    from flexobs.errors import InfrastructureError

    spec = parse_spec(small_spec(str(ssps["fmi3"])))
    out = tmp_path / "r.parquet"
    with (
        LocalCluster(n_workers=1, processes=False, silence_logs=logging.CRITICAL) as cluster,
        Client(cluster) as c,
    ):
        with monkeypatch.context() as m:
            m.setattr(runner, "execute_runs", _runs_failing_on_seed_1)
            with pytest.raises(
                InfrastructureError, match=r"stopped: OSError: the chunk's worker lost its disk"
            ):
                run_sweep(spec, out, client=c)
        kept = ResultsTable(out).rows.values() if out.exists() else []
        assert all(r["seed"] == 0 for r in kept)  # nothing of seed 1, not even a failed row
        again = run_sweep(spec, out, client=c)
    assert again.executed == 8 - len(kept) and again.skipped == len(kept)
    by_seed = {s: [r["status"] for r in again.rows if r["seed"] == s] for s in (0, 1)}
    assert by_seed == {0: ["ok", "ok", "ok", "failed"], 1: ["ok", "ok", "ok", "failed"]}

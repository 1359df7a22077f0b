"""flexobs.batch.worker and flexobs.cosim.pool: runs on reused FMU instances (reset by
fmi3Reset/fmi2Reset) give the results of fresh ones, bit for bit (issue 16)."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from flexobs.errors import FMUError
from flexobs.ssp.simulation import LoadedSystem, simulate_ssp

STOP = 0.4

#: the run compared: a designed variant (not the .ssp's stored one) with DO and Coulomb,
#: a scaled friction and a noisy encoder, so that every FMU's state and parameters matter
RUN_A = {
    "variant": "6L+coulomb+do",
    "seed": 4,
    "params": "identified",
    "design_options": {"poles_hz": [55.0, 85.0, 130.0]},
    "plant_overrides": {"beta_c22": 0.5, "noise_std": 2e-6, "seed": 4},
}


def other_runs(n: int) -> list[dict]:
    """n runs unlike RUN_A: other variants, sets, excitations, seeds, lengths and inputs."""
    variants = ["4L", "5L+coulomb", "6K+coulomb+do", "7K", "6L+do", "5K", "4L+coulomb+do"]
    runs = []
    for i in range(n):
        kw: dict = {"variant": variants[i % len(variants)], "seed": 100 + i}
        if i % 3 == 0:
            kw["params"] = "identified"
        if i % 4 == 1:
            kw["excitation"] = "slow"
        if i % 5 == 2:
            kw["plant_overrides"] = {"encoder_bits": 14, "beta_m22": 0.02}
        if i % 7 == 3:
            kw["input_iref2"] = np.sin(np.arange(2000) * 0.01) * (1 + i % 3)
        if i % 6 == 5:
            kw["stop_time"] = 0.8
        runs.append(kw)
    return runs


def run(ssp, kw: dict, engine: str = "native"):
    kw = {"stop_time": STOP, **kw}
    return simulate_ssp(ssp, engine=engine, progress=False, **kw)


def same(a, b) -> None:
    assert a.fit == b.fit
    assert a.signals.keys() == b.signals.keys()
    for name in a.signals:
        assert np.array_equal(a.signals[name], b.signals[name]), name


def failing_runs() -> list[dict]:
    return [
        # the plant diverges at tick 501: fmi*DoStep returns Error in the middle of the run
        {"variant": "6L", "input_iref2": np.r_[np.zeros(500), np.full(500, 1e300)]},
        # refused while setting start values (K22 below its minimum)
        {"variant": "4L", "plant_overrides": {"K22": -1.0}},
    ]


@pytest.mark.parametrize("flavour", ["fmi3", "fmi2"])
def test_reused_instances_give_a_fresh_instance_s_results(ssps, flavour):
    path = ssps[flavour]
    alone = run(path, RUN_A)  # its own load, new instances, freed afterwards
    system = LoadedSystem(path)
    try:
        same(run(system, RUN_A), alone)  # the system's first run
        assert (system.pool.created, system.pool.reused) == (4, 0)
        for kw in other_runs(50):
            run(system, kw, engine="python" if kw["seed"] % 10 == 0 else "native")
        assert system.pool.created == 4, "the instances were reset, not made again"
        same(run(system, RUN_A), alone)  # after 50 other runs in this thread
        for kw in failing_runs():
            with pytest.raises(FMUError, match="Plant"):
                run(system, kw)
            same(run(system, RUN_A), alone)  # after a run that ended in an FMU error
        assert system.pool.created == 4 and system.pool.reused == 4 * 55
        assert len(system.pool) == 4
    finally:
        system.close()
    assert len(system.pool) == 0


def test_a_fatal_instance_is_freed_and_replaced(ssps):
    system = LoadedSystem(ssps["fmi3"])
    try:
        alone = run(ssps["fmi3"], RUN_A)
        same(run(system, RUN_A), alone)
        (observer,) = [i for i in system.pool._idle.values() if i.name == "Observer"]
        observer.fatal = True  # FMI 3.0: after fmi3Fatal only fmi3FreeInstance is allowed
        freed = []
        original = observer.free
        observer.free = lambda: (freed.append(True), original())[1]
        with pytest.raises(FMUError):  # ... so it is not reset but freed when it comes back
            run(system, failing_runs()[0])
        assert freed == [True]
        same(run(system, RUN_A), alone)
        assert system.pool.created == 5  # a new Observer instance
    finally:
        system.close()


def test_each_worker_thread_has_its_own_system_and_instances(ssps, tmp_path):
    from flexobs.batch.worker import loaded_system

    path = str(ssps["fmi3"])
    got: list[LoadedSystem] = []
    here = loaded_system(path)
    assert loaded_system(path) is here  # kept between runs of one thread
    t = threading.Thread(target=lambda: got.append(loaded_system(path)))
    t.start()
    t.join()
    assert got[0] is not here and got[0].pool is not here.pool


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork: POSIX only")
def test_a_forked_child_leaves_its_parents_unpacked_folders(ssps):
    """A process forked from one holding a loaded system (a user's fork-based multiprocessing,
    dask's ``fork`` start method): a child that frees its copies of the parent's system and
    instances removes none of the parent's folders, and the parent runs on from them."""
    system = LoadedSystem(ssps["fmi3"])
    try:
        before = run(system, RUN_A)
        folders = [system.ssp.directory, *(i._tmpdir for i in system.pool._idle.values())]
        assert len(folders) == 5 and all(f.is_dir() for f in folders)
        pid = os.fork()
        if pid == 0:  # the child: free everything, exit without the parent's exit handlers
            code = 1
            try:
                system.close()
                code = 0
            finally:
                os._exit(code)
        assert os.waitpid(pid, 0)[1] == 0
        assert all(f.is_dir() for f in folders)
        same(run(system, RUN_A), before)
    finally:
        system.close()
    assert not any(f.exists() for f in folders)  # the parent's own close removes them

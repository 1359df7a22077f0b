"""`flexobs check` against `flexobs sweep` on the same runs (issue 25): 20 scenarios of 2 s of
our system (6L+coulomb+do, multisine seeds 0..19, native engine), each with a fit criterion,
vs a sweep of the same 20 runs; goal: check <= sweep + 1 s.

Both are timed as a user runs them, from process start to exit (`flexobs check FILE --workers
W` against `flexobs sweep SPEC --workers W` into a fresh results table), on the same FMI 2.0
.ssp (built here for this platform), interleaved over repeats; the medians and their
difference are printed side by side, and the cost of ``--isolate`` (each run in a forked child,
FMUs instantiated afresh there instead of reused from the thread's pool) as a ratio.

    python benchmarks/check.py [--runs 20] [--workers 2] [--reps 3]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def build_ssp(folder: Path) -> Path:
    from flexobs.fmu.build import build_fmus
    from flexobs.ssp.product import ssp_folder
    from flexobs.ssp.system import package_ssp

    build_fmus(folder / "fmus", fmi_versions=(2,), cross=False)
    return package_ssp(folder / "flexobs-fmi2.ssp", folder / "fmus" / "fmi2", ssp_folder())


def scenario_file(path: Path, ssp: Path, runs: int) -> Path:
    parts = [
        f'[defaults]\nsystem = "{ssp}"\nstop_time = 2.0\nengine = "native"\n'
        'variant = "6L+coulomb+do"\nparams = "nominal"\nexcitation = "multisine"\n'
    ]
    for seed in range(runs):
        parts.append(
            f'[[scenario]]\nname = "seed{seed}"\nseed = {seed}\n'
            'criteria = ["fit(Plant.dq2, Observer.dq2_hat, after=0.2) >= 80"]\n'
        )
    path.write_text("\n".join(parts))
    return path


def sweep_spec(path: Path, ssp: Path, runs: int) -> Path:
    path.write_text(
        f'[experiment]\nname = "bench-check"\nssp = "{ssp}"\n\n'
        '[defaults]\nparams = "nominal"\nexcitation = "multisine"\nstop_time = 2.0\n\n'
        f'[grid]\nvariant = ["6L"]\ncompensation = ["coulomb+do"]\nseed = {list(range(runs))}\n'
    )
    return path


def timed(cmd: list[str], ok: tuple[int, ...] = (0,)) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode not in ok:
        sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout[-1500:]}\n{r.stderr}")
    return dt


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--reps", type=int, default=3)
    args = p.parse_args()
    flexobs = str(Path(sys.executable).with_name("flexobs"))
    with tempfile.TemporaryDirectory(prefix="bench-check-") as tmp:
        tmp = Path(tmp)
        ssp = build_ssp(tmp)
        scen = scenario_file(tmp / "bench.cosim.toml", ssp, args.runs)
        spec = sweep_spec(tmp / "bench.toml", ssp, args.runs)
        w = str(args.workers)
        check_cmd = [flexobs, "check", str(scen), "--workers", w]
        timed(check_cmd)  # warm: the native loop compiled, the designs' .ssv read once
        one_cmd = [flexobs, "check", str(scen), "--workers", "1"]
        iso_cmd = [*check_cmd, "--isolate"]
        check_s, sweep_s, one_s, iso_s = [], [], [], []
        for rep in range(args.reps):
            table = tmp / f"sweep{rep}.parquet"
            sweep_cmd = [flexobs, "sweep", str(spec), "--workers", w, "--out", str(table)]
            sweep_s.append(timed(sweep_cmd))
            check_s.append(timed(check_cmd))
            one_s.append(timed(one_cmd))
            iso_s.append(timed(iso_cmd))
            shutil.rmtree(tmp / "dask-scratch-space", ignore_errors=True)
        c, s = statistics.median(check_s), statistics.median(sweep_s)
        print(f"{args.runs} runs of 2 s, {args.workers} workers, {args.reps} repeats (medians)")
        print(f"{'':38}{'wall s':>8}  repeats")
        for label, xs in (
            (f"flexobs check --workers {w}", check_s),
            (f"flexobs sweep --workers {w}", sweep_s),
            ("flexobs check --workers 1", one_s),
            (f"flexobs check --workers {w} --isolate", iso_s),
        ):
            print(f"{label:38}{statistics.median(xs):8.2f}  {' '.join(f'{x:.2f}' for x in xs)}")
        verdict = "met" if c <= s + 1.0 else "missed"
        print(f"check - sweep = {c - s:+.2f} s (goal <= +1 s: {verdict})")
        print(f"check --isolate / check = {statistics.median(iso_s) / c:.2f}")


if __name__ == "__main__":
    main()

"""`flexobs export-c` (issue 29): the generated C library equals the numpy reference bit for bit
for every variant of the Table 7 grid, +coulomb-enc and +lpv, compiled by gcc and clang at -O2
with the strict warnings as errors, and cross-compiled for aarch64 and run under qemu-user; it
passes cppcheck, links no allocation or stdio, compiles for a Cortex-M7; its float32 flavour is
measured and refused beyond 0.5 points of fit; NAME_test.c passes in a user's build and fails
when a vector is wrong.

The toolchains come from Debian (.ci/run installs them): a test whose tool is missing is
skipped with the reason, except in CI (CI set), where that is a failure."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flexobs import __version__
from flexobs.cli.app import main
from flexobs.errors import DesignError
from flexobs.export import default_prefix, design_export, export_c, write_files
from flexobs.export.float32 import (
    MAX_FIT_LOSS,
    Float32Check,
    check_float32,
    float32_checks,
    grid_variants,
)
from flexobs.export.fx_source import FX_FUNCTIONS, fx_math_source, fx_math_text
from flexobs.export.runner import STRICT_FLAGS, build, run_outputs
from flexobs.export.targets import ARM_CC, TARGETS, compile_for, section_sizes
from flexobs.export.vectors import reference_outputs, scenario
from flexobs.model.params import NOMINAL

#: what a library object may leave undefined: libm's floor (fx_sin/fx_cos' reduction) and the
#: compilers' own memcpy/memset for struct and array copies
ALLOWED_UNDEFINED = {"floor", "floorf", "fabs", "fabsf", "memcpy", "memset"}
SECONDS = 1.0  # of the default scenario, per variant and toolchain


def need(*tools: str) -> None:
    """Skip without ``tools`` -- but fail in CI, which installs them (.ci/run)."""
    missing = [t for t in tools if shutil.which(t) is None]
    if not missing:
        return
    why = f"{', '.join(missing)} not installed (Debian packages, installed by .ci/run)"
    if os.environ.get("CI"):
        pytest.fail(f"CI: {why}")
    pytest.skip(why)


@pytest.fixture(scope="module")
def designs():
    """Every designable variant of grid_variants() on the nominal set (the 5/7-state DO is
    infeasible and refused by design)."""
    out, refused = [], []
    for v in grid_variants():
        try:
            out.append(design_export(v, NOMINAL))
        except DesignError:
            refused.append(v)
    assert all(re.match(r"[57][LK]\+.*do", v) for v in refused), refused
    return out


def test_the_grid_covers_table7_coulomb_enc_and_lpv(designs):
    names = {str(d.variant) for d in designs}
    assert {"4L", "4L+coulomb+do", "6L+coulomb", "6K+coulomb+do", "7K+coulomb"} <= names
    assert {"6K+coulomb-enc", "4L+coulomb-enc+do", "6K+coulomb+lpv", "6L+do+lpv"} <= names
    assert len(names) == len(designs) == 32


@pytest.fixture(scope="module")
def vectors(designs):
    """Per variant: the scenario's inputs and the numpy reference's outputs over SECONDS."""
    scenarios = {lpv: scenario(NOMINAL, lpv, SECONDS) for lpv in (False, True)}
    out = {}
    for d in designs:
        sc = scenarios[d.lpv is not None]
        out[default_prefix(d.variant)] = (sc.inputs(), reference_outputs(d, sc))
    return out


@pytest.fixture(scope="module")
def exports(designs):
    return [export_c(d, default_prefix(d.variant), ["test"], NOMINAL, test=False) for d in designs]


def _assert_bit_exact(binary, exports, vectors) -> None:
    for e in exports:
        inputs, ref = vectors[e.prefix]
        got = run_outputs(binary, e.prefix, e.design.n, inputs)
        same = got.view(np.uint64) == ref.view(np.uint64)
        assert same.all(), (
            f"{e.design.variant}: first difference at tick {np.argwhere(~same)[0][0]}"
        )


@pytest.fixture(scope="module")
def gcc_build(exports, tmp_path_factory):
    need("gcc")
    return build(exports, tmp_path_factory.mktemp("gcc"), "gcc")


def test_gcc_o2_strict_flags_bit_exact(gcc_build, exports, vectors):
    """-std=c99 -O2 -Wall -Wextra -Wpedantic -Wconversion -Wdouble-promotion -Werror: the build
    itself proves the warnings away; every output of every tick equals the reference's bits."""
    _assert_bit_exact(gcc_build, exports, vectors)


def test_clang_o2_strict_flags_bit_exact(exports, vectors, tmp_path):
    need("clang")
    _assert_bit_exact(build(exports, tmp_path, "clang"), exports, vectors)


def test_aarch64_under_qemu_bit_exact(exports, vectors, tmp_path):
    """Debian's cross gcc (static, so qemu-user needs no sysroot), one binary for all variants:
    aarch64 has fused multiply-add, which ISO C99 mode keeps gcc from contracting into."""
    need("aarch64-linux-gnu-gcc", "qemu-aarch64")
    b = build(
        exports,
        tmp_path,
        "aarch64-linux-gnu-gcc",
        link_flags=("-static", "-lm"),
        emulator=("qemu-aarch64",),
    )
    _assert_bit_exact(b, exports, vectors)
    # gcc's own default mode (GNU C, which contracts into fused multiply-adds where the CPU
    # has them) differs in the last bits without the file's pragma; with it, it is exact too
    some = [e for e in exports if str(e.design.variant) in ("4L", "6K+coulomb+do")]
    gnu = build(
        some,
        tmp_path / "gnu",
        "aarch64-linux-gnu-gcc",
        flags=("-O2",),
        link_flags=("-static", "-lm"),
        emulator=("qemu-aarch64",),
    )
    _assert_bit_exact(gnu, some, vectors)


def test_library_objects_allocate_nothing_print_nothing_and_hold_no_mutable_global(
    gcc_build, exports
):
    need("nm")
    for e in exports:
        obj = gcc_build.objects[e.prefix]
        undefined = subprocess.run(
            ["nm", "-u", str(obj)], capture_output=True, text=True, check=True
        ).stdout.split()
        assert set(undefined[1::2]) <= ALLOWED_UNDEFINED, (e.prefix, undefined)
        symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True)
        # nm prints one line per symbol, the type letter before its name: B/b bss, D/d data,
        # C common (mutable); r read-only, T/t code
        rows = [ln.split() for ln in symbols.stdout.splitlines()]
        mutable = [r[-1] for r in rows if len(r) >= 2 and r[-2] in ("B", "b", "D", "d", "C")]
        assert mutable == [], (e.prefix, mutable)
        public = sorted(r[-1] for r in rows if len(r) >= 2 and r[-2] == "T")
        expected = [f"{e.prefix}_init", f"{e.prefix}_step"]
        if e.design.lpv is not None:
            expected.insert(1, f"{e.prefix}_schedule")
        assert public == expected


def test_nm_check_would_see_a_malloc(tmp_path):
    """The check above can fail: an object that calls malloc and printf shows them."""
    need("gcc", "nm")
    (tmp_path / "bad.c").write_text(
        "#include <stdio.h>\n#include <stdlib.h>\n"
        'void f(void) { void *p = malloc(8); printf("%p", p); free(p); }\n'
    )
    subprocess.run(["gcc", "-c", "bad.c"], cwd=tmp_path, check=True)
    out = subprocess.run(["nm", "-u", "bad.o"], cwd=tmp_path, capture_output=True, text=True)
    assert {"malloc", "printf", "free"} <= set(out.stdout.split()) - ALLOWED_UNDEFINED


def test_cppcheck_reports_nothing(designs, tmp_path):
    """Every library in double and float32, and a NAME_test.c; a seeded fault is reported."""
    need("cppcheck")
    files = []
    for d in designs:
        for real in ("double", "float"):
            p = default_prefix(d.variant) + ("_f32" if real == "float" else "")
            write_files(export_c(d, p, ["test"], NOMINAL, real, test=False), tmp_path)
            files.append(f"{p}.c")
    write_files(export_c(designs[0], "with_test", ["test"], NOMINAL), tmp_path)
    files.append("with_test_test.c")
    (tmp_path / "fault.c").write_text("int f(void) { int a[2]; a[2] = 1; return a[0]; }\n")
    cmd = ["cppcheck", "--enable=warning,style,performance,portability", "--std=c99"]
    cmd += ["--error-exitcode=1", "--quiet", "-I", "."]
    r = subprocess.run(cmd + files, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout + r.stderr == "", r.stdout + r.stderr
    bad = subprocess.run(cmd + ["fault.c"], cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 1 and "arrayIndexOutOfBounds" in bad.stderr


def test_cortex_m_builds_and_their_sizes(designs, tmp_path):
    """arm-none-eabi-gcc with the strict flags for Cortex-M7 (double and float32) and M4F
    (float32): it compiles, has code and tables, and no mutable data."""
    need(ARM_CC, "arm-none-eabi-size")
    for d in (designs[0], *(d for d in designs if d.lpv is not None and d.n_do)):
        for target, real, flags in TARGETS:
            p = default_prefix(d.variant)
            write_files(export_c(d, p, [], NOMINAL, real, test=False), tmp_path / target / real)
            obj = compile_for(tmp_path / target / real / f"{p}.c", flags)
            s = section_sizes(obj)
            print(d.variant, target, real, s)
            assert s["text"] > 500 and s["rodata"] > 8 * d.n * d.n and s["data"] == 0


def _cc_test(folder: Path, prefix: str) -> subprocess.CompletedProcess:
    cmd = ["gcc", *STRICT_FLAGS, f"{prefix}.c", f"{prefix}_test.c", "-lm", "-o", "t"]
    subprocess.run(cmd, cwd=folder, check=True, capture_output=True)
    return subprocess.run(["./t"], cwd=folder, capture_output=True, text=True)


@pytest.mark.parametrize("variant", ["6K+coulomb+do", "4L+coulomb-enc", "6L+do+lpv"])
def test_cli_export_and_its_test_vectors_pass_in_a_user_build(variant, tmp_path, capsys):
    need("gcc")
    out = tmp_path / "out"
    assert main(["export-c", "--variant", variant, "--prefix", "ctl", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ctl.c", "ctl.h", "ctl_test.c"]
    r = _cc_test(out, "ctl")
    assert r.returncode == 0 and r.stdout == (
        f"ctl_test: PASS: {variant}, 2500 ticks equal the numpy reference bit for bit\n"
    )
    for name in ("ctl.h", "ctl.c", "ctl_test.c"):
        head = (out / name).read_text()[:600]
        assert f"Generated by flexobs {__version__}: flexobs export-c --variant {variant}" in head
        assert f"Design: variant {variant}, parameter set nominal" in head


def test_a_wrong_vector_fails_the_user_test(tmp_path):
    need("gcc")
    d = design_export("6K+coulomb", NOMINAL)
    e = export_c(d, "ctl", ["test"], NOMINAL)
    write_files(e, tmp_path)
    text = (tmp_path / "ctl_test.c").read_text()
    j = text.index("{", text.index("static const double OUT[K][3] = {") + 33) + 1
    k = text.index(",", j)  # the first tick's expected dq2_hat (0.0), nudged by one ulp
    x = float.fromhex(text[j:k])
    (tmp_path / "ctl_test.c").write_text(text[:j] + np.nextafter(x, 1.0).hex() + text[k:])
    r = _cc_test(tmp_path, "ctl")
    assert r.returncode == 1 and r.stdout.startswith("ctl_test: FAIL at tick 0: dq2_hat")


def test_float32_export_passes_its_tolerance_test(tmp_path, capsys):
    need("gcc")
    argv = ["export-c", "--variant", "6K+coulomb", "--float32", "--prefix", "c32"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.startswith("6K+coulomb ")
    assert "typedef struct {\n    float Iref2;" in (tmp_path / "c32.h").read_text()
    r = _cc_test(tmp_path, "c32")
    assert r.returncode == 0 and "PASS: 6K+coulomb in float32, 2500 ticks within" in r.stdout


def test_float32_fit_beside_double_on_the_grid(designs):
    """The measurement behind --float32 and --report: on the nominal grid every float32 build
    keeps its fit within MAX_FIT_LOSS (measured: at most 0.007 points, docs/export-c.md), and
    the double build equals the reference over the 4 s."""
    need("gcc")
    picked = [d for d in designs if str(d.variant) in ("4L+coulomb+do", "6K+coulomb-enc+lpv")]
    for c in float32_checks(picked, NOMINAL, "gcc"):
        assert c.bit_exact, c
        assert abs(c.fit_loss) < MAX_FIT_LOSS and 0 < c.max_dq2_deviation < 0.1, c
        check_float32(c)


def test_float32_refused_beyond_half_a_point():
    ok = Float32Check("6K", "s", 99.0, 98.6, 1e-3, True)
    check_float32(ok)
    bad = Float32Check("6K", "s", 99.0, 98.4, 1e-3, True)
    with pytest.raises(DesignError, match=r"6K: refused for --float32: its fit falls by 0\.600"):
        check_float32(bad)
    with pytest.raises(DesignError, match="refused"):
        check_float32(Float32Check("6K", "s", 99.0, float("nan"), 1e-3, True))


def test_report_prints_fits_and_sizes(monkeypatch, capsys):
    need("gcc")
    import flexobs.export.float32 as f32

    monkeypatch.setattr(f32, "grid_variants", lambda: ["6K+coulomb", "5K+do"])
    assert main(["export-c", "--report"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"\n6K\+coulomb\s+99\.97\d\s+99\.97\d\s+\S+\s+\S+\s+equal  ok\n", out), out
    assert "5K+do                 not designed: the disturbance observer is infeasible" in out
    if shutil.which(ARM_CC):
        assert re.search(r"\n6K\+coulomb\s+\d+/\d+/0\s+\d+/\d+/0\s+\d+/\d+/0\n", out), out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--variant", "6K", "--prefix", "9x", "--out", "o"], "--prefix '9x' must be"),
        (["--out", "o"], "export-c needs --variant and --out"),
        (["--variant", "5K+do", "--out", "o"], "the disturbance observer is infeasible"),
        (["--variant", "6Q", "--out", "o"], "bad variant '6Q'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["export-c", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and not (tmp_path / "o" / "obs_6k.c").exists()


def test_math_is_emitted_from_the_fmus_fx_math_h():
    """The generated code carries the FMUs' own functions, not a copy: each emitted function
    is fx_math.h's text (double: math.h's float NAN cast explicitly)."""
    text = fx_math_text()
    src = fx_math_source("double")
    for name in FX_FUNCTIONS:
        start = src.index(f" {name}(")
        body = src[src.rindex("static inline", 0, start) : src.index("\n}\n", start) + 3]
        assert body.replace("(double)NAN", "NAN") in text, name
    assert "fx_atan" not in fx_math_source("double", atan=False)
    single = fx_math_source("float")
    assert "double" not in single and "fabsf(" in single and "0x1.5555555555555p-2f" in single


def test_a_missing_tool_skips_outside_ci_and_fails_in_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="no-such-tool-29 not installed"):
        need("no-such-tool-29")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI: no-such-tool-29 not installed"):
        need("no-such-tool-29")


def test_export_with_a_kalman_g_file_names_it_and_passes_its_vectors(tmp_path, capsys):
    """A G from `flexobs tune` (here: the preset's with a heavier link-velocity row) designs
    the exported filter; the files name the G file by its hash."""
    need("gcc")
    import hashlib
    import json

    from flexobs.design.kalman import kalman_g

    G = kalman_g(6, NOMINAL.Ntr2, "simulation")
    G[0] *= 10.0
    g_file = tmp_path / "G.json"
    g_file.write_text(json.dumps(G.tolist()))
    out = tmp_path / "out"
    argv = ["export-c", "--variant", "6K+coulomb", "--kalman-g", str(g_file), "--prefix", "kg"]
    assert main([*argv, "--out", str(out)]) == 0
    digest = hashlib.sha256(g_file.read_bytes()).hexdigest()
    assert f"Kalman G: file {g_file} (sha256 {digest})" in (out / "kg.h").read_text()
    default = export_c(design_export("6K+coulomb", NOMINAL), "kg", [], NOMINAL, test=False)

    def gain(source: str) -> str:
        return source.split("GAIN_L[N] = ")[1].split("};")[0]

    assert gain(default.source) != gain((out / "kg.c").read_text())  # another L
    r = _cc_test(out, "kg")
    assert r.returncode == 0 and "PASS: 6K+coulomb, 2500 ticks" in r.stdout

"""Portable FMUs (issue 8): every native FMU carries binaries for Linux x86_64 (glibc 2.17),
Windows x86_64 and macOS x86_64 / arm64, and they compute the same bits everywhere we can run
them.

- layout: the platform folders of each FMI version, next to ``sources/``;
- Windows DLLs (pefile): x86-64 DLL, every fmi* function the modelDescription needs exported
  (and nothing else), only system DLLs imported;
- Linux binaries (pyelftools): no GLIBC symbol version newer than 2.17, only libc/libm needed;
- macOS binaries (a small Mach-O reader below): thin x86_64 / arm64 dylibs (FMI 3), one
  universal dylib with both slices (FMI 2 ``darwin64``), the fmi* exports, libSystem only,
  macOS 11.0, the arm64 slice signed (ad hoc), as Apple Silicon requires;
- bit equality: our C host (tools/testhost/fmuhost.c) runs an Excitation, a Plant, an Observer
  and a DisturbanceObserver for 25,000 ticks each, FMI 2 and FMI 3, with parameters set and
  inputs fed from a file: the Windows host under Wine running the Windows DLL prints the same
  bytes as the Linux host running the zig-built Linux binary, which prints the same bytes as
  the gcc-built host-only binary (the one tests/test_fmus.py compares with the reference), and
  FMI 3 -- with the input clock and without (fmi3-fixed) -- prints the same as FMI 2.
"""

from __future__ import annotations

import io
import os
import platform
import re
import shutil
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description

from flexobs.errors import FMUError
from flexobs.fmu.build import (
    CROSS_TARGETS,
    FMI3_FIXED,
    build_fmus,
    cross_available,
    fmi_headers_dir,
    fmus_root,
)
from flexobs.fmu.model_exchange import build_me_fmus
from flexobs.reference import ExcitationConfig
from flexobs.reference.axis3_sweep import Axis3Sweep, Axis3SweepConfig
from flexobs.ssp.system import excitation_parameters
from flexobs.toolchain import find_compiler

NAMES = ("Excitation", "Plant", "Observer", "DisturbanceObserver")
VERSIONS = (2, 3, FMI3_FIXED)  # the native flavours (keys of flexobs.fmu.build.FLAVOURS)
ME = "Plant-ME"  # the Model Exchange Plant (issue 15 item 3): the same binaries and checks
ME_VERSIONS = (2, 3)
#: every native binary: (model, flavour), the ME Plant in FMI 2 and 3
BINARY_CASES = [(n, f) for n in NAMES for f in VERSIONS] + [(ME, v) for v in ME_VERSIONS]
N_TICKS = 25_000
TS = 0.0004
HOST_SOURCE = fmus_root().parent / "tools" / "testhost" / "fmuhost.c"
PLANT_OUT = ["q2m", "dq2", "dq3", "dq2m", "q2", "q3", "tau_f"]
OBSERVER_OUT = ["dq2_hat", "q2m_hat", "e", *(f"x_hat[{i}]" for i in range(1, 8))]
GLIBC_BASELINE = (2, 17)
WINDOWS_SYSTEM_DLLS = re.compile(
    r"(kernel32|ntdll|advapi32|user32|msvcrt|ucrtbase|api-ms-win-(crt|core)-[a-z0-9-]+)\.dll"
)
FOLDERS = {  # FMI version -> binaries/ folder -> extension
    3: {
        "x86_64-linux": ".so",
        "x86_64-windows": ".dll",
        "x86_64-darwin": ".dylib",
        "aarch64-darwin": ".dylib",
    },
    2: {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"},  # darwin64: universal
}
FOLDERS_WIN = {3: "x86_64-windows", 2: "win64"}
FOLDERS_LINUX = {3: "x86_64-linux", 2: "linux64"}


def _ci() -> bool:
    return bool(os.environ.get("CI"))


# ------------------------------------------------------------------------------------------------
# the FMUs: cross-built (the binary cache makes this free when the session's FMUs are), and the
# host-only gcc build for comparison
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def portable(tmp_path_factory) -> dict:
    if not cross_available():
        pytest.fail("the ziglang package is not installed (a dependency of flexobs)")
    out = tmp_path_factory.mktemp("portable")
    t0 = time.perf_counter()
    built = build_fmus(out, cross=True)
    built[ME] = build_me_fmus(out, cross=True)["Plant"]
    print(f"cross build of the FMUs: {time.perf_counter() - t0:.1f} s")
    fmus: dict = {}
    for name, v in BINARY_CASES:
        fmus.setdefault(name, {})[v] = _Fmu(built[name][v], out / f"x-{name}-{v}")
    return fmus


@pytest.fixture(scope="module")
def host_only(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("host-only")
    built = build_fmus(out, cross=False)
    return {
        name: {v: _Fmu(built[name][v], out / f"x-{name}-{v}") for v in VERSIONS} for name in NAMES
    }


class _Fmu:
    def __init__(self, path: Path, where: Path) -> None:
        self.path = path
        self.dir = Path(extract(str(path), unzipdir=str(where)))
        self.md = read_model_description(str(self.dir))
        self.version = 3 if self.md.fmiVersion.startswith("3") else 2
        self.identifier = (self.md.coSimulation or self.md.modelExchange).modelIdentifier
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.clocked = any(v.type == "Clock" for v in self.md.modelVariables)

    def binary(self, folder: str) -> Path:
        return self.dir / "binaries" / folder / f"{self.identifier}{FOLDERS[self.version][folder]}"

    def required_functions(self) -> set[str]:
        """Every fmi* function of the FMI header for the interface types this FMU declares."""
        header = fmi_headers_dir() / f"fmi{self.version}Functions.h"
        wanted = {"common"}
        if self.md.coSimulation:
            wanted.add("Co-Simulation")
        if self.md.modelExchange:
            wanted.add("Model Exchange")
        section, seen_export, names = "common", False, set()
        for line in header.read_text().splitlines():
            m = re.search(
                r"Functions for (?:FMI2 for )?(Model Exchange|Co-Simulation|Sch\w+)", line
            )
            if m and seen_export:
                section = m.group(1)
            m = re.match(rf"\s*FMI{self.version}_Export\s+\w+\s+(fmi{self.version}\w+)\s*;", line)
            if m:
                seen_export = True
                if section in wanted:
                    names.add(m.group(1))
        assert len(names) > 30, header
        return names


# ------------------------------------------------------------------------------------------------
# layout and binary formats
# ------------------------------------------------------------------------------------------------


def test_cross_build_without_ziglang_is_refused(monkeypatch, tmp_path):
    import flexobs.fmu.build

    monkeypatch.setattr(flexobs.fmu.build, "cross_available", lambda: False)
    with pytest.raises(FMUError, match="ziglang"):
        build_fmus(tmp_path, ["excitation"], cross=True)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("name", "flavour"), BINARY_CASES)
def test_every_platform_folder_next_to_sources(portable, name, flavour):
    fmu = portable[name][flavour]
    version = fmu.version
    names = zipfile.ZipFile(fmu.path).namelist()
    binaries = sorted(n for n in names if n.startswith("binaries/"))
    expected = sorted(f"binaries/{f}/{fmu.identifier}{e}" for f, e in FOLDERS[version].items())
    assert binaries == expected
    assert f"sources/fmi{version}_api.c" in names and "sources/model.c" in names
    assert {t.fmi3 for t in CROSS_TARGETS} == set(FOLDERS[3])


@pytest.mark.parametrize(("name", "flavour"), BINARY_CASES)
def test_windows_dll_exports_the_api_and_imports_system_dlls_only(portable, name, flavour):
    import pefile

    fmu = portable[name][flavour]
    version = fmu.version
    pe = pefile.PE(str(fmu.binary(FOLDERS_WIN[version])))
    assert pe.FILE_HEADER.Machine == pefile.MACHINE_TYPE["IMAGE_FILE_MACHINE_AMD64"]
    assert pe.FILE_HEADER.Characteristics & pefile.IMAGE_CHARACTERISTICS["IMAGE_FILE_DLL"]
    exports = {s.name.decode() for s in pe.DIRECTORY_ENTRY_EXPORT.symbols if s.name}
    missing = fmu.required_functions() - exports
    assert not missing, f"not exported: {sorted(missing)}"
    assert all(e.startswith(f"fmi{version}") for e in exports), sorted(exports)
    assert exports == _elf_exports(fmu.binary(FOLDERS_LINUX[version]))  # the same API as Linux
    imports = {entry.dll.decode().lower() for entry in pe.DIRECTORY_ENTRY_IMPORT}
    foreign = {dll for dll in imports if not WINDOWS_SYSTEM_DLLS.fullmatch(dll)}
    assert not foreign, f"imports non-system DLLs {sorted(foreign)}"


def _elf_exports(path: Path) -> set[str]:
    from elftools.elf.elffile import ELFFile

    with ELFFile(io.BytesIO(path.read_bytes())) as elf:
        return {
            s.name
            for s in elf.get_section_by_name(".dynsym").iter_symbols()
            if s["st_shndx"] != "SHN_UNDEF"
            and s["st_info"]["type"] == "STT_FUNC"
            and s["st_info"]["bind"] in ("STB_GLOBAL", "STB_WEAK")
        }


@pytest.mark.parametrize(("name", "flavour"), BINARY_CASES)
def test_linux_binary_needs_glibc_2_17_at_most(portable, name, flavour):
    from elftools.elf.elffile import ELFFile
    from elftools.elf.gnuversions import GNUVerNeedSection

    fmu = portable[name][flavour]
    version = fmu.version
    path = fmu.binary(FOLDERS_LINUX[version])
    with ELFFile(io.BytesIO(path.read_bytes())) as elf:
        assert elf["e_machine"] == "EM_X86_64" and elf["e_type"] == "ET_DYN"
        versions = set()
        for section in elf.iter_sections():
            if isinstance(section, GNUVerNeedSection):
                for _, aux in section.iter_versions():
                    versions |= {a.name for a in aux}
        needed = {
            t.needed
            for t in elf.get_section_by_name(".dynamic").iter_tags()
            if t.entry.d_tag == "DT_NEEDED"
        }
    assert versions, "no versioned glibc symbol at all: not linked against glibc?"
    too_new = []
    for v in sorted(versions):
        m = re.fullmatch(r"GLIBC_(\d+)\.(\d+)(?:\.\d+)?", v)
        if not m or (int(m.group(1)), int(m.group(2))) > GLIBC_BASELINE:
            too_new.append(v)
    assert not too_new, f"needs {too_new}, newer than GLIBC_2.17 (or not glibc)"
    assert needed <= {"libc.so.6", "libm.so.6"}, needed
    assert fmu.required_functions() <= _elf_exports(path)


# a minimal Mach-O reader: fat header, load commands, the symbol table
#: defined by the linker in every dylib (Apple's ld64 as well as zig's)
MACHO_LINKER_SYMBOLS = {"__mh_dylib_header", "___dso_handle"}
_CPU_X86_64, _CPU_ARM64 = 0x01000007, 0x0100000C
_LC_SYMTAB, _LC_LOAD_DYLIB, _LC_CODE_SIGNATURE, _LC_BUILD_VERSION = 0x2, 0xC, 0x1D, 0x32


def _macho_slices(data: bytes) -> list[bytes]:
    (magic,) = struct.unpack_from(">I", data)
    if magic == 0xCAFEBABE:
        (n,) = struct.unpack_from(">I", data, 4)
        slices = []
        for i in range(n):
            _, _, offset, size, align = struct.unpack_from(">5I", data, 8 + 20 * i)
            assert offset % (1 << align) == 0
            slices.append(data[offset : offset + size])
        return slices
    return [data]


def _macho(data: bytes) -> dict:
    magic, cputype, _, filetype, ncmds, _, _, _ = struct.unpack_from("<8I", data)
    assert magic == 0xFEEDFACF, f"not a 64-bit little-endian Mach-O: {magic:#x}"
    info: dict = {"cpu": cputype, "filetype": filetype, "dylibs": [], "exports": set()}
    info["signed"] = False
    at = 32
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, at)
        if cmd == _LC_SYMTAB:
            symoff, nsyms, stroff, _ = struct.unpack_from("<4I", data, at + 8)
            for i in range(nsyms):
                strx, ntype, _, _, _ = struct.unpack_from("<IBBHQ", data, symoff + 16 * i)
                # defined in a section, external, not private, not a debugging entry
                if ntype & 0xE0 == 0 and ntype & 0x01 and ntype & 0x0E == 0x0E and not ntype & 0x10:
                    end = data.index(b"\0", stroff + strx)
                    info["exports"].add(data[stroff + strx : end].decode())
        elif cmd == _LC_LOAD_DYLIB:
            (offset,) = struct.unpack_from("<I", data, at + 8)
            info["dylibs"].append(data[at + offset : data.index(b"\0", at + offset)].decode())
        elif cmd == _LC_CODE_SIGNATURE:
            info["signed"] = True
        elif cmd == _LC_BUILD_VERSION:
            _, minos = struct.unpack_from("<II", data, at + 8)
            info["minos"] = (minos >> 16, (minos >> 8) & 0xFF)
        at += size
    return info


@pytest.mark.parametrize(("name", "flavour"), BINARY_CASES)
def test_macos_binaries_format_and_exports(portable, name, flavour):
    fmu = portable[name][flavour]
    version = fmu.version
    if version == 3:
        slices = {
            _CPU_X86_64: _macho_slices(fmu.binary("x86_64-darwin").read_bytes()),
            _CPU_ARM64: _macho_slices(fmu.binary("aarch64-darwin").read_bytes()),
        }
        assert all(len(s) == 1 for s in slices.values()), "FMI 3: thin binaries per platform"
        infos = {cpu: _macho(s[0]) for cpu, s in slices.items()}
    else:  # one universal binary in darwin64: fmpy looks there on Intel and Apple Silicon Macs
        infos = {
            i["cpu"]: i for i in map(_macho, _macho_slices(fmu.binary("darwin64").read_bytes()))
        }
    assert set(infos) == {_CPU_X86_64, _CPU_ARM64}
    required = {f"_{f}" for f in fmu.required_functions()}
    for cpu, info in infos.items():
        assert info["filetype"] == 6, "MH_DYLIB"
        missing = required - info["exports"]
        assert not missing, f"{cpu:#x}: not exported: {sorted(missing)}"
        extra = {e for e in info["exports"] if not e.startswith(f"_fmi{version}")}
        assert extra <= MACHO_LINKER_SYMBOLS, sorted(extra)
        assert info["dylibs"] == ["/usr/lib/libSystem.B.dylib"]
        assert info["minos"] == (11, 0)
    assert infos[_CPU_ARM64]["signed"], "arm64 macOS refuses to load unsigned code"


# ------------------------------------------------------------------------------------------------
# bit equality: our C host on Linux and, under Wine, on Windows
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("testhost")
    inc = f"-I{fmi_headers_dir()}"
    flags = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", inc, str(HOST_SOURCE)]
    linux = out / "fmuhost"
    windows = out / "fmuhost.exe"
    zig = [sys.executable, "-m", "ziglang", "cc"]
    for command in (
        [find_compiler().path, *flags, "-o", str(linux), "-ldl"],
        [*zig, "-target", "x86_64-windows-gnu", "-s", *flags, "-o", str(windows)],
    ):
        result = subprocess.run(command, capture_output=True, text=True, cwd=out, timeout=600)
        assert result.returncode == 0, result.stderr
    return {"linux": linux, "windows": windows}


def _bits(x: float) -> str:
    return struct.pack(">d", x).hex()


def _run(command, fmu: _Fmu, library: str, inputs, outputs, params, to_path=str, env=None) -> bytes:
    """One host run; returns its stdout (one line of hex bits per tick)."""
    if fmu.md.modelExchange:
        flavour = f"{fmu.version}me{fmu.md.numberOfContinuousStates}"
    else:
        flavour = str(fmu.version) if fmu.version == 2 or fmu.clocked else "3f"
    args = [flavour, to_path(library), fmu.md.guid, str(N_TICKS), _bits(TS)]
    if inputs:
        file = fmu.dir / "inputs.bin"
        np.column_stack([np.asarray(v, "<f8") for v in inputs.values()]).astype("<f8").tofile(file)
        vrs = ",".join(str(fmu.vars[n].valueReference) for n in inputs)
        args.append(f"{vrs}:{to_path(str(file))}")
    else:
        args.append("-")
    args.append(",".join(str(fmu.vars[n].valueReference) for n in outputs))
    for n, value in params.items():
        v = fmu.vars[n]
        if v.type in ("Float64", "Real"):
            args.append(f"r:{v.valueReference}={_bits(float(value))}")
        elif v.type in ("Int32", "Integer"):
            args.append(f"i:{v.valueReference}={int(value)}")
        else:
            args.append(f"b:{v.valueReference}={int(bool(value))}")
    # to files, not pipes: Wine's helper processes may hold a pipe open for seconds after the
    # host has exited
    with open(fmu.dir / "stdout", "w+b") as out, open(fmu.dir / "stderr", "w+b") as err:
        result = subprocess.run(
            [*command, *args],
            stdout=out,
            stderr=err,
            stdin=subprocess.DEVNULL,
            env=env,
            timeout=600,
        )
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    assert result.returncode == 0, stderr.decode(errors="replace")[-3000:]
    assert stdout.count(b"\n") == N_TICKS
    return stdout


def _values(stdout: bytes) -> np.ndarray:
    rows = [[int(h, 16) for h in line.split()] for line in stdout.decode().splitlines()]
    return np.array(rows, dtype=np.uint64).view(np.float64)


def _case(name: str, signals: dict[str, np.ndarray]) -> tuple[dict, list[str], dict]:
    """(inputs, outputs, parameters) of a model's run; inputs from the upstream model's run."""
    t = np.arange(N_TICKS) * TS
    if name == "Excitation":
        return {}, ["Iref2"], {"seed": 5, "rms": 3.5}
    if name == "Plant":
        return {"Iref2": signals["Iref2"]}, PLANT_OUT, {"noise_std": 2e-5, "seed": 11}
    if name == "Observer":
        inputs = {
            "Iref2": signals["Iref2"],
            "q2m": signals["q2m"],
            "tau_pred": 0.05 * np.sin(2 * np.pi * 1.3 * t),
            "d_hat": 0.02 * np.cos(2 * np.pi * 0.7 * t),
        }
        return inputs, OBSERVER_OUT, {}
    return {"e": signals["e"]}, ["d_hat"], {}


@pytest.fixture(scope="module")
def linux_runs(portable, hosts) -> dict:
    """{(name, version): stdout} of the Linux host on the zig-built Linux binaries, each model
    fed with the FMI 2 outputs of the one before it, and the cases run."""
    if not (sys.platform.startswith("linux") and platform.machine() == "x86_64"):
        pytest.skip("the runs need an x86_64 Linux machine (the reference platform)")
    signals: dict[str, np.ndarray] = {}
    runs = {}
    for name in NAMES:
        inputs, outputs, params = _case(name, signals)
        for version in VERSIONS:
            fmu = portable[name][version]
            library = str(fmu.binary(FOLDERS_LINUX[fmu.version]))
            runs[name, version] = _run([hosts["linux"]], fmu, library, inputs, outputs, params)
        values = _values(runs[name, 2])
        signals.update({n: values[:, i] for i, n in enumerate(outputs)})
    assert np.ptp(signals["d_hat"]) > 0 and np.ptp(signals["q2m"]) > 0  # not trivially zero
    return {"runs": runs, "signals": signals}


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_prints_the_same_bits_as_fmi2(linux_runs, name):
    assert linux_runs["runs"][name, 3] == linux_runs["runs"][name, 2]
    assert linux_runs["runs"][name, FMI3_FIXED] == linux_runs["runs"][name, 2]


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", NAMES)
def test_zig_linux_binary_equals_gcc_host_build(linux_runs, host_only, hosts, name, version):
    inputs, outputs, params = _case(name, linux_runs["signals"])
    fmu = host_only[name][version]
    library = str(fmu.binary(FOLDERS_LINUX[fmu.version]))
    got = _run([hosts["linux"]], fmu, library, inputs, outputs, params)
    assert got == linux_runs["runs"][name, version]


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    """A command prefix running Windows programs: Wine in a fresh prefix, its server kept alive
    for the module (so that no lingering server holds our pipes) and stopped afterwards."""
    wine = shutil.which("wine") or shutil.which("wine64")
    if wine is None and Path("/usr/lib/wine/wine64").is_file():
        wine = "/usr/lib/wine/wine64"
    if wine is None:
        reason = "wine is not installed (apt-get install -y wine64)"
        if _ci():
            pytest.fail(f"{reason}: .ci/run installs it")
        pytest.skip(reason)
    prefix = tmp_path_factory.mktemp("wine") / "prefix"
    env = {
        **os.environ,
        "WINEPREFIX": str(prefix),
        "WINEDEBUG": "-all",
        "WINEDLLOVERRIDES": "mscoree,mshtml=",
    }
    env.pop("DISPLAY", None)
    server = shutil.which("wineserver") or str(Path(wine).with_name("wineserver"))
    t0 = time.perf_counter()
    subprocess.run(
        [server, "-p"],
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout=120,
    )
    log = prefix.with_name("boot.log")
    with open(log, "w+b") as out:  # a file, not a pipe (see _run)
        boot = subprocess.run(
            [wine, "cmd", "/c", "echo", "wine-ok"],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            timeout=600,
        )
    print(f"wine prefix created in {time.perf_counter() - t0:.1f} s")
    assert b"wine-ok" in log.read_bytes(), (boot.returncode, log.read_text(errors="replace"))
    try:
        yield {"command": [wine], "env": env}
    finally:
        subprocess.run([server, "-k"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(prefix, ignore_errors=True)  # some 700 MB


def _windows_path(path: str) -> str:
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", NAMES)
def test_windows_dll_under_wine_prints_the_linux_bits(
    linux_runs, portable, hosts, wine, name, version
):
    inputs, outputs, params = _case(name, linux_runs["signals"])
    fmu = portable[name][version]
    library = str(fmu.binary(FOLDERS_WIN[fmu.version]))
    command = [*wine["command"], str(hosts["windows"])]
    got = _run(command, fmu, library, inputs, outputs, params, _windows_path, wine["env"])
    assert got == linux_runs["runs"][name, version]


@pytest.mark.parametrize("version", ME_VERSIONS)
def test_me_plant_under_the_cs_plants_rk4_prints_the_cs_plant_bits(
    linux_runs, portable, hosts, wine, version
):
    """The ME Plant integrated by the host with RK4 at h = Ts/8 and its time events (the tick,
    the delayed current switch) gives the CS Plant's bits: on Linux and, the Windows DLL,
    under Wine."""
    inputs, outputs, params = _case("Plant", linux_runs["signals"])
    fmu = portable[ME][version]
    expected = linux_runs["runs"]["Plant", 2]
    library = str(fmu.binary(FOLDERS_LINUX[version]))
    assert _run([hosts["linux"]], fmu, library, inputs, outputs, params) == expected
    library = str(fmu.binary(FOLDERS_WIN[version]))
    command = [*wine["command"], str(hosts["windows"])]
    got = _run(command, fmu, library, inputs, outputs, params, _windows_path, wine["env"])
    assert got == expected


def _two_axis_case(name: str, signals: dict[str, np.ndarray]) -> tuple[dict, list[str], dict]:
    """(inputs, outputs, parameters) with both axes moving (issue 18): the Excitation's sweep,
    the Plant's 8 states with arm gravity (fx_sin/fx_cos of the arm angles) and link Coulomb."""
    sweep = Axis3SweepConfig(segment=0.5, seed=3)
    if name == "Excitation":
        return {}, ["Iref2", "Iref3"], excitation_parameters(ExcitationConfig(seed=5), sweep)
    inputs = {"Iref2": signals["Iref2"], "Iref3": Axis3Sweep(sweep).current(np.arange(N_TICKS))}
    params = {"axis3_moving": True, "g": 9.80665, "beta_lc22": 0.5}
    return inputs, [*PLANT_OUT, "q3m", "dq3m"], params


@pytest.mark.parametrize("name", ["Excitation", "Plant"])
def test_two_axis_windows_dll_under_wine_prints_the_linux_bits(
    linux_runs, portable, hosts, wine, name
):
    """The axis-3 sweep and the two-axis plant (FMI 2) compute the same bits on Windows."""
    inputs, outputs, params = _two_axis_case(name, linux_runs["signals"])
    fmu = portable[name][2]
    linux = _run([hosts["linux"]], fmu, str(fmu.binary(FOLDERS_LINUX[2])), inputs, outputs, params)
    assert np.ptp(_values(linux)[:, -1]) > 0  # Iref3 / dq3m: axis 3 really moves
    command = [*wine["command"], str(hosts["windows"])]
    library = str(fmu.binary(FOLDERS_WIN[2]))
    got = _run(command, fmu, library, inputs, outputs, params, _windows_path, wine["env"])
    assert got == linux

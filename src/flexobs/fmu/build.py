"""Builds the native FMUs: FMI 3.0 and FMI 2.0 Co-Simulation, binary and source, per model.

Each ``fmus/<name>/`` with a ``description.toml`` and a ``model.c`` becomes one FMU per flavour
of :data:`FLAVOURS`: ``<out>/fmi3/<Name>.fmu`` (FMI 3.0, input Clock ``tick``),
``<out>/fmi2/<Name>.fmu`` (FMI 2.0, fixed step Ts) and ``<out>/fmi3-fixed/<Name>.fmu`` (FMI 3.0
without clocks, fixed step of whole ticks, for importers that drive no clocks).  All are compiled
from the same model file and the shared framework in ``fmus/common/``; only the FMI front end
differs (``fmi3_api.c``, with or without clocks, or ``fmi2_api.c``), so the flavours compute
bit-identical numbers.

Portable by default: when the ``ziglang`` package is installed, every FMU carries binaries for
all of :data:`CROSS_TARGETS` (Linux x86_64 against glibc 2.17, Windows x86_64, macOS x86_64 and
arm64), cross-compiled with ``zig cc`` in the folders each FMI version prescribes (FMI 3:
``x86_64-linux``, ``x86_64-windows``, ``x86_64-darwin``, ``aarch64-darwin``; FMI 2: ``linux64``,
``win64`` and ``darwin64``, the latter a universal Mach-O with both macOS slices, since FMI 2
has no arm64 folder and importers such as fmpy look in ``darwin64`` on every Mac).
``cross=False`` builds the host platform only, with the system compiler
(:func:`flexobs.toolchain.find_compiler`: ``$CC``, else gcc, cc or clang).

Every FMU also carries its ``sources/`` (framework, model, generated ``model_vars.[ch]`` and
``buildDescription.xml``; the FMI 2 flavour lists them in ``<SourceFiles>`` as well), so an
importer on another platform can rebuild it, e.g. with ``fmpy compile``.  The FMI headers are
not shipped: they are taken from the installed fmpy package at build time, and every importer
supplies its own.

A build is skipped when a hash of everything that goes into the FMU (sources, generated files,
compiler commands and versions, FMI headers) equals the one stored beside it.  Cross-compiled
binaries are also kept in a small content-addressed cache (:func:`binary_cache_dir`), so that
rebuilding unchanged sources elsewhere (e.g. in every test's temporary directory) costs no
compilation.  This module compiles and packages; it never runs a simulation.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from flexobs.data import shipped_folder
from flexobs.errors import FMUError
from flexobs.fmu.codegen_c import c_header, c_table, make_token
from flexobs.fmu.model_xml import build_description_xml, model_description_xml
from flexobs.fmu.spec import ModelSpec, load_model
from flexobs.outputs import write_atomic
from flexobs.toolchain import (
    COMPILE_FLAGS,
    cache_dir,
    cache_load,
    cache_store,
    find_compiler,
    private_dir,
)

__all__ = [
    "COMPILE_FLAGS",
    "CROSS_TARGETS",
    "FLAVOURS",
    "FMI3_FIXED",
    "FlavourPlan",
    "Flavour",
    "Target",
    "binary_cache_dir",
    "build_fmus",
    "cs_plans",
    "cross_available",
    "common_dir",
    "discover_models",
    "execute_plans",
    "fmi_headers_dir",
    "fmus_root",
    "universal_macho",
]

# the compile flags are flexobs.toolchain.COMPILE_FLAGS, shared with the native tick loop

#: Only libm; -z defs turns a missing model callback into a build error, not a load error.
LINK_FLAGS: tuple[str, ...] = (("-Wl,-z,defs",) if sys.platform.startswith("linux") else ()) + (
    "-lm",
)


def _one_unit(c_files: list[str]) -> list[str]:
    """The sources as one translation unit: each but the last is ``-include``d into the last
    (gcc and clang search the working directory, the FMU's sources/, first). The compiler can
    then inline the framework and the model into the FMI entry points: a tick of the clocked
    system costs ~10 % less. The FMU's sources/ stay the separate files."""
    return [a for f in c_files[:-1] for a in ("-include", f)] + c_files[-1:]


@dataclass(frozen=True)
class Target:
    """One platform of a portable build."""

    zig: str  #: ``zig cc -target``
    fmi3: str  #: FMI 3 platform tuple: the folder under ``binaries/``
    fmi2: str  #: FMI 2 folder under ``binaries/`` (shared by both macOS slices: universal)
    extension: str  #: of the shared library
    flags: tuple[str, ...] = ()  #: beyond COMPILE_FLAGS; ``{library}`` is the library's name


#: The platforms of a portable build.  Linux against glibc 2.17 (the manylinux2014 baseline);
#: Windows with no PDB (``-s``: also makes the DLL independent of the build directory); macOS
#: 11.0 (the first with arm64), with a relocatable install name instead of the build path.
CROSS_TARGETS: tuple[Target, ...] = (
    Target("x86_64-linux-gnu.2.17", "x86_64-linux", "linux64", ".so", ("-Wl,-z,defs",)),
    Target("x86_64-windows-gnu", "x86_64-windows", "win64", ".dll", ("-s",)),
    Target(
        "x86_64-macos.11.0",
        "x86_64-darwin",
        "darwin64",
        ".dylib",
        ("-Wl,-install_name,@rpath/{library}",),
    ),
    Target(
        "aarch64-macos.11.0",
        "aarch64-darwin",
        "darwin64",
        ".dylib",
        ("-Wl,-install_name,@rpath/{library}",),
    ),
)
#: zig emits DWARF by default, with the build directory in it: off, like gcc without -g.
_ZIG_FLAGS = ("-g0",)
_CACHE_MAX_ENTRIES = 600  # about 100 MB of binaries; the least recently used go first


@dataclass(frozen=True)
class Flavour:
    """One native flavour: a folder of the build, its FMI version and front end."""

    folder: str  #: under the output folder, e.g. ``fmi3``
    fmi_version: int  #: 2 or 3: the front end ``fmi<v>_api.c`` and the ``binaries/`` folders
    clocks: bool  #: FMI 3 with the input Clock ``tick``; False: no clocks, a step of whole ticks

    @property
    def token_salt(self) -> bytes:
        """Mixed into the instantiation token, so that an FMI 3 binary refuses the description
        (and the FMU states) of the other FMI 3 flavour; FMI 3 with clocks and FMI 2 share theirs
        (their states differ by FMI version)."""
        return b"" if self.clocks or self.fmi_version == 2 else self.folder.encode()


#: The key of the FMI 3.0 flavour without clocks in :data:`FLAVOURS` and :func:`build_fmus`.
FMI3_FIXED = "fmi3-fixed"
#: The native flavours by their key in :func:`build_fmus` (its ``fmi_versions`` and result).
FLAVOURS: dict[int | str, Flavour] = {
    3: Flavour("fmi3", 3, clocks=True),
    2: Flavour("fmi2", 2, clocks=False),
    FMI3_FIXED: Flavour(FMI3_FIXED, 3, clocks=False),
}

#: the framework every flavour compiles (fmus/common/; the FMI front end is added per flavour)
_FRAMEWORK_FILES = (
    "fmu_model.h",
    "fmu_core.h",
    "fmu_internal.h",
    "fmu_core.c",
    "fmu_log.c",
    "fmu_time.c",
    "fmu_registry.c",
    "fmu_access.c",
    "fmu_step.c",
    "fmu_state.c",
    "fmu_me.c",
    "fmu_packed.c",
)
_GENERATED_FILES = ("model_vars.h", "model_vars.c")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed, so that identical inputs give identical archives


def fmus_root() -> Path:
    """The installed ``fmus/`` folder (package data ``flexobs.data.fmus``)."""
    root = shipped_folder("fmus")
    if not (root / "common").is_dir():
        raise FMUError(f"{root}: no common/ here; the flexobs installation is incomplete")
    return root


def common_dir() -> Path:
    """``fmus/common/``: the shared C framework."""
    return fmus_root() / "common"


def fmi_headers_dir() -> Path:
    """The FMI 2.0 / 3.0 headers of the installed fmpy package (never committed here)."""
    try:
        import fmpy
    except ImportError as e:  # pragma: no cover - fmpy is a dependency
        raise FMUError(f"fmpy is needed for the FMI headers: {e}") from None
    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi3Functions.h").is_file() or not (path / "fmi2Functions.h").is_file():
        raise FMUError(f"{path}: the FMI headers fmi2Functions.h / fmi3Functions.h are missing")
    return path


def discover_models(root: Path | None = None) -> list[Path]:
    """Every ``fmus/<name>/`` that has a ``description.toml``, sorted by name."""
    root = fmus_root() if root is None else Path(root)
    return sorted(p.parent for p in root.glob("*/description.toml"))


def _platform() -> tuple[str, str, str]:
    """(FMI 2 platform folder, FMI 3 platform tuple, shared-library extension), as fmpy has them."""
    import fmpy

    return fmpy.platform, fmpy.platform_tuple, fmpy.sharedLibraryExtension


def cross_available() -> bool:
    """Whether the ``ziglang`` package (``python -m ziglang cc``) is installed."""
    return importlib.util.find_spec("ziglang") is not None


@functools.lru_cache(maxsize=1)
def _zig() -> tuple[tuple[str, ...], str]:
    """(command prefix of ``zig cc``, zig version); the version is part of the build hash."""
    zig = (sys.executable, "-m", "ziglang")
    try:
        out = subprocess.run(
            [*zig, "version"], capture_output=True, text=True, check=True, timeout=120
        )
    except (OSError, subprocess.SubprocessError) as e:
        raise FMUError(f"python -m ziglang version failed: {e}") from None
    return (*zig, "cc"), out.stdout.strip()


def binary_cache_dir() -> Path | None:
    """Where cross-compiled binaries are cached by the hash of all their inputs.

    ``$FLEXOBS_BUILD_CACHE`` if set (empty or ``0``: no cache), else ``binaries/`` in the
    user's cache folder (:func:`flexobs.toolchain.cache_dir`, by default
    ``~/.cache/flexobs/binaries``).  An entry is a pure function of its key (sources, command,
    zig version, FMI headers), so the cache can be deleted at any time;
    ``build_fmus(..., force=True)`` bypasses it.
    """
    setting = os.environ.get("FLEXOBS_BUILD_CACHE")
    if setting is not None:
        return None if setting.strip() in ("", "0") else Path(setting)
    return cache_dir() / "binaries"


def _cache_get(key: str, dest: Path) -> bool:
    """Copies the cached binary ``key`` to ``dest`` if the cache holds it intact."""
    cache = binary_cache_dir()
    if cache is None:
        return False
    try:
        data = cache_load(private_dir(cache) / key)
        if data is None:
            return False
        dest.write_bytes(data)
        os.utime(cache / key)  # least recently used goes first
    except (OSError, FMUError):
        return False
    return True


def _cache_put(key: str, src: Path) -> None:
    cache = binary_cache_dir()
    if cache is None:
        return
    try:
        cache_store(private_dir(cache) / key, src.read_bytes())
        entries = sorted(
            (p for p in cache.iterdir() if not p.name.startswith(".") and p.suffix != ".sha256"),
            key=lambda p: p.stat().st_mtime,
        )
        for old in entries[: max(0, len(entries) - _CACHE_MAX_ENTRIES)]:
            old.unlink(missing_ok=True)
            old.with_name(old.name + ".sha256").unlink(missing_ok=True)
    except (OSError, FMUError):  # a cache is an optimisation: never fail a build for it
        pass


_MACHO_64 = 0xFEEDFACF
_FAT_MAGIC = 0xCAFEBABE
_FAT_ALIGN = 14  # 16 KiB, the arm64 page size (lipo's choice)


def universal_macho(slices: Sequence[bytes]) -> bytes:
    """A universal ("fat") Mach-O of thin 64-bit slices, as ``lipo -create`` writes it."""
    header = struct.pack(">II", _FAT_MAGIC, len(slices))
    arches = b""
    body = b""
    offset = 1 << _FAT_ALIGN
    for data in slices:
        magic, cputype, cpusubtype = struct.unpack_from("<III", data)
        if magic != _MACHO_64:
            raise FMUError("universal_macho: a slice is not a thin 64-bit Mach-O")
        arches += struct.pack(">IIIII", cputype, cpusubtype, offset, len(data), _FAT_ALIGN)
        body += b"\0" * (offset - (1 << _FAT_ALIGN) - len(body)) + data
        offset = -(-(offset + len(data)) // (1 << _FAT_ALIGN)) << _FAT_ALIGN
    head = header + arches
    return head + b"\0" * ((1 << _FAT_ALIGN) - len(head)) + body


def _resolve_models(models: Iterable[str | os.PathLike[str]] | None) -> list[Path]:
    if models is None:
        models = discover_models()
        if not models:
            raise FMUError(f"{fmus_root()}: no fmus/<name>/description.toml found")
    dirs = []
    for entry in models:
        text = os.fspath(entry)
        candidate = Path(text)
        if isinstance(entry, str) and os.sep not in text and "/" not in text:
            named = fmus_root() / text
            if named.is_dir():
                candidate = named
        if not (candidate / "description.toml").is_file():
            raise FMUError(f"{candidate}: not a model directory (no description.toml)")
        if not (candidate / "model.c").is_file():
            raise FMUError(f"{candidate}: no model.c")
        dirs.append(candidate.resolve())
    return dirs


def _sources(spec: ModelSpec, fmi_version: int) -> dict[str, bytes]:
    """The files of ``sources/`` except the generated ones, by name (a flat directory)."""
    common = common_dir()
    other = 2 if fmi_version == 3 else 3
    files: dict[str, bytes] = {}
    names = [*_FRAMEWORK_FILES, f"fmi{fmi_version}_api.c"]
    # further shared helpers (e.g. a small linear-algebra header) travel along; the other FMI
    # version's front end does not
    for p in sorted(common.iterdir()):
        if (
            p.suffix in (".c", ".h")
            and p.name not in names
            and not p.name.startswith(f"fmi{other}_")
        ):
            names.append(p.name)
    for name in names:
        path = common / name
        if not path.is_file():
            raise FMUError(f"{path}: framework file missing")
        files[name] = path.read_bytes()
    for path in spec.source_files:
        if path.name in files or path.name in _GENERATED_FILES:
            raise FMUError(f"{path}: clashes with a framework or generated file of the same name")
        files[path.name] = path.read_bytes()
    return files


def _token(spec: ModelSpec, flavour: Flavour | None = None) -> str:
    """The instantiation token: a hash of the description, of every source file and of the
    flavour's :attr:`~Flavour.token_salt` (none without a flavour)."""
    parts = [(spec.directory / "description.toml").read_bytes()]
    for p in (*spec.source_files, *sorted(common_dir().glob("*.[ch]"))):
        parts += [p.name.encode(), p.read_bytes()]
    if flavour is not None and flavour.token_salt:
        parts.append(flavour.token_salt)
    return make_token(parts)


def _write_zip(path: Path, root: Path) -> None:
    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for file in sorted(p for p in root.rglob("*") if p.is_file()):
                info = zipfile.ZipInfo(file.relative_to(root).as_posix(), _ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o755 if file.suffix in (".so", ".dylib", ".dll") else 0o644
                info.external_attr <<= 16
                zf.writestr(info, file.read_bytes())

    write_atomic(path, write)


@dataclass
class _Compile:
    """One compiler run of ``command`` in ``cwd``, writing ``output``."""

    label: str
    command: list[str]
    cwd: Path
    output: Path
    cache_key: str | None  # cross builds: key into binary_cache_dir()
    force: bool

    def run(self) -> None:
        self.output.parent.mkdir(parents=True, exist_ok=True)
        if self.cache_key and not self.force and _cache_get(self.cache_key, self.output):
            return
        try:
            result = subprocess.run(
                self.command, cwd=self.cwd, capture_output=True, text=True, timeout=900
            )
        except (OSError, subprocess.SubprocessError) as e:
            raise FMUError(f"{self.label}: running {self.command[0]} failed: {e}") from None
        if result.returncode != 0:
            raise FMUError(
                f"{self.label}: compilation failed (exit status {result.returncode}):\n"
                f"{result.stderr.strip() or result.stdout}"
            )
        if self.cache_key:
            _cache_put(self.cache_key, self.output)


@dataclass
class _Plan:
    """One FMU to be (re)built: its archive tree under ``root``, compiles, then packaging."""

    fmu_path: Path
    hash_path: Path
    fingerprint: str
    root: Path  # the archive's tree (sources/ and modelDescription.xml written already)
    compiles: list[_Compile]
    # binaries/<folder>/<library> -> the compile outputs it is made of (2: universal Mach-O)
    binaries: dict[str, list[Path]]


def _host_compiles(
    label: str, src: Path, scratch: Path, library: str, fmi_version: int, force: bool
) -> tuple[dict, list[_Compile], dict[str, list[Path]]]:
    platform2, platform3, _ = _platform()
    platform = platform3 if fmi_version == 3 else platform2
    compiler = find_compiler()
    cc, cc_version = compiler.path, compiler.version
    headers = fmi_headers_dir()
    c_files = sorted(p.name for p in src.glob("*.c"))
    output = scratch / platform / library
    command = [cc, *COMPILE_FLAGS, "-I.", f"-I{headers}", *_one_unit(c_files), "-o", str(output)]
    command += LINK_FLAGS
    manifest = {
        "command": [c if c != str(output) else library for c in command if c != f"-I{headers}"],
        "compiler": cc_version,
        "platform": platform,
    }
    job = _Compile(label, command, src, output, None, force)
    return manifest, [job], {f"{platform}/{library}": [output]}


def _cross_compiles(
    label: str,
    src: Path,
    scratch: Path,
    identifier: str,
    fmi_version: int,
    inputs_hash: str,
    force: bool,
) -> tuple[dict, list[_Compile], dict[str, list[Path]]]:
    zig_cc, zig_version = _zig()
    headers = fmi_headers_dir()
    c_files = sorted(p.name for p in src.glob("*.c"))
    manifest: dict = {"compiler": f"zig {zig_version}", "targets": {}}
    jobs = []
    binaries: dict[str, list[Path]] = {}
    for target in CROSS_TARGETS:
        library = f"{identifier}{target.extension}"
        flags = [f.format(library=library) for f in target.flags]
        output = scratch / target.zig / library
        command = [*zig_cc, "-target", target.zig, *COMPILE_FLAGS, *_ZIG_FLAGS, *flags]
        command += ["-I.", f"-I{headers}", *_one_unit(c_files), "-o", str(output), "-lm"]
        # what the binary depends on, without paths of this machine or build
        portable = ["zig", "cc", *command[len(zig_cc) :]]
        portable = [c for c in portable if c != f"-I{headers}"]
        portable = [library if c == str(output) else c for c in portable]
        manifest["targets"][target.zig] = portable
        key = hashlib.sha256(
            json.dumps([inputs_hash, zig_version, portable], sort_keys=True).encode()
        ).hexdigest()
        jobs.append(_Compile(f"{label} [{target.zig}]", command, src, output, key, force))
        folder = target.fmi3 if fmi_version == 3 else target.fmi2
        binaries.setdefault(f"{folder}/{library}", []).append(output)
    return manifest, jobs, binaries


def _plan(
    spec: ModelSpec,
    fmi_version: int,
    generated: dict[str, bytes],
    out_dir: Path,
    force: bool,
    cross: bool,
    work: Path,
    folder: str,
    describe: Callable[[Sequence[str]], bytes],
) -> _Plan | Path:
    """Everything up to compiling; the path of the FMU if it is up to date.  ``folder``: of
    ``out_dir``; ``describe``: the modelDescription.xml from the names of the C sources."""
    headers = fmi_headers_dir()
    sources = {**_sources(spec, fmi_version), **generated}
    c_files = sorted(n for n in sources if n.endswith(".c"))
    sources["buildDescription.xml"] = build_description_xml(spec, c_files)
    model_description = describe(c_files)

    inputs = {
        "files": {n: hashlib.sha256(b).hexdigest() for n, b in sorted(sources.items())},
        "headers": {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(headers.glob(f"fmi{fmi_version}*.h"))
        },
    }
    inputs_hash = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()

    root = work / f"{spec.name}-{folder}"
    src = root / "fmu" / "sources"
    src.mkdir(parents=True)
    for name, content in sources.items():
        (src / name).write_bytes(content)
    (root / "fmu" / "modelDescription.xml").write_bytes(model_description)
    label = f"{spec.name} ({folder})"
    # compile exactly the shipped sources/, so that the source FMU is known to build
    if cross:
        manifest, jobs, binaries = _cross_compiles(
            label, src, root / "out", spec.identifier, fmi_version, inputs_hash, force
        )
    else:
        library = f"{spec.identifier}{_platform()[2]}"
        manifest, jobs, binaries = _host_compiles(
            label, src, root / "out", library, fmi_version, force
        )
    manifest.update(inputs)
    manifest["modelDescription.xml"] = hashlib.sha256(model_description).hexdigest()
    fingerprint = hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()

    target_dir = out_dir / folder
    fmu_path = target_dir / f"{spec.name}.fmu"
    hash_path = target_dir / f"{spec.name}.fmu.sha256"
    if not force and fmu_path.is_file() and hash_path.is_file():
        if hash_path.read_text().strip() == fingerprint:
            return fmu_path
    return _Plan(fmu_path, hash_path, fingerprint, root / "fmu", jobs, binaries)


def _package(plan: _Plan) -> Path:
    for name, parts in plan.binaries.items():
        dest = plan.root / "binaries" / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        if len(parts) == 1:
            shutil.copyfile(parts[0], dest)
        else:
            dest.write_bytes(universal_macho([p.read_bytes() for p in parts]))
    plan.fmu_path.parent.mkdir(parents=True, exist_ok=True)
    _write_zip(plan.fmu_path, plan.root)
    write_atomic(plan.hash_path, (plan.fingerprint + "\n").encode())
    return plan.fmu_path


def build_fmus(
    out_dir: str | os.PathLike[str],
    models: Iterable[str | os.PathLike[str]] | None = None,
    fmi_versions: Sequence[int | str] = (3, 2, FMI3_FIXED),
    force: bool = False,
    cross: bool | None = None,
    jobs: int | None = None,
) -> dict[str, dict[int | str, Path]]:
    """Builds ``out_dir/<flavour folder>/<Name>.fmu`` per model and flavour.

    Args:
        out_dir: where the ``fmi3/``, ``fmi2/`` and ``fmi3-fixed/`` folders go (created if
            needed).
        models: model directories, or names of directories under ``fmus/``; ``None`` builds
            every ``fmus/<name>/`` with a ``description.toml``.
        fmi_versions: flavours, any keys of :data:`FLAVOURS`: 3 (FMI 3.0 with the input Clock
            ``tick``), 2 (FMI 2.0) and ``"fmi3-fixed"`` (FMI 3.0 without clocks).
        force: rebuild (and recompile, bypassing the binary cache) even if the stored input
            hash says the FMU is up to date.
        cross: ``True``: binaries for every platform of :data:`CROSS_TARGETS`, cross-compiled
            with ``zig cc`` (the ziglang package); ``False``: for this platform only, with the
            system compiler (``$CC``, default gcc); ``None`` (default): ``True`` if ziglang is
            installed.
        jobs: compilations at once (:func:`execute_plans`); ``None``: one per CPU.

    Returns:
        ``{model name: {flavour key: path of the .fmu}}``.

    Raises:
        FMUError: an invalid description (all problems listed), a missing file, a missing
            ziglang with ``cross=True``, or a compiler error (with the compiler's message).
    """
    return execute_plans(out_dir, cs_plans(models, fmi_versions), force, cross, jobs)


def cs_plans(
    models: Iterable[str | os.PathLike[str]] | None = None,
    fmi_versions: Sequence[int | str] = (3, 2, FMI3_FIXED),
) -> list[FlavourPlan]:
    """What :func:`build_fmus` builds (its arguments), for :func:`execute_plans`: the
    Co-Simulation flavours of each model, checked descriptions, nothing compiled yet."""
    versions = tuple(dict.fromkeys(fmi_versions))
    if not versions or any(v not in FLAVOURS for v in versions):
        raise FMUError(
            f"fmi_versions must be drawn from {tuple(FLAVOURS)}, got {tuple(fmi_versions)}"
        )
    plans: list[FlavourPlan] = []
    for directory in _resolve_models(models):
        spec = load_model(directory)
        if any(p.spec.name == spec.name for p in plans):
            raise FMUError(f"{directory}: a second model named {spec.name!r}")
        for v in versions:
            flavour = FLAVOURS[v]
            token = _token(spec, flavour)
            generated = {
                "model_vars.h": c_header(spec, token, fmi3_clocks=flavour.clocks).encode(),
                "model_vars.c": c_table(spec).encode(),
            }

            def describe(files: Sequence[str], spec=spec, f=flavour, token=token) -> bytes:
                return model_description_xml(spec, f.fmi_version, token, files, f.clocks)

            plans.append(
                FlavourPlan(spec, v, flavour.fmi_version, generated, flavour.folder, describe)
            )
    return plans


class FlavourPlan(NamedTuple):
    """What :func:`execute_plans` builds of one model in one flavour."""

    spec: ModelSpec
    key: int | str  #: its key in the result: a :data:`FLAVOURS` key, or an FMI version (ME)
    fmi_version: int  #: 2 or 3: the FMI headers and the ``binaries/`` folders
    generated: dict[str, bytes]  #: the generated sources (``model_vars.[ch]``)
    folder: str  #: under the output folder, e.g. ``fmi3-fixed``
    describe: Callable[[Sequence[str]], bytes]  #: modelDescription.xml from the C file names


def _kept_portable(args: tuple, work: Path, f: FlavourPlan) -> Path | None:
    """The FMU of ``f`` if a portable build made it and it is up to date, else None (also when
    zig fails: the host build that follows then reports any problem of the description)."""
    try:
        plan = _plan(*args, True, work, f.folder, f.describe)
    except FMUError:
        return None
    return plan if isinstance(plan, Path) else None


def execute_plans(
    out_dir: str | os.PathLike[str],
    flavours: Sequence[FlavourPlan],
    force: bool = False,
    cross: bool | None = None,
    jobs: int | None = None,
    keep_portable: bool = False,
) -> dict[str, dict[int | str, Path]]:
    """Compiles and packages the FMUs of ``flavours`` that are not up to date;
    ``{model name: {key: path}}``.  Shared by every flavour (CS, Model Exchange).

    The compilations are independent: they run in a pool of ``jobs`` threads (each waits on
    its compiler's process), by default one per CPU; every output is the same byte for byte
    whatever ``jobs`` is, since each compile writes its own file and the packaging runs after
    all of them, in the flavours' order. ``keep_portable`` (with ``cross=False``): an FMU that
    a portable build made and that is up to date is kept as it is (it also runs here), rather
    than replaced by a host-only one."""
    if jobs is not None and not (isinstance(jobs, int) and 1 <= jobs <= 1024):
        raise FMUError(f"jobs = {jobs!r} must be an integer in 1..1024")
    cross = cross_available() if cross is None else bool(cross)
    if cross and not cross_available():
        raise FMUError(
            "cross-compilation needs the ziglang package (pip install ziglang); "
            "build_fmus(..., cross=False) builds for this platform only"
        )
    out = Path(out_dir)
    for field in ("key", "folder"):  # two plans of one FMU would overwrite each other
        names = [(f.spec.name, getattr(f, field)) for f in flavours]
        if len(set(names)) < len(names):
            raise FMUError(f"a model is planned twice under one {field}: {names}")
    results: dict[str, dict[int | str, Path]] = {}
    with ExitStack() as stack:
        work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="flexobs-build-")))
        plans: list[tuple[str, int | str, _Plan | Path]] = []
        portable = keep_portable and not cross and not force and cross_available()
        for f in flavours:
            results.setdefault(f.spec.name, {})
            args = (f.spec, f.fmi_version, f.generated, out, force)
            plan = _kept_portable(args, work / "portable", f) if portable else None
            if plan is None:
                plan = _plan(*args, cross, work, f.folder, f.describe)
            plans.append((f.spec.name, f.key, plan))
        compiles = [job for *_, plan in plans if isinstance(plan, _Plan) for job in plan.compiles]
        if compiles:
            workers = min(len(compiles), jobs or os.cpu_count() or 1)
            with ThreadPoolExecutor(max_workers=workers) as pool:
                for future in [pool.submit(job.run) for job in compiles]:
                    future.result()  # the first failure, in build order
        for name, v, plan in plans:
            results[name][v] = _package(plan) if isinstance(plan, _Plan) else plan
    return results

"""Exported libraries on a microcontroller (issue 29 item 2): Debian's ``gcc-arm-none-eabi``
compiles each library for a Cortex-M7 (double-precision FPU) and, in float32, for a Cortex-M4F
(single-precision FPU only), with the strict flags; ``arm-none-eabi-size -A`` gives the object's
code (.text), constant tables (.rodata) and mutable data (.data, .bss: 0, since all state is
the caller's).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from flexobs.errors import FlexobsError
from flexobs.export import ExportDesign, default_prefix, export_c, write_files
from flexobs.export.runner import STRICT_FLAGS
from flexobs.model.params import PlantParams

__all__ = [
    "TARGETS",
    "ARM_CC",
    "TargetSize",
    "compile_for",
    "section_sizes",
    "cortex_m_sizes",
    "format_sizes",
]

ARM_CC = "arm-none-eabi-gcc"
#: (name, precision, flags)
M7 = ("-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16")
M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
TARGETS = (("cortex-m7", "double", M7), ("cortex-m7", "float", M7), ("cortex-m4f", "float", M4F))


@dataclass(frozen=True)
class TargetSize:
    variant: str
    target: str
    real: str
    text: int  # code [bytes]
    rodata: int  # the design's tables and the math's constants [bytes]
    data: int  # .data + .bss [bytes]


def compile_for(source: Path, flags: Sequence[str], cc: str = ARM_CC) -> Path:
    """``source`` compiled (-c) with STRICT_FLAGS and ``flags``; the object file."""
    obj = source.with_suffix(".o")
    cmd = [cc, *STRICT_FLAGS, *flags, "-c", source.name, "-o", obj.name]
    r = subprocess.run(cmd, cwd=source.parent, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise FlexobsError(f"{cc} {' '.join(flags)} {source.name}: {r.stderr.strip()}")
    return obj


def section_sizes(obj: Path, size: str = "arm-none-eabi-size") -> dict[str, int]:
    """Bytes per section kind of ``obj``: text, rodata, data (data and bss)."""
    r = subprocess.run([size, "-A", str(obj)], capture_output=True, text=True, timeout=60)
    if r.returncode != 0:
        raise FlexobsError(f"{size} -A {obj.name}: {r.stderr.strip()}")
    out = {"text": 0, "rodata": 0, "data": 0}
    for line in r.stdout.splitlines():
        f = line.split()
        if len(f) < 2 or not f[1].isdigit() or not f[0].startswith("."):
            continue
        name = f[0]
        kind = next((k for k in ("text", "rodata", "data", "bss") if name.startswith("." + k)), "")
        if kind:
            out["data" if kind == "bss" else kind] += int(f[1])
    return out


def cortex_m_sizes(designs: Sequence[ExportDesign], params: PlantParams) -> list[TargetSize] | None:
    """Sizes of every design on every target; None without arm-none-eabi-gcc."""
    if shutil.which(ARM_CC) is None:
        return None
    out = []
    with tempfile.TemporaryDirectory(prefix="flexobs-arm-") as tmp:
        for d in designs:
            for target, real, flags in TARGETS:
                prefix = default_prefix(d.variant) + ("_f32" if real == "float" else "")
                folder = Path(tmp) / target
                write_files(export_c(d, prefix, [], params, real, test=False), folder)
                obj = compile_for(folder / f"{prefix}.c", flags)
                s = section_sizes(obj)
                out.append(
                    TargetSize(str(d.variant), target, real, s["text"], s["rodata"], s["data"])
                )
    return out


def format_sizes(sizes: Sequence[TargetSize] | None) -> str:
    if sizes is None:
        return f"{ARM_CC} not found: no Cortex-M sizes (Debian: apt-get install gcc-arm-none-eabi)"
    lines = [
        f"{ARM_CC} {' '.join(STRICT_FLAGS)}: bytes of code (.text), tables (.rodata), "
        "mutable data (.data + .bss)",
        f"{'variant':<22}" + "".join(f"{t + ' ' + r:>26}" for t, r, _ in TARGETS),
    ]
    rows: dict[str, list[TargetSize]] = {}
    for s in sizes:
        rows.setdefault(s.variant, []).append(s)
    for v, row in rows.items():
        lines.append(f"{v:<22}" + "".join(f"{f'{s.text}/{s.rodata}/{s.data}':>26}" for s in row))
    return "\n".join(lines)
